"""Scenes: the matrices, the MJCF physics (truth two ways, 1e-8 relative) and the truss targets."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import scenes
from scenes.mjcf import split_psd


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def assert_truth_two_ways(s: scenes.Scene, tol: float = 1e-8) -> None:
    """Matrices read back from the compiled model (fields and central differences of
    qfrc_passive) and the eigen-solutions computed from them match the scene's to tol."""
    model = s.model()
    for method in ("fields", "differences"):
        M, D, K = scenes.model_matrices(model, method)
        assert rel(M, s.M) < tol, method
        assert rel(K, s.K) < tol, method
        assert rel(D, s.D) < tol, method
    a, b = s.truth(), s.truth("mujoco")
    assert rel(b.omega2, a.omega2) < tol
    assert rel(b.Xi, a.Xi) < tol
    assert rel(b.eigenvalues, a.eigenvalues) < tol
    assert np.max(np.abs(b.mpc - a.mpc)) < tol


def test_spring_mass_3dof_is_the_papers_system():
    s = scenes.load("spring_mass_3dof")
    np.testing.assert_array_equal(s.M, np.eye(3))
    np.testing.assert_array_equal(
        s.D, [[2.0, -0.1, -0.1], [-0.1, 0.2, -0.1], [-0.1, -0.1, 1.1]])
    np.testing.assert_array_equal(s.K, [[4, -2, 0], [-2, 4, -2], [0, -2, 22]])
    assert s.inputs == (1,) and s.sensors == (0, 1, 2) and s.collocated == {0: 1}
    assert s.input_names == ("f2",) and s.output_names == ("q1", "q2", "q3")
    assert s.collocated_names == {"f2": "q2"}
    t = s.truth()
    # Eq. 35 of the paper, printed to 5 digits
    np.testing.assert_allclose(t.omega2, [1.8980, 5.8798, 22.222], rtol=5e-5)


@pytest.mark.parametrize("name", scenes.names())
def test_truth_is_consistent(name):
    s = scenes.load(name)
    t = s.truth()
    n = s.n
    np.testing.assert_allclose(t.phi.T @ s.M @ t.phi, np.eye(n), atol=1e-10)
    np.testing.assert_allclose(t.phi.T @ s.K @ t.phi, np.diag(t.omega2),
                               atol=1e-9 * t.omega2.max())
    np.testing.assert_allclose(t.Xi, t.phi.T @ s.D @ t.phi, atol=1e-12 * np.abs(t.Xi).max())
    assert t.eigenvalues.shape == (n,) and np.all(t.eigenvalues.imag > 0)
    assert np.all(np.diff(np.abs(t.eigenvalues)) >= 0)
    assert np.all(t.eigenvalues.real < 0)
    for i in range(n):
        lam, v = t.eigenvalues[i], t.psi[:, i]
        r = (lam**2 * s.M + lam * s.D + s.K) @ v
        assert np.linalg.norm(r) < 1e-9 * np.abs(lam) ** 2 * np.linalg.norm(s.M)
    assert t.mpc.shape == (n,) and np.all((t.mpc >= 0) & (t.mpc <= 1 + 1e-12))


@pytest.mark.parametrize("name", scenes.names())
def test_truth_two_ways_agree(name):
    assert_truth_two_ways(scenes.load(name))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 8), seed=st.integers(0, 2**31 - 1), full_mass=st.booleans(),
       zeta=st.floats(0.005, 0.2))
def test_random_scenes_truth_two_ways(n, seed, full_mass, zeta):
    s = scenes.load("random", n=n, seed=seed, full_mass=full_mass, damping_ratio=zeta)
    assert_truth_two_ways(s)
    # same seed, same scene: no hidden global state
    again = scenes.load("random", n=n, seed=seed, full_mass=full_mass, damping_ratio=zeta)
    np.testing.assert_array_equal(again.D, s.D)


def test_random_damping_is_non_proportional():
    s = scenes.load("random", n=6, seed=1)
    Xi = s.truth().Xi
    off = Xi - np.diag(np.diag(Xi))
    assert np.abs(off).max() > 0.05 * np.abs(np.diag(Xi)).max()


