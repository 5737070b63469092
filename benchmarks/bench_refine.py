"""What the maximum-likelihood refinement costs (``identify(..., refine="ml")``).

The truss at 1 % and 5 % noise (the sweep's trials, seed 0): CPU time (process time,
robust to other jobs on a shared machine) of ``identify`` with ``refine="none"`` and
``"ml"``, interleaved, without intervals (``n_boot=0``) and with the default 30
replicates on one thread (each replicate refines too), and of the refinement alone
(``identification.uncertainty.refined_group_modes`` of the group's modes); medians, in
units of the thin 2700 x 300 SVD's CPU time (``benchmarks.units.unit_seconds``) measured
in the same run. BLAS pinned to one thread.

Run: ``python -m benchmarks.bench_refine [--repeats N] [--no-boot]``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import scenes
from benchmarks.units import unit_seconds
from harness.pipeline.identify import identify
from harness.studies.trials import clean_run, with_noise
from identification.uncertainty import refined_group_modes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="interleaved rounds per cell")
    ap.add_argument("--no-boot", action="store_true", help="skip the runs with intervals")
    a = ap.parse_args(argv if argv is not None else [])
    warnings.simplefilter("ignore", RuntimeWarning)
    boots = (0,) if a.no_boot else (0, 30)
    with threadpool_limits(1):
        clean = clean_run(scenes.load("planar_truss_36dof"), {})
        print(f"{'cell':<14} {'n_boot':>6} {'none [u]':>9} {'ml [u]':>8} {'ratio':>6} "
              f"{'refinement alone [u]':>21}")
        for noise in (0.01, 0.05):
            exp = with_noise(clean, noise, 0)
            unit = unit_seconds(clock=time.process_time)
            for n_boot in boots:
                times: dict[str, list[float]] = {"none": [], "ml": [], "alone": []}
                for _ in range(a.repeats):
                    for key in ("none", "ml"):
                        t0 = time.process_time()
                        ident = identify(exp, n_boot=n_boot, boot_workers=1, refine=key)
                        times[key].append(time.process_time() - t0)
                    t0 = time.process_time()
                    refined_group_modes(ident.markov, ident.era, ident.all_modes.subset(
                        ident.physical), list(ident.subset))
                    times["alone"].append(time.process_time() - t0)
                none, ml, alone = (float(np.median(times[k])) / unit
                                   for k in ("none", "ml", "alone"))
                print(f"truss {noise:>5.0%}    {n_boot:>6} {none:>9.1f} {ml:>8.1f} "
                      f"{ml / none:>6.2f} {alone:>21.1f}", flush=True)
        print(f"unit: {unit:.4f} s CPU (thin 2700 x 300 SVD, one thread)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
