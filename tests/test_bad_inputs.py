"""Every bad input and fault of docs/bad-inputs.md: what the user sees, and that nothing was
written or half-written. One row of the table per case id (``BI-nn``).

CLI cases run ``harness.cli.main`` in-process on tiny records (the 3-DOF scene, 200
samples) and check: the exit code, one line on stderr naming the problem (no traceback,
no numpy scalar repr), and the files in the folder before and after.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from systems import paper_system

import harness
import identification as idn
import scenes
from harness.cli import main
from identification.modal_refinement import refine_modes

TINY = ["spring_mass_3dof", "--samples", "200"]


def cli(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse: usage errors exit 2 by itself
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


def assert_clear(err: str, *fragments: str) -> None:
    assert "Traceback" not in err and "np.float64" not in err, err
    lines = [ln for ln in err.splitlines() if "error" in ln]
    assert len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], (f, err)


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> Path:
    """A 200-sample exact pulse test of the 3-DOF scene, with its truth."""
    path = tmp_path_factory.mktemp("rec") / "s3.mcap"
    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), n_samples=200,
                                      method="exact")
    harness.write_experiment(path, exp)
    return path


@pytest.fixture()
def read_only(tmp_path) -> Path:
    """A folder nobody can create files in (mode 555; as root also immutable)."""
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    if os.geteuid() == 0:
        if subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode != 0:
            d.chmod(0o755)
            pytest.skip("running as root without chattr: cannot make a read-only folder")
    yield d
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", str(d)], capture_output=True)
    d.chmod(0o755)


# ------------------------------------------------------------------ CLI: refused, exit 2

CLI_USAGE = [
    # id, argv (OUT = tmp_path / "x.mcap", DIR = tmp_path / "R"), message fragments
    ("BI-01", ["simulate", "bridge", "--out", "OUT"], ["unknown scene 'bridge'"]),
    ("BI-02", ["simulate", *TINY, "--dt", "10", "--out", "OUT"], ["unstable", "substeps"]),
    ("BI-03", ["simulate", *TINY, "--dt", "0", "--out", "OUT"], ["--dt must be a positive"]),
    ("BI-04", ["simulate", *TINY, "--dt", "nan", "--out", "OUT"], ["--dt must be a positive"]),
    ("BI-05", ["simulate", *TINY, "--seed", "-1", "--out", "OUT"], ["--seed", "non-negative"]),
    ("BI-06", ["simulate", *TINY, "--out", "DIR/x.txt"], ["--out must name a .mcap"]),
    ("BI-07", ["simulate", "chain:n=abc", "--out", "OUT"], ["n must be an integer, got 'abc'"]),
    ("BI-08", ["simulate", "chain:n", "--out", "OUT"], ["expected name:key=value"]),
    ("BI-09", ["simulate", "chain:foo=1", "--out", "OUT"], ["foo"]),
    ("BI-10", ["simulate", "spring_mass_3dof", "--samples", "1", "--out", "OUT"],
     ["n_samples >= 2"]),
    ("BI-11", ["simulate", *TINY, "--noise", "-0.1", "--out", "OUT"], ["noise"]),
    ("BI-12", ["simulate", *TINY, "--amplitude", "0", "--out", "OUT"], ["non-zero"]),
    ("BI-13", ["simulate", *TINY, "--effect", "bogus:q1", "--out", "OUT"],
     ["unknown effect kind"]),
    ("BI-14", ["simulate", *TINY, "--integrator", "bogus", "--out", "OUT"], ["invalid choice"]),
    ("BI-15", ["run", "spring_mass_3dof", "--order", "1000", "--out", "DIR"], ["at most"]),
    ("BI-16", ["run", "spring_mass_3dof", "--sensors", "abc", "--out", "DIR"],
     ["neither an index nor an output name"]),
    ("BI-17", ["run", "spring_mass_3dof", "--subset", "0", "--out", "DIR"], ["--subset"]),
    ("BI-18", ["run", "spring_mass_3dof", "--seed", "-1", "--out", "DIR"], ["--seed"]),
    ("BI-19", ["run", "chain:n=abc", "--out", "DIR"], ["n must be an integer"]),
    ("BI-20", ["identify", "DIR/none.mcap", "--out", "DIR"], ["no such file"]),
    ("BI-21", ["identify", "TEXT", "--out", "DIR"], ["cannot read MCAP"]),
    ("BI-22", ["identify", "REC", "--order", "3", "--out", "DIR"], ["--order", "even"]),
    ("BI-23", ["diagnose", "REC", "--max-effects", "-1"], ["--max-effects"]),
    ("BI-24", ["diagnose", "REC", "--order", "3"], ["--order", "even"]),
    ("BI-25", ["import", "csv", "CSV", "--inputs", "F", "--outputs", "x1", "--quantity",
               "displacement", "--units", "N,m", "--fs", "0", "--out", "OUT"],
     ["--fs must be a positive"]),
    ("BI-26", ["import", "csv", "CSV_LONG", "--inputs", "F", "--outputs", "x1,x2,x3",
               "--quantity", "displacement", "--units", "N,m", "--fs", "10",
               "--excitation", "pulse", "--out", "OUT"], ["not an impulse"]),
    ("BI-27", ["import", "csv", "CSV_ZERO", "--inputs", "F", "--outputs", "x1,x2,x3",
               "--quantity", "displacement", "--units", "N,m", "--fs", "10",
               "--excitation", "pulse", "--out", "OUT"], ["zero throughout"]),
    ("BI-28", ["identify", "TRUNC", "--out", "DIR"], ["truncated or corrupted"]),
    ("BI-51", ["sweep", "chain:n=abc", "--trials", "1", "--out", "DIR"],
     ["n must be an integer, got 'abc'"]),
    ("BI-52", ["sweep", "chain:foo=1", "--trials", "1", "--out", "DIR"], ["foo"]),
    ("BI-54", ["table1", "chain:n=3", "--out", "DIR"], ["without keywords", "'chain'"]),
    ("BI-55", ["table1", "bridge", "--out", "DIR"], ["unknown scene 'bridge'"]),
    ("BI-59", ["run", "spring_mass_3dof", "--refine", "mle", "--out", "DIR"],
     ["invalid choice: 'mle'"]),
]


def _csv(path: Path, force: np.ndarray) -> Path:
    rows = ["F,x1,x2,x3"] + [f"{float(f)!r},{0.1 * k},{0.2 * k},{0.3 * k}"
                             for k, f in enumerate(force)]
    path.write_text("\n".join(rows) + "\n")
    return path


def _substitute(argv, tmp_path: Path, record: Path) -> list[str]:
    long_force = np.sin(np.arange(100) * 0.3)
    subs = {"OUT": str(tmp_path / "x.mcap"), "REC": str(record)}
    out = []
    for a in argv:
        if a == "TEXT":
            (tmp_path / "text.mcap").write_text("not an MCAP file\n")
            a = str(tmp_path / "text.mcap")
        elif a == "TRUNC":
            (tmp_path / "trunc.mcap").write_bytes(record.read_bytes()[:3000])
            a = str(tmp_path / "trunc.mcap")
        elif a == "CSV":
            a = str(_csv(tmp_path / "a.csv", np.r_[1.0, np.zeros(99)]))
        elif a == "CSV_LONG":
            a = str(_csv(tmp_path / "long.csv", long_force))
        elif a == "CSV_ZERO":
            a = str(_csv(tmp_path / "zero.csv", np.zeros(100)))
        out.append(subs.get(a, a.replace("DIR", str(tmp_path / "R"))))
    return out


@pytest.mark.parametrize("case, argv, fragments", CLI_USAGE, ids=[c[0] for c in CLI_USAGE])
def test_cli_refuses_with_one_line_and_writes_nothing(case, argv, fragments, tmp_path,
                                                      record, capsys):
    argv = _substitute(argv, tmp_path, record)
    before = files(tmp_path)
    rc, out, err = cli(argv, capsys)
    assert rc == 2, (rc, err)
    if "invalid choice" in fragments:  # argparse's own usage message (2 lines)
        assert "Traceback" not in err and "invalid choice" in err
    else:
        assert_clear(err, *fragments)
    assert files(tmp_path) == before, "a refused command wrote something"


@pytest.mark.parametrize("verb", [
    ["simulate", *TINY, "--out", "RO/x.mcap"],
    ["run", "spring_mass_3dof", "--out", "RO/R"],
    ["identify", "REC", "--out", "RO/R"],
    ["diagnose", "REC", "--json", "RO/d.json"],
    ["import", "csv", "CSV", "--inputs", "F", "--outputs", "x1", "--quantity", "displacement",
     "--units", "N,m", "--fs", "10", "--out", "RO/x.mcap"],
], ids=["BI-29-simulate", "BI-29-run", "BI-29-identify", "BI-29-diagnose", "BI-29-import"])
def test_read_only_output_is_refused_before_computing(verb, read_only, tmp_path, record,
                                                      capsys):
    argv = [a.replace("RO", str(read_only)) for a in _substitute(verb, tmp_path, record)]
    rc, out, err = cli(argv, capsys)
    assert rc == 2
    assert_clear(err, "cannot write to", "writable folder")
    assert "simulating" not in err and "[1/4]" not in err  # refused before any stage
    assert not any(read_only.iterdir())


# ---------------------------------------------------------- CLI: wrong results now fixed

def test_BI_30_failed_correction_is_a_nonzero_exit_with_one_line(tmp_path, capsys):
    rc, out, err = cli(["run", "spring_mass_3dof", "--sensors", "7", "--out", tmp_path / "R"],
                       capsys)
    assert rc == 1
    assert_clear(err, "correction failed", "out of range")


def test_BI_31_unseeded_simulation_records_its_seed_and_reproduces(tmp_path, capsys):
    rc, _, err = cli(["simulate", *TINY, "--noise", "0.01", "--out", tmp_path / "a.mcap"],
                     capsys)
    assert rc == 0
    a = harness.read_experiment(tmp_path / "a.mcap")
    seed = a.truth.noise["seed"]
    assert isinstance(seed, int) and f"--seed {seed}" in err
    cli(["simulate", *TINY, "--noise", "0.01", "--seed", seed, "--out", tmp_path / "b.mcap"],
        capsys)
    b = harness.read_experiment(tmp_path / "b.mcap")
    assert np.array_equal(a.tests[0].y, b.tests[0].y)


def test_BI_32_unstable_simulation_in_the_library_is_an_error():
    with pytest.raises(ValueError, match="unstable"):
        harness.simulate_experiment(scenes.load("spring_mass_3dof"), dt=10.0, n_samples=50)


def test_BI_33_lab_impulse_data_are_identified(tmp_path, capsys):
    """A hammer-like record (zeros, then a 1-sample hit of 2 N at sample 7) imported with
    --excitation pulse identifies the 3-DOF truth's undamped frequencies to 1e-3."""
    from harness.simulation.mujoco_tests import exact_response

    sc = scenes.load("spring_mass_3dof")
    u = np.zeros((300, 1))
    u[7, 0] = 2.0
    y = exact_response(sc, u, dt=0.1)
    rows = ["F,x1,x2,x3"] + [",".join(repr(float(v)) for v in (u[k, 0], *y[k]))
                             for k in range(300)]
    (tmp_path / "hammer.csv").write_text("\n".join(rows) + "\n")
    rc, _, err = cli(["import", "csv", tmp_path / "hammer.csv", "--inputs", "F", "--outputs",
                      "x1,x2,x3", "--quantity", "displacement", "--units", "N,m", "--fs", "10",
                      "--collocated", "F=x2", "--excitation", "pulse",
                      "--out", tmp_path / "h.mcap"], capsys)
    assert rc == 0, err
    exp = harness.read_experiment(tmp_path / "h.mcap")
    assert exp.tests[0].excitation == "pulse" and exp.tests[0].u[0, 0] == 2.0
    rc, out, err = cli(["identify", tmp_path / "h.mcap", "--out", tmp_path / "id"], capsys)
    assert rc == 0, err
    import json

    s = json.loads((tmp_path / "id" / "identification.json").read_text())
    f_n = sorted(m["freq_undamped_hz"]["corrected"] for m in s["modes"])
    want = np.sqrt(sc.truth().omega2) / (2 * np.pi)
    assert np.allclose(f_n, want, rtol=1e-3)
    assert {"report.md", "modes.csv", "figures/stabilization.png"} <= files(tmp_path / "id")
    assert "[Hz]" in out


