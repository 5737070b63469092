"""Invariants of the identification over random non-proportionally damped systems."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from systems import align_signs, random_system

import identification as idn
from identification.correction import consistency_residual

DT = 0.05
N_SAMPLES = 600
SETTINGS = settings(max_examples=20, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
systems = st.tuples(st.integers(0, 10_000), st.integers(2, 5), st.integers(1, 2))


def _identify(seed, n, m):
    sysm = random_system(seed, n, m)
    markov = sysm.markov(DT, N_SAMPLES)
    r = idn.era(markov, dt=DT, order=2 * n)
    return sysm, markov, r


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


#: Draws beyond these are outside what an exact-data bound near 1e-8 can claim, so the
#: invariants skip them (hypothesis.assume): a Hankel singular-value spread s_1/s_2n above
#: 2e4 (a mode the collocated pair barely sees: seed 1177, n 2, proportional, has a
#: shape component 1e-3 of the largest there, spread 5.9e4 and h2 6e-6 of phi_y) or an
#: eigenvector condition number above 100 (close, strongly coupled modes: args
#: (369, 5, 1), three modes within 1 %, condition 188). Both found by the 20-seed run.
MAX_SPREAD = 2e4
MAX_EIGVEC_COND = 100.0


def _conditioning(sysm, r=None) -> float:
    """Factor (>= 1) by which round-off errors grow on this system; skips (assume) the
    draws beyond :data:`MAX_SPREAD` / :data:`MAX_EIGVEC_COND` when ``r`` is given.

    Two things the generator can draw make the exact-data results lose digits: two modes
    close in frequency (eigenvectors and the Eq. 22 solve go as 1/gap: seed 1322, n 4 has
    two modes 0.07 % apart and an Eq. 22 residual of 6.7e-8) and a mode with a near-node
    at the collocated sensor (the mass normalization divides by it: seed 833, n 3 has
    |phi| 5e-4 of the largest and h2 9.2e-9 of phi_y). Bounds are 1e-8-ish times this
    factor, which is 1 for a 1 % gap and a node ratio above 1 %; with the realization
    ``r``, also the eigenvector condition number of its A over 5.
    """
    om2, phi, _ = sysm.normal_modes()
    om = np.sqrt(om2)
    gap = float(np.min(np.diff(om) / om[:-1])) if om.size > 1 else 1.0
    node = float(np.min(np.abs(phi[0])) / np.abs(phi[0]).max())
    factor = max(1.0, 0.01 / max(gap, 1e-12), 0.01 / max(node, 1e-12))
    if r is not None:
        sv = r.singular_values
        spread = float(sv[0] / sv[r.order - 1])
        kappa = float(np.linalg.cond(np.linalg.eig(r.A)[1]))
        assume(spread <= MAX_SPREAD and kappa <= MAX_EIGVEC_COND)
        factor = max(factor, kappa / 5)
    return factor


@SETTINGS
@given(systems)
def test_era_reproduces_exact_markov_parameters(args):
    _, markov, r = _identify(*args)
    assert _rel(idn.markov_parameters(r, N_SAMPLES), markov) < 1e-9


@SETTINGS
@given(systems)
def test_cbsi_is_a_similarity_transform(args):
    """CBSI's Eq. 15 model reproduces the Markov parameters to 1e-9 relative."""
    _, markov, r = _identify(*args)
    cb = idn.cbsi(r, collocated={0: 0})
    rd = idn.to_discrete(cb.realization(), DT)
    assert _rel(idn.markov_parameters(rd, N_SAMPLES), markov) < 1e-9


@SETTINGS
@given(systems)
@example((1322, 4, 1))  # two modes 0.07 % apart (issue 13)
@example((1431, 4, 1))  # nearly proportional: ||Vd|| 0.037, 1 / ||xi|| 6.6
def test_correction_with_all_sensors_returns_the_truth(args):
    """l >= n on exact data: true Om2, Phi at the sensors and Phi^T D Phi to 1e-8."""
    sysm, markov, r = _identify(*args)
    tol = 1e-8 * _conditioning(sysm, r)
    cm = idn.correct(idn.cbsi(r, collocated={0: 0}))
    om2, phi, xi = sysm.normal_modes()
    assert _rel(cm.omega2, om2) < tol
    shapes = align_signs(cm.phi_y, phi)
    assert _rel(shapes, phi) < tol
    s = np.sign(np.sum(cm.phi_y * phi, axis=0))
    assert _rel(cm.Xi * np.outer(s, s), xi) < tol
    # Eq. 29 on the scale of Vd's terms: Vd ~ 1 / xi where damping couples, so relative to
    # max(||Vd||, 1 / ||xi||). ``residual_consistency`` divides by ||Vd|| alone, which a
    # nearly proportional draw makes small: (1431, 4, 1) has ||Vd|| 0.037 against
    # 1 / ||xi|| 6.6, residual_consistency 1.7e-8 with Xi exact to 1e-13.
    cb = idn.cbsi(r, collocated={0: 0})
    eq29 = np.linalg.norm(consistency_residual(cm.Vd, cb.xi))
    assert eq29 / max(np.linalg.norm(cm.Vd), 1.0 / np.linalg.norm(cb.xi)) < tol
    assert cm.definiteness.m_positive_definite and cm.definiteness.k_positive_definite


