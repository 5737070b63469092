"""The compiled nonlinear simulation: equal to the Python loop (1e-10) for every structural
kind, hold and output quantity; relative effects reduce to grounded ones against a fixed
channel; zero effects are the linear model; free vibration keeps or loses energy as the
effect's physics says; the sensitivities are the derivatives of the simulated output."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness import diagnosis as dg
from harness.diagnosis import FittedEffect, ModalModel
from harness.diagnosis import nonlinear_kernels as nk
from harness.diagnosis import simulate as sim
from harness.diagnosis.records import Data
from harness.effects import registry


def simulate_model(*args, **kw):
    """The reference: the diagnosis model's Python loop."""
    return sim.simulate_model(*args, engine="python", **kw)


pytestmark = pytest.mark.skipif(not nk.numba_available(), reason="numba not installed")

DT = 0.005
QUANTITIES = ("displacement", "velocity", "acceleration")
#: kinds of the Python loop with a parameter giving a clear nonlinearity for _model()
PY_KINDS = {"cubic_stiffness": {"k3": 3e6}, "quadratic_damping": {"c2": 30.0},
            "coulomb_friction": {"force": 2.0}}


def _model(seed: int = 0, p: int = 3, residual: bool = False) -> ModalModel:
    rng = np.random.default_rng(seed)
    n = 3
    Xi = np.diag([0.5, 0.9, 1.4]) + 0.05
    return ModalModel(np.array([20.0, 45.0, 70.0]) ** 2, Xi, 0.5 * rng.normal(size=(p, n)),
                      0.5 * rng.normal(size=(1, n)),
                      0.01 * rng.normal(size=(p, 1, 2)) if residual else None)


def _input(seed: int = 1, n: int = 200, batch: int = 2) -> np.ndarray:
    return 50.0 * np.random.default_rng(seed).normal(size=(batch, n, 1))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("quantity", QUANTITIES)
@pytest.mark.parametrize("hold", dg.HOLDS)
@pytest.mark.parametrize("kind", PY_KINDS)
def test_kernel_equals_the_python_loop(kind, hold, quantity):
    mm, u = _model(), _input()
    effects = (FittedEffect(kind, 1, PY_KINDS[kind]),)
    ref, st_ref = simulate_model(mm, effects, u, DT, quantity, return_state=True, hold=hold)
    y, states = nk.simulate_model_compiled(mm, effects, u, DT, quantity, return_state=True,
                                           hold=hold)
    assert _rel(y, ref) < 1e-10
    assert _rel(states, st_ref) < 1e-10
    # the case is nonlinear: the effect changes the output well beyond the tolerance
    assert _rel(simulate_model(mm, (), u, DT, quantity, hold=hold), ref) > 1e-3


def test_several_effects_with_output_effects_and_residual_terms_equal_the_python_loop():
    mm, u = _model(residual=True), _input()
    effects = (FittedEffect("cubic_stiffness", 0, {"k3": 2e6}),
               FittedEffect("sensor_bias", 2, {"offset": 0.01, "drift": 0.02}),
               FittedEffect("coulomb_friction", 2, {"force": 1.0}),
               FittedEffect("sensor_delay", 1, {"seconds": 0.3 * DT}),
               FittedEffect("quadratic_damping", 1, {"c2": 20.0}),
               FittedEffect("unmodeled_mode", None, {"frequency_hz": 12.0, "damping_ratio": 0.02,
                                                     "gain_0": 0.1, "gain_1": 0.0,
                                                     "gain_2": -0.2}),
               FittedEffect("sample_offset", None, {"seconds": 0.5 * DT}))
    for quantity in ("displacement", "acceleration"):
        for substeps in (None, 3):
            ref = simulate_model(mm, effects, u, DT, quantity, substeps, hold="foh")
            y = nk.simulate_model_compiled(mm, effects, u, DT, quantity, substeps, hold="foh")
            assert _rel(y, ref) < 1e-10


def test_without_structural_effects_it_is_the_python_function():
    mm, u = _model(residual=True), _input()
    for effects in ((), (FittedEffect("sensor_bias", 0, {"offset": 0.1, "drift": 0.0}),),
                    (FittedEffect("implicit_integrator", None, {"substeps": 2.0}),)):
        np.testing.assert_array_equal(nk.simulate_model_compiled(mm, effects, u, DT),
                                      simulate_model(mm, effects, u, DT))


@pytest.mark.parametrize("relative, grounded, prm", [
    ("relative_cubic_stiffness", "cubic_stiffness", {"k3": 3e6}),
    ("relative_quadratic_damping", "quadratic_damping", {"c2": 30.0}),
    ("relative_quadratic_stiffness", "quadratic_stiffness", {"k2": 3e4}),
])
def test_relative_effect_against_a_channel_fixed_at_zero_is_the_grounded_one(relative,
                                                                            grounded, prm):
    """Output 2 does not move (its mode-shape row is zero): a spring or damper between
    output 0 and it is one from output 0 to ground, and the reaction at 2 changes nothing."""
    mm = _model()
    mm = replace(mm, phi_y=np.vstack([mm.phi_y[:2], np.zeros((1, mm.n))]))
    u = _input()
    for quantity in ("displacement", "acceleration"):
        rel = nk.simulate_model_compiled(
            mm, (nk.RelativeEffect(relative, 0, prm, other=2),), u, DT, quantity)
        gnd = nk.simulate_model_compiled(mm, (FittedEffect(grounded, 0, prm),), u, DT,
                                         quantity)
        assert _rel(rel, gnd) < 1e-12
        if grounded in registry.KINDS:  # and the grounded one is the Python loop's
            assert _rel(gnd, simulate_model(mm, (FittedEffect(grounded, 0, prm),), u, DT,
                                            quantity)) < 1e-10


def test_relative_effect_acts_on_the_difference_of_two_channels():
    """Channels 0 and 1 with the same mode-shape row never stretch a spring between them;
    against channel 2 the same spring changes the response."""
    mm = _model()
    mm = replace(mm, phi_y=np.vstack([mm.phi_y[0], mm.phi_y[0], mm.phi_y[2]]))
    u = _input()
    lin = simulate_model(mm, (), u, DT)
    same = nk.simulate_model_compiled(
        mm, (nk.RelativeEffect("relative_cubic_stiffness", 0, {"k3": 3e6}, other=1),), u, DT)
    assert _rel(same, lin) < 1e-10
    across = nk.simulate_model_compiled(
        mm, (nk.RelativeEffect("relative_cubic_stiffness", 0, {"k3": 3e6}, other=2),), u, DT)
    assert _rel(across, lin) > 1e-3


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(sorted(nk.KERNEL_KINDS)),
       hold=st.sampled_from(dg.HOLDS), quantity=st.sampled_from(QUANTITIES))
def test_zero_effect_is_the_linear_model_and_is_linear_in_the_input(seed, kind, hold,
                                                                   quantity):
    mm, u = _model(seed), _input(seed, n=120, batch=1)
    code, name, relative = nk.KERNEL_KINDS[kind]
    e = (nk.RelativeEffect(kind, 0, {name: 0.0}, other=1) if relative
         else FittedEffect(kind, 0, {name: 0.0}))
    lin = simulate_model(mm, (), u, DT, quantity, hold=hold)
    y = nk.simulate_model_compiled(mm, (e,), u, DT, quantity, hold=hold)
    assert _rel(y, lin) < 1e-10
    y3 = nk.simulate_model_compiled(mm, (e,), 3.0 * u, DT, quantity, hold=hold)
    assert _rel(y3, 3.0 * y) < 1e-10


def _free_energy(mm: ModalModel, states: np.ndarray, w: np.ndarray, k3: float) -> np.ndarray:
    n = mm.n
    q, v = states[..., :n], states[..., n:]
    return 0.5 * np.sum(v**2 + mm.omega2 * q**2, axis=-1) + 0.25 * k3 * (q @ w) ** 4


def test_free_vibration_keeps_energy_with_a_spring_and_loses_it_with_dampers():
    """Xi = 0, a pulse then rest: with a cubic (relative) spring the energy
    (1/2 |v|^2 + 1/2 omega2 q^2 + k3 d^4 / 4) is kept to the scheme's order (its drift
    falls at least 3x from 4 to 8 sub-steps); with a quadratic damper, a relative damper or
    dry friction it only falls, and it falls."""
    mm = replace(_model(), Xi=np.zeros((3, 3)))
    u = np.zeros((1, 600, 1))
    u[0, :3, 0] = 400.0
    w = mm.phi_y[0] - mm.phi_y[1]
    k3 = 3e8
    drift = []
    for substeps in (4, 8):
        _, states = nk.simulate_model_compiled(
            mm, (nk.RelativeEffect("relative_cubic_stiffness", 0, {"k3": k3}, other=1),), u,
            DT, return_state=True, substeps=substeps)
        energy = _free_energy(mm, states[0, 4:], w, k3)
        drift.append(np.ptp(energy) / energy[0])
    # the spring holds a fair part of the energy: a linear-energy check would fail
    assert 0.25 * k3 * np.max((states[0, 4:, :3] @ w) ** 4) > 0.03 * energy[0]
    assert drift[1] < 1e-4 and drift[1] < drift[0] / 3, drift
    for e in (FittedEffect("quadratic_damping", 0, {"c2": 300.0}),
              nk.RelativeEffect("relative_damping", 0, {"c1": 20.0}, other=1),
              FittedEffect("coulomb_friction", 0, {"force": 2.0})):
        _, states = nk.simulate_model_compiled(mm, (e,), u, DT, return_state=True)
        energy = _free_energy(mm, states[0, 4:], w, 0.0)
        assert np.all(np.diff(energy) <= 1e-9 * energy[0]), e.kind
        assert energy[-1] < 0.9 * energy[0], e.kind


@pytest.mark.parametrize("hold", dg.HOLDS)
def test_sensitivities_are_the_derivatives_of_the_output(hold):
    mm, u = _model(), _input(n=150)
    effects = (FittedEffect("cubic_stiffness", 0, {"k3": 3e6}),
               FittedEffect("coulomb_friction", 2, {"force": 2.0}),
               nk.RelativeEffect("relative_damping", 1, {"c1": 3.0}, other=2),
               FittedEffect("quadratic_stiffness", 1, {"k2": 3e4}),
               nk.RelativeEffect("relative_quadratic_damping", 2, {"c2": 20.0}, other=0),
               FittedEffect("sensor_delay", 1, {"seconds": 0.4 * DT}))
    for quantity in ("displacement", "acceleration"):
        y, dy = nk.simulate_with_sensitivity(mm, effects, u, DT, quantity, hold=hold)
        assert _rel(y, nk.simulate_model_compiled(mm, effects, u, DT, quantity,
                                                  hold=hold)) < 1e-14
        assert dy.shape == y.shape + (5,)
        for c, e in enumerate(effects[:5]):
            name = nk.KERNEL_KINDS[e.kind][1]
            theta, h = e.parameters[name], 1e-5 * e.parameters[name]

            def at(v, c=c, e=e, name=name, quantity=quantity):
                es = list(effects)
                es[c] = replace(e, parameters={name: v})
                return nk.simulate_model_compiled(mm, es, u, DT, quantity, hold=hold)

            fd = (at(theta + h) - at(theta - h)) / (2 * h)
            assert _rel(dy[..., c], fd) < 1e-4, (e.kind, quantity)


def test_held_fit_with_sensitivities_recovers_the_parameters_of_its_own_model():
    mm, u = _model(), _input(n=300)
    truth = (FittedEffect("cubic_stiffness", 1, {"k3": 3e6}),
             nk.RelativeEffect("relative_quadratic_damping", 0, {"c2": 20.0}, other=2))
    y = nk.simulate_model_compiled(mm, truth, u, DT)
    d = Data(u, y, DT, "displacement", 1.0 / np.sqrt(np.mean(y**2, axis=1, keepdims=True)),
                 np.max(np.abs(u), axis=(1, 2)), {})
    start = tuple(replace(e, parameters={k: 0.3 * v for k, v in e.parameters.items()})
                  for e in truth)
    for jac in ("analytic", "2-point"):
        fitted, res = nk.fit_effects_held(d, mm, start, jac=jac)
        assert fitted[0].parameters["k3"] == pytest.approx(3e6, rel=1e-6), jac
        assert fitted[1].parameters["c2"] == pytest.approx(20.0, rel=1e-6), jac


