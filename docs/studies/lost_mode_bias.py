"""Why the bootstrap's intervals under-cover the truss at 5 % noise (docs/uncertainty.md,
"The truss at 5 %", "The cause, measured"): the modes ERA loses at the noise floor
bias their neighbours, and the nominal model the parametric bootstrap re-simulates lacks
them, so its replicates show neither that bias nor its spread.

Three Monte Carlo worlds, each identified as the coverage study does (ERA at 2n, ERA's
default blocks, modes paired to the exact ones by interval_coverage._exact_index):

1. ``exact``: the scene's exact Markov parameters plus white noise of ``--noise`` times
   each channel's RMS (interval_coverage.py's trials; seeds 0, 1, ...).
2. ``without lost``: the same, with the exact contribution of the modes lost in at least
   half of world 1's trials removed (their input rows zeroed in the modal coordinates of
   the noise-free realization; the other modes' Markov parameters are unchanged).
3. ``bootstrap``: the parametric bootstrap's world for trial 0 .. ``--worlds`` - 1: that
   trial's nominal realization plus noise at the level estimated from its data
   (``identification.uncertainty.noise_level``), errors against that nominal.

For every mode with a median error beyond two Monte Carlo sd in world 1: the median error
over the sd in each world (the bias in sd; median and sd = 1.4826 MAD, robust to a
mis-paired draw), and world 1's sd over the bootstrap's (below 1: the replicates are too
wide; above: too narrow). Frequency, damping ratio and MPC.

    PYTHONPATH=. python docs/studies/lost_mode_bias.py --trials 10 --boot 20
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings

import numpy as np
from interval_coverage import _exact, _exact_index, _exact_shapes
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from identification.uncertainty import noise_level, pair_to_nominal

QUANTITIES = ("freq", "zeta", "mpc")


def _values(cm: idn.ComplexModes) -> dict[str, np.ndarray]:
    """Frequency (Hz), damping ratio and MPC of each complex mode."""
    return dict(freq=np.abs(cm.lam) / (2 * np.pi), zeta=-cm.lam.real / np.abs(cm.lam),
                mpc=np.atleast_1d(idn.mpc(cm.c)))


def _robust(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Median and 1.4826 median absolute deviation over axis 0, NaN left out: a mis-paired
    mode in a few draws does not swamp them."""
    med = np.nanmedian(e, axis=0)
    return med, 1.4826 * np.nanmedian(np.abs(e - med), axis=0)


def _without(r: idn.DiscreteRealization, lam: np.ndarray) -> idn.DiscreteRealization:
    """``r`` with the modes of continuous eigenvalues ``lam`` (and their conjugates) taken
    out: their rows of the modal input matrix zeroed, so they are not excited."""
    z, w = np.linalg.eig(np.asarray(r.A))
    keep = np.ones(z.size)
    for zi in np.exp(np.asarray(lam) * r.dt):
        for zz in (zi, np.conj(zi)):
            keep[np.argmin(np.abs(z - zz))] = 0.0
    b = (w @ (keep[:, None] * np.linalg.solve(w, np.asarray(r.B)))).real
    return dataclasses.replace(r, B=b)


def _errors(markov: np.ndarray, dt: float, order: int, noise: np.ndarray, seeds: range,
            ref_lam: np.ndarray, ref_c: np.ndarray, ref: dict[str, np.ndarray],
            exact: bool) -> dict[str, np.ndarray]:
    """(trials, n) errors against ``ref`` of ERA on ``markov`` + noise (NaN: not found);
    modes paired by the coverage study's rule (``exact``) or the bootstrap's."""
    out = {k: np.full((len(seeds), ref_lam.size), np.nan) for k in QUANTITIES}
    for row, s in enumerate(seeds):
        x = markov + noise * np.random.default_rng(s).standard_normal(markov.shape)
        x[0] = markov[0]
        cm = idn.complex_modes_discrete(idn.era(x, dt=dt, order=order))
        if exact:
            k = _exact_index(cm.lam, cm.c, ref_lam, ref_c)
            have, cols = np.flatnonzero(k >= 0), k[k >= 0]
        else:
            m = pair_to_nominal(cm.lam, cm.c, ref_lam, ref_c)
            cols, have = np.flatnonzero(m >= 0), m[m >= 0]
        v = _values(cm)
        for key in QUANTITIES:
            out[key][row, cols] = v[key][have] - ref[key][cols]
    return out


