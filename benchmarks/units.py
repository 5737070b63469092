"""The one time unit every benchmark states its timings in.

A thin LAPACK SVD (gesdd) of a random 2700 x 300 matrix on one BLAS thread (about 0.06-0.08 s
on the project's 2-core machines when quiet). The shared machines vary 3-10x from run to run,
so a time means something only as a ratio to this unit measured in the same run, next to it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits


def unit_seconds(repeats: int = 5, clock: Callable[[], float] = time.perf_counter) -> float:
    """Median wall time, s, of a thin gesdd SVD of a seeded random 2700 x 300 matrix on one
    BLAS thread (the median, not the best: a loaded machine's unit is what the job beside it
    also met). ``clock=time.process_time`` gives its CPU time instead, the unit to state
    CPU times in (less disturbed by other jobs than wall time)."""
    a = np.random.default_rng(0).standard_normal((2700, 300))
    ts = []
    with threadpool_limits(limits=1):
        for _ in range(repeats):
            t0 = clock()
            sla.svd(a, full_matrices=False, lapack_driver="gesdd", check_finite=False)
            ts.append(clock() - t0)
    return float(np.median(ts))
