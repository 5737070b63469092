"""Undeclared effects: parsing, MJCF injection, logging-side injection, truth record only."""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
import pytest

import harness
import scenes
from harness import effects as fx


@pytest.fixture(scope="module")
def scene():
    return scenes.load("spring_mass_3dof")


def test_parse_round_trips_the_cli_syntax():
    e = fx.parse_effect("coulomb_friction:q2:force=0.05")
    assert (e.kind, e.location, e.parameters) == ("coulomb_friction", "q2", {"force": 0.05})
    e = fx.parse_effect("sensor_bias:q1:offset=0.01,drift=0.002")
    assert e.parameters == {"offset": 0.01, "drift": 0.002}
    e = fx.parse_effect("unmodeled_mode:frequency_hz=3")
    assert e.location is None and e.parameters["damping_ratio"] == 0.01  # default filled
    assert fx.parse_effect("sensor_bias:q1:offset=0.1").parameters["drift"] == 0.0


@pytest.mark.parametrize("bad, words", [
    ("nonsense:q1:x=1", "unknown effect kind"),
    ("coulomb_friction:force=1", "needs a location"),
    ("cubic_stiffness:q1", "needs parameter 'k3'"),
    ("sensor_delay:q1:seconds=abc", "not a number"),
    ("sensor_delay:q1:second=1", "has no parameter"),
    ("coulomb_friction:q1:force=-1", ">= 0"),
])
def test_bad_specs_say_what_is_wrong(bad, words):
    with pytest.raises(ValueError, match=words):
        fx.parse_effect(bad)


def test_unknown_location_is_refused(scene):
    with pytest.raises(ValueError, match="neither an output"):
        harness.simulate_experiment(scene, effects=["cubic_stiffness:q9:k3=1"])


def test_mjcf_is_unchanged_without_structural_effects(scene):
    xml = scene.mjcf()
    assert fx.apply_to_mjcf(xml, scene, ()) == xml
    assert fx.apply_to_mjcf(xml, scene, fx.as_effects(["sensor_bias:q1:offset=1"])) == xml


def test_mjcf_effects_are_native_mujoco_forces(scene):
    """Polynomial stiffness/damping give -k3 q^3 and -c2 v|v| on top of the linear forces."""
    xml = fx.apply_to_mjcf(scene.mjcf(), scene, fx.as_effects(
        ["cubic_stiffness:q3:k3=100", "quadratic_damping:q1:c2=7",
         "coulomb_friction:q2:force=0.5"]))
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[:] = [0.0, 0.0, 0.1]
    d.qvel[:] = [0.2, 0.0, 0.0]
    mujoco.mj_forward(m, d)
    linear = -(scene.K @ d.qpos) - scene.D @ d.qvel
    np.testing.assert_allclose(d.qfrc_passive - linear, [-7 * 0.04, 0.0, -100 * 1e-3],
                               atol=1e-12)
    assert m.dof_frictionloss.tolist() == [0.0, 0.5, 0.0]


def test_effects_appear_only_in_the_truth_record(scene, tmp_path):
    exp = harness.simulate_experiment(scene, effects=["sensor_delay:q1:seconds=0.03"])
    assert exp.truth.effects == ({"kind": "sensor_delay", "location": "q1",
                                  "parameters": {"seconds": 0.03}},)
    path = tmp_path / "x.mcap"
    harness.write_experiment(path, exp)
    back = harness.read_experiment(path)
    assert back.truth.effects == exp.truth.effects
    assert "sensor_delay" not in (back.description or "")


def test_logging_effects_change_only_their_channel(scene):
    clean = harness.simulate_experiment(scene)
    y0 = clean.tests[0].y
    t = clean.tests[0].t
    bias = harness.simulate_experiment(scene, effects=["sensor_bias:q2:offset=0.1,drift=0.01"])
    np.testing.assert_allclose(bias.tests[0].y[:, 1] - y0[:, 1], 0.1 + 0.01 * t, atol=1e-12)
    np.testing.assert_array_equal(bias.tests[0].y[:, [0, 2]], y0[:, [0, 2]])
    # a whole-sample delay shifts exactly
    dly = harness.simulate_experiment(scene, effects=[f"sensor_delay:q3:seconds={2 * scene.dt}"])
    np.testing.assert_allclose(dly.tests[0].y[2:, 2], y0[:-2, 2], atol=1e-12)
    np.testing.assert_array_equal(dly.tests[0].y[:2, 2], 0.0)


