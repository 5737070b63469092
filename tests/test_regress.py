"""Regression suite: the fast cases pass against the committed baselines, degradations fail.

The fast cases run once per module (about 3 s); the degradation tests reuse their scores
or run a single 3-DOF / chain case, so the file stays well under the suite's budget.
"""

from __future__ import annotations

import copy
import dataclasses
import json

import pytest

from harness import cli
from harness.studies import regress


class _Scores(dict):
    """Scores by case name; a case whose run raised fails the test that needs it, clearly."""

    def __missing__(self, name: str) -> dict:
        pytest.fail(f"regression case {name} did not run: {self.errors.get(name)}")


@pytest.fixture(scope="module")
def fast_scores() -> dict[str, dict]:
    """Scores of every fast case, run once."""
    out = _Scores()
    out.errors = {}
    for c in regress.select_cases(fast=True):
        try:
            out[c.name] = regress.run_case(c)[0]
        except Exception as exc:  # reported by the tests that use the case
            out.errors[c.name] = f"{type(exc).__name__}: {exc}"
    return out


def test_every_case_has_a_committed_baseline_with_every_metric():
    names = {m.name for m in regress.METRICS}
    for case in regress.CASES:
        doc = regress.load_baseline(case)
        assert doc is not None, f"missing baseline for {case.name}"
        assert doc["case"] == case.name and doc["fast"] == case.fast
        assert set(doc["metrics"]) == names
        for spec in doc["metrics"].values():
            assert spec["direction"] in (regress.HIGHER, regress.LOWER)
            assert spec["abs_tol"] >= 0 and spec["rel_tol"] >= 0


def test_fast_subset_is_fast_and_excludes_the_truss():
    fast = regress.select_cases(fast=True)
    assert fast and all(c.fast for c in fast)
    assert not any(c.scene == "planar_truss_36dof" for c in fast)
    assert {c.scene for c in regress.CASES if not c.fast} == {"planar_truss_36dof"}


def test_fast_suite_passes_against_committed_baselines(fast_scores):
    assert not fast_scores.errors, f"cases crashed: {fast_scores.errors}"
    failed = []
    for case in regress.select_cases(fast=True):
        rep = regress.evaluate(case, fast_scores[case.name])
        if rep.failed:
            failed.append(regress.format_report(rep, only_changes=True))
    assert not failed, "\n".join(failed)


def _degrade(scores: dict) -> dict:
    """The corrected modes lose accuracy: MAC 0.95 on the first mode, Xi error x3 + 0.01
    (the well-determined 3-DOF case is exact, so a bare x3 stays inside the tolerance)."""
    s = copy.deepcopy(scores)
    s["modes"][0]["mac"]["corrected"] = 0.95
    s["xi_error"]["corrected"] = s["xi_error"]["corrected"] * 3 + 0.01
    return s


def _baseline_of(case: regress.Case, scores: dict) -> dict:
    """A baseline made from ``scores``: the mechanics tests do not depend on whether the
    code of the day still matches the committed baselines (the test above checks that)."""
    return regress.baseline_document(case, regress.metrics_from_scores(scores),
                                     regress.paired_modes(scores))


def test_degraded_scores_fail_with_a_line_naming_the_metric(fast_scores):
    case = regress.select_cases(["spring_mass_3dof-noise0-seed0"])[0]
    scores = fast_scores[case.name]
    rows, _ = regress._judge_against(_baseline_of(case, scores), _degrade(scores))
    rep = regress.CaseReport(case, {}, rows, 0.0)
    assert rep.failed
    worse = {r.metric for r in rep.rows if r.verdict == regress.WORSE}
    # mode 1 has MPC 0.56: the low-MPC mean drops too
    assert worse == {"mac_min.corrected", "mac_mean.corrected", "mac_mean_low_mpc.corrected",
                     "xi_error.corrected"}
    text = regress.format_report(rep)
    line = next(ln for ln in text.splitlines() if "mac_min.corrected" in ln)
    assert "WORSE" in line and "0.95" in line and "2e-03" in line
    assert "FAIL" in text.splitlines()[0]


def test_cli_exits_1_on_a_degraded_scorer(monkeypatch, capsys, tmp_path):
    name = "spring_mass_3dof-noise0-seed0"
    argv = ["regress", "--cases", name, "--baselines", str(tmp_path)]
    assert cli.main([*argv, "--update"]) == 0
    assert cli.main(argv) == 0
    capsys.readouterr()
    real = regress.run_case

    def degraded(case):
        scores, seconds = real(case)
        return _degrade(scores), seconds

    monkeypatch.setattr(regress, "run_case", degraded)
    assert cli.main(argv) == 1
    out = capsys.readouterr().out
    assert any("xi_error.corrected" in ln and "WORSE" in ln for ln in out.splitlines())
    assert "0/1 case(s) passed, 4 metric(s) worse" in out


