"""The linear model of a large structure (issue 14: the truss' false-alarm rate): every
identified mode in the start, the complex modes refitted by variable projection, the
second-order model matched to them with a closed-form Jacobian."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import harness
import scenes
from harness.diagnosis import diagnose
from harness.diagnosis.fit import Layout, fit
from harness.diagnosis.large import (
    LARGE_PARAMS,
    _jacobian,
    _pole_regressors,
    complex_modes_of,
    match_modes,
    merge_split_modes,
    vp_fit,
)
from harness.diagnosis.linear import every_mode_start
from harness.diagnosis.model import ModalModel
from harness.diagnosis.records import pulse_data
from harness.effects.base import FittedEffect


def _model(seed: int, n: int = 5, p: int = 3, m: int = 2, tied=None) -> tuple[ModalModel,
                                                                                  Layout]:
    """A random lightly damped model with a full (non-proportional) Xi."""
    rng = np.random.default_rng(seed)
    w2 = np.sort(rng.uniform(1.0, 30.0, n)) + np.arange(n)  # distinct
    Xi = np.diag(rng.uniform(0.05, 0.2, n))
    off = 0.02 * rng.normal(size=(n, n))
    Xi = Xi + np.triu(off, 1) + np.triu(off, 1).T
    mm = ModalModel(w2, Xi, rng.normal(size=(p, n)), rng.normal(size=(m, n)))
    lay = Layout(n, p, m, {0: 1} if tied is None else tied)
    return lay.unpack(lay.pack(mm)), lay


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 2**16), st.sampled_from([{0: 1}, {}, {0: 0, 1: 2}]))
def test_match_jacobian_is_the_derivative_of_the_residual(seed, tied):
    # the closed-form eigen-perturbation Jacobian against central differences
    mm, lay = _model(seed, tied=tied)
    rng = np.random.default_rng(seed + 1)
    wl, wR = rng.uniform(1, 2, lay.n), rng.uniform(1, 2, (lay.n, lay.p, lay.m))

    def residual(v):
        lam, R, _, _ = complex_modes_of(lay.unpack(v))
        e = np.concatenate([lam * wl, (R * wR).ravel()])
        return np.concatenate([e.real, e.imag])

    v = lay.pack(mm)
    J = _jacobian(lay, v, wl, wR)
    h = 1e-6 * np.maximum(np.abs(v), 1e-3)
    Jfd = np.column_stack([(residual(v + h[i] * e) - residual(v - h[i] * e)) / (2 * h[i])
                           for i, e in enumerate(np.eye(v.size))])
    assert np.max(np.abs(J - Jfd)) <= 1e-4 * np.max(np.abs(Jfd))


def test_match_recovers_a_models_complex_modes():
    # the complex modes of a full-Xi model, matched from its diagonal-Xi version, are
    # reproduced (poles and residues), as the truss' are from its CBSI start
    mm, lay = _model(3)
    lam, R, _, _ = complex_modes_of(mm)
    start = ModalModel(mm.omega2 * 1.01, np.diag(np.diag(mm.Xi)), mm.phi_y * 0.97,
                       mm.phi_u * 0.97)
    start = lay.unpack(lay.pack(start))
    got = match_modes(start, lam, R, lay.tied, np.ones((lay.p, lay.m)), 400, 0.05)
    lam2, R2, _, _ = complex_modes_of(got)
    assert np.max(np.abs(lam2 / lam - 1)) < 1e-8
    assert np.max(np.abs(R2 - R)) < 1e-8 * np.max(np.abs(R))


def test_variable_projection_recovers_poles_and_residues():
    # noise-free pulse tests of a complex modal model, poles started 1 % off
    mm, _ = _model(7)
    lam, R, _, _ = complex_modes_of(mm)
    N, dt = 600, 0.05
    u = np.zeros((2, N, 2))
    u[0, 0, 0], u[1, 0, 1] = 1.0, 3.0
    Z, _ = _pole_regressors(lam, u, dt)
    y = 2 * np.real(np.einsum("bnim,ipm->bnp", Z, R))
    w = 1 / np.sqrt(np.mean(y**2, axis=1, keepdims=True))
    lam0 = lam.real * 1.01 + 1j * lam.imag * 1.01
    lam2, R2, sse, _ = vp_fit(y, u, w, dt, lam0, max_iter=30)
    assert np.max(np.abs(lam2 / lam - 1)) < 1e-6
    assert np.max(np.abs(R2 - R)) < 1e-5 * np.max(np.abs(R))
    assert sse < 1e-6  # weighted, over 3600 samples: NRMSE < 2e-5


def test_small_records_keep_their_start():
    # the 3-DOF's route finds no more modes than outputs: the every-mode start stays out
    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01, seed=1,
                                      amplitudes=(1.0, 3.0))
    assert every_mode_start(exp) is None


@pytest.fixture(scope="module")
def truss():
    return harness.simulate_experiment(scenes.load("planar_truss_36dof"), noise=0.01,
                                       seed=100, amplitudes=(1.0, 3.0))


@pytest.mark.slow
def test_clean_truss_record_is_consistent_with_noise(truss):
    # all 36 modes, the linear model at the noise, no effect, within the 2 min a record
    t0 = time.process_time()
    dg = diagnose(truss)
    cpu = time.process_time() - t0
    assert dg.model_before.n == 36
    assert dg.consistent_with_noise and not dg.effects
    assert dg.nrmse_after <= 1.01 * dg.noise_floor
    assert dg.truth_error_after["frequency_rel_max"] < 0.01
    assert cpu < 120


@pytest.mark.slow
def test_large_model_holds_its_linear_part_with_an_effect(truss):
    # with an effect the linear parameters of a large model are not fitted: only the bias
    d = pulse_data(truss)
    mm = every_mode_start(truss)
    assert Layout(mm.n, 18, 2, d.tied).size() > LARGE_PARAMS
    f = fit(d, mm, (FittedEffect("sensor_bias", 0, {"offset": 1e-3, "drift": 1e-5}),))
    np.testing.assert_array_equal(f.model.omega2, mm.omega2)
    np.testing.assert_array_equal(f.model.Xi, mm.Xi)


def test_merge_split_modes_drops_a_weak_copy_only():
    # a weak copy of mode 2 at 0.3 % in frequency with its shape is merged into it; a mode as
    # close but of another shape (the truss' 24.27 / 24.39 Hz pair) is kept
    mm, _ = _model(11, n=4, p=6, m=2, tied={})
    w2 = mm.omega2.copy()
    w2[1] = w2[0] * 1.0025**2  # 0.25 % above mode 1, another shape: kept
    copy_w2 = w2[2] * 1.003**2
    rng = np.random.default_rng(5)
    shape = mm.phi_y[:, 2] + 1e-3 * rng.normal(size=6)
    split = ModalModel(np.append(w2, copy_w2), _with_mode(mm.Xi, 0.2),
                       np.column_stack([mm.phi_y, 0.15 * shape]),
                       np.column_stack([mm.phi_u, 0.15 * mm.phi_u[:, 2]]))
    got, merged = merge_split_modes(split)
    assert got.n == 4 and len(merged) == 1
    np.testing.assert_allclose(merged[0][0], np.sqrt(w2[2]) / (2 * np.pi))
    np.testing.assert_array_equal(got.omega2, w2)
    np.testing.assert_array_equal(got.Xi, split.Xi[:4, :4])
    assert merge_split_modes(got)[1] == ()


def _with_mode(Xi: np.ndarray, extra: float) -> np.ndarray:
    """``Xi`` with one more uncoupled mode of damping ``extra``."""
    n = len(Xi)
    out = np.zeros((n + 1, n + 1))
    out[:n, :n], out[n, n] = Xi, extra
    return out


def test_first_order_force_response_is_the_simulated_one():
    # the convolution with the sampled pulse responses (large models' scoring) reproduces
    # the simulation of the linear model to rounding
    from dataclasses import replace

    from harness.diagnosis.fit import evaluate
    from harness.diagnosis.linear import initial_model
    from harness.diagnosis.search import Context

    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01, seed=1,
                                      amplitudes=(1.0, 3.0))
    d = pulse_data(exp)
    ctx = Context.of(d, evaluate(d, initial_model(exp, None), ()))
    assert not ctx.first_order
    fast = replace(ctx, first_order=True)
    g = np.sign(ctx.vel[..., 1]) * ctx.pos[..., 0] ** 2
    for j in range(3):
        a, b = fast.force_response(j, g), ctx.force_response(j, g)
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))


@pytest.mark.slow
def test_cubic_spring_on_the_truss_is_found():
    # a cubic spring at node7_y (k3 = 3e16, 1 %, seed 1): the split poles it makes are
    # merged in the start, the held fit (k3 1.4e16) is inconclusive, the joint fit with the
    # linear part refitted by the modal route finds it
    exp = harness.simulate_experiment(scenes.load("planar_truss_36dof"), noise=0.01, seed=1,
                                      amplitudes=(1.0, 3.0),
                                      effects=("cubic_stiffness:node7_y:k3=3e16",))
    dg = diagnose(exp)
    assert dg.model_before.n == 36
    assert [(e.effect.kind, e.effect.location) for e in dg.effects] == [
        ("cubic_stiffness", "node7_y")]
    assert abs(dg.effects[0].effect.parameters["k3"] / 3e16 - 1) < 0.1
    assert dg.nrmse_after < 1.05 * dg.noise_floor