# ----------------------------------------------------------------------- console habits

def test_BI_34_scenes_verbose_into_a_closed_pipe_ends_quietly():
    cmd = (f"{sys.executable} -m harness.cli scenes --verbose | head -1")
    r = subprocess.run(["bash", "-c", f"set -o pipefail; {cmd}"], capture_output=True,
                       text=True, cwd=Path(__file__).parent.parent, timeout=120)
    assert "BrokenPipeError" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert r.stdout.startswith("spring_mass_3dof")


def test_BI_35_version_and_defaults_in_help(capsys):
    rc, out, _ = cli(["--version"], capsys)
    assert rc == 0 and out.startswith("modal-harness ")
    rc, out, _ = cli(["simulate", "--help"], capsys)
    assert "(default: RK4)" in out and "(default: 0.0)" in out


def test_BI_36_scenes_verbose_names_both_frequencies(capsys):
    rc, out, _ = cli(["scenes", "--verbose"], capsys)
    line = next(ln for ln in out.splitlines() if "mode  1:" in ln)
    assert "|lambda|/2pi" in line and "f_n" in line
    # the 3-DOF scene's first mode: f_n is what 'run' prints as 'f exact' (0.2193 Hz)
    assert "0.2193" in line


def test_BI_37_numpy_scalars_are_printed_as_numbers(capsys, monkeypatch):
    import harness.cli.scenes as verb

    def boom(args):
        raise ValueError(f"value {np.float64(0.5)!r} and {np.int64(3)!r}")

    monkeypatch.setattr(verb, "run", boom)
    rc, _, err = cli(["scenes"], capsys)
    assert rc == 2 and "value 0.5 and 3" in err and "np." not in err


