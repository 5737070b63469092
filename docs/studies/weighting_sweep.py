"""Weighted vs unweighted damping correction on the truss (identification.CorrectionWeights).

Per trial: the truss's exact Markov parameters plus white noise of a fraction of each
channel's RMS, ERA at the true order (72), CBSI, the auto subset of
identification.mode_selection (from the noise-free identification, fixed over trials), and
the correction twice: unweighted (the paper) and weighted by the inverse bootstrap variance
of each CBSI H2 / phi_y entry (identification.uncertainty.modal_intervals, ``n_boot``
replicates). Scored against the scene's truth:

* coupled-block Xi error: relative Frobenius error of the corrected Xi on the coupled modes
  (CBSI: its diagonal Xi on the same block);
* coupled shapes: mean MAC of the coupled modes against the exact normal modes, corrected
  vs CBSI; "wins" counts trials where the corrected mean MAC exceeds CBSI's.

    PYTHONPATH=. python docs/studies/weighting_sweep.py --trials 20 --boot 30
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.optimize import linear_sum_assignment
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from identification.gates import gate_correction
from identification.mode_selection import auto_subset
from identification.uncertainty import modal_intervals, nominal_identification

SCENE = "planar_truss_36dof"
SETUP = dict(rows=40, cols=400, n_markov=1000)


def _pair(shapes: np.ndarray, phi_s: np.ndarray) -> np.ndarray:
    """Exact mode index for each identified shape (Hungarian on 1 - MAC)."""
    m = idn.mac(phi_s, shapes)
    rows, cols = linear_sum_assignment(1.0 - m)
    out = np.empty(shapes.shape[1], dtype=int)
    out[cols] = rows
    return out


def _block_scores(shapes, xi, modes, phi_s, xi_true):
    """(Xi block error, mean MAC) of the identified modes ``modes`` against the truth."""
    e = _pair(shapes, phi_s)
    sel = np.asarray(modes)
    ex = e[sel]
    s = np.sign(np.sum(shapes[:, sel] * phi_s[:, ex], axis=0))
    s = np.where(s == 0, 1.0, s)
    blk = xi[np.ix_(sel, sel)] * np.outer(s, s)
    ref = xi_true[np.ix_(ex, ex)]
    err = float(np.linalg.norm(blk - ref) / np.linalg.norm(ref))
    macs = np.diag(idn.mac(shapes[:, sel], phi_s[:, ex]))
    return err, float(np.mean(macs))


def trial(scene, mk, rms, groups, noise, seed, boot, phi_s, tr):
    rng = np.random.default_rng(seed)
    noisy = mk + noise * rms * rng.standard_normal(mk.shape)
    noisy[0] = mk[0]
    n = scene.n
    kw = dict(rows=SETUP["rows"], cols=SETUP["cols"])
    nom = nominal_identification(noisy, scene.dt, 2 * n, scene.collocated, groups=groups, **kw)
    cb = nom.cbsi
    coupled = sorted(i for g in groups for i in g)
    out = {}
    out["cbsi"] = _block_scores(cb.phi_y, np.diag(cb.xi), coupled, phi_s, tr.Xi)
    iv = modal_intervals(noisy, scene.dt, 2 * n, scene.collocated, n_boot=boot, seed=seed + 7,
                         **kw)
    for name, w in (("unweighted", None), ("weighted", iv.weights())):
        try:
            co = idn.correct(cb, modes=groups, weights=w)
        except idn.IdentificationError:
            out[name] = (np.nan, np.nan, "error")
            continue
        owner = np.argmax(np.abs(co.T), axis=0)
        cmodes = [k for k in range(co.n_modes) if owner[k] in coupled]
        err, mac_ = _block_scores(co.phi_y, co.Xi, cmodes, phi_s, tr.Xi)
        out[name] = (err, mac_, gate_correction(co).status)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--boot", type=int, default=30)
    ap.add_argument("--noise", nargs="*", type=float, default=[0.005, 0.01, 0.02, 0.05])
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    scene = scenes.load(SCENE)
    mk = scenes.markov_parameters(scene, n=SETUP["n_markov"])
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
    tr = scene.truth()
    phi_s = tr.phi[list(scene.sensors)]
    n = scene.n
    nom0 = nominal_identification(mk, scene.dt, 2 * n, scene.collocated, rows=SETUP["rows"],
                                  cols=SETUP["cols"])
    w = np.sqrt(nom0.cbsi.omega2)
    groups = auto_subset(idn.mpc(nom0.modes.c), np.ones(n), w, nom0.cbsi.xi / (2 * w),
                         len(scene.sensors))
    print(f"groups {groups}; {a.trials} trials per level, {a.boot} bootstrap replicates")
    print("| noise | CBSI Xi err | unweighted Xi err | weighted Xi err | unweighted wins "
          "| weighted wins | weighted accepted | s |")
    print("|---|---|---|---|---|---|---|---|")
    with threadpool_limits(limits=1, user_api="blas"):
        for noise in a.noise:
            t0 = time.perf_counter()
            rs = [trial(scene, mk, rms, groups, noise, s, a.boot, phi_s, tr)
                  for s in range(a.trials)]
            med = {k: float(np.nanmedian([r[k][0] for r in rs]))
                   for k in ("cbsi", "unweighted", "weighted")}
            wins = {k: sum(1 for r in rs if r[k][1] > r["cbsi"][1])
                    for k in ("unweighted", "weighted")}
            acc = sum(1 for r in rs if r["weighted"][2] == "accepted")
            print(f"| {noise:g} | {med['cbsi']:.4f} | {med['unweighted']:.4f} | "
                  f"{med['weighted']:.4f} | {wins['unweighted']}/{a.trials} | "
                  f"{wins['weighted']}/{a.trials} | {acc}/{a.trials} | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
