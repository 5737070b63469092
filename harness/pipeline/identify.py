"""Identification from data alone: Markov parameters -> ERA -> physical modes -> CBSI -> correction.

Every choice here is made from the data, never from a truth record:

* ERA order and physical modes: a stabilization diagram (one SVD, orders up to the
  suggested order plus a margin); physical modes are the poles stable in frequency,
  damping and shape over ``STABLE_ORDERS`` consecutive orders, with positive damping below
  ``ZETA_MAX``; the order is the one where most such poles stand. EMAC is reported but not
  used to reject: on the truss with 1 % noise it rejects 16 of 36 true modes whose far
  Hankel blocks are noise, while stability over 8 orders keeps all 36 and no noise pole.
  With an explicit ``order``, EMAC >= ``EMAC_MIN`` selects the modes instead;
* modal subset for the correction (:func:`identification.mode_selection.auto_subset`):
  with a sensor for every mode, all modes at once (the well-determined case, Eq. 38);
  otherwise the complex modes (MPC below 0.85) with trustworthy phase, at most two thirds
  of the sensors (the paper's Table 1 used 12 of 18), in clusters of close frequencies;
  never a lone mode, never a real one;
* trust (:mod:`harness.pipeline.trust`): 90 % bootstrap intervals, the correction's
  validity gates, the method reported per mode and the verdict.

Periodic excitation (``periodic=``) without an explicit order takes the one periodic route,
:func:`harness.pipeline.periodic.identify_periodic`, with its own rules (see there).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import identification as idn
from harness.config.pipeline import PIPELINE
from harness.data.experiment import Experiment, ExperimentError
from harness.pipeline.corrections import (  # CORRECTIONS: re-exported for old callers
    CORRECTIONS,  # noqa: F401
    check_correction,
    check_refine,
    correction_mass,
)
from harness.pipeline.markov import Periodic, markov_estimate
from harness.pipeline.trust import N_BOOT, Trust, assess, higher_orders
from identification.era import factorize
from identification.mode_selection import auto_subset
from identification.stabilization import (
    StabilizationDiagram,
    diagram_from_factorization,
    physical_modes,
)

# The thresholds are defined once, with their meaning, in harness.config.pipeline; these
# names are the module's short handles on them.
_T = PIPELINE.identify
EMAC_MIN = _T.emac_min
ZETA_MAX = _T.zeta_max
MPC_COMPLEX = _T.mpc_complex
ORDER_MARGIN = _T.order_margin
STABLE_ORDERS = _T.stable_orders


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found, stage by stage.

    Attributes
    ----------
    markov : (N, p, m) Markov parameters.
    era : the ERA realization.
    all_modes : every complex mode of the realization; ``emac`` and ``mpc`` per mode
        (``mpc[physical]`` is that of ``modes``: the refined shapes' under ``refine="ml"``).
    physical : indices into ``all_modes`` of the modes kept as physical.
    modes : the physical complex modes (the correction's group refined under
        ``refine="ml"``); ``cbsi`` their CBSI model.
    corrected : the corrected model, or None when the correction failed (``correction_error``).
    subset : the CBSI modes coupled by the correction; ``groups`` the same as the groups
        each solved on its own (their union is ``subset``).
    trust : 90 % intervals, the correction's gates, the method reported per mode and the
        verdict (:mod:`harness.pipeline.trust`); None when not assessed.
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
    stabilization: StabilizationDiagram | None = None
    trust: Trust | None = None
    groups: tuple[tuple[int, ...], ...] = ()

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Complex-mode natural frequencies |lam| / 2 pi of the physical modes, Hz."""
        return self.modes.natural_frequency / (2 * np.pi)

    @property
    def damping_ratios(self) -> np.ndarray:
        return self.modes.damping_ratio

    @property
    def refine_notes(self) -> list[str]:
        """What ``refine`` did: the refined modes and the weighted residual, why ERA's
        modes were kept, or that nothing was refined; empty under ``refine="none"``."""
        return [n for n in self.notes if n.startswith("refine=")]


def collocated_indices(exp: Experiment) -> dict[int, int]:
    """The experiment's collocated pairs as {input index: output index}."""
    if not exp.collocated:
        raise ExperimentError(
            "the experiment declares no collocated input/output pair: CBSI needs one to "
            "mass-normalize the modes (set 'collocated' in the experiment record)"
        )
    return {exp.inputs.index(i): exp.outputs.index(o) for i, o in exp.collocated.items()}


