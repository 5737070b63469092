"""What the intervals' unmodelled-dynamics term costs against the bootstrap (issue 11).

On one record per cell (the coverage study's: the scene's exact Markov parameters plus
white noise of 1 % / 5 % of each channel's RMS, seed 0; ERA at 2n), CPU time (process time,
robust to the other jobs on a shared machine) of ``modal_intervals(n_boot=30)`` without
and with ``unmodelled=True``, interleaved, and of the term's own work
(``identification.residual_refit.unmodelled_refit``: the residual's matched filter and the
refit) alone; medians; the bootstrap also in units of a thin 2700 x 300 SVD. BLAS pinned
to one thread.

Run: ``python -m benchmarks.bench_unmodelled [--repeats N]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from benchmarks.units import unit_seconds
from identification.residual_refit import unmodelled_refit
from identification.uncertainty import modal_intervals, noise_level

CELLS = (("planar_truss_36dof", 0.05), ("planar_truss_36dof", 0.01), ("chain", 0.05),
         ("spring_mass_3dof", 0.05))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="interleaved rounds per cell")
    repeats = ap.parse_args(argv if argv is not None else []).repeats
    with threadpool_limits(1):
        print(f"thin-SVD unit (2700 x 300, 1 thread) measured before each cell; "
              f"{repeats} rounds")
        print(f"{'cell':<26} {'bootstrap':>10} {'with term':>10} {'ratio':>6} "
              f"{'term alone':>11} {'of bootstrap':>13} {'units':>6}")
        for name, noise in CELLS:
            scene = scenes.load(name)
            mk = scenes.markov_parameters(scene)
            rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
            x = mk + noise * rms * np.random.default_rng(0).standard_normal(mk.shape)
            x[0] = mk[0]
            r = idn.era(x, dt=scene.dt, order=2 * scene.n)
            unit = unit_seconds(clock=time.process_time)  # the times below are CPU times
            times: dict[str, list[float]] = {"off": [], "on": [], "term": []}
            for _ in range(repeats):
                for key in ("off", "on", "term"):
                    start = time.process_time()
                    if key == "term":
                        unmodelled_refit(x, r, idn.complex_modes_discrete(r), noise_level(x, r))
                    else:
                        modal_intervals(x, scene.dt, 2 * scene.n, scene.collocated, n_boot=30,
                                        seed=1, realization=r, unmodelled=key == "on")
                    times[key].append(time.process_time() - start)
            a, b, c = (float(np.median(times[k])) for k in ("off", "on", "term"))
            print(f"{name + f' {noise:g}':<26} {a:>9.2f}s {b:>9.2f}s {b / a:>5.2f}x {c:>10.2f}s "
                  f"{100 * c / a:>12.1f}% {a / unit:>6.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
