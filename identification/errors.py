"""The one exception type the identification raises for bad input or failed solves."""

from __future__ import annotations


class IdentificationError(ValueError):
    """Input the method cannot use, or a solve that did not converge.

    The message names the problem and what to do about it. It subclasses
    :class:`ValueError` so callers that already catch that keep working.
    """
