"""One runner for the studies that run many tasks (sweep, dataset).

:mod:`harness.runner.pool` runs tasks in this process, a local process pool, a local Dask
cluster or on an existing Dask scheduler, with one progress type; :mod:`harness.runner.store`
is the resumable store (one folder lock, atomic records with checksums, stale temporary
files cleaned). It knows nothing of what the tasks compute.
"""

from harness.runner.pool import (
    KINDS,
    Backend,
    Progress,
    Runner,
    as_progress,
    choose_backend,
    default_workers,
    open_runner,
    quiet,
    to_stderr,
)
from harness.runner.store import (
    FolderBusy,
    RecordStore,
    clean_stale_temps,
    folder_lock,
    sha256_file,
)

__all__ = ["Backend", "FolderBusy", "KINDS", "Progress", "RecordStore", "Runner",
           "as_progress", "choose_backend", "clean_stale_temps", "default_workers",
           "folder_lock", "open_runner", "quiet", "sha256_file", "to_stderr"]
