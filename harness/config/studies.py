"""Tuned sizes of the studies (sweep, dataset), once, with their meaning.

``STUDIES`` is the default.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TaskSizing:
    """How a study splits its work into tasks for :mod:`harness.runner`.

    Dask costs ~4-6 ms per task, a process pool ~0.4 ms (engineering facts), against
    ~0.1-2 s of identification per sweep trial and ~15 ms per dataset file.
    """

    #: Fewest tasks per worker where there is work enough: the last tasks are short, so
    #: no worker idles while another finishes a long one (one of two workers idled 39 % of
    #: a 12-trial sweep made of one task of 10 trials and one of 2).
    tasks_per_worker: int = 4
    #: Most sweep trials per task: what an interruption loses per worker.
    sweep_chunk: int = 10
    #: Most dataset files per task: what an interruption loses per worker.
    dataset_files: int = 16


@dataclass(frozen=True)
class StudiesConfig:
    """Every tuned size of :mod:`harness.studies`."""

    tasks: TaskSizing = field(default_factory=TaskSizing)


#: The defaults.
STUDIES = StudiesConfig()

__all__ = ["STUDIES", "StudiesConfig", "TaskSizing"]
