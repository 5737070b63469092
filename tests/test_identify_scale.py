"""One SVD per identification, no fixed cap on the states, and structures with hundreds of
modes (issue 12).

Noise-free chains are simulated exactly (``method="exact"``, no MuJoCo) and scored with
the harness scoring (exact modes paired by MAC and frequency). The chains keep one
dashpot at the root (``dampers=(0,)``) plus the end dashpot: the default chain's extra
dashpot at mid-span mixes neighbouring normal modes near the cut-off frequency so much
that CBSI's pseudo-normal modes, even from the exact complex modes, pair only about 94 %
of them (see docs/scaling.md and the test below).
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from systems import random_system

import identification as idn
import scenes
from harness.pipeline import identify as identify_module
from harness.pipeline.identify import identify
from harness.pipeline.scoring import score_experiment
from harness.simulation.mujoco_tests import simulate_experiment
from identification.era import factorization_from_svd, factorize
from identification.stabilization import diagram_from_factorization, stabilization

era_module = importlib.import_module("identification.era")
DT = 0.05


def _paired_fraction(n: int) -> tuple[float, object]:
    exp = simulate_experiment(scenes.load("chain", n=n, dampers=(0,)), method="exact")
    ident = identify(exp)
    scores = score_experiment(ident, exp, 0.0)
    return len(scores["modes"]) / n, ident


def test_chain_150_dof_noise_free_pairs_95_percent():
    frac, ident = _paired_fraction(150)
    assert frac >= 0.95
    assert ident.era.A.shape[0] >= 2 * 142  # more than the former 200-state cap


@pytest.mark.slow
def test_chain_300_dof_noise_free_pairs_95_percent():
    frac, _ = _paired_fraction(300)
    assert frac >= 0.95


def test_identify_computes_one_svd(monkeypatch):
    """The order probe, the stabilization diagram and the final ERA share one SVD."""
    calls = []
    real = era_module.leading_svd

    def counting(h, k, seed=0, **kw):
        calls.append((h.shape, k))
        return real(h, k, seed=seed, **kw)

    monkeypatch.setattr(era_module, "leading_svd", counting)
    # The thin SVD on both sides, so that the shared triplets are era()'s exactly.
    monkeypatch.setattr(era_module, "_THIN_SVD_MAX_SIDE", 10**9)
    s = random_system(2, 4, m=2)
    y = s.markov(DT, 300)
    rng = np.random.default_rng(7)
    noisy = y + 0.01 * y[1:].std(axis=0, keepdims=True) * rng.standard_normal(y.shape)
    notes: list[str] = []
    diagram, r = identify_module._stabilized_order(noisy, DT, None, None, notes)
    assert diagram is not None
    assert len(calls) == 1
    # The final realization is exactly era() at the chosen order on the same Hankel.
    monkeypatch.setattr(era_module, "leading_svd", real)
    ref = idn.era(noisy, DT, r.A.shape[0], rows=r.rows, cols=r.cols)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(r.A)),
                               np.sort_complex(np.linalg.eigvals(ref.A)), rtol=1e-9, atol=1e-12)


def test_diagram_from_factorization_equals_stabilization():
    s = random_system(4, 4, m=2)
    y = s.markov(DT, 600)
    rng = np.random.default_rng(3)
    noisy = y + 0.01 * y[1:].std(axis=0, keepdims=True) * rng.standard_normal(y.shape)
    orders = list(range(2, 31, 2))
    d1 = stabilization(noisy, DT, orders)
    fac = factorize(noisy, DT, rows=d1.rows, cols=d1.cols, states=30)
    d2 = diagram_from_factorization(fac, orders)
    assert d1.orders == d2.orders
    for a, b in zip(d1.levels, d2.levels, strict=True):
        np.testing.assert_allclose(a.frequency, b.frequency, rtol=1e-12)
        np.testing.assert_allclose(a.emac, b.emac, atol=1e-12)
        np.testing.assert_array_equal(a.stable, b.stable)


def test_factorization_rejects_orders_beyond_its_states():
    s = random_system(3, 4, m=2)
    y = s.markov(DT, 600)
    svd = idn.leading_svd(idn.block_hankel(y, 40, 80), 10)
    fac = factorization_from_svd(y, DT, 40, 80, svd, states=10)
    with pytest.raises(idn.IdentificationError, match="1..10"):
        fac.realization(12)
    with pytest.raises(idn.IdentificationError, match="exceeds the 10 states"):
        diagram_from_factorization(fac, [4, 12])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), noise=st.floats(0.005, 0.05))
def test_emac_matches_per_mode_definition(seed, noise):
    """The vectorized EMAC equals the per-mode definition of Pappa et al. (1993)."""
    s = random_system(seed % 50, 3, m=2)
    y = s.markov(DT, 400)
    rng = np.random.default_rng(seed)
    y = y + noise * y[1:].std(axis=0, keepdims=True) * rng.standard_normal(y.shape)
    r = idn.era(y, DT, 16)
    modes = idn.complex_modes_discrete(r)
    got = idn.emac(r, modes)
    p, m = r.C.shape[0], r.B.shape[1]
    z, W = np.linalg.eig(r.A)
    Winv = np.linalg.inv(W)
    lam_all = np.log(z.astype(complex)) / r.dt
    obs, ctrl = r.observability @ W, Winv @ r.controllability
    nr, nc = obs.shape[0] // p, ctrl.shape[1] // m

    def coh(a, b):
        aa, ab = np.abs(a), np.abs(b)
        ratio = np.minimum(aa / ab, ab / aa)
        wgt = np.clip(1 - np.abs(np.angle(a / b)) / (np.pi / 4), 0, 1)
        return float(np.sum(ratio * wgt * ab**2) / np.sum(ab**2))

    for i, lam in enumerate(modes.lam):
        k = int(np.argmin(np.abs(lam_all - lam)))
        reach = int(np.log(1e-3) / np.log(abs(z[k])))
        kr, kc = min(nr - 1, reach), min(nc - 1, reach)
        want = coh(obs[kr * p:(kr + 1) * p, k], obs[:p, k] * z[k] ** kr) * coh(
            ctrl[k, kc * m:(kc + 1) * m], ctrl[k, :m] * z[k] ** kc)
        assert got[i] == pytest.approx(want, abs=1e-10)


def test_randomized_svd_tail_as_accurate_as_exact_on_noisy_data():
    """Signal of rank 40 with a flat noise floor: the tail singular values (where the
    order is chosen) within 1 % of an exact SVD's (3 fixed power iterations: ~5 %)."""
    rng = np.random.default_rng(0)
    M, N, k = 1600, 1200, 48
    left = np.linalg.qr(rng.standard_normal((M, 40)))[0]
    right = np.linalg.qr(rng.standard_normal((N, 40)))[0]
    h = (left * np.logspace(0, -2.5, 40)) @ right.T
    h += 2e-3 / np.sqrt(N) * rng.standard_normal((M, N))
    r = idn.leading_svd(h, k)
    assert r.method == "randomized"
    exact = np.linalg.svd(h, compute_uv=False)
    assert np.max(np.abs(r.s[:k] / exact[:k] - 1)) < 0.01


