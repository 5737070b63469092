"""Eigensystem Realization Algorithm (Juang & Pappa 1985) and ERA/DC (Juang, Cooper & Wright 1988).

Conventions: ``markov`` has shape (N, p, m); ``markov[0]`` is the direct term D and
``markov[k] = C A^(k-1) B`` is the response at sample k to a unit pulse held over one sample
(zero-order hold). The block Hankel matrix H(k) has ``rows`` block rows and ``cols`` block
columns, ``H(k)[i, j] = markov[1 + k + i + j]``, so ERA needs ``N >= rows + cols + 1``.

Only the leading ``order`` singular triplets of H(0) are used, so only those are computed:
a LAPACK thin SVD when the smaller side of H(0) is short, a randomized range finder with
power iterations (Halko, Martinsson & Tropp 2011) when it is long, its early iterations in
float32 and its last one in float64. On exact data of rank ``order`` both are exact to
round-off; on noisy data the power iterations make the leading subspace converge at the
rate (s_{k+l}/s_k)^(2q+1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ._validate import positive_float, positive_int, real_array
from .errors import IdentificationError
from .realization import DiscreteRealization

#: Extra columns of the randomized range finder beyond ``order``.
_OVERSAMPLE = 16
#: Power iterations of the randomized range finder. All but the last run in float32 (see
#: :func:`_range_basis`); the last one and the projection run in float64.
_POWER_ITERATIONS = 3
#: Below this many columns (of the smaller side) a thin LAPACK SVD is cheaper than the
#: (2q + 2) passes over the matrix that the randomized finder makes. (At 2700 x 300 the thin
#: SVD takes 55 ms on one thread, the float32 finder 30 ms, but the thin SVD also returns
#: all the singular values that :func:`suggest_order` reads, so the choice is kept.)
_THIN_SVD_MAX_SIDE = 700


@dataclass(frozen=True)
class HankelSVD:
    """The leading singular triplets of a Hankel matrix: H ~ U diag(s) Vt."""

    U: np.ndarray
    s: np.ndarray
    Vt: np.ndarray
    method: str


def _orth(x: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the columns of ``x`` (Householder QR, stable even when ``x``
    is rank deficient, as it is on exact low-rank data)."""
    return sla.qr(x, mode="economic", overwrite_a=True, check_finite=False)[0]


def _range_basis(a: np.ndarray, ell: int, rng: np.random.Generator) -> np.ndarray:
    """Orthonormal (M, ell) basis Q of the leading range of ``a`` (M, N), M >= N, by the
    randomized range finder with power iterations (Halko, Martinsson & Tropp 2011, Alg. 4.4).

    The Gaussian start and all but the last power iteration run in float32: they only have
    to steer Q towards the dominant subspace, and float32 halves the cost of the products
    that dominate the run time. The last step ``Q = orth(a z)`` is a float64 product with
    the float64 matrix, so range(Q) lies in range(a) to float64 round-off: on exact data of
    rank <= ell the triplets are exact to float64 round-off (the float32 part only picks
    which vectors of range(a) are used). On noisy data the float32 rounding (~1e-7 of s_1)
    is damped by that last float64 iteration like any other start error, by
    (s_{ell+1}/s_k)^2; it is far below the noise.
    """
    # float32 overflows above 3e38 and goes subnormal below 1e-38: scale to a unit maximum
    # when the data are anywhere near either (scaling costs an extra pass, the plain cast
    # does not).
    amax = max(float(a.max()), -float(a.min()))
    if amax == 0.0:
        return _orth(np.eye(a.shape[0], ell))
    if 1e-30 < amax < 1e30:
        a32 = a.astype(np.float32)
    else:
        a32 = (a * (1.0 / amax)).astype(np.float32)
    omega = rng.standard_normal((a.shape[1], ell), dtype=np.float32)
    q = _orth(a32 @ omega)
    for _ in range(_POWER_ITERATIONS - 1):
        q = _orth(a32 @ _orth(a32.T @ q))
    z = _orth(a32.T @ q).astype(np.float64)
    return _orth(a @ z)


