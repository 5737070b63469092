"""Impulse (hammer) records from lab files, diagnosed end to end as a user would (issue 14,
item 5): a simulated pulse test written as a lab file (pre-trigger samples, the force with
its own noise, outputs in mm, 1 % noise), ``import csv|uff --excitation pulse`` -> MCAP ->
``diagnose --json``. An undeclared effect is found at its channel, in SI units; a clean
record is consistent with its noise."""

from __future__ import annotations

import json

import numpy as np
import pytest

import harness
import scenes
from harness.cli import main

PRE = 16  # pre-trigger samples before the hit
OUTPUTS = ("q1_mm", "q2_mm", "q3_mm")


def _record(effects=(), amplitude=1.0, seed=1, bias=0.0, noise=0.01, hit=(1.0,)):
    """(t, force, outputs in m) of one 3-DOF hammer test as a lab system logs it: the
    response with ``noise`` of each channel's RMS, ``bias`` (m) on q1 from the first
    sample, and force-sensor noise of 0.1 % of the peak. ``hit``: the force's shape over
    its samples (a clean record only: the response is the pulse response superposed)."""
    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.0, seed=seed,
                                      amplitudes=(amplitude,), effects=list(effects))
    test = exp.tests[0]
    n = test.y.shape[0]

    def spread(x):
        return sum(w * np.vstack([np.zeros((k, x.shape[1])), x[: n - k]])
                   for k, w in enumerate(hit))

    rng = np.random.default_rng(seed)
    u = np.vstack([np.zeros((PRE, 1)), spread(test.u)])
    y = np.vstack([np.zeros((PRE, 3)), spread(test.y)])
    y = y + noise * np.sqrt(np.mean(y[PRE:] ** 2, axis=0)) * rng.standard_normal(y.shape)
    y[:, 0] += bias
    u = u + 1e-3 * amplitude * rng.standard_normal(u.shape)
    return np.arange(y.shape[0]) * exp.dt, u[:, 0], y


def _write_csv(path, t, u, y):
    rows = ["time_s,hammer_N," + ",".join(OUTPUTS)]
    rows += [",".join(f"{v:.9g}" for v in (t[k], u[k], *(1e3 * y[k]))) for k in range(t.size)]
    path.write_text("\n".join(rows) + "\n")
    return path


def _write_uff(path, t, u, y):
    import pyuff

    f = pyuff.UFF(str(path))
    for node, data in ((1, u), (2, 1e3 * y[:, 0]), (3, 1e3 * y[:, 1]), (4, 1e3 * y[:, 2])):
        f.write_sets(pyuff.prepare_58(
            func_type=1, rsp_node=node, rsp_dir=1, ref_node=1, ref_dir=1,
            data=np.asarray(data, float), x=t, id1=f"time {node}", abscissa_spacing=1,
            abscissa_spec_data_type=17, ordinate_spec_data_type=12,
            orddenom_spec_data_type=13), mode="add")
    return path


def _diagnose(src, tmp_path, fmt="csv", samples=512):
    """``import FMT SRC --excitation pulse`` then ``diagnose --json``: the JSON document."""
    mcap, out = tmp_path / "hammer.mcap", tmp_path / "d.json"
    cols = (["--inputs", "hammer_N", "--outputs", ",".join(OUTPUTS), "--time", "time_s",
             "--collocated", "hammer_N=q2_mm"] if fmt == "csv" else
            ["--inputs", "1+X", "--outputs", "2+X,3+X,4+X", "--collocated", "1+X=3+X"])
    assert main(["import", fmt, str(src), *cols, "--quantity", "displacement", "--units",
                 "N,mm", "--excitation", "pulse", "--out", str(mcap)]) == 0
    exp = harness.read_experiment(mcap)
    # cut at the hit, the hit taken as a one-sample pulse of its impulse, in SI
    assert [t.excitation for t in exp.tests] == ["pulse"]
    assert exp.tests[0].u.shape[0] == samples
    assert main(["diagnose", str(mcap), "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_a_sensor_bias_in_a_lab_impulse_csv_is_found_in_si_units(tmp_path):
    doc = _diagnose(_write_csv(tmp_path / "hammer.csv", *_record(bias=0.01)), tmp_path)
    e = doc["effects"][0]
    assert (e["kind"], e["location"]) == ("sensor_bias", "q1_mm")
    # the file's mm became m at import: the offset is in m
    assert e["parameters"]["offset"] == pytest.approx(0.01, rel=0.02)
    assert len(doc["effects"]) == 1
    assert doc["consistent_with_noise"]
    assert doc["nrmse_after"] <= 1.25 * doc["noise_floor"]
    # one test: refitted on its first 60 %, scored on the rest with the test's own
    # weights; the bias is there too (measured: 0.53 -> 0.0088 at a floor of 0.0082;
    # relative to the RMS of that part alone it read 1.0 -> 0.82)
    ho = doc["heldout"]
    assert "of the one test" in ho["held_out"]
    assert ho["nrmse_after"] <= 1.25 * doc["noise_floor"]
    assert ho["nrmse_before"] > 10 * ho["nrmse_after"]


@pytest.mark.parametrize("seed", [1, 2])
def test_a_clean_lab_impulse_csv_is_consistent_with_noise(tmp_path, seed, capsys):
    doc = _diagnose(_write_csv(tmp_path / "hammer.csv", *_record(seed=seed)), tmp_path)
    assert doc["effects"] == []
    assert doc["consistent_with_noise"]
    assert doc["noise_floor"] == pytest.approx(0.01, rel=0.15)
    # the later 40 % of the one test is predicted at the noise floor, as the fitted part is
    # (scored relative to the RMS of that decayed part alone, it read 1.0: noise only)
    ho = doc["heldout"]
    assert ho["nrmse_after"] == ho["nrmse_before"]
    assert ho["nrmse_before"] == pytest.approx(doc["noise_floor"], rel=0.25)
    assert "NRMSE on held-out data (samples" in capsys.readouterr().out


def test_a_three_sample_hit_is_a_pulse_at_its_centre_not_a_delay(tmp_path):
    """A hit over 3 samples (1/4, 1/2, 1/4): the pulse is put at its middle sample. Put at
    its first sample (before), the clean record got a record-wide sample offset of 0.092 s
    (about one sample, 0.1 s) as an effect."""
    doc = _diagnose(_write_csv(tmp_path / "hammer.csv", *_record(hit=(0.25, 0.5, 0.25))),
                    tmp_path, samples=511)
    assert doc["effects"] == []
    assert doc["consistent_with_noise"]


def test_a_hit_is_placed_at_its_impulse_centre():
    from harness.data.lab_import import pulse_test_from_record

    u = np.zeros((200, 1))
    u[10:14, 0] = [1.0, 3.0, 3.0, 1.0]  # centre 11.5: half-way rounds to the earlier sample
    y = np.arange(200.0)[:, None]
    pulse, y_cut, note = pulse_test_from_record(u, y, ["F"])
    assert pulse[0, 0] == 8.0 and np.count_nonzero(pulse) == 1
    assert y_cut[0, 0] == 11.0 and "centred at 11.5" in note
    u[10:14, 0] = [1.0, 3.0, 4.0, 0.0]  # centre 11.375
    assert pulse_test_from_record(u, y, ["F"])[1][0, 0] == 11.0
    u[10:14, 0] = [0.0, 1.0, 0.0, 0.0]  # one sample: unchanged
    assert pulse_test_from_record(u, y, ["F"])[1][0, 0] == 11.0


@pytest.mark.slow
def test_a_cubic_spring_in_a_lab_impulse_uff_is_found_at_its_dof(tmp_path):
    """One hit of 3 N (the cubic term needs the amplitude), UFF 58 time records in mm."""
    rec = _record(["cubic_stiffness:q2:k3=20"], amplitude=3.0)
    doc = _diagnose(_write_uff(tmp_path / "hammer.uff", *rec), tmp_path, fmt="uff")
    e = doc["effects"][0]
    assert (e["kind"], e["location"]) == ("cubic_stiffness", "3+X")
    # k3 in N/m^3 (the scene's units); one test of one amplitude: 18.2 measured, 9 % low
    assert e["parameters"]["k3"] == pytest.approx(20.0, rel=0.1)
    assert doc["consistent_with_noise"]
