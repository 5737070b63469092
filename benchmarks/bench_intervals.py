"""What the 90 % intervals cost: ``identify`` with and without the bootstrap (issue 11).

``harness.pipeline.identify.identify`` on the 3-DOF system, the chain and the 36-DOF truss
at 1 % noise (each simulated once with MuJoCo, not timed), with ``n_boot=0`` (point
estimates, gates and methods from the point values) and with the default ``n_boot``
(:data:`harness.pipeline.trust.N_BOOT` replicates), interleaved, medians; the ratio is the
cost of the intervals relative to the identification without them, plus the same in units
of a thin LAPACK SVD of a random 2700 x 300 matrix, and the cost of one replicate
(``(with - without) / n_boot``) in units. The unit is measured before each scene's rounds.
BLAS pinned to one thread.

Run: ``python -m benchmarks.bench_intervals [--repeats N]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

import scenes
from benchmarks.units import unit_seconds
from harness.pipeline.identify import identify
from harness.pipeline.trust import N_BOOT
from harness.simulation.mujoco_tests import simulate_experiment

SCENES = ("spring_mass_3dof", "chain", "planar_truss_36dof")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv if argv is not None else [])
    with threadpool_limits(1):
        unit = unit_seconds()
        print(f"unit (thin SVD 2700 x 300, 1 thread): {unit * 1e3:.1f} ms; "
              f"n_boot = {N_BOOT}")
        print(f"{'scene':<20} {'no intervals':>13} {'with intervals':>15} {'ratio':>7} "
              f"{'units (with)':>13} {'units/replicate':>16}")
        for name in SCENES:
            exp = simulate_experiment(scenes.load(name), noise=0.01, seed=0)
            unit = unit_seconds()
            t0, t1 = [], []
            for _ in range(args.repeats):
                for n_boot, ts in ((0, t0), (N_BOOT, t1)):
                    start = time.perf_counter()
                    identify(exp, n_boot=n_boot)
                    ts.append(time.perf_counter() - start)
            a, b = float(np.median(t0)), float(np.median(t1))
            per = (b - a) / N_BOOT / unit
            print(f"{name:<20} {a:>12.2f}s {b:>14.2f}s {b / a:>6.1f}x {b / unit:>13.0f} "
                  f"{per:>16.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
