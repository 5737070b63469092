"""Products with a block Hankel matrix by FFT, without forming it.

The ERA Hankel H(0) of ``rows`` x ``cols`` blocks has block (i, j) = ``markov[1 + i + j]``
(:func:`identification.era.block_hankel`). Its product with a block vector is a
correlation of the Markov sequence with that vector, so it is a product of discrete
Fourier transforms: ``(H X)[i] = sum_j T[i + j] X[j]`` with ``T[k] = markov[1 + k]`` is the
linear convolution of ``T`` with ``X`` reversed, read at ``i + cols - 1``; a circular
convolution of length ``L >= rows + cols - 1`` does not wrap there. The cost is
O((p + m) k L log L) for k columns against O(rows p cols m k) for the dense product, and
no (rows p) x (cols m) array is written: on the truss's 2826 x 2816 Hankel with 82
columns, about a fifth of the flops and none of the 64 MB copy.

The bootstrap (:mod:`identification.uncertainty`) multiplies each replicate's Hankel by a
few blocks of ~n columns; this is what it uses. Round-off is that of the FFT, about
``eps log2(L)`` relative to ``||T||`` per entry, the order of a dense product's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from .errors import IdentificationError


@dataclass(frozen=True)
class FftHankel:
    """H(0) of ``rows`` x ``cols`` blocks of a (N, p, m) Markov sequence, as its spectrum.

    Attributes
    ----------
    spec : (L // 2 + 1, p, m) real FFT of ``markov[1 : rows + cols]`` along time, zero
        padded to ``L``, frequency first for the batched per-frequency products. The
        transforms of the vectors run along their last axis (contiguous rows: twice as
        fast as along the first here).
    rows, cols, p, m, L : block sizes, output and input counts, FFT length.
    """

    spec: np.ndarray
    rows: int
    cols: int
    p: int
    m: int
    L: int

    @property
    def shape(self) -> tuple[int, int]:
        return self.rows * self.p, self.cols * self.m

    def matmul(self, x: np.ndarray) -> np.ndarray:
        """``H @ x`` for x of shape (cols m, k); returns (rows p, k)."""
        k = x.shape[1]
        # the blocks reversed: the correlation becomes a convolution
        xr = x.reshape(self.cols, self.m, k)[::-1].transpose(1, 2, 0)  # (m, k, cols)
        fx = sfft.rfft(xr, n=self.L, axis=-1)
        fy = np.matmul(self.spec, fx.transpose(2, 0, 1)).transpose(1, 2, 0)  # (p, k, F)
        y = sfft.irfft(fy, n=self.L, axis=-1)[..., self.cols - 1 : self.cols - 1 + self.rows]
        return y.transpose(2, 0, 1).reshape(self.rows * self.p, k)

    def rmatmul(self, y: np.ndarray) -> np.ndarray:
        """``H.T @ y`` for y of shape (rows p, k); returns (cols m, k)."""
        k = y.shape[1]
        yr = y.reshape(self.rows, self.p, k)[::-1].transpose(1, 2, 0)  # (p, k, rows)
        fy = sfft.rfft(yr, n=self.L, axis=-1)
        fx = np.matmul(self.spec.transpose(0, 2, 1), fy.transpose(2, 0, 1)).transpose(1, 2, 0)
        x = sfft.irfft(fx, n=self.L, axis=-1)[..., self.rows - 1 : self.rows - 1 + self.cols]
        return x.transpose(2, 0, 1).reshape(self.cols * self.m, k)


def fft_hankel(markov: np.ndarray, rows: int, cols: int) -> FftHankel:
    """The :class:`FftHankel` of H(0) (block (i, j) = ``markov[1 + i + j]``).

    Parameters
    ----------
    markov : (N, p, m) Markov parameters, ``markov[0]`` the direct term (unused).
    rows, cols : block rows and columns.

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
    length = sfft.next_fast_len(rows + cols - 1, real=True)
    tail = np.asarray(markov[1:need], dtype=float).transpose(1, 2, 0)
    spec = np.ascontiguousarray(sfft.rfft(tail, n=length, axis=-1).transpose(2, 0, 1))
    return FftHankel(spec=spec, rows=rows, cols=cols, p=p, m=m, L=length)