# ---------------------------------------------------------------- library: clear errors

P = paper_system()
MARKOV = P.markov(0.1, 200)
R = idn.era(MARKOV, dt=0.1, order=6)

LIBRARY = [
    ("BI-38", lambda: idn.era(MARKOV + 1e-3j, dt=0.1), "is complex"),
    ("BI-39", lambda: idn.era(MARKOV, dt=0.1, order=True), "positive integer, got True"),
    ("BI-40", lambda: idn.era(MARKOV, dt=0.1, order=2.0), "positive integer"),
    ("BI-41", lambda: idn.era(np.where(np.arange(200)[:, None, None] == 5, np.nan, MARKOV),
                              dt=0.1), "NaN/inf"),
    ("BI-42", lambda: idn.era(MARKOV[:2], dt=0.1), "at least 3"),
    ("BI-43", lambda: idn.era(np.zeros_like(MARKOV), dt=0.1), "all zeros"),
    ("BI-44", lambda: idn.era(MARKOV, dt=0.0), "dt must be a positive"),
    ("BI-45", lambda: idn.cbsi(R, collocated={0: 0}), "do not look collocated"),
    ("BI-46", lambda: idn.cbsi(R, collocated={}), "at least one collocated"),
    ("BI-47", lambda: idn.cbsi(R, collocated={0: 5}), "out of range"),
    ("BI-48", lambda: idn.DiscreteRealization.from_statespace(
        P.continuous().to_statespace()), "sampling interval"),
    ("BI-49", lambda: scenes.load("chain", n="abc"), "n must be an integer"),
    ("BI-50", lambda: idn.markov_from_statespace(R.to_statespace(), 0), "positive integer"),
    ("BI-60", lambda: refine_modes(MARKOV, 0.1, idn.complex_modes_discrete(R), [0.5], MARKOV,
                                   np.ones((3, 1))), "refine must hold integers, got [0.5]"),
    ("BI-61", lambda: refine_modes(MARKOV, 0.1, R, [0], MARKOV, np.ones((3, 1))),
     "modes must be ComplexModes, got EraResult"),
    ("BI-62", lambda: refine_modes(MARKOV, 0.1, idn.complex_modes_discrete(R), [0], MARKOV,
                                   -np.ones((3, 1))), "noise_std must be positive, got -1"),
]


