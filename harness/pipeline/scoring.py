"""Scores of an identification against the truth record (the only reader of the truth).

Identified and exact modes are paired by MAC at the sensors and frequency (an assignment
problem), separately for the CBSI and the corrected modes; exact modes left without a
partner, and identified modes that match no exact mode, are listed as unpaired.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

import identification as idn
from harness.data.experiment import Experiment, TruthRecord
from harness.pipeline.identify import Identification
from scenes.truth import compute_truth

#: A pair needs at least this MAC ...
PAIR_MAC_MIN = 0.5
#: ... and natural frequencies within this relative distance.
PAIR_FREQ_TOL = 0.3


@dataclass(frozen=True)
class ExactModes:
    """Exact normal and complex modes at the sensors, ordered by undamped frequency."""

    omega2: np.ndarray  # (n,)
    phi_s: np.ndarray  # (p, n) mass-normalized shapes at the sensors
    Xi: np.ndarray  # (n, n)
    zeta_complex: np.ndarray  # (n,) damping ratio of the complex mode of each normal mode
    mpc: np.ndarray  # (n,) MPC of that complex mode at the sensors


def exact_modes(truth: TruthRecord) -> ExactModes:
    """Exact modes from a truth record's M, D, K and sensor selection H."""
    sensors = tuple(int(i) for i in np.argmax(np.abs(truth.H), axis=1))
    t = compute_truth(truth.M, truth.D, truth.K, sensors)
    phi_s = truth.H @ t.phi
    # The complex mode that belongs to each normal mode: the best MAC over all DOFs.
    m = idn.mac(t.phi, t.psi)
    cols, rows = linear_sum_assignment(-m.T)
    owner = np.empty(t.phi.shape[1], dtype=int)
    owner[rows] = cols
    return ExactModes(t.omega2, phi_s, t.Xi, t.damping_ratios[owner], t.mpc[owner])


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


def score(ident: Identification, truth: TruthRecord, scene: str, noise: float) -> dict:
    """The scores dictionary (the pinned ``scores.json`` layout, plus extra keys).

    Per paired exact mode: ``exact`` (index in the truth's undamped ordering),
    ``freq_hz`` {exact, identified (corrected, else CBSI), cbsi} of the undamped normal
    mode, ``zeta`` {exact, identified} of the complex mode, ``mpc`` (identified, at the
    sensors) and ``mpc_exact``, ``mac`` {standard, cbsi, corrected} against the exact
    normal mode at the sensors. Whole model: ``xi_error`` {cbsi, corrected} (relative
    Frobenius error of the modal damping matrix over the modes paired by both),
    ``xi_error_offdiag`` (the same for the off-diagonal part), ``xi_error_subset`` (the
    block of the modes the correction coupled), ``residuals`` of Eqs. 22 and 29,
    ``unpaired`` exact and identified modes.
    """
    ex = exact_modes(truth)
    cb, cm = ident.cbsi, ident.corrected
    f_cb = np.sqrt(cb.omega2)
    pairs_cb = pair_modes(cb.phi_y, f_cb, ex)
    pairs_cm = pair_modes(cm.phi_y, np.sqrt(cm.omega2), ex) if cm is not None else {}
    mac_std = idn.mac(ex.phi_s, ident.standard)
    mac_cb = idn.mac(ex.phi_s, cb.phi_y)
    mac_cm = idn.mac(ex.phi_s, cm.phi_y) if cm is not None else None
    modes = []
    for e in sorted(pairs_cb):
        k = pairs_cb[e]
        c = pairs_cm.get(e)
        f_id = math.sqrt(cm.omega2[c]) if c is not None else f_cb[k]
        modes.append({
            "exact": e,
            "freq_hz": {"exact": math.sqrt(ex.omega2[e]) / (2 * math.pi),
                        "identified": f_id / (2 * math.pi),
                        "cbsi": f_cb[k] / (2 * math.pi)},
            "zeta": {"exact": float(ex.zeta_complex[e]),
                     "identified": float(ident.damping_ratios[k])},
            "mpc": float(idn.mpc(ident.modes.c[:, k])),
            "mpc_exact": float(ex.mpc[e]),
            "mac": {"standard": float(mac_std[e, k]), "cbsi": float(mac_cb[e, k]),
                    "corrected": _clean(float(mac_cm[e, c])) if c is not None else None},
        })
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
    unpaired = [{"exact": int(e), "freq_hz": float(f_exact_hz[e])}
                for e in range(ex.omega2.size) if e not in pairs_cb]
    unpaired += [{"identified": int(k), "freq_hz": float(f_cb[k] / (2 * np.pi))}
                 for k in range(cb.n_modes) if k not in pairs_cb.values()]
    residuals = None
    if cm is not None:
        residuals = {"theta_y": cm.residual_theta_y, "theta_u": cm.residual_theta_u,
                     "consistency": cm.residual_consistency, "case": cm.case,
                     "k_positive_definite": bool(cm.definiteness.k_positive_definite),
                     "m_positive_definite": bool(cm.definiteness.m_positive_definite),
                     "d_positive_semidefinite": bool(cm.definiteness.d_positive_semidefinite)}
    return {
        "scene": scene,
        "noise": float(noise),
        "modes": modes,
        "xi_error": {k: _clean(v) for k, v in xi_err.items()},
        "xi_error_offdiag": {k: _clean(v) for k, v in xi_off.items()},
        "xi_error_subset": {k: _clean(v) for k, v in xi_sub.items()},
        "residuals": residuals,
        "unpaired": unpaired,
        "n_identified": int(cb.n_modes),
        "n_exact": int(ex.omega2.size),
        "era_order": int(ident.era.order),
        "subset": list(ident.subset),
        "correction_error": ident.correction_error,
    }


def score_experiment(ident: Identification, exp: Experiment, noise: float | None = None) -> dict:
    """:func:`score` with the truth, scene name and noise read from the experiment."""
    if exp.truth is None:
        raise ValueError("the experiment has no truth record: only simulated data can be scored")
    if noise is None:
        noise = float(exp.truth.noise.get("measurement_rms_fraction", 0.0))
    return score(ident, exp.truth, exp.scene or "unknown", noise)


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
