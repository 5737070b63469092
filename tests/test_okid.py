"""OKID recovers the exact Markov parameters of simulated non-proportionally damped structures.

Reference values come from the exact ZOH discretization (matrix exponential of the augmented
matrix) of a random MDOF model: ``markov[0] = D``, ``markov[k] = Cd Ad^(k-1) Bd``. The helpers
here are also used by ``test_frf.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from identification.errors import IdentificationError
from identification.okid import okid
from identification.realization import DiscreteRealization, markov_parameters


@dataclass(frozen=True)
class Structure:
    """Second-order model M q'' + Dm q' + K q = F u with sensors S (displacement or accel)."""

    M: np.ndarray
    K: np.ndarray
    Dm: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def mdof_structure(
    n_dof: int,
    n_inputs: int,
    output_dofs: np.ndarray,
    seed: int,
    quantity: str = "displacement",
    mass_damping: float = 1.0,
) -> Structure:
    """Random SPD M and K (natural frequencies 1-15 Hz), PSD non-proportional damping.

    Damping: ``mass_damping * M + 1e-3 K`` plus dashpots between random DOF pairs (the
    dashpots make it non-proportional; the mass term bounds the slowest decay rate from below by
    ``mass_damping / 2`` 1/s, which keeps pulse responses within a few thousand samples).
    """
    rng = np.random.default_rng(seed)
    lo = 0.1 * rng.standard_normal((n_dof, n_dof))
    m = np.diag(rng.uniform(0.5, 2.0, n_dof)) + lo @ lo.T
    q, _ = np.linalg.qr(rng.standard_normal((n_dof, n_dof)))
    w = np.sort(rng.uniform(2 * np.pi * 1.0, 2 * np.pi * 15.0, n_dof))
    chol = np.linalg.cholesky(m)
    k = chol @ q @ np.diag(w**2) @ q.T @ chol.T
    dm = mass_damping * m + 1e-3 * k
    for _ in range(min(4, n_dof - 1)):
        i, j = rng.choice(n_dof, 2, replace=False)
        e = np.zeros(n_dof)
        e[i], e[j] = 1.0, -1.0
        dm = dm + rng.uniform(2.0, 6.0) * np.outer(e, e)
    f = np.zeros((n_dof, n_inputs))
    f[rng.choice(n_dof, n_inputs, replace=False), np.arange(n_inputs)] = 1.0
    s = np.zeros((len(output_dofs), n_dof))
    s[np.arange(len(output_dofs)), output_dofs] = 1.0
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n_dof, n_dof)), np.eye(n_dof)], [-minv @ k, -minv @ dm]])
    b = np.vstack([np.zeros((n_dof, n_inputs)), minv @ f])
    if quantity == "displacement":
        c, d = np.hstack([s, np.zeros_like(s)]), np.zeros((len(output_dofs), n_inputs))
    elif quantity == "acceleration":
        c, d = s @ a[n_dof:], s @ minv @ f  # feed-through: accelerations respond at once
    else:
        raise ValueError(quantity)
    return Structure(m, k, dm, a, b, c, d)


def zoh(st_: Structure, dt: float) -> DiscreteRealization:
    """Exact zero-order-hold discretization: expm([[A, B], [0, 0]] dt)."""
    n, m = st_.B.shape
    e = scipy.linalg.expm(np.block([[st_.A, st_.B], [np.zeros((m, n + m))]]) * dt)
    return DiscreteRealization(A=e[:n, :n], B=e[:n, n:], C=st_.C, D=st_.D, dt=dt)


