"""Simulated impulse tests: accuracy against the exact ZOH response, alignment, noise, batches.

Integrators (max |y - y_exact| / max |y_exact| at each scene's default sub-steps), measured:

=============  ===========  ===========  ==================
scene          RK4          Euler        implicit(fast)
=============  ===========  ===========  ==================
3-DOF          6e-9         1e-2         1e-2
truss (16)     5.4e-7       1.1e-2       1.1e-2
=============  ===========  ===========  ==================

Only RK4 (the default) meets 1e-6; the others are first order in h (and the implicit ones
miss the cross-body part of tendon damping).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import harness
import scenes
from harness.simulation.mujoco_tests import (
    compile_model,
    exact_response,
    mujoco_response,
    pulse,
    relative_error,
    simulate_batch,
    simulate_experiment,
)


@pytest.fixture(scope="module")
def truss():
    return scenes.load("planar_truss_36dof")


@pytest.fixture(scope="module")
def paper():
    return scenes.load("spring_mass_3dof")


def pulses(s: scenes.Scene, n: int | None = None) -> np.ndarray:
    n = s.n_samples if n is None else n
    return np.stack([pulse(len(s.inputs), j, n) for j in range(len(s.inputs))])


def test_rk4_matches_exact_on_3dof(paper):
    u = pulses(paper)
    assert relative_error(mujoco_response(paper, u), exact_response(paper, u)) < 1e-6


def test_rk4_matches_exact_on_truss(truss):
    u = pulses(truss)
    y_exact = exact_response(truss, u)
    y = mujoco_response(truss, u)
    assert y.shape == (2, 4000, 18)
    assert relative_error(y, y_exact) < 1e-6


def test_rk4_matches_exact_on_chain():
    s = scenes.load("chain", n=8, ends="both")
    u = pulses(s)
    assert relative_error(mujoco_response(s, u), exact_response(s, u)) < 1e-6


@settings(max_examples=6, deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(0, 2**31 - 1), full_mass=st.booleans())
def test_rk4_defaults_match_exact_on_random_scenes(n, seed, full_mass):
    """The default sub-steps of random scenes keep RK4 within 1e-6 (worst of 120 measured
    scenes: 6.9e-7), with nested bodies (full M) as well."""
    s = scenes.load("random", n=n, seed=seed, full_mass=full_mass, n_inputs=1)
    u = pulses(s)
    assert relative_error(mujoco_response(s, u), exact_response(s, u)) < 1e-6


@pytest.mark.parametrize("integrator", ["Euler", "implicit", "implicitfast"])
def test_other_integrators_do_not_meet_1e6(paper, integrator):
    u = pulses(paper)
    err = relative_error(mujoco_response(paper, u, integrator=integrator),
                         exact_response(paper, u))
    assert err > 1e-3


def test_exact_response_is_the_markov_sequence(truss):
    mk = truss.markov()
    y = exact_response(truss, pulses(truss))
    np.testing.assert_allclose(np.moveaxis(mk, 2, 0), y, rtol=0, atol=1e-13 * np.abs(y).max())


def test_sample_alignment_y_k_is_at_k_dt(paper):
    """y[k] is the state at t = k*dt: y[0] = 0 exactly (the pulse has not acted yet) and
    y[k] tracks exact[k], not exact[k+1] (MuJoCo's sensordata lags the state by a step)."""
    u = pulses(paper)[0]
    y = mujoco_response(paper, u)
    ye = exact_response(paper, u)
    np.testing.assert_array_equal(y[0], np.zeros(3))
    assert np.abs(y[1]).max() > 0
    assert relative_error(y, ye) < 1e-6
    assert relative_error(y[1:], ye[:-1]) > 1e-2 and relative_error(y[:-1], ye[1:]) > 1e-2
    # the same as logging qpos at t = k*dt by hand with a Python mj_step loop
    m = compile_model(paper, substeps=paper.substeps, dt=paper.dt)
    d = mujoco.MjData(m)
    manual = []
    for k in range(50):
        manual.append(d.qpos.copy())
        d.ctrl[:] = u[k]
        for _ in range(paper.substeps):
            mujoco.mj_step(m, d)
    np.testing.assert_allclose(y[:50], np.array(manual), rtol=0, atol=1e-15)


def test_experiment_shapes_and_names(truss):
    exp = simulate_experiment(truss, n_samples=200, method="exact")
    assert exp.dt == truss.dt and exp.inputs == ("f_node7_y", "f_node14_x")
    assert len(exp.outputs) == 18 and exp.collocated == truss.collocated_names
    assert [t.input for t in exp.tests] == list(exp.inputs)
    for j, test in enumerate(exp.tests):
        assert test.u.shape == (200, 2) and test.y.shape == (200, 18)
        assert test.excitation == "pulse" and test.u[0, j] == 1.0 and test.u.sum() == 1.0
        np.testing.assert_array_equal(test.t, np.arange(200) * truss.dt)
    np.testing.assert_array_equal(exp.truth.B, truss.B)
    np.testing.assert_array_equal(exp.truth.H, truss.H)


def test_several_amplitudes_per_input(paper):
    exp = simulate_experiment(paper, amplitudes=(1.0, -3.0), n_samples=100)
    assert [t.u[0, 0] for t in exp.tests] == [1.0, -3.0]
    np.testing.assert_allclose(exp.tests[1].y, -3.0 * exp.tests[0].y, rtol=0,
                               atol=1e-14 * np.abs(exp.tests[1].y).max())


def test_measurement_noise_statistics():
    """noise = 0.05 adds white Gaussian noise of std 5 % of each channel's RMS."""
    s = scenes.load("spring_mass_3dof")
    clean = simulate_experiment(s, n_samples=20000, method="exact")
    noisy = simulate_experiment(s, n_samples=20000, method="exact", noise=0.05, seed=7)
    e = noisy.tests[0].y - clean.tests[0].y
    rms = np.sqrt(np.mean(clean.tests[0].y ** 2, axis=0))
    ratio = e.std(axis=0) / rms
    # std of a sample std with N = 20000 is 0.5 %: allow 3 %
    np.testing.assert_allclose(ratio, 0.05, rtol=0.03)
    assert np.all(np.abs(e.mean(axis=0)) < 4 * 0.05 * rms / np.sqrt(20000))
    lag1 = np.sum(e[1:] * e[:-1], axis=0) / np.sum(e * e, axis=0)
    assert np.all(np.abs(lag1) < 4 / np.sqrt(20000))  # white
    again = simulate_experiment(s, n_samples=20000, method="exact", noise=0.05, seed=7)
    np.testing.assert_array_equal(again.tests[0].y, noisy.tests[0].y)
    other = simulate_experiment(s, n_samples=20000, method="exact", noise=0.05, seed=8)
    assert not np.array_equal(other.tests[0].y, noisy.tests[0].y)


def test_process_noise_is_the_seeded_random_force(paper):
    """The process noise is rng.standard_normal((tests, N, n)) * std, drawn first; MuJoCo and
    the exact recursion respond to the same forces."""
    std, seed, n = 0.1, 3, 300
    exp_m = simulate_experiment(paper, process_noise=std, seed=seed, n_samples=n)
    exp_e = simulate_experiment(paper, process_noise=std, seed=seed, n_samples=n,
                                method="exact")
    force = std * np.random.default_rng(seed).standard_normal((1, n, 3))
    expected = exact_response(paper, pulses(paper, n), process_force=force)[0]
    np.testing.assert_allclose(exp_e.tests[0].y, expected, rtol=0, atol=1e-14)
    assert relative_error(exp_m.tests[0].y, expected) < 1e-6


def test_batch_of_seeds_and_damping_variants_in_one_rollout():
    s = scenes.load("chain", n=4)
    Ds = [s.D, 2.0 * s.D + 0.5 * np.eye(4)]
    exps = simulate_batch(s, seeds=[0, 1, 2], noise=0.01, damping=Ds, n_samples=400)
    assert len(exps) == 6
    for v, D in enumerate(Ds):
        variant = scenes.Scene(**{**s.__dict__, "D": D})
        ref = exact_response(variant, pulses(variant, 400))[0]
        for r in range(3):
            exp = exps[3 * v + r]
            np.testing.assert_array_equal(exp.truth.D, D)
            assert exp.truth.noise["seed"] == r
            single = simulate_experiment(variant, noise=0.01, seed=r, n_samples=400)
            np.testing.assert_array_equal(exp.tests[0].y, single.tests[0].y)
            # noise-free part matches the exact response of that damping
            assert relative_error(exp.tests[0].y, ref) < 0.05


def test_bad_arguments_are_reported(paper):
    with pytest.raises(ValueError, match="integrator must be one of"):
        simulate_experiment(paper, integrator="leapfrog")
    with pytest.raises(ValueError, match="noise must be a non-negative"):
        simulate_experiment(paper, noise=-1)
    with pytest.raises(ValueError, match="input 3 is not one of"):
        simulate_experiment(paper, inputs=[3])
    with pytest.raises(ValueError, match="amplitude must be a non-zero"):
        simulate_experiment(paper, amplitudes=(0.0,))
    with pytest.raises(ValueError, match="displacement or velocity"):
        simulate_experiment(paper, output_quantity="acceleration")


def test_velocity_outputs_match_exact(paper):
    u = pulses(paper)
    y = mujoco_response(paper, u, output_quantity="velocity")
    assert relative_error(y, exact_response(paper, u, output_quantity="velocity")) < 1e-6


def test_experiment_rejects_bad_arrays():
    t = np.arange(5) * 0.1
    ok = dict(dt=0.1, inputs=("f",), outputs=("q",), output_quantity="displacement",
              collocated={"f": "q"})
    good = harness.Test("f", "pulse", t, np.zeros((5, 1)), np.zeros((5, 1)))
    harness.Experiment(tests=(good,), **ok)
    y = np.zeros((5, 1))
    y[2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        harness.Experiment(tests=(harness.Test("f", "pulse", t, np.zeros((5, 1)), y),), **ok)
    with pytest.raises(ValueError, match=r"shape \(5, 2\), expected \(5, 1\)"):
        harness.Experiment(tests=(harness.Test("f", "pulse", t, np.zeros((5, 1)),
                                               np.zeros((5, 2))),), **ok)
    t_bad = t.copy()
    t_bad[3] += 0.01
    with pytest.raises(ValueError, match="not uniform"):
        harness.Experiment(tests=(harness.Test("f", "pulse", t_bad, np.zeros((5, 1)),
                                               np.zeros((5, 1))),), **ok)


def test_rollout_chunks_give_the_same_result(paper, monkeypatch):
    """Long batches are split to bound memory; the split does not change the numbers."""
    import harness.simulation.mujoco_tests as hs

    u = np.stack([pulse(1, 0, 200, a) for a in (1.0, 2.0, -1.0)])
    force = np.random.default_rng(0).standard_normal((3, 200, 3))
    whole = mujoco_response(paper, u, process_force=force)
    monkeypatch.setattr(hs, "_ROLLOUT_BYTES", 1)
    np.testing.assert_array_equal(mujoco_response(paper, u, process_force=force), whole)


def _step_loop(model, u: np.ndarray, substeps: int, force: np.ndarray | None) -> np.ndarray:
    """Reference: one MjData per run, mj_step per sub-step, sensordata logged before step 1
    of each sample (it is evaluated at the state the step starts from)."""
    y = np.empty((u.shape[0], u.shape[1], model.nsensordata))
    for b in range(u.shape[0]):
        d = mujoco.MjData(model)
        for k in range(u.shape[1]):
            d.ctrl[:] = u[b, k]
            if force is not None:
                d.qfrc_applied[:] = force[b, k]
            for j in range(substeps):
                mujoco.mj_step(model, d)
                if j == 0:
                    y[b, k] = d.sensordata
    return y


@pytest.mark.parametrize("with_force", [False, True])
def test_rollout_is_bit_identical_to_an_mj_step_loop(paper, with_force):
    u = np.stack([pulse(1, 0, 150, a) for a in (1.0, -2.0, 0.5)])
    force = np.random.default_rng(3).standard_normal((3, 150, 3)) if with_force else None
    m = compile_model(paper, substeps=paper.substeps, dt=paper.dt)
    expected = _step_loop(m, u, paper.substeps, force)
    np.testing.assert_array_equal(mujoco_response(paper, u, process_force=force), expected)


def test_damping_variants_run_on_their_own_models():
    s = scenes.load("chain", n=3)
    Ds = [s.D, 3.0 * s.D]
    u = np.stack([pulse(len(s.inputs), 0, 120)] * 2)
    y = mujoco_response(s, u, damping=Ds)
    for b, D in enumerate(Ds):
        m = compile_model(s, substeps=s.substeps, dt=s.dt, D=D)
        np.testing.assert_array_equal(y[b], _step_loop(m, u[b:b + 1], s.substeps, None)[0])


def test_rollout_memory_does_not_grow_with_substeps(monkeypatch):
    """Only sensordata is recorded, in segments under _ROLLOUT_BYTES: the peak is the result
    plus that budget at 4 or 128 sub-steps (the former full state per sub-step: 13.6 MB at
    128, measured with tracemalloc)."""
    import tracemalloc

    import harness.simulation.mujoco_tests as hs

    budget = 2**18
    monkeypatch.setattr(hs, "_ROLLOUT_BYTES", budget)
    s = scenes.load("chain", n=10)
    u = pulse(len(s.inputs), 0, 400)[None]
    peaks = {}
    for substeps in (4, 128):
        m = compile_model(s, substeps=substeps, dt=s.dt)
        tracemalloc.start()
        y = hs._rollout([m], u, substeps, None)
        peaks[substeps] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert np.all(np.isfinite(y))
    result = 400 * m.nsensordata * 8
    for peak in peaks.values():
        assert peak < 2 * result + budget + 2**16
