"""The bootstrap's replicate ERA equals ERA where it takes its shortcuts.

``identification.uncertainty._replicate_era`` without a start (a Hankel small enough for
ERA's thin SVD) takes its basis from the Gram matrix's leading eigenvectors: the
realization must reproduce ERA's Markov parameters and poles to round-off, and where the
Gram would lose too much (s_1 / s_order > 1e4) it must be ERA's own.
"""

import numpy as np
import pytest

import identification as idn
from identification.uncertainty import _replicate_era
from tests.systems import random_system


def _noisy(seed: int, n: int = 4, noise: float = 0.01, n_samples: int = 400):
    s = random_system(seed, n, m=1)
    dt = 0.05
    mk = s.markov(dt, n_samples)
    rng = np.random.default_rng(seed)
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0))
    noisy = mk + noise * rms * rng.standard_normal(mk.shape)
    noisy[0] = mk[0]
    return noisy, dt


def _poles(r) -> np.ndarray:
    z = np.linalg.eigvals(r.A)
    return z[np.lexsort((z.imag, z.real))]


def test_gram_basis_equals_thin_svd_era():
    noisy, dt = _noisy(3)
    order, rows, cols = 14, 60, 150  # 4 modes + noise states, as the nominal order is
    ref = idn.era(noisy, dt=dt, order=order, rows=rows, cols=cols)
    got = _replicate_era(noisy, dt, order, rows, cols, None, 1)
    assert got.svd_method == "gram" and ref.svd_method == "thin"  # the shortcut was taken
    mk_ref = idn.markov_parameters(ref, 200)
    mk_got = idn.markov_parameters(got, 200)
    assert np.max(np.abs(mk_got - mk_ref)) <= 1e-9 * np.max(np.abs(mk_ref))
    assert np.max(np.abs(_poles(got) - _poles(ref))) <= 1e-9


def test_ill_conditioned_hankel_falls_back_to_era():
    noisy, dt = _noisy(5, noise=1e-9)  # nearly exact data: s_order is at the noise floor
    order, rows, cols = 14, 60, 150
    ref = idn.era(noisy, dt=dt, order=order, rows=rows, cols=cols)
    got = _replicate_era(noisy, dt, order, rows, cols, None, 1)
    assert got.svd_method == ref.svd_method
    assert np.array_equal(got.A, ref.A)


@pytest.mark.parametrize("shape", [(300, 12), (12, 300), (9, 9), (1, 1)])
@pytest.mark.parametrize("singular", [False, True])
def test_permuted_l_is_scipys_lu_bit_for_bit(shape, singular):
    """The replicates' LU bases (``_permuted_l``: LAPACK getrf through the wrapper that
    releases the GIL) equal ``scipy.linalg.lu(x, permute_l=True)[0]`` exactly, layout too,
    so the threaded bootstrap changed no interval."""
    import scipy.linalg as sla

    from identification.uncertainty import _permuted_l

    x = np.random.default_rng(shape[0] + 7 * shape[1]).standard_normal(shape)
    if singular:
        x[:, 0] = 0.0
    ref = sla.lu(x.copy(), permute_l=True, overwrite_a=True, check_finite=False)[0]
    got = _permuted_l(x)
    assert got.shape == ref.shape and got.flags.c_contiguous == ref.flags.c_contiguous
    assert got.tobytes() == ref.tobytes()
