"""One identification route for periodic excitation (a multisine) and for measured FRFs.

Used by ``measured f16`` / ``measured periodic`` (through
:func:`harness.studies.measured.periodic_study`), by ``identify(exp, periodic=...)`` when the
order is chosen from the data, and by the diagnosis for its linear model; ``measured beam`` uses
its stability rule (:func:`physical_from_markov`) on the Markov parameters of its FRFs.

The route, every choice from the data (nothing reads a truth record):

1. H1 over the periods after the transient ones, lines outside the excited band zeroed, inverse
   FFT to the periodic pulse response at ``Periodic.markov_dt``
   (:func:`identification.frf.markov_from_periodic`). ERA sees the first half of the period:
   the second half is mostly the band-pass filter's tail and the wrap-around.
2. A stabilization diagram over :attr:`StabilityRule.orders`; physical modes are the poles
   stable over ``min_count`` consecutive orders with EMAC >= ``emac_min``, at the order where
   most of them stand, and inside the excited band (band-limiting makes poles at its edges).
3. Acceleration/velocity shapes -> displacement shapes, CBSI at the collocated pair(s)
   (docs/method.md, Eqs. 8-15), and the damping correction (Eqs. 16-29; with fewer sensors than
   modes the under-determined case, Eqs. 30-33) of all modes, else of the lowest-MPC subsets
   that converge (:func:`correct_with_fallback`).

Why these rules and not those of the pulse/OKID route (``STABLE_ORDERS`` = 8 over orders up to
the suggested one plus a margin, no EMAC floor, frequency clusters, in
:mod:`harness.pipeline.identify`): they are the rules the documented F-16 results were measured
with (docs/measured-data.md), and the other rule loses most of them. Measured on the full F-16
record (band 2-15 Hz, Markov parameters at 50 Hz) with the pulse/OKID route's rules before they
were unified: 2 modes (3.963, 9.168 Hz), against the 5 of this rule (3.474, 3.963, 5.187,
7.321, 9.167 Hz; published 3.47, 3.96, 5.18, 7.32, 9.18).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np

import identification as idn
from harness.data.experiment import Experiment, ExperimentError
from harness.pipeline.corrections import correction_mass
from harness.pipeline.markov import Periodic
from harness.pipeline.trust import N_BOOT, Trust, assess, higher_orders
from identification.frf import FrfMarkov, markov_from_periodic
from identification.stabilization import (
    PhysicalModes,
    StabilizationDiagram,
    physical_modes,
    stabilization,
)


@dataclass(frozen=True)
class StabilityRule:
    """When a pole of the stabilization diagram is physical.

    Attributes
    ----------
    orders : the ERA orders of the diagram (steps of 2: a mode persists from one to the next).
    min_count : consecutive orders over which a pole must be stable.
    emac_min : smallest EMAC of a physical pole (Pappa et al. 1993 use 0.5 .. 0.8).
    freq_tol, damp_tol : stability in frequency (relative change) and damping (relative
        change) between consecutive orders (see :func:`identification.stabilization`).
    """

    orders: tuple[int, ...] = tuple(range(2, 81, 2))
    min_count: int = 5
    emac_min: float = 0.5
    freq_tol: float = 0.01
    damp_tol: float = 0.05


#: The rule of the periodic route (the F-16 results of docs/measured-data.md were measured
#: with it: orders 2..80, stable over 5 orders, EMAC >= 0.5).
PERIODIC_RULE = StabilityRule()


def chain_damping_range(diagram: StabilizationDiagram, pm: PhysicalModes) -> np.ndarray:
    """(n, 2) min and max damping ratio of each physical pole over its stable chain."""
    level = diagram.orders.index(pm.order)
    out = np.zeros((pm.indices.size, 2))
    for row, (k, count) in enumerate(zip(pm.indices, pm.count, strict=True)):
        zs, lv, j = [], level, int(k)
        for _ in range(int(count) + 1):
            if lv < 0 or j < 0:
                break
            zs.append(diagram.levels[lv].damping[j])
            j = int(diagram.levels[lv].previous[j])
            lv -= 1
        out[row] = (min(zs), max(zs))
    return out


def in_band(pm: PhysicalModes, band_hz: tuple[float, float] | None) -> PhysicalModes:
    """The physical modes inside the excited band (band-limiting makes poles at its edges)."""
    if band_hz is None:
        return pm
    keep = np.flatnonzero((pm.frequency >= band_hz[0]) & (pm.frequency <= band_hz[1]))
    md = pm.modes
    return PhysicalModes(
        order=pm.order, indices=pm.indices[keep],
        modes=md.subset(keep),
        frequency=pm.frequency[keep], damping=pm.damping[keep], mpc=pm.mpc[keep],
        emac=pm.emac[keep], count=pm.count[keep])


def physical_from_markov(
    markov: np.ndarray, dt: float, rule: StabilityRule = PERIODIC_RULE,
    band_hz: tuple[float, float] | None = None,
) -> tuple[StabilizationDiagram, PhysicalModes]:
    """The stabilization diagram of ``markov`` and its physical modes under ``rule``.

    Parameters
    ----------
    markov : (N, p, m) Markov parameters (any measured quantity).
    dt : their sampling interval, s.
    rule : the stability rule; band_hz : modes outside ``(lo, hi)`` Hz are dropped.
    """
    diagram = stabilization(markov, dt, list(rule.orders), freq_tol=rule.freq_tol,
                            damp_tol=rule.damp_tol)
    pm = physical_modes(diagram, min_count=rule.min_count, emac_min=rule.emac_min)
    return diagram, in_band(pm, band_hz)


def correct_with_fallback(
    cb: idn.CbsiModel, sensors: Sequence[int], mpc: np.ndarray,
    subset: Sequence[int] | None = None, mass: str = "raise",
) -> tuple[idn.CorrectedModel | None, tuple[int, ...], tuple[tuple[tuple[int, ...], str], ...]]:
    """The damping correction of all modes, else of the lowest-MPC subsets that converge.

    Tried in turn: all modes (under-determined when there are more modes than sensors,
    docs/method.md Eqs. 30-33), then the ``k`` lowest-MPC modes for ``k = len(sensors), ...,
    2``; with an explicit ``subset``, that subset only. Returns the first that works, its
    subset and the (subset, error) of those that did not. ``mass`` is
    :func:`identification.correct`'s: "raise" (the paper) or "shrink" (Vd scaled toward
    CBSI where the generalized mass would be indefinite).
    """
    n = cb.omega2.size
    if subset is not None:
        tries = [tuple(int(i) for i in subset)]
    else:
        tries = [tuple(range(n))]
        for k in range(min(len(sensors), n - 1), 1, -1):
            tries.append(tuple(int(i) for i in np.sort(np.argsort(mpc, kind="stable")[:k])))
    failed = []
    for sub in tries:
        try:
            return (idn.correct(cb, sensors=list(sensors), modes=list(sub), mass=mass), sub,
                    tuple(failed))
        except idn.IdentificationError as exc:
            failed.append((sub, str(exc)))
    return None, (), tuple(failed)


@dataclass(frozen=True, kw_only=True)
class MarkovModes:
    """What the stabilization route found from Markov parameters: the fields a periodic
    identification (:class:`PeriodicIdentification`) and a measured-data study
    (:class:`harness.studies.measured.MeasuredResult`) share, once.

    Attributes
    ----------
    markov : (N, p, m) the Markov parameters ERA saw (measured quantity); ``dt`` their
        interval, s; ``period`` the IFFT length (wrap-around), samples.
    diagram : the stabilization diagram; ``physical`` its physical modes (measured quantity).
    damping_range : (n, 2) smallest and largest damping ratio along each mode's stable chain.
    cbsi : the CBSI model of the physical modes in displacement (None if not computed).
    corrected : the corrected model, or None when not computed or every subset was refused.
    subset : modes coupled by the correction; ``attempts`` (subset, error) of those refused.
    notes : what was done, in words.
    trust : intervals, the correction's gates, the method per mode and the verdict
        (:mod:`harness.pipeline.trust`; None where it was not assessed).
    """

    markov: np.ndarray
    dt: float
    period: int
    diagram: StabilizationDiagram
    physical: PhysicalModes
    damping_range: np.ndarray
    cbsi: idn.CbsiModel | None = None
    corrected: idn.CorrectedModel | None = None
    subset: tuple[int, ...] = ()
    attempts: tuple[tuple[tuple[int, ...], str], ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)
    trust: Trust | None = None

    def markov_modes(self) -> dict:
        """The :class:`MarkovModes` fields of this result by name (to build another
        result that shares them)."""
        return {f.name: getattr(self, f.name) for f in fields(MarkovModes)}


@dataclass(frozen=True, kw_only=True)
class PeriodicIdentification(MarkovModes):
    """What :func:`identify_periodic` found: the :class:`MarkovModes` fields (``cbsi`` always
    set) and

    Attributes
    ----------
    frf : the FRF route's result (H1 estimate, lines, the whole periodic pulse response).
    modes : the physical modes with displacement output shapes; ``cbsi`` their CBSI model.
    sensors : the outputs used by the correction.
    """

    frf: FrfMarkov
    modes: idn.ComplexModes
    cbsi: idn.CbsiModel
    sensors: tuple[int, ...]


def identify_periodic(
    exp: Experiment,
    periodic: Periodic,
    *,
    rule: StabilityRule = PERIODIC_RULE,
    first_period: int = 0,
    n_markov: int | None = None,
    sensors: Sequence[int] | None = None,
    subset: Sequence[int] | None = None,
    n_boot: int = N_BOOT,
    seed: int = 0,
    correction: str = "constrained",
    boot_workers: int | None = None,
) -> PeriodicIdentification:
    """Modes, CBSI, corrected normal modes and full modal damping of a periodic-excitation
    experiment (any output quantity; one test per input for MIMO, see ``h1_estimate``).

    Parameters
    ----------
    exp : the experiment (arbitrary-excitation tests, at least one collocated pair).
    periodic : the excitation's period (samples), transient periods, periods used, band (Hz)
        and the interval of the Markov parameters (s).
    rule : the stability rule of the physical modes.
    first_period : periods skipped before the discarded ones (for split-record checks).
    n_markov : Markov parameters ERA sees (default the first half of the period).
    sensors : outputs used by the correction (default all).
    subset : modes (indices into the physical modes) the correction couples; default all,
        else the lowest-MPC subsets that converge (:func:`correct_with_fallback`).
    n_boot, seed : bootstrap replicates of the 90 % intervals (0: none) and their seed.
    correction : "constrained" (default, as :func:`harness.pipeline.identify.identify`'s): a
        subset whose least-squares Vd (Eq. 22) makes the generalized mass indefinite has it
        scaled toward CBSI (``correct(..., mass="shrink")``); "paper": the paper's solve, an
        indefinite mass refuses that subset and the next one is tried. (The pulse route's
        joining of close modes does not apply: this route's subsets are all modes, then the
        lowest-MPC ones.)
    boot_workers : threads of the bootstrap (default the cores available; see
        :func:`harness.pipeline.identify.identify`).

    Raises
    ------
    ExperimentError
        No collocated pair, pulse tests, no physical mode in the band.
    """
    found = _physical_stage(exp, periodic, rule, first_period, n_markov, sensors)
    return _correction_stage(exp, periodic, rule, found, subset, n_boot, seed, correction,
                             boot_workers)[0]


@dataclass(frozen=True)
class _Physical:
    """What :func:`identify_periodic` finds before the correction (no subset changes it):
    the FRF route's result, the Markov parameters ERA saw, the stabilization diagram, its
    physical modes (measured quantity) and in displacement, their CBSI model, the
    collocated pairs {input index: output index} and the correction's sensors."""

    fm: FrfMarkov
    markov: np.ndarray
    diagram: StabilizationDiagram
    physical: PhysicalModes
    modes: idn.ComplexModes
    cbsi: idn.CbsiModel
    colloc: dict[int, int]
    sensors: tuple[int, ...]


def _physical_stage(exp: Experiment, periodic: Periodic, rule: StabilityRule,
                    first_period: int, n_markov: int | None,
                    sensors: Sequence[int] | None) -> _Physical:
    """Steps 1-3 of the route up to CBSI (the parameters are :func:`identify_periodic`'s)."""
    if not exp.collocated:
        raise ExperimentError("the experiment declares no collocated input/output pair: CBSI "
                              "needs one to mass-normalize the modes (set 'collocated' in the "
                              "experiment record, or at import)")
    if any(t.excitation == "pulse" for t in exp.tests):
        raise ExperimentError("the periodic route is for tests marked 'arbitrary' with a "
                              "periodic excitation, but the experiment holds pulse tests")
    period, band_hz = periodic.period, periodic.band_hz
    start = first_period * period
    records = [(t.u[start:], t.y[start:]) for t in exp.tests]
    fm = markov_from_periodic(records, period=period, discard_periods=periodic.discard_periods,
                              n_periods=periodic.n_periods, dt=exp.dt, band_hz=band_hz,
                              markov_dt=periodic.markov_dt)
    markov = fm.markov[: fm.period // 2 if n_markov is None else int(n_markov)]
    diagram, pm = physical_from_markov(markov, fm.dt, rule, band_hz)
    if pm.indices.size == 0:
        raise ExperimentError("no physical mode in the band: the record is too short or noisy")
    colloc = {exp.inputs.index(i): exp.outputs.index(o) for i, o in exp.collocated.items()}
    try:
        modes = idn.to_displacement(pm.modes, exp.output_quantity)
        cb = idn.cbsi(modes, collocated=colloc)
    except idn.IdentificationError as exc:
        raise ExperimentError(str(exc)) from exc
    sens = tuple(range(len(exp.outputs))) if sensors is None else tuple(int(s) for s in sensors)
    return _Physical(fm=fm, markov=markov, diagram=diagram, physical=pm, modes=modes, cbsi=cb,
                     colloc=colloc, sensors=sens)


def _correction_stage(
    exp: Experiment, periodic: Periodic, rule: StabilityRule, found: _Physical,
    subset: Sequence[int] | None, n_boot: int, seed: int, correction: str,
    boot_workers: int | None,
) -> tuple[PeriodicIdentification, idn.EraResult]:
    """The correction of ``subset`` (None: :func:`correct_with_fallback`'s tries) and the
    trust of what :func:`_physical_stage` found; also the ERA realization at the chosen
    order that the trust assessed (:func:`harness.pipeline.identify.identify` reports it)."""
    fm, markov, diagram, pm, cb = found.fm, found.markov, found.diagram, found.physical, found.cbsi
    sens = found.sensors
    mass = correction_mass(correction)
    corrected, sub, attempts = correct_with_fallback(cb, sens, pm.mpc, subset, mass=mass)
    notes = _notes(fm, markov, diagram, pm, rule, periodic, sens, sub, attempts, corrected)
    r = idn.era(markov, dt=fm.dt, order=pm.order, rows=diagram.rows, cols=diagram.cols)
    err = None if corrected is not None else "; ".join(
        f"modes {list(s)}: {e}" for s, e in attempts) or None
    trust = assess(markov, r, pm.indices, cb, pm.mpc, corrected, err,
                   [list(sub)] if sub else [], list(sens), found.colloc, exp.output_quantity,
                   n_boot=n_boot, seed=seed, other_orders=higher_orders(diagram, r.order),
                   mass=mass, boot_workers=boot_workers)
    return PeriodicIdentification(
        frf=fm, markov=markov, dt=fm.dt, period=fm.period, diagram=diagram, physical=pm,
        damping_range=chain_damping_range(diagram, pm), modes=found.modes, cbsi=cb,
        corrected=corrected, subset=sub, attempts=attempts, sensors=sens, notes=notes,
        trust=trust), r


def _notes(fm: FrfMarkov, markov: np.ndarray, diagram: StabilizationDiagram,
           pm: PhysicalModes, rule: StabilityRule, periodic: Periodic,
           sensors: tuple[int, ...], sub: tuple[int, ...],
           attempts: tuple, corrected: idn.CorrectedModel | None) -> tuple[str, ...]:
    est = fm.estimate
    band = periodic.band_hz
    physical_xi = []
    if corrected is not None:
        # the SQP converging does not make Xi a damping matrix: it must be semi-definite
        eig = np.linalg.eigvalsh(corrected.Xi)
        if eig[0] < -1e-9 * max(abs(eig[-1]), 1e-300):
            physical_xi.append(
                f"the corrected Xi is INDEFINITE (eigenvalues {np.round(eig, 3).tolist()} rad/s): "
                "not a physical damping matrix; the CBSI diagonal 2 zeta omega is the "
                "defensible damping estimate")
    return (
        f"H1 over {est.n_averages} period(s) of {periodic.period} samples after discarding "
        f"{periodic.discard_periods}; input/output non-periodicity "
        f"{est.input_nonperiodicity:.2%} / {est.output_nonperiodicity:.2%}",
        f"lines {'all' if band is None else f'{band[0]:g}-{band[1]:g} Hz'}, Markov parameters "
        f"at {1 / fm.dt:g} Hz (P = {fm.period}), ERA on the first {markov.shape[0]}",
        f"stabilization orders {diagram.orders[0]}..{diagram.orders[-1]}; physical: stable "
        f"over {rule.min_count} orders, EMAC >= {rule.emac_min}; chosen order {pm.order}",
        f"correction: {len(sensors)} sensors, {len(sub)} of {pm.indices.size} modes coupled"
        + ("" if not attempts else f" ({len(attempts)} larger subset(s) refused)"),
        *physical_xi,
    )
