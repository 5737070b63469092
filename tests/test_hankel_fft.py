"""The FFT Hankel products equal the dense ones (identification.hankel_fft)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from identification.era import block_hankel
from identification.errors import IdentificationError
from identification.hankel_fft import fft_hankel


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 40), cols=st.integers(1, 40), p=st.integers(1, 5),
       m=st.integers(1, 4), k=st.integers(1, 6), extra=st.integers(0, 5),
       seed=st.integers(0, 2**31 - 1))
def test_products_equal_the_dense_hankel(rows, cols, p, m, k, extra, seed):
    rng = np.random.default_rng(seed)
    markov = rng.standard_normal((rows + cols + extra, p, m))
    h = block_hankel(markov, rows, cols)
    op = fft_hankel(markov, rows, cols)
    assert op.shape == h.shape
    x = rng.standard_normal((cols * m, k))
    y = rng.standard_normal((rows * p, k))
    scale = np.abs(h).max() * np.sqrt(h.size)
    assert np.max(np.abs(op.matmul(x) - h @ x)) <= 1e-13 * scale * np.abs(x).max()
    assert np.max(np.abs(op.rmatmul(y) - h.T @ y)) <= 1e-13 * scale * np.abs(y).max()


def test_truss_sized_hankel_to_round_off():
    """The bootstrap's shape: 157 x 1408 blocks of 18 x 2, 114 columns."""
    rng = np.random.default_rng(0)
    markov = rng.standard_normal((1600, 18, 2))
    h = block_hankel(markov, 157, 1408)
    op = fft_hankel(markov, 157, 1408)
    x = rng.standard_normal((2816, 114))
    ref = h @ x
    assert np.max(np.abs(op.matmul(x) - ref)) <= 1e-14 * np.abs(ref).max() * 10


def test_short_record_is_refused():
    with pytest.raises(IdentificationError, match="needs 11 Markov parameters"):
        fft_hankel(np.ones((10, 2, 1)), 5, 6)


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(1, 40), cols=st.integers(1, 40), p=st.integers(1, 5),
       m=st.integers(1, 4), k=st.integers(1, 6), seed=st.integers(0, 2**31 - 1))
def test_single_precision_products_are_float32_to_its_round_off(rows, cols, p, m, k, seed):
    """The float32 operator (complex64 spectra: what ERA's Krylov blocks use) returns
    float32 within float32 round-off of the exact product, and ``scale`` scales it."""
    rng = np.random.default_rng(seed)
    markov = rng.standard_normal((rows + cols, p, m))
    h = block_hankel(markov, rows, cols)
    op = fft_hankel(markov, rows, cols, dtype=np.float32)
    x = rng.standard_normal((cols * m, k)).astype(np.float32)
    y = rng.standard_normal((rows * p, k)).astype(np.float32)
    hx, hty = op.matmul(x), op.rmatmul(y)
    assert hx.dtype == np.float32 and hty.dtype == np.float32
    scale = np.abs(h).max() * np.sqrt(h.size)
    assert np.max(np.abs(hx - h @ x)) <= 1e-5 * scale * np.abs(x).max()
    assert np.max(np.abs(hty - h.T @ y)) <= 1e-5 * scale * np.abs(y).max()
    half = fft_hankel(markov, rows, cols, dtype=np.float32, scale=0.5)
    assert np.array_equal(half.matmul(x), 0.5 * hx)  # a power of two scales exactly


@pytest.mark.parametrize("magnitude", [1.0, 1e35, 1e-35])
@pytest.mark.parametrize("rows, cols", [(30, 50), (50, 30)])
def test_single_from_the_float64_spectra_is_the_scaled_transform(magnitude, rows, cols):
    """ERA's float32 products round its float64 spectra (one transform,
    ``FftHankel.single``): the same complex64 spectra, bit for bit, as transforming the
    Markov parameters scaled by the power of two (``fft_hankel(..., scale=)``), far from
    float32's range or near it."""
    rng = np.random.default_rng(3)
    markov = magnitude * rng.standard_normal((rows + cols, 3, 2))
    scale = 2.0 ** -np.floor(np.log2(np.abs(markov[1:]).max()))
    direct = fft_hankel(markov, rows, cols, dtype=np.float32, scale=scale)
    rounded = fft_hankel(markov, rows, cols).single(scale)
    assert rounded.core.spec.dtype == np.complex64
    assert np.array_equal(rounded.core.spec, direct.core.spec)
    assert np.array_equal(rounded.core.spec_t, direct.core.spec_t)
    assert rounded.core.spec_t.flags.c_contiguous
