"""Diagnosis: clean data is consistent with noise; each injected effect is found first, at
the right place, with its parameter within 20 % at 1 % noise, and the residual drops to the
noise floor (or 3x)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

import harness
import scenes
from harness.diagnosis import FittedEffect, ModalModel, diagnose, frequency_response, simulate_model
from harness.diagnosis.model import model_dict
from harness.pipeline.markov import Periodic

NOISE = 0.01
AMPLITUDES = (1.0, 3.0)


@pytest.fixture(scope="module")
def scene():
    return scenes.load("spring_mass_3dof")


def _experiment(scene, effects=(), seed=1):
    return harness.simulate_experiment(scene, noise=NOISE, seed=seed, amplitudes=AMPLITUDES,
                                       effects=list(effects))


def _check_found(dg, kind, location, name, injected):
    """The first effect is the injected one, fitted within 20 %, residual at the floor."""
    assert dg.effects, f"nothing found; candidates {dg.candidates}"
    first = dg.effects[0]
    assert (first.kind, first.location) == (kind, location), dg.candidates
    fitted = first.parameters[name]
    assert abs(fitted - injected) <= 0.2 * abs(injected), (fitted, injected)
    assert first.parameters_std.get(name, 1.0) > 0  # sub-steps are not fitted
    at_floor = dg.nrmse_after <= 1.25 * dg.noise_floor
    assert at_floor or dg.nrmse_after <= dg.nrmse_before / 3, (dg.nrmse_before,
                                                               dg.nrmse_after, dg.noise_floor)


@pytest.mark.parametrize("seed", [1, 2])
def test_clean_data_is_consistent_with_noise(scene, seed):
    dg = diagnose(_experiment(scene, seed=seed))
    assert dg.consistent_with_noise
    assert dg.effects == ()
    # the noise floor estimate recovers the injected 1 % of each channel's RMS
    assert dg.noise_floor == pytest.approx(NOISE, rel=0.15)
    assert dg.nrmse_after == pytest.approx(NOISE, rel=0.15)
    # a clean fit recovers the modal truth closely
    assert dg.truth_error_after["frequency_rel_max"] < 0.01


def test_sensor_bias_is_found_with_offset_and_drift(scene):
    dg = diagnose(_experiment(scene, ["sensor_bias:q1:offset=0.01,drift=0.001"]))
    _check_found(dg, "sensor_bias", "q1", "offset", 0.01)
    assert dg.effects[0].parameters["drift"] == pytest.approx(0.001, rel=0.2)
    assert dg.consistent_with_noise and len(dg.effects) == 1
    assert dg.nrmse_after <= dg.nrmse_before / 3


@pytest.mark.parametrize("channel", ["q1", pytest.param("q2", marks=pytest.mark.slow)])
def test_sensor_delay_is_found_on_its_channel(scene, channel):
    dg = diagnose(_experiment(scene, [f"sensor_delay:{channel}:seconds=0.03"]))
    _check_found(dg, "sensor_delay", channel, "seconds", 0.03)
    # the delay had corrupted the modal parameters; modelled, they return to the truth
    assert dg.truth_error_after["xi_rel"] < dg.truth_error_before["xi_rel"]


@pytest.mark.slow
def test_sample_offset_is_found_as_a_record_wide_delay(scene):
    dg = diagnose(_experiment(scene, ["sample_offset:seconds=0.05"]))
    _check_found(dg, "sample_offset", None, "seconds", 0.05)


def test_diagnose_verb_writes_the_pinned_json(scene, tmp_path, capsys):
    from harness.cli import diagnose as verb

    path = tmp_path / "d.mcap"
    harness.write_experiment(path, _experiment(scene, ["sensor_bias:q3:offset=0.002"]))
    parser = argparse.ArgumentParser()
    verb.add_arguments(parser)
    out = tmp_path / "d.json"
    png = tmp_path / "r.png"
    assert verb.run(parser.parse_args([str(path), "--json", str(out), "--plot", str(png)])) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    doc = json.loads(out.read_text())
    for key in ("nrmse_before", "nrmse_after", "noise_floor", "consistent_with_noise",
                "effects"):
        assert key in doc
    e = doc["effects"][0]
    assert set(e) >= {"kind", "location", "parameters", "nrmse_before", "nrmse_after",
                      "evidence"}
    assert (e["kind"], e["location"]) == ("sensor_bias", "q3")
    assert set(e["parameters"]) == {"offset", "drift"}
    assert "truth_error_before" in doc and "truth_error_after" in doc
    # the modal result before/after with its truth errors, under its own key
    modal = doc["modal"]
    for when in ("before", "after"):
        assert len(modal[when]["frequency_hz"]) == len(modal[when]["damping_ratio"]) == 3
        assert np.shape(modal[when]["Xi"]) == (3, 3)
        assert all(0 < z < 0.5 for z in modal[when]["damping_ratio"])
    assert modal["truth_error_after"] == doc["truth_error_after"]
    # the bias is real on the held-out test too: the model with it predicts it better
    ho = doc["heldout"]
    assert ho["held_out"].startswith("test 2 of 2")
    assert ho["nrmse_after"] < 0.8 * ho["nrmse_before"], ho
    text = capsys.readouterr().out
    assert "sensor_bias at q3" in text and "held-out data" in text


def test_diagnose_refuses_unusable_records(scene):
    exp = _experiment(scene)
    with pytest.raises(ValueError, match="hold must be one of"):
        diagnose(exp, hold="cubic")
    short = harness.Experiment(dt=exp.dt, inputs=exp.inputs, outputs=exp.outputs,
                               output_quantity="displacement", collocated=exp.collocated,
                               tests=exp.tests[:1])
    with pytest.raises(ValueError, match="holds pulse tests: drop --period"):
        diagnose(short, periodic=Periodic(period=exp.tests[0].y.shape[0]))
    one = _multisine_experiment(scene, period=256, periods=1, band_hz=(0.01, 2.4), dt=0.2)
    with pytest.raises(ValueError, match="period"):
        diagnose(one, periodic=Periodic(period=256))


def _accelerometers(scene, effects=(), seed=2):
    return harness.simulate_experiment(scene, noise=NOISE, seed=seed, amplitudes=AMPLITUDES,
                                       output_quantity="acceleration", method="exact",
                                       effects=list(effects))


def test_acceleration_outputs_clean_data_is_consistent_with_noise(scene):
    """Accelerometers: phi_y q'' with the feed-through of the held pulse; the clean fit
    recovers the modal truth and the residual is the 1 % noise."""
    dg = diagnose(_accelerometers(scene))
    assert dg.consistent_with_noise and dg.effects == ()
    assert dg.nrmse_after == pytest.approx(NOISE, rel=0.15)
    assert dg.truth_error_after["frequency_rel_max"] < 0.01


def test_acceleration_delay_on_one_channel_is_not_taken_for_a_record_offset(scene):
    """A delayed accelerometer: its feed-through spike makes the residual broadband (the
    spectral noise floor reads 0.24 for 1 % noise) and a record-wide offset scores almost
    as well at first order (0.35 vs 0.33); both are fitted and the one-channel delay wins."""
    dg = diagnose(_accelerometers(scene, ["sensor_delay:q2:seconds=0.03"]))
    _check_found(dg, "sensor_delay", "q2", "seconds", 0.03)
    assert dg.consistent_with_noise


def test_first_order_hold_matches_a_finely_sampled_ramp_input():
    """FOH: the input linear between samples, checked against the ZOH response to the
    same ramps sampled 64x finer (whose own hold error is 1/64 of the coarse one)."""
    rng = np.random.default_rng(0)
    mm = ModalModel(np.array([30.0, 55.0]) ** 2, np.array([[0.6, 0.2], [0.2, 1.1]]),
                    rng.normal(size=(2, 2)), rng.normal(size=(1, 2)))
    n, dt, fine = 400, 0.01, 64
    u = rng.normal(size=(1, n, 1))
    t_fine = np.arange(n * fine) * dt / fine
    u_fine = np.interp(t_fine, np.arange(n) * dt, u[0, :, 0])[None, :, None]
    for quantity in ("displacement", "acceleration"):
        ref = simulate_model(mm, (), u_fine, dt / fine, quantity)[:, ::fine]
        scale = np.abs(ref).max()
        foh = simulate_model(mm, (), u, dt, quantity, hold="foh")
        zoh = simulate_model(mm, (), u, dt, quantity)
        assert np.abs(foh - ref)[:, :-1].max() < 5e-3 * scale
        assert np.abs(zoh - ref).max() > 0.1 * scale  # the hold matters at this step
        # the nonlinear (sub-stepped) path holds the input the same way
        cubic = (FittedEffect("cubic_stiffness", 0, {"k3": 0.0}),)
        np.testing.assert_allclose(simulate_model(mm, cubic, u, dt, quantity, hold="foh",
                                                  substeps=4), foh, atol=1e-9 * scale)


def _multisine_experiment(scene, period, periods, band_hz, dt, effects=(), noise=0.01,
                          seed=3):
    """Periodic random-phase multisine over ``band_hz`` (ZOH, accelerometers, exact),
    output noise ``noise`` of each channel's RMS, output-side effects applied."""
    from harness import effects as fx
    from harness.data.experiment import Experiment, Test
    from harness.simulation.mujoco_tests import exact_response

    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(period, dt)
    spec = np.where((f >= band_hz[0]) & (f <= band_hz[1]),
                    np.exp(2j * np.pi * rng.random(f.size)), 0)
    one = np.fft.irfft(spec, n=period)
    one /= np.std(one)
    u = np.tile(one, periods)[:, None]
    y = exact_response(scene, u, dt=dt, output_quantity="acceleration")
    t = np.arange(u.shape[0]) * dt
    y = fx.apply_at_logging(y[None], u[None], t, scene, [fx.parse_effect(e) for e in effects],
                            dt)[0]
    y = y + noise * np.std(y, axis=0) * rng.standard_normal(y.shape)
    test = Test(input=scene.input_names[0], excitation="arbitrary", t=t, u=u, y=y,
                topic="/test/0")
    return Experiment(dt=dt, inputs=scene.input_names, outputs=scene.output_names,
                      output_quantity="acceleration", collocated=scene.collocated_names,
                      tests=(test,))


