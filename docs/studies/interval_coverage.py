"""Coverage of the bootstrap's 90 % intervals (identification.uncertainty) on simulated data.

For each scene and noise level: the scene's exact Markov parameters over the harness's
record (``scene.n_samples``) plus white noise of a fraction of each channel's RMS (as
harness.simulation.mujoco_tests.add_measurement_noise adds it), identified by ERA at the
true order with ERA's default blocks (what the harness uses); the fraction of Monte Carlo
trials whose interval contains the exact value, per quantity (modes and entries pooled).

Exact values are the estimand, what the estimator converges to without noise: the
complex-pole frequency |lam|/2pi, damping ratio -Re(lam)/|lam|, MPC at the sensors, CBSI
Xi = -2 Re(lam) and the CBSI shapes of the exact complex modes (CBSI of the noise-free
identification); the corrected Xi of the noise-free correction (on the 3-DOF and the
chain, sensors = modes, that is the physical Phi^T D Phi to round-off). ``--bias`` prints
how far that estimand is from the physical normal-mode truth.

A mode is scored when the trial's nominal identification has it (the library's pairing,
``identification.uncertainty.pair_to_nominal``: eigenvalue within 10 % and MAC >= 0.5)
and the bootstrap resolves it (paired in at least 90 % of the
replicates): the table counts the modes lost and the modes unresolved. The +- is 1.96
standard errors of the coverage, clustered by trial (entries of one trial are correlated).

    PYTHONPATH=. python docs/studies/coverage.py --trials 40 --boot 40 --scenes spring_mass_3dof
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from identification.era import factorize
from identification.mode_selection import auto_subset
from identification.uncertainty import (
    modal_intervals,
    nominal_identification,
    pair_to_nominal,
)

KEYS = ("freq", "zeta", "mpc", "xi_cbsi", "phi_cbsi", "xi_corrected", "freq_group",
        "zeta_group")


def _exact(scene):
    mk = scenes.markov_parameters(scene)
    n = scene.n
    nom = nominal_identification(mk, scene.dt, 2 * n, scene.collocated)
    cb = nom.cbsi
    w = np.sqrt(cb.omega2)
    groups = auto_subset(idn.mpc(nom.modes.c), np.ones(n), w, cb.xi / (2 * w), len(scene.sensors))
    nom = nominal_identification(mk, scene.dt, 2 * n, scene.collocated, groups=groups)
    return mk, nom, groups, scene.truth()


def estimand_bias(name: str) -> dict:
    """How far the noise-free estimand is from the physical truth (normal modes)."""
    scene = scenes.load(name)
    _, nom, _, tr = _exact(scene)
    f_pole = np.abs(nom.modes.lam) / (2 * np.pi)
    f_undamped = np.sqrt(tr.omega2) / (2 * np.pi)
    phi_s = tr.phi[list(scene.sensors)]
    out = {"freq_pole_vs_undamped": float(np.max(np.abs(f_pole / f_undamped - 1))),
           "cbsi_xi_vs_diag": float(np.linalg.norm(nom.cbsi.xi - np.diag(tr.Xi))
                                    / np.linalg.norm(tr.Xi)),
           "cbsi_mac_min": float(np.min(np.diag(idn.mac(phi_s, nom.cbsi.phi_y))))}
    if nom.corrected is not None:
        g = nom.corrected.modes
        out["corrected_xi_vs_truth_block"] = float(
            np.linalg.norm(np.abs(nom.corrected.Xi[np.ix_(g, g)]) - np.abs(tr.Xi[np.ix_(g, g)]))
            / np.linalg.norm(tr.Xi[np.ix_(g, g)]))
    return out


def _exact_index(lam: np.ndarray, c: np.ndarray, lam_t: np.ndarray, c_t: np.ndarray,
                 tol: float = 0.1) -> np.ndarray:
    """For each identified mode (``lam``, shapes ``c``) the exact one, or -1: the library's
    pairing (:func:`identification.uncertainty.pair_to_nominal`, Hungarian on relative
    eigenvalue distance plus 1 - MAC, MAC >= 0.5, the harness's scoring rule) with the
    exact modes in the nominal's place, so the distance is relative to the exact |lam|.
    Without the shapes a noise pole in a lost mode's place is scored as that mode: on the
    truss at 5 % that made most of the "misses" (frequency errors of 20-165 half-widths
    at 60-79 Hz)."""
    hit = pair_to_nominal(lam, c, lam_t, c_t, freq_tol=tol)
    out = np.full(lam.size, -1)
    out[hit[hit >= 0]] = np.flatnonzero(hit >= 0)
    return out


def _exact_shapes(nom0, tr) -> np.ndarray:
    """(p, n) complex shapes at the sensors of the exact modes, in ``tr.eigenvalues``
    order: the noise-free identification's (paired to the exact complex modes)."""
    lam_t = tr.eigenvalues
    k0 = _exact_index(nom0.modes.lam, nom0.modes.c, lam_t, tr.psi[list(tr.sensors)])
    c_t = np.zeros((nom0.modes.c.shape[0], lam_t.size), complex)
    c_t[:, k0[k0 >= 0]] = nom0.modes.c[:, k0 >= 0]
    return c_t


def _clustered(per_trial: list[tuple[int, int]]) -> tuple[float, float, int]:
    """Pooled coverage, its 1.96 standard errors clustered by trial, and the entry count."""
    c = np.array([a for a, _ in per_trial], float)
    m = np.array([b for _, b in per_trial], float)
    if m.sum() == 0:
        return float("nan"), float("nan"), 0
    p = c.sum() / m.sum()
    k = np.count_nonzero(m)
    se = np.sqrt(np.sum((c - p * m) ** 2) * k / max(k - 1, 1)) / m.sum()
    return float(p), float(1.96 * se), int(m.sum())


def _other_orders(noisy: np.ndarray, dt: float, r, spread: int) -> tuple:
    """Realizations of the data at the orders above the nominal one, up to ``spread`` more
    states, from one SVD (the harness passes its stabilization diagram's levels)."""
    if spread <= 0:
        return ()
    n0 = r.A.shape[0]
    fac = factorize(noisy, dt, rows=r.rows, cols=r.cols, states=n0 + spread)
    return tuple(fac.realization(k) for k in range(n0 + 2, n0 + spread + 1, 2))


def run(name: str, noise: float, trials: int, boot: int, seed0: int = 0,
        margin: int = 0, spread: int = 0, unmodelled: bool = False,
        refine: bool = False, mass: str = "raise") -> dict:
    """One cell; ``margin`` extra states in the nominal ERA and the replicates (the
    reported modes are then the n nominal modes nearest the exact poles, as the harness
    keeps its physical modes out of a stabilized order above 2n); ``spread``: the
    model-order term over the orders order + 2, ..., order + spread (0: none);
    ``unmodelled``: the unmodelled-dynamics term (the residual peaks' refit);
    ``refine``: the grouped modes refined by maximum likelihood, in the nominal and in the
    replicates (``identify(..., refine="ml")``); ``mass``: the correction's generalized-mass
    rule, nominal and replicates ("shrink" is the pipeline's default correction,
    "constrained"; "raise" the paper's, this study's default since its first tables)."""
    scene = scenes.load(name)
    mk, nom0, groups, tr = _exact(scene)
    n = scene.n
    lam_t = tr.eigenvalues
    c_t = _exact_shapes(nom0, tr)
    # the exact modes of the correction's groups: the "_group" columns are over them alone
    in_group = _exact_index(nom0.modes.lam, nom0.modes.c, lam_t, c_t)[
        [i for g in (groups or []) for i in g]]
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
    per: dict[str, list[tuple[int, int]]] = {k: [] for k in KEYS}
    lost = unresolved = fails = corr_failed = 0
    t0 = time.perf_counter()
    for t in range(trials):
        rng = np.random.default_rng(seed0 + t)
        noisy = mk + noise * rms * rng.standard_normal(mk.shape)
        noisy[0] = mk[0]
        try:
            order = 2 * n + margin
            r = idn.era(noisy, dt=scene.dt, order=order)
            keep = None
            if margin:
                cm = idn.complex_modes_discrete(r)
                hit = _exact_index(cm.lam, cm.c, lam_t, c_t)
                keep = np.flatnonzero(hit >= 0)
            nom = nominal_identification(noisy, scene.dt, order, scene.collocated,
                                         groups=groups, realization=r, modes=keep,
                                         refine=refine, mass=mass)
            if nom.cbsi.n_modes != n:
                groups_t = None  # a lost mode: the group's indices no longer apply
                nom = nominal_identification(noisy, scene.dt, order, scene.collocated,
                                             realization=r, modes=keep)
            else:
                groups_t = groups
            iv = modal_intervals(noisy, scene.dt, order, scene.collocated, groups=groups_t,
                                 n_boot=boot, seed=10_000 + t, realization=r, modes=keep,
                                 other_orders=_other_orders(noisy, scene.dt, r, spread),
                                 unmodelled=unmodelled, refine=refine and bool(groups_t),
                                 mass=mass)
        except idn.IdentificationError:
            fails += 1
            continue
        k = _exact_index(nom.modes.lam, nom.modes.c, lam_t, c_t)
        have = k >= 0
        lost += n - int(np.sum(have))
        res = have & np.isfinite(iv.freq_hz_lo)
        unresolved += int(np.sum(have & ~res))
        kk = k[res]
        lam = lam_t[kk]
        for key, lo, hi, x in (
            ("freq", iv.freq_hz_lo[res], iv.freq_hz_hi[res], np.abs(lam) / 2 / np.pi),
            ("zeta", iv.zeta_lo[res], iv.zeta_hi[res], -lam.real / np.abs(lam)),
            ("mpc", iv.mpc_lo[res], iv.mpc_hi[res], tr.mpc[kk]),
            ("xi_cbsi", iv.xi_cbsi_lo[res], iv.xi_cbsi_hi[res], -2 * lam.real),
            ("phi_cbsi", iv.phi_y_lo[:, res], iv.phi_y_hi[:, res], nom0.cbsi.phi_y[:, kk]),
        ):
            ok = np.isfinite(lo) & np.isfinite(hi)
            per[key].append((int(np.sum((lo <= x) & (x <= hi) & ok)), int(np.sum(ok))))
            if key in ("freq", "zeta"):
                ok = ok & np.isin(kk, in_group)
                per[f"{key}_group"].append((int(np.sum((lo <= x) & (x <= hi) & ok)),
                                            int(np.sum(ok))))
        if groups_t and nom0.corrected is not None:
            if nom.corrected is None:
                corr_failed += 1
                continue
            # corrected modes in increasing omega2 like the estimand's; signs by shape
            s = np.sign(np.sum(nom0.corrected.phi_y * nom.corrected.phi_y, axis=0))
            x = nom0.corrected.Xi * np.outer(s, s)
            sub = np.ix_(nom.corrected.modes, nom.corrected.modes)
            lo, hi, x = iv.xi_lo[sub], iv.xi_hi[sub], x[sub]
            ok = np.isfinite(lo) & np.isfinite(hi)
            if not np.any(ok):
                corr_failed += 1
            per["xi_corrected"].append((int(np.sum((lo <= x) & (x <= hi) & ok)),
                                        int(np.sum(ok))))
    return dict(scene=name, noise=noise, trials=trials, boot=boot, failed=fails, lost=lost,
                unresolved=unresolved, corr_failed=corr_failed,
                seconds=time.perf_counter() - t0,
                coverage={k: _clustered(v) for k, v in per.items()})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--boot", type=int, default=40)
    ap.add_argument("--scenes", nargs="*", default=["spring_mass_3dof", "chain",
                                                    "planar_truss_36dof"])
    ap.add_argument("--noise", nargs="*", type=float, default=[0.01, 0.05])
    ap.add_argument("--margin", type=int, default=0, help="extra ERA states (even)")
    ap.add_argument("--bias", action="store_true", help="print the estimand's bias only")
    ap.add_argument("--spread", type=int, default=0,
                    help="model-order term over this many extra states (even; 0: none)")
    ap.add_argument("--mass", choices=("raise", "shrink"), default="raise",
                    help="generalized-mass rule of the correction (shrink: the pipeline's "
                         "default, raise: the paper's)")
    ap.add_argument("--refine", action="store_true",
                    help="the grouped modes refined by maximum likelihood (refine='ml')")
    ap.add_argument("--unmodelled", action="store_true",
                    help="the unmodelled-dynamics term (residual peaks, refit)")
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)  # nan-medians of modes without bounds
    with threadpool_limits(limits=1, user_api="blas"):
        if a.bias:
            for name in a.scenes:
                print(name, estimand_bias(name))
            return
        print("| scene | noise | trials | " + " | ".join(KEYS)
              + " | modes lost / unresolved | correction without bounds | s |")
        print("|---" * (len(KEYS) + 6) + "|")
        for name in a.scenes:
            for noise in a.noise:
                r = run(name, noise, a.trials, a.boot, margin=a.margin, spread=a.spread,
                         unmodelled=a.unmodelled, refine=a.refine, mass=a.mass)
                cov = " | ".join(
                    f"{c:.2f} ±{e:.2f} ({m})" if m else "n/a"
                    for c, e, m in (r["coverage"][k] for k in KEYS))
                print(f"| {name} | {noise:g} | {a.trials - r['failed']} | {cov} | "
                      f"{r['lost']} / {r['unresolved']} | {r['corr_failed']} | "
                      f"{r['seconds']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
