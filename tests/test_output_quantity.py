"""Velocity and acceleration outputs: conversion to displacement, and the same modes from
the same structure sensed three ways (issue 6, item 2)."""

from __future__ import annotations

import numpy as np
import pytest

import identification as idn
import scenes
from harness.pipeline.identify import identify
from harness.simulation.mujoco_tests import simulate_experiment
from identification.output_quantity import to_displacement


@pytest.fixture(scope="module")
def chain3():
    return scenes.load("spring_mass_3dof")


@pytest.mark.parametrize("quantity", ["velocity", "acceleration"])
def test_realization_to_displacement_is_exact(chain3, quantity):
    ss = scenes.state_space(chain3, output_quantity=quantity)
    disp = scenes.state_space(chain3, output_quantity="displacement")
    r = idn.ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc)
    out = to_displacement(r, quantity)
    np.testing.assert_allclose(out.C, disp.C, atol=1e-12)
    np.testing.assert_array_equal(out.D, np.zeros_like(ss.Dc))
    np.testing.assert_array_equal(out.A, ss.Ac)


@pytest.mark.parametrize("quantity", ["velocity", "acceleration"])
def test_modes_and_realization_conversions_agree(chain3, quantity):
    markov = scenes.markov_parameters(chain3, output_quantity=quantity, dt=0.1, n=200)
    disp = scenes.markov_parameters(chain3, output_quantity="displacement", dt=0.1, n=200)
    r = idn.era(markov, dt=0.1, order=6)
    modes = idn.complex_modes_discrete(r)
    via_modes = to_displacement(modes, quantity)
    via_real = idn.complex_modes_continuous(to_displacement(modes.realization(), quantity))
    exact = idn.complex_modes_discrete(idn.era(disp, dt=0.1, order=6))
    for got in (via_modes, via_real):
        np.testing.assert_allclose(got.lam, exact.lam, rtol=1e-9)
        # c b is invariant to the eigenvector scaling: compare residues
        res, res0 = got.c[:, :, None] * got.b[None], exact.c[:, :, None] * exact.b[None]
        np.testing.assert_allclose(res, res0, atol=1e-9 * np.abs(res0).max())


def test_displacement_is_unchanged(chain3):
    ss = scenes.state_space(chain3)
    r = idn.ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc)
    assert to_displacement(r, "displacement") is r


def test_rigid_body_is_rejected():
    # a free mass on a spring-less support: eigenvalues 0, 0 and a damped pair
    A = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -4.0, -0.1]])
    r = idn.ContinuousRealization(A=A, B=np.ones((4, 1)), C=np.ones((1, 4)), D=np.zeros((1, 1)))
    with pytest.raises(idn.IdentificationError, match="rigid-body"):
        to_displacement(r, "acceleration")
    modes = idn.ComplexModes(lam=np.array([1e-12 + 1e-9j, -0.05 + 2j]), b=np.ones((2, 1)),
                             c=np.ones((1, 2)), d=np.zeros((1, 1)))
    with pytest.raises(idn.IdentificationError, match="rigid-body"):
        to_displacement(modes, "velocity")


def test_unknown_quantity_is_rejected(chain3):
    ss = scenes.state_space(chain3)
    r = idn.ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc)
    with pytest.raises(idn.IdentificationError, match="jerk"):
        to_displacement(r, "jerk")


def _same_corrected(a, b, tol):
    assert a.corrected is not None and b.corrected is not None
    np.testing.assert_allclose(b.cbsi.omega2, a.cbsi.omega2, rtol=tol)
    np.testing.assert_allclose(b.corrected.omega2, a.corrected.omega2, rtol=tol)
    scale = np.abs(a.corrected.phi_y).max()
    np.testing.assert_allclose(b.corrected.phi_y, a.corrected.phi_y, atol=tol * scale)
    np.testing.assert_allclose(b.corrected.Xi, a.corrected.Xi,
                               atol=tol * np.abs(a.corrected.Xi).max())


@pytest.mark.parametrize(("name", "order", "samples"), [("spring_mass_3dof", 6, None),
                                                        ("planar_truss_36dof", 72, 600)])
def test_three_quantities_give_the_same_corrected_modes(name, order, samples):
    scene = scenes.load(name)
    ids = {}
    for q in ("displacement", "velocity", "acceleration"):
        exp = simulate_experiment(scene, output_quantity=q, method="exact", n_samples=samples)
        ids[q] = identify(exp, order=order)
        assert ids[q].modes.n_modes == scene.n
    for q in ("velocity", "acceleration"):
        assert ids[q].subset == ids["displacement"].subset
        _same_corrected(ids["displacement"], ids[q], 1e-8)


def test_mujoco_velocity_sensors_agree_with_displacement(chain3):
    # MuJoCo jointvel sensors (RK4): the simulation error, not the conversion, sets the bound
    a = identify(simulate_experiment(chain3), order=6)
    b = identify(simulate_experiment(chain3, output_quantity="velocity"), order=6)
    _same_corrected(a, b, 1e-5)



def _periodic_experiment(scene, quantity, period, periods, dt):
    from harness.data.experiment import Experiment, Test
    from harness.simulation.mujoco_tests import exact_response

    rng = np.random.default_rng(1)
    one = rng.standard_normal((period, len(scene.inputs)))  # periodic white noise: all lines
    u = np.tile(one, (periods, 1))
    y = exact_response(scene, u, dt=dt, output_quantity=quantity)
    n = u.shape[0]
    test = Test(input=scene.input_names[0], excitation="arbitrary", t=np.arange(n) * dt,
                u=u, y=y, topic="/test/0")
    return Experiment(dt=dt, inputs=scene.input_names, outputs=scene.output_names,
                      output_quantity=quantity, collocated=scene.collocated_names,
                      tests=(test,))


@pytest.mark.parametrize("quantity", ["displacement", "acceleration"])
def test_periodic_route_gives_the_pulse_test_modes(chain3, quantity):
    from harness.pipeline.markov import Periodic, markov_estimate

    dt, period = 0.1, 1000  # 100 s periods: the slowest mode decays to ~1e-9 in one period
    exp = _periodic_experiment(chain3, quantity, period, 3, dt)
    est = markov_estimate(exp, periodic=Periodic(period=period, discard_periods=1))
    assert est.route == "frf" and est.dt == dt
    exact = scenes.markov_parameters(chain3, dt=dt, n=400, output_quantity=quantity)
    np.testing.assert_allclose(est.markov[:400], exact, atol=1e-6 * np.abs(exact).max())
    got = identify(exp, order=6, n_markov=400, periodic=Periodic(period=period))
    ref = identify(simulate_experiment(chain3, method="exact", dt=dt, n_samples=400), order=6)
    _same_corrected(ref, got, 1e-6)
