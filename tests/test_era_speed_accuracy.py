"""The randomized SVD's cheap paths keep their accuracy: on a noise floor the one float64
pass (left Ritz vectors, singular values from the projection's Gram matrix) against an
exact SVD; on exact data the two-pass step that keeps the triplets exact; and the
stabilization diagram's nested realizations against ``realization_unchecked``.
"""

from __future__ import annotations

import importlib

import numpy as np
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st
from systems import random_system

import identification as idn

era_module = importlib.import_module("identification.era")
stab_module = importlib.import_module("identification.stabilization")

DT = 0.05


def _noisy_hankel(noise: float, seed: int = 3) -> np.ndarray:
    """H(0) (1200 x 1200) of a 5-mode system's pulse response with white noise of
    ``noise`` times the response's rms: a signal of rank 10 above a flat noise floor."""
    y = random_system(seed, 5, m=2).markov(DT, 1000)
    rng = np.random.default_rng(seed)
    y = y + noise * np.sqrt(np.mean(y[1:] ** 2)) * rng.standard_normal(y.shape)
    return idn.block_hankel(y, 300, 600)  # 4 outputs x 300, 2 inputs x 600


def test_noise_floor_triplets_match_an_exact_svd():
    h = _noisy_hankel(0.02)
    k = 120
    rand = idn.leading_svd(h, k, signal_only=True)
    assert rand.method == "randomized"
    u, sv, vt = sla.svd(h, full_matrices=False)
    # a noise floor: the one-pass step applies (smallest wanted value far above 1e-4)
    assert sv[k] > 1e-3 * sv[0]
    rel = np.abs(rand.s[:k] / sv[:k] - 1)
    assert np.max(rel[:10]) <= 1e-8  # the signal
    # the floor as far as a diagram over-specifies (suggested order + 48), not waited for
    # beyond it
    judged = idn.suggest_order(sv) + era_module._FOCUS_MARGIN
    assert np.max(rel[:judged]) <= 1e-3
    assert np.max(rel) <= 5e-2
    # the signal subspace to the float32 rounding of the Krylov basis (angle ~ 6e-8 s_1 /
    # gap: 1 - cos ~ 1e-9), far inside what the noise moves it by (~ floor / s_10), and
    # the identity ERA relies on exactly
    cos = sla.svdvals(u[:, :10].T @ rand.U[:, :10])
    assert 1 - np.min(cos) <= 1e-7
    assert np.max(np.abs(rand.U.T @ h - rand.s[:, None] * rand.Vt)) <= 1e-12 * sv[0]
    assert np.max(np.abs(rand.U.T @ rand.U - np.eye(rand.s.size))) <= 1e-10
    assert np.max(np.abs(rand.Vt @ rand.Vt.T - np.eye(rand.s.size))) <= 1e-6


def test_nearly_exact_data_keep_the_float64_step():
    # a floor at 1e-7 of the data: float32 rounding of the Krylov basis would be of its
    # size, so the two-pass float64 step must be taken and the signal stays exact to 1e-10
    h = _noisy_hankel(1e-7)
    k = 60
    rand = idn.leading_svd(h, k, signal_only=True)
    sv = sla.svdvals(h)
    assert sv[k] < 1e-4 * sv[0]
    assert np.max(np.abs(rand.s[:10] - sv[:10])) <= 1e-10 * sv[0]


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10**6), st.integers(5, 40), st.sampled_from([1e-9, 1e-3, 1.0]))
def test_projected_svd_identity_holds_for_any_basis(seed, ell, tail):
    """U^T a = diag(s) Vt to round-off and U orthonormal, by either route (the Gram route
    when every value is above 1e-4 of the first, QR + SVD when some are at round-off)."""
    rng = np.random.default_rng(seed)
    n = 3 * ell
    a = rng.standard_normal((4 * ell, n)) * np.geomspace(1.0, tail, n)[None, :]
    q = np.linalg.qr(rng.standard_normal((4 * ell, ell)))[0]
    u, s, vt = era_module._projected_svd(q, a)
    ref = sla.svdvals(q.T @ a)
    assert np.all(np.diff(s) <= 1e-12 * s[0])
    assert np.max(np.abs(s - ref)) <= 1e-8 * ref[0]
    assert np.max(np.abs(u.T @ a - s[:, None] * vt)) <= 1e-12 * np.abs(a).max() * n
    assert np.max(np.abs(u.T @ u - np.eye(ell))) <= 1e-12