def test_the_uncompiled_kernel_is_the_same_code():
    """Without numba the new kinds run in the same kernel as plain Python."""
    mm, u = _model(), _input(n=12, batch=1)
    effects = (nk.RelativeEffect("relative_cubic_stiffness", 0, {"k3": 3e6}, other=1),
               FittedEffect("coulomb_friction", 2, {"force": 2.0}))
    y_py, _, dy_py = nk._simulate(mm, effects, u, DT, "acceleration", None, "foh", True,
                                  nk._kernel)
    if not nk.numba_available():
        return
    y, dy = nk.simulate_with_sensitivity(mm, effects, u, DT, "acceleration", hold="foh")
    assert _rel(y_py, y) < 1e-12 and _rel(dy_py, dy) < 1e-12


def test_an_unstable_model_gives_nan_like_the_python_loop():
    mm = replace(_model(), Xi=-50.0 * np.eye(3))
    u = _input(n=3000, batch=1)
    effects = (FittedEffect("cubic_stiffness", 0, {"k3": 3e6}),)
    with np.errstate(all="ignore"):
        ref = simulate_model(mm, effects, u, DT)
        y = nk.simulate_model_compiled(mm, effects, u, DT)
    assert np.all(np.isnan(ref)) and np.all(np.isnan(y))


def test_bad_effects_are_refused_with_the_fix_named():
    mm, u = _model(), _input(n=10)
    with pytest.raises(nk.KernelError, match="other"):
        nk.simulate_model_compiled(mm, (FittedEffect("relative_cubic_stiffness", 0,
                                                     {"k3": 1.0}),), u, DT)
    with pytest.raises(nk.KernelError, match="relative_"):
        nk.simulate_model_compiled(mm, (nk.RelativeEffect("cubic_stiffness", 0, {"k3": 1.0},
                                                          other=1),), u, DT)
    with pytest.raises(nk.KernelError, match="output index"):
        nk.simulate_model_compiled(mm, (FittedEffect("cubic_stiffness", 7, {"k3": 1.0}),), u,
                                   DT)
    with pytest.raises(nk.KernelError, match="needs 'c2'"):
        nk.simulate_model_compiled(mm, (FittedEffect("quadratic_damping", 0, {"k3": 1.0}),),
                                   u, DT)
    with pytest.raises(ValueError, match="hold"):
        nk.simulate_model_compiled(mm, (), u, DT, hold="cubic")


@pytest.mark.parametrize("hold", dg.HOLDS)
@pytest.mark.parametrize("kind", sorted(nk.KERNEL_KINDS))
def test_the_default_simulation_runs_the_kernel_and_equals_the_python_loop(kind, hold):
    """Every registered kind with a kernel code (the new quadratic and relative ones too):
    the diagnosis model's default engine, the kernel and the Python loop of the kinds'
    ``force`` agree to rounding."""
    mm, u = _model(), _input()
    code, name, relative = nk.KERNEL_KINDS[kind]
    value = {"force": 2.0, "k3": 3e6, "c2": 30.0, "k2": 5e3, "c1": 5.0}[name]
    e = (nk.RelativeEffect(kind, 0, {name: value}, other=2) if relative
         else FittedEffect(kind, 1, {name: value}))
    ref = simulate_model(mm, (e,), u, DT, "acceleration", hold=hold)
    assert np.all(np.isfinite(ref))
    y = sim.simulate_model(mm, (e,), u, DT, "acceleration", hold=hold)
    assert _rel(y, ref) < 1e-10
    assert _rel(sim.simulate_model(mm, (), u, DT, "acceleration", hold=hold), ref) > 1e-4
