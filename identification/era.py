"""Eigensystem Realization Algorithm (Juang & Pappa 1985) and ERA/DC (Juang, Cooper & Wright 1988).

Conventions: ``markov`` has shape (N, p, m); ``markov[0]`` is the direct term D and
``markov[k] = C A^(k-1) B`` is the response at sample k to a unit pulse held over one sample
(zero-order hold). The block Hankel matrix H(k) has ``rows`` block rows and ``cols`` block
columns, ``H(k)[i, j] = markov[1 + k + i + j]``, so ERA needs ``N >= rows + cols + 1``.

Only the leading ``order`` singular triplets of H(0) are used, so only those are computed:
a LAPACK thin SVD when the smaller side of H(0) is short, a randomized block Krylov range
finder (Musco & Musco 2015; Halko, Martinsson & Tropp 2011 for the randomized frame) when
it is long, its Krylov blocks in float32 and its last step in float64 (ERA's own calls
multiply by H(0) with FFTs of the Markov parameters, :mod:`identification.hankel_fft`,
in single precision for the Krylov blocks, without forming H(0)). On exact data of
rank ``order`` both are exact to round-off; on noisy data (a flat noise floor, no gap)
the Krylov space resolves the leading subspace to an exact SVD's accuracy where power
iterations converge slowly.

This module is over 500 lines: the SVD, the Hankel sizing, the factorization and ERA share
private helpers and constants that tests patch (``_THIN_SVD_MAX_SIDE``, ``leading_svd``);
splitting the SVD into its own module is the next step, left for a change that can move
those patches with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from ._validate import positive_float, positive_int, real_array
from .errors import IdentificationError
from .hankel_fft import FftHankel, fft_hankel
from .realization import DiscreteRealization

#: Extra columns of the randomized range finder beyond ``order``.
_OVERSAMPLE = 16
#: Oversampling as a fraction of the states asked for.
_OVERSAMPLE_FRAC = 0.25
#: Block Krylov range finder (see :func:`_range_basis`): blocks of ``ell / 8`` columns (at
#: least ``_KRYLOV_BLOCK_MIN``), at most ``_KRYLOV_MAX_COLS * ell`` columns in all; once the
#: space holds ``_KRYLOV_FIRST_COLS * ell`` columns, every ``_KRYLOV_CHECK_COLS * ell``
#: columns, the Ritz values are compared with the previous check and the iteration stops
#: when the wanted ones moved by less than ``_KRYLOV_TOL`` (relative). Smaller blocks reach
#: a higher polynomial degree for the same products (the float32 product costs about the
#: same per column at 32 columns as at 63 on one thread): on the truss's noisy 2826 x 2816
#: Hankel (1 % noise, 250 triplets, against an exact SVD) 512 columns in blocks of 32 and
#: the half step of the last step leave the leading 120 singular values within 4e-6 and
#: 1 - cos of the largest principal angle of the leading 104 left vectors at 7e-7 (blocks
#: of 63: 756 columns for 6e-8 and 1.5e-7); the modes identified are the exact SVD's
#: (seeds 0..4: the same 36, mean MAC 0.99535 as the exact SVD's, the weakest mode's
#: 0.7625 against 0.7627).
_KRYLOV_BLOCK_MIN = 16
_KRYLOV_BLOCK_FRAC = 0.125
_KRYLOV_MAX_COLS = 4.0
_KRYLOV_FIRST_COLS = 1.5
_KRYLOV_CHECK_COLS = 0.25
#: ... and at least this many blocks apart: checks one block of 16 apart stopped early on
#: the 2700 x 1800 benchmark Hankel at 2 % noise (order 72: the 72nd value 4e-5 off an
#: exact SVD; two blocks apart: 5e-6)
_KRYLOV_CHECK_MIN_BLOCKS = 2
_KRYLOV_TOL = 1e-3
#: With ``focus``, the Ritz values judged are the suggested order plus this margin: the
#: states a stabilization diagram realizes (identify's margin is 48); the values past them
#: only show where the spectrum ends and are not waited for.
_FOCUS_MARGIN = 48
#: The last step of the range finder (see :func:`_range_basis`) is one float64 pass over
#: the matrix, not two (its half step ``a Z`` in float32), when the Krylov space did not
#: run out and its smallest wanted Ritz value is above this fraction of the largest (a
#: noise floor): float32 rounding (6e-8 of the largest singular value) is then below 1e-3
#: of the noise the data carry in every direction kept. Below it (exact or nearly exact
#: data) the float64 step ``orth(a Z)`` keeps the triplets exact to float64 round-off.
_ONE_PASS_FLOOR = 1e-4
#: ... and when the normalized half step is orthonormal within this (see
#: :func:`_cholesky_orth`).
_ONE_PASS_ORTH = 0.5
#: :func:`_projected_svd` takes the singular values from the Gram matrix of the
#: projection when all are above this fraction of the largest (accurate to 1e-8 then).
_GRAM_SVD_MIN = 1e-4
#: The Krylov space is complete (exact data of low rank) when block Gram-Schmidt leaves of
#: every column of a new block less than this fraction: float32 round-off (a noise floor
#: leaves 1e-3 .. 1 of it: on the truss at 1 % noise its eigenvalues are 4e-7 of the first,
#: the new directions are of that size, not of round-off's 6e-8 relative to them).
_KRYLOV_EXHAUSTED = 1e-4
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


class _DenseProducts:
    """The products :func:`_range_basis` makes with a dense ``a`` (M, N): ``mul32`` /
    ``rmul32`` with ``a`` cast to float32 (scaled to a unit maximum when its entries are
    near float32's range), ``mul`` / ``rmul`` with ``a`` itself."""

    def __init__(self, a: np.ndarray):
        self.a = a
        self.shape = a.shape
        self.amax = max(float(a.max()), -float(a.min()))
        self._a32: np.ndarray | None = None

    @property
    def a32(self) -> np.ndarray:
        if self._a32 is None:
            # float32 overflows above 3e38 and goes subnormal below 1e-38: scale to a unit
            # maximum when the data are anywhere near either (scaling costs an extra pass,
            # the plain cast does not).
            if 1e-30 < self.amax < 1e30:
                self._a32 = self.a.astype(np.float32)
            else:
                self._a32 = (self.a * (1.0 / self.amax)).astype(np.float32)
        return self._a32

    def mul32(self, x: np.ndarray) -> np.ndarray:
        return self.a32 @ x

    def rmul32(self, y: np.ndarray) -> np.ndarray:
        return self.a32.T @ y

    def mul(self, x: np.ndarray) -> np.ndarray:
        return self.a @ x

    def rmul(self, y: np.ndarray) -> np.ndarray:
        return self.a.T @ y


class _FftProducts:
    """The same products with the block Hankel H(0) of a Markov sequence (or its transpose,
    ``transposed``), by FFT (:mod:`identification.hankel_fft`), never formed: in float64
    the spectra are complex128, in float32 the same spectra rounded to complex64 (scaled by
    a power of two, exactly, when the data are near float32's range)."""

    def __init__(self, markov: np.ndarray, rows: int, cols: int, transposed: bool):
        t = markov[1 : rows + cols]
        self.amax = max(float(t.max()), -float(t.min()))
        _, p, m = markov.shape
        self.shape = (cols * m, rows * p) if transposed else (rows * p, cols * m)
        self._args = (markov, rows, cols)
        self._transposed = transposed
        self._f32: FftHankel | None = None
        self._f64: FftHankel | None = None

    def _op(self, single: bool) -> FftHankel:
        # one transform of the Markov parameters: the float32 spectra are the float64 ones
        # rounded (FftHankel.single)
        if self._f64 is None:
            self._f64 = fft_hankel(*self._args)
        if not single:
            return self._f64
        if self._f32 is None:
            scale = 1.0
            if not 1e-30 < self.amax < 1e30:
                scale = 2.0 ** -np.floor(np.log2(self.amax))
            self._f32 = self._f64.single(scale)
        return self._f32

    def _apply(self, x: np.ndarray, single: bool, left: bool) -> np.ndarray:
        op = self._op(single)
        return op.matmul(x) if left != self._transposed else op.rmatmul(x)

    def mul32(self, x: np.ndarray) -> np.ndarray:
        return self._apply(x, True, True)

    def rmul32(self, y: np.ndarray) -> np.ndarray:
        return self._apply(y, True, False)

    def mul(self, x: np.ndarray) -> np.ndarray:
        return self._apply(x, False, True)

    def rmul(self, y: np.ndarray) -> np.ndarray:
        return self._apply(y, False, False)


@dataclass(frozen=True)
class MarkovHankel:
    """The block Hankel H(0) of ``rows`` x ``cols`` blocks of ``markov`` (N, p, m), not
    formed: :func:`leading_svd` of it forms it only for the thin SVD, and otherwise
    multiplies by it with FFTs (:mod:`identification.hankel_fft`, :attr:`products`), a few
    times cheaper than the dense products and without the (rows p, cols m) matrix in
    memory."""

    markov: np.ndarray
    rows: int
    cols: int

    @property
    def shape(self) -> tuple[int, int]:
        _, p, m = self.markov.shape
        return self.rows * p, self.cols * m

    def dense(self) -> np.ndarray:
        """H(0) itself (:func:`block_hankel`)."""
        return block_hankel(self.markov, self.rows, self.cols)

    @cached_property
    def products(self) -> _FftProducts:
        """The products with the tall side of H(0) (H(0), or its transpose when it is wide)
        by FFT, as :func:`leading_svd` makes them: built on first use and kept, so that the
        passes of :func:`_leading_svd_sized` over the same Hankel transform its Markov
        parameters once."""
        rows_p, cols_m = self.shape
        return _FftProducts(self.markov, self.rows, self.cols, transposed=cols_m > rows_p)


def _orth(x: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the columns of ``x`` (Householder QR, stable even when ``x``
    is rank deficient, as it is on exact low-rank data)."""
    return sla.qr(x, mode="economic", overwrite_a=True, check_finite=False)[0]


def _range_basis(
    a: np.ndarray, ell: int, rng: np.random.Generator, k: int | None = None,
    focus: bool = False,
) -> tuple[np.ndarray, int]:
    """Orthonormal (M, ell) basis Q of the leading range of ``a`` (M, N), M >= N, by a
    randomized block Krylov method, and the number of Krylov blocks used. ``a`` is a
    matrix or the products with one (``_DenseProducts``, ``_FftProducts``: H(0) by FFT).

    The Krylov space ``[a W, (a a^T) a W, ..., (a a^T)^(d-1) a W]`` of a Gaussian start W
    of b columns (Musco & Musco 2015, "randomized block Krylov"; a block Lanczos with full
    reorthogonalization) resolves the leading singular subspace far faster per product
    than subspace (power) iteration when the spectrum has no gap, as a noise floor has
    none: power iteration converges at (s_{ell+1}/s_k)^2 per step (13 steps on the noisy
    truss and still 3e-5 off), the Krylov space at the rate of a Chebyshev polynomial of
    the same degree. The depth grows until the ``k`` (default ``ell``) leading Ritz values
    change by less than ``_KRYLOV_TOL`` between checks; with ``focus`` only the leading
    ``suggest_order(values) + _FOCUS_MARGIN`` of them are judged (the rest of the ``k``
    only sizes the Hankel and need not be as accurate).

    The Krylov blocks and their reorthogonalization run in float32 (they only choose which
    directions of range(a) are kept; float32 halves the cost of the products that dominate
    the run time); the Ritz values and vectors come from the float64 Gram matrix of the
    blocks' images ``a^T basis`` (eigh of a (d, d) matrix: no QR of the images, no SVD).
    The last step depends on the data:

    * a noise floor (the ``ell``-th Ritz value above ``_ONE_PASS_FLOOR`` of the first):
      the ``ell`` leading right Ritz vectors Z and ``Q = orth(a Z)`` with the product in
      float32 (the float32 rounding is far below the noise in every direction kept) and
      the orthonormalization in float64; :func:`_projected_svd` then makes the one float64
      pass ``Q^T a``. This half step matters: on the truss at 1 % noise the left Ritz
      vectors alone left the leading 104 directions 5.7e-6 (1 - cos) off an exact SVD and
      the weakest mode's MAC 0.7599 instead of the exact SVD's 0.7627; ``a Z`` leaves
      6.6e-7 and 0.7625;
    * exact or nearly exact data: the ``ell`` leading right Ritz vectors Z and
      ``Q = orth(a Z)``, a float64 product with the float64 matrix, so range(Q) lies in
      range(a) to float64 round-off: on exact data of rank <= ell the triplets are exact
      to float64 round-off, whatever the float32 part did. On exact data of low rank the
      space is complete after a few blocks (a new block's image is float32 round-off) and
      the iteration stops there.
    """
    ops = a if isinstance(a, (_DenseProducts, _FftProducts)) else _DenseProducts(a)
    M, N = ops.shape
    k = ell if k is None else min(k, ell)
    if ops.amax == 0.0:
        return _orth(np.eye(M, ell)), 0
    b = min(ell, max(_KRYLOV_BLOCK_MIN, int(np.ceil(_KRYLOV_BLOCK_FRAC * ell))))
    max_cols = int(np.ceil(_KRYLOV_MAX_COLS * ell))
    depth = max(1, min(max(max_cols // b, 1), N // b))
    first = int(np.ceil(_KRYLOV_FIRST_COLS * ell))
    every = max(_KRYLOV_CHECK_MIN_BLOCKS, int(round(_KRYLOV_CHECK_COLS * ell / b)))
    omega = rng.standard_normal((N, b), dtype=np.float32)
    basis = np.empty((M, depth * b), dtype=np.float32)
    images = np.empty((N, depth * b))
    gram = np.empty((depth * b, depth * b))
    basis[:, :b] = _orth(ops.mul32(omega))
    w = ops.rmul32(basis[:, :b])
    images[:, :b] = w
    gram[:b, :b] = images[:, :b].T @ images[:, :b]
    tiny = 1e-30 * float(np.sqrt(np.max(np.diag(gram[:b, :b]))))
    used, prev, last_check = 1, None, None
    exhausted = False
    while used < depth:
        y = ops.mul32(w)
        before = np.linalg.norm(y, axis=0)
        done = basis[:, : used * b]
        for _ in range(2):  # classical block Gram-Schmidt twice: orthogonal to float32 eps
            y -= done @ (done.T @ y)
        if used * b >= ell and np.all(
                np.linalg.norm(y, axis=0) <= _KRYLOV_EXHAUSTED * np.maximum(before, tiny)):
            exhausted = True
            break
        new = _orth(y)
        w = ops.rmul32(new)
        lo, hi = used * b, (used + 1) * b
        basis[:, lo:hi] = new
        images[:, lo:hi] = w
        gram[:hi, lo:hi] = images[:, :hi].T @ images[:, lo:hi]
        gram[lo:hi, :lo] = gram[:lo, lo:hi].T
        used += 1
        if hi >= max(first, ell) and (last_check is None or used - last_check >= every):
            last_check = used
            lam = sla.eigvalsh(gram[:hi, :hi], driver="evd", check_finite=False)
            sv = np.sqrt(np.maximum(lam[::-1][:k], 0.0))
            kk = min(k, suggest_order(sv) + _FOCUS_MARGIN) if focus else k
            if prev is not None and np.max(
                    np.abs(sv[:kk] - prev[:kk]) / np.maximum(sv[:kk], 1e-300)) < _KRYLOV_TOL:
                break
            prev = sv
    d = used * b
    lam, vec = sla.eigh(gram[:d, :d], driver="evd", check_finite=False)
    lam, vec = lam[::-1][:ell], vec[:, ::-1][:, :ell]
    if not exhausted and lam[-1] > _ONE_PASS_FLOOR**2 * lam[0]:
        # a noise floor: the half step a Z in float32 (normalized, Z's columns are the
        # right Ritz vectors scaled by 1 / Ritz value, so a Z is orthonormal to float32
        # rounding and Cholesky QR finishes it in float64)
        z32 = (images[:, :d] @ (vec / np.sqrt(lam)[None, :])).astype(np.float32)
        x = ops.mul32(z32).astype(np.float64)
        x /= np.linalg.norm(x, axis=0)[None, :]
        q = _cholesky_orth(x)
        if q is not None:
            return q, used
    lam = np.maximum(lam, lam[0] * 1e-14 + 1e-300)  # round-off directions: kept
    z = images[:, :d] @ (vec / np.sqrt(lam)[None, :])
    return _orth(ops.mul(z)), used


def _cholesky_orth(x: np.ndarray) -> np.ndarray | None:
    """Orthonormal basis of the columns of ``x`` by Cholesky QR (one Gram matrix and a
    triangular solve: a third of Householder QR's cost), orthonormal to float64 round-off
    when the columns of ``x`` are already orthonormal to float32's; None when
    ``||x^T x - I||_F`` exceeds ``_ONE_PASS_ORTH`` (below 0.5, cond(x) <= sqrt(3) and one
    Cholesky QR is orthonormal to float64 round-off; above it: a Krylov basis that lost
    its orthogonality, as on nearly exact data, where it measured 6.5)."""
    g = x.T @ x
    if not np.linalg.norm(g - np.eye(g.shape[0])) <= _ONE_PASS_ORTH:  # NaN refused too
        return None
    r = sla.cholesky(g, lower=False, check_finite=False)
    return sla.solve_triangular(r, x.T, trans="T", lower=False, check_finite=False).T


def _projected_svd(q: np.ndarray, a: np.ndarray | _DenseProducts | _FftProducts
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triplets ``U, s, Vt`` of the projection ``b = Q^T a`` rotated back, ``U = Q Ub``: so
    ``U^T a = diag(s) Vt`` holds exactly (to float64 round-off) whatever Q is. ``a`` is a
    matrix or the products with one (``b`` is then ``(a^T Q)^T``, one float64 pass: the
    randomized SVD's last step and the bootstrap replicate's, :mod:`identification.
    uncertainty`).

    When every singular value of b is above ``_GRAM_SVD_MIN`` of the largest (a noise
    floor), they come from ``eigh(b b^T)`` (ell x ell; squaring costs them at most
    ``eps / _GRAM_SVD_MIN^2`` = 1e-8 relative accuracy) and ``Vt = Ub^T b / s``; else (exact
    data of low rank: values at round-off) from the QR of ``b^T = Qb Rb`` and an SVD of the
    small ``Rb^T``, ``Vt = Vr Qb^T``, exact for every value."""
    b = a.rmul(q).T if isinstance(a, (_DenseProducts, _FftProducts)) else q.T @ a
    lam, ub = sla.eigh(b @ b.T, driver="evd", check_finite=False)
    if lam[0] > _GRAM_SVD_MIN**2 * lam[-1]:
        lam, ub = lam[::-1], ub[:, ::-1]
        s = np.sqrt(lam)
        return q @ ub, s, (ub.T @ b) / s[:, None]
    qb, rb = sla.qr(b.T, mode="economic", overwrite_a=True, check_finite=False)
    ub, s, vr = sla.svd(rb.T, lapack_driver="gesdd", check_finite=False)
    return q @ ub, s, vr @ qb.T


def leading_svd(h: np.ndarray, k: int, seed: int = 0, *, signal_only: bool = False) -> HankelSVD:
    """Leading ``k`` singular triplets of ``h``, without a full SVD.

    Parameters
    ----------
    h : (M, N) real matrix, or a :class:`MarkovHankel` (H(0) given by its Markov
        parameters: the randomized method's products are then FFTs, the matrix is
        formed only for the thin SVD).
    k : number of triplets wanted, ``1 <= k <= min(M, N)``.
    seed : seed of the Gaussian test matrix of the randomized method (results are
        deterministic for a given seed).
    signal_only : the randomized method stops when the leading ``suggest_order(s) + 64``
        of the ``k`` values have converged (the rest then only show where the spectrum
        ends, to a few percent): what :func:`factorize` needs when it sizes from the data.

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
    ell = min(small, k + max(_OVERSAMPLE, int(k * _OVERSAMPLE_FRAC)))
    if small <= _THIN_SVD_MAX_SIDE or ell >= small // 2:
        if isinstance(h, MarkovHankel):
            h = h.dense()
        U, s, Vt = sla.svd(h, full_matrices=False, lapack_driver="gesdd", check_finite=False)
        return HankelSVD(U, s, Vt, "thin")
    rng = np.random.default_rng(seed)
    # Work from the short side: the range finder runs on h or h.T, whichever has fewer columns.
    wide = N > M
    if isinstance(h, MarkovHankel):
        a = h.products
    else:
        a = _DenseProducts(h.T if wide else h)
    q, _ = _range_basis(a, ell, rng, k, focus=signal_only)
    u, s, vt = _projected_svd(q, a)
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
    lowest = float(np.min(s)) / s[0]
    plateau = lowest < 1e-3 * floor
    if plateau:
        # The values reach a round-off plateau far below the floor: the floor may sit
        # above the weakest true modes (a 150-DOF chain's last modes are 5e-12 of the
        # first, its round-off 1e-16), so it is lowered to 1000x the plateau.
        floor = min(floor, max(1e3 * lowest, 1e-14))
    s = np.maximum(s, floor * s[0] * 1e-3)
    gaps = np.log10(s[:-1]) - np.log10(s[1:])  # gaps[i] separates order i+1 from i+2
    orders = np.arange(1, s.size)
    candidates = (orders % 2 == 0) & (s[:-1] > floor * s[0])
    if not np.any(candidates):
        return 2
    best = int(np.argmax(np.where(candidates, gaps, -np.inf)))
    if gaps[best] >= 2.0 or s.size < 8:
        return int(orders[best])
    if plateau:
        # Exact data whose weakest modes roll off into round-off without a cliff (near-
        # coincident modes of a 300-DOF chain fall a decade per pair from 1e-5 to 1e-16):
        # every value above the lowered floor is signal.
        count = int(np.sum(s > floor * s[0]))
        return max(2, count - (count % 2))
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


#: From this many outputs (and 4x as many outputs as inputs) a few block rows give H(0) the
#: rank, and the entries go to the time span instead (see :func:`_wide_blocks`).
_MANY_OUTPUTS = 64


def _wide_blocks(n_markov: int, p: int, m: int, order: int) -> tuple[int, int]:
    """Blocks for many outputs: the fewest block rows whose ``rows p`` is 1.5x the order
    (at least 3), and block columns over the whole rest of the record (within
    ``_DEFAULT_MAX_ENTRIES``, or 10x the order when that is more). Near-coincident
    frequencies (a long chain's modes crowd below its cut-off frequency) separate only
    over a long time span: on a noise-free 300-DOF chain, 9 x 2760 blocks hold 555 of its
    600 states above 1e-12 of the first singular value, 3 x 8180 blocks hold 594."""
    avail = n_markov - 1
    rows = max(int(np.ceil(1.5 * order / p)), 3)
    rows = min(rows, max(avail // 2, 1))
    budget = max(_DEFAULT_MAX_ENTRIES // (rows * p * m), int(np.ceil(10 * order / m)))
    cols = max(min(avail - rows, budget), 1)
    return rows, cols


def _default_blocks(n_markov: int, p: int, m: int, order: int) -> tuple[int, int]:
    """Default block rows/cols: each side at least 10x the order, spanning at least half
    the record when that fits in ``_DEFAULT_MAX_ENTRIES`` (short Hankels extrapolate poorly
    over long records), never more than the record allows."""
    if p >= _MANY_OUTPUTS and p >= 4 * m:
        return _wide_blocks(n_markov, p, m, order)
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


#: States :func:`factorize` computes beyond the order the singular values suggest, so that a
#: stabilization diagram can over-specify (identify's margin is 48) with room to spare.
_STATES_MARGIN = 64


def _resolve_blocks(
    n_markov: int, p: int, m: int, guess: int, rows: int | None, cols: int | None
) -> tuple[int, int]:
    if rows is None or cols is None:
        r0, c0 = _default_blocks(n_markov, p, m, max(guess, 2))
        rows = r0 if rows is None else rows
        cols = c0 if cols is None else cols
    for name, val in (("rows", rows), ("cols", cols)):
        if not isinstance(val, (int, np.integer)) or val < 1:
            raise IdentificationError(f"{name} must be a positive integer, got {val!r}")
    rows, cols = int(rows), int(cols)
    if rows + cols + 1 > n_markov:
        raise IdentificationError(
            f"rows + cols + 1 = {rows + cols + 1} Markov parameters are needed for a "
            f"{rows} x {cols} block Hankel and its shift, got {n_markov}: "
            "use fewer block rows/columns or a longer record"
        )
    return rows, cols


def _default_guess(n_markov: int) -> int:
    """Order used to size the default Hankel when none is given (the first states the
    SVD computes): what the record can carry, at most 200. It is a start, not a cap:
    :func:`_leading_svd_sized` computes more states, and :func:`_sized_hankel` more
    block rows/columns, when the singular values ask for them."""
    return min(2 * (n_markov // 4), 200)


#: A noise floor's values past the suggested order span less than this factor (their
#: last three quarters; see :func:`_spectrum_complete`).
_FLOOR_SPAN = 2.0


def _spectrum_complete(s: np.ndarray, k: int) -> bool:
    """Whether the ``k`` leading singular values computed show where the signal ends: the
    suggested order plus :data:`_STATES_MARGIN` fits, and the last values are either at
    round-off (exact data, 1e-10 of the first), past a cliff on a floor near round-off
    (:func:`_floor_past_cliff`) or on a flat noise floor (the last quarter
    spans less than a factor 1.25: 1.07 on the truss at 1 % noise, 1.6 on a noise-free
    150-DOF chain whose spectrum still decays). A spectrum still decaying has more signal.

    The floor must also be flat over its own span: past the suggested order, the last
    three quarters of the values computed within a factor :data:`_FLOOR_SPAN`. A
    noise-free 500-DOF chain's spectrum has a shelf (its 150th..250th values within a factor
    1.2) that passed the last-quarter test alone at 200 states, with the suggested order 4:
    its values past that order span a factor 5.5 (the truss at 1 % noise: 1.13-1.53 at
    150..500 states computed)."""
    s = s[:k]
    suggested = suggest_order(s)
    if suggested + _STATES_MARGIN > k:
        return False
    if s[-1] <= 1e-10 * s[0] or _floor_past_cliff(s, suggested):
        return True
    floor = s[suggested + (k - suggested) // 4]
    return bool(s[(3 * k) // 4] <= 1.25 * s[-1] and floor <= _FLOOR_SPAN * s[-1])


#: Decades the suggested order's drop must span for :func:`_floor_past_cliff`.
_CLIFF_DECADES = 4.0


def _floor_past_cliff(s: np.ndarray, suggested: int) -> bool:
    """Whether the values past a cliff at the suggested order are a floor near round-off
    rather than a weaker group of modes (exact data whose floor decays too slowly to reach
    1e-10 of the first soon): the drop at ``suggested`` spans at least
    :data:`_CLIFF_DECADES`, the values past it span fewer decades than the drop, fall by
    no step of 2 decades (the cliff :func:`suggest_order` looks for: a weaker group that
    ends within them) and end within a decade of the round-off floor (1e-9 of the first).

    A weaker group of modes a few decades below the cliff and not yet ended within the
    values computed stays above 1e-9 of the first, so the states are still doubled until
    its own cliff shows (tests/test_era.py). The noise-free MuJoCo truss: a 5.1-decade cliff
    after its 72 states (10^-3.0 to 10^-8.1 of the first), then 1.3 decades down to 3.7e-10
    at the 200th value, where the 1e-10 test alone doubled to 800 states (1.3e-10 at the
    400th, 2.6e-11 at the 800th) for the same order: 1.6 s instead of 23-27 s CPU."""
    if not 0 < suggested < s.size - 1 or s[0] <= 0:
        return False
    ls = np.log10(np.maximum(s, np.finfo(float).tiny))
    cliff = ls[suggested - 1] - ls[suggested]
    past = ls[suggested:]
    return bool(
        cliff >= _CLIFF_DECADES
        and past[0] - past[-1] < cliff
        and np.max(past[:-1] - past[1:]) < 2.0
        and s[-1] <= 1e-9 * s[0]
    )


def _leading_svd_sized(h0: np.ndarray, seed: int, start: int) -> HankelSVD:
    """Leading triplets of ``h0``, as many as the data need: start at ``start`` states and
    double until :func:`_spectrum_complete` (the thin SVD returns them all at once)."""
    small = min(h0.shape)
    k = min(small, max(start, 2))
    while True:
        svd = leading_svd(h0, k, seed=seed, signal_only=True)
        if svd.method == "thin" or k >= small or _spectrum_complete(svd.s, k):
            return svd
        k = min(small, 2 * k)


def _sized_svd(
    y: np.ndarray, rows: int | None, cols: int | None, seed: int
) -> tuple[int, int, HankelSVD]:
    """H(0) blocks and triplets sized from the data when no order is given: the default
    blocks for the first guess, then, while the suggested order plus the margin needs
    more rank than H(0) has and the record allows a larger Hankel, the blocks for that
    order (no fixed cap on the states)."""
    n_markov, p, m = y.shape
    guess = _default_guess(n_markov)
    fixed = rows is not None and cols is not None
    while True:
        r, c = _resolve_blocks(n_markov, p, m, guess, rows, cols)
        h0 = MarkovHankel(y, r, c)
        small = min(h0.shape)
        svd = _leading_svd_sized(h0, seed, min(small, max(guess, 2)))
        need = suggest_order(svd.s) + _STATES_MARGIN
        if fixed or need <= small or _spectrum_complete(svd.s, min(small, svd.s.size)):
            return r, c, svd
        r2, c2 = _resolve_blocks(n_markov, p, m, max(need, 2 * guess), rows, cols)
        if min(r2 * p, c2 * m) <= small:
            return r, c, svd  # the record allows no larger Hankel
        guess = max(need, 2 * guess)


@dataclass(frozen=True)
class HankelFactorization:
    """One SVD of H(0) and the projection ``G = U^T H(1) V`` over all its triplets: every
    ERA realization of order up to ``n_states`` follows from it without another SVD
    (Juang & Pappa 1985, Eqs. 20-26: the order-r realization uses the first r triplets,
    and its ``U_r^T H(1) V_r`` is the leading (r, r) block of G).

    Attributes
    ----------
    markov : (N, p, m) Markov parameters.
    dt : sampling interval, s.
    rows, cols : block rows and columns of H(0).
    svd : the leading triplets of H(0).
    g : (n_states, n_states) ``U^T H(1) V``.
    suggested_order : :func:`suggest_order` on the singular values.
    """

    markov: np.ndarray
    dt: float
    rows: int
    cols: int
    svd: HankelSVD
    g: np.ndarray
    suggested_order: int

    @property
    def n_states(self) -> int:
        """The largest order this factorization realizes."""
        return int(self.g.shape[0])

    @property
    def max_order(self) -> int:
        """The rank H(0) can have: ``min(rows p, cols m)``."""
        _, p, m = self.markov.shape
        return min(self.rows * p, self.cols * m)

    def realization(self, order: int) -> EraResult:
        """The ERA realization of state dimension ``order`` (<= ``n_states``)."""
        if not isinstance(order, (int, np.integer)) or not 1 <= order <= self.n_states:
            raise IdentificationError(
                f"order must be an integer in 1..{self.n_states} (the triplets computed), "
                f"got {order!r}"
            )
        order = int(order)
        s = self.svd.s[:order]
        if s[-1] <= 1e-14 * s[0]:
            raise IdentificationError(
                f"order {order} is beyond the numerical rank of the Hankel matrix "
                f"(singular value {order} is {s[-1] / s[0]:.1e} of the first): "
                f"use order <= {self.suggested_order} (the suggested order)"
            )
        return self.realization_unchecked(order)

    def realization_unchecked(self, order: int) -> EraResult:
        """As :meth:`realization` without the numerical-rank check (the stabilization
        diagram realizes orders past the rank of exact data on purpose)."""
        _, p, m = self.markov.shape
        A, B, C, obs, ctrl = _realize(self.g, self.svd, order, p, m)
        return EraResult(
            A=A, B=B, C=C, D=self.markov[0].copy(), dt=self.dt,
            singular_values=self.svd.s.copy(), suggested_order=self.suggested_order,
            rows=self.rows, cols=self.cols, svd_method=self.svd.method,
            observability=obs, controllability=ctrl,
        )


def factorization_from_svd(
    markov: np.ndarray, dt: float, rows: int, cols: int, svd: HankelSVD,
    states: int | None = None,
) -> HankelFactorization:
    """A :class:`HankelFactorization` from triplets already computed for H(0) of
    ``rows`` x ``cols`` blocks (``states``: how many of them to project, default all)."""
    y, dt = _check_markov(markov, dt)
    k = svd.s.size if states is None else min(int(states), svd.s.size)
    g = _shifted_projection(y, rows, cols, svd, k)
    return HankelFactorization(y, dt, rows, cols, svd, g, suggest_order(svd.s))


def factorize(
    markov: np.ndarray,
    dt: float,
    rows: int | None = None,
    cols: int | None = None,
    states: int | None = None,
    seed: int = 0,
) -> HankelFactorization:
    """One SVD of the ERA Hankel H(0), for realizations of every order up to ``states``.

    Parameters
    ----------
    markov : (N, p, m) Markov parameters, as for :func:`era`.
    dt : sampling interval, s.
    rows, cols : block rows/columns of H(0); default as :func:`era` with ``order=None``.
    states : triplets to compute at least. ``None``: sized from the data: the thin SVD
        when it is cheap (all triplets), else the randomized one, doubled until the
        suggested order plus a margin of 64 states fits (no fixed cap).
    seed : seed of the randomized SVD.

    Returns
    -------
    HankelFactorization; ``.realization(order)`` equals :func:`era` at that order on the
    same Hankel when the SVD is the thin one.
    """
    y, dt = _check_markov(markov, dt)
    n_markov, p, m = y.shape
    if states is not None and (not isinstance(states, (int, np.integer)) or states < 1):
        raise IdentificationError(f"states must be a positive integer, got {states!r}")
    if states is None:
        rows, cols, svd = _sized_svd(y, rows, cols, seed)
        return factorization_from_svd(y, dt, rows, cols, svd)
    rows, cols = _resolve_blocks(n_markov, p, m, int(states), rows, cols)
    h0 = MarkovHankel(y, rows, cols)
    if states > min(h0.shape):
        raise IdentificationError(
            f"{states} states exceed the rank a {h0.shape[0]} x {h0.shape[1]} Hankel can "
            f"have ({min(h0.shape)}): use more block rows/columns or fewer states"
        )
    svd = leading_svd(h0, int(states), seed=seed)
    return factorization_from_svd(y, dt, rows, cols, svd)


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
        by :func:`suggest_order` from the Hankel singular values (as many singular
        values are computed as the data need: no fixed cap).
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
    guess = order if order is not None else _default_guess(n_markov)
    if method == "era" and order is None:
        rows, cols, svd = _sized_svd(y, rows, cols, seed)
        top = min(suggest_order(svd.s), rows * p, cols * m)
        return factorization_from_svd(y, dt, rows, cols, svd, states=top).realization(top)
    if method == "era":
        rows, cols = _resolve_blocks(n_markov, p, m, guess, rows, cols)
        h0 = MarkovHankel(y, rows, cols)
        bases: tuple = (h0,)
    else:
        rows, cols = _resolve_blocks(n_markov, p, m, guess, rows, cols)
        bases = _dc_matrices(y, rows, cols, dc_lags, dc_tau)
        h0 = bases[0]
    max_order = min(h0.shape)
    if order is not None and order > max_order:
        raise IdentificationError(
            f"order {order} exceeds the rank a {h0.shape[0]} x {h0.shape[1]} Hankel can have "
            f"({max_order}): use more block rows/columns (rows={rows}, cols={cols}) or a "
            "lower order"
        )
    if order is not None:
        svd = leading_svd(h0, order, seed=seed)
    else:
        svd = _leading_svd_sized(h0, seed, min(max_order, max(guess, 2)))
    suggested = suggest_order(svd.s)
    if order is None:
        order = min(suggested, max_order)
    if method == "era":
        fac = factorization_from_svd(y, dt, rows, cols, svd, states=order)
        return fac.realization(order)
    s = svd.s[:order]
    if s[-1] <= 1e-14 * s[0]:
        raise IdentificationError(
            f"order {order} is beyond the numerical rank of the Hankel matrix "
            f"(singular value {order} is {s[-1] / s[0]:.1e} of the first): "
            f"use order <= {suggested} (the suggested order)"
        )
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