def simulate(r: DiscreteRealization, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
    """y[k] = C x[k] + D u[k], x[k+1] = A x[k] + B u[k] from x[0] = x0 (default rest)."""
    x = np.zeros(r.order) if x0 is None else np.array(x0, dtype=float)
    states = np.empty((u.shape[0], r.order))
    bu = u @ r.B.T
    for k in range(u.shape[0]):
        states[k] = x
        x = r.A @ x + bu[k]
    return states @ r.C.T + u @ r.D.T


def rel_err(estimate: np.ndarray, exact: np.ndarray) -> float:
    return float(np.linalg.norm(estimate - exact) / np.linalg.norm(exact))


TRUSS_DT = 0.01  # s; highest natural frequency 15 Hz, Nyquist 50 Hz
TRUSS_OUTPUTS = np.arange(0, 36, 2)  # 18 sensors on a 36-DOF structure


def truss(quantity: str = "displacement") -> DiscreteRealization:
    """Truss-sized test article: 36 DOF (72 states), 2 inputs, 18 outputs."""
    return zoh(mdof_structure(36, 2, TRUSS_OUTPUTS, seed=1, quantity=quantity), TRUSS_DT)


def test_fixture_is_non_proportionally_damped():
    # The modal damping matrix Phi^T Dm Phi (mass-normalized undamped modes) is not diagonal:
    # some coupling index |d_ij| / sqrt(d_ii d_jj) exceeds 0.2.
    s = mdof_structure(36, 2, TRUSS_OUTPUTS, seed=1)
    w2, phi = scipy.linalg.eigh(s.K, s.M)
    modal = phi.T @ s.Dm @ phi
    diag = np.sqrt(np.diag(modal))
    coupling = modal / np.outer(diag, diag) - np.eye(36)
    assert np.abs(coupling).max() > 0.2
    assert np.all(w2 > 0)
    assert np.max(np.abs(np.linalg.eigvals(truss().A))) < 1.0


@pytest.fixture(scope="module", params=["displacement", "acceleration"])
def truss_test(request):
    """The truss driven by 4000 samples of white noise on both inputs, from rest."""
    r = truss(request.param)
    u = np.random.default_rng(10).standard_normal((4000, 2))
    return r, u, simulate(r, u)


def test_truss_random_excitation_exact_markov_auto_order(truss_test):
    r, u, y = truss_test
    res = okid(u, y, 300)
    exact = markov_parameters(r, 300)
    assert res.markov.shape == (300, 18, 2)
    assert rel_err(res.markov, exact) < 1e-6
    # Exact data: the order is the observability index, 72 states / 18 outputs = 4.
    assert res.selection is not None and res.selection.rule == "exact-fit"
    assert res.observer_order == 4
    assert res.relative_residual < 1e-10


def test_truss_observer_order_40_rank_deficient_regressor_still_exact(truss_test):
    # 40 lags of 18 outputs span only the 72-dimensional state: the regressor has rank
    # m (p+1) + n = 154 of 802 columns; the minimum-norm solution gives the same Markov params.
    r, u, y = truss_test
    res = okid(u, y, 300, observer_order=40)
    assert rel_err(res.markov, markov_parameters(r, 300)) < 1e-6
    assert res.n_parameters == 2 + 40 * 20
    assert res.regressor_rank == 2 * 41 + 72
    assert res.selection is None


def test_three_dof_siso_auto_order_is_state_dimension():
    s = mdof_structure(3, 1, np.array([0]), seed=3)
    r = zoh(s, 0.02)
    rng = np.random.default_rng(12)
    u = rng.standard_normal(1500)  # 1-D arrays mean one channel
    y = simulate(r, u[:, None])[:, 0]
    res = okid(u, y, 400)
    assert res.observer_order == 6  # one output: the deadbeat observer needs n = 6 lags
    assert rel_err(res.markov, markov_parameters(r, 400)) < 1e-6


def test_identified_observer_is_deadbeat_and_consistent():
    # With one output and observer order = n the observability matrix O_n is square, so G is
    # unique: G = O_n^-1 [Y^o_1; ...; Y^o_n]. Then Abar = A + G C must be nilpotent (deadbeat,
    # Abar^n = 0) and the observer Markov parameters must equal C Abar^(j-1) [B + G D, -G].
    s = mdof_structure(3, 1, np.array([1]), seed=4, quantity="acceleration")
    r = zoh(s, 0.02)
    rng = np.random.default_rng(13)
    u = rng.standard_normal((1500, 1))
    res = okid(u, simulate(r, u), 20, observer_order=6)
    obs = np.vstack([r.C @ np.linalg.matrix_power(r.A, k) for k in range(6)])
    g = np.linalg.solve(obs, res.observer_gain_markov[1:7, :, 0].reshape(6, 1))
    abar = r.A + g @ r.C
    scale = np.linalg.norm(r.A) ** 6
    assert np.linalg.norm(np.linalg.matrix_power(abar, 6)) < 1e-6 * scale
    for j in range(1, 7):
        cj = r.C @ np.linalg.matrix_power(abar, j - 1)
        expected = np.hstack([cj @ (r.B + g @ r.D), -cj @ g])
        tol = 1e-8 * np.abs(expected).max()
        assert np.allclose(res.observer_markov[j], expected, rtol=0, atol=tol)
    # Y^o_k = C A^(k-1) G beyond the observer order too (the recursion continues).
    for k in range(7, 20):
        yo = r.C @ np.linalg.matrix_power(r.A, k - 1) @ g
        assert np.allclose(res.observer_gain_markov[k], yo, atol=1e-8 * np.abs(yo).max())
    assert np.all(res.observer_gain_markov[0] == 0)
    np.testing.assert_allclose(res.observer_markov[0, :, :1], r.D, rtol=1e-9)


def test_multiple_records_stacked_each_too_short_alone():
    # Two tests from different initial states: neither alone has enough equations for order 8
    # (1 input, 2 outputs: 25 unknowns per output), together they identify the system exactly.
    s = mdof_structure(3, 1, np.array([0, 2]), seed=5)
    r = zoh(s, 0.02)
    rng = np.random.default_rng(14)
    u1, u2 = rng.standard_normal((30, 1)), rng.standard_normal((33, 1))
    y1 = simulate(r, u1, x0=rng.standard_normal(6))
    y2 = simulate(r, u2, x0=rng.standard_normal(6))
    with pytest.raises(IdentificationError, match="too few samples"):
        okid(u1, y1, 50, observer_order=8)
    exact = markov_parameters(r, 50)
    assert rel_err(okid((u1, y1), n_markov=50).markov, exact) < 1e-6  # one pair, auto order
    for res in (
        okid([u1, u2], [y1, y2], 50, observer_order=8),
        okid([(u1, y1), (u2, y2)], n_markov=50, observer_order=8),
    ):
        assert res.n_equations == (30 - 8) + (33 - 8)
        assert rel_err(res.markov, exact) < 1e-6


def test_short_record_among_long_ones_is_skipped_for_high_orders():
    # A record shorter than the observer order contributes no equations (and no error). With
    # the order chosen from the data, the equations start after the largest candidate (12).
    r = zoh(mdof_structure(3, 1, np.array([0]), seed=5), 0.02)
    rng = np.random.default_rng(30)
    u1, u2 = rng.standard_normal((600, 1)), rng.standard_normal((5, 1))
    res = okid([u1, u2], [simulate(r, u1), simulate(r, u2)], 60, max_observer_order=12)
    assert res.observer_order == 6 and res.n_equations == 600 - 12
    assert rel_err(res.markov, markov_parameters(r, 60)) < 1e-6


def test_multiple_records_mimo_auto_order():
    r = truss("acceleration")
    rng = np.random.default_rng(15)
    recs = []
    for n in (1500, 1200, 1800):
        u = rng.standard_normal((n, 2))
        recs.append((u, simulate(r, u, x0=rng.standard_normal(r.order))))
    res = okid(recs, n_markov=200)
    assert rel_err(res.markov, markov_parameters(r, 200)) < 1e-6


def test_noisy_output_aic_order_accuracy_tracks_noise():
    # 1 % output noise: the observer order is chosen by AIC (no exact fit) and the Markov
    # parameters are accurate to about the noise level divided by sqrt(samples per parameter).
    r = zoh(mdof_structure(6, 2, np.arange(6), seed=6), TRUSS_DT)
    rng = np.random.default_rng(16)
    u = rng.standard_normal((6000, 2))
    y = simulate(r, u)
    y_noisy = y + 0.01 * y.std(axis=0) * rng.standard_normal(y.shape)
    res = okid(u, y_noisy, 200)
    assert res.selection is not None and res.selection.rule == "aic"
    assert res.observer_order > 2  # more than the deadbeat order 12 states / 6 outputs
    assert 0.005 < res.relative_residual < 0.02
    assert rel_err(res.markov, markov_parameters(r, 200)) < 1e-2
    bic = okid(u, y_noisy, 200, criterion="bic")
    assert bic.observer_order <= res.observer_order


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_dof=st.integers(1, 4),
    n_inputs=st.integers(1, 2),
    n_outputs=st.integers(1, 3),
    acceleration=st.booleans(),
)
def test_property_exact_data_of_random_small_systems(
    seed, n_dof, n_inputs, n_outputs, acceleration
):
    # Invariant: on exact noise-free data from any initial state, OKID with the order chosen
    # from the data reproduces the exact Markov parameters.
    n_inputs = min(n_inputs, n_dof)
    n_outputs = min(n_outputs, n_dof)
    rng = np.random.default_rng(seed)
    outputs = rng.choice(n_dof, n_outputs, replace=False)
    quantity = "acceleration" if acceleration else "displacement"
    r = zoh(mdof_structure(n_dof, n_inputs, outputs, seed, quantity), 0.02)
    u = rng.standard_normal((300, n_inputs))
    y = simulate(r, u, x0=rng.standard_normal(r.order))
    res = okid(u, y, 100)
    assert rel_err(res.markov, markov_parameters(r, 100)) < 1e-6


