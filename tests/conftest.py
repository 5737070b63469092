"""Suite-wide settings: one BLAS thread per process.

On the 2-core CI machine multithreaded BLAS oversubscribes the cores when tests, Dask
workers and MuJoCo threads run together (measured: OKID tests 51-106 s with the default
threads under load, 10 s with one). Results do not depend on the thread count.
"""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield
