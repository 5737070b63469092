"""The one time unit every benchmark states its timings in.

A thin LAPACK SVD (gesdd) of a random 2700 x 300 matrix on one BLAS thread (about 0.06-0.08 s
on the project's 2-core machines when quiet). The shared machines vary 3-10x from run to run,
so a time means something only as a ratio to this unit measured in the same run, next to it.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits


def unit_seconds(repeats: int = 5) -> float:
    """Median wall time, s, of a thin gesdd SVD of a seeded random 2700 x 300 matrix on one
    BLAS thread (the median, not the best: a loaded machine's unit is what the job beside it
    also met)."""
    a = np.random.default_rng(0).standard_normal((2700, 300))
    ts = []
    with threadpool_limits(limits=1):
        for _ in range(repeats):
            t0 = time.perf_counter()
            sla.svd(a, full_matrices=False, lapack_driver="gesdd", check_finite=False)
            ts.append(time.perf_counter() - t0)
    return float(np.median(ts))
