"""ERA properties not covered elsewhere, and the stabilization diagram.

Exact data: the pulse response of a random non-proportionally damped system (tests/systems),
whose block Hankel matrices have rank exactly 2 n. Relative errors are against the peak
of the data. BLAS is pinned to one thread: on two shared cores the timings (and so the
test time) otherwise vary by orders of magnitude.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import scipy.linalg as sla
from systems import random_system

import identification as idn
from identification.stabilization import (
    PhysicalModes,
    StabilizationDiagram,
    physical_modes,
    stabilization,
)

era_module = importlib.import_module("identification.era")
stab_module = importlib.import_module("identification.stabilization")

DT = 0.05


def _markov_error(r: idn.DiscreteRealization, markov: np.ndarray) -> float:
    y_hat = idn.markov_parameters(r, markov.shape[0])
    return float(np.max(np.abs(y_hat - markov)) / np.max(np.abs(markov)))


def _true_modes(sys_) -> tuple[np.ndarray, np.ndarray]:
    """Exact natural frequencies (Hz) and damping ratios, by frequency."""
    lam = np.linalg.eigvals(sys_.continuous().A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    return np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam)


@pytest.fixture(scope="module")
def exact4():
    """4 modes, 4 displacement outputs, 2 inputs (input 0 collocated with output 0)."""
    s = random_system(3, 4, m=2)
    return s, s.markov(DT, 1000)


# ---------------------------------------------------------------------------------------
# ERA on exact data


@pytest.mark.parametrize(
    ("rows", "cols", "method", "tall"),
    [
        (60, 15, "thin", True),  # 240 x 30
        (10, 40, "thin", False),  # 40 x 80
        (300, 400, "randomized", True),  # 1200 x 800
        (200, 600, "randomized", False),  # 800 x 1200
    ],
)
def test_tall_and_wide_hankels_reproduce_exact_markov(exact4, rows, cols, method, tall):
    s, y = exact4
    p, m = y.shape[1:]
    r = idn.era(y, DT, 8, rows=rows, cols=cols)
    assert r.svd_method == method
    assert (rows * p > cols * m) == tall
    assert _markov_error(r, y) <= 1e-10


@pytest.mark.parametrize("shape", [(1200, 800), (800, 1200)])
def test_thin_and_randomized_svd_agree_on_low_rank_data(shape):
    rng = np.random.default_rng(11)
    k = 10
    left = np.linalg.qr(rng.standard_normal((shape[0], k)))[0]
    right = np.linalg.qr(rng.standard_normal((shape[1], k)))[0]
    s_true = np.logspace(0, -4, k)  # a 1e4 spread, as on structural Hankels
    h = (left * s_true) @ right.T
    rand = idn.leading_svd(h, k)
    assert rand.method == "randomized"
    u, sv, vt = sla.svd(h, full_matrices=False)  # the thin reference
    assert np.max(np.abs(rand.s[:k] - sv[:k])) <= 1e-10 * sv[0]
    assert np.max(np.abs(sv[:k] - s_true)) <= 1e-10
    proj_u = rand.U[:, :k] @ rand.U[:, :k].T - u[:, :k] @ u[:, :k].T
    proj_v = rand.Vt[:k].T @ rand.Vt[:k] - vt[:k].T @ vt[:k]
    assert np.linalg.norm(proj_u, 2) <= 1e-10
    assert np.linalg.norm(proj_v, 2) <= 1e-10
    # The identity ERA uses on the side the range finder ran on (see era._shifted_projection).
    if shape[0] >= shape[1]:
        res = rand.U.T @ h - rand.s[:, None] * rand.Vt
    else:
        res = h @ rand.Vt.T - rand.U * rand.s[None, :]
    assert np.max(np.abs(res)) <= 1e-12 * sv[0]


def test_thin_and_randomized_paths_agree_through_era(exact4, monkeypatch):
    _, y = exact4
    rand = idn.era(y, DT, 8, rows=300, cols=400)
    monkeypatch.setattr(era_module, "_THIN_SVD_MAX_SIDE", 10**9)
    thin = idn.era(y, DT, 8, rows=300, cols=400)
    assert (rand.svd_method, thin.svd_method) == ("randomized", "thin")
    assert np.max(np.abs(rand.singular_values[:8] - thin.singular_values[:8])) <= (
        1e-10 * thin.singular_values[0])
    z_r = np.sort_complex(np.linalg.eigvals(rand.A))
    z_t = np.sort_complex(np.linalg.eigvals(thin.A))
    assert np.max(np.abs(z_r - z_t)) <= 1e-10


@pytest.mark.parametrize("lags", [0, 1])
@pytest.mark.parametrize(("rows", "cols"), [(30, 30), (20, 60)])
def test_era_dc_reproduces_exact_markov(exact4, lags, rows, cols):
    _, y = exact4
    r = idn.era(y, DT, 8, rows=rows, cols=cols, method="era/dc", dc_lags=lags)
    assert _markov_error(r, y) <= 1e-9


@pytest.mark.parametrize(("n", "seed"), [(2, 0), (3, 1), (4, 2), (5, 3)])
def test_suggested_order_is_twice_the_modes_on_exact_data(n, seed):
    y = random_system(seed, n, m=1).markov(DT, 600)
    r = idn.era(y, DT)
    assert r.suggested_order == 2 * n
    assert r.order == 2 * n


def test_same_realization_as_python_control_up_to_similarity():
    control = pytest.importorskip("control")
    y = random_system(1, 3, m=1).markov(DT, 200)
    r = idn.era(y, DT, 6, rows=30, cols=30)
    # python-control: (outputs, inputs, samples), block rows m, block columns n; dt=True
    # keeps B unscaled.
    sysd, sv = control.eigensys_realization(np.transpose(y, (1, 2, 0)), 6, m=30, n=30, dt=True)
    z_idn = np.sort_complex(np.linalg.eigvals(r.A))
    z_pc = np.sort_complex(np.linalg.eigvals(np.asarray(sysd.A)))
    assert np.max(np.abs(z_idn - z_pc)) <= 1e-10
    np.testing.assert_allclose(sv[:6], r.singular_values[:6], rtol=1e-12)
    # Both are balanced realizations of the same SVD: equal up to the sign of each state.
    signs = np.sign(np.sum(r.C * np.asarray(sysd.C), axis=0))
    t = np.diag(signs)
    np.testing.assert_allclose(t @ r.A @ t, np.asarray(sysd.A), atol=1e-10)
    np.testing.assert_allclose(t @ r.B, np.asarray(sysd.B), atol=1e-10 * np.abs(r.B).max())


def _two_group_markov(n_strong: int, n_weak: int, weak: float, n_samples: int):
    """Exact Markov parameters (2 outputs, 2 inputs) of lightly damped modes whose input
    residues are 1 for ``n_strong`` modes and ``weak`` for ``n_weak`` more, frequencies
    interleaved (0.05..3 rad per sample, damping ratios 0.2-0.4 %), and the true poles."""
    rng = np.random.default_rng(0)
    n = n_strong + n_weak
    theta = np.sort(rng.uniform(0.05, 3.0, n))
    rng.shuffle(theta)
    zeta = rng.uniform(0.002, 0.004, n)
    radius = np.exp(-zeta * theta)
    a = sla.block_diag(*[r * np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
                         for r, t in zip(radius, theta, strict=True)])
    scale = np.repeat(np.where(np.arange(n) < n_strong, 1.0, weak), 2)
    b = rng.standard_normal((2 * n, 2)) * scale[:, None]
    c = rng.standard_normal((2, 2 * n))
    r = idn.DiscreteRealization(a, b, c, np.zeros((2, 2)), DT)
    return idn.markov_parameters(r, n_samples), np.linalg.eigvals(a)


def test_sized_states_find_a_weak_group_below_a_cliff():
    """Exact data, 20 modes and 120 more 4.4 decades below them (their own cliff, 5.1
    decades into round-off, at the 280th value): the first 200 states computed (250 with
    the oversampling) end inside the weak group on a 4.4-decade cliff with 1.4 decades past
    it, which a cliff rule alone (cliff >= 4 decades, fewer past it) took for a floor and
    stopped at order 40. The states are doubled until the weak group's end shows, and
    every pole is found."""
    y, poles = _two_group_markov(20, 120, 5e-7, 1200)
    r = idn.era(y, DT)
    assert r.svd_method == "randomized"
    ls = np.log10(r.singular_values[:200] / r.singular_values[0])
    cliff = ls[39] - ls[40]
    assert cliff >= era_module._CLIFF_DECADES and ls[40] - ls[-1] < cliff  # the trap
    assert r.singular_values.size > 280
    assert r.suggested_order == r.order == 280
    z = np.linalg.eigvals(r.A)
    err = np.abs(z[:, None] - poles[None, :]).min(axis=0)
    assert np.max(err) <= 1e-6


def _truss_shaped_spectrum(tail_end: float, tail_start: float = 10**-8.1) -> np.ndarray:
    """200 values shaped as the noise-free MuJoCo truss's (docs/scaling.md): 72 from 1 to
    10^-3, a cliff (5.1 decades), then a slow decay to ``tail_end``."""
    return np.concatenate([np.logspace(0, -3.0, 72),
                           np.logspace(np.log10(tail_start), np.log10(tail_end), 128)])


def test_a_floor_near_round_off_past_a_cliff_ends_the_search():
    """A cliff of 4 decades or more at the suggested order, then fewer decades down to
    within a decade of round-off, ends the search (the truss: 3.7e-10 at the 200th value,
    where the 1e-10 test alone doubled the states to 800); the same shape still above 1e-9
    (a weaker group not yet ended), or with a second cliff past the first, does not."""
    assert era_module._spectrum_complete(_truss_shaped_spectrum(3.7e-10), 200)
    weak = _truss_shaped_spectrum(1e-8, tail_start=10**-7.2)  # 4.2 decades, then 0.8
    assert era_module._floor_past_cliff(weak[:200], 72) is False
    assert not era_module._spectrum_complete(weak, 200)
    s = _truss_shaped_spectrum(3.7e-10)
    s[150:] *= 1e-2  # 2 decades down past the cliff: a group that ends within the values
    assert not era_module._floor_past_cliff(s, 72)
    s = _truss_shaped_spectrum(3.7e-10)
    s[72:] *= 10**1.5  # a 3.6-decade drop is no cliff for this rule
    assert not era_module._spectrum_complete(s, 200)


# ---------------------------------------------------------------------------------------
# Stabilization diagram


def test_stabilization_exact_data_true_modes_stable_from_2n(exact4, monkeypatch):
    s, y = exact4
    f_true, z_true = _true_modes(s)
    n = f_true.size
    calls = []
    real_svd = stab_module.leading_svd

    def counting_svd(*args, **kwargs):
        calls.append(args[0].shape)
        return real_svd(*args, **kwargs)

    monkeypatch.setattr(stab_module, "leading_svd", counting_svd)
    d = stabilization(y[:600], DT, range(2, 25, 2))
    assert isinstance(d, StabilizationDiagram)
    assert len(calls) == 1  # one SVD for the whole diagram
    assert d.orders == tuple(range(2, 25, 2)) and d.skipped == ()
    for lv in d.levels:
        if lv.order < 2 * n:
            continue
        near = [int(np.argmin(np.abs(lv.frequency - f))) for f in f_true]
        np.testing.assert_allclose(lv.frequency[near], f_true, rtol=1e-9)
        np.testing.assert_allclose(lv.damping[near], z_true, rtol=1e-7)
        assert np.all(lv.emac[near] > 0.95)
        if lv.order > 2 * n:
            assert np.all(lv.stable[near]), f"order {lv.order}"
    # Order 2n is exactly era(order=2n) on the same Hankel (thin SVD: same triplets).
    r = idn.era(y[:600], DT, 2 * n, rows=d.rows, cols=d.cols)
    lam_era = idn.complex_modes_discrete(r).lam
    np.testing.assert_allclose(d.at(2 * n).modes.lam, lam_era, rtol=1e-10)
    pm = physical_modes(d)
    assert isinstance(pm, PhysicalModes)
    np.testing.assert_allclose(pm.frequency, f_true, rtol=1e-9)
    np.testing.assert_allclose(pm.damping, z_true, rtol=1e-7)
    assert np.all(pm.count >= 3)
    assert idn.cbsi(pm.modes, {0: 0}).omega2.size == n  # ready for CBSI


@pytest.mark.parametrize("seed", [2, 4, 12])
def test_stabilization_noisy_data_true_modes_cluster_noise_poles_do_not(seed):
    s = random_system(seed, 4, m=2)
    f_true, z_true = _true_modes(s)
    y = s.markov(DT, 600)
    rng = np.random.default_rng(100 + seed)
    noisy = y + 0.01 * y[1:].std(axis=0, keepdims=True) * rng.standard_normal(y.shape)
    d = stabilization(noisy, DT, range(2, 41, 2))
    top = d.levels[-1]
    assert top.frequency.size > f_true.size  # over-specified: noise poles are there
    pm = physical_modes(d)
    assert pm.frequency.size == f_true.size  # and none of them is taken as physical
    np.testing.assert_allclose(pm.frequency, f_true, rtol=0.01)
    np.testing.assert_allclose(pm.damping, z_true, rtol=0.3)
    assert pm.order < 40
    # Without the EMAC check noise chains can pass; the count check alone still keeps
    # every true mode.
    loose = physical_modes(d, emac_min=0.0)
    for f in f_true:
        assert np.min(np.abs(loose.frequency - f) / f) < 0.01


def test_stabilization_errors(exact4):
    _, y = exact4
    with pytest.raises(idn.IdentificationError, match="orders"):
        stabilization(y, DT, [])
    with pytest.raises(idn.IdentificationError, match="orders"):
        stabilization(y, DT, [2.5, 4])
    with pytest.raises(idn.IdentificationError, match="freq_tol"):
        stabilization(y, DT, [2, 4], freq_tol=0)
    with pytest.raises(idn.IdentificationError, match="exceeds"):
        stabilization(y, DT, [2, 50], rows=5, cols=5)
    with pytest.raises(idn.IdentificationError, match="Markov parameters"):
        stabilization(y, DT, [2, 4], rows=600, cols=600)
    with pytest.raises(idn.IdentificationError, match="StabilizationDiagram"):
        physical_modes("not a diagram")
    d = stabilization(y[:300], DT, [4, 8])
    with pytest.raises(idn.IdentificationError, match="min_count"):
        physical_modes(d, min_count=0)
    with pytest.raises(idn.IdentificationError, match="not in the diagram"):
        d.at(6)