def test_suggest_order_counts_a_roll_off_into_round_off():
    """Exact data whose weakest values fall a decade per step into round-off, with no
    single cliff, keep every value above the plateau."""
    s = np.concatenate([np.logspace(0, -5, 500), np.logspace(-6, -12, 8),
                        np.full(100, 1e-16)])
    assert idn.suggest_order(s) == 508


def _with_spectrum(s: np.ndarray, shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    left = np.linalg.qr(rng.standard_normal((shape[0], s.size)))[0]
    right = np.linalg.qr(rng.standard_normal((shape[1], s.size)))[0]
    return (left * s) @ right.T


def _shelf_spectrum() -> np.ndarray:
    """Noise-free, the shape of a 500-DOF chain's Hankel spectrum (docs/scaling.md): a
    steep first drop, a steady decay, a shelf (a factor 1.2 over 100 values), a decay to
    3e-5, then round-off: 380 values."""
    return np.concatenate([[1.0, 0.5, 0.2, 0.1], np.logspace(-1.1, -2.75, 147),
                           np.logspace(-2.76, -2.84, 100), np.logspace(-2.85, -4.5, 129)])


def test_a_shelf_in_a_noise_free_spectrum_is_not_a_noise_floor():
    """The 500-DOF chain failure: 200 states of a noise-free spectrum that ends on its
    shelf passed the former flat-floor test (last quarter within 1.25) with the order
    suggested from them 4; the floor test now also needs the values past that order flat."""
    s = _shelf_spectrum()
    k = 200
    assert s[(3 * k) // 4] <= 1.25 * s[k - 1]  # what fooled the former test
    assert idn.suggest_order(s[:k]) == 4
    assert not era_module._spectrum_complete(s, k)
    noisy = np.concatenate([np.logspace(0, -3, 40), 1e-4 * np.linspace(1.1, 1.0, 160)])
    assert era_module._spectrum_complete(noisy, 200)  # a flat floor still ends the search


def test_sized_svd_computes_every_state_of_a_noise_free_shelf(monkeypatch):
    """The triplets are re-computed with more states until the noise-free spectrum reaches
    round-off: the suggested order is the rank (380), not the 4 of the first 200 values.
    (An exact SVD stands in for the randomized one, so that the first 200 values are the
    spectrum's own and end on its shelf.)"""

    def exact_leading(h, k, seed=0, **_):  # the speed branch passes signal_only
        u, sv, vt = np.linalg.svd(h, full_matrices=False)
        ell = min(sv.size, k + max(16, k // 4))
        return era_module.HankelSVD(u[:, :ell], sv[:ell], vt[:ell], "randomized")

    monkeypatch.setattr(era_module, "leading_svd", exact_leading)
    s = _shelf_spectrum()
    h = _with_spectrum(s, (420, 450))
    svd = era_module._leading_svd_sized(h, 0, 200)
    assert svd.s.size >= s.size
    assert idn.suggest_order(svd.s) == s.size


def _exact_cbsi_paired(scene) -> int:
    """Exact normal modes the scorer pairs with CBSI applied to the scene's exact complex
    modes (no data, no ERA)."""
    from harness.pipeline.scoring import ExactModes, pair_modes
    from identification.modal import complex_modes_continuous
    from identification.realization import ContinuousRealization
    from scenes.truth import compute_truth

    n = scene.M.shape[0]
    mi = np.linalg.inv(scene.M)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-mi @ scene.K, -mi @ scene.D]])
    b = np.zeros((2 * n, 1))
    b[n:, 0] = mi[:, scene.inputs[0]]
    c = np.hstack([np.eye(n), np.zeros((n, n))])
    modes = complex_modes_continuous(ContinuousRealization(a, b, c, np.zeros((n, 1))))
    cb = idn.cbsi(modes, collocated={0: scene.inputs[0]})
    t = compute_truth(scene.M, scene.D, scene.K, tuple(range(n)))
    exact = ExactModes(t.omega2, t.phi, t.Xi, np.zeros(n), np.zeros(n))
    return len(pair_modes(cb.phi_y, np.sqrt(cb.omega2), exact))


def test_default_chain_pairing_is_capped_by_cbsi_not_by_era():
    """The 95 % goal and the default chain: CBSI on the EXACT complex modes of the 100-DOF
    default chain already pairs fewer than 95 of its 100 normal modes (the mid-span dashpot
    mixes close normal modes), and ERA on noise-free data loses at most one mode more;
    without the mid-span dashpot the exact ceiling is above 95 %."""
    default = scenes.load("chain", n=100)
    ceiling = _exact_cbsi_paired(default)
    assert ceiling < 95
    assert _exact_cbsi_paired(scenes.load("chain", n=100, dampers=(0,))) >= 95
    exp = simulate_experiment(default, method="exact")
    got = len(score_experiment(identify(exp, n_boot=0), exp, 0.0)["modes"])
    assert ceiling - 1 <= got <= ceiling


def test_corrected_owner_is_one_to_one_for_half_mixed_pairs():
    """Two CBSI modes mixed half and half by T (the default chain's close pairs): the
    largest entries of both corrected columns sit in one row, and the owner must still
    give each CBSI mode its own corrected mode (the reported shapes read it)."""
    from dataclasses import replace

    from identification.uncertainty import corrected_owner

    cb = _paper_like_cbsi()
    cm = idn.correct(cb)
    t = np.eye(cb.n_modes)
    t[:2, :2] = [[0.72, 0.71], [0.69, -0.70]]  # both columns largest in row 0
    owner = corrected_owner(replace(cm, T=t))
    assert sorted(owner.tolist()) == list(range(cb.n_modes))
    assert owner[2:].tolist() == list(range(2, cb.n_modes))
    # where the per-column maxima are distinct, the owner is exactly them
    assert corrected_owner(cm).tolist() == np.argmax(np.abs(cm.T), axis=0).tolist()


def _paper_like_cbsi() -> idn.CbsiModel:
    s = random_system(11, 4, m=1)
    r = idn.era(s.markov(DT, 400), DT, 8)
    return idn.cbsi(idn.complex_modes_discrete(r), collocated={0: 0})


def test_default_chain_100_dof_corrected_shapes_pair_every_mode():
    """With a sensor at every mass and every mode identified, the well-determined
    correction (Eq. 38) recovers the normal modes that CBSI's pseudo-normal modes miss:
    all 100 of the default 100-DOF chain pair (CBSI: fewer than 95, above)."""
    from harness.pipeline.scoring import exact_modes, pair_modes

    exp = simulate_experiment(scenes.load("chain", n=100), method="exact")
    ident = identify(exp, n_boot=0)
    cm = ident.corrected
    assert cm is not None and cm.case == "well-determined"
    assert len(pair_modes(cm.phi_y, np.sqrt(cm.omega2), exact_modes(exp.truth))) == 100


def _exact_cbsi(scene) -> tuple[idn.CbsiModel, object, np.ndarray]:
    """CBSI of the scene's exact complex modes (no data, no ERA), the exact modes for the
    scorer, and each complex mode's amplitude at the driven mass over its largest."""
    from harness.pipeline.scoring import ExactModes
    from identification.modal import complex_modes_continuous
    from identification.realization import ContinuousRealization
    from scenes.truth import compute_truth

    n, drive = scene.M.shape[0], scene.inputs[0]
    mi = np.linalg.inv(scene.M)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-mi @ scene.K, -mi @ scene.D]])
    b = np.zeros((2 * n, 1))
    b[n:, 0] = mi[:, drive]
    c = np.hstack([np.eye(n), np.zeros((n, n))])
    modes = complex_modes_continuous(ContinuousRealization(a, b, c, np.zeros((n, 1))))
    t = compute_truth(scene.M, scene.D, scene.K, tuple(range(n)))
    amp = np.abs(modes.c[drive]) / np.abs(modes.c).max(axis=0)
    return (idn.cbsi(modes, collocated={0: drive}),
            ExactModes(t.omega2, t.phi, t.Xi, np.zeros(n), np.zeros(n)), amp)