@SETTINGS
@given(systems)
def test_corrected_second_order_model_reproduces_markov(args):
    """Eq. 24 (normal-mode form, full Xi) is a similarity transform of the data on exact data."""
    sysm, markov, r = _identify(*args)
    cm = idn.correct(idn.cbsi(r, collocated={0: 0}))
    n = cm.n_modes
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(cm.omega2), -cm.Xi]])
    B = np.vstack([np.zeros((n, cm.phi_u.shape[0])), cm.phi_u.T])
    C = np.hstack([cm.phi_y, np.zeros_like(cm.phi_y)])
    rd = idn.to_discrete(idn.ContinuousRealization(A, B, C, r.D), DT)
    assert _rel(idn.markov_parameters(rd, N_SAMPLES), markov) < 1e-8 * _conditioning(sysm, r)


@SETTINGS
@given(st.integers(0, 10_000), st.integers(3, 5), st.integers(1, 2))
@example(690, 3, 2)  # two modes 0.006 % apart (hypothesis seed 3 of the 20-seed run)
def test_consistency_criterion_holds_at_the_sqp_solution(seed, n, n_sensors):
    sysm, _, r = _identify(seed, n, 1)
    cond = _conditioning(sysm, r)  # seed 690, n 3: two modes 0.006 % apart, Eq. 29 at 2.6e-9
    cb = idn.cbsi(r, collocated={0: 0})
    try:
        cm = idn.correct(cb, sensors=list(range(n_sensors)))
    except idn.IdentificationError as exc:
        # A non-converging SQP must say so, never return garbage.
        assert "did not converge" in str(exc) or "not positive definite" in str(exc)
        return
    assert cm.case == "under-determined"
    vd = cm.Vd
    eq29 = idn.consistency_residual(vd, cb.xi)
    assert np.abs(eq29).max() < 1e-9 * cond * max(1.0, np.abs(vd).max())
    theta_y = cb.h2[:n_sensors] - cb.phi_y[:n_sensors] @ vd
    assert np.abs(theta_y).max() < 1e-9 * cond * np.abs(cb.h2).max()


@SETTINGS
@given(st.integers(0, 10_000), st.integers(2, 5))
@example(833, 3)  # a near-node at the collocated sensor (issue 13)
def test_proportional_damping_gives_vd_zero(seed, n):
    sysm = random_system(seed, n, 1, proportional=True)
    r = idn.era(sysm.markov(DT, N_SAMPLES), dt=DT, order=2 * n)
    cb = idn.cbsi(r, collocated={0: 0})
    cond = _conditioning(sysm, r)
    assert np.abs(cb.h2).max() < 1e-8 * cond * np.abs(cb.phi_y).max()
    cm = idn.correct(cb)
    assert np.abs(cm.Vd).max() < 1e-8 * cond
    om2, phi, xi = sysm.normal_modes()
    assert np.allclose(np.diag(cm.Xi), np.diag(xi), rtol=1e-7 * cond)


@pytest.mark.parametrize("seed, n, m, test", [
    (833, 3, 1, "proportional"),  # near-node at the collocated sensor (issue 13)
    (1322, 4, 1, "all_sensors"),  # two modes 0.07 % apart (issue 13)
    (690, 3, 2, "sqp"),  # two modes 0.006 % apart (hypothesis seed 3 of the 20-seed run)
])
def test_reported_ill_conditioned_draws_pass_with_their_conditioning(seed, n, m, test):
    """The draws that failed fixed 1e-8 bounds have a conditioning factor above 5 and lie
    inside the generator limits, so the property tests (which run them as explicit
    examples) check them with scaled bounds rather than skipping them."""
    sysm = random_system(seed, n, 1 if test == "sqp" else m, proportional=test == "proportional")
    assert _conditioning(sysm) > 5
    r = idn.era(sysm.markov(DT, N_SAMPLES), dt=DT, order=2 * n)
    assert r.singular_values[0] / r.singular_values[2 * n - 1] <= MAX_SPREAD
    assert np.linalg.cond(np.linalg.eig(r.A)[1]) <= MAX_EIGVEC_COND


def test_mpc_and_mac_invariances():
    rng = np.random.default_rng(0)
    psi = rng.standard_normal(6) + 1j * rng.standard_normal(6)
    assert idn.mpc(psi) == pytest.approx(idn.mpc(3.7 * np.exp(0.4j) * psi), rel=1e-12)
    real = rng.standard_normal(6)
    assert idn.mpc(real * np.exp(1.1j)) == pytest.approx(1.0, abs=1e-12)
    # A circular mode (components at 90 degrees with equal norms) has MPC 0.
    assert idn.mpc(np.array([1.0, 1j, -1.0, -1j])) == pytest.approx(0.0, abs=1e-12)
    assert idn.mac(real, -2.0 * real) == pytest.approx(1.0)
    a = rng.standard_normal((6, 3))
    m = idn.mac(a, a)
    assert m.shape == (3, 3) and np.allclose(np.diag(m), 1.0)


