"""Identification from data alone: Markov parameters -> ERA -> physical modes -> CBSI -> correction.

Every choice here is made from the data, never from a truth record:

* ERA order: :func:`identification.suggest_order` on the Hankel singular values, then
  over-specified by a margin so that weak modes near the noise floor are not cut off;
* physical modes: EMAC (consistent-mode indicator) above a bound, positive damping below a
  bound; the rest are reported as noise modes;
* modal subset for the correction: the complex modes (MPC below ``MPC_COMPLEX`` = 0.85), at most
  two thirds of the sensors (the paper's Table 1 used 12 of 18), so the solve is
  over-determined. Coupling nearly real modes as well only lets the least squares absorb
  the phase of modes outside the subset into spurious Vd entries (measured on the truss).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import identification as idn

from .experiment import Experiment, ExperimentError
from .markov import Periodic, markov_estimate

#: Modes below this EMAC are treated as noise (Pappa et al. 1993 use 0.5 .. 0.8).
EMAC_MIN = 0.5
#: Modes more damped than this are not structural (the paper's 3-DOF example reaches 0.39).
ZETA_MAX = 0.6
#: Modes below this MPC are coupled by the "auto" correction subset.
MPC_COMPLEX = 0.85
#: Extra states ERA is asked for beyond the suggested order (noise modes absorb the noise).
ORDER_MARGIN = 12


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found, stage by stage.

    Attributes
    ----------
    markov : (N, p, m) Markov parameters.
    era : the ERA realization.
    all_modes : every complex mode of the realization; ``emac`` and ``mpc`` per mode.
    physical : indices into ``all_modes`` of the modes kept as physical.
    modes : the physical complex modes; ``cbsi`` their CBSI model.
    corrected : the corrected model, or None when the correction failed (``correction_error``).
    subset : the CBSI modes coupled by the correction.
    standard : (p, n) real modes of the standard technique, per physical mode.
    """

    markov: np.ndarray
    era: idn.EraResult
    all_modes: idn.ComplexModes
    emac: np.ndarray
    mpc: np.ndarray
    physical: np.ndarray
    modes: idn.ComplexModes
    cbsi: idn.CbsiModel
    corrected: idn.CorrectedModel | None
    subset: tuple[int, ...]
    standard: np.ndarray
    sensors: tuple[int, ...]
    correction_error: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Complex-mode natural frequencies |lam| / 2 pi of the physical modes, Hz."""
        return self.modes.natural_frequency / (2 * np.pi)

    @property
    def damping_ratios(self) -> np.ndarray:
        return self.modes.damping_ratio


def collocated_indices(exp: Experiment) -> dict[int, int]:
    """The experiment's collocated pairs as {input index: output index}."""
    if not exp.collocated:
        raise ExperimentError(
            "the experiment declares no collocated input/output pair: CBSI needs one to "
            "mass-normalize the modes (set 'collocated' in the experiment record)"
        )
    return {exp.inputs.index(i): exp.outputs.index(o) for i, o in exp.collocated.items()}


