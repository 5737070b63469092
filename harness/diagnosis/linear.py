"""The linear model a diagnosis starts from: ERA -> CBSI -> correction (Alvin, Peterson &
Park 1997) of the experiment's tests, as a second-order :class:`ModalModel`."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

import identification as idn
from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.data.experiment import Experiment
from harness.pipeline.markov import Periodic

from .large import split_groups
from .model import ModalModel


def initial_model(exp: Experiment, order: int | None, periodic: Periodic | None = None, *,
                  config: DiagnosisConfig = DEFAULT) -> ModalModel:
    """Second-order model the diagnosis starts from.

    With ``order`` (or a periodic record): the ``p`` underdamped ERA modes at that order
    with the largest pulse amplitude |c| |b| (:func:`_strongest_modes`, the start before
    issue 14). Without (pulse records): that start is checked against
    :func:`stable_start` (a short stabilization route, split poles merged, checked stable
    and physical); where the two differ (:func:`same_modes`: a split pole, a dropped or a
    non-physical mode), the stabilization start, unless its prediction of the record, as
    identified, has a weighted SSE over ``config.start_sse_ratio`` times the other's.
    Before both: a structure with more modes than that start can hold starts from every
    mode the identification finds (:func:`every_mode_start`).
    """
    return initial_starts(exp, order, periodic, config=config)[0]


@dataclass(frozen=True)
class PulseStarts:
    """The two starts of a pulse record, where their modes differ (:func:`same_modes`):
    the strongest-p one (:func:`_strongest_modes`) and the stabilization one
    (:func:`stable_start`)."""

    strongest: ModalModel
    stable: ModalModel

    def other(self, chosen: ModalModel) -> ModalModel | None:
        """The start ``chosen`` is not (the stabilization start where ``chosen`` has the
        strongest-p start's frequencies and Xi, else the strongest-p start), or None where
        it is not physical."""
        same = (chosen.n == self.strongest.n
                and np.array_equal(chosen.omega2, self.strongest.omega2)
                and np.array_equal(chosen.Xi, self.strongest.Xi))
        other = self.stable if same else self.strongest
        return None if _unstable(other) else other


def initial_starts(exp: Experiment, order: int | None, periodic: Periodic | None = None, *,
                   config: DiagnosisConfig = DEFAULT) -> tuple[ModalModel, PulseStarts | None]:
    """(:func:`initial_model`'s start, both pulse starts where it chose between two that
    differ, else None): the diagnosis fits from the other one
    (:meth:`PulseStarts.other`, what :func:`alternative_start` returns) when the fit from
    the first bends a mode, without identifying the record again."""
    if order is None and periodic is None:
        every = every_mode_start(exp, config=config)
        if every is not None:
            return every, None
    strongest = _strongest_modes(exp, order, periodic, config)
    if order is not None or periodic is not None:
        return strongest, None
    start = stable_start(exp, config=config).model
    # where the two agree mode for mode the strongest-p start is kept: the figures measured
    # with it stay (the README's bias + delay example converges from it to a delay of
    # 0.0292 s for 0.03; from the stabilization start, to 0.0273)
    if same_modes(strongest, start, config.start_freq_tol):
        return strongest, None
    # where they differ, the stabilization start, unless it predicts the record as
    # identified far worse (config.start_sse_ratio): a split pole predicts a nonlinear
    # record better than the one mode it stands for (dry friction on the chain: weighted
    # SSE 54.9 against 64.7), so the better prediction is no test; but dry friction on the
    # 3-DOF moves its heavily damped poles with the order, the stabilization start's
    # correction fails, and it predicts 40x worse (527 against 13)
    chosen = (start if _start_sse(exp, start) <= config.start_sse_ratio * _start_sse(exp, strongest)
              else strongest)
    pulse = all(t.excitation == "pulse" for t in exp.tests)
    return chosen, PulseStarts(strongest, start) if pulse else None


def alternative_start(exp: Experiment, chosen: ModalModel, *,
                      config: DiagnosisConfig = DEFAULT) -> ModalModel | None:
    """The pulse start :func:`initial_model` did not choose (the strongest-p or the
    stabilization start), or None where the two have the same modes
    (:func:`same_modes`), the other is not physical, or the record is not one
    :func:`initial_model` checks both starts on (pulse tests, no ``order``; a structure
    that takes :func:`every_mode_start`). The diagnosis has both starts from
    :func:`initial_starts` and takes it from there (:meth:`PulseStarts.other`); this
    makes them again.

    Why: where the starts differ, neither their predictions as identified nor their fits'
    SSEs say which start the output-error fit converges from. Dry friction at q2 of the
    3-DOF (force 0.005, 1 % noise, pulses of 1 and 3): the stabilization start predicts the
    record 2.4-14x worse (its poles are those of the friction-distorted amplitude-1 test,
    0.285 and 0.370 Hz for 0.252 and 0.336), so the strongest-p start is kept, though it
    lacks the weak 0.75 Hz mode (a 0.42 Hz pole the friction makes outranks it); its fit
    must move a mode from 0.42 to 0.75 Hz, and on one seed of eight it bent a mode instead
    (0.07 Hz, damping ratio 8.3; SSE 62.9), where the stabilization start's fit reached
    the minimum every other seed reached (SSE 24.6). The diagnosis fits from this start
    when the first fit bends a mode (:func:`harness.diagnosis.search.diagnose`).
    """
    if any(t.excitation != "pulse" for t in exp.tests):
        return None
    if every_mode_start(exp, config=config) is not None:
        return None
    strongest = _strongest_modes(exp, None, None, config)
    try:
        start = stable_start(exp, config=config).model
    except ValueError:
        return None
    if same_modes(strongest, start, config.start_freq_tol):
        return None
    return PulseStarts(strongest, start).other(chosen)


def every_mode_start(exp: Experiment, *, config: DiagnosisConfig = DEFAULT
                     ) -> ModalModel | None:
    """Every mode of the identification's stabilization route
    (:func:`harness.pipeline.identify.identify`) as a second-order model (CBSI; the
    correction when it is a damping matrix), or None where the pulse start
    (:func:`stable_start`) can hold them all: when the route finds at most ``p +
    config.start_extra_modes`` modes, or the record is not one of displacement pulse tests
    (the large linear fit, :mod:`harness.diagnosis.large`, reads those only), or the
    identification fails.

    Why: the planar truss (36 modes, 18 outputs) keeps at most 24 modes in the pulse start,
    and the modes it lacks carry NRMSE 0.14-0.26 of a clean pulse response
    (``docs/studies/truss_missing_modes.py``); the route finds all 36 at 1 % noise. Modes that
    are not physical after CBSI (omega2 <= 0 or damping ratio >= 1) are dropped, as in
    :func:`stable_start`. The 3-DOF and the chain never take this start (their route finds
    no more modes than outputs).
    """
    from harness.pipeline.identify import identify

    from .large import vp_fit
    from .records import pulse_data

    p = len(exp.outputs)
    if exp.output_quantity != "displacement" or not all(t.excitation == "pulse"
                                                        for t in exp.tests):
        return None
    try:
        idf = identify(exp, n_boot=0)
    except (ValueError, idn.IdentificationError, np.linalg.LinAlgError):
        return None
    modes = idf.modes
    if modes.n_modes <= p + config.start_extra_modes:
        return None
    try:
        d = pulse_data(exp)
    except ValueError:
        return None
    modes = _add_weak_modes(exp, d, modes, idf.all_modes, config, vp_fit)
    while modes.n_modes > p + config.start_extra_modes:
        try:
            mm = second_order(exp, modes, damping_matrix=True)
        except ValueError:
            return None
        zeta = np.diag(mm.Xi) / (2 * np.sqrt(np.abs(mm.omega2)) + 1e-300)
        bad = np.flatnonzero((mm.omega2 <= 0) | ~((zeta > 0) & (zeta < 1)))
        if bad.size == 0:
            return mm
        # CBSI orders its modes as the complex modes are ordered
        modes = modes.subset(np.delete(np.arange(modes.n_modes), int(bad[0])))
    return None


def _add_weak_modes(exp: Experiment, d, stable: idn.ComplexModes, era: idn.ComplexModes,
                    config: DiagnosisConfig, vp_fit) -> idn.ComplexModes:
    """``stable`` with the poles of ``era`` (the identification's ERA at its chosen order)
    that did not stand over the orders but are physical and needed: underdamped (damping
    ratio below the route's ``ZETA_MAX``), driven at the driving point (reciprocity:
    :func:`_driving_point_ratio` >= ``config.start_min_drive``), of pulse amplitude at least
    ``config.start_min_weight`` of the largest, and lowering the BIC of the record's
    complex-mode fit (residues by least squares, :func:`harness.diagnosis.large.vp_fit`
    with the poles held) by more than ``config.bic_margin``; strongest first.

    Why: at 2 % noise the truss' 65.6 Hz mode (damping ratio 0.015) stood at ERA's order
    104 but not over the orders; without it the clean record's residual kept 6 % of its
    energy in that mode and failed the whiteness test.
    """
    from harness.pipeline.identify import ZETA_MAX

    zeta = era.damping_ratio
    near = np.array([np.min(np.abs(np.abs(stable.lam) - abs(x)) / abs(x)) for x in era.lam])
    w = np.linalg.norm(era.c, axis=0) * np.linalg.norm(era.b, axis=1)
    drive = _driving_point_ratio(exp, era)
    ok = ((near > config.firm_freq_tol) & (zeta > 0) & (zeta < ZETA_MAX)
          & (drive >= config.start_min_drive) & (w >= config.start_min_weight * np.max(w)))
    if not ok.any():
        return stable
    n_obs = d.y.size
    per_mode = 2 + 2 * d.y.shape[-1] * d.u.shape[-1]  # a pole and its complex residues
    lam = np.asarray(stable.lam)
    sse = vp_fit(d.y, d.u, d.weight, d.dt, lam, max_iter=0)[2]
    added = []
    for i in np.flatnonzero(ok)[np.argsort(-w[ok])]:
        trial = np.append(lam, era.lam[i])
        sse_try = vp_fit(d.y, d.u, d.weight, d.dt, trial, max_iter=0)[2]
        if n_obs * np.log(sse_try / sse) + per_mode * np.log(n_obs) < -config.bic_margin:
            lam, sse = trial, sse_try
            added.append(int(i))
    if not added:
        return stable
    both = idn.ComplexModes(lam=np.concatenate([stable.lam, era.lam[added]]),
                            b=np.vstack([stable.b, era.b[added]]),
                            c=np.hstack([stable.c, era.c[:, added]]), d=stable.d,
                            excluded=stable.excluded)
    return both.subset(np.argsort(np.abs(both.lam)))


def _start_sse(exp: Experiment, mm: ModalModel) -> float:
    """Weighted SSE of the pulse record's prediction by ``mm`` as it stands (inf when it
    cannot be simulated)."""
    from .fit import evaluate
    from .records import pulse_data

    if _unstable(mm):
        return float("inf")
    try:
        with np.errstate(all="ignore"):
            sse = evaluate(pulse_data(exp), mm, ()).sse
    except (ValueError, np.linalg.LinAlgError):
        return float("inf")
    return sse if np.isfinite(sse) else float("inf")


def _unstable(mm: ModalModel) -> bool:
    """A mode with omega2 <= 0 or a damping ratio outside (0, 1)."""
    zeta = np.diag(mm.Xi) / (2 * np.sqrt(np.abs(mm.omega2)) + 1e-300)
    return bool(np.any(mm.omega2 <= 0) or not np.all((zeta > 0) & (zeta < 1)))


def same_modes(a: ModalModel, b: ModalModel, rtol: float) -> bool:
    """``a`` and ``b`` have as many modes, each physical (omega2 > 0, damping ratio in
    (0, 1)) and at the same frequency within ``rtol`` (sorted)."""
    if a.n != b.n or _unstable(a) or _unstable(b):
        return False
    fa, fb = np.sort(np.sqrt(a.omega2)), np.sort(np.sqrt(b.omega2))
    return bool(np.all(np.abs(fa / fb - 1) <= rtol))


def _strongest_modes(exp: Experiment, order: int | None, periodic: Periodic | None,
                     config: DiagnosisConfig) -> ModalModel:
    """The ``p`` ERA modes at ``order`` (default ``2 p + config.era_extra_states``) with the
    largest |c| |b|, as a second-order model.

    ERA is asked for ``config.era_extra_states`` states more than two per output so that
    record-wide artifacts (a bias is a real pole at z = 1, a drift a double one) do not crowd
    out a structural mode; the amplitude is the initial pulse-response amplitude, not its
    energy: a lightly damped, lightly excited extra mode has a large energy but a small
    amplitude, and it is the one the model should lack.
    """
    from harness.pipeline.identify import identify

    p = len(exp.outputs)
    idf = identify(exp, order=order or 2 * p + config.era_extra_states, emac_min=0.0,
                   periodic=periodic, n_boot=0)
    modes = idf.modes
    weight = np.linalg.norm(modes.c, axis=0) * np.linalg.norm(modes.b, axis=1)
    return second_order(exp, modes.subset(np.sort(np.argsort(-weight)[:p])))


def second_order(exp: Experiment, modes: idn.ComplexModes, *,
                 damping_matrix: bool = False) -> ModalModel:
    """CBSI -> correction (Alvin, Peterson & Park 1997) of displacement ``modes`` as a
    :class:`ModalModel`; the CBSI model (diagonal Xi) when the correction fails, or, with
    ``damping_matrix``, when its Xi is not positive semi-definite."""
    from harness.pipeline.identify import collocated_indices

    colloc = collocated_indices(exp)
    if not colloc:
        raise ValueError("diagnose needs at least one collocated input/output pair")
    try:
        cb = idn.cbsi(modes, collocated=colloc)
    except idn.IdentificationError as exc:
        raise ValueError(f"no linear model: CBSI failed: {exc}") from exc
    try:
        cm = idn.correct(cb)
        Xi, phi_y, phi_u = cm.Xi, cm.phi_y, cm.phi_u  # correct() returns Xi symmetric
        omega2 = cm.omega2
        if damping_matrix and np.linalg.eigvalsh(Xi)[0] < 0:
            raise idn.IdentificationError("the corrected Xi is not a damping matrix")
    except idn.IdentificationError:
        # an effect can distort the modes past a physical correction; the CBSI model
        # (diagonal Xi) is still a fair start for the output-error fit
        omega2, Xi, phi_y, phi_u = cb.omega2, np.diag(cb.xi), cb.phi_y, cb.phi_u
    # Xi stays full with more modes than sensors: the 4-DOF chain sensed at two outputs
    # fits to its noise floor with it (NRMSE 0.0098 at 0.0097), not with Xi diagonal (0.019)
    return ModalModel(np.asarray(omega2, float), np.asarray(Xi, float),
                      np.real(np.asarray(phi_y, float)), np.real(np.asarray(phi_u, float)))


@dataclass(frozen=True)
class StableStart:
    """The start of a pulse diagnosis and how it was chosen.

    Attributes
    ----------
    model : the second-order model.
    frequency_hz : (n,) the kept poles' natural frequencies |lam| / 2 pi (measured
        quantity, before CBSI).
    merged : (frequency kept, frequency merged into it) of the split poles, Hz.
    dropped : (frequency, reason) of the poles left out after merging.
    orders : the ERA orders of the stabilization route.
    """

    model: ModalModel
    frequency_hz: np.ndarray
    merged: tuple[tuple[float, float], ...]
    dropped: tuple[tuple[float, str], ...]
    orders: tuple[int, ...]


def _merged_poles(level, config: DiagnosisConfig):
    """(modes, weights, merged pairs) of one stabilization order: its underdamped poles
    (0 < zeta < ``ZETA_MAX``), each pole within ``config.split_tol`` in frequency of a
    stronger one whose output shape it shares (MAC >= ``config.split_mac``) merged into it.

    A nonlinearity splits a mode into poles of nearby frequency and one shape (dry friction
    on the chain: 5.08 and 5.62 Hz for 5.53); merged, the pole is their amplitude-weighted
    mean (5.55 Hz) and the weight their sum, so the split mode no longer takes two places
    and pushes a real mode out of the model."""
    from harness.pipeline.identify import ZETA_MAX

    md = level.modes
    zeta = md.damping_ratio
    ok = np.flatnonzero((zeta > 0) & (zeta < ZETA_MAX))
    w = np.linalg.norm(md.c, axis=0) * np.linalg.norm(md.b, axis=1)
    groups = split_groups(np.abs(md.lam), md.c, w, ok, config.split_tol, config.split_mac)
    lam = np.array([np.sum(w[g] * md.lam[g]) / np.sum(w[g]) for g in groups], complex)
    head = [g[0] for g in groups]
    gain = np.array([np.sum(w[g]) / w[g[0]] for g in groups])
    modes = idn.ComplexModes(lam=lam, b=md.b[head] * gain[:, None], c=md.c[:, head], d=md.d,
                             excluded=md.excluded)
    pairs = tuple((float(abs(md.lam[g[0]]) / (2 * np.pi)), float(abs(md.lam[k]) / (2 * np.pi)))
                  for g in groups for k in g[1:])
    return modes, np.array([np.sum(w[g]) for g in groups]), pairs


def _driving_point_ratio(exp: Experiment, modes: idn.ComplexModes) -> np.ndarray:
    """(n,) per mode, the largest over collocated pairs of |residue at the pair| / max over
    outputs of |residue for that input| (1 for a mode strongest at its driving point)."""
    from harness.pipeline.identify import collocated_indices

    r = np.abs(modes.c[:, :, None] * modes.b[None, :, :])  # (p, n, m)
    out = np.zeros(modes.n_modes)
    for i, j in collocated_indices(exp).items():
        out = np.maximum(out, r[j, :, i] / (np.max(r[:, :, i], axis=0) + 1e-300))
    return out


def _amplitude_markov(exp: Experiment) -> np.ndarray:
    """(N, p, m) Markov parameters with every pulse test weighted alike: the mean of the
    tests' responses per unit pulse, input by input. The least-squares combination
    (``sum a y / sum a^2``) weights a test by its amplitude squared (9:1 for pulses of 3 and
    1), so the test a nonlinearity distorts most (the strongest, for a hardening spring)
    would shape the start alone."""
    from harness.pipeline.markov import pulse_amplitude

    m = len(exp.inputs)
    acc = None
    count = np.zeros(m)
    for k, t in enumerate(exp.tests):
        j = exp.inputs.index(t.input)
        a = pulse_amplitude(t.u, j, f"test {k} ({t.topic})")
        if acc is None:
            acc = np.zeros((t.y.shape[0], t.y.shape[1], m))
        acc[:, :, j] += t.y / a
        count[j] += 1
    if acc is None or np.any(count == 0):
        raise ValueError("every input needs at least one pulse test")
    return acc / count


def stable_start(exp: Experiment, *, config: DiagnosisConfig = DEFAULT) -> StableStart:
    """The linear start of a pulse diagnosis, one the nonlinearity cannot bend (issue 14
    item 0): the modes that stand in a short stabilization route, not the ``p`` strongest
    poles of one ERA order.

    1. Markov parameters with every test weighted alike (:func:`_amplitude_markov`).
    2. ERA at ``config.start_orders`` orders above ``2 p + config.era_extra_states`` (one
       SVD, :func:`identification.stabilization`); at each, the split poles of one mode
       merged (:func:`_merged_poles`).
    3. Of the poles of the highest order whose amplitude |c| |b| is at least
       ``config.start_min_weight`` of the largest, every firm one (within
       ``config.firm_freq_tol`` in frequency and ``config.firm_damp_tol`` in damping at
       every lower order) is kept, up to ``p + config.start_extra_modes``: more modes than
       sensors are allowed (the 4-DOF chain sensed at q2 and q4: all four modes, within
       0.4 %; one per sensor: the lowest two). Up to ``p`` modes,
       the strongest of those that stand within ``config.start_freq_tol`` at a lower order
       are added, then the strongest others (a nonlinear record moves its poles with the
       order; the start before kept the ``p`` strongest of one order).
       Before that, a pole whose driving-point residue is below ``config.start_min_drive``
       of its largest is dropped (:func:`_driving_point_ratio`: not physical).
    4. CBSI and the correction; a mode that is not physical (omega2 <= 0 or damping ratio
       >= 1) is dropped and the rest identified again.

    Measured (chain of 4, dry friction at q1, 1 % noise): the strongest-4 start had 5.08
    and 5.62 Hz (one mode split) and lacked the 29.9 Hz mode.
    """
    from harness.pipeline.markov import markov_estimate
    from identification.stabilization import stabilization

    p = len(exp.outputs)
    markov = (_amplitude_markov(exp) if all(t.excitation == "pulse" for t in exp.tests)
              else markov_estimate(exp).markov)
    base = 2 * p + config.era_extra_states
    orders = [base + 4 * k for k in range(config.start_orders)]
    diagram = stabilization(markov, exp.dt, orders)
    levels = [_merged_poles(lv, config) for lv in diagram.levels]
    # the highest order holds every pole the lower ones do, and the weak modes they miss
    modes, weight, merged = levels[-1]
    f = np.abs(modes.lam)
    dropped: list[tuple[float, str]] = []
    drive = _driving_point_ratio(exp, modes)
    firm, stable, shaky = [], [], []
    for i in np.argsort(-weight):
        f_hz = float(f[i] / (2 * np.pi))
        if weight[i] < config.start_min_weight * np.max(weight):
            dropped.append((f_hz, f"amplitude {weight[i] / np.max(weight):.2g} of the largest"))
            continue
        if drive[i] < config.start_min_drive:
            # reciprocity: a mode is driven through its shape at the driving point, so its
            # residue there is |phi_drive| / max |phi| of its largest; a mode seen elsewhere
            # only (the 3-DOF's injected 2 Hz mode: 0.006; its weakest real one: 0.11) is
            # not a mode of this structure
            dropped.append((f_hz, f"not physical: its driving-point residue is "
                                  f"{drive[i]:.2g} of its largest"))
            continue
        near = [int(np.argmin(np.abs(np.abs(o[0].lam) - f[i]))) for o in levels[:-1]]
        df = [abs(abs(o[0].lam[j]) - f[i]) / f[i] for o, j in zip(levels[:-1], near,
                                                                  strict=True)]
        dz = [abs(o[0].damping_ratio[j] / modes.damping_ratio[i] - 1)
              for o, j in zip(levels[:-1], near, strict=True)]
        if max(df) <= config.firm_freq_tol and max(dz) <= config.firm_damp_tol:
            firm.append(int(i))
        elif min(df) <= config.start_freq_tol:
            stable.append(int(i))
        else:
            shaky.append(int(i))
    # every firm pole (the same at every order: more modes than sensors allowed), then up
    # to p the strongest of those that stand at a lower order, then of the others
    ranked = firm[: p + config.start_extra_modes]
    ranked += (firm[len(ranked):] + stable + shaky)[: max(p - len(ranked), 0)]
    keep = sorted(ranked)
    dropped += [(float(f[i] / (2 * np.pi)), "beyond the modes kept" if i in firm
                 else "not stable over the orders")
                for i in firm + stable + shaky if i not in ranked]
    if not keep:
        raise ValueError("no linear model: no mode stands over the ERA orders of the start")
    chosen = modes.subset(np.array(keep))
    if exp.output_quantity != "displacement":
        chosen = idn.to_displacement(chosen, exp.output_quantity)
    while True:
        mm = second_order(exp, chosen, damping_matrix=True)
        w = np.sqrt(np.abs(mm.omega2))
        zeta = np.diag(mm.Xi) / (2 * w + 1e-300)
        bad = np.flatnonzero((mm.omega2 <= 0) | ~(zeta < 1))
        if bad.size == 0 or chosen.n_modes == 1:
            break
        # CBSI orders its modes as the complex modes are ordered
        i = int(bad[0])
        dropped.append((float(abs(chosen.lam[i]) / (2 * np.pi)), "not physical"))
        chosen = chosen.subset(np.delete(np.arange(chosen.n_modes), i))
    return StableStart(mm, np.abs(chosen.lam) / (2 * np.pi), merged, tuple(dropped),
                       tuple(orders))


def periodic_linear_modes(exp: Experiment, periodic: Periodic):
    """(CBSI model, corrected model or None) of the physical modes of a periodic record.

    The one call to the periodic identification route
    (:func:`harness.pipeline.periodic.identify_periodic`, the one ``measured`` uses too).
    """
    from harness.pipeline.periodic import identify_periodic

    res = identify_periodic(exp, periodic)
    return res.cbsi, res.corrected


def periodic_model(exp: Experiment, periodic: Periodic, order: int | None = None, *,
                   config: DiagnosisConfig = DEFAULT) -> tuple[ModalModel, tuple[str, ...]]:
    """The periodic route's physical modes (or, with ``order``, every mode of ERA at that
    order) as a second-order model, with a note saying which: the corrected one when its Xi
    is a damping matrix (positive semi-definite), else the CBSI one (diagonal Xi)."""
    p, m = len(exp.outputs), len(exp.inputs)
    residual = np.zeros((p, m, 2)) if periodic.band_hz is not None else None
    if order is not None:
        mm = replace(initial_model(exp, order, periodic, config=config), residual=residual)
        return mm, (f"linear model: the {mm.n} strongest modes of ERA at order {order} "
                    "(Markov parameters by the FRF route)",)
    cb, cm = periodic_linear_modes(exp, periodic)
    phys = (cm is not None and len(cm.omega2) == len(cb.omega2)
            and np.linalg.eigvalsh(cm.Xi)[0] >= 0)
    if phys:
        mm = ModalModel(np.asarray(cm.omega2, float), np.asarray(cm.Xi, float),
                        np.real(cm.phi_y), np.real(cm.phi_u), residual)
    else:
        mm = ModalModel(np.asarray(cb.omega2, float), np.diag(cb.xi), np.real(cb.phi_y),
                        np.real(cb.phi_u), residual, xi_diagonal=len(cb.omega2) > p)
    f_hz = np.sqrt(mm.omega2) / (2 * np.pi)
    note = (f"linear model: {mm.n} physical modes of the periodic study "
            f"({', '.join(f'{f:.3f}' for f in np.sort(f_hz))} Hz), "
            + ("corrected Xi" if phys else "CBSI (diagonal) Xi: the correction was not "
               "a damping matrix" + (", Xi held diagonal (more modes than sensors)"
                                     if mm.xi_diagonal else ""))
            + ("; with out-of-band residual terms (mass line, static flexibility)"
               if residual is not None else ""))
    return mm, (note,)


__all__ = ["PulseStarts", "StableStart", "alternative_start", "every_mode_start",
           "initial_model", "initial_starts", "periodic_linear_modes", "periodic_model",
           "same_modes", "second_order", "stable_start"]