def test_emac_is_one_on_exact_data_and_low_for_noise_modes():
    sysm = random_system(3, 4, 1)
    markov = sysm.markov(DT, N_SAMPLES)
    r = idn.era(markov, dt=DT, order=8)
    modes = idn.complex_modes_discrete(r)
    assert np.allclose(idn.emac(r, modes), 1.0, atol=1e-6)
    rng = np.random.default_rng(1)
    noisy = markov + 0.02 * np.abs(markov).max() * rng.standard_normal(markov.shape)
    r2 = idn.era(noisy, dt=DT, order=30)
    modes2 = idn.complex_modes_discrete(r2)
    e = idn.emac(r2, modes2)
    true_w = np.sqrt(sysm.normal_modes()[0])
    physical = [np.min(np.abs(np.abs(lam) - true_w)) < 0.02 * np.abs(lam) for lam in modes2.lam]
    assert np.min(e[physical]) > 0.7
    assert np.median(e[~np.array(physical)]) < 0.5


def test_standard_technique_rounds_phase():
    psi = np.array([1.0, 0.5 * np.exp(0.2j), 0.3 * np.exp(2.9j)]) * np.exp(0.7j)
    assert np.allclose(idn.standard_real_mode(psi), [1.0, 0.5, -0.3])


def test_inverse_problem_rebuilds_m_d_k_and_eq6_holds():
    from identification.inverse import physical_from_complex_modes, physical_from_normal_modes

    sysm = random_system(11, 4, 1)
    r = idn.era(sysm.markov(DT, N_SAMPLES), dt=DT, order=8)
    cm = idn.correct(idn.cbsi(r, collocated={0: 0}))
    pm = physical_from_normal_modes(cm)
    for got, want in ((pm.M, sysm.M), (pm.D, sysm.D), (pm.K, sysm.K)):
        assert _rel(got, want) < 1e-8
    pc = physical_from_complex_modes(idn.complex_modes_discrete(r), {0: 0})
    assert pc.eq6_residual < 1e-9
    assert _rel(pc.K, sysm.K) < 1e-8 and _rel(pc.D, sysm.D) < 1e-8


@SETTINGS
@given(systems)
def test_state_and_eq28_forms_agree_where_eq29_holds(args):
    sysm, _, r = _identify(*args)
    cond = _conditioning(sysm, r)
    cb = idn.cbsi(r, collocated={0: 0})
    a, b = idn.correct(cb, form="state"), idn.correct(cb, form="eq28")
    assert _rel(a.omega2, b.omega2) < 1e-9 * cond
    assert _rel(a.Xi, b.Xi) < 1e-8 * cond
    assert _rel(np.abs(a.phi_y), np.abs(b.phi_y)) < 1e-8 * cond


@SETTINGS
@given(st.integers(0, 10_000), st.integers(3, 5))
def test_state_form_keeps_the_identified_eigenvalues_for_a_subset(seed, n):
    """Coupling a subset violates Eq. 29 on the other modes' account; the state form is a
    similarity transform all the same, so Eq. 24 keeps ERA's complex eigenvalues."""
    _, _, r = _identify(seed, n, 1)
    cb = idn.cbsi(r, collocated={0: 0})
    cm = idn.correct(cb, modes=[0, 1])
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(cm.omega2), -cm.Xi]])
    lam = np.linalg.eigvals(a)
    lam = np.sort_complex(lam[lam.imag > 0])
    assert np.allclose(np.sort_complex(cb.lam), lam, rtol=1e-6 + 10 * cm.residual_xi_symmetry)


def test_mode_groups_give_a_block_diagonal_vd_and_refuse_overlap():
    sysm = random_system(5, 5, 1)
    r = idn.era(sysm.markov(DT, N_SAMPLES), dt=DT, order=10)
    cb = idn.cbsi(r, collocated={0: 0})
    cm = idn.correct(cb, modes=[[0, 1], [3, 4]])
    assert np.all(cm.Vd[np.ix_([0, 1], [2, 3, 4])] == 0)
    assert np.all(cm.Vd[np.ix_([3, 4], [0, 1, 2])] == 0)
    assert np.all(cm.Vd[2] == 0) and np.all(cm.Vd[:, 2] == 0)
    # each group alone gives the same block as the grouped solve
    alone = idn.correct(cb, modes=[3, 4])
    assert np.allclose(alone.Vd[np.ix_([3, 4], [3, 4])], cm.Vd[np.ix_([3, 4], [3, 4])])
    with pytest.raises(idn.IdentificationError, match="overlap"):
        idn.correct(cb, modes=[[0, 1], [1, 2]])


def test_ci_profile_is_derandomized_and_keeps_no_database():
    """CI (the CI environment variable set) runs the same examples every time."""
    from hypothesis import settings as hs

    ci = hs.get_profile("ci")
    assert ci.derandomize is True and ci.database is None
    assert hs.get_profile("dev").database is None
