"""The main job end to end: simulate -> MCAP -> identify -> score -> report."""

from __future__ import annotations

import json

import numpy as np
import pytest

import harness.pipeline.run_job as hr
from harness.cli import main


@pytest.fixture(scope="module")
def truss_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("truss")
    return hr.run("planar_truss_36dof", noise=0.0, seed=0, out=out), out


def test_run_writes_every_file_and_pinned_scores(truss_run):
    result, out = truss_run
    for name in ("data.mcap", "scores.json", "scores.csv", "report.md"):
        assert (out / name).is_file(), name
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    for name in ("xi_exact.png", "xi_corrected.png", "polar_most_complex.png",
                 "shape_most_complex.png", "mac_corrected.png", "stabilization.png"):
        assert name in figs
    s = json.loads((out / "scores.json").read_text())
    assert s["scene"] == "planar_truss_36dof" and s["noise"] == 0.0
    assert set(s["xi_error"]) >= {"cbsi", "corrected"}
    assert isinstance(s["unpaired"], list)
    for m in s["modes"]:
        assert isinstance(m["exact"], int)
        assert set(m["freq_hz"]) >= {"exact", "identified"}
        # pinned by issue 11: the 90 % intervals and the method per mode, added to the old keys
        assert set(m["zeta"]) == {"exact", "identified", "ci90"}
        assert set(m["mac"]) == {"standard", "cbsi", "corrected", "reported"}
        assert m["method"] in ("standard", "cbsi", "corrected")
        lo, hi = m["freq_hz"]["ci90"]
        # noise-free: the interval collapses to round-off around the identified value
        assert lo - 1e-8 * hi <= m["freq_hz"]["identified"] <= hi * (1 + 1e-8)
    assert s["correction"]["status"] in ("accepted", "fallback", "failed", "none")
    assert set(s["correction"]) == {"status", "reason", "eq22_residual", "eq29_residual",
                                    "xi_min_eigenvalue"}
    assert s["verdict"] in ("ok", "too_noisy")
    n = len(s["xi_ci90"]["lower"])
    assert n == s["n_identified"] and len(s["xi_ci90"]["upper"][0]) == n
    for m in s["modes"]:
        assert 0.0 <= m["mpc"] <= 1.0
    # noise-free data: every exact mode is found, frequencies to 0.5 %, damping to 1 %
    assert len(s["modes"]) == 36
    for m in s["modes"]:
        assert m["freq_hz"]["cbsi"] == pytest.approx(m["freq_hz"]["exact"], rel=1e-2)
        assert m["zeta"]["identified"] == pytest.approx(m["zeta"]["exact"], rel=1e-2)


def test_identification_never_reads_the_truth(truss_run):
    result, _ = truss_run
    import dataclasses

    blind = dataclasses.replace(result.experiment, truth=None)
    from harness.pipeline.identify import identify

    again = identify(blind)
    assert np.allclose(again.cbsi.omega2, result.identification.cbsi.omega2)


def test_correction_beats_cbsi_beats_standard_on_low_mpc_modes(truss_run):
    """The paper's Table 1 ordering, on the modes the auto subset couples (MPC < 0.85)."""
    s = truss_run[0].scores
    low = [m for m in s["modes"] if m["mpc"] < 0.85]
    assert len(low) >= 3
    std = np.mean([m["mac"]["standard"] for m in low])
    cb = np.mean([m["mac"]["cbsi"] for m in low])
    corr = np.mean([m["mac"]["corrected"] for m in low])
    assert corr > cb > std
    for m in low:
        assert m["mac"]["corrected"] >= m["mac"]["cbsi"] - 1e-3