@pytest.mark.parametrize("case, call, fragment", LIBRARY, ids=[c[0] for c in LIBRARY])
def test_library_refuses_with_a_clear_error(case, call, fragment):
    with pytest.raises(ValueError, match=None) as info:
        call()
    assert fragment in str(info.value)
    assert "np.float64" not in str(info.value)


def test_BI_45_the_true_collocated_pair_still_passes():
    """The collocation check refuses {0: 0} (force at q2, sensor at q1) and keeps {0: 1}."""
    cb = idn.cbsi(R, collocated={0: 1})
    assert cb.n_modes == 3


# ------------------------------------------------- sweep specs, table1 help, progress lines

def test_BI_53_sweep_takes_a_scene_spec_and_passes_its_keywords(tmp_path, capsys):
    """``sweep chain:n=3`` (was: "unknown scene 'chain:n=3'") sweeps the 3-mass chain."""
    import json

    from harness.studies.sweep import scene_fingerprint

    rc, out, err = cli(["sweep", "chain:n=3", "--noise", "0.01", "--trials", "1",
                        "--scheduler", "processes", "--workers", "1", "--out", tmp_path / "S"],
                       capsys)
    assert rc == 0, err
    config = json.loads((tmp_path / "S" / "sweep.json").read_text())["config"]
    assert config["scene"] == "chain"
    # the keywords reached the scene: n=3, not the chain's default
    assert config["scene_fingerprint"] == scene_fingerprint(scenes.load("chain", n=3))
    assert config["scene_fingerprint"] != scene_fingerprint(scenes.load("chain"))


