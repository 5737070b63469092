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