def subset_modes(mpc_values: np.ndarray, emac_values: np.ndarray, n_sensors: int,
                 rule: str | int) -> np.ndarray:
    """The CBSI modes to couple: "all", a count of lowest-MPC modes, or "auto".

    "auto": the modes with MPC below ``MPC_COMPLEX`` whose EMAC is at least ``EMAC_MIN``
    (a mode's phase drives Vd, so only consistently identified phase is used: on the
    truss at 1 % noise, stable noise poles above the band had MPC 0.1-0.5 and EMAC < 1e-3,
    and coupling them made the generalized mass indefinite), lowest MPC first, at most two
    thirds of the sensors, at least the two most complex trustworthy modes.
    """
    n = mpc_values.size
    if rule == "all":
        return np.arange(n)
    if rule != "auto":
        return idn.select_modes_by_mpc(mpc_values, count=min(int(rule), n))
    trusted = np.flatnonzero(emac_values >= EMAC_MIN)
    if trusted.size == 0:
        trusted = np.arange(n)
    cap = max(2, (2 * n_sensors) // 3)
    count = int(np.clip(np.sum(mpc_values[trusted] < MPC_COMPLEX), min(2, trusted.size), cap))
    pick = idn.select_modes_by_mpc(mpc_values[trusted], count=min(count, trusted.size))
    return np.sort(trusted[pick])


def select_physical(modes: idn.ComplexModes, emac: np.ndarray,
                    emac_min: float = EMAC_MIN, zeta_max: float = ZETA_MAX) -> np.ndarray:
    """Indices of the modes that pass the consistent-mode and damping checks."""
    zeta = modes.damping_ratio
    return np.flatnonzero((emac >= emac_min) & (zeta > 0) & (zeta < zeta_max))


def _stabilized_order(markov: np.ndarray, dt: float, rows: int | None, cols: int | None,
                      notes: list[str]) -> tuple[StabilizationDiagram | None, idn.EraResult]:
    """The stabilization diagram up to the suggested order plus a margin, and ERA at the
    order where most poles are stable; on data with no noise (the singular values fall
    to round-off right after the suggested order) the suggested order itself, and no
    diagram. One SVD of H(0) serves the order probe, the diagram and the realization."""
    fac = factorize(markov, dt, rows=rows, cols=cols)
    sv = fac.svd.s
    suggested = fac.suggested_order
    # Orders past the numerical rank only add round-off poles (exact data).
    numerical_rank = 2 * (int(np.sum(sv > 1e-10 * sv[0])) // 2)
    if numerical_rank <= suggested:
        notes.append(f"ERA order {suggested}: the Hankel singular values fall to "
                     "round-off after it (noise-free data)")
        return None, fac.realization(min(suggested, fac.n_states))
    top = min(suggested + ORDER_MARGIN, fac.max_order, numerical_rank, fac.n_states)
    step = 2 if top <= 60 else 4
    orders = list(range(step, top + 1, step))
    diagram = diagram_from_factorization(fac, orders)
    pm = physical_modes(diagram, min_count=STABLE_ORDERS, emac_min=0.0)
    notes.append(f"stabilization orders {orders[0]}..{orders[-1]} step {step}: "
                 f"{pm.indices.size} stable poles at order {pm.order} "
                 f"(suggested from singular values: {suggested})")
    return diagram, fac.realization(pm.order)


def _matching(lam: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Indices into ``lam`` of the eigenvalues nearest to each of ``wanted``."""
    if wanted.size == 0:
        return np.zeros(0, dtype=int)
    idx = np.argmin(np.abs(lam[:, None] - wanted[None, :]), axis=0)
    return np.unique(idx)


class DataTooNoisy(ExperimentError):
    """The record's noise dominates its response: no mode can be trusted (verdict
    "too_noisy")."""

    verdict = "too_noisy"


MIN_SNR = _T.min_snr


def _refuse_noise_dominated(markov: np.ndarray, r: idn.EraResult) -> None:
    """Raise :class:`DataTooNoisy` when the noise the ERA residual shows is larger than the
    response the realization explains."""
    from identification.realization import markov_parameters
    from identification.uncertainty import noise_level

    # Only the samples the Hankel spans: beyond them the realization extrapolates, and a
    # pole a hair outside the unit circle (the 1000-DOF chain's near-cut-off modes, |z| up
    # to 1.00023) grows there into a residual that noise-free data do not have.
    span = r.rows + r.cols + 1 if r.rows and r.cols else markov.shape[0]
    markov = markov[: min(span, markov.shape[0])]
    fit = markov_parameters(r, markov.shape[0])
    sigma = noise_level(markov, r, fit)
    rms = np.sqrt(np.mean(fit[1:] ** 2, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = float(np.median(np.where(sigma > 0, rms / sigma, np.inf)))
    if snr < MIN_SNR:
        raise DataTooNoisy(
            f"the data are too noisy for their modes: the noise in the pulse responses "
            f"(std {float(np.median(sigma)):.3g}) exceeds the response ERA can explain (median "
            f"signal-to-noise {snr:.2f} < {MIN_SNR:g}); record longer, average more tests "
            "or lower the noise"
        )


def _auto_groups(cb: idn.CbsiModel, mpc: np.ndarray, emac: np.ndarray, n_sensors: int,
                 correction: str) -> list[list[int]]:
    """The auto rule's groups: the well-determined case when every mode has a sensor
    (Eq. 38), else clusters of complex modes; never a lone or a real mode
    (:func:`identification.mode_selection.auto_subset`). ``correction="constrained"`` also
    joins the close low-EMAC complex modes of a group's cluster (``join_close=True``)."""
    w = np.sqrt(cb.omega2)
    return auto_subset(mpc, emac, w, cb.xi / (2 * w), n_sensors,
                       join_close=correction == "constrained")


def _run_correction(cb: idn.CbsiModel, sensors: list[int], groups: list[list[int]],
                    correction: str) -> tuple[idn.CorrectedModel | None, str | None]:
    """The correction of ``groups`` and its error: the paper's least squares of Eq. 22
    (``"paper"``, a generalized mass that is not positive definite raises), or the same
    with each group's Vd scaled toward CBSI until the mass is positive definite
    (``"constrained"``: ``correct(..., mass="shrink")``; the least-squares Vd itself
    wherever its mass is positive definite, so exact data give the paper's result)."""
    if not groups:
        return None, None
    try:
        return (idn.correct(cb, sensors=sensors, modes=groups, mass=correction_mass(correction)),
                None)
    except idn.IdentificationError as exc:
        return None, str(exc)


def recorrect(ident: Identification, correction: str,
              output_quantity: str = "displacement", *, n_boot: int = 0,
              seed: int = 0, boot_workers: int | None = None) -> Identification:
    """``ident`` with its correction redone the other way (``"paper"`` or
    ``"constrained"``), from the same CBSI model: the auto groups, the correction and the
    trust (``n_boot`` replicates, default none, on ``boot_workers`` threads as in
    :func:`identify`; the model-order term is not included). For
    studies that compare the two on one identification (docs/uncertainty.md section 3);
    ``ident`` must come from the pulse/OKID route with ``subset="auto"``."""
    from dataclasses import replace

    check_correction(correction)
    cb, sens = ident.cbsi, list(ident.sensors)
    keep = np.asarray(ident.physical)
    mpc_kept = ident.mpc[keep]
    groups = _auto_groups(cb, mpc_kept, ident.emac[keep], len(sens), correction)
    corrected, err = _run_correction(cb, sens, groups, correction)
    trust = assess(ident.markov, ident.era, keep, cb, mpc_kept, corrected, err, groups, sens,
                   cb.collocated, output_quantity, n_boot=n_boot, seed=seed,
                   mass=correction_mass(correction), boot_workers=boot_workers)
    sub = tuple(sorted(int(i) for g in groups for i in g))
    return replace(ident, corrected=corrected, correction_error=err, subset=sub, trust=trust,
                   groups=tuple(tuple(int(i) for i in g) for g in groups))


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
    n_boot: int = N_BOOT,
    seed: int = 0,
    correction: str = "constrained",
    boot_workers: int | None = None,
    refine: str = "none",
) -> Identification:
    """Identify normal modes and the full modal damping matrix from an experiment.

    Parameters
    ----------
    exp : the experiment (displacement, velocity or acceleration outputs; its truth record, if
        any, is not read). Velocity/acceleration are identified as measured (ERA keeps the
        acceleration feed-through) and the kept modes converted to displacement output
        shapes before CBSI (``identification.to_displacement``: ``c / lam``, ``c / lam^2``).
    order : ERA state dimension; default: chosen from a stabilization diagram.
    sensors : output indices used by the correction (default all).
    subset : modes coupled by the correction: "auto", "all", a count of lowest-MPC modes, or
        explicit indices into the physical modes.
    rows, cols : ERA block rows/columns (default: ERA's).
    n_markov : Markov parameters used (default all).
    emac_min : EMAC bound for physical modes when ``order`` is given.
    periodic : for tests marked "arbitrary" with periodic excitation, the period and band:
        Markov parameters through the FRF route (at ``periodic.markov_dt``) instead of OKID.
        Without ``order``, the one periodic route (:func:`harness.pipeline.periodic.
        identify_periodic`, the one ``measured`` and the diagnosis use): its stability rule
        (``PERIODIC_RULE``, not ``STABLE_ORDERS``; ``emac_min`` is not read), ERA on the first
        half of the period unless ``n_markov`` is given, and with ``subset="auto"`` the
        correction of all modes, else of the lowest-MPC subsets that converge.

    n_boot : bootstrap replicates of the 90 % intervals (0: none; the gates, methods and
        verdict then use the point values).
    seed : seed of the bootstrap noise.
    correction : "constrained" (default): with ``subset="auto"`` the close low-EMAC complex
        modes of a group's frequency cluster are joined to it (``auto_subset(...,
        join_close=True)``), and every group's least-squares Vd (Eq. 22) is scaled toward
        CBSI where it would make the generalized mass indefinite (``correct(...,
        mass="shrink")``). On noise-free data neither acts (the paper's example and the
        noise-free truss are unchanged); measured against "paper" in docs/uncertainty.md
        section 3. "paper": the paper's unweighted least squares of Eq. 22 on the auto
        subset, an indefinite mass an error. The periodic route reads it as
        :func:`harness.pipeline.periodic.identify_periodic` does (the mass rule only).
    boot_workers : threads the bootstrap replicates run on (default: the cores this process
        may use, ``os.sched_getaffinity``). The intervals are bit-identical whatever it is;
        a caller that already runs in parallel (a sweep's workers) passes 1
        (docs/uncertainty.md, "The parallel bootstrap").
    refine : "none" (default): the correction reads ERA's modes. "ml": the modes of the
        correction's groups are first replaced by their maximum-likelihood estimates on the
        Markov parameters, the other modes held at ERA's
        (:func:`identification.modal_refinement.refine_modes`; not the periodic route's
        own ERA: ``periodic=`` needs ``order=`` with it).
        On the truss at 5 % noise it brings the coupled-block Xi error from 0.035 to 0.014
        (median of 49 trials; the Cramer-Rao bound of the record is 0.013) and the
        coupled shapes' MAC from 0.989 to 0.999 (docs/uncertainty.md, "The Cramer-Rao
        bound of the Xi goal"). The bootstrap replicates (``n_boot``) refine theirs too,
        so the intervals are the refined estimator's; a replicate whose refinement is
        refused keeps ERA's modes, as the estimate itself does. Where there is no group
        (nothing to couple) nothing is refined, and a note says so.

    The ``markov``, ``era``, ``all_modes``, ``emac`` and ``mpc`` fields are in the measured
    quantity; ``modes``, ``cbsi``, ``corrected`` and ``standard`` in displacement.

    BLAS runs on one thread inside: the identification's QR and SVD of tall, skinny blocks
    gain nothing from a second thread, and on a machine where other jobs hold the cores the
    oversubscribed threads made the same call 10x slower (noise-free truss, 2 cores:
    13.9 s and 141 s unpinned in two consecutive calls, 12.9 s and 11.7 s pinned).
    """
    from threadpoolctl import threadpool_limits

    check_correction(correction)
    check_refine(refine)
    if refine != "none" and periodic is not None and order is None:
        raise ExperimentError("refine='ml' is for the pulse/OKID route: the periodic route "
                              "(periodic= without order=) does not refine; pass "
                              "refine='none' (--refine none)")
    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(exp, order, sensors, subset, rows, cols, n_markov, emac_min,
                         periodic, n_boot, seed, correction, boot_workers, refine)


def _identify(exp: Experiment, order: int | None, sensors: list[int] | None,
              subset: str | int | list[int], rows: int | None, cols: int | None,
              n_markov: int | None, emac_min: float, periodic: Periodic | None,
              n_boot: int, seed: int, correction: str,
              boot_workers: int | None = None, refine: str = "none") -> Identification:
    colloc = collocated_indices(exp)
    if periodic is not None and order is None:
        return _identify_periodic(exp, periodic, sensors, subset, n_markov, n_boot, seed,
                                  correction, boot_workers)
    est = markov_estimate(exp, n_markov, periodic)
    markov, dt = est.markov, est.dt
    notes: list[str] = []
    if est.route == "frf":
        notes.append(f"Markov parameters from the FRF route at dt {dt:g} s")
    diagram = None
    if order is None:
        diagram, r = _stabilized_order(markov, dt, rows, cols, notes)
    else:
        r = idn.era(markov, dt=dt, order=order, rows=rows, cols=cols)
    _refuse_noise_dominated(markov, r)
    # the diagram's level at the chosen order holds this realization's modes, EMAC and
    # MPC already (the level's realization equals ``r`` entry for entry: one
    # eigendecomposition of A, not three)
    level = diagram.at(r.order) if diagram is not None else None
    all_modes = level.modes if level is not None else idn.complex_modes_discrete(r)
    if all_modes.n_modes == 0:
        raise ExperimentError("ERA found no underdamped modes in the data")
    emac = level.emac if level is not None else idn.emac(r, all_modes)
    mpc_all = level.mpc if level is not None else idn.mpc(all_modes.c)
    if diagram is not None:
        pm = physical_modes(diagram, min_count=STABLE_ORDERS, emac_min=0.0)
        keep = _matching(all_modes.lam, pm.modes.lam)
        zeta = all_modes.damping_ratio[keep]
        keep = keep[(zeta > 0) & (zeta < ZETA_MAX)]
        what = f"stable over {STABLE_ORDERS} orders"
    else:
        keep = select_physical(all_modes, emac, emac_min)
        what = f"EMAC >= {emac_min}"
    if keep.size == 0:
        raise ExperimentError(
            f"no mode is {what}: the data are too noisy or the order range is wrong"
        )
    measured = all_modes.subset(keep)
    modes = _displacement_modes(measured, exp.output_quantity, notes)
    # the standard technique's shapes are ERA's, whatever refine does: the baseline the
    # other methods are compared with
    standard = idn.standard_real_mode(modes.c)
    cb = idn.cbsi(modes, collocated=colloc)
    p = markov.shape[1]
    sens = list(range(p)) if sensors is None else list(sensors)
    mpc_kept = mpc_all[keep]
    if isinstance(subset, (list, tuple, np.ndarray)):
        groups = [np.asarray(subset, dtype=int)]
    elif subset == "auto":
        groups = [np.asarray(g, dtype=int) for g in
                  _auto_groups(cb, mpc_kept, emac[keep], len(sens), correction)]
    else:
        groups = [subset_modes(mpc_kept, emac[keep], len(sens), subset)]
    sub = np.sort(np.concatenate(groups)) if groups else np.zeros(0, dtype=int)
    notes.append(f"correction groups (CBSI mode indices): {[g.tolist() for g in groups]}")
    if refine == "ml" and not sub.size:
        notes.append("refine='ml': nothing refined (no correction group)")
    elif refine == "ml":
        refined = _refined_modes(markov, r, measured, sub, notes)
        if refined is not None:
            # CBSI is per mode: only the refined modes' CBSI shapes change
            modes = _displacement_modes(refined, exp.output_quantity, [])
            cb = idn.cbsi(modes, collocated=colloc)
            # the reported modes' MPC is the refined shapes' (the intervals centre on it)
            mpc_kept = np.atleast_1d(idn.mpc(refined.c))
            mpc_all = mpc_all.copy()
            mpc_all[keep] = mpc_kept
    corrected, err = _run_correction(cb, sens, [g.tolist() for g in groups], correction)
    if not groups:
        notes.append("no correction: no complex mode to couple")
    elif corrected is not None and any(a < 1.0 for a in corrected.vd_scale):
        notes.append("correction: Vd scaled by "
                     f"{[round(a, 4) for a in corrected.vd_scale]} per group to keep the "
                     "generalized mass positive definite (mass='shrink')")
    trust = assess(markov, r, keep, cb, mpc_kept, corrected, err,
                   [g.tolist() for g in groups], sens, colloc, exp.output_quantity,
                   n_boot=n_boot, seed=seed, other_orders=higher_orders(diagram, r.order),
                   mass=correction_mass(correction), boot_workers=boot_workers,
                   refine=refine == "ml")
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
        standard=standard,
        sensors=tuple(sens),
        correction_error=err,
        notes=tuple(notes),
        stabilization=diagram,
        trust=trust,
        groups=tuple(tuple(int(i) for i in g) for g in groups),
    )