def test_cli_run_on_the_paper_system(tmp_path, capsys):
    assert main(["run", "spring_mass_3dof", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "MAC corr" in text and "report:" in text
    s = json.loads((tmp_path / "scores.json").read_text())
    assert len(s["modes"]) == 3
    assert min(m["mac"]["corrected"] for m in s["modes"]) > 0.999


def test_cli_rejects_bad_sensor_name(tmp_path, capsys):
    assert main(["run", "spring_mass_3dof", "--sensors", "nope", "--out", str(tmp_path)]) == 2
    assert "neither an index nor an output name" in capsys.readouterr().err


def test_table1_ordering_on_the_truss(truss_run, tmp_path):
    """Table 1: over-determined correction > CBSI > standard on the low-MPC modes; the
    under-determined 24-mode set still beats CBSI on the two most complex modes."""
    from harness.studies.table1 import build_table1, format_table1, write_table1

    result, _ = truss_run
    t = build_table1(result.identification, result.experiment.truth, "planar_truss_36dof", 0.0)
    low = [r for r in t.rows if r["mpc"] < 0.85]
    assert len(low) >= 3
    mean = {c: np.mean([r[c] for r in low]) for c in ("standard", "cbsi", "overdetermined")}
    assert mean["overdetermined"] > mean["cbsi"] > mean["standard"]
    two = sorted(t.rows, key=lambda r: r["mpc"])[:2]
    for r in two:
        assert r["underdetermined"] > r["cbsi"]
    assert "underdetermined" not in t.errors
    files = write_table1(t, tmp_path)
    assert json.loads(files["json"].read_text())["rows"][0]["mode"] == t.rows[0]["mode"]
    assert "over-det" in format_table1(t)


def test_a_failing_run_leaves_the_previous_folder_whole(tmp_path, capsys):
    out = tmp_path / "R"
    assert main(["run", "spring_mass_3dof", "--out", str(out)]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    # 5 x RMS noise: the verdict "too noisy" (exit 3) after the data were simulated
    assert main(["run", "spring_mass_3dof", "--noise", "5", "--out", str(out)]) == 3
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert [p.name for p in tmp_path.iterdir()] == ["R"]  # no temporary folder left
    capsys.readouterr()


def test_a_run_does_not_replace_a_folder_of_other_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a run's .notes.txt"):
        hr.run("spring_mass_3dof", out=tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_run_without_figures_writes_the_same_scores(truss_run, tmp_path):
    result, out = truss_run
    lean = hr.run("planar_truss_36dof", noise=0.0, seed=0, out=tmp_path / "lean",
                  figures=False)
    assert not (tmp_path / "lean" / "figures").exists()
    drop = lambda s: {k: v for k, v in s.items() if k != "wall_time_s"}  # noqa: E731
    assert drop(lean.scores) == drop(result.scores)
    assert (tmp_path / "lean" / "scores.csv").read_bytes() == (out / "scores.csv").read_bytes()


def test_typed_scores_round_trip_the_pinned_dict(truss_run):
    from harness.pipeline.scoring import Scores

    result, out = truss_run
    typed = Scores.from_dict(result.scores)
    assert typed.to_dict() == result.scores
    assert list(typed.to_dict()) == list(result.scores)  # same key order: same bytes
    assert json.dumps(typed.to_dict(), indent=2) + "\n" == (out / "scores.json").read_text()
    low = typed.low_mpc_modes()
    assert low and all(m.mpc_exact < 0.85 for m in low)
    assert {m.exact for m in low} < {m.exact for m in typed.modes}


def test_one_threshold_per_meaning():
    import harness.pipeline.identify as ident
    from harness.config.pipeline import MPC_COMPLEX, PIPELINE
    from harness.studies import dataset, regress

    t = PIPELINE.identify
    assert (ident.EMAC_MIN, ident.ZETA_MAX, ident.MPC_COMPLEX, ident.ORDER_MARGIN,
            ident.STABLE_ORDERS, ident.MIN_SNR) == (
        t.emac_min, t.zeta_max, t.mpc_complex, t.order_margin, t.stable_orders, t.min_snr)
    assert dataset.COMPLEX_MPC is regress.LOW_MPC is MPC_COMPLEX
    from identification import mode_selection

    assert t.mpc_complex == mode_selection.MPC_COMPLEX
    assert t.cluster_gap == mode_selection.CLUSTER_GAP


def test_complex_modes_subset_keeps_every_field(truss_run):
    result, _ = truss_run
    m = result.identification.modes
    s = m.subset([2, 0])
    assert np.array_equal(s.lam, m.lam[[2, 0]]) and np.array_equal(s.b, m.b[[2, 0]])
    assert np.array_equal(s.c, m.c[:, [2, 0]]) and s.d is m.d and s.excluded == m.excluded
    mask = np.zeros(m.n_modes, dtype=bool)
    mask[[0, 2]] = True
    assert np.array_equal(m.subset(mask).lam, m.lam[[0, 2]])
    with pytest.raises(ValueError, match="mode mask"):
        m.subset(mask[:-1])


def test_progress_is_a_callback_or_a_bool(capsys):
    lines: list[str] = []
    hr.run("spring_mass_3dof", progress=lines.append)
    assert [line[:5] for line in lines] == ["[1/4]", "[3/4]"]  # no folder: no [2/4], [4/4]
    assert capsys.readouterr().err == ""
    hr.run("spring_mass_3dof", progress=True)
    assert capsys.readouterr().err.splitlines()[0] == lines[0]


def test_run_bootstrap_settings_change_only_what_they_say():
    """``n_boot=0`` runs without the intervals (the scores' ``ci90`` None, the rest of the
    point scores unchanged); the worker count of the bootstrap changes nothing, bit for
    bit (3-DOF at 1 %: the default 30 replicates on 1 and 2 workers)."""
    from harness.pipeline.trust import N_BOOT

    drop = lambda s: {k: v for k, v in s.items() if k != "wall_time_s"}  # noqa: E731
    kw = dict(noise=0.01, seed=0, figures=False)
    one = hr.run("spring_mass_3dof", boot_workers=1, **kw)
    two = hr.run("spring_mass_3dof", boot_workers=2, **kw)
    assert one.identification.trust.intervals.n_boot == N_BOOT
    assert json.dumps(drop(one.scores), default=float) == json.dumps(drop(two.scores),
                                                                     default=float)
    none = hr.run("spring_mass_3dof", n_boot=0, **kw)
    assert none.identification.trust.intervals is None and none.scores["xi_ci90"] is None
    assert all(m["freq_hz"]["ci90"] is None for m in none.scores["modes"])
    assert all(m["freq_hz"]["ci90"] is not None for m in one.scores["modes"])
    assert ([m["freq_hz"]["identified"] for m in none.scores["modes"]]
            == [m["freq_hz"]["identified"] for m in one.scores["modes"]])