def leading_svd(h: np.ndarray, k: int, seed: int = 0) -> HankelSVD:
    """Leading ``k`` singular triplets of ``h``, without a full SVD.

    Parameters
    ----------
    h : (M, N) real matrix.
    k : number of triplets wanted, ``1 <= k <= min(M, N)``.
    seed : seed of the Gaussian test matrix of the randomized method (results are
        deterministic for a given seed).

    Returns
    -------
    HankelSVD with ``U`` (M, k'), ``s`` (k',), ``Vt`` (k', N), k' >= k: the randomized
    method returns its oversampled triplets too (they are cheap and show where the
    singular values fall off), the thin SVD returns ``min(M, N)`` values.

    Notes
    -----
    Thin LAPACK SVD (``gesdd``) when the smaller side has at most ``_THIN_SVD_MAX_SIDE``
    columns or ``ell = k + max(_OVERSAMPLE, k // 4)`` is at least half of it; else the
    randomized range finder of :func:`_range_basis` on the long side and an SVD of the
    small projection (Halko et al. 2011, Alg. 5.1). The thin SVD satisfies both
    ``U^T h = diag(s) Vt`` and ``h V = U diag(s)``; the randomized one the first for a
    tall ``h`` and the second for a wide one, exactly (to round-off) even on noisy data.
    :func:`era` relies on this to form ``U^T H(1) V`` cheaply.
    """
    M, N = h.shape
    small = min(M, N)
    if k > small:
        raise IdentificationError(f"asked for {k} singular values of a {M} x {N} matrix")
    ell = min(small, k + max(_OVERSAMPLE, k // 4))
    if small <= _THIN_SVD_MAX_SIDE or ell >= small // 2:
        U, s, Vt = sla.svd(h, full_matrices=False, lapack_driver="gesdd", check_finite=False)
        return HankelSVD(U, s, Vt, "thin")
    rng = np.random.default_rng(seed)
    # Work from the short side: the range finder runs on h or h.T, whichever has fewer columns.
    wide = N > M
    a = h.T if wide else h
    q = _range_basis(a, ell, rng)
    # SVD of the short, wide projection b = Q^T a (ell, N) through the QR of b^T = Qb Rb:
    # b = Rb^T Qb^T, so b's triplets are those of the small Rb^T with Vt rotated by Qb^T.
    qb, rb = sla.qr((q.T @ a).T, mode="economic", overwrite_a=True, check_finite=False)
    ub, s, vr = sla.svd(rb.T, lapack_driver="gesdd", check_finite=False)
    u = q @ ub
    vt = vr @ qb.T
    if wide:
        return HankelSVD(vt.T, s, u.T, "randomized")
    return HankelSVD(u, s, vt, "randomized")


@dataclass(frozen=True)
class EraResult(DiscreteRealization):
    """Discrete realization from ERA plus what ERA saw.

    Attributes (beyond :class:`DiscreteRealization`)
    ----------
    rows, cols : block rows and columns of H(0).
    svd_method : "thin" or "randomized".
    observability : (rows p, order) observability matrix ``[C; C A; ...]`` in the
        realization's basis, for EMAC.
    controllability : (order, cols m) controllability matrix ``[B, A B, ...]``, for EMAC.
    """

    rows: int = 0
    cols: int = 0
    svd_method: str = ""
    observability: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    controllability: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


def suggest_order(singular_values: np.ndarray, floor: float = 1e-10) -> int:
    """Model order from the Hankel singular values (an even number: modes come in pairs).

    Exact or nearly exact data show a cliff: the order is the even order at the largest
    drop of ``log10(s)``, among values above ``floor * s[0]`` (round-off). Noisy data show
    a slowly decaying noise floor instead: when no drop exceeds two decades, the order is
    the last drop in the leading half of ``s`` that stands out from the typical step of
    the trailing half. This is a first guess: over-specify and filter the modes with a
    stabilization diagram on noisy data.
    """
    s = np.asarray(singular_values, dtype=float)
    if s.size < 2 or s[0] <= 0:
        return max(2, 2 * (s.size // 2))
    s = np.maximum(s, floor * s[0] * 1e-3)
    gaps = np.log10(s[:-1]) - np.log10(s[1:])  # gaps[i] separates order i+1 from i+2
    orders = np.arange(1, s.size)
    candidates = (orders % 2 == 0) & (s[:-1] > floor * s[0])
    if not np.any(candidates):
        return 2
    best = int(np.argmax(np.where(candidates, gaps, -np.inf)))
    if gaps[best] >= 2.0 or s.size < 8:
        return int(orders[best])
    # Noise singular values decay slowly and evenly; the signal ends at the last drop that
    # stands out from that decay (20x the median step of the trailing half, and at least
    # 0.1 decade). Measured: 3-DOF at 1 % noise 6, chain (6 DOF) at 0.5 % 12, truss at 2 % 76.
    tail = gaps[gaps.size // 2 :]
    step = float(np.median(tail)) if tail.size else 0.0
    # Only the leading half: the smallest singular values of a full thin SVD fall off
    # steeply at the very end, which is not signal.
    head = np.arange(gaps.size) < gaps.size // 2
    big = np.flatnonzero((gaps > max(0.1, 20 * step)) & (s[:-1] > floor * s[0]) & head)
    if big.size == 0:
        return int(orders[best])
    last = int(orders[big[-1]])
    return max(2, last + (last % 2))


#: Largest H(0) (entries) the default block sizes build: about 64 MB of float64.
_DEFAULT_MAX_ENTRIES = 8_000_000


def _default_blocks(n_markov: int, p: int, m: int, order: int) -> tuple[int, int]:
    """Default block rows/cols: each side at least 10x the order, spanning at least half
    the record when that fits in ``_DEFAULT_MAX_ENTRIES`` (short Hankels extrapolate poorly
    over long records), never more than the record allows."""
    rows = max(int(np.ceil(10 * order / p)), 2)
    cols = max(int(np.ceil(10 * order / m)), 2)
    span = (n_markov - 1) // 2
    if rows + cols < span:
        grow = span / (rows + cols)
        grow = min(grow, np.sqrt(_DEFAULT_MAX_ENTRIES / (rows * p * cols * m)))
        if grow > 1:
            rows, cols = int(rows * grow), int(cols * grow)
    avail = n_markov - 1
    if rows + cols > avail:
        scale = avail / (rows + cols)
        rows = max(int(rows * scale), 1)
        cols = max(avail - rows, 1)
    return rows, cols


def block_hankel(markov: np.ndarray, rows: int, cols: int, shift: int = 0) -> np.ndarray:
    """H(shift) of shape (rows*p, cols*m): block (i, j) is ``markov[1 + shift + i + j]``.

    Built as a strided view and copied once (the copy is needed by LAPACK anyway). The
    view reads the Markov parameters output by output, so each row of H is one contiguous
    run of ``cols * m`` numbers (a (p, N, m) layout) rather than ``cols`` runs of ``m``.
    """
    n, p, m = markov.shape
    need = 1 + shift + rows + cols - 1
    if need > n:
        raise IdentificationError(
            f"a {rows} x {cols} block Hankel (shift {shift}) needs {need} Markov parameters, "
            f"got {n}: use fewer block rows/columns or a longer record"
        )
    tail = np.ascontiguousarray(markov[1 + shift : need].transpose(1, 0, 2))  # (p, L, m)
    s_out, s_time, s_in = tail.strides
    view = np.lib.stride_tricks.as_strided(
        tail, shape=(rows, p, cols * m), strides=(s_time, s_out, s_in), writeable=False
    )
    return np.ascontiguousarray(view).reshape(rows * p, cols * m)


def _check_markov(markov: object, dt: object) -> tuple[np.ndarray, float]:
    y = real_array(markov, "markov", ndim=3)
    n, p, m = y.shape
    if n < 3:
        raise IdentificationError(
            f"markov has {n} samples: ERA needs at least 3 (the direct term and two pulses)"
        )
    if not np.any(y[1:]):
        raise IdentificationError("markov is all zeros after the direct term: nothing to identify")
    return y, positive_float(dt, "dt")


def era(
    markov: np.ndarray,
    dt: float,
    order: int | None = None,
    rows: int | None = None,
    cols: int | None = None,
    method: str = "era",
    dc_lags: int = 0,
    dc_tau: int = 1,
    seed: int = 0,
) -> EraResult:
    """Identify a discrete state-space realization from Markov parameters.

    Parameters
    ----------
    markov : (N, p, m) array, ``markov[0]`` the direct term, ``markov[k] = C A^(k-1) B``
        for a unit pulse held over one sample, in output units per input unit.
    dt : sampling interval, seconds.
    order : state dimension (twice the number of modes). ``None``: the order suggested
        by :func:`suggest_order` from the Hankel singular values.
    rows, cols : block rows and columns of H(0). ``None``: at least 10x the order on each
        side and half the record when that fits in 8e6 entries, within the record.
    method : "era" (Juang & Pappa 1985) or "era/dc" (data correlations, Juang, Cooper &
        Wright 1988), which works on R(k) = H(k) H(0)^T and filters noise further.
    dc_lags, dc_tau : for ERA/DC, the number of extra block lags of the correlation
        Hankel on each side and their spacing in samples (0 lags: R(0) and R(1) alone).
    seed : seed of the randomized SVD.

    Returns
    -------
    EraResult with A (order, order), B (order, m), C (p, order), D (p, m), dt, the singular
    values computed, the suggested order, rows, cols and the SVD method used.

    Notes
    -----
    With H(0) = U S V^T truncated to ``order``: A = S^-1/2 U^T H(1) V S^-1/2,
    B = first m columns of S^1/2 V^T, C = first p rows of U S^1/2 (Juang & Pappa 1985,
    Eqs. 20-26). H(1) is never formed: U^T H(1) V follows from the triplets and one extra
    block column (or row) of Markov parameters (see :func:`_shifted_projection`).
    """
    y, dt = _check_markov(markov, dt)
    n_markov, p, m = y.shape
    if method not in ("era", "era/dc"):
        raise IdentificationError(f"method must be 'era' or 'era/dc', got {method!r}")
    order = None if order is None else positive_int(order, "order")
    guess = order if order is not None else min(2 * (n_markov // 4), 200)
    if rows is None or cols is None:
        r0, c0 = _default_blocks(n_markov, p, m, max(guess, 2))
        rows = r0 if rows is None else rows
        cols = c0 if cols is None else cols
    for name, val in (("rows", rows), ("cols", cols)):
        if not isinstance(val, (int, np.integer)) or val < 1:
            raise IdentificationError(f"{name} must be a positive integer, got {val!r}")
    rows, cols = int(rows), int(cols)
    if method == "era":
        if rows + cols + 1 > n_markov:
            raise IdentificationError(
                f"rows + cols + 1 = {rows + cols + 1} Markov parameters are needed for a "
                f"{rows} x {cols} block Hankel and its shift, got {n_markov}: "
                "use fewer block rows/columns or a longer record"
            )
        bases = (block_hankel(y, rows, cols),)
    else:
        bases = _dc_matrices(y, rows, cols, dc_lags, dc_tau)
    h0 = bases[0]
    max_order = min(h0.shape)
    if order is not None and order > max_order:
        raise IdentificationError(
            f"order {order} exceeds the rank a {h0.shape[0]} x {h0.shape[1]} Hankel can have "
            f"({max_order}): use more block rows/columns (rows={rows}, cols={cols}) or a "
            "lower order"
        )
    k = order if order is not None else min(max_order, max(guess, 2))
    svd = leading_svd(h0, k, seed=seed)
    suggested = suggest_order(svd.s)
    if order is None:
        order = min(suggested, max_order)
    s = svd.s[:order]
    if s[-1] <= 1e-14 * s[0]:
        raise IdentificationError(
            f"order {order} is beyond the numerical rank of the Hankel matrix "
            f"(singular value {order} is {s[-1] / s[0]:.1e} of the first): "
            f"use order <= {suggested} (the suggested order)"
        )
    if method == "era":
        g = _shifted_projection(y, rows, cols, svd, order)
        A, B, C, obs, ctrl = _realize(g, svd, order, p, m)
    else:
        U = svd.U[:, :order]
        V = svd.Vt[:order].T
        A, B, C, obs, ctrl = _dc_realization(bases, U, V, s, p, m)
    return EraResult(
        A=A,
        B=B,
        C=C,
        D=y[0].copy(),
        dt=dt,
        singular_values=svd.s.copy(),
        suggested_order=suggested,
        rows=rows,
        cols=cols,
        svd_method=svd.method,
        observability=obs,
        controllability=ctrl,
    )


def _shifted_projection(
    y: np.ndarray, rows: int, cols: int, svd: HankelSVD, k: int
) -> np.ndarray:
    """``G = U_k^T H(1) V_k`` (k, k) for the leading ``k`` triplets of H(0), without H(1).

    H(1) is H(0) shifted by one block column, so ``U^T H(1) = [(U^T H(0))[:, m:],
    U^T h_c]`` with ``h_c`` the block column ``markov[1 + cols + i]``, i < rows; and
    ``U^T H(0) = diag(s) Vt`` for the triplets of :func:`leading_svd` when U is the side
    its range finder ran on (thin SVD, or a tall H(0)). Otherwise (randomized on a wide
    H(0)) ``H(0) V = U diag(s)`` holds instead and the shift by one block row is used:
    ``H(1) V = [(U diag(s))[p:]; h_r V]``, ``h_r`` the block row ``markov[1 + rows + j]``.
    Either way only one block column or row of H(1) is read (Juang & Pappa 1985, Eq. 25
    at the cost of a (rows p, m) product instead of a (rows p, cols m) one).

    The leading (r, r) block of G is G for order r: the stabilization diagram realizes
    every order from one G.
    """
    _, p, m = y.shape
    s = svd.s[:k]
    U = svd.U[:, :k]
    Vt = svd.Vt[:k]
    if svd.method == "thin" or U.shape[0] >= Vt.shape[1]:
        h_c = y[1 + cols : 1 + cols + rows].reshape(rows * p, m)
        left = (s[:, None] * Vt[:, m:]) @ Vt[:, : (cols - 1) * m].T
        right = (U.T @ h_c) @ Vt[:, (cols - 1) * m :].T
        return left + right
    h_r = y[1 + rows : 1 + rows + cols].transpose(1, 0, 2).reshape(p, cols * m)
    us = U * s[None, :]
    return U[: (rows - 1) * p].T @ us[p:] + U[(rows - 1) * p :].T @ (h_r @ Vt.T)


def _realize(
    g: np.ndarray, svd: HankelSVD, order: int, p: int, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A, B, C and the observability/controllability matrices of the balanced ERA
    realization of order ``order`` from G = U^T H(1) V (at least (order, order)) and the
    triplets (Juang & Pappa 1985, Eqs. 20-26):

    A = S^-1/2 G S^-1/2,  B = (S^1/2 V^T)[:, :m],  C = (U S^1/2)[:p],
    observability = U S^1/2 (rows p, order),  controllability = S^1/2 V^T (order, cols m).
    """
    sq = np.sqrt(svd.s[:order])
    U = svd.U[:, :order]
    A = g[:order, :order] / sq[:, None] / sq[None, :]
    obs = U * sq[None, :]
    ctrl = sq[:, None] * svd.Vt[:order]
    return A, ctrl[:, :m].copy(), obs[:p].copy(), obs, ctrl


def _dc_matrices(
    y: np.ndarray, rows: int, cols: int, lags: int, tau: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Correlation Hankels R_hh(0), R_hh(1) of ERA/DC and H(0), with R(k) = H(k) H(0)^T."""
    if lags < 0 or tau < 1:
        raise IdentificationError(f"dc_lags must be >= 0 and dc_tau >= 1, got {lags}, {tau}")
    kmax = 2 * lags * tau + 1
    n_markov = y.shape[0]
    if rows + cols + kmax > n_markov:
        raise IdentificationError(
            f"ERA/DC with {lags} lags of {tau} samples on a {rows} x {cols} block Hankel needs "
            f"{rows + cols + kmax} Markov parameters, got {n_markov}"
        )
    m = y.shape[2]
    hbig = block_hankel(y, rows, cols + kmax)
    h0 = hbig[:, : cols * m]
    corr = {}
    lag_shifts = {i * tau + shift for i in range(2 * lags + 1) for shift in (0, 1)}
    for kk in sorted(lag_shifts):
        corr[kk] = hbig[:, kk * m : (kk + cols) * m] @ h0.T

    def assemble(shift: int) -> np.ndarray:
        return np.block(
            [[corr[(i + j) * tau + shift] for j in range(lags + 1)] for i in range(lags + 1)]
        )
    return assemble(0), assemble(1), h0, hbig


def _dc_realization(
    bases: tuple, U: np.ndarray, V: np.ndarray, s: np.ndarray, p: int, m: int
) -> tuple[np.ndarray, ...]:
    """A, B, C of ERA/DC: R_hh(0) = U S V^T, A = S^-1/2 U^T R_hh(1) V S^-1/2.

    The observability matrix of H(0) is P = U[:rows p] S^1/2 (first block of the lagged
    observability matrix); its controllability matrix Q solves H(0) = P Q by least squares,
    B is the first m columns of Q and C the first p rows of P.
    """
    _, r1, h0, _ = bases
    sq = np.sqrt(s)
    A = (U.T @ r1 @ V) / sq[:, None] / sq[None, :]
    rp = h0.shape[0]
    P = U[:rp] * sq[None, :]
    Q = np.linalg.lstsq(P, h0, rcond=None)[0]
    return A, Q[:, :m], P[:p], P, Q