def test_a_degraded_identification_option_is_caught():
    # a too-low ERA order (8 states for 6 modes) is a real identification regression
    case = regress.select_cases(["chain-noise0-seed0"])[0]
    (rep,) = regress.run_suite([dataclasses.replace(case, options={"order": 8})])
    assert rep.failed
    rows = {r.metric: r for r in rep.rows}
    assert rows["n_paired"].verdict == regress.WORSE
    assert rows["n_paired"].baseline == 6 and rows["n_paired"].now < 6
    assert any("no longer paired" in n for n in rep.notes)


def test_improvements_are_reported_not_failures(fast_scores):
    # a noisy case: on noise-free data the corrected Xi is exact, halving it changes nothing
    case = regress.select_cases(["chain-noise0.005-seed1"])[0]
    s = copy.deepcopy(fast_scores[case.name])
    s["xi_error"]["corrected"] /= 2
    rows, _ = regress._judge_against(_baseline_of(case, fast_scores[case.name]), s)
    assert not regress.CaseReport(case, {}, rows, 0.0).failed
    assert {r.metric for r in rows if r.verdict == regress.BETTER} == {"xi_error.corrected"}


def test_newly_paired_modes_do_not_lower_the_mode_metrics(fast_scores):
    # losing the worst mode from the baseline run and then "regaining" it must compare the
    # per-mode aggregates on the common modes only
    case = regress.select_cases(["random-noise0-seed0"])[0]
    base = fast_scores[case.name]
    assert regress.paired_modes(base) == (0, 1, 2, 3, 4, 5)
    doc = _baseline_of(case, base)
    fewer = copy.deepcopy(base)
    fewer["modes"] = [m for m in fewer["modes"] if m["exact"] != 5]
    rows, notes = regress._judge_against(_baseline_of(case, fewer), base)
    assert {r.metric for r in rows if r.verdict != regress.OK} == {"n_paired"}
    assert any("newly paired: [6]" in n for n in notes)
    rows, notes = regress._judge_against(doc, fewer)
    assert {r.metric: r.verdict for r in rows}["n_paired"] == regress.WORSE


def test_tolerance_bands_and_undefined_metrics():
    j = regress._judge
    assert j(0.5, 0.54, regress.LOWER, 2e-3, 0.1) == regress.OK  # 0.04 < 0.002 + 0.05
    assert j(0.5, 0.56, regress.LOWER, 2e-3, 0.1) == regress.WORSE
    assert j(0.999, 0.9975, regress.HIGHER, 2e-3, 0) == regress.OK
    assert j(0.999, 0.996, regress.HIGHER, 2e-3, 0) == regress.WORSE
    assert j(3, 2, regress.HIGHER, 0, 0) == regress.WORSE
    assert j(None, None, regress.HIGHER, 0, 0) == regress.OK
    assert j(0.9, None, regress.HIGHER, 0, 0) == regress.WORSE  # lost what it measured
    assert j(None, 0.9, regress.HIGHER, 0, 0) == regress.BETTER


def test_update_writes_the_baselines_and_a_rerun_passes(tmp_path, capsys):
    name = "spring_mass_3dof-noise0-seed0"
    assert cli.main(["regress", "--cases", name, "--baselines", str(tmp_path)]) == 1
    assert "no baseline" in capsys.readouterr().out
    assert cli.main(["regress", "--update", "--cases", name, "--baselines", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "updated 1 baseline(s)" in out
    doc = json.loads((tmp_path / f"{name}.json").read_text())
    committed = regress.load_baseline(regress.select_cases([name])[0])
    assert doc["paired_modes"] == committed["paired_modes"] == [0, 1, 2]
    assert list(tmp_path.iterdir()) == [tmp_path / f"{name}.json"]  # no temp files left
    assert cli.main(["regress", "--cases", name, "--baselines", str(tmp_path)]) == 0


def test_unknown_case_is_a_clear_error(capsys):
    assert cli.main(["regress", "--cases", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown regression case(s) nope" in err and "chain-noise0-seed0" in err


@pytest.mark.slow
def test_full_suite_passes_against_committed_baselines():
    reports = regress.run_suite(regress.CASES)
    failed = [regress.format_report(r, only_changes=True) for r in reports if r.failed]
    assert not failed, "\n".join(failed)