def _displacement_modes(modes: idn.ComplexModes, output_quantity: str,
                        notes: list[str]) -> idn.ComplexModes:
    """The modes with displacement output shapes, which CBSI reads (per mode c_d = c /
    lam^k, k = 1 velocity, 2 acceleration)."""
    if output_quantity == "displacement":
        return modes
    try:
        out = idn.to_displacement(modes, output_quantity)
    except idn.IdentificationError as exc:
        raise ExperimentError(str(exc)) from exc
    notes.append(f"{output_quantity} outputs converted to displacement before CBSI")
    return out


def _refined_modes(markov: np.ndarray, r: idn.EraResult, modes: idn.ComplexModes,
                   indices: np.ndarray, notes: list[str]) -> idn.ComplexModes | None:
    """The maximum-likelihood estimates of ``modes[indices]`` (measured quantity), or None
    (with a note why) where the refinement kept ERA's."""
    from identification.uncertainty import refined_group_modes

    try:
        res = refined_group_modes(markov, r, modes, [int(i) for i in indices])
    except idn.IdentificationError as exc:
        notes.append(f"refine='ml' kept ERA's modes {[int(i) for i in indices]}: {exc}")
        return None
    if not res.converged:
        notes.append(f"refine='ml' kept ERA's modes {list(res.refined)}: {res.reason}")
        return None
    notes.append(f"refine='ml': modes {list(res.refined)} refined by maximum likelihood "
                 f"(weighted residual {res.cost_start:.4f} -> {res.cost:.4f}, "
                 f"{res.n_evaluations} evaluations)")
    return res.modes


