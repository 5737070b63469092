"""The harness's own errors. Libraries raise these (or ``ValueError`` subclasses of their
own, such as :class:`~harness.data.experiment.ExperimentError`); the CLI (:mod:`harness.cli`)
turns every one of them into one line on stderr and exit code 2, never a traceback.

Messages name the problem and the fix in library terms (an argument, a file, a record),
never a command-line flag: the CLI adds the flag where it knows it.
"""

from __future__ import annotations


class HarnessError(ValueError):
    """Base of the harness's errors: the input cannot be used as given."""


class UserError(HarnessError):
    """An error in what the user asked for (arguments, files); printed without a traceback."""