def scene_setup(name: str):
    """The scene, its exact Markov parameters, the noise-free identification, the truth,
    the exact poles and sensor shapes (interval_coverage's estimand) and each channel's
    RMS (the noise scale)."""
    scene = scenes.load(name)
    mk, nom0, _, tr = _exact(scene)
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
    return scene, mk, nom0, tr, tr.eigenvalues, _exact_shapes(nom0, tr), rms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="planar_truss_36dof")
    ap.add_argument("--noise", type=float, default=0.05)
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--boot", type=int, default=8, help="replicates per bootstrap world")
    ap.add_argument("--worlds", type=int, default=2, help="bootstrap worlds (trials 0, 1, ...)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):
        scene, mk, nom0, tr, lam_t, c_t, rms = scene_setup(a.scene)
        n, dt, order = scene.n, scene.dt, 2 * scene.n
        ref = dict(freq=np.abs(lam_t) / (2 * np.pi), zeta=-lam_t.real / np.abs(lam_t),
                   mpc=tr.mpc)
        seeds = range(a.trials)
        full = _errors(mk, dt, order, a.noise * rms, seeds, lam_t, c_t, ref, True)
        lost = np.flatnonzero(np.mean(np.isnan(full["freq"]), axis=0) >= 0.5)
        r0 = nom0.realization
        mk_wo = idn.markov_parameters(_without(r0, nom0.modes.lam[
            [int(np.argmin(np.abs(nom0.modes.lam - lam_t[j]))) for j in lost]]), mk.shape[0])
        wo = _errors(mk_wo, dt, order, a.noise * rms, seeds, lam_t, c_t, ref, True)
        boot = []
        for t in range(a.worlds):
            x = mk + a.noise * rms * np.random.default_rng(t).standard_normal(mk.shape)
            x[0] = mk[0]
            r = idn.era(x, dt=dt, order=order)
            cm = idn.complex_modes_discrete(r)
            k = _exact_index(cm.lam, cm.c, lam_t, c_t)
            clean = idn.markov_parameters(r, mk.shape[0])
            e = _errors(clean, dt, order, noise_level(x, r)[None],
                        range(10_000 * (t + 1), 10_000 * (t + 1) + a.boot),
                        cm.lam, cm.c, _values(cm), False)
            # in the exact modes' order
            boot.append({q: np.full((a.boot, n), np.nan) for q in QUANTITIES})
            for q in QUANTITIES:
                boot[-1][q][:, k[k >= 0]] = e[q][:, k >= 0]
    print(f"{a.scene}, noise {a.noise:g}: {a.trials} trials, lost in >= half: "
          f"{lost.tolist()} ({np.round(ref['freq'][lost], 2).tolist()} Hz); "
          f"{a.worlds} bootstrap worlds x {a.boot}; {time.perf_counter() - t0:.0f} s")
    print("| quantity | mode | exact | bias/sd: exact | without lost | bootstrap (worlds) "
          "| sd exact / sd bootstrap |")
    print("|---|---|---|---|---|---|---|")
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # modes lost in every trial
        for q in QUANTITIES:
            m, s = _robust(full[q])
            m2, s2 = _robust(wo[q])
            for j in np.flatnonzero(np.abs(m / s) > 2):
                mb, sb = zip(*(_robust(b[q][:, j]) for b in boot), strict=True)
                print(f"| {q} | {j} | {ref[q][j]:.4g} | {m[j] / s[j]:+.1f} | "
                      f"{m2[j] / s2[j]:+.1f} | "
                      + " ".join(f"{u / v:+.1f}" for u, v in zip(mb, sb, strict=True)) + " | "
                      + " ".join(f"{s[j] / v:.2f}" for v in sb) + " |")

if __name__ == "__main__":
    main()