def test_BI_56_table1_help_says_it_takes_any_scene(capsys):
    rc, out, _ = cli(["--help"], capsys)
    assert "36-DOF truss:" not in out
    rc, out, _ = cli(["table1", "--help"], capsys)
    assert rc == 0 and "any scene" in " ".join(out.split())


def test_BI_57_measured_prints_its_stages_at_once_when_piped(tmp_path):
    """``measured beam`` piped (was: nothing for 35 s): each stage is a flushed stderr line,
    read while the study is still running; stdout keeps only the results."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "measured", "beam", "--excerpt", "--out",
         str(tmp_path / "beam")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=Path(__file__).parent.parent)
    try:
        first = proc.stderr.readline()
        running = proc.poll() is None
        err = proc.stderr.read()  # stdout holds a short table: its pipe cannot fill
        rest = proc.stdout.read()
        proc.wait(timeout=600)
    finally:
        proc.kill()
        proc.stdout.close()
        proc.stderr.close()
    assert first.startswith("[1/3] reading the beam FRFs"), first
    assert running, "the first stage line came only when the process ended"
    lines = [first.strip()] + err.splitlines()
    assert [ln[:5] for ln in lines if ln.startswith("[")] == ["[1/3]", "[2/3]", "[3/3]"]
    assert "[1/3]" not in rest and "wrote " in rest


def test_BI_58_units_are_recorded_and_shown(tmp_path, record, capsys):
    """Units of u and y (was: not in the file, tables or figures): see tests/test_units.py;
    here the CLI side: the identify table of a simulated file names them."""
    rc, out, err = cli(["identify", record], capsys)
    assert rc == 0, err
    assert "units: u [N], y [m] (displacement)" in out