def _identify_periodic(exp: Experiment, periodic: Periodic, sensors: list[int] | None,
                       subset: str | int | list[int], n_markov: int | None, n_boot: int,
                       seed: int, correction: str,
                       boot_workers: int | None = None) -> Identification:
    """:func:`identify` through the periodic route, its stages in :class:`Identification`."""
    from harness.pipeline.periodic import PERIODIC_RULE, _correction_stage, _physical_stage

    found = _physical_stage(exp, periodic, PERIODIC_RULE, 0, n_markov, sensors)
    chosen = None
    if isinstance(subset, (list, tuple, np.ndarray)):
        chosen = [int(i) for i in subset]
    elif subset != "auto":
        # the physical modes decide what "all" or a count means: pick among them exactly as
        # the pulse/OKID route does (no subset changes them: the route runs once)
        chosen = subset_modes(found.physical.mpc, found.physical.emac, len(found.sensors),
                              subset).tolist()
    res, r = _correction_stage(exp, periodic, PERIODIC_RULE, found, chosen, n_boot, seed,
                               correction, boot_workers)
    pm, diagram = res.physical, res.diagram
    level = diagram.at(pm.order)
    err = None if res.corrected is not None else "; ".join(
        f"modes {list(sub)}: {e}" for sub, e in res.attempts)
    notes = (f"Markov parameters from the FRF route at dt {res.dt:g} s", *res.notes)
    return Identification(
        markov=res.markov, era=r, all_modes=level.modes, emac=level.emac, mpc=level.mpc,
        physical=pm.indices, modes=res.modes, cbsi=res.cbsi, corrected=res.corrected,
        subset=res.subset, standard=idn.standard_real_mode(res.modes.c), sensors=res.sensors,
        correction_error=err, notes=notes, stabilization=diagram, trust=res.trust,
        groups=(tuple(res.subset),) if res.subset else ())