def test_fractional_delay_is_accurate_on_a_response_from_rest():
    """A 0.3-sample delay of a smooth response starting at rest, vs the exact shift."""
    dt = 0.1

    def f(t):
        return np.where(t > 0, t**2 * np.exp(-t / 2) * np.sin(2 * t), 0.0)

    t = np.arange(200) * dt
    d = fx.delay_signal(f(t)[:, None], dt, 0.3 * dt)[:, 0]
    assert np.max(np.abs(d - f(t - 0.3 * dt))) < 1e-3 * np.max(np.abs(f(t)))


def test_simulate_verb_accepts_repeated_effects(tmp_path):
    from harness.cli import simulate

    parser = argparse.ArgumentParser()
    simulate.add_arguments(parser)
    out = tmp_path / "e.mcap"
    args = parser.parse_args(["spring_mass_3dof", "--out", str(out), "--samples", "64",
                              "--effect", "cubic_stiffness:q2:k3=20",
                              "--effect", "sensor_bias:q1:offset=0.01"])
    assert simulate.run(args) == 0
    exp = harness.read_experiment(out)
    assert [e["kind"] for e in exp.truth.effects] == ["cubic_stiffness", "sensor_bias"]
    assert "coulomb_friction:q2:force" in parser.format_help()


def test_structural_effects_change_the_response(scene):
    clean = harness.simulate_experiment(scene, amplitudes=(3.0,)).tests[0].y
    for spec in ("coulomb_friction:q2:force=0.005", "cubic_stiffness:q2:k3=20",
                 "quadratic_damping:q2:c2=1", "implicit_integrator:substeps=1"):
        y = harness.simulate_experiment(scene, amplitudes=(3.0,), effects=[spec]).tests[0].y
        rel = np.sqrt(np.mean((y - clean) ** 2) / np.mean(clean**2))
        assert 1e-3 < rel < 1.0, spec


def test_structural_effects_need_mujoco(scene):
    with pytest.raises(ValueError, match="need method='mujoco'"):
        harness.simulate_experiment(scene, method="exact", effects=["cubic_stiffness:q1:k3=1"])


def _example_kind():
    """The worked example of docs/adding-an-effect.md (its first python block), as a module."""
    import pathlib
    import re
    import types

    doc = (pathlib.Path(__file__).parents[1] / "docs" / "adding-an-effect.md").read_text()
    code = re.search(r"```python\n(.*?)```", doc, re.S).group(1)
    mod = types.ModuleType("quadratic_stiffness")
    exec(compile(code, "docs/adding-an-effect.md", "exec"), mod.__dict__)
    return mod.KIND


def test_a_kind_added_by_one_module_and_the_registry_is_injected(scene, monkeypatch):
    """The documented example, added to the registry only: parsed, injected into MuJoCo as
    the force -k2 q^2, and given its term in the diagnosis model."""
    from harness.diagnosis import ModalModel, simulate_model
    from harness.diagnosis.fit import effect_names
    from harness.effects import registry

    kind = _example_kind()
    monkeypatch.setitem(registry.KINDS, kind.name, kind)
    e = fx.parse_effect("quadratic_stiffness:q3:k2=100")
    assert e.parameters == {"k2": 100.0}
    m = mujoco.MjModel.from_xml_string(fx.apply_to_mjcf(scene.mjcf(), scene, [e]))
    d = mujoco.MjData(m)
    for q in (0.1, -0.1):  # even: the same force on either side
        d.qpos[:] = [0.0, 0.0, q]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qfrc_passive + scene.K @ d.qpos, [0, 0, -1.0],
                                   atol=1e-12)
    exp = harness.simulate_experiment(scene, amplitudes=(3.0,),
                                      effects=["quadratic_stiffness:q2:k2=20"])
    clean = harness.simulate_experiment(scene, amplitudes=(3.0,))
    assert np.abs(exp.tests[0].y - clean.tests[0].y).max() > 1e-4
    term = fx.FittedEffect(kind.name, 0, {"k2": 5.0})
    assert effect_names(term, 1) == ("k2",)
    mm = ModalModel(np.array([4.0]), np.array([[0.1]]), np.array([[1.0]]), np.array([[1.0]]))
    u = np.zeros((1, 200, 1))
    u[0, 0] = 1.0
    lin = simulate_model(mm, (), u, 0.05)
    quad = simulate_model(mm, (term,), u, 0.05)
    assert 0 < np.abs(quad - lin).max() < 0.5 * np.abs(lin).max()


