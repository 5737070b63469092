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
    if dtype is float:
        # np.asarray(complex, dtype=float) drops the imaginary part with only a warning:
        # refuse instead of identifying from half the data.
        raw = np.asarray(x) if not isinstance(x, np.ndarray) else x
        if np.iscomplexobj(raw):
            nz = raw.size and bool(np.any(np.imag(raw) != 0))
            if nz:
                raise IdentificationError(
                    f"{name} is complex (dtype {raw.dtype}): the method needs real data; pass "
                    "the real pulse response (e.g. the inverse FFT of a two-sided FRF is real) "
                    "or np.real(...) if the imaginary part is round-off"
                )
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


def positive_int(x: object, name: str) -> int:
    """``x`` as a positive int; ``True``/``False`` and floats are refused (``True`` is an
    ``int`` in Python and would silently mean 1)."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) or x < 1:
        raise IdentificationError(f"{name} must be a positive integer, got {x!r}")
    return int(x)


def check_collocated_pairs(c: np.ndarray, b: np.ndarray, lam: np.ndarray,
                           pairs: list[tuple[int, int]]) -> None:
    """Refuse an input/output pair that cannot be a collocated force/displacement pair.

    For displacement outputs ``y = H q`` and forces ``M q'' + ... = F u``, the first
    non-zero Markov parameter of the continuous model is ``C A B = H M^-1 F``. At a
    collocated pair (``H_k = F_j^T``) it is positive for any positive definite M; at two
    different DOFs of a diagonal mass it is zero. In modal form
    ``(C A B)_kj = sum_i 2 Re(c_ki b_ij lam_i)``: the ratio of that sum to the sum of the
    terms' magnitudes is measured 0.49-1.0 on genuinely collocated pairs (random
    non-proportional systems, every scene) and below 1e-12 on non-collocated ones, so a
    ratio under 0.1 is refused. Caught here rather than later as an unexplained failure
    of the correction.

    Parameters
    ----------
    c : (p, n) complex modal output columns; b : (n, m) modal input rows; lam : (n,)
        eigenvalues, rad/s. pairs : (input, output) index pairs.
    """
    for j, k in pairs:
        terms = 2 * np.real(c[k, :] * b[:, j] * lam)
        scale = float(np.abs(terms).sum())
        ratio = float(terms.sum()) / scale if scale > 0 else 0.0
        if ratio < 0.1:
            raise IdentificationError(
                f"input {j} and output {k} do not look collocated: the first response of "
                f"output {k} to a force at input {j} (C A B = H M^-1 F, positive at a "
                f"collocated pair) is {ratio:+.2g} of its modal terms' magnitude: check "
                "the collocated mapping (input index: output index of the displacement "
                "sensor at the force's DOF and direction) and the sensor's sign"
            )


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