@pytest.mark.slow
def test_default_300_dof_chain_has_a_mode_the_end_force_cannot_excite():
    """Why the reported shapes of the default 300-DOF chain cannot reach 95 %: the
    mid-span dashpot localizes one complex mode (30.28 Hz) around itself, its amplitude at
    the driven end mass 1e-14 of its peak, so no input-output data show it, while the
    correction (Eq. 38) needs every mode: driven at DOF 151 instead, where every mode
    has amplitude, the correction of the exact complex modes pairs all 300 normal modes
    (CBSI's pseudo-normal modes 283)."""
    from harness.pipeline.scoring import pair_modes

    _, _, amp = _exact_cbsi(scenes.load("chain", n=300))
    hidden = np.flatnonzero(amp < 1e-12)
    assert hidden.size == 1 and amp[np.argsort(amp)[1]] > 1e-6
    cb, exact, amp = _exact_cbsi(scenes.load("chain", n=300, inputs=(151,)))
    assert amp.min() > 1e-6
    assert len(pair_modes(cb.phi_y, np.sqrt(cb.omega2), exact)) < 285
    cm = idn.correct(cb)
    assert len(pair_modes(cm.phi_y, np.sqrt(cm.omega2), exact)) == 300


def _completed_pencil(u: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, ...]:
    """(M, D, K) of the symmetric pencil whose 2n eigenpairs are ``u`` (n x n, unit
    modal mass ``u^T (2 lam M + D) u = 1``) and ``lam`` with their conjugates, from the
    receptance's moments (Lancaster 1966): with S_j = sum 2 Re(lam^j u u^T), S_0 = 0,
    S_1 = M^-1, S_2 = -M^-1 D M^-1 and -sum 2 Re(u u^T / lam) = K^-1."""

    def sym(a: np.ndarray) -> np.ndarray:
        return 0.5 * (a + a.T)

    m = sym(np.linalg.inv(2 * np.real((u * lam) @ u.T)))
    k = sym(np.linalg.inv(-2 * np.real((u / lam) @ u.T)))
    d = sym(-m @ (2 * np.real((u * lam**2) @ u.T)) @ m)
    return m, d, k


