"""Products with a block Hankel matrix by FFT, without forming it.

The ERA Hankel H(0) of ``rows`` x ``cols`` blocks has block (i, j) = ``T[i + j]`` with
``T[k] = markov[1 + k]`` (:func:`identification.era.block_hankel`). Its product with a block
vector is a correlation of the Markov sequence with that vector, so a product of discrete
Fourier transforms. With R = rows <= C = cols (the other case is the transpose), the
long index j is cut into chunks of c blocks: chunk q contributes
``y_q[i] = sum_j' T[q c + i + j'] X[q c + j']``, the linear convolution of the segment
``T[q c : q c + R + c - 1]`` with the chunk reversed, read at ``i + c - 1``; a circular
convolution of length ``Lc >= R + c - 1`` does not wrap there. The chunks' spectra are
summed before one inverse transform (overlap-save in the frequency domain), so a product
with k columns costs transforms of ``(m k C / c + p k)`` sequences of length ``Lc``
instead of ``(p + m) k`` of length ``R + C``; ``c = sqrt(m C R / p)`` minimizes it. On the
truss's 2826 x 2816 Hankel (157 x 1408 blocks of 18 x 2) with 114 columns: about a tenth
of the dense product's flops and none of the 64 MB copy.

The bootstrap (:mod:`identification.uncertainty`) multiplies each replicate's Hankel by a
few blocks of ~n columns; this is what it uses. Round-off is that of the FFT, about
``eps log2(Lc)`` relative to ``||T||`` per entry, the order of a dense product's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.fft as sfft

from .errors import IdentificationError


@dataclass(frozen=True)
class _ShortHankel:
    """Hankel of R x C blocks (p x m each, R <= C) as its chunks' spectra.

    ``spec`` (F, p, nc m): chunk q's segment spectrum in columns ``q m : (q + 1) m``;
    ``spec_t`` the same transposed, (F, nc m, p), contiguous for the batched products.
    Complex64 spectra make every product single precision (float32 in, float32 out).
    The transforms run along the first (time) axis of arrays whose other axes are the
    columns, so that no product needs a transposed copy of its operand or its result.
    """

    spec: np.ndarray
    spec_t: np.ndarray
    R: int
    C: int
    p: int
    m: int
    c: int
    nc: int
    L: int

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.float32 if self.spec.dtype == np.complex64 else np.float64)

    def matmul(self, x: np.ndarray) -> np.ndarray:
        """``H @ x``, x (C m, k) -> (R p, k)."""
        k = x.shape[1]
        nc, c, m = self.nc, self.c, self.m
        xp = np.zeros((nc * c, m * k), dtype=self.dtype)
        xp[: self.C] = x.reshape(self.C, m * k)
        # chunk q, reversed in time: (nc, c, m k), its transform along the time axis
        fx = sfft.rfft(xp.reshape(nc, c, m * k)[:, ::-1], n=self.L, axis=1)  # (nc, F, m k)
        fx = fx.transpose(1, 0, 2).reshape(-1, nc * m, k)  # (F, nc m, k)
        fy = np.matmul(self.spec, fx)  # (F, p, k)
        y = sfft.irfft(fy, n=self.L, axis=0)[c - 1 : c - 1 + self.R]  # (R, p, k)
        return y.reshape(self.R * self.p, k)

    def rmatmul(self, y: np.ndarray) -> np.ndarray:
        """``H.T @ y``, y (R p, k) -> (C m, k)."""
        k = y.shape[1]
        nc, c, m, p, R = self.nc, self.c, self.m, self.p, self.R
        yr = np.asarray(y, dtype=self.dtype).reshape(R, p * k)[::-1]
        fy = sfft.rfft(yr, n=self.L, axis=0)  # (F, p k)
        fz = np.matmul(self.spec_t, fy.reshape(-1, p, k))  # (F, nc m, k)
        z = sfft.irfft(fz, n=self.L, axis=0)[R - 1 : R - 1 + c]  # (c, nc m, k)
        z = z.reshape(c, nc, m * k).transpose(1, 0, 2).reshape(nc * c, m * k)[: self.C]
        return z.reshape(self.C * m, k)


def _short_hankel(t: np.ndarray, R: int, C: int) -> _ShortHankel:
    """The chunked spectra of the Hankel ``[t[i + j]]`` (t (R + C - 1, p, m), R <= C), in
    float64 (complex128 spectra; :meth:`FftHankel.single` rounds them to complex64)."""
    _, p, m = t.shape
    c = int(min(C, max(1, round(np.sqrt(m * C * R / p)))))
    nc = -(-C // c)
    length = sfft.next_fast_len(R + c - 1, real=True)
    seg = R + c - 1
    tp = np.zeros((nc * c + R - 1, p, m))
    tp[: t.shape[0]] = t
    # segment q: tp[q c : q c + seg], time last for the transform
    idx = np.arange(nc)[:, None] * c + np.arange(seg)[None, :]
    segs = tp[idx].transpose(0, 2, 3, 1)  # (nc, p, m, seg)
    spec = sfft.rfft(segs, n=length, axis=-1)  # (nc, p, m, F)
    spec = np.ascontiguousarray(spec.transpose(3, 1, 0, 2).reshape(-1, p, nc * m))
    spec_t = np.ascontiguousarray(spec.transpose(0, 2, 1))
    return _ShortHankel(spec=spec, spec_t=spec_t, R=R, C=C, p=p, m=m, c=c, nc=nc, L=length)


@dataclass(frozen=True)
class FftHankel:
    """H(0) of ``rows`` x ``cols`` blocks of a (N, p, m) Markov sequence, by FFT.

    ``core`` is the chunked Hankel of the orientation with fewer block rows (H itself, or
    its transpose when ``transposed``).
    """

    core: _ShortHankel
    rows: int
    cols: int
    p: int
    m: int
    transposed: bool

    @property
    def shape(self) -> tuple[int, int]:
        return self.rows * self.p, self.cols * self.m

    def matmul(self, x: np.ndarray) -> np.ndarray:
        """``H @ x`` for x of shape (cols m, k); returns (rows p, k)."""
        x = np.asarray(x)
        return self.core.rmatmul(x) if self.transposed else self.core.matmul(x)

    def rmatmul(self, y: np.ndarray) -> np.ndarray:
        """``H.T @ y`` for y of shape (rows p, k); returns (cols m, k)."""
        y = np.asarray(y)
        return self.core.matmul(y) if self.transposed else self.core.rmatmul(y)

    def single(self, scale: float = 1.0) -> FftHankel:
        """``scale`` times this operator in single precision: its spectra (times ``scale``, a
        power of two for float32's range) rounded once to complex64, without transforming
        the Markov parameters again."""
        spec = (self.core.spec if scale == 1.0 else self.core.spec * scale).astype(np.complex64)
        core = replace(self.core, spec=spec, spec_t=np.ascontiguousarray(spec.transpose(0, 2, 1)))
        return replace(self, core=core)


def fft_hankel(markov: np.ndarray, rows: int, cols: int, dtype: type = np.float64,
               scale: float = 1.0) -> FftHankel:
    """The :class:`FftHankel` of H(0) (block (i, j) = ``markov[1 + i + j]``).

    Parameters
    ----------
    markov : (N, p, m) Markov parameters, ``markov[0]`` the direct term (unused).
    rows, cols : block rows and columns.
    dtype : float64, or float32 for single-precision products (float32 operands and
        results; a product's round-off is then about ``eps32 log2(L)`` of ``||T||``).
    scale : the operator is ``scale`` H(0) (float32's range: the caller scales data near
        3e38 or 1e-38 by a power of two).

    Raises
    ------
    IdentificationError when the record is shorter than ``rows + cols`` samples.
    """
    n, p, m = markov.shape
    need = rows + cols
    if need > n:
        raise IdentificationError(
            f"a {rows} x {cols} block Hankel needs {need} Markov parameters, got {n}: use "
            "fewer block rows/columns or a longer record"
        )
    t = np.asarray(markov[1:need], dtype=float)
    if scale != 1.0:
        t = t * scale
    if rows <= cols:
        core = _short_hankel(t, rows, cols)
    else:
        core = _short_hankel(t.transpose(0, 2, 1), cols, rows)
    op = FftHankel(core=core, rows=rows, cols=cols, p=p, m=m, transposed=rows > cols)
    return op.single() if np.dtype(dtype) == np.float32 else op
