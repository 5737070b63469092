"""Study throughput: wall time per trial of a truss noise sweep, dataset files per second.

Every time is quoted in units of one thin LAPACK SVD of a random 2700 x 300 matrix on one
BLAS thread (``benchmarks.units``: median of 5), measured in the same run: the machines are
shared, so only ratios to a reference measured alongside are repeatable (engineering facts).
The sweep's workers pin BLAS to one thread themselves.

``python -m benchmarks.bench_sweep [--trials 10] [--noise 0,0.01] [--workers 2,...]
[--scheduler local|processes] [--dataset-seeds 8]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.units import unit_seconds


def bench_sweep(trials: int, noise: tuple[float, ...], workers: int,
                scheduler: str | None = None) -> dict[str, float]:
    """Wall time of a fresh truss sweep (no resume) with ``workers`` local processes."""
    from harness.studies.sweep import run_sweep

    kw = {} if scheduler is None else {"scheduler": scheduler}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep("planar_truss_36dof", noise, trials, Path(tmp) / "sweep",
                        n_workers=workers, progress=False, **kw)
        wall = time.perf_counter() - t0
    n = len(res.trials)
    return {"wall_s": wall, "trials": n, "per_trial_s": wall / n,
            "failed": sum(t.failed for t in res.trials)}


def bench_dataset(seeds: int, workers: int) -> dict[str, float]:
    """Files per second of a fresh dataset (chain and 3-DOF scenes, two noise levels)."""
    from harness.studies.dataset import generate_dataset

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = generate_dataset(["spring_mass_3dof", "chain"], [0.0, 0.01], seeds,
                               Path(tmp) / "ds", workers=workers)
        wall = time.perf_counter() - t0
    return {"wall_s": wall, "files": len(res.generated),
            "files_per_s": len(res.generated) / wall}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_sweep")
    p.add_argument("--trials", type=int, default=10, help="seeds per noise level (10); 0 "
                   "skips the sweep")
    p.add_argument("--noise", default="0.005,0.01", help="noise levels (0.005,0.01)")
    p.add_argument("--workers", default="2", help="comma-separated local worker counts (2)")
    p.add_argument("--scheduler", default=None, help="'local' (Dask) or 'processes'")
    p.add_argument("--dataset-seeds", type=int, default=8, help="dataset seeds (8); 0 skips")
    a = p.parse_args(argv)
    noise = tuple(float(x) for x in a.noise.split(","))
    # the machines are shared and their load drifts over minutes: each figure is against
    # the mean of the units measured just before and just after it
    for w in (int(x) for x in a.workers.split(",")) if a.trials else ():
        u0 = unit_seconds()
        r = bench_sweep(a.trials, noise, w, a.scheduler)
        unit = (u0 + unit_seconds()) / 2
        print(f"unit: thin SVD 2700x300, 1 BLAS thread = {unit * 1e3:.1f} ms (before "
              f"{u0 * 1e3:.1f})")
        u = r["per_trial_s"] / unit
        print(f"truss sweep, {r['trials']} trials ({a.trials} x noise {a.noise}), {w} "
              f"worker(s): {r['wall_s']:.1f} s wall, {r['per_trial_s']:.2f} s = {u:.1f} units "
              f"per trial, {u * w:.1f} worker-units per trial; {r['failed']} failed")
    if a.dataset_seeds:
        for w in (1, 2):
            u0 = unit_seconds()
            r = bench_dataset(a.dataset_seeds, w)
            unit = (u0 + unit_seconds()) / 2
            print(f"dataset, {r['files']} files (3-DOF + chain, noise 0 and 0.01), {w} "
                  f"worker(s): {r['wall_s']:.2f} s, {r['files_per_s']:.1f} files/s, "
                  f"{r['wall_s'] / r['files'] / unit:.2f} units per file")


if __name__ == "__main__":
    main()
