"""Input checks shared by every stage: shapes and finiteness, with messages that say the fix."""

from __future__ import annotations

import numpy as np

from .errors import IdentificationError


def real_array(x: object, name: str, ndim: int | None = None) -> np.ndarray:
    """``x`` as a finite float array of ``ndim`` dimensions, or a clear error."""
    return _numeric(x, name, ndim, float, "a real numeric array")


def complex_array(x: object, name: str, ndim: int | None = None) -> np.ndarray:
    """``x`` as a finite complex array of ``ndim`` dimensions, or a clear error."""
    return _numeric(x, name, ndim, complex, "a numeric array")


def _numeric(x: object, name: str, ndim: int | None, dtype: type, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"{name} must be {what} ({exc})") from None
    _check(a, name, ndim)
    return a


def _check(a: np.ndarray, name: str, ndim: int | None) -> None:
    if ndim is not None and a.ndim != ndim:
        raise IdentificationError(
            f"{name} must have {ndim} dimension(s), got shape {a.shape}"
        )
    if a.size == 0:
        raise IdentificationError(f"{name} is empty (shape {a.shape})")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))
        first = tuple(int(i) for i in bad[0])
        raise IdentificationError(
            f"{name} holds {len(bad)} NaN/inf value(s), first at index {first}: "
            "remove or interpolate those samples before identification"
        )


def positive_float(x: object, name: str) -> float:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise IdentificationError(f"{name} must be a positive number, got {x!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise IdentificationError(f"{name} must be a positive finite number, got {x!r}")
    return v


def index_list(
    idx: object, name: str, upper: int, what: str
) -> np.ndarray:
    """Unique integer indices in ``[0, upper)``, in the order given."""
    try:
        a = np.atleast_1d(np.asarray(idx))
    except (TypeError, ValueError):
        raise IdentificationError(f"{name} must be a list of integer indices") from None
    if a.size == 0:
        raise IdentificationError(f"{name} is empty: give at least one {what} index")
    if not np.issubdtype(a.dtype, np.integer):
        raise IdentificationError(f"{name} must hold integers, got {a.tolist()!r}")
    bad = [int(i) for i in a if i < 0 or i >= upper]
    if bad:
        raise IdentificationError(
            f"{name} {bad} out of range: there are {upper} {what}s (indices 0..{upper - 1})"
        )
    if len(set(a.tolist())) != a.size:
        raise IdentificationError(f"{name} has repeated indices: {a.tolist()}")
    return a.astype(int)


def symmetrize(a: np.ndarray) -> np.ndarray:
    """Symmetric part of a matrix that is symmetric in exact arithmetic (drops round-off)."""
    return 0.5 * (a + a.T)
