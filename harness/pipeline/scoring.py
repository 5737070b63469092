"""Scores of an identification against the truth record (the only reader of the truth).

Identified and exact modes are paired by MAC at the sensors and frequency (an assignment
problem), separately for the CBSI and the corrected modes; exact modes left without a
partner, and identified modes that match no exact mode, are listed as unpaired.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

import identification as idn
from harness.config.pipeline import MPC_COMPLEX, PIPELINE
from harness.data.experiment import Experiment, TruthRecord
from harness.pipeline.identify import Identification
from scenes.truth import compute_truth

#: A pair needs at least this MAC ... (:class:`harness.config.pipeline.ScoringThresholds`)
PAIR_MAC_MIN = PIPELINE.scoring.pair_mac_min
#: ... and natural frequencies within this relative distance.
PAIR_FREQ_TOL = PIPELINE.scoring.pair_freq_tol


@dataclass(frozen=True)
class ExactModes:
    """Exact normal and complex modes at the sensors, ordered by undamped frequency."""

    omega2: np.ndarray  # (n,)
    phi_s: np.ndarray  # (p, n) mass-normalized shapes at the sensors
    Xi: np.ndarray  # (n, n)
    zeta_complex: np.ndarray  # (n,) damping ratio of the complex mode of each normal mode
    mpc: np.ndarray  # (n,) MPC of that complex mode at the sensors
    pole_hz: np.ndarray | None = None  # (n,) |lambda| / 2 pi of that complex mode, Hz


def exact_modes(truth: TruthRecord) -> ExactModes:
    """Exact modes from a truth record's M, D, K and sensor selection H (two
    eigenproblems). A caller scoring several identifications of one truth (a sweep trial
    and its alternative corrections) computes them once and passes them on
    (``score_typed(..., exact=)``)."""
    sensors = tuple(int(i) for i in np.argmax(np.abs(truth.H), axis=1))
    t = compute_truth(truth.M, truth.D, truth.K, sensors)
    phi_s = truth.H @ t.phi
    # The complex mode that belongs to each normal mode: the best MAC over all DOFs.
    m = idn.mac(t.phi, t.psi)
    cols, rows = linear_sum_assignment(-m.T)
    owner = np.empty(t.phi.shape[1], dtype=int)
    owner[rows] = cols
    return ExactModes(t.omega2, phi_s, t.Xi, t.damping_ratios[owner], t.mpc[owner],
                      t.frequencies_hz[owner])


def pair_modes(shapes: np.ndarray, freqs: np.ndarray, exact: ExactModes) -> dict[int, int]:
    """{exact index: identified index} by MAC and frequency (Hungarian assignment)."""
    if shapes.shape[1] == 0:
        return {}
    m = idn.mac(exact.phi_s, shapes)
    f_exact = np.sqrt(exact.omega2)
    rel = np.abs(freqs[None, :] / f_exact[:, None] - 1.0)
    cost = (1.0 - m) + rel
    rows, cols = linear_sum_assignment(cost)
    return {
        int(e): int(k)
        for e, k in zip(rows, cols, strict=True)
        if m[e, k] >= PAIR_MAC_MIN and rel[e, k] <= PAIR_FREQ_TOL
    }


def _aligned_signs(shapes: np.ndarray, reference: np.ndarray) -> np.ndarray:
    s = np.sign(np.sum(shapes * reference, axis=0))
    return np.where(s == 0, 1.0, s)


def _rel_fro(est: np.ndarray, ref: np.ndarray) -> float:
    den = np.linalg.norm(ref)
    return float(np.linalg.norm(est - ref) / den) if den > 0 else float("nan")


def _offdiag(a: np.ndarray) -> np.ndarray:
    return a - np.diag(np.diag(a))


def _clean(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _pair(bounds: tuple[float, float] | None) -> list[float] | None:
    """``[lo, hi]`` for the JSON, None where the interval is unknown."""
    if bounds is None or any(_clean(b) is None for b in bounds):
        return None
    return [float(bounds[0]), float(bounds[1])]


def _tuple(bounds) -> tuple[float, float] | None:
    return None if bounds is None else (bounds[0], bounds[1])


def _matrix(a: np.ndarray | None) -> list[list[float | None]] | None:
    return None if a is None else [[_clean(float(x)) for x in row] for row in a]


# --------------------------------------------------------------------------- typed scores

METHODS = ("standard", "cbsi", "corrected")


@dataclass(frozen=True)
class ModeScore:
    """One paired exact mode (``scores["modes"][i]``; see :func:`score` for the meaning).

    Frequencies in Hz of the undamped normal mode; ``zeta_*`` of the complex mode; ``mpc``
    of the identified mode and ``mpc_exact`` of the exact one, at the sensors; MAC against
    the exact normal mode at the sensors (``mac_corrected`` None when the correction
    failed or its mode did not pair).
    """

    exact: int
    freq_exact_hz: float
    freq_identified_hz: float
    freq_cbsi_hz: float
    zeta_exact: float
    zeta_identified: float
    mpc: float
    mpc_exact: float | None
    mac_standard: float
    mac_cbsi: float
    mac_corrected: float | None
    freq_ci90: tuple[float, float] | None = None
    zeta_ci90: tuple[float, float] | None = None
    method: str | None = None
    mac_reported: float | None = None
    #: |lambda| / 2 pi of the exact complex mode, Hz, and which frequency ``freq_ci90``
    #: bounds: "normal_mode" (a corrected mode's sqrt(Om2), like ``freq_exact_hz``) or
    #: "pole" (a CBSI or standard mode's |lambda|, like ``freq_exact_pole_hz``)
    freq_exact_pole_hz: float | None = None
    freq_ci90_of: str | None = None

    def mac(self, method: str) -> float | None:
        """The MAC of ``method`` ("standard", "cbsi" or "corrected")."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        return getattr(self, f"mac_{method}")

    def is_low_mpc(self, threshold: float = MPC_COMPLEX) -> bool:
        """Whether the exact mode is complex (MPC below ``threshold``): a property of the
        structure, so the set does not move with the noise (the identified MPC where an
        old record lacks the exact one)."""
        mpc = self.mpc if self.mpc_exact is None else self.mpc_exact
        return mpc is not None and mpc < threshold

    def to_dict(self) -> dict:
        d = {"exact": self.exact,
             "freq_hz": {"exact": self.freq_exact_hz, "identified": self.freq_identified_hz,
                         "cbsi": self.freq_cbsi_hz, "ci90": _pair(self.freq_ci90),
                         "exact_pole": self.freq_exact_pole_hz, "ci90_of": self.freq_ci90_of},
             "zeta": {"exact": self.zeta_exact, "identified": self.zeta_identified,
                      "ci90": _pair(self.zeta_ci90)},
             "mpc": self.mpc}
        if self.mpc_exact is not None:
            d["mpc_exact"] = self.mpc_exact
        d["mac"] = {"standard": self.mac_standard, "cbsi": self.mac_cbsi,
                    "corrected": self.mac_corrected, "reported": self.mac_reported}
        d["method"] = self.method
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> ModeScore:
        f, z, m = d["freq_hz"], d["zeta"], d["mac"]
        return cls(int(d["exact"]), f["exact"], f["identified"], f["cbsi"], z["exact"],
                   z["identified"], d["mpc"], d.get("mpc_exact"), m["standard"], m["cbsi"],
                   m.get("corrected"), _tuple(f.get("ci90")), _tuple(z.get("ci90")),
                   d.get("method"), m.get("reported"), f.get("exact_pole"), f.get("ci90_of"))