def subset_modes(mpc_values: np.ndarray, n_sensors: int, rule: str | int) -> np.ndarray:
    """The CBSI modes to couple: "all", "auto" (MPC below ``MPC_COMPLEX``, lowest first, at
    most 2/3 of the sensors; at least the two most complex), or a count of lowest-MPC modes."""
    n = mpc_values.size
    if rule == "all":
        return np.arange(n)
    if rule == "auto":
        cap = max(2, (2 * n_sensors) // 3)
        count = int(np.clip(np.sum(mpc_values < MPC_COMPLEX), 2, cap))
    else:
        count = int(rule)
    return idn.select_modes_by_mpc(mpc_values, count=min(count, n))


def select_physical(modes: idn.ComplexModes, emac: np.ndarray,
                    emac_min: float = EMAC_MIN, zeta_max: float = ZETA_MAX) -> np.ndarray:
    """Indices of the modes that pass the consistent-mode and damping checks."""
    zeta = modes.damping_ratio
    return np.flatnonzero((emac >= emac_min) & (zeta > 0) & (zeta < zeta_max))


def identify(
    exp: Experiment,
    order: int | None = None,
    sensors: list[int] | None = None,
    subset: str | int | list[int] = "auto",
    rows: int | None = None,
    cols: int | None = None,
    n_markov: int | None = None,
    emac_min: float = EMAC_MIN,
    periodic: Periodic | None = None,
) -> Identification:
    """Identify normal modes and the full modal damping matrix from an experiment.

    Parameters
    ----------
    exp : the experiment (displacement, velocity or acceleration outputs; its truth record, if
        any, is not read). Velocity/acceleration are identified as measured (ERA keeps the
        acceleration feed-through) and the kept modes converted to displacement output
        shapes before CBSI (``identification.to_displacement``: ``c / lam``, ``c / lam^2``).
    order : ERA state dimension; default: suggested from the singular values plus a margin.
    sensors : output indices used by the correction (default all).
    subset : modes coupled by the correction: "auto", "all", a count of lowest-MPC modes, or
        explicit indices into the physical modes.
    rows, cols : ERA block rows/columns (default: ERA's).
    n_markov : Markov parameters used (default all).
    emac_min : EMAC bound for physical modes.
    periodic : for tests marked "arbitrary" with periodic excitation, the period and band:
        Markov parameters through the FRF route (at ``periodic.markov_dt``) instead of OKID.

    The ``markov``, ``era``, ``all_modes``, ``emac`` and ``mpc`` fields are in the measured
    quantity; ``modes``, ``cbsi``, ``corrected`` and ``standard`` in displacement.
    """
    colloc = collocated_indices(exp)
    est = markov_estimate(exp, n_markov, periodic)
    markov, dt = est.markov, est.dt
    notes: list[str] = []
    if est.route == "frf":
        notes.append(f"Markov parameters from the FRF route at dt {dt:g} s")
    if order is None:
        probe = idn.era(markov, dt=dt, order=None, rows=rows, cols=cols)
        max_order = min(probe.rows * markov.shape[1], probe.cols * markov.shape[2])
        sv = probe.singular_values
        numerical_rank = int(np.sum(sv > 1e-10 * sv[0]))
        order = min(probe.suggested_order + ORDER_MARGIN, max_order,
                    max(probe.suggested_order, 2 * (numerical_rank // 2)))
        notes.append(f"ERA order {order}: suggested {probe.suggested_order} + margin")
        r = idn.era(markov, dt=dt, order=order, rows=probe.rows, cols=probe.cols)
    else:
        r = idn.era(markov, dt=dt, order=order, rows=rows, cols=cols)
    all_modes = idn.complex_modes_discrete(r)
    if all_modes.n_modes == 0:
        raise ExperimentError("ERA found no underdamped modes in the data")
    emac = idn.emac(r, all_modes)
    mpc_all = idn.mpc(all_modes.c)
    keep = select_physical(all_modes, emac, emac_min)
    if keep.size == 0:
        raise ExperimentError(
            f"no mode passed EMAC >= {emac_min}: the data are too noisy or the order is wrong"
        )
    modes = idn.ComplexModes(
        lam=all_modes.lam[keep], b=all_modes.b[keep], c=all_modes.c[:, keep], d=all_modes.d,
        excluded=all_modes.excluded,
    )
    if exp.output_quantity != "displacement":
        # CBSI reads displacement shapes; per mode c_d = c / lam^k (k = 1 velocity, 2 accel.)
        try:
            modes = idn.to_displacement(modes, exp.output_quantity)
        except idn.IdentificationError as exc:
            raise ExperimentError(str(exc)) from exc
        notes.append(f"{exp.output_quantity} outputs converted to displacement before CBSI")
    cb = idn.cbsi(modes, collocated=colloc)
    p = markov.shape[1]
    sens = list(range(p)) if sensors is None else list(sensors)
    mpc_kept = mpc_all[keep]
    if isinstance(subset, (list, tuple, np.ndarray)):
        sub = np.asarray(subset, dtype=int)
    else:
        sub = subset_modes(mpc_kept, len(sens), subset)
    corrected, err = None, None
    try:
        corrected = idn.correct(cb, sensors=sens, modes=list(sub))
    except idn.IdentificationError as exc:
        err = str(exc)
    return Identification(
        markov=markov,
        era=r,
        all_modes=all_modes,
        emac=emac,
        mpc=mpc_all,
        physical=keep,
        modes=modes,
        cbsi=cb,
        corrected=corrected,
        subset=tuple(int(i) for i in sub),
        standard=idn.standard_real_mode(modes.c),
        sensors=tuple(sens),
        correction_error=err,
        notes=tuple(notes),
    )