MULTISINE = dict(period=1024, periods=4, band_hz=(0.01, 2.4), dt=0.2)


def test_periodic_multisine_clean_is_consistent_with_the_noise_over_periods(scene):
    """A multisine test (accelerometers, 1 % noise, 3 averaged periods): the frequency-domain
    start and the steady-state fit leave only the averaging noise, and the floor is the
    spread over periods (1 % / sqrt(3) of the band's share of the RMS)."""
    exp = _multisine_experiment(scene, **MULTISINE)
    per = Periodic(period=MULTISINE["period"], discard_periods=1,
                   band_hz=MULTISINE["band_hz"])
    dg = diagnose(exp, periodic=per, hold="zoh", order=6)
    assert dg.noise_test.startswith("F") and dg.ljung_box_p is None
    assert dg.consistent_with_noise, dg.as_dict()
    assert dg.effects == ()
    assert dg.nrmse_after <= 1.25 * dg.noise_floor
    assert 0.2 * NOISE / np.sqrt(3) < dg.noise_floor < 1.2 * NOISE / np.sqrt(3)


@pytest.mark.parametrize("hold", ["zoh", "foh"])
@pytest.mark.parametrize("quantity", ["displacement", "velocity", "acceleration"])
def test_frequency_response_is_the_simulated_periodic_steady_state(hold, quantity):
    """The frequency-domain start fits exactly the recursion the time-domain fit runs: the
    DFT of the simulated steady state over one period equals H(omega_k) U_k to 1e-9
    (residual terms included; the last period after 40 decay times)."""
    rng = np.random.default_rng(5)
    mm = ModalModel(np.array([2.0, 5.0]) ** 2, np.array([[0.3, 0.1], [0.1, 0.5]]),
                    rng.normal(size=(3, 2)), rng.normal(size=(1, 2)),
                    residual=rng.normal(size=(3, 1, 2)))
    period, dt, reps = 256, 0.1, 12
    one = rng.normal(size=(period, 1))
    y = simulate_model(mm, (), np.tile(one, (reps, 1))[None], dt, quantity, hold=hold)[0]
    last = y[-period:]
    # the record's last two samples see one-sided differences in the residual basis
    omega = 2 * np.pi * np.fft.rfftfreq(period, dt)
    H = frequency_response(mm, omega, dt, quantity, hold)
    Y_model = np.einsum("lpm,lm->lp", H, np.fft.rfft(one, axis=0))
    y_model = np.fft.irfft(Y_model, n=period, axis=0)
    np.testing.assert_allclose(last[:-2], y_model[:-2], atol=1e-9 * np.abs(last).max())