def test_an_extra_mode_is_located_where_it_is_strongest_and_never_twice():
    """Seen at every output, its location is the output with the largest gain relative to
    the channel's RMS (never None); two extra modes at one frequency (a cancelling pair)
    are refused as a fit, modes apart are not."""
    from harness.config.diagnosis import DEFAULT
    from harness.effects import registry

    kind = registry.get("unmodeled_mode")
    e = fx.FittedEffect("unmodeled_mode", None, {"frequency_hz": 6.6, "damping_ratio": 0.01,
                                                 "gain_0": 2.0, "gain_1": -3.0, "gain_2": 1.0})
    weight = np.array([1.0, 0.5, 2.0])[None, None, :]  # 1 / RMS per channel
    loc, prm = kind.public(e, ["a", "b", "c"], weight, DEFAULT)
    assert loc == "a"  # |g| w: 2, 1.5, 2 -> the first of the largest
    assert prm["gain_b"] == -3.0
    weight = np.array([1.0, 1.0, 4.0])[None, None, :]  # 2, 3, 4
    assert kind.public(e, ["a", "b", "c"], weight, DEFAULT)[0] == "c"

    twin = fx.FittedEffect("unmodeled_mode", None, {**e.parameters, "frequency_hz": 6.61})
    assert "cancelling" in kind.check_fit((e, twin), DEFAULT)
    apart = fx.FittedEffect("unmodeled_mode", None, {**e.parameters, "frequency_hz": 9.0})
    assert kind.check_fit((e, apart), DEFAULT) is None
    # nor is an extra mode at a structural mode of the model (it is that mode again)
    from harness.diagnosis import ModalModel

    w = 2 * np.pi * np.array([3.0, 6.62])
    mm = ModalModel(w**2, np.diag(0.02 * w), np.eye(2), np.eye(2)[:1])
    assert "structural mode" in kind.check_fit((e,), DEFAULT, mm)
    assert kind.check_fit((apart,), DEFAULT, mm) is None


@pytest.mark.parametrize("name, param, code, sign_free", [
    ("relative_cubic_stiffness", "k3", 1, True), ("relative_quadratic_stiffness", "k2", 3, True),
    ("relative_quadratic_damping", "c2", 2, False), ("relative_damping", "c1", 4, False),
    ("quadratic_stiffness", "k2", 3, True)])
def test_the_new_structural_kinds_are_registered_with_their_kernel_law(name, param, code,
                                                                       sign_free):
    """Each is parsed, has its kernel code, force law and physical bounds (a damper >= 0);
    a relative kind is a diagnosis kind (MuJoCo injection refused naming why) whose public
    location names both outputs."""
    from harness.config.diagnosis import DEFAULT
    from harness.effects import registry
    from harness.effects.base import RelativeEffect

    k = registry.get(name)
    assert k.family == "structural" and k.kernel_code == code and tuple(k.defaults) == (param,)
    assert k.bounds(param, 0.01, DEFAULT)[0] == (-np.inf if sign_free else 0.0)
    d, v = np.array([0.5, -0.5]), np.array([2.0, -2.0])
    f = k.force({param: 3.0}, d, v)
    expected = {1: -3.0 * d**3, 2: -3.0 * v * np.abs(v), 3: -3.0 * d**2, 4: -3.0 * v}[code]
    np.testing.assert_allclose(f, expected)
    if k.relative:
        e = fx.parse_effect(f"{name}:q1-q3:{param}=2")
        with pytest.raises(ValueError, match="tendon"):
            k.edit_joint('<joint name="q1"/>', e.parameters)
        loc, _ = k.public(RelativeEffect(name, 0, {param: 2.0}, other=2), ["q1", "q2", "q3"],
                          np.ones((1, 1, 3)), DEFAULT)
        assert loc == "q1-q3"


class _Ctx:
    """The part of a search context the damping signatures read: the residual's
    coefficient on any regressor is ``coef``."""

    def __init__(self, coef: float, p: int = 2):
        self.coef = coef
        self.pos = np.linspace(-1, 1, 30).reshape(1, 10, 3)[..., :p]
        self.vel = np.cos(np.arange(10.0 * p)).reshape(1, 10, p)
        self.have = set()

    def force_response(self, channel, force):
        return np.repeat(force[..., None], self.pos.shape[-1], axis=-1)

    def regressor(self, kind, channel, x, params_from_coef, what):
        return fx.Candidate(fx.FittedEffect(kind, channel, params_from_coef(self.coef)), 0.5,
                            0.5, what)


@pytest.mark.parametrize("name, param", [("quadratic_damping", "c2"),
                                         ("relative_quadratic_damping", "c2"),
                                         ("relative_damping", "c1")])
def test_dampers_are_candidates_only_with_a_physical_sign(name, param):
    from harness.effects import registry

    k = registry.get(name)
    channel = None if k.relative else 0
    assert k.signature(_Ctx(-2.0), channel) == []
    found = k.signature(_Ctx(2.0), channel)
    assert found and all(c.effect.parameters[param] == 2.0 for c in found)
