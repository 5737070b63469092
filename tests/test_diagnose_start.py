"""The linear start of a pulse diagnosis (issue 14 item 0): the structure's modes from a
short stabilization route that a nonlinearity cannot bend: split poles merged, none of the
structure's modes dropped, every mode stable and physical."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import harness
import scenes
from harness.config.diagnosis import DEFAULT
from harness.diagnosis.linear import _strongest_modes, stable_start


def _record(scene: str, effect: str | None):
    s = scenes.load("chain", n=4) if scene == "chain4" else scenes.load(scene)
    return harness.simulate_experiment(s, noise=0.01, seed=1, amplitudes=(1.0, 3.0),
                                       effects=[effect] if effect else [])


def _truth_hz(exp) -> np.ndarray:
    w2 = scipy.linalg.eigh(exp.truth.K, exp.truth.M, eigvals_only=True)
    return np.sqrt(w2) / (2 * np.pi)


def _hz(mm) -> np.ndarray:
    return np.sort(np.sqrt(mm.omega2) / (2 * np.pi))


def _is_the_structure(mm, truth, rtol=0.02) -> bool:
    f = _hz(mm)
    return f.size == truth.size and bool(np.all(np.abs(f / truth - 1) <= rtol))


@pytest.mark.parametrize("scene, effect", [
    ("chain4", "coulomb_friction:q1:force=0.02"),
    ("spring_mass_3dof", "cubic_stiffness:q2:k3=20"),
    ("chain4", None),
    ("spring_mass_3dof", None),
])
def test_the_start_has_the_structures_modes(scene, effect):
    """Dry friction on the chain splits its 5.53 Hz mode (ERA: 5.15 and 5.73 Hz, one
    shape) and the strongest four poles then lack the 29.9 Hz mode; a cubic spring on the
    3-DOF puts a 0.47 Hz pole (damping ratio 0.5) among the strongest three and the 0.75 Hz
    mode out. The start has one mode per structural mode, each within 2 % of the truth,
    stable and physical; on clean records too."""
    exp = _record(scene, effect)
    truth = _truth_hz(exp)
    start = stable_start(exp)
    mm = start.model
    assert _is_the_structure(mm, truth), (_hz(mm), truth, start.dropped)
    zeta = np.diag(mm.Xi) / (2 * np.sqrt(mm.omega2))
    assert np.all(mm.omega2 > 0) and np.all((zeta > 0) & (zeta < 1))
    if effect is not None:
        # the record is one the start before got wrong
        assert not _is_the_structure(_strongest_modes(exp, None, None, DEFAULT), truth)
    if effect and effect.startswith("coulomb"):
        assert any(abs(a / b - 1) < DEFAULT.split_tol for a, b in start.merged), start.merged


@pytest.mark.parametrize("scene, effect", [
    ("chain4", "coulomb_friction:q1:force=0.02"),
    ("spring_mass_3dof", "cubic_stiffness:q2:k3=20"),
    ("spring_mass_3dof", "coulomb_friction:q1:force=0.003"),
])
def test_the_diagnosis_starts_from_the_structures_modes(scene, effect):
    """What ``diagnose`` starts from (:func:`initial_model`): on the chain with friction
    and the cubic 3-DOF the stabilization start; on the 3-DOF with friction q1, where that
    start's correction fails (its poles move with the order) and it predicts the record 40x
    worse, the strongest-p start, which is right there."""
    from harness.diagnosis import initial_model

    exp = _record(scene, effect)
    assert _is_the_structure(initial_model(exp, None), _truth_hz(exp))


def test_a_mode_not_seen_at_its_driving_point_is_not_in_the_start():
    """The 3-DOF with an extra 2 Hz mode seen at q1 only (driven at q2, where its residue
    is 0.006 of its largest): by reciprocity not a mode of the structure, so the start is
    the structure's three modes and the extra one is left for the search."""
    exp = _record("spring_mass_3dof",
                  "unmodeled_mode:q1:frequency_hz=2,damping_ratio=0.01,gain=0.1")
    start = stable_start(exp)
    assert _is_the_structure(start.model, _truth_hz(exp)), _hz(start.model)
    assert any(abs(f - 2.0) < 0.02 and "not physical" in why for f, why in start.dropped)


def test_more_modes_than_sensors_start_the_diagnosis():
    """The 4-DOF chain sensed at q2 and q4 only (force at q4): the start has all four modes
    (within 2 %), and the clean record is consistent with its noise with no effect. With one
    mode per sensor (the start before) the two highest structural modes were reported as
    extra modes (measured: 24.36 and 29.82 Hz)."""
    from harness.diagnosis import diagnose

    s = scenes.load("chain", n=4, sensors=(1, 3), inputs=(3,))
    exp = harness.simulate_experiment(s, noise=0.01, seed=1, amplitudes=(1.0, 3.0))
    assert _is_the_structure(stable_start(exp).model, _truth_hz(exp))
    dg = diagnose(exp)
    assert dg.effects == (), dg.trials
    assert dg.consistent_with_noise
    assert dg.model_before.n == 4


def test_the_other_start_is_offered_where_the_two_differ():
    """Dry friction at q2 of the 3-DOF (force 0.005): the strongest-p start, kept because
    the stabilization start predicts the record 14x worse as identified, lacks the weak
    0.75 Hz mode (a 0.42 Hz pole of the friction outranks it); the other start, which
    :func:`diagnose` fits from when the first fit bends a mode, has it. Where the two
    starts agree (the clean record) there is no other start."""
    from harness.diagnosis import initial_model
    from harness.diagnosis.linear import alternative_start

    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01, seed=2,
                                      amplitudes=(1.0, 3.0),
                                      effects=["coulomb_friction:q2:force=0.005"])
    chosen = initial_model(exp, None)
    other = alternative_start(exp, chosen)
    assert other is not None
    assert np.max(_hz(chosen)) < 0.5 and abs(np.max(_hz(other)) / 0.7503 - 1) < 0.01
    assert alternative_start(exp, other) is not None  # and back: the strongest-p start
    clean = _record("spring_mass_3dof", None)
    assert alternative_start(clean, initial_model(clean, None)) is None


@pytest.mark.slow
def test_dry_friction_at_q2_is_found_where_the_first_linear_fit_bends():
    """Seed 2 of the 3-DOF with dry friction at q2 (force 0.005, 1 % noise, pulses of 1
    and 3): the linear fit from the strongest-p start made a 0.07 Hz mode with damping
    ratio 8.3 (SSE 62.9), the search started from that identified model (NRMSE 0.50) and
    kept an implicit integrator and two biases instead of the friction. Fitted from the
    stabilization start it reaches the minimum seeds 1, 3-8 reach from either start (SSE
    24.6); the friction is found at q2 (measured: force 0.004921, NRMSE 0.0895 -> 0.0105
    at a floor of 0.0100)."""
    from harness.diagnosis import diagnose

    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01, seed=2,
                                      amplitudes=(1.0, 3.0),
                                      effects=["coulomb_friction:q2:force=0.005"])
    dg = diagnose(exp)
    assert any("other linear start" in n for n in dg.notes), dg.notes
    first = dg.effects[0]
    assert (first.kind, first.location) == ("coulomb_friction", "q2"), dg.trials
    assert first.parameters["force"] == pytest.approx(0.005, rel=0.05)
    assert dg.nrmse_after <= 1.25 * dg.noise_floor
    assert dg.truth_error_after["frequency_rel_max"] < 0.01
