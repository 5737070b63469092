"""Bad input gets a clear IdentificationError that names the problem, never a numpy traceback."""

from __future__ import annotations

import numpy as np
import pytest
from systems import paper_system

import identification as idn


@pytest.fixture(scope="module")
def markov():
    return paper_system().markov(0.1, 200)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((10, 3)), "3 dimension"),
        (np.zeros((2, 3, 1)), "at least 3"),
        (np.zeros((50, 3, 1)), "all zeros"),
        ("abc", "numeric"),
    ],
)
def test_era_rejects_bad_markov(bad, match):
    with pytest.raises(idn.IdentificationError, match=match):
        idn.era(bad, dt=0.1, order=2)


def test_era_rejects_nan(markov):
    m = markov.copy()
    m[5, 1, 0] = np.nan
    with pytest.raises(idn.IdentificationError, match=r"NaN/inf.*\(5, 1, 0\)"):
        idn.era(m, dt=0.1, order=6)


def test_era_rejects_bad_dt_and_order(markov):
    with pytest.raises(idn.IdentificationError, match="dt"):
        idn.era(markov, dt=0.0, order=6)
    with pytest.raises(idn.IdentificationError, match="positive integer"):
        idn.era(markov, dt=0.1, order=2.5)


def test_era_order_larger_than_hankel(markov):
    with pytest.raises(idn.IdentificationError, match="exceeds the rank"):
        idn.era(markov, dt=0.1, order=20, rows=3, cols=5)


def test_era_hankel_larger_than_record(markov):
    with pytest.raises(idn.IdentificationError, match="longer record"):
        idn.era(markov, dt=0.1, order=6, rows=150, cols=150)


def test_era_order_beyond_numerical_rank(markov):
    with pytest.raises(idn.IdentificationError, match="numerical rank"):
        idn.era(markov, dt=0.1, order=10)


def test_cbsi_needs_a_collocated_pair(markov):
    r = idn.era(markov, dt=0.1, order=6)
    with pytest.raises(idn.IdentificationError, match="collocated"):
        idn.cbsi(r, collocated={})
    with pytest.raises(idn.IdentificationError, match="out of range"):
        idn.cbsi(r, collocated={0: 3})
    with pytest.raises(idn.IdentificationError, match="out of range"):
        idn.cbsi(r, collocated={1: 0})
    with pytest.raises(idn.IdentificationError, match="gauge"):
        idn.cbsi(r, collocated={0: 1}, gauge="nope")


def test_cbsi_no_complex_modes():
    # A first-order (real-pole) response has no underdamped modes.
    k = np.arange(200)
    markov = np.zeros((200, 1, 1))
    markov[1:, 0, 0] = 0.9 ** k[:-1]
    r = idn.era(markov, dt=0.1, order=1)
    with pytest.raises(idn.IdentificationError, match="no underdamped complex modes.*real"):
        idn.cbsi(r, collocated={0: 0})


def test_correct_rejects_bad_indices(markov):
    cb = idn.cbsi(idn.era(markov, dt=0.1, order=6), collocated={0: 1})
    with pytest.raises(idn.IdentificationError, match="out of range"):
        idn.correct(cb, sensors=[5])
    with pytest.raises(idn.IdentificationError, match="repeated"):
        idn.correct(cb, modes=[0, 0])
    with pytest.raises(idn.IdentificationError, match="CbsiModel"):
        idn.correct("not a model")


def test_underdetermined_nonconvergence_is_reported_not_returned():
    """Eq. A2 with s < -b^T N2^-1 b has no real solution: the SQP must raise."""
    from identification.correction import _sqp_scalar

    b = np.array([0.1, 0.0])
    n2 = np.eye(2)
    x, _, ok = _sqp_scalar(b, n2, s=-1.0, tol=1e-13, max_iter=50)
    assert not ok


def test_mac_shape_mismatch():
    with pytest.raises(idn.IdentificationError, match="same sensors"):
        idn.mac(np.ones(3), np.ones(4))
