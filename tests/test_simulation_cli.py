"""The ``scenes`` and ``simulate`` verbs (driven through their own argparse wiring)."""

from __future__ import annotations

import argparse
import importlib

import pytest

import harness
from harness.cli import UserError


def run_verb(verb: str, argv: list[str]) -> int:
    module = importlib.import_module(f"harness.cli.{verb}")
    assert isinstance(module.HELP, str) and module.HELP
    parser = argparse.ArgumentParser(prog=f"modal-harness {verb}")
    module.add_arguments(parser)
    return module.run(parser.parse_args(argv))


def test_scenes_lists_sizes_and_mpc(capsys):
    assert run_verb("scenes", []) == 0
    out = capsys.readouterr().out
    line = out[out.index("planar_truss_36dof:"):]
    assert "36 DOF, 2 input(s)" in line and "18 sensors" in line
    mpc_min = float(line.split("min MPC ")[1].split(",")[0])
    n_low = int(line.split("MPC<0.9: ")[1].split(",")[0])
    assert mpc_min < 0.7 and n_low >= 4
    for name in ("spring_mass_3dof", "chain", "random"):
        assert f"{name}:" in out


def test_simulate_writes_a_readable_file(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    argv = ["spring_mass_3dof", "--noise", "0.02", "--seed", "0", "--out", str(out),
            "--amplitude", "1", "--amplitude", "2"]
    assert run_verb("simulate", argv) == 0
    captured = capsys.readouterr()
    assert "simulating" in captured.err  # progress goes to stderr
    exp = harness.read_experiment(out)
    assert exp.scene == "spring_mass_3dof" and len(exp.tests) == 2
    assert exp.truth.noise["measurement_rms_fraction"] == 0.02


def test_simulate_bad_input_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="unknown scene 'bridge'; choose one of"):
        run_verb("simulate", ["bridge", "--out", str(tmp_path / "x.mcap")])
    with pytest.raises(UserError, match="--out must name a .mcap file"):
        run_verb("simulate", ["chain", "--out", str(tmp_path / "x.csv")])
    with pytest.raises(ValueError, match="noise must be a non-negative"):
        run_verb("simulate", ["chain", "--noise", "-1", "--out", str(tmp_path / "x.mcap")])
