"""Coverage of the bootstrap's 90 % intervals (identification.uncertainty) on simulated data.

For each scene and noise level: the scene's exact Markov parameters plus white noise of a
fraction of each channel's RMS (as harness.simulation.mujoco_tests.add_measurement_noise
adds it), identified at the true order; the fraction of Monte Carlo trials whose interval
contains the exact value, per quantity (all modes and entries pooled).

Exact values: frequency |lam|/2pi, damping ratio, MPC at the sensors, CBSI Xi = -2 Re(lam)
and the CBSI shapes from the scene's truth (CBSI of the exact complex modes); the corrected
Xi against the truth's Phi^T D Phi where the correction is exact on exact data (sensors >=
modes: 3-DOF, chain), else against the noise-free correction (the method's own estimand;
the truss couples a subset with 18 sensors for 36 modes).

    PYTHONPATH=. python docs/studies/coverage.py --trials 40 --boot 50
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from identification.mode_selection import auto_subset
from identification.uncertainty import modal_intervals, nominal_identification

#: ERA block rows/cols per scene (the bootstrap re-runs ERA n_boot times: moderate Hankels),
#: Markov parameters used.
SETUP = {
    "spring_mass_3dof": dict(rows=40, cols=120, n_markov=200),
    "chain": dict(rows=30, cols=180, n_markov=260),
    "planar_truss_36dof": dict(rows=40, cols=400, n_markov=1000),
}


def _exact(scene, setup):
    mk = scenes.markov_parameters(scene, n=setup["n_markov"])
    n = scene.n
    nom = nominal_identification(mk, scene.dt, 2 * n, scene.collocated, rows=setup["rows"],
                                 cols=setup["cols"])
    cb = nom.cbsi
    w = np.sqrt(cb.omega2)
    groups = auto_subset(idn.mpc(nom.modes.c), np.ones(n), w, cb.xi / (2 * w), len(scene.sensors))
    nom = nominal_identification(mk, scene.dt, 2 * n, scene.collocated, rows=setup["rows"],
                                 cols=setup["cols"], groups=groups)
    tr = scene.truth()
    return mk, nom, groups, tr


def _covered(lo, hi, x):
    ok = np.isfinite(lo) & np.isfinite(hi)
    return ((lo[ok] <= x[ok]) & (x[ok] <= hi[ok])).tolist(), int(np.sum(~ok))


def run(name: str, noise: float, trials: int, boot: int, seed0: int = 0) -> dict:
    scene = scenes.load(name)
    setup = SETUP[name]
    mk, nom0, groups, tr = _exact(scene, setup)
    n = scene.n
    exact_well = len(scene.sensors) >= n
    lam_t = tr.eigenvalues
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
    hits: dict[str, list[bool]] = {k: [] for k in ("freq", "zeta", "mpc", "xi_cbsi", "phi_cbsi",
                                                   "xi_corrected")}
    width: dict[str, list[float]] = {k: [] for k in hits}
    missing = 0
    fails = 0
    t0 = time.perf_counter()
    for t in range(trials):
        rng = np.random.default_rng(seed0 + t)
        noisy = mk + noise * rms * rng.standard_normal(mk.shape)
        noisy[0] = mk[0]
        try:
            nom = nominal_identification(noisy, scene.dt, 2 * n, scene.collocated,
                                         rows=setup["rows"], cols=setup["cols"], groups=groups)
            if nom.cbsi.n_modes != n:
                fails += 1
                continue
            iv = modal_intervals(noisy, scene.dt, 2 * n, scene.collocated, rows=setup["rows"],
                                 cols=setup["cols"], groups=groups, n_boot=boot,
                                 seed=10_000 + t)
        except idn.IdentificationError:
            fails += 1
            continue
        # nominal modes -> exact modes (nearest eigenvalue)
        k = np.argmin(np.abs(nom.modes.lam[:, None] - lam_t[None, :]), axis=1)
        lam = lam_t[k]
        for key, lo, hi, x in (
            ("freq", iv.freq_hz_lo, iv.freq_hz_hi, np.abs(lam) / 2 / np.pi),
            ("zeta", iv.zeta_lo, iv.zeta_hi, -lam.real / np.abs(lam)),
            ("mpc", iv.mpc_lo, iv.mpc_hi, tr.mpc[k]),
            ("xi_cbsi", iv.xi_cbsi_lo, iv.xi_cbsi_hi, -2 * lam.real),
            ("phi_cbsi", iv.phi_y_lo, iv.phi_y_hi, nom0.cbsi.phi_y[:, k]),
        ):
            c, miss = _covered(lo, hi, x)
            hits[key] += c
            missing += miss
            width[key].append(float(np.nanmedian((hi - lo) / np.maximum(np.abs(x), 1e-300))))
        if nom.corrected is not None and nom0.corrected is not None:
            if exact_well:
                phi_s = tr.phi[list(scene.sensors)]
                # corrected modes are in increasing omega2, like the truth's
                s = np.sign(np.sum(phi_s * nom.corrected.phi_y, axis=0))
                x = tr.Xi * np.outer(s, s)
            else:
                x = nom0.corrected.Xi
            sub = np.ix_(nom.corrected.modes, nom.corrected.modes) if not exact_well else ...
            c, miss = _covered(iv.xi_lo[sub], iv.xi_hi[sub], x[sub])
            hits["xi_corrected"] += c
            missing += miss
            width["xi_corrected"].append(float(np.nanmedian(iv.xi_hi[sub] - iv.xi_lo[sub])))
    return dict(scene=name, noise=noise, trials=trials, boot=boot, failed=fails,
                missing=missing, seconds=time.perf_counter() - t0,
                coverage={k: (float(np.mean(v)) if v else float("nan"), len(v))
                          for k, v in hits.items()},
                width={k: float(np.median(v)) if v else float("nan") for k, v in width.items()})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--boot", type=int, default=50)
    ap.add_argument("--scenes", nargs="*", default=list(SETUP))
    ap.add_argument("--noise", nargs="*", type=float, default=[0.01, 0.05])
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)  # nan-medians of modes without bounds
    keys = ("freq", "zeta", "mpc", "xi_cbsi", "phi_cbsi", "xi_corrected")
    print("| scene | noise | trials | " + " | ".join(keys) + " | failed | no interval | s |")
    print("|---" * (len(keys) + 6) + "|")
    with threadpool_limits(limits=1, user_api="blas"):
        for name in a.scenes:
            for noise in a.noise:
                r = run(name, noise, a.trials, a.boot)
                cov = " | ".join(f"{r['coverage'][k][0]:.3f} ({r['coverage'][k][1]})"
                                 for k in keys)
                print(f"| {name} | {noise:g} | {a.trials} | {cov} | {r['failed']} | "
                      f"{r['missing']} | {r['seconds']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
