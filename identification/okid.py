"""Markov parameters from arbitrary input/output data: OKID.

(Over 500 lines on purpose: the observer fit, the order criterion, the persistent-excitation
checks and Juang's recursion are one estimator whose steps share the regressor layout.)

Observer/Kalman filter identification (OKID; Juang, Phan, Horta & Longman, "Identification of
observer/Kalman filter Markov parameters: theory and experiments", J. Guidance, Control and
Dynamics 16(2), 1993; Juang, *Applied System Identification*, Prentice Hall 1994, Ch. 6).

The sampled system is

    x[k+1] = A x[k] + B u[k],    y[k] = C x[k] + D u[k],

with ``y[k]`` the response at ``t = k dt`` and ``u[k]`` held constant over ``[k dt, (k+1) dt)``
(zero-order hold), ``m`` inputs, ``p`` outputs, ``n`` states. Its Markov parameters are
``Y_0 = D`` and ``Y_k = C A^(k-1) B``: the response to a unit pulse held over one sample, the
convention ERA consumes.

Adding ``G (C x[k] + D u[k] - y[k]) = 0`` to the state equation gives the observer form

    x[k+1] = Abar x[k] + Bbar v[k],   Abar = A + G C,  Bbar = [B + G D, -G],  v = [u; y],

whose Markov parameters ``Ybar_j = C Abar^(j-1) Bbar`` are the coefficients of the ARX model
of observer order ``p_o``

    y[k] = D u[k] + sum_{j=1..p_o} Ybar_j v[k-j] + C Abar^p_o x[k-p_o].

With ``G`` chosen so that ``Abar^p_o`` is negligible (a deadbeat observer for noise-free data,
the steady Kalman filter for noisy data) the last term drops and the ``m + p_o (m + p)``
coefficients per output follow from one linear least-squares problem, for any input that is
rich enough (persistently exciting) and from any initial state: the first ``p_o`` samples of
each record only serve as regressors. The system Markov parameters then follow exactly from
the observer ones by the recursion of Juang (1994), Ch. 6 (derived in :func:`_recover_markov`).

Everything here is dimensionless in time: ``dt`` is not needed and not taken.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg

from .errors import IdentificationError

__all__ = ["OkidResult", "OrderSelection", "as_records", "okid"]

# Regressor columns above which the default search for the observer order stops: the one QR
# factorization that scores all candidate orders costs rows * columns**2.
_MAX_DEFAULT_COLUMNS = 1000
# For exact data the chosen order is the first whose residual is within this factor of the
# smallest candidate residual (the round-off floor, which creeps down slowly with the order).
_ROUNDOFF_FACTOR = 100.0


@dataclass(frozen=True)
class OrderSelection:
    """How the observer order was chosen from the data.

    Attributes
    ----------
    orders : (n_candidates,) int array, the candidate observer orders ``1 .. max``.
    relative_residual : (n_candidates,) one-step prediction residual of each candidate,
        ``||E||_F / ||Y||_F`` with every output scaled to unit RMS, all candidates fitted on the
        same equations (those from sample ``max`` of each record on).
    criterion : (n_candidates,) information criterion of each candidate (see ``rule``).
    rule : ``"exact-fit"`` when some candidate reproduced the data to ``exact_fit_tol`` (noise-
        free data: the smallest order on the round-off floor is taken), else ``"aic"`` or
        ``"bic"`` (the order minimizing it).
    chosen : the observer order used.
    """

    orders: np.ndarray
    relative_residual: np.ndarray
    criterion: np.ndarray
    rule: str
    chosen: int


@dataclass(frozen=True)
class OkidResult:
    """System and observer Markov parameters identified by :func:`okid`.

    Attributes
    ----------
    markov : (n_markov, p, m) system Markov parameters, ``markov[0] = D``,
        ``markov[k] = C A^(k-1) B`` (unit pulse held over one sample), in output units per input
        unit.
    observer_markov : (observer_order + 1, p, m + p) observer Markov parameters: ``[0] = [D, 0]``
        and ``[j] = C Abar^(j-1) [B + G D, -G]`` for ``j = 1 .. observer_order`` (Juang 1994,
        Ch. 6): the identified ARX coefficients of ``v[k-j] = [u[k-j]; y[k-j]]``.
    observer_gain_markov : (n_markov, p, p) observer gain Markov parameters ``[0] = 0`` and
        ``[k] = C A^(k-1) G`` (Juang 1994, Ch. 6); with the observability matrix of an ERA
        realization they give the observer (Kalman) gain ``G`` by least squares.
    observer_order : number of past samples ``p`` in the observer model.
    relative_residual : one-step prediction residual of the final fit, ``||E||_F / ||Y||_F`` with
        every output scaled to unit RMS (about the noise-to-signal ratio for noisy data,
        round-off for exact data).
    residual_rms : (p,) RMS of the one-step prediction error of each output, in output units.
    n_equations : number of equations (rows) of the least-squares problem, all records: the
        samples after the first ``observer_order`` of each record, or, when the order was
        chosen from the data, after the first ``max_observer_order`` (the fit reuses the
        factorization that scored the candidates).
    n_parameters : unknowns per output, ``m + observer_order (m + p)``.
    regressor_rank : numerical rank of the regressor. Below ``n_parameters`` is normal for
        noise-free data when ``observer_order * p`` exceeds the state dimension (the lagged
        outputs are then linearly dependent); the minimum-norm solution is used and gives the
        same system Markov parameters.
    input_condition : condition number of the lagged-input block of the regressor (inputs scaled
        to unit RMS); large means the input is barely persistently exciting.
    selection : how the observer order was chosen, or ``None`` when it was given.
    """

    markov: np.ndarray
    observer_markov: np.ndarray
    observer_gain_markov: np.ndarray
    observer_order: int
    relative_residual: float
    residual_rms: np.ndarray
    n_equations: int
    n_parameters: int
    regressor_rank: int
    input_condition: float
    selection: OrderSelection | None


Record = tuple[np.ndarray, np.ndarray]


def _as_2d(a: object, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if np.iscomplexobj(arr):
        raise IdentificationError(
            f"{name} is complex: time records must be real; pass the real signal"
        )
    try:
        arr = arr.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"{name} is not numeric ({exc}); pass a float array") from exc
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise IdentificationError(
            f"{name} has shape {arr.shape}: expected (N,) or (N, channels), samples along axis 0"
        )
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise IdentificationError(f"{name} is empty (shape {arr.shape}): pass recorded samples")
    bad = ~np.isfinite(arr)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise IdentificationError(
            f"{name} has {int(bad.sum())} non-finite values (first at sample {k}, channel {c}): "
            "remove or repair those samples (e.g. split the record there) before identification"
        )
    return arr


def as_records(u: object, y: object = None) -> tuple[Record, ...]:
    """Normalize the accepted forms of input/output data to a tuple of ``(u, y)`` records.

    Parameters
    ----------
    u, y : either one record, ``u`` of shape (N, m) (or (N,) for one input) and ``y`` of shape
        (N, p) (or (N,)) sampled at the same instants; or lists ``u = [u_1, u_2, ...]``,
        ``y = [y_1, y_2, ...]`` of numpy arrays, one per record (test); or ``u`` a list of
        ``(u_i, y_i)`` pairs (or one such pair) and ``y=None``. Records may differ in length,
        not in channel counts.

    Returns
    -------
    tuple of (u_i, y_i) float64 arrays of shapes (N_i, m) and (N_i, p), all finite.

    Raises
    ------
    IdentificationError
        For a sample-count or channel-count mismatch, non-finite or complex values, empty data.
    """
    if y is None and isinstance(u, tuple) and len(u) == 2 and not _is_pair(u[0]):
        u, y = u  # one (u, y) pair
    if y is None:
        if not isinstance(u, list | tuple) or len(u) == 0:
            raise IdentificationError(
                "y is None: pass u and y arrays, or u as a non-empty list of (u, y) pairs"
            )
        if not all(_is_pair(r) for r in u):
            raise IdentificationError("with y=None, u must be a list of (u, y) pairs")
        us = [r[0] for r in u]
        ys = [r[1] for r in u]
    elif _is_record_list(u) or _is_record_list(y):
        if not (_is_record_list(u) and _is_record_list(y)) or len(u) != len(y):
            raise IdentificationError(
                f"u is {_describe(u)} but y is {_describe(y)}: pass one array each, or lists of "
                "the same number of arrays (one per record)"
            )
        us, ys = list(u), list(y)
    else:
        us, ys = [u], [y]

    records = []
    for i, (ui, yi) in enumerate(zip(us, ys, strict=True)):
        tag = f" of record {i}" if len(us) > 1 else ""
        ua = _as_2d(ui, "u" + tag)
        ya = _as_2d(yi, "y" + tag)
        if ua.shape[0] != ya.shape[0]:
            hint = ""
            if ua.shape[1] > ua.shape[0] or ya.shape[1] > ya.shape[0]:
                hint = " (more channels than samples: did you pass (channels, N)? transpose it)"
            raise IdentificationError(
                f"u{tag} has {ua.shape[0]} samples but y{tag} has {ya.shape[0]}: u[k] and y[k] "
                f"must be sampled at the same instants, samples along axis 0{hint}"
            )
        records.append((ua, ya))
    m, p = records[0][0].shape[1], records[0][1].shape[1]
    for i, (ua, ya) in enumerate(records):
        if ua.shape[1] != m or ya.shape[1] != p:
            raise IdentificationError(
                f"record {i} has {ua.shape[1]} inputs and {ya.shape[1]} outputs but record 0 has "
                f"{m} and {p}: every record must measure the same channels"
            )
    return tuple(records)


def _is_record_list(x: object) -> bool:
    # Several records are a list/tuple of numpy arrays; a list of numbers is one channel.
    return isinstance(x, list | tuple) and len(x) > 0 and all(isinstance(a, np.ndarray) for a in x)


def _is_pair(x: object) -> bool:
    return isinstance(x, list | tuple) and len(x) == 2


def _describe(x: object) -> str:
    return f"a list of {len(x)} arrays" if _is_record_list(x) else "one array"


def _n_params(order: int, m: int, q: int) -> int:
    return m + order * (m + q)


def _n_rows(lengths: Sequence[int], first: int) -> int:
    return sum(max(n - first, 0) for n in lengths)


def _default_max_order(lengths: Sequence[int], m: int, q: int) -> int:
    """Largest order with at least two equations per unknown (plus q) and a bounded cost."""
    best = 0
    order = 1
    while _n_params(order, m, q) <= _MAX_DEFAULT_COLUMNS:
        if _n_rows(lengths, order) < 2 * _n_params(order, m, q) + q:
            break
        best = order
        order += 1
    return best


def _augmented(records: Sequence[Record], order: int, first: int) -> np.ndarray:
    """``[Phi Y]``: rows ``[u[k], v[k-1], ..., v[k-order], y[k]]``, ``v = [u, y]``, for
    ``k = first .. N-1`` of every record long enough, stacked.

    Fortran-ordered so that LAPACK factors it in place; filled one lag at a time (a shifted
    slice of the record per lag, no loop over samples).
    """
    usable = [(u, y) for u, y in records if u.shape[0] > first]
    m, q = usable[0][0].shape[1], usable[0][1].shape[1]
    c = _n_params(order, m, q)
    aug = np.empty((sum(u.shape[0] - first for u, _ in usable), c + q), order="F")
    row = 0
    for u, y in usable:
        n = u.shape[0] - first
        rows = slice(row, row + n)
        aug[rows, :m] = u[first:]
        for j in range(1, order + 1):
            col = m + (j - 1) * (m + q)
            aug[rows, col : col + m] = u[first - j : first - j + n]
            aug[rows, col + m : col + m + q] = y[first - j : first - j + n]
        aug[rows, c:] = y[first:]
        row += n
    return aug


def _input_block(aug: np.ndarray, order: int, m: int, q: int) -> np.ndarray:
    """Copy of the lagged-input columns ``[u[k], u[k-1], ..., u[k-order]]`` of ``[Phi Y]``."""
    cols = np.concatenate(
        [np.arange(m)] + [m + (j - 1) * (m + q) + np.arange(m) for j in range(1, order + 1)]
    )
    return aug[:, cols]


def _condition(block: np.ndarray) -> float:
    r = scipy.linalg.qr(block, mode="r", check_finite=False)[0]
    s = scipy.linalg.svdvals(r, check_finite=False)
    return float(np.inf) if s[-1] == 0.0 else float(s[0] / s[-1])


def _supported_order(u_block: np.ndarray, m: int, max_order: int, limit: float) -> int:
    """Largest order ``<= max_order`` whose lagged-input columns ``[u[k] .. u[k-order]]``
    (the leading ``m (order + 1)`` columns of ``u_block``) have condition number below
    ``limit``; 0 if none. The blocks are nested, so their condition number only grows with
    the order (singular-value interlacing): bisection."""
    lo, hi = 0, max_order
    if _condition(u_block[:, :m]) >= limit:
        return 0
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if _condition(u_block[:, : m * (mid + 1)]) < limit:
            lo = mid
        else:
            hi = mid - 1
    return lo


def _r_factor(aug: np.ndarray) -> np.ndarray:
    """R of ``[Phi Y] = Q R`` (blocked Householder QR, in place; Q is never formed)."""
    return scipy.linalg.qr(aug, mode="r", overwrite_a=True, check_finite=False)[0]


def _solve_from_r(
    r: np.ndarray, n_cols: int, y_col: int, rcond: float
) -> tuple[np.ndarray, int, np.ndarray]:
    """Least squares ``Phi[:, :n_cols] X = Y`` from the R factor of ``[Phi Y]``.

    With ``[Phi Y] = Q R`` the problem is ``R11 X = R12`` in the least-squares sense plus the
    residual ``R[n_cols:, Y]`` no X can reach; ``R11`` has the singular values of ``Phi``, so the
    minimum-norm, ``rcond``-truncated solution (``gelsy``) is that of the full problem, at the
    cost of an ``n_cols``-square solve. Returns X, the numerical rank, residual sum of squares
    per output.
    """
    r11 = r[:n_cols, :n_cols]
    r12 = r[:n_cols, y_col:]
    coef, _, rank, _ = scipy.linalg.lstsq(
        r11, r12, cond=rcond, lapack_driver="gelsy", check_finite=False
    )
    rss = np.sum((r12 - r11 @ coef) ** 2, axis=0) + np.sum(r[n_cols:, y_col:] ** 2, axis=0)
    return coef, int(rank), rss


def _select_order(
    r: np.ndarray,
    c_max: int,
    n_rows: int,
    total: float,
    m: int,
    q: int,
    criterion: str,
    exact_fit_tol: float,
) -> OrderSelection:
    """Score observer orders ``1 .. max`` from the R factor of ``[Phi_max Y]``.

    All candidates are fitted on the same equations (rows from the largest order on in each
    record), so their regressors are the leading columns of one matrix, and the residual of
    ``Y`` on the first ``c`` columns is ``R[c:, Y]``: every candidate costs one small product.
    """
    max_order = (c_max - m) // (m + q)
    r_y = r[:, c_max:]
    orders = np.arange(1, max_order + 1)
    rel = np.empty(orders.size)
    crit = np.empty(orders.size)
    penalty = 2.0 if criterion == "aic" else np.log(n_rows)
    # Floor on the residual covariance so that an exactly predicted output (round-off residual)
    # cannot drive log det to -inf; outputs are scaled to unit RMS, so this is 1e-12 relative.
    floor = 1e-24 * np.eye(q)
    for i, order in enumerate(orders):
        rest = r_y[_n_params(order, m, q) :]
        cov = rest.T @ rest / n_rows
        rel[i] = np.sqrt(max(np.trace(cov) * n_rows, 0.0) / total)
        crit[i] = n_rows * np.linalg.slogdet(cov + floor)[1] + penalty * q * _n_params(order, m, q)
    if rel.min() <= exact_fit_tol:
        # The residual of exact data falls to round-off in steps (a weakly observable part can
        # leave 1e-12 for an order or two): take the first order on the round-off floor.
        floor_level = min(exact_fit_tol, _ROUNDOFF_FACTOR * rel.min())
        chosen = int(orders[np.flatnonzero(rel <= floor_level)[0]])
        return OrderSelection(orders, rel, crit, "exact-fit", chosen)
    return OrderSelection(orders, rel, crit, criterion, int(orders[np.argmin(crit)]))


def _recover_markov(
    d: np.ndarray, hu: np.ndarray, hy: np.ndarray, n_markov: int
) -> tuple[np.ndarray, np.ndarray]:
    """System and observer-gain Markov parameters from the ARX (observer) coefficients.

    With ``hu[j-1] = C Abar^(j-1) (B + G D)`` and ``hy[j-1] = -C Abar^(j-1) G`` (coefficients of
    ``u[k-j]`` and ``y[k-j]``), the recursion of Juang (1994, Ch. 6) reads, for
    ``Z_k = [Y_k, Y^o_k]`` and observer order ``p``,

        Z_0 = [D, 0],   Z_k = [hu_k, -hy_k] + sum_{i=1..min(k, p)} hy_i Z_{k-i},

    with ``hu_k = hy_k = 0`` for ``k > p``: this is the pulse response of the ARX model, and
    ``Y^o_k = C A^(k-1) G``. Derivation: with ``Fbar(z) = C (zI - Abar)^-1 G`` and
    ``A = Abar - G C``, the Woodbury identity gives ``C (zI - A)^-1 = (I + Fbar)^-1 C (zI -
    Abar)^-1``, hence ``(I + Fbar) H = D + C (zI - Abar)^-1 (B + G D)`` for ``H(z) = D + C (zI -
    A)^-1 B`` and ``(I + Fbar) F = Fbar`` for ``F(z) = C (zI - A)^-1 G``; equal powers of
    ``z^-1`` give the recursion.
    """
    q, m = d.shape
    order = hu.shape[0]
    z = np.zeros((n_markov, q, m + q))
    z[0, :, :m] = d
    for k in range(1, n_markov):
        if k <= order:
            z[k, :, :m] = hu[k - 1]
            z[k, :, m:] = -hy[k - 1]
        lags = min(k, order)
        # z[k-1], z[k-2], ..., z[k-lags] paired with hy_1 .. hy_lags.
        z[k] += np.einsum("iab,ibc->ac", hy[:lags], z[k - lags : k][::-1])
    return z[:, :, :m], z[:, :, m:]


def okid(
    u: object,
    y: object = None,
    n_markov: int | None = None,
    observer_order: int | None = None,
    *,
    max_observer_order: int | None = None,
    criterion: Literal["aic", "bic"] = "aic",
    exact_fit_tol: float = 1e-8,
    rcond: float = 1e-10,
    input_condition_limit: float = 1e8,
) -> OkidResult:
    """System Markov parameters from arbitrary input/output records by OKID.

    Parameters
    ----------
    u, y : input (N, m) and output (N, p) samples at the same instants ``t = k dt`` (1-D arrays
        mean one channel), ``u[k]`` held over ``[k dt, (k+1) dt)``; or several records (tests):
        lists of arrays ``u=[u_1, ...], y=[y_1, ...]``, or ``u=[(u_1, y_1), ...]`` with ``y``
        omitted (``okid(records, n_markov=200)``), see :func:`as_records`. Each record's
        regression rows are built separately and stacked, so records need not join up in time.
        Units are kept: ``markov`` is in output units per input unit.
    n_markov : (required) number of system Markov parameters to return, ``Y_0 .. Y_{n-1}``; may
        exceed ``observer_order + 1`` (the recursion continues past it).
    observer_order : number of past samples ``p_o`` in the observer (ARX) model. For exact data
        it must satisfy ``p_o * p >= n`` (more precisely: at least the observability index of the
        ``n``-state system), for noisy data larger, so that ``Abar^p_o`` of the Kalman observer is
        negligible. ``None``: chosen from the data, see Notes.
    max_observer_order : largest candidate order when choosing it. Default: the largest order
        with at least two equations per unknown and at most 1000 unknowns per output. When
        the criterion's choice is not persistently excited (a band-limited input), the order
        is chosen again among those the input supports (condition of the lagged-input
        block below ``input_condition_limit / 10``).
    criterion : ``"aic"`` (default; Akaike, errs towards larger orders, which only cost variance
        in OKID) or ``"bic"`` (Schwarz; consistent, smaller orders) for noisy data.
    exact_fit_tol : relative one-step residual below which the data count as reproduced exactly.
    rcond : relative singular-value cutoff of the least-squares solve (complete orthogonal
        factorization, LAPACK ``gelsy``): smaller singular values of the unit-RMS-scaled regressor
        are treated as zero, which is what makes exact data with redundant lagged outputs solvable.
    input_condition_limit : largest accepted condition number of the lagged-input block.

    Returns
    -------
    OkidResult
        ``markov[0] = D``, ``markov[k] = C A^(k-1) B``, plus observer Markov parameters and fit
        diagnostics.

    Raises
    ------
    IdentificationError
        Shape/sample-count mismatch, non-finite values, an identically zero input channel, too
        few samples for the observer order, or an input that is not persistently exciting of
        order ``observer_order + 1`` (dependent channels, too few sinusoids, a constant).

    Notes
    -----
    Inputs and outputs are scaled to unit RMS per channel before the solve, so the rank and
    conditioning decisions do not depend on units; results are scaled back. Nothing is
    detrended: an output offset or drift the input does not explain (sensor offset, static
    preload) is not in the model; subtract it first.

    Choosing the observer order (``observer_order=None``): orders ``1 .. max_observer_order`` are
    fitted on the same equations by one QR factorization of ``[Phi Y]``. If some order
    reproduces the outputs to ``exact_fit_tol`` (noise-free data, where the deadbeat observer
    makes the ARX model exact), the smallest order whose residual is within a factor 100 of the
    smallest candidate residual (the round-off floor) is taken: it is the observability index,
    where the one-step prediction residual stops improving. Otherwise (noisy data: the residual
    keeps creeping down as orders are added) the order minimizing the information criterion
    ``N_eq log det(Sigma_p) + penalty * p_out * n_params(p_o)`` is taken, with ``Sigma_p`` the
    one-step residual covariance (scaled outputs), penalty 2 (AIC) or ``log N_eq`` (BIC).

    Persistent excitation: the lagged-input columns ``[u[k], ..., u[k-p_o]]`` must have full rank
    with condition number below ``input_condition_limit``; otherwise the Markov parameters are
    not determined by the data and an error says so. Rank deficiency in the lagged *outputs* is
    expected for exact data and harmless (minimum-norm solution).

    Solve and cost: one Householder QR of ``[Phi Y]`` (``N_eq x (m + p_o (m + p) + p)``, the
    regressor filled lag by lag, no loop over samples), then the rank-revealing
    ``gelsy`` solve of its small square ``R`` block; the QR also scores every candidate order.
    About 0.3 s for 18 outputs, 2 inputs, 4000 samples, ``p_o = 40`` (or the order chosen from
    1-49) on two cores; cost grows as ``N_eq (m + p_o (m + p))^2``.

    References
    ----------
    Juang, J.-N., Phan, M., Horta, L. G. and Longman, R. W. (1993), J. Guid. Control Dyn. 16(2),
    320-329. Juang, J.-N. (1994), *Applied System Identification*, Ch. 6.
    """
    records = as_records(u, y)
    m, q = records[0][0].shape[1], records[0][1].shape[1]
    lengths = [r[0].shape[0] for r in records]
    if not isinstance(n_markov, int | np.integer) or isinstance(n_markov, bool) or n_markov < 1:
        raise IdentificationError(f"n_markov must be a positive integer, got {n_markov!r}")
    if criterion not in ("aic", "bic"):
        raise IdentificationError(f"criterion must be 'aic' or 'bic', got {criterion!r}")

    u_all = np.concatenate([r[0] for r in records])
    y_all = np.concatenate([r[1] for r in records])
    su = np.sqrt(np.mean(u_all**2, axis=0))
    sy = np.sqrt(np.mean(y_all**2, axis=0))
    dead = np.flatnonzero(su == 0.0)
    if dead.size:
        raise IdentificationError(
            f"input channel(s) {dead.tolist()} are identically zero in every record: the data "
            "carry no information on their Markov parameters; drop those channels or excite them"
        )
    sy = np.where(sy == 0.0, 1.0, sy)  # a silent output has zero Markov parameters: keep units
    scaled = [(ur / su, yr / sy) for ur, yr in records]

    selection = None
    if observer_order is None:
        max_order = (
            _default_max_order(lengths, m, q) if max_observer_order is None else max_observer_order
        )
        if not isinstance(max_order, int | np.integer) or max_order < 1:
            raise IdentificationError(
                f"too few samples to choose an observer order: {sum(lengths)} samples in "
                f"{len(lengths)} record(s) for {m} inputs and {q} outputs (order 1 needs "
                f"{2 * _n_params(1, m, q) + q + 1}); record longer or pass observer_order"
            )
        _check_rows(lengths, max_order, m, q, "max_observer_order", selecting=True)
        widest = int(max_order)
    else:
        if not isinstance(observer_order, int | np.integer) or observer_order < 1:
            raise IdentificationError(
                f"observer_order must be a positive integer, got {observer_order!r}"
            )
        widest = int(observer_order)
        _check_rows(lengths, widest, m, q, "observer_order")
    # With the order chosen from the data, the fit reuses the scoring's factorization: the same
    # equations (from the largest candidate order on), the leading columns of its regressor.
    aug = _augmented(scaled, widest, widest)
    n_rows, c_all = aug.shape[0], aug.shape[1] - q
    total = float(np.sum(aug[:, c_all:] ** 2))
    u_block = _input_block(aug, widest, m, q)
    r = _r_factor(aug)
    del aug  # overwritten by the factorization
    if observer_order is None:
        selection = _select_order(r, c_all, n_rows, total, m, q, criterion, exact_fit_tol)
        order = selection.chosen
    else:
        order = widest
    n_par = _n_params(order, m, q)

    cond_u = _condition(u_block[:, : m * (order + 1)])
    if not cond_u < input_condition_limit and observer_order is None:
        # the criterion chose an order the input does not excite (band-limited random force:
        # its lagged samples become dependent past some lag): choose again among the orders
        # the input supports, on their own equations
        supported = _supported_order(u_block, m, order, input_condition_limit / 10)
        if supported >= 1:
            return okid(records, n_markov=n_markov, max_observer_order=supported,
                        criterion=criterion, exact_fit_tol=exact_fit_tol, rcond=rcond,
                        input_condition_limit=input_condition_limit)
    if not cond_u < input_condition_limit:
        raise IdentificationError(
            f"the input is not persistently exciting of order {order + 1}: the lagged-input block "
            f"of the regressor has condition number {cond_u:.3g} (limit "
            f"{input_condition_limit:.3g}), so the Markov parameters are not determined by the "
            "data. Causes: input channels that are equal, proportional or zero, or an input with "
            "too few frequency components (a sum of s sines excites order 2s at most). Use "
            "broadband, independent excitation (random or multisine on every input), drop "
            "dependent channels, or lower observer_order"
        )

    coef, rank, rss = _solve_from_r(r, n_par, c_all, rcond)
    rel = float(np.sqrt(np.sum(rss) / total))
    coef = coef.T  # (q, n_params)
    blocks = coef[:, m:].reshape(q, order, m + q).transpose(1, 0, 2)  # (order, q, m+q)
    d_s, hu_s, hy_s = coef[:, :m], blocks[:, :, :m], blocks[:, :, m:]

    markov_s, gain_s = _recover_markov(d_s, hu_s, hy_s, n_markov)
    to_u = sy[:, None] / su[None, :]  # scaled -> physical, per (output, input)
    to_y = sy[:, None] / sy[None, :]
    obs = np.zeros((order + 1, q, m + q))
    obs[0, :, :m] = d_s * to_u
    obs[1:, :, :m] = hu_s * to_u
    obs[1:, :, m:] = hy_s * to_y
    return OkidResult(
        markov=markov_s * to_u,
        observer_markov=obs,
        observer_gain_markov=gain_s * to_y,
        observer_order=order,
        relative_residual=rel,
        residual_rms=np.sqrt(rss / n_rows) * sy,
        n_equations=n_rows,
        n_parameters=n_par,
        regressor_rank=rank,
        input_condition=cond_u,
        selection=selection,
    )


def _check_rows(
    lengths: Sequence[int], order: int, m: int, q: int, what: str, selecting: bool = False
) -> None:
    """Enough equations for ``order``: the unknowns per output, or for scoring candidate orders
    (``selecting``) twice that plus ``q``, so that no candidate can fit the data trivially."""
    if not isinstance(order, int | np.integer) or isinstance(order, bool) or order < 1:
        raise IdentificationError(f"{what} must be a positive integer, got {order!r}")

    def need(o: int) -> int:
        return 2 * _n_params(o, m, q) + q if selecting else _n_params(o, m, q)

    rows = _n_rows(lengths, order)
    if rows < need(order):
        feasible = 0
        while _n_rows(lengths, feasible + 1) >= need(feasible + 1):
            feasible += 1
        hint = f"the largest feasible order is {feasible}" if feasible else "no order is feasible"
        raise IdentificationError(
            f"too few samples for {what}={order}: {m} inputs and {q} outputs need at least "
            f"{need(order)} equations (samples after the first {order} of each record), the "
            f"{len(lengths)} record(s) of {list(lengths)} samples give {rows}; record longer or "
            f"more tests, or lower the order ({hint})"
        )
