"""The side-by-side columns of a sweep: each trial's correction made three other ways.

A sweep scores the identification's own correction (``identify``'s default, the
constrained one below, unless ``correction="paper"`` was asked for). For the same
identification this module also makes

* ``weighted``: Eq. 22 weighted by the first-order inverse variance of each CBSI entry;
* ``constrained``: close low-EMAC modes joined to their cluster and the generalized mass
  kept positive definite (the pipeline's default: the same as the sweep's own then);
* ``paper``: the paper's unweighted least squares of Eq. 22 on the auto subset, a
  generalized mass that is not positive definite an error,

and scores them with the sweep's own metrics, so the report shows them next to each other
(docs/uncertainty.md section 3 says why these and what they measured). Milliseconds
per trial: the identification is not repeated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from harness.studies.sweep_results import ALT_METRICS


def correction_groups(ident) -> list[list[int]]:
    """The mode groups the identification's correction coupled (CBSI indices), as
    ``identify`` recorded them (``Identification.groups``)."""
    return [list(g) for g in ident.groups]


def alternative_corrections(ident) -> dict[str, tuple]:
    """The correction of the same identification three other ways, for the side-by-side
    columns (docs/uncertainty.md section 3): {name: (model or None, CBSI subset)}.

    * ``weighted``: the same groups, Eq. 22 weighted by the first-order inverse variance
      of each H2 / phi_y entry (:func:`identification.correction.first_order_weights`
      from the noise the ERA residual shows);
    * ``constrained``: the auto groups with close low-EMAC modes joined
      (``auto_subset(..., join_close=True)``) and the generalized mass kept positive
      definite (``correct(..., mass="shrink")``);
    * ``paper``: the auto groups without the join, the paper's solve (``mass="raise"``).
    """
    import identification as idn
    from harness.pipeline.identify import _auto_groups, _run_correction
    from identification.correction import first_order_weights
    from identification.uncertainty import noise_level

    cb = ident.cbsi
    out: dict[str, tuple] = {}
    groups = correction_groups(ident)
    sens = list(ident.sensors)
    try:
        w = first_order_weights(cb, noise_level(ident.markov, ident.era), ident.era.dt)
        model = idn.correct(cb, sensors=sens, modes=groups, weights=w) if groups else None
    except idn.IdentificationError:
        model = None
    out["weighted"] = (model, tuple(ident.subset))
    keep = np.asarray(ident.physical)
    for name in ("constrained", "paper"):
        # the pipeline's own auto groups and solve for that choice (identify.recorrect's)
        g = _auto_groups(cb, ident.mpc[keep], ident.emac[keep], len(sens), name)
        out[name] = (_run_correction(cb, sens, g, name)[0],
                     tuple(sorted(i for grp in g for i in grp)))
    return out


def alternative_metrics(ident, exp, scores, base_metrics: Callable,
                        exact=None) -> dict[str, float | None]:
    """:data:`ALT_METRICS` of one trial: the metrics of :func:`alternative_corrections`,
    scored like the correction itself (``base_metrics(ident, exp, scores, exact)`` is the
    sweep's metric function, :func:`harness.studies.sweep._base_metrics`; ``exact`` the
    trial's ``exact_modes(exp.truth)``, computed by the callee when None)."""
    from harness.pipeline.scoring import score_typed

    m: dict[str, float | None] = dict.fromkeys(ALT_METRICS)
    try:
        alts = alternative_corrections(ident)
    except Exception:  # noqa: BLE001 - a side column must not fail the trial
        return m
    for name, (model, subset) in alts.items():
        m[f"correction_failed_{name}"] = int(model is None)
        if model is None:
            continue
        alt = replace(ident, corrected=model, subset=subset, correction_error=None, trust=None)
        sc = score_typed(alt, exp.truth, scores.scene, scores.noise, exact)
        base, _ = base_metrics(alt, exp, sc, exact)
        for k in ("mac_low", "mac_all", "xi_error", "xi_error_subset"):
            m[f"{k}_{name}"] = base[f"{k}_corrected"]
        m[f"mac_low_cbsi_{name}"] = base["mac_low_cbsi"]
        m[f"xi_error_subset_cbsi_{name}"] = base["xi_error_subset_cbsi"]
    return m