@dataclass(frozen=True)
class MethodErrors:
    """A relative Frobenius error of the modal damping matrix per method (None: undefined)."""

    cbsi: float | None
    corrected: float | None

    def to_dict(self) -> dict:
        return {"cbsi": self.cbsi, "corrected": self.corrected}

    @classmethod
    def from_dict(cls, d: Mapping | None) -> MethodErrors:
        d = d or {}
        return cls(d.get("cbsi"), d.get("corrected"))


@dataclass(frozen=True)
class Residuals:
    """The correction's residuals: Eq. 22 (theta_y, theta_u), Eq. 29 (consistency), the
    case it solved and the definiteness of the corrected K, M, D."""

    theta_y: float
    theta_u: float
    consistency: float
    case: str
    k_positive_definite: bool
    m_positive_definite: bool
    d_positive_semidefinite: bool

    def to_dict(self) -> dict:
        return {"theta_y": self.theta_y, "theta_u": self.theta_u,
                "consistency": self.consistency, "case": self.case,
                "k_positive_definite": self.k_positive_definite,
                "m_positive_definite": self.m_positive_definite,
                "d_positive_semidefinite": self.d_positive_semidefinite}

    @classmethod
    def from_dict(cls, d: Mapping | None) -> Residuals | None:
        return None if d is None else cls(**{k: d[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class Unpaired:
    """A mode left without a partner: an exact one (``exact`` set) or an identified one
    (``identified`` set, a CBSI mode index), with its frequency in Hz."""

    freq_hz: float
    exact: int | None = None
    identified: int | None = None

    def to_dict(self) -> dict:
        if self.exact is not None:
            return {"exact": self.exact, "freq_hz": self.freq_hz}
        return {"identified": self.identified, "freq_hz": self.freq_hz}

    @classmethod
    def from_dict(cls, d: Mapping) -> Unpaired:
        return cls(d["freq_hz"], d.get("exact"), d.get("identified"))


@dataclass(frozen=True)
class Scores:
    """The scores of one identification; :meth:`to_dict` is the pinned ``scores.json``
    layout (same keys, same order, same values) and ``extra`` holds keys a caller added
    after scoring (``seed``, ``wall_time_s``), kept at the end in their order."""

    scene: str
    noise: float
    modes: tuple[ModeScore, ...]
    xi_error: MethodErrors
    xi_error_offdiag: MethodErrors
    xi_error_subset: MethodErrors
    residuals: Residuals | None
    unpaired: tuple[Unpaired, ...]
    n_identified: int
    n_exact: int
    era_order: int
    subset: tuple[int, ...]
    correction_error: str | None
    correction: Mapping | None = None
    xi_ci90: Mapping | None = None
    verdict: str | None = None
    verdict_reason: str | None = None
    extra: Mapping = field(default_factory=dict)

    def low_mpc_modes(self, threshold: float = MPC_COMPLEX) -> tuple[ModeScore, ...]:
        """The paired modes whose exact mode is complex (:meth:`ModeScore.is_low_mpc`)."""
        return tuple(m for m in self.modes if m.is_low_mpc(threshold))

    def by_exact(self) -> dict[int, ModeScore]:
        """The paired modes keyed by exact mode index."""
        return {m.exact: m for m in self.modes}

    @property
    def unpaired_exact(self) -> tuple[Unpaired, ...]:
        return tuple(u for u in self.unpaired if u.exact is not None)

    @property
    def unpaired_identified(self) -> tuple[Unpaired, ...]:
        return tuple(u for u in self.unpaired if u.exact is None)

    def to_dict(self) -> dict:
        """The ``scores.json`` dictionary."""
        return {
            "scene": self.scene, "noise": self.noise,
            "modes": [m.to_dict() for m in self.modes],
            "xi_error": self.xi_error.to_dict(),
            "xi_error_offdiag": self.xi_error_offdiag.to_dict(),
            "xi_error_subset": self.xi_error_subset.to_dict(),
            "residuals": None if self.residuals is None else self.residuals.to_dict(),
            "unpaired": [u.to_dict() for u in self.unpaired],
            "n_identified": self.n_identified, "n_exact": self.n_exact,
            "era_order": self.era_order, "subset": list(self.subset),
            "correction_error": self.correction_error,
            "correction": None if self.correction is None else dict(self.correction),
            "xi_ci90": None if self.xi_ci90 is None else dict(self.xi_ci90),
            "verdict": self.verdict, "verdict_reason": self.verdict_reason,
            **dict(self.extra),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Scores:
        """The typed view of a ``scores.json`` dictionary (unknown keys go to ``extra``)."""
        known = set(cls.__dataclass_fields__) - {"extra"}
        return cls(
            scene=d.get("scene", "unknown"), noise=d.get("noise", 0.0),
            modes=tuple(ModeScore.from_dict(m) for m in d.get("modes", [])),
            xi_error=MethodErrors.from_dict(d.get("xi_error")),
            xi_error_offdiag=MethodErrors.from_dict(d.get("xi_error_offdiag")),
            xi_error_subset=MethodErrors.from_dict(d.get("xi_error_subset")),
            residuals=Residuals.from_dict(d.get("residuals")),
            unpaired=tuple(Unpaired.from_dict(u) for u in d.get("unpaired", [])),
            n_identified=d.get("n_identified", 0), n_exact=d.get("n_exact", 0),
            era_order=d.get("era_order", 0), subset=tuple(d.get("subset", ())),
            correction_error=d.get("correction_error"), correction=d.get("correction"),
            xi_ci90=d.get("xi_ci90"), verdict=d.get("verdict"),
            verdict_reason=d.get("verdict_reason"),
            extra={k: v for k, v in d.items() if k not in known})


def score(ident: Identification, truth: TruthRecord, scene: str, noise: float) -> dict:
    """The scores dictionary (the pinned ``scores.json`` layout):
    ``score_typed(...).to_dict()``."""
    return score_typed(ident, truth, scene, noise).to_dict()


def score_typed(ident: Identification, truth: TruthRecord, scene: str,
                noise: float, exact: ExactModes | None = None) -> Scores:
    """The :class:`Scores` of an identification against the truth.

    Per paired exact mode: ``exact`` (index in the truth's undamped ordering),
    ``freq_hz`` {exact, identified (corrected, else CBSI), cbsi} of the undamped normal
    mode, ``zeta`` {exact, identified} of the complex mode, ``mpc`` (identified, at the
    sensors) and ``mpc_exact``, ``mac`` {standard, cbsi, corrected} against the exact
    normal mode at the sensors. Whole model: ``xi_error`` {cbsi, corrected} (relative
    Frobenius error of the modal damping matrix over the modes paired by both),
    ``xi_error_offdiag`` (the same for the off-diagonal part), ``xi_error_subset`` (the
    block of the modes the correction coupled), ``residuals`` of Eqs. 22 and 29,
    ``unpaired`` exact and identified modes. ``exact``: :func:`exact_modes` of ``truth``
    when the caller has them already.
    """
    ex = exact_modes(truth) if exact is None else exact
    cb, cm = ident.cbsi, ident.corrected
    f_cb = np.sqrt(cb.omega2)
    pairs_cb = pair_modes(cb.phi_y, f_cb, ex)
    pairs_cm = pair_modes(cm.phi_y, np.sqrt(cm.omega2), ex) if cm is not None else {}
    mac_std = idn.mac(ex.phi_s, ident.standard)
    mac_cb = idn.mac(ex.phi_s, cb.phi_y)
    mac_cm = idn.mac(ex.phi_s, cm.phi_y) if cm is not None else None
    trust = ident.trust
    iv = None if trust is None else trust.intervals
    mac_rep = None
    if trust is not None:
        mac_rep = idn.mac(ex.phi_s, trust.reported_shapes(ident.standard, cb, cm))
    modes = []
    coupled = {int(i) for i in ident.subset}
    for e in sorted(pairs_cb):
        k = pairs_cb[e]
        c = pairs_cm.get(e)
        method = None if trust is None else trust.methods[k]
        # the frequency reported: the corrected model's wherever it has the mode and passed
        # its gates (its uncoupled modes keep their CBSI values); else CBSI's |lambda|
        use_c = c is not None and (trust is None or trust.gate.accepted)
        f_id = math.sqrt(cm.omega2[c]) if use_c else f_cb[k]
        f_ci = z_ci = ci_of = None
        if iv is not None:
            # an uncoupled mode's corrected frequency is its CBSI |lambda|: the pole interval
            # (over every replicate, not only those whose correction succeeded)
            normal = use_c and k in coupled and iv.freq_c_hz_lo is not None
            f_ci = ((iv.freq_c_hz_lo[c], iv.freq_c_hz_hi[c]) if normal
                    else (iv.freq_hz_lo[k], iv.freq_hz_hi[k]))
            z_ci = (iv.zeta_lo[k], iv.zeta_hi[k])
            ci_of = "normal_mode" if normal else "pole"
        modes.append(ModeScore(
            exact=e, freq_exact_hz=math.sqrt(ex.omega2[e]) / (2 * math.pi),
            freq_identified_hz=f_id / (2 * math.pi), freq_cbsi_hz=f_cb[k] / (2 * math.pi),
            zeta_exact=float(ex.zeta_complex[e]),
            zeta_identified=float(ident.damping_ratios[k]),
            mpc=float(idn.mpc(ident.modes.c[:, k])), mpc_exact=float(ex.mpc[e]),
            mac_standard=float(mac_std[e, k]), mac_cbsi=float(mac_cb[e, k]),
            mac_corrected=_clean(float(mac_cm[e, c])) if c is not None else None,
            freq_ci90=f_ci, zeta_ci90=z_ci, method=method,
            mac_reported=None if mac_rep is None else float(mac_rep[e, k]),
            freq_exact_pole_hz=None if ex.pole_hz is None else float(ex.pole_hz[e]),
            freq_ci90_of=ci_of))
    both = [e for e in sorted(pairs_cb) if e in pairs_cm]
    xi_ref = ex.Xi[np.ix_(both, both)]
    xi_cb = np.diag(cb.xi[[pairs_cb[e] for e in both]])
    xi_err = {"cbsi": _rel_fro(xi_cb, xi_ref), "corrected": None}
    xi_off = {"cbsi": _rel_fro(_offdiag(xi_cb), _offdiag(xi_ref)), "corrected": None}
    if cm is not None and both:
        idx = [pairs_cm[e] for e in both]
        s = _aligned_signs(cm.phi_y[:, idx], ex.phi_s[:, both])
        xi_cm = cm.Xi[np.ix_(idx, idx)] * np.outer(s, s)
        xi_err["corrected"] = _rel_fro(xi_cm, xi_ref)
        xi_off["corrected"] = _rel_fro(_offdiag(xi_cm), _offdiag(xi_ref))
    # The block of the coupled modes alone: what the correction can change.
    sub_exact = [e for e in both if pairs_cb[e] in set(ident.subset)]
    xi_sub = {"cbsi": None, "corrected": None}
    if cm is not None and sub_exact:
        pos = [both.index(e) for e in sub_exact]
        ref_s = xi_ref[np.ix_(pos, pos)]
        xi_sub["cbsi"] = _rel_fro(xi_cb[np.ix_(pos, pos)], ref_s)
        xi_sub["corrected"] = _rel_fro(xi_cm[np.ix_(pos, pos)], ref_s)
    f_exact_hz = np.sqrt(ex.omega2) / (2 * np.pi)
    unpaired = [Unpaired(float(f_exact_hz[e]), exact=int(e))
                for e in range(ex.omega2.size) if e not in pairs_cb]
    unpaired += [Unpaired(float(f_cb[k] / (2 * np.pi)), identified=int(k))
                 for k in range(cb.n_modes) if k not in pairs_cb.values()]
    residuals = None
    if cm is not None:
        residuals = Residuals(cm.residual_theta_y, cm.residual_theta_u,
                              cm.residual_consistency, cm.case,
                              bool(cm.definiteness.k_positive_definite),
                              bool(cm.definiteness.m_positive_definite),
                              bool(cm.definiteness.d_positive_semidefinite))

    def errors(d: dict) -> MethodErrors:
        return MethodErrors(_clean(d["cbsi"]), _clean(d["corrected"]))

    return Scores(scene=scene, noise=float(noise), modes=tuple(modes),
                  xi_error=errors(xi_err), xi_error_offdiag=errors(xi_off),
                  xi_error_subset=errors(xi_sub), residuals=residuals,
                  unpaired=tuple(unpaired), n_identified=int(cb.n_modes),
                  n_exact=int(ex.omega2.size), era_order=int(ident.era.order),
                  subset=tuple(ident.subset), correction_error=ident.correction_error,
                  **trust_scores(ident))


def trust_scores(ident: Identification) -> dict:
    """The truth-free keys of issue 11 (``correction``, ``xi_ci90``, ``verdict``,
    ``verdict_reason``) as :class:`Scores` fields; all None without a trust assessment."""
    trust = ident.trust
    if trust is None:
        return {}
    _, lo, hi = trust.reported_xi(ident.cbsi, ident.corrected)
    return {"correction": trust.gate.to_json(),
            "xi_ci90": None if lo is None else {"lower": _matrix(lo), "upper": _matrix(hi)},
            "verdict": trust.verdict.verdict, "verdict_reason": trust.verdict.reason}


def score_experiment(ident: Identification, exp: Experiment, noise: float | None = None) -> dict:
    """:func:`score` with the truth, scene name and noise read from the experiment."""
    return score_typed_experiment(ident, exp, noise).to_dict()


def score_typed_experiment(ident: Identification, exp: Experiment,
                           noise: float | None = None,
                           exact: ExactModes | None = None) -> Scores:
    """:func:`score_typed` with the truth, scene name and noise read from the experiment."""
    if exp.truth is None:
        raise ValueError("the experiment has no truth record: only simulated data can be scored")
    if noise is None:
        noise = float(exp.truth.noise.get("measurement_rms_fraction", 0.0))
    return score_typed(ident, exp.truth, exp.scene or "unknown", noise, exact)


CSV_COLUMNS = ("exact", "freq_exact_hz", "freq_identified_hz", "freq_cbsi_hz", "zeta_exact",
               "zeta_identified", "mpc", "mpc_exact", "mac_standard", "mac_cbsi",
               "mac_corrected")


def scores_csv(scores: dict) -> str:
    """One row per paired mode, the columns of :data:`CSV_COLUMNS`."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for m in scores["modes"]:
        w.writerow([m["exact"], m["freq_hz"]["exact"], m["freq_hz"]["identified"],
                    m["freq_hz"]["cbsi"], m["zeta"]["exact"], m["zeta"]["identified"],
                    m["mpc"], m["mpc_exact"], m["mac"]["standard"], m["mac"]["cbsi"],
                    "" if m["mac"]["corrected"] is None else m["mac"]["corrected"]])
    return buf.getvalue()