# ---- bad input: IdentificationError naming the problem and the fix ----------------------------


@pytest.fixture(scope="module")
def siso_data():
    r = zoh(mdof_structure(2, 1, np.array([0]), seed=7), 0.02)
    u = np.random.default_rng(17).standard_normal((400, 1))
    return u, simulate(r, u)


def test_error_sample_count_mismatch(siso_data):
    u, y = siso_data
    with pytest.raises(IdentificationError, match="400 samples but y has 399.*same instants"):
        okid(u, y[:-1], 10)


def test_error_transposed_input_hint(siso_data):
    u, y = siso_data
    with pytest.raises(IdentificationError, match="transpose"):
        okid(u.T, y, 10)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_error_non_finite(siso_data, bad):
    u, y = siso_data
    y = y.copy()
    y[37, 0] = bad
    with pytest.raises(IdentificationError, match="non-finite.*sample 37.*remove or repair"):
        okid(u, y, 10)


def test_error_too_few_samples_for_order(siso_data):
    u, y = siso_data
    with pytest.raises(IdentificationError, match="too few samples.*largest feasible order is"):
        okid(u[:50], y[:50], 10, observer_order=30)
    with pytest.raises(IdentificationError, match="too few samples to choose"):
        okid(u[:3], y[:3], 10)
    # Scoring candidate orders needs twice the unknowns: no candidate may fit trivially.
    with pytest.raises(IdentificationError, match="max_observer_order=100.*largest feasible"):
        okid(u, y, 10, max_observer_order=100)


