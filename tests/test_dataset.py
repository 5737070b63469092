"""Datasets: deterministic bytes, resume after deletion/corruption/interruption, verified load.

Small scenes only (3-DOF and chain, ~15 ms per file after one simulation per scene and
noise level); the in-process path (workers=1) except for one process-pool check.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

import harness
import scenes
from harness import cli
from harness.studies import dataset as ds
from harness.studies.dataset import DatasetError, generate_dataset, load_dataset, sha256_file

SCENES = ["spring_mass_3dof", "chain"]
NOISE = [0.0, 0.01]
SEEDS = 2


def _digests(folder) -> dict[str, str]:
    return {p.name: sha256_file(p) for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted serial run: the bytes every other run must reproduce."""
    out = tmp_path_factory.mktemp("reference")
    res = generate_dataset(SCENES, NOISE, SEEDS, out, workers=1)
    return out, res, _digests(out)


def test_files_names_and_manifest(reference):
    out, res, digests = reference
    names = [f"{s}__noise{n!r}__seed{k}.mcap" for s in SCENES for n in NOISE for k in range(2)]
    assert list(res.generated) == names and res.skipped == ()
    assert set(digests) == {*names, "manifest.json", "manifest.csv"}
    doc = json.loads((out / "manifest.json").read_text())
    assert doc["complete"] and doc["n_planned"] == 8
    assert [r["file"] for r in doc["files"]] == names  # plan order, not completion order
    row = doc["files"][-1]
    assert row["scene"] == "chain" and row["noise"] == 0.01 and row["seed"] == 1
    assert row["sha256"] == digests[row["file"]] and row["format_version"] == "1"
    t = scenes.load("chain").truth()
    assert row["n_modes"] == 6 and row["freq_min_hz"] == pytest.approx(t.frequencies_hz.min())
    assert row["mpc_min"] == pytest.approx(t.mpc.min())
    csv_lines = (out / "manifest.csv").read_text().splitlines()
    assert csv_lines[0].startswith("file,scene,scene_params,noise,seed,n_samples,dt")
    assert len(csv_lines) == 9 and row["sha256"] in csv_lines[-1]


def test_same_arguments_same_bytes(reference, tmp_path):
    _, _, digests = reference
    generate_dataset(SCENES, NOISE, SEEDS, tmp_path, workers=1)
    assert _digests(tmp_path) == digests


def test_process_pool_gives_the_same_bytes(tmp_path):
    # a different split of seeds into tasks and other processes: still the same files
    generate_dataset(["spring_mass_3dof"], [0.01], 3, tmp_path / "pool", workers=2)
    generate_dataset(["spring_mass_3dof"], [0.01], 3, tmp_path / "serial", workers=1)
    assert _digests(tmp_path / "pool") == _digests(tmp_path / "serial")


def _copy(src, dst):
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def test_resume_regenerates_only_missing_and_corrupted_files(reference, tmp_path):
    src, res, digests = reference
    out = _copy(src, tmp_path / "d")
    gone, bad = res.generated[1], res.generated[6]
    (out / gone).unlink()
    data = bytearray((out / bad).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (out / bad).write_bytes(bytes(data))
    again = generate_dataset(SCENES, NOISE, SEEDS, out, workers=1)
    assert sorted(again.generated) == sorted([gone, bad])
    assert len(again.skipped) == 6
    assert _digests(out) == digests


def test_interrupted_run_resumes_to_the_same_bytes(reference, tmp_path, monkeypatch):
    _, _, digests = reference
    real = ds._generate_task
    calls = []

    def dies_on_third_task(task):
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(ds, "_generate_task", dies_on_third_task)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(SCENES, NOISE, SEEDS, tmp_path, workers=1)
    doc = json.loads((tmp_path / "manifest.json").read_text())
    assert not doc["complete"] and len(doc["files"]) == 4  # two tasks of two seeds landed
    with pytest.raises(DatasetError, match="incomplete .4 of 8 files"):
        load_dataset(tmp_path)
    monkeypatch.setattr(ds, "_generate_task", real)
    again = generate_dataset(SCENES, NOISE, SEEDS, tmp_path, workers=1)
    assert len(again.generated) == 4 and len(again.skipped) == 4
    assert all(f.startswith("chain") for f in again.generated)
    assert _digests(tmp_path) == digests


def test_load_dataset_reads_every_experiment(reference):
    out, _, _ = reference
    d = harness.load_dataset(out)
    assert len(d) == 8 and d.arguments["seeds"] == [0, 1]
    for row, exp in d:
        assert exp.scene == row.scene and exp.truth.noise["seed"] == row.seed
        assert exp.truth.noise["measurement_rms_fraction"] == row.noise
        assert exp.dt == row.dt and exp.tests[0].y.shape == (row.n_samples, row.n_outputs)
    (row,) = d.select(scene="chain", noise=0.01, seed=0)
    a, b = d.read(row), d.read(row.file)
    assert np.array_equal(a.tests[0].y, b.tests[0].y)
    clean = d.read(d.select(scene="chain", noise=0.0, seed=0)[0])
    assert not np.array_equal(a.tests[0].y, clean.tests[0].y)  # the noise is there


def test_load_dataset_names_the_corrupted_or_missing_file(reference, tmp_path):
    src, res, _ = reference
    out = _copy(src, tmp_path / "d")
    victim = out / res.generated[3]
    data = bytearray(victim.read_bytes())
    data[100] ^= 0x01  # one bit
    victim.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=f"{res.generated[3]}: checksum mismatch"):
        load_dataset(out)
    victim.unlink()
    with pytest.raises(DatasetError, match=f"{res.generated[3]}: file listed in the manifest "
                                           "is missing"):
        load_dataset(out)
    with pytest.raises(DatasetError, match="has no manifest.json"):
        load_dataset(tmp_path)