@pytest.mark.slow
@pytest.mark.parametrize("spec, kind, location, name, value", [
    ("cubic_stiffness:q2:k3=20", "cubic_stiffness", "q2", "k3", 20.0),
    ("quadratic_damping:q2:c2=1", "quadratic_damping", "q2", "c2", 1.0),
    ("coulomb_friction:q1:force=0.003", "coulomb_friction", "q1", "force", 0.003),
    ("coulomb_friction:q2:force=0.005", "coulomb_friction", "q2", "force", 0.005),
])
def test_structural_effect_is_found(scene, spec, kind, location, name, value):
    dg = diagnose(_experiment(scene, [spec]))
    _check_found(dg, kind, location, name, value)


@pytest.mark.slow
def test_two_effects_at_once_are_both_found(scene):
    dg = diagnose(_experiment(scene, ["sensor_bias:q1:offset=0.01",
                                      "sensor_delay:q2:seconds=0.03"]))
    found = {(e.kind, e.location) for e in dg.effects}
    assert {("sensor_bias", "q1"), ("sensor_delay", "q2")} <= found
    delay = next(e for e in dg.effects if e.kind == "sensor_delay")
    assert delay.parameters["seconds"] == pytest.approx(0.03, rel=0.2)


@pytest.mark.slow
def test_false_alarm_rate_over_20_seeds(scene):
    """Measured: 0 false alarms in 20 seeds (seeds 100..119, 1 % noise; Ljung-Box p-values
    spread over 0.01 .. 0.99, NRMSE / noise floor 0.97 .. 1.04)."""
    alarms = [s for s in range(100, 120) if diagnose(_experiment(scene, seed=s)).effects]
    assert len(alarms) <= 1, alarms


def test_one_test_is_held_out_on_its_later_part(scene):
    """One clean pulse test: refitted on its first 60 %, the rest is predicted at the noise
    floor, as the fitted part is (measured 0.0104 at a floor of 0.0098, in-sample 0.0101),
    scored with the test's own weights. Relative to the RMS of the later part alone (noise
    only there: the response has decayed) it read 1.0 whatever the model."""
    dg = diagnose(harness.simulate_experiment(scene, noise=NOISE, seed=1, amplitudes=(1.0,)))
    ho = dg.heldout
    assert ho["held_out"].startswith("samples 307-512 of the one test")
    assert ho["nrmse_before"] == pytest.approx(dg.noise_floor, rel=0.25)
    assert ho["nrmse_after"] == ho["nrmse_before"]  # nothing was added


def test_unmodeled_mode_is_found_at_its_frequency(scene):
    """A 2 Hz mode (zeta 1 %) seen only at q1, 10 % of its peak: the weakest in amplitude."""
    dg = diagnose(_experiment(scene, ["unmodeled_mode:q1:frequency_hz=2,damping_ratio=0.01,"
                                      "gain=0.1"]))
    _check_found(dg, "unmodeled_mode", "q1", "frequency_hz", 2.0)
    assert dg.effects[0].parameters["damping_ratio"] == pytest.approx(0.01, rel=0.2)
    assert dg.consistent_with_noise


def test_implicit_integrator_artifact_is_found(scene):
    """MuJoCo's implicit integrator at one step per sample: the simulator's own artifact."""
    dg = diagnose(_experiment(scene, ["implicit_integrator:substeps=1"]))
    _check_found(dg, "implicit_integrator", None, "substeps", 1.0)
    assert dg.consistent_with_noise
    # modelling the artifact removes most of the modal error it caused
    assert dg.truth_error_after["xi_rel"] < dg.truth_error_before["xi_rel"] / 5


def test_velocity_outputs_are_diagnosed_too(scene):
    """Velocity sensors: the same modal model read as phi_y q'; a bias on q3 is found."""
    exp = harness.simulate_experiment(scene, noise=NOISE, seed=4, amplitudes=AMPLITUDES,
                                      output_quantity="velocity",
                                      effects=["sensor_bias:q3:offset=0.002"])
    dg = diagnose(exp)
    _check_found(dg, "sensor_bias", "q3", "offset", 0.002)
    assert dg.consistent_with_noise


def test_a_failing_candidate_is_recorded_and_the_search_goes_on(scene, monkeypatch, capsys):
    """Two kinds added to the registry fail: one whose fit raises LinAlgError in every
    simulation (and scores best, so it is fitted first), one whose signature raises. The
    search records both in ``trials`` with their reasons, still finds the injected bias
    (the runner-up), and the library prints nothing; progress goes to the callback."""
    from dataclasses import dataclass

    from harness.effects import registry
    from harness.effects.base import Candidate, EffectKind

    @dataclass(frozen=True)
    class Singular(EffectKind):
        def output(self, y, u, t, dt, channel, params, quantity, hold):
            raise np.linalg.LinAlgError("Singular matrix")

        def signature(self, ctx, channel):
            return [Candidate(FittedEffect(self.name, None, {"x": 1.0}), 10.0, 1.0, "test")]

    @dataclass(frozen=True)
    class Broken(EffectKind):
        def signature(self, ctx, channel):
            raise FloatingPointError("overflow encountered in square")

    monkeypatch.setitem(registry.KINDS, "singular", Singular("singular", "output", {"x": 0.0}))
    monkeypatch.setitem(registry.KINDS, "broken", Broken("broken", "output", {}))
    lines: list[str] = []
    dg = diagnose(_experiment(scene, ["sensor_bias:q1:offset=0.01,drift=0.001"]),
                  progress=lines.append)
    assert [(e.kind, e.location) for e in dg.effects] == [("sensor_bias", "q1")]
    failed = {t["kind"]: t for t in dg.trials if "failure" in t}
    assert set(failed) == {"singular", "broken"}
    assert "LinAlgError" in failed["singular"]["failure"]
    assert "FloatingPointError" in failed["broken"]["failure"]
    assert not any(t["kept"] for t in failed.values())
    json.loads(dg.to_json())  # the failures serialize
    assert capsys.readouterr().out == ""
    assert any("fitting singular" in s and "score 10" in s for s in lines), lines
    assert any("candidate sensor_bias at q1: score" in s for s in lines), lines


def test_a_diverging_candidate_fit_is_capped_not_fatal(scene):
    """A trial model whose simulation overflows (a softening cubic spring of -1e12, the
    model's response blows up within the record) is reported as diverged with its reason,
    instead of a fit with a NaN SSE (what the unguarded fit returns) or an exception."""
    from harness.diagnosis import fit, initial_model, pulse_data
    from harness.diagnosis.search import guarded_fit

    exp = _experiment(scene)
    d = pulse_data(exp)
    f = fit(d, initial_model(exp, None))
    trial, why = guarded_fit(d, f, (FittedEffect("cubic_stiffness", 0, {"k3": -1e12}),),
                             linear="none")
    assert trial is None and "diverged" in why


def test_a_held_fit_moves_a_large_cubic_coefficient():
    """A stiff cubic spring at small displacements: k3 ~ 1e12 and dr/dk3 ~ 1e-12. The held
    fit (linear model fixed) recovers it from 30 % of its value: the solver's variables are
    the scaled ones (scipy's gtol test ignores x_scale and stopped it at its start)."""
    from harness.diagnosis import fit
    from harness.diagnosis.records import Data

    w = 2 * np.pi * 1.5
    mm = ModalModel(np.array([w * w]), np.array([[2 * 0.1 * w]]), np.ones((1, 1)),
                    np.ones((1, 1)))
    dt, k3 = 0.01, 3e12
    u = 3e-4 * np.random.default_rng(0).normal(size=(1, 1000, 1))
    y = simulate_model(mm, (FittedEffect("cubic_stiffness", 0, {"k3": k3}),), u, dt)
    lin = simulate_model(mm, (), u, dt)
    assert np.max(np.abs(y - lin)) > 0.1 * np.max(np.abs(y))  # the spring matters
    d = Data(u, y, dt, "displacement", 1 / np.sqrt(np.mean(y**2, axis=1, keepdims=True)),
             np.max(np.abs(u), axis=(1, 2)), {})
    f = fit(d, mm, (FittedEffect("cubic_stiffness", 0, {"k3": 0.3 * k3}),), linear="none")
    assert f.effects[0].parameters["k3"] == pytest.approx(k3, rel=1e-6)


def _relative_record(seed: int = 0, k3: float = 0.0, noise: float = 0.01):
    """Data of a 3-mode model (input collocated with output 0) under two random-force
    tests, with a cubic spring between outputs 0 and 2, simulated by the diagnosis model."""
    from harness.diagnosis.records import Data
    from harness.effects.base import RelativeEffect

    rng = np.random.default_rng(seed)
    w = 2 * np.pi * np.array([1.0, 2.3, 3.6])
    phi_y = np.array([[0.5, 0.4, 0.3], [0.6, -0.2, -0.5], [0.4, -0.6, 0.5]])
    mm = ModalModel(w**2, np.diag(2 * 0.03 * w), phi_y, phi_y[:1].copy())
    dt = 0.02
    u = rng.normal(size=(2, 1500, 1)) * np.array([1.0, 3.0])[:, None, None]
    truth = RelativeEffect("relative_cubic_stiffness", 0, {"k3": k3}, other=2)
    y = simulate_model(mm, (truth,), u, dt)
    y = y + noise * np.std(y, axis=1, keepdims=True) * rng.normal(size=y.shape)
    d = Data(u, y, dt, "displacement", 1 / np.sqrt(np.mean(y**2, axis=1, keepdims=True)),
             np.max(np.abs(u), axis=(1, 2)), {0: 0})
    return d, mm


def test_a_relative_spring_is_the_best_candidate_between_its_two_outputs_and_fits():
    """Scored on the linear fit's residual, the relative cubic spring between outputs 0
    and 2 ranks first (its pair named), every damping candidate has a physical sign, and
    its joint fit recovers k3."""
    from harness.diagnosis import fit, score_candidates

    d, mm = _relative_record(k3=0.0)
    disp = simulate_model(mm, (), d.u, d.dt)
    k3 = float(0.3 * np.min(mm.omega2) / np.mean((disp[..., 0] - disp[..., 2]) ** 2))
    d, mm = _relative_record(k3=k3)
    lin = fit(d, mm)
    cands, failed = score_candidates(d, lin)
    assert not failed
    best = cands[0].effect
    assert (best.kind, best.channel, best.other) == ("relative_cubic_stiffness", 0, 2), \
        [(c.effect.kind, c.effect.channel, c.explained) for c in cands[:5]]
    for c in cands:
        for name in ("c1", "c2"):
            assert c.effect.parameters.get(name, 0.0) >= 0.0, c
    joint = fit(d, lin.model, (best,))
    assert joint.effects[0].other == 2
    assert joint.effects[0].parameters["k3"] == pytest.approx(k3, rel=0.05)
    assert joint.sse < 0.2 * lin.sse


@pytest.mark.slow
def test_f16_full_record_names_the_softening_interface_spring_from_the_cli(tmp_path, capsys):
    """The F-16 whole record through the CLI (measured: 81 s on one core with the kernel):
    after the missing 6.6 Hz mode, the joint fit (frequencies and damping free) of the cubic
    spring at the payload (Acceleration3) is kept, softening, removing 69 % of the remaining
    residual energy (the held fit alone: 2 %)."""
    from harness.cli import main
    from harness.studies import measured as ms

    exp = ms.f16_import(ms.data_path("f16"))
    path, out = tmp_path / "f16.mcap", tmp_path / "d.json"
    harness.write_experiment(path, exp)
    assert main(["diagnose", str(path), "--period", "8192", "--band", "2,15",
                 "--markov-dt", "0.02", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    kinds = [(e["kind"], e["location"]) for e in doc["effects"]]
    assert kinds[0][0] == "unmodeled_mode" and kinds[0][1] is not None
    cubic = next(e for e in doc["effects"] if e["kind"] == "cubic_stiffness")
    assert cubic["location"] == "Acceleration3" and cubic["parameters"]["k3"] < 0
    assert 1 - (cubic["nrmse_after"] / cubic["nrmse_before"]) ** 2 > 0.5
    # a credible std (measured 1.8 %; a profile over k3 gives 4.9e8-5.1e8 for 5.2e8), not
    # the 1.5 that the pseudo-inverse of J^T J gave
    assert 0.005 < cubic["parameters_std"]["k3"] / abs(cubic["parameters"]["k3"]) < 0.1
    assert any(t.get("joint") and t["kept"] for t in doc["trials"])
    assert "cubic_stiffness at Acceleration3" in capsys.readouterr().out


@pytest.mark.slow
def test_a_long_random_force_record_is_diagnosed_with_the_kernel():
    """40,600 samples of a one-DOF oscillator under white random force with a cubic spring
    (benchmark record (b); measured: 7.3 s with the kernel, ~12 min estimated with the
    Python loop): the spring is found at its channel, k3 within 0.1 % (measured 1e-5), the
    residual at the noise floor in and out of sample. Fitted on the whole record at once,
    the joint fit stalled at NRMSE 0.39 with k3 7 % high (the phase drifts over 400
    periods): the fit now continues from prefixes of the record."""
    from benchmarks.bench_diagnosis import case_b, random_record

    exp = random_record()
    k3 = case_b()[4][0].parameters["k3"]
    dg = diagnose(exp)
    first = dg.effects[0]
    assert (first.kind, first.location) == ("cubic_stiffness", "x")
    assert first.parameters["k3"] == pytest.approx(k3, rel=1e-3)
    assert dg.consistent_with_noise and dg.nrmse_after <= 1.25 * dg.noise_floor
    assert dg.heldout["nrmse_after"] <= 1.25 * dg.noise_floor


@pytest.mark.slow
def test_one_pulse_test_with_a_sensor_bias_is_diagnosed(scene):
    """One amplitude only (the CLI's default): the linear fit alone bends the 0.75 Hz mode
    into a 0.11 Hz one with damping ratio ~1000 to absorb the offset (measured), so the
    search starts from the identified model, and the bias is found (measured: offset
    0.001992 of 0.002, NRMSE after 0.0100 at a floor of 0.0098; 13 s). Before, an "extra
    mode" at 0.749 Hz (the bent mode come back) was reported instead."""
    exp = harness.simulate_experiment(scene, noise=NOISE, seed=1, amplitudes=(1.0,),
                                      effects=["sensor_bias:q3:offset=0.002"])
    dg = diagnose(exp)
    assert any("starts from the identified model" in n for n in dg.notes)
    _check_found(dg, "sensor_bias", "q3", "offset", 0.002)
    assert np.all(np.array(model_dict(dg.model_after)["damping_ratio"]) < 0.5)
