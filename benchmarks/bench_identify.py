"""``identify`` in SVD units, and ERA against its peers on exact and noisy data.

(a) ``harness.pipeline.identify.identify`` on the 36-DOF truss at 1 % noise (simulated once
    with MuJoCo, not timed), in units of a thin LAPACK SVD of a random 2700 x 300 matrix
    measured in the same run (issue 12's goal: <= 10 units, set before the bootstrap
    intervals existed: measured with ``n_boot=0`` and, separately, as called by default,
    its 30 replicates on the default worker threads and on one); ``harness.run`` of the
    same without figures: with ``n_boot=0`` judged against the goal (<= 45 units, set
    before the intervals), and with the intervals (default workers and one) reported
    beside it, not judged.
(b) ERA peers on the benchmark structure of :mod:`benchmarks.bench_era` (36 modes, 18
    outputs, 2 inputs, 4000 samples), order 72, both Hankel shapes (150 x 150 and
    150 x 900 blocks), exact data and 2 % noise: ``identification.era``; a plain thin-SVD
    ERA (H(0), H(1) formed, ``numpy.linalg.svd(full_matrices=False)``: the exact
    reference); python-control's ``eigensys_realization``; pyyeti's ERA core
    (``_H_generate`` + ``_state_space``: its Hankel and full SVD, without its plots and
    mode tables) when pyyeti is installed. Accuracy: on exact data the Markov parameters
    each realization reproduces; on both, the worst relative error of ``lam^2`` over the
    36 true modes (nearest identified pole) and the relative error of the 72nd singular
    value against the exact SVD's (the randomized SVD's weak point on noisy data).
    mdof and pyOMA2 are not measured: pyOMA2 is not on the package index this machine
    reaches, and mdof did not install within 90 s.

BLAS is pinned to one thread; repeats are interleaved; medians. Run:
``python -m benchmarks.bench_identify [--repeats N] [--skip-identify] [--skip-peers]
[--skip-run]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np
from threadpoolctl import threadpool_limits

import identification as idn
from benchmarks.bench_era import build_structure, markov_error, python_control_era
from benchmarks.units import unit_seconds

#: issue 12's goal for identify on the truss at 1 % noise, in thin-SVD units.
IDENTIFY_GOAL_UNITS = 10.0
#: issue 12's goal for ``harness.run`` of the same without figures, in thin-SVD units.
RUN_GOAL_UNITS = 45.0
SHAPES = ((150, 150), (150, 900))
NOISE = 0.02


def plain_era(markov: np.ndarray, dt: float, order: int, rows: int, cols: int):
    """Textbook ERA (Juang & Pappa 1985): form H(0) and H(1), thin SVD, truncate."""
    h0 = idn.block_hankel(markov, rows, cols)
    h1 = idn.block_hankel(markov, rows, cols, shift=1)
    u, s, vt = np.linalg.svd(h0, full_matrices=False)
    u, s, vt = u[:, :order], s[:order], vt[:order]
    sq = np.sqrt(s)
    p, m = markov.shape[1:]
    A = (u.T @ h1 @ vt.T) / sq[:, None] / sq[None, :]
    return idn.DiscreteRealization(A=A, B=(sq[:, None] * vt)[:, :m], C=(u * sq)[:p],
                                   D=markov[0].copy(), dt=dt), s


def pyyeti_era(markov: np.ndarray, dt: float, order: int, rows: int, cols: int):
    """pyyeti's ERA core on our data: its Hankel (``_H_generate``) and SVD
    (``_state_space``); ``resp[:, k, :]`` is our ``markov[1 + k]``."""
    from pyyeti.era import ERA

    e = ERA.__new__(ERA)
    resp = np.ascontiguousarray(np.transpose(markov[1:rows + cols + 1], (1, 0, 2)))
    e.resp, e.n_outputs, e.n_tsteps, e.n_inputs = resp, resp.shape[0], resp.shape[1], resp.shape[2]
    e.svd_tol = order
    e._H_generate(rows, cols)
    e._state_space()
    return idn.DiscreteRealization(A=e.A_hat, B=e.B_hat, C=e.C_hat, D=markov[0].copy(), dt=dt)


def worst_mode_error(r: idn.DiscreteRealization, lam_true: np.ndarray) -> float:
    """max over true modes of |lam_hat^2 - lam^2| / |lam^2| (nearest identified pole)."""
    z = np.linalg.eigvals(r.A).astype(complex)
    lam = np.log(z) / r.dt
    l2 = lam**2
    return float(max(np.min(np.abs(l2 - t**2)) / abs(t**2) for t in lam_true))


def _timed(fn: Callable[[], object]) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def bench_identify(repeats: int, unit: float, run: bool = True) -> list[str]:
    """identify() on the truss at 1 % noise (simulation excluded): without the bootstrap
    (``n_boot=0``, what a sweep trial runs and what issue 12's goal was set on) and as
    called by default (30 bootstrap replicates for the 90 % intervals, on the default
    worker threads and, for comparison, on one: the serial loop as before); and
    ``harness.run`` of the same without figures (simulation included): without the
    bootstrap (``n_boot=0``, like for like with the goal), by default, and on one worker.
    Wall time, CPU time of the process (all threads) and the 1-min load average."""
    import os

    import scenes
    from harness.pipeline.identify import identify
    from harness.pipeline.run_job import run as harness_run
    from harness.simulation.mujoco_tests import simulate_experiment
    from identification.uncertainty import default_workers

    workers = default_workers()
    exp = simulate_experiment(scenes.load("planar_truss_36dof"), noise=0.01, seed=0)
    identify(exp, n_boot=0)  # warm-up

    def truss_run(**kw):
        return harness_run("planar_truss_36dof", noise=0.01, seed=0, figures=False, **kw)

    jobs: dict[str, Callable[[], object]] = {
        "point": lambda: identify(exp, n_boot=0),
        "serial": lambda: identify(exp, boot_workers=1),
        "default": lambda: identify(exp),
    }
    if run:
        jobs |= {"run0": lambda: truss_run(n_boot=0), "run1": lambda: truss_run(boot_workers=1),
                 "run": lambda: truss_run()}
    # the machines are shared and their load drifts over seconds: each time is taken in
    # units of the mean of the unit measured just before and just after it
    ratios: dict[str, list[float]] = {k: [] for k in jobs}
    secs: dict[str, list[float]] = {k: [] for k in jobs}
    cpu: dict[str, list[float]] = {k: [] for k in jobs}
    load: list[float] = []
    out: dict[str, object] = {}
    for _ in range(repeats):  # interleaved
        for name, job in jobs.items():
            u0 = unit_seconds(3)
            c0 = time.process_time()
            t, out[name] = _timed(job)
            cpu[name].append(time.process_time() - c0)
            u = (u0 + unit_seconds(3)) / 2
            secs[name].append(t)
            ratios[name].append(t / u)
            load.append(os.getloadavg()[0])

    def med(name: str) -> tuple[float, float, float]:
        return (float(np.median(secs[name])), float(np.median(ratios[name])),
                float(np.median(cpu[name])))

    ident = out["point"]
    t, r, c = med("point")
    era = ident.era
    p, m = ident.markov.shape[1:]
    ok = "ok" if r <= IDENTIFY_GOAL_UNITS else "MISS"
    from harness.pipeline.scoring import score_typed_experiment

    sc = score_typed_experiment(ident, exp)
    macs = np.array([md.mac_cbsi for md in sc.modes])
    lines = [f"identify(truss, 1 % noise, n_boot=0): {t:.3f} s = {r:.1f} units, CPU {c:.2f} s "
             f"(goal <= {IDENTIFY_GOAL_UNITS:g}: {ok}); H(0) {era.rows * p} x {era.cols * m} "
             f"{era.svd_method}, {era.singular_values.size} triplets, order {era.A.shape[0]}, "
             f"{ident.physical.size} physical modes",
             f"  accuracy against the truth: {len(sc.modes)} of {sc.n_exact} modes paired, "
             f"CBSI MAC mean {macs.mean():.5f}, weakest {macs.min():.4f} (an exact SVD: 36, "
             "0.99061, 0.7627 on this record)"]
    same = all(np.array_equal(getattr(out["serial"].trust.intervals, k),
                              getattr(out["default"].trust.intervals, k), equal_nan=True)
               for k in ("freq_hz_lo", "freq_hz_hi", "zeta_lo", "xi_lo", "phi_c_hi"))
    for name, what in (("serial", "1 worker (the serial loop, as before)"),
                       ("default", f"{workers} worker(s), the default")):
        t, r, c = med(name)
        lines.append(f"identify(truss, 1 % noise), 30 bootstrap replicates on {what}: "
                     f"{t:.3f} s = {r:.1f} units, CPU {c:.2f} s")
    lines.append(f"  intervals identical on 1 and {workers} worker(s): {same}")
    if run:
        t, r, c = med("run0")
        ok = "ok" if r <= RUN_GOAL_UNITS else "MISS"
        lines.append(f"harness.run(truss, 1 % noise, figures=False, n_boot=0): {t:.3f} s = "
                     f"{r:.1f} units, CPU {c:.2f} s (goal <= {RUN_GOAL_UNITS:g}: {ok}; simulation "
                     "included, no bootstrap: the goal's like for like)")
        for name, what in (("run1", "1 worker"), ("run", f"{workers} worker(s), the default")):
            t, r, c = med(name)
            lines.append(f"harness.run(truss, 1 % noise, figures=False) with the 90 % intervals "
                         f"on {what}: {t:.3f} s = {r:.1f} units, CPU {c:.2f} s (not judged "
                         "against the goal: set before the intervals existed)")
    lines.append(f"(medians of {repeats} interleaved repeats, each against the unit measured "
                 f"just before and after it; 1-min load average {min(load):.2f}-{max(load):.2f} "
                 f"on {os.cpu_count()} cores)")
    return lines


def bench_peers(repeats: int, unit: float) -> list[str]:
    s = build_structure()
    order = 2 * s.lam.size
    rng = np.random.default_rng(5)
    noisy = s.markov + NOISE * s.markov[1:].std(axis=0, keepdims=True) * rng.standard_normal(
        s.markov.shape)
    peers: dict[str, Callable] = {
        "identification.era": lambda y, r, c: idn.era(y, s.dt, order, rows=r, cols=c),
        "plain thin-SVD ERA": lambda y, r, c: plain_era(y, s.dt, order, r, c)[0],
        "python-control": lambda y, r, c: python_control_era(y, s.dt, order, r, c),
    }
    try:
        import pyyeti.era  # noqa: F401

        peers["pyyeti ERA core"] = lambda y, r, c: pyyeti_era(y, s.dt, order, r, c)
    except ImportError:
        pass
    lines = [f"{'data':>6} {'Hankel':>9} {'peer':>20} {'time s':>8} {'units':>6} "
             f"{'vs idn':>7} {'Markov err':>10} {'worst lam^2':>11} {'sv72 err':>9}"]
    for label, y in (("exact", s.markov), (f"{100 * NOISE:g}%", noisy)):
        for rows, cols in SHAPES:
            _, s_exact = plain_era(y, s.dt, order, rows, cols)
            times: dict[str, list[float]] = {k: [] for k in peers}
            outs: dict[str, object] = {}
            for fn in peers.values():
                fn(y, rows, cols)  # warm-up
            for _ in range(repeats):
                for name, fn in peers.items():
                    t, outs[name] = _timed(lambda fn=fn, y=y, r=rows, c=cols: fn(y, r, c))
                    times[name].append(t)
            t_idn = float(np.median(times["identification.era"]))
            for name in peers:
                r = outs[name]
                t = float(np.median(times[name]))
                sv = getattr(r, "singular_values", None)
                sv_err = (abs(sv[order - 1] / s_exact[order - 1] - 1)
                          if sv is not None and sv.size >= order else float("nan"))
                lines.append(
                    f"{label:>6} {rows:>4}x{cols:<4} {name:>20} {t:>8.3f} {t / unit:>6.1f} "
                    f"{t / t_idn:>6.1f}x {markov_error(r, s.markov):>10.1e} "
                    f"{worst_mode_error(r, s.lam):>11.2e} {sv_err:>9.1e}")
    lines.append("(Markov err: max |Y_hat - Y_exact| / max |Y_exact|; worst lam^2: over the 36 "
                 "true modes; sv72 err: idn's 72nd singular value against the exact SVD's; "
                 "vs idn: time / idn.era's)")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_identify", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats (median)")
    ap.add_argument("--skip-identify", action="store_true", help="only the ERA peers")
    ap.add_argument("--skip-peers", action="store_true", help="only identify and run")
    ap.add_argument("--skip-run", action="store_true", help="without harness.run")
    args = ap.parse_args([] if argv is None else argv)
    with threadpool_limits(limits=1):
        unit = unit_seconds()
        lines = [f"unit: thin SVD of a random 2700 x 300 matrix, one BLAS thread = {unit:.4f} s"]
        if not args.skip_identify:
            lines += bench_identify(args.repeats, unit, run=not args.skip_run)
        if not args.skip_peers:
            lines += [""] + bench_peers(args.repeats, unit)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