def test_error_zero_input(siso_data):
    u, y = siso_data
    with pytest.raises(IdentificationError, match="identically zero.*excite them"):
        okid(np.zeros_like(u), y, 10)


def test_error_not_persistently_exciting():
    # One sinusoid excites order 2 only; two equal input channels are dependent at every order.
    r = zoh(mdof_structure(3, 2, np.array([0, 1]), seed=8), 0.02)
    t = np.arange(800)
    u_sine = np.column_stack([np.sin(0.3 * t), np.random.default_rng(18).standard_normal(800)])
    with pytest.raises(IdentificationError, match="not persistently exciting.*broadband"):
        okid(u_sine, simulate(r, u_sine), 20, observer_order=6)
    w = np.random.default_rng(19).standard_normal(800)
    u_same = np.column_stack([w, 2 * w])
    with pytest.raises(IdentificationError, match="not persistently exciting.*proportional"):
        okid(u_same, simulate(r, u_same), 20)


def test_error_bad_shapes_and_arguments(siso_data):
    u, y = siso_data
    with pytest.raises(IdentificationError, match="expected \\(N,\\) or \\(N, channels\\)"):
        okid(u[:, :, None], y, 10)
    with pytest.raises(IdentificationError, match="complex"):
        okid(u + 1j, y, 10)
    with pytest.raises(IdentificationError, match="n_markov"):
        okid(u, y, 0)
    with pytest.raises(IdentificationError, match="n_markov"):
        okid(u, y)
    with pytest.raises(IdentificationError, match="observer_order"):
        okid(u, y, 10, observer_order=0)
    with pytest.raises(IdentificationError, match="every record must measure the same"):
        okid([u, u], [y, np.hstack([y, y])], 10)
    with pytest.raises(IdentificationError, match="lists of the same number"):
        okid([u, u], [y], 10)
    with pytest.raises(IdentificationError, match="pairs"):
        okid(u, None, 10)
    with pytest.raises(IdentificationError, match="criterion"):
        okid(u, y, 10, criterion="mdl")