def test_diagram_realizations_equal_realization_unchecked():
    y = random_system(2, 4, m=2).markov(DT, 1200)
    rng = np.random.default_rng(0)
    y = y + 1e-3 * np.abs(y).max() * rng.standard_normal(y.shape)
    fac = era_module.factorize(y, DT, rows=300, cols=400)
    assert fac.svd.method == "randomized"
    realize = stab_module._nested_realizations(fac, 40)
    for order in (2, 17, 40):
        new, ref = realize(order), fac.realization_unchecked(order)
        for name in ("A", "B", "C", "D", "observability", "controllability",
                     "singular_values"):
            assert np.array_equal(getattr(new, name), getattr(ref, name)), (order, name)


def _system_markov(noise: float, seed: int = 3) -> np.ndarray:
    y = random_system(seed, 5, m=2).markov(DT, 1000)
    rng = np.random.default_rng(seed)
    return y + noise * np.sqrt(np.mean(y[1:] ** 2)) * rng.standard_normal(y.shape)


def test_fft_products_give_the_dense_matrix_triplets():
    """ERA's randomized SVD multiplies by H(0) with FFTs (era.MarkovHankel): on a noise
    floor its triplets are the dense products' to float32 rounding of the Krylov blocks;
    on exact data of low rank exact to float64 round-off, and on both the identity ERA
    relies on (``U^T H = diag(s) Vt`` on the tall side) holds to round-off."""
    for noise, k in ((0.02, 120), (0.0, 20)):
        y = _system_markov(noise)
        for rows, cols in ((200, 700), (450, 400)):  # wide and tall H(0)
            h = idn.block_hankel(y, rows, cols)
            via_fft = idn.leading_svd(era_module.MarkovHankel(y, rows, cols), k,
                                      signal_only=True)
            dense = idn.leading_svd(h, k, signal_only=True)
            assert via_fft.method == dense.method == "randomized"
            sv = sla.svdvals(h)
            if noise:
                assert np.max(np.abs(via_fft.s[:10] / sv[:10] - 1)) <= 1e-8
                assert np.max(np.abs(via_fft.s[:60] / dense.s[:60] - 1)) <= 1e-4
            else:
                assert np.max(np.abs(via_fft.s[:10] - sv[:10])) <= 1e-10 * sv[0]
            if h.shape[0] >= h.shape[1]:
                res = via_fft.U.T @ h - via_fft.s[:, None] * via_fft.Vt
            else:
                res = h @ via_fft.Vt.T - via_fft.U * via_fft.s[None, :]
            assert np.max(np.abs(res)) <= 1e-12 * sv[0]


def test_doubling_passes_transform_the_markov_parameters_once(monkeypatch):
    """``_leading_svd_sized`` doubles the states over one MarkovHankel; its passes share
    the Hankel's FFT spectra (one transform of the Markov parameters, however many
    passes) and the last pass's triplets are a fresh Hankel's, bit for bit."""
    transforms, passes = [], []
    real_fft, real_svd = era_module.fft_hankel, era_module.leading_svd

    def counted_fft(*args, **kw):
        transforms.append(args[1:3])
        return real_fft(*args, **kw)

    def counted_svd(h, k, *args, **kw):
        passes.append(k)
        return real_svd(h, k, *args, **kw)

    monkeypatch.setattr(era_module, "fft_hankel", counted_fft)
    monkeypatch.setattr(era_module, "leading_svd", counted_svd)
    y = _system_markov(0.02)
    svd = era_module._leading_svd_sized(era_module.MarkovHankel(y, 450, 400), 0, 8)
    assert svd.method == "randomized" and len(passes) >= 3
    assert transforms == [(450, 400)]
    fresh = real_svd(era_module.MarkovHankel(y, 450, 400), passes[-1], signal_only=True)
    for name in ("U", "s", "Vt"):
        assert np.array_equal(getattr(svd, name), getattr(fresh, name)), name
