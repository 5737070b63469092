"""Where a study's tasks run: in this process, a local process pool, a local Dask cluster, or
an existing Dask scheduler; one interface for all four.

``with open_runner(backend) as r:`` gives a :class:`Runner` with ``call`` (one task, waited
for: e.g. the one simulation a sweep shares), ``share`` (an object every task gets, sent to
each worker once where the backend can) and ``map`` (tasks whose results are handed to a
callback as they finish, in the calling process: the client writes the results, so with a
remote scheduler the workers need not share its file system).

Worker processes ignore SIGINT: a Ctrl-C reaches only this process, which cancels the
tasks and closes the workers, so the user sees one line instead of one traceback per worker
process (about 70 lines for two Dask workers).

Per-task overhead (engineering facts): ~0.4 ms for the process pool, ~4-6 ms for Dask, so a
task should be at least tens of milliseconds of work.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

from harness.errors import HarnessError
from identification.uncertainty import default_workers  # one per core this process may use

#: One progress type everywhere: called with one human-readable line.
Progress = Callable[[str], None]

#: Backend kinds, see :func:`choose_backend`.
KINDS = ("inline", "processes", "dask-local", "dask")


def quiet(_line: str) -> None:
    """A :data:`Progress` that drops every line."""


def to_stderr(line: str) -> None:
    """A :data:`Progress` that prints each line on stderr at once (visible when piped)."""
    print(line, file=sys.stderr, flush=True)


def as_progress(progress: Progress | bool | None) -> Progress:
    """A :data:`Progress` from a callback, or from the older bool (True prints on stderr)."""
    if progress is None or progress is False:
        return quiet
    if progress is True:
        return to_stderr
    if not callable(progress):
        raise HarnessError(f"progress must be a callable taking one line, got {progress!r}")
    return progress


@dataclass(frozen=True)
class Backend:
    """Where tasks run: ``kind`` one of :data:`KINDS`, ``workers`` processes (local kinds),
    ``address`` of the scheduler (``dask``)."""

    kind: str
    workers: int = 1
    address: str | None = None

    @property
    def description(self) -> str:
        if self.kind == "inline":
            return "this process"
        if self.kind == "processes":
            return f"a local process pool of {self.workers} worker(s)"
        if self.kind == "dask-local":
            return f"a local Dask cluster of {self.workers} worker process(es)"
        return f"the Dask scheduler {self.address}"


def choose_backend(scheduler: str | None, workers: int | None,
                   default: str = "processes") -> Backend:
    """The backend for a ``scheduler`` argument and a worker count.

    Parameters
    ----------
    scheduler : None (``default``), ``"processes"`` (a local process pool), ``"local"`` (a
        local Dask ``LocalCluster``) or a Dask scheduler address ``"tcp://host:8786"``.
    workers : local worker processes (default one per core); ignored with an address. One
        local process pool worker runs the tasks in this process.
    default : ``"processes"`` or ``"local"``.
    """
    if isinstance(workers, bool) or (workers is not None and int(workers) < 1):
        raise HarnessError(f"workers must be a positive integer, got {workers!r}")
    n = int(workers) if workers is not None else default_workers()
    which = default if scheduler is None else str(scheduler)
    if which == "processes":
        return Backend("inline" if n == 1 else "processes", n)
    if which == "local":
        return Backend("dask-local", n)
    if "://" in which:
        return Backend("dask", n, which)
    raise HarnessError(f"scheduler must be 'processes', 'local' or an address like "
                       f"tcp://host:8786, got {scheduler!r}")


def _ignore_sigint() -> None:
    # worker processes: Ctrl-C is the client's to handle (see the module docstring)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while child processes start: an ignored signal stays ignored across
    fork and exec, so the Dask worker processes started meanwhile never see Ctrl-C."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: cannot touch signals, start as they are
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


class Runner:
    """Runs tasks on one backend; made by :func:`open_runner`, valid inside its ``with``."""

    def __init__(self, backend: Backend, pool=None, client=None) -> None:
        self.backend = backend
        self._pool = pool
        self._client = client

    @property
    def workers(self) -> int:
        """Workers the tasks spread over (those a scheduler has now, for an address)."""
        if self._client is not None and self.backend.kind == "dask":
            return max(1, len(self._client.scheduler_info().get("workers", {})))
        return self.backend.workers

    def call(self, fn: Callable, *args, **kwargs):
        """``fn(*args, **kwargs)`` on a worker; waits and returns its result."""
        if self._client is not None:
            return self._client.submit(fn, *args, pure=False, **kwargs).result()
        if self._pool is not None:
            return self._pool.submit(fn, *args, **kwargs).result()
        return fn(*args, **kwargs)

    def preload(self, modules: Sequence[str]) -> None:
        """Import ``modules`` on every Dask worker now (no-op on other backends), so that
        the first tasks do not each pay for it; the caller can overlap it with its own
        work (a sweep's shared simulation runs in a thread meanwhile)."""
        if self._client is not None:
            self._client.run(_import_modules, tuple(modules))

    def share(self, obj):
        """A handle for ``obj`` to pass in ``map``'s ``shared``: on Dask, one copy per
        worker (scattered, kept alive by the caller's reference); elsewhere ``obj``."""
        if self._client is not None:
            return self._client.scatter(obj, broadcast=True, hash=False)
        return obj

    def map(self, fn: Callable, tasks: Sequence, on_result: Callable[[object, object], None],
            *, shared: Mapping | None = None,
            on_error: Callable[[object, BaseException], None] | None = None) -> None:
        """Run ``fn(task, **shared)`` for every task; ``on_result(task, result)`` in this
        process as each finishes (first tasks first where the backend schedules by priority).

        ``on_error(task, exc)`` handles a task that raised (or whose worker died); without it
        the first error cancels the rest and is raised. A KeyboardInterrupt cancels every
        task not yet finished and propagates.
        """
        shared = dict(shared or {})
        if self._client is not None:
            from distributed import as_completed

            futures = {}
            for i, task in enumerate(tasks):
                key = f"{getattr(fn, '__name__', 'task')}-{i}-{os.getpid()}-{time.monotonic_ns()}"
                futures[self._client.submit(fn, task, pure=False, priority=-i, key=key,
                                            **shared)] = task
            completed = as_completed(futures)
        elif self._pool is not None:
            import concurrent.futures as cf

            # submit() spawns the workers; started with SIGINT ignored, a Ctrl-C that comes
            # while one is still importing (before its initializer) cannot print its traceback
            with _sigint_ignored():
                futures = {self._pool.submit(fn, task, **shared): task for task in tasks}
            completed = cf.as_completed(futures)
        else:
            for task in tasks:
                try:
                    result = fn(task, **shared)
                except Exception as exc:
                    if on_error is None:
                        raise
                    on_error(task, exc)
                    continue
                on_result(task, result)
            return
        try:
            for fut in completed:
                try:
                    result = fut.result()
                except Exception as exc:  # a task's error or a lost worker
                    if on_error is None:
                        raise
                    on_error(futures[fut], exc)
                    continue
                on_result(futures[fut], result)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


@contextlib.contextmanager
def open_runner(backend: Backend) -> Iterator[Runner]:
    """A :class:`Runner` on ``backend``; its pool or local cluster is closed on exit.

    Raises
    ------
    HarnessError
        When a scheduler address cannot be reached or has no worker within 60 s.
    """
    if backend.kind == "inline":
        yield Runner(backend)
        return
    if backend.kind == "processes":
        import concurrent.futures as cf
        import multiprocessing as mp

        # spawn: a fork of a parent that has run MuJoCo/BLAS threads can deadlock
        pool = cf.ProcessPoolExecutor(max_workers=backend.workers,
                                      mp_context=mp.get_context("spawn"),
                                      initializer=_ignore_sigint)
        ok = False
        try:
            yield Runner(backend, pool=pool)
            ok = True
        finally:
            pool.shutdown(wait=True, cancel_futures=not ok)
        return
    from distributed import Client, LocalCluster

    if backend.kind == "dask-local":
        # one single-threaded process per worker: part of identification is Python and holds
        # the GIL, and one BLAS thread per core leaves no contention
        with _sigint_ignored():
            cluster = LocalCluster(n_workers=backend.workers, threads_per_worker=1,
                                   processes=True,
                                   # a random port: 8787 may be taken by another cluster
                                   dashboard_address=":0",
                                   # CRITICAL, not ERROR: on Ctrl-C a worker whose heartbeat
                                   # finds the scheduler gone logs "Failed to communicate
                                   # with scheduler during heartbeat" at ERROR with a
                                   # traceback (seen in a fresh-clone make test); a task's
                                   # own failure still reaches the client as its exception
                                   silence_logs=logging.CRITICAL)
        try:
            with Client(cluster) as client:
                yield Runner(backend, client=client)
        finally:
            _quiet_close(cluster)
        return
    try:
        client = Client(backend.address, timeout="15s")
    except (OSError, TimeoutError) as exc:
        raise HarnessError(f"cannot reach the Dask scheduler at {backend.address!r}: "
                           f"{exc}") from exc
    with client:
        if not client.scheduler_info().get("workers"):
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError as exc:
                raise HarnessError(f"the Dask scheduler at {backend.address!r} has no "
                                   "workers (none joined within 60 s)") from exc
        yield Runner(backend, client=client)


def _import_modules(modules: tuple[str, ...]) -> None:
    import importlib

    for name in modules:
        importlib.import_module(name)


def _quiet_close(cluster) -> None:
    """Close a LocalCluster without the warnings its workers log when closed mid-task."""
    names = ("distributed", "distributed.nanny", "distributed.worker", "distributed.scheduler",
             "distributed.core", "distributed.comm")
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        cluster.close()
    finally:
        for lg, lv in zip(loggers, levels, strict=True):
            lg.setLevel(lv)


__all__ = ["Backend", "KINDS", "Progress", "Runner", "as_progress", "choose_backend",
           "default_workers", "open_runner", "quiet", "to_stderr"]