@pytest.mark.slow
def test_default_300_dof_chain_end_force_record_does_not_determine_its_normal_modes():
    """Why no method reading only the end-force record and the model of the paper (a
    symmetric, passive second-order system, no structure of M, D, K assumed) can promise
    285 of the default 300-DOF chain's normal modes (docs/scaling.md, "identifiability").

    The 299 complex modes the end force excites fix, by completeness (S_0 = sum over all
    600 eigenpairs of u u^T = 0), the outer product 2 Re(u u^T) of the one it cannot
    (30.28 Hz, 2e-14 of its amplitude at the drive), but not its eigenvalue nor a
    hyperbolic rotation t of its real and imaginary parts. Every choice gives a symmetric
    pencil with the same 299 modes and the same end-force receptance column at every
    mass; two passive ones (M, K positive definite, D semidefinite): the chain itself
    (its normal modes pair 300) and one whose normal modes pair fewer than 285."""
    import scipy.linalg

    from harness.pipeline.scoring import ExactModes, pair_modes
    from identification.modal import complex_modes_continuous
    from identification.realization import ContinuousRealization
    from scenes.truth import compute_truth

    scene = scenes.load("chain", n=300)
    n, drive = scene.M.shape[0], scene.inputs[0]
    mm, dd, kk = scene.M, scene.D, scene.K
    mi = np.linalg.inv(mm)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-mi @ kk, -mi @ dd]])
    b = np.zeros((2 * n, 1))
    b[n:, 0] = mi[:, drive]
    modes = complex_modes_continuous(
        ContinuousRealization(a, b, np.hstack([np.eye(n), np.zeros((n, n))]), np.zeros((n, 1))))
    lam, psi = modes.lam, modes.c
    # unit modal mass: u^T (2 lam M + D) u = 1
    u = psi / np.sqrt(np.einsum("ik,ij,jk->k", psi, mm, psi) * 2 * lam
                      + np.einsum("ik,ij,jk->k", psi, dd, psi))
    hidden = int(np.argmin(np.abs(psi[drive]) / np.abs(psi).max(axis=0)))
    assert np.abs(u[drive, hidden]) < 1e-12 * np.abs(u[:, hidden]).max()
    seen = np.delete(np.arange(n), hidden)
    s0 = 2 * np.real(u[:, seen] @ u[:, seen].T)
    w, v = np.linalg.eigh(s0)
    assert np.sort(np.abs(w))[-3] < 1e-8 * np.abs(w).max()  # rank 2: one missing mode
    p_, q_ = np.sqrt(-w[0] / 2) * v[:, 0], np.sqrt(w[-1] / 2) * v[:, -1]
    # the hidden mode in that basis: Re u = sign (cosh t p + sinh t q)
    coef = np.linalg.lstsq(np.c_[p_, q_], np.real(u[:, hidden]), rcond=None)[0]
    sign, t_true = np.sign(coef[0]), float(np.arcsinh(coef[1] * np.sign(coef[0])))
    lam_h = lam[hidden]
    t = compute_truth(mm, dd, kk, tuple(range(n)))
    exact = ExactModes(t.omega2, t.phi, t.Xi, np.zeros(n), np.zeros(n))
    unit = np.zeros(n)
    unit[drive] = 1.0
    w_hz = 2 * np.pi * np.linspace(0.5, 33.0, 24)
    h_true = np.array([np.linalg.solve(-x * x * mm + 1j * x * dd + kk, unit) for x in w_hz])
    paired = []
    for freq_ratio, zeta_ratio, rot in ((1.0, 1.0, t_true), (0.98, 2.0, -1.2)):
        wn, zeta = abs(lam_h) * freq_ratio, -lam_h.real / abs(lam_h) * zeta_ratio
        lam_c = complex(-zeta * wn, wn * np.sqrt(1 - zeta**2))
        u_c = sign * ((np.cosh(rot) * p_ + np.sinh(rot) * q_)
                      + 1j * (np.sinh(rot) * p_ + np.cosh(rot) * q_))
        m2, d2, k2 = _completed_pencil(np.c_[u[:, seen], u_c], np.r_[lam[seen], lam_c])
        assert np.linalg.eigvalsh(m2)[0] > 0 and np.linalg.eigvalsh(k2)[0] > 0
        ed = np.linalg.eigvalsh(d2)
        assert ed[0] > -1e-7 * ed[-1]  # passive: D semidefinite to round-off
        h = np.array([np.linalg.solve(-x * x * m2 + 1j * x * d2 + k2, unit) for x in w_hz])
        assert np.abs(h - h_true).max() < 1e-8 * np.abs(h_true).max()  # the same record
        om2, phi = scipy.linalg.eigh(k2, m2)
        paired.append(len(pair_modes(phi, np.sqrt(om2), exact)))
    assert paired[0] == 300
    assert paired[1] < 285