def test_other_arguments_in_the_same_folder_are_refused(reference, tmp_path):
    src, _, _ = reference
    out = _copy(src, tmp_path / "d")
    with pytest.raises(ValueError, match="other arguments"):
        generate_dataset(SCENES, NOISE, 3, out, workers=1)


def test_scene_specs_and_bad_input():
    spec = ds.parse_scene("random:n=3:seed=2")
    assert spec.kwargs == {"n": 3, "seed": 2} and spec.label == "random-n3-seed2"
    assert ds.file_name(spec, 0.01, 4) == "random-n3-seed2__noise0.01__seed4.mcap"
    with pytest.raises(ValueError, match="unknown scene"):
        ds.plan(["nope"], [0.0], 1)
    with pytest.raises(ValueError, match="key=value"):
        ds.parse_scene("random:n3")
    with pytest.raises(ValueError, match="non-negative"):
        ds.plan(SCENES, [-0.1], 1)
    with pytest.raises(ValueError, match="positive count"):
        ds.plan(SCENES, [0.0], 0)
    with pytest.raises(ValueError, match="repeat"):
        ds.plan(["chain", "chain"], [0.0], 1)


def test_cli_prints_progress_and_the_manifest(tmp_path, capsys):
    from harness.cli import dataset as cmd

    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    out = tmp_path / "cli"
    args = parser.parse_args(["--scenes", "spring_mass_3dof,random:n=3", "--noise", "0,0.01",
                              "--seeds", "2", "--out", str(out), "--workers", "1"])
    assert cmd.run(args) == 0
    cap = capsys.readouterr()
    assert "8 file(s) planned" in cap.err and "[8/8] random-n3__noise0.01__seed1.mcap" in cap.err
    assert f"manifest: {out / 'manifest.json'}" in cap.out
    assert len(load_dataset(out)) == 8
    assert cli.main(["dataset", "--scenes", "chain", "--noise", "x", "--out", str(out)]) == 2
    assert "--noise: 'x' is not a number" in capsys.readouterr().err


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_bytes(reference, tmp_path):
    _, _, digests = reference
    generate_dataset(SCENES, NOISE, SEEDS, tmp_path, scheduler="local", workers=2)
    assert _digests(tmp_path) == digests


def test_one_run_per_folder_and_stale_temporary_files_removed(tmp_path):
    from harness.runner import FolderBusy, folder_lock

    with folder_lock(tmp_path, "dataset"), pytest.raises(FolderBusy, match="another dataset"):
        generate_dataset(["spring_mass_3dof"], [0.0], 1, tmp_path, workers=1)
    assert list(tmp_path.iterdir()) == []  # refused before anything was written
    # what an atomic write killed by SIGKILL leaves behind
    stale = tmp_path / ".spring_mass_3dof__noise0.0__seed0.mcap.abc123.tmp"
    stale.write_bytes(b"half a file")
    generate_dataset(["spring_mass_3dof"], [0.0], 1, tmp_path, workers=1)
    assert not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "manifest.csv", "manifest.json", "spring_mass_3dof__noise0.0__seed0.mcap"]


@pytest.mark.parametrize("scene", ["spring_mass_3dof", "chain"])
def test_shared_run_plus_noise_is_the_simulation_of_that_seed(scene):
    from harness.simulation.mujoco_tests import simulate_batch
    from harness.studies.trials import clean_run, with_noise

    sc = scenes.load(scene)
    clean = clean_run(sc)
    for noise, seed in ((0.0, 4), (0.01, 0), (0.2, 9)):
        a, b = with_noise(clean, noise, seed), simulate_batch(sc, [seed], noise=noise)[0]
        assert all(np.array_equal(x.y, y.y) for x, y in zip(a.tests, b.tests, strict=True))
        assert list(a.truth.noise.items()) == list(b.truth.noise.items())
    with pytest.raises(ValueError, match="per trial"):
        clean_run(sc, {"process_noise": 0.1})
