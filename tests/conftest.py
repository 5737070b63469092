"""Suite-wide settings: one BLAS thread per process; reproducible hypothesis runs.

On the 2-core CI machine multithreaded BLAS oversubscribes the cores when tests, Dask
workers and MuJoCo threads run together (measured: OKID tests 51-106 s with the default
threads under load, 10 s with one). Results do not depend on the thread count.

Hypothesis: the ``ci`` profile (loaded when the ``CI`` environment variable is set) is
derandomized, so CI runs the same examples every time; locally the ``dev`` profile draws
new examples (``--hypothesis-seed=N`` replays a run) and prints the reproduction blob of a
failure. Neither keeps an example database, so a clean clone behaves like any other.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings
from threadpoolctl import threadpool_limits

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", database=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield
