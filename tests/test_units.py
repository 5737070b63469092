"""Units of u and y (issue 13, "Units"): optional experiment-record keys, format v1 kept,
recorded by simulations and by import, shown above the modal tables and on figure axes."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from mcap.reader import make_reader

import harness
import scenes
from harness.cli import main
from harness.data.experiment import SI_OUTPUT_UNITS, ExperimentError
from harness.pipeline.run_job import data_units_line, modal_table
from harness.simulation.mujoco_tests import simulate_experiment
from tests.test_import import _csv_args, _write_csv
from tests.test_mcap_io import write_by_hand


def _meta(path) -> dict:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


@pytest.fixture(scope="module")
def small_exp():
    return simulate_experiment(scenes.load("spring_mass_3dof"), n_samples=64, method="exact")


@pytest.mark.parametrize("quantity", sorted(SI_OUTPUT_UNITS))
def test_simulation_records_si_units_by_output_quantity(tmp_path, quantity):
    exp = simulate_experiment(scenes.load("spring_mass_3dof"), n_samples=32, method="exact",
                              output_quantity=quantity)
    assert (exp.input_units, exp.output_units) == (
        "N", {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}[quantity])
    path = harness.write_experiment(tmp_path / "u.mcap", exp)
    meta = _meta(path)["modal_harness/experiment"]
    assert (meta["input_units"], meta["output_units"]) == (exp.input_units, exp.output_units)
    assert meta["format_version"] == "1"
    back = harness.read_experiment(path)
    assert (back.input_units, back.output_units) == (exp.input_units, exp.output_units)


@pytest.mark.parametrize("units", [("kN", "mm"), ("lbf", "in/s"), (None, "g"), ("N", None)])
def test_units_round_trip_and_are_written_only_when_known(tmp_path, small_exp, units):
    exp = replace(small_exp, input_units=units[0], output_units=units[1])
    path = harness.write_experiment(tmp_path / "u.mcap", exp, format_version="1")
    meta = _meta(path)["modal_harness/experiment"]
    for key, value in zip(("input_units", "output_units"), units, strict=True):
        assert meta.get(key) == value  # absent when None
    back = harness.read_experiment(path)
    assert (back.input_units, back.output_units) == units
    # the digest covers them: the data are unchanged by the keys
    np.testing.assert_array_equal(back.tests[0].y, exp.tests[0].y)


def test_old_file_without_units_reads_as_before(tmp_path):
    exp = harness.read_experiment(write_by_hand(tmp_path / "old.mcap"))
    assert exp.input_units is None and exp.output_units is None
    assert "not recorded" in data_units_line(exp)


def test_a_reader_that_ignores_unknown_keys_still_reads_a_file_with_units(tmp_path):
    # a hand-written file (the doc's recipe) with the units keys and one key no reader knows
    meta = {"format_version": "1", "dt": "0.01", "inputs": '["f1"]', "outputs": '["q1", "q2"]',
            "output_quantity": "velocity", "collocated": "{}",
            "tests": json.dumps([{"topic": "/test/0", "input": "f1", "excitation": "pulse"}]),
            "input_units": "N", "output_units": "m/s", "a_future_key": "x"}
    exp = harness.read_experiment(write_by_hand(tmp_path / "new.mcap", meta=meta))
    assert (exp.input_units, exp.output_units) == ("N", "m/s")


@pytest.mark.parametrize("bad", ["", "  ", 3])
def test_empty_units_are_refused(small_exp, bad):
    with pytest.raises(ExperimentError, match="output_units must be a non-empty unit name"):
        replace(small_exp, output_units=bad)


def test_import_records_the_si_units_after_scaling(tmp_path):
    src = _write_csv(tmp_path / "lab.csv")
    out = tmp_path / "x.mcap"
    assert main(_csv_args(src, out, "--fs", "400", "--input-units", "kN",
                          "--output-units", "g")) == 0
    exp = harness.read_experiment(out)
    # the file said kN and g; the numbers are stored in N and m/s^2, and so are the units
    assert (exp.input_units, exp.output_units) == ("N", "m/s^2")
    np.testing.assert_allclose(exp.tests[0].u[0, 0], 0.5e3)


def test_modal_tables_carry_units(small_exp, tmp_path, capsys):
    path = harness.write_experiment(tmp_path / "d.mcap", small_exp)
    assert main(["identify", str(path), "--out", str(tmp_path / "id")]) == 0
    printed = capsys.readouterr().out
    assert "units: u [N], y [m] (displacement)" in printed
    assert "[Hz]" in printed.splitlines()[3]  # the identify table's unit row
    assert "units: u [N], y [m]" in (tmp_path / "id" / "report.md").read_text()
    result = harness.run("spring_mass_3dof", figures=False)
    lines = modal_table(result.scores, result.experiment).splitlines()
    assert lines[0] == "units: u [N], y [m] (displacement)"
    assert lines[1].split()[:3] == ["mode", "f", "exact"]
    assert lines[2].split()[:4] == ["[Hz]", "[Hz]", "[Hz]", "[-]"]
    # without the experiment, the table is what it was, plus the unit row
    assert modal_table(result.scores).splitlines()[1] == lines[2]