def test_truss_meets_the_issue_targets():
    s = scenes.load("planar_truss_36dof")
    t = s.truth()
    assert s.n == 36 and len(s.sensors) == 18 and len(s.layout.free) == 18
    assert (t.mpc < 0.9).sum() >= 4 and t.mpc.min() < 0.7
    assert len(s.collocated) >= 1
    # the physics is in the MJCF: spatial tendons per member, masses on bodies
    model = s.model()
    assert model.ntendon == len(s.layout.members) and model.nv == 36
    # every mode excited by some input and seen by the sensors
    phi = t.phi / np.abs(t.phi).max(axis=0)
    assert np.abs(phi[list(s.inputs)]).max(axis=0).min() > 0.01
    assert np.linalg.norm(phi[list(s.sensors)], axis=0).min() > 0.2
    # modal-test design: a few Hz to ~100 Hz, 0.5-5 % damping, top mode below Nyquist/2
    f, z = t.frequencies_hz, t.damping_ratios
    assert 2 < f[0] < 10 and f[-1] < 0.25 / s.dt
    assert 0.005 <= z.min() and z.max() <= 0.05
    assert np.min(np.diff(f) / f[1:]) > 0.003  # no two modes within 0.3 %
    # RK4 sub-steps keep omega_max * h small
    assert np.sqrt(t.omega2[-1]) * s.dt / s.substeps <= 0.065


def test_truss_scales_with_more_bays():
    s = scenes.load("planar_truss_36dof", n_bays=13)
    assert s.n == 48 and len(s.sensors) == 24 and s.name == "planar_truss_48dof"
    assert_truth_two_ways(s)


def test_chain_scales_and_is_non_proportional():
    s = scenes.load("chain", n=25, ends="both", dampers=(0, 12), damping=30.0)
    assert s.n == 25
    Xi = s.truth().Xi
    assert np.abs(Xi - np.diag(np.diag(Xi))).max() > 1e-3 * np.abs(Xi).max()
    assert_truth_two_ways(s)


def test_mpc_reference_values():
    v = np.array([1.0, -2.0, 0.5])
    assert scenes.mpc(v) == pytest.approx(1.0)
    assert scenes.mpc(v * np.exp(0.7j)) == pytest.approx(1.0)
    # a "circular" shape: components spread evenly in phase
    assert scenes.mpc(np.exp(2j * np.pi * np.arange(4) / 4)) == pytest.approx(0.0, abs=1e-15)
    # Sxx = 1.25, Syy = 1, Sxy = 0.5: ((Sxx - Syy)^2 + 4 Sxy^2) / (Sxx + Syy)^2
    assert scenes.mpc(np.array([1.0, 0.5 + 1j])) == pytest.approx(1.0625 / 5.0625, rel=1e-14)
    w = np.array([1.0, 1j])  # Sxx = Syy = 1, Sxy = 0
    assert scenes.mpc(w) == pytest.approx(0.0)


def test_state_space_and_markov_match_scipy_zoh():
    s = scenes.load("spring_mass_3dof")
    ss = s.state_space(0.1)
    Ad, Bd, C, D, _ = scipy.signal.cont2discrete((ss.Ac, ss.Bc, ss.C, ss.Dc), 0.1, "zoh")
    np.testing.assert_allclose(ss.Ad, Ad, atol=1e-13)
    np.testing.assert_allclose(ss.Bd, Bd, atol=1e-13)
    mk = s.markov(0.1, 50)
    assert mk.shape == (50, 3, 1)
    np.testing.assert_array_equal(mk[0], np.zeros((3, 1)))
    np.testing.assert_allclose(mk[1], C @ Bd, atol=1e-15)
    np.testing.assert_allclose(mk[5], C @ np.linalg.matrix_power(Ad, 4) @ Bd, atol=1e-14)
    acc = s.state_space(0.1, "acceleration")
    np.testing.assert_allclose(acc.Dc, s.H @ np.linalg.inv(s.M) @ s.B)


def test_split_psd_reproduces_matrices():
    rng = np.random.default_rng(3)
    R = rng.standard_normal((5, 2))
    for A in (R @ R.T, scenes.load("spring_mass_3dof").K):
        g, terms = split_psd(A)
        back = np.diag(g) + sum(v * np.outer(c, c) for c, v in terms)
        np.testing.assert_allclose(back, A, atol=1e-12 * np.abs(A).max())
        assert np.all(g >= 0) and all(v >= 0 for _, v in terms)


def test_bad_requests_give_clear_errors():
    with pytest.raises(ValueError, match="unknown scene 'nope'; choose one of"):
        scenes.load("nope")
    with pytest.raises(ValueError, match="unexpected keyword"):
        scenes.load("chain", bogus=1)
    with pytest.raises(ValueError, match="damper index 9"):
        scenes.load("chain", n=3, dampers=(9,))
    with pytest.raises(ValueError, match="overdamped"):
        scenes.compute_truth(np.eye(1), 10 * np.eye(1), np.eye(1))
    with pytest.raises(ValueError, match="output_quantity"):
        scenes.load("spring_mass_3dof").state_space(output_quantity="strain")
