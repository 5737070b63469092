"""Noise-robustness sweeps: Dask LocalCluster and scheduler-address paths, resume without
recomputation, determinism, failed trials recorded, the CLI on bad input.

Fast by construction: the 3-DOF scene (512 samples) with an explicit ERA order, so one
trial is one small ERA; a shared LocalCluster serves the scheduler-address tests.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import scenes
from harness import cli
from harness.simulation.mujoco_tests import simulate_batch
from harness.studies import sweep as sw
from harness.studies import sweep_results as sr

SCENE = "spring_mass_3dof"
#: an explicit order skips the order search: one ERA per trial, a fraction of a second
FAST = {"order": 6}


@pytest.fixture(scope="module")
def scheduler():
    """The address of a LocalCluster started by the test (worker processes, as a real
    cluster: the workers import harness.studies.sweep themselves)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


def _sweep(out, scheduler, trials=2, noise=(0.0, 0.01), **kw):
    kw.setdefault("identify_kw", FAST)
    return sw.run_sweep(SCENE, noise, trials, out, scheduler=scheduler, chunk=2,
                        progress=False, **kw)


def _metrics(res):
    return {(t.noise, t.seed): (dict(t.metrics), t.error) for t in res.trials}


def test_local_cluster_default_writes_every_output(tmp_path):
    res = sw.run_sweep(SCENE, [0.01, 0.0], 3, tmp_path, n_workers=2, chunk=2, progress=False,
                       identify_kw=FAST)
    assert res.noise_levels == (0.0, 0.01)  # sorted
    assert res.computed == 6 and res.resumed == 0 and res.missing == 0
    assert [(t.noise, t.seed) for t in res.trials] == [(nz, s) for nz in (0.0, 0.01)
                                                       for s in (0, 1, 2)]
    for name in ("sweep.csv", "sweep.json", "sweep.png", "sweep.md", "trials.csv"):
        assert (tmp_path / name).stat().st_size > 0
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    # every metric, then the side-by-side columns of the weighted / constrained corrections
    assert {r["metric"] for r in rows} == set(sw.METRICS) | set(sw.ALT_METRICS)
    assert {float(r["noise"]) for r in rows} == {0.0, 0.01}
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert [lv["noise"] for lv in doc["summary"]] == [0.0, 0.01]
    # without noise every seed is the same experiment: no spread (what the values are is
    # the identification's business, tested elsewhere)
    st = res.summary[0].stats["mac_low_cbsi"]
    assert st.n == 3 and st.p10 == st.median == st.p90
    report = (tmp_path / "sweep.md").read_text()
    assert "stops beating CBSI" in report or "beats CBSI at every level" in report
    assert "sweep.png" in report and "## Failures" in report
    assert [v.metric for v in res.verdicts] == ["mac_low", "xi_error_subset"]


def test_scheduler_address_is_deterministic(tmp_path, scheduler):
    remote = _sweep(tmp_path / "remote", scheduler, trials=2)
    assert remote.computed == 4
    # determinism: same seeds, same metrics, whether a worker process ran them (on the
    # scheduler's cluster) or this process
    here = {}
    for nz in (0.0, 0.01):
        rec = sw.run_chunk(scenes.load(SCENE), nz, [0, 1], FAST)
        here.update({(t["noise"], t["seed"]): (t["metrics"], t["error"])
                     for t in rec["trials"]})
    assert _metrics(remote) == here
    # and a second sweep on the cluster repeats them
    assert _metrics(_sweep(tmp_path / "again", scheduler, trials=2)) == here
    # seeds matter once there is noise (else "determinism" would be vacuous)
    a, b = (remote.trials[2].metrics, remote.trials[3].metrics)
    assert remote.trials[2].noise == 0.01 and a != b


def test_resume_runs_only_the_missing_trials(tmp_path, scheduler):
    first = _sweep(tmp_path, scheduler, trials=2)
    assert first.computed == 4
    files = {p.name: (p.stat().st_mtime_ns, p.read_bytes())
             for p in (tmp_path / "trials").glob("*.json")}
    assert len(files) == 2  # one chunk of 2 seeds per level

    second = _sweep(tmp_path, scheduler, trials=5)
    assert (second.computed, second.resumed, second.missing) == (6, 4, 0)
    after = {p.name: (p.stat().st_mtime_ns, p.read_bytes())
             for p in (tmp_path / "trials").glob("*.json")}
    assert all(after[name] == files[name] for name in files)  # finished chunks untouched
    new = [json.loads((tmp_path / "trials" / n).read_text()) for n in set(after) - set(files)]
    assert sorted(s for rec in new for s in rec["seeds"]) == [2, 2, 3, 3, 4, 4]
    # the resumed trials are the very records of the first run
    m1, m2 = _metrics(first), _metrics(second)
    assert all(m2[k] == v for k, v in m1.items())

    # nothing left: no cluster is contacted at all (an unreachable address would fail)
    third = _sweep(tmp_path, "tcp://127.0.0.1:9", trials=5)
    assert (third.computed, third.resumed) == (0, 10)


def test_resume_refuses_a_folder_of_another_sweep(tmp_path, scheduler):
    _sweep(tmp_path, scheduler, trials=1, noise=(0.0,))
    with pytest.raises(ValueError, match="another sweep"):
        _sweep(tmp_path, scheduler, trials=1, noise=(0.0,), identify_kw={"order": 8})
    # trials made by other identification code are not mixed in either
    (chunk,) = (tmp_path / "trials").glob("*.json")
    rec = json.loads(chunk.read_text())
    rec["config"]["code"] = "0" * 16
    chunk.write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="'code' differs"):
        _sweep(tmp_path, scheduler, trials=1, noise=(0.0,))


def test_one_sweep_at_a_time_per_folder(tmp_path):
    with sw.folder_lock(tmp_path), pytest.raises(ValueError, match="another sweep is running"):
        _sweep(tmp_path, None, trials=1, noise=(0.0,))
    assert not (tmp_path / "trials").exists()


def test_failed_trials_are_recorded_not_raised(tmp_path, scheduler):
    # no mode can pass EMAC >= 2: identify raises ExperimentError in every trial
    res = _sweep(tmp_path, scheduler, trials=2, identify_kw={"order": 6, "emac_min": 2.0})
    assert res.missing == 0 and all(t.failed for t in res.trials)
    assert all("ExperimentError" in t.error and "EMAC" in t.error for t in res.trials)
    assert [lv.failed for lv in res.summary] == [2, 2]
    assert "4 trial(s) failed" in (tmp_path / "sweep.md").read_text()
    # a failed trial counts as finished: a rerun does not retry it
    assert _sweep(tmp_path, scheduler, trials=2,
                  identify_kw={"order": 6, "emac_min": 2.0}).computed == 0


def test_one_failing_trial_among_good_ones():
    exps = simulate_batch(scenes.load(SCENE), [0, 1], noise=0.0)

    def flaky(exp, **kw):
        if exp.truth.noise["seed"] == 1:
            raise ZeroDivisionError("boom")
        from harness.pipeline.identify import identify
        return identify(exp, **kw)

    ok, bad = (sw.run_trial(e, 0.0, s, FAST, identify_fn=flaky)
               for e, s in zip(exps, [0, 1], strict=True))
    assert not ok.failed and ok.metrics["n_paired"] == 3
    assert bad.failed and bad.error == "ZeroDivisionError: boom"
    assert set(bad.metrics) == set(sw.METRICS) | set(sw.ALT_METRICS)
    assert all(v is None for v in bad.metrics.values())
    summary = sw.summarize([ok, bad], [0.0], 2)
    assert summary[0].failed == 1 and summary[0].stats["mac_all_cbsi"].n == 1
    assert set(summary[0].wins) == {"mac_low", "xi_error_subset"}
    assert all(0 <= w <= 1 for w in summary[0].wins.values())  # the failed one never wins


def test_noise_free_chunk_identifies_once():
    sc = scenes.load(SCENE)
    rec = sw.run_chunk(sc, 0.0, [0, 1, 2], FAST)
    ms = [t["metrics"] for t in rec["trials"]]
    assert ms[0] == ms[1] == ms[2] and [t["seed"] for t in rec["trials"]] == [0, 1, 2]
    assert [t["seconds"] > 0 for t in rec["trials"]] == [True, False, False]
    # the copy is what identifying that seed's own experiment gives
    exp = simulate_batch(sc, [2], noise=0.0)[0]
    assert dict(sw.run_trial(exp, 0.0, 2, FAST).metrics) == ms[2]


def test_cli_sweep_on_a_scheduler(tmp_path, scheduler, capsys):
    rc = cli.main(["sweep", SCENE, "--noise", "0,0.01", "--trials", "2", "--scheduler",
                   scheduler, "--out", str(tmp_path), "--chunk", "2", "--order", "6"])
    out = capsys.readouterr()
    assert rc == 0
    assert "1-MAC low corr" in out.out and "report:" in out.out
    assert "noise 0.01" in out.err  # progress on stderr
    assert (tmp_path / "sweep.md").exists()


@pytest.mark.parametrize("argv, message", [
    (["--noise", "a,b"], "'a' is not a number"),
    (["--noise", "0,-0.1"], "finite fractions >= 0"),
    (["--noise", "0.01,0.01"], "repeat"),
    (["--noise", ","], "at least one noise level"),
    (["--trials", "-3"], "--trials must be >= 1"),
    (["--trials", "0"], "--trials must be >= 1"),
    (["--trials", "x"], "--trials must be an integer"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--order", "0"], "--order must be >= 2"),
    (["--seed0", "-1"], "--seed0 must be >= 0"),
    (["--scheduler", "localhost"], "tcp://host:8786"),
])
def test_cli_bad_input_is_a_clear_error(argv, message, capsys, tmp_path):
    rc = cli.main(["sweep", SCENE, *argv, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "trials").exists()  # rejected before anything ran


def test_cli_unknown_scene(capsys):
    assert cli.main(["sweep", "no_such_scene", "--trials", "1"]) == 2
    assert "unknown scene" in capsys.readouterr().err


def test_plan_chunks_skips_done_pairs():
    done = {(0.0, 1), (0.0, 2), (0.5, 0)}
    chunks = sw.plan_chunks([0.0, 0.5], range(5), done, 2)
    assert [(c.noise, c.seeds) for c in chunks] == [
        (0.0, (0, 3)), (0.0, (4,)), (0.5, (1, 2)), (0.5, (3, 4))]
    assert len({c.name for c in chunks}) == len(chunks)


def _level(noise, **medians):
    stats = {k: sw.Stat(None, None, None, 0) for k in sw.METRICS}
    stats.update({k: sw.Stat(v, v, v, 1) for k, v in medians.items()})
    return sw.LevelSummary(noise, 1, 0, 0, stats)


def test_verdict_first_level_not_better():
    levels = [
        _level(0.0, mac_low_cbsi=0.9, mac_low_corrected=0.99, xi_error_subset_cbsi=0.5,
               xi_error_subset_corrected=0.1),
        _level(0.01, mac_low_cbsi=0.9, mac_low_corrected=0.95, xi_error_subset_cbsi=0.5,
               xi_error_subset_corrected=0.6),
        _level(0.05, mac_low_cbsi=0.9, mac_low_corrected=0.8, xi_error_subset_cbsi=0.5,
               xi_error_subset_corrected=0.4),
    ]
    mac, xi = sw.verdicts(levels)
    assert mac.stops_at == 0.05 and mac.beats_at == (0.0, 0.01)
    assert xi.stops_at == 0.01 and "better again at 0.05" in xi.text
    every = sw.verdicts(levels[:1])[0]
    assert every.stops_at is None and "every level tested" in every.text
    with_wins = [sw.LevelSummary(lv.noise, 4, 1, 0, lv.stats, {"mac_low": 3})
                 for lv in levels]
    assert "better in 3/3, 3/3, 3/3 trials" in sw.verdicts(with_wins)[0].text
    # a level without a corrected value is not a win
    assert sw.verdicts([_level(0.0, mac_low_cbsi=0.9)])[0].stops_at == 0.0


@given(n=st.integers(1, 2000), workers=st.integers(1, 64), most=st.integers(1, 50))
@settings(max_examples=200, derandomize=True)
def test_task_size_keeps_every_worker_busy(n, workers, most):
    size = sw.task_size(n, workers, most)
    tasks = -(-n // size)
    assert 1 <= size <= most
    # at least two tasks per worker (one per trial when there are fewer): no worker idles
    # while another works through the one big task left (TASKS_PER_WORKER = 4 less rounding)
    assert tasks >= min(n, 2 * workers)
    assert size == most or size == -(-n // (sw.TASKS_PER_WORKER * workers))


def test_library_errors_name_no_flag():
    for text in ("a,b", ",", "0,-1", "1,1"):
        with pytest.raises(ValueError, match="^noise levels: ") as info:
            sw.parse_noise_levels(text)
        assert "--" not in str(info.value)


def test_the_background_run_returns_raises_and_times_like_a_future():
    """The shared run the client starts while the workers start (sweep._Background): a
    Future whose result() waits for the call and returns its value or raises its
    exception; ``seconds`` is the call's time, set once the result is there; the thread is
    a daemon (a Ctrl-C does not wait for it)."""
    import threading
    import time

    gate = threading.Event()

    def slow(x):
        assert threading.current_thread().daemon
        gate.wait(10)
        time.sleep(0.05)
        return 2 * x

    bg = sw._Background(slow, 21)
    assert not bg.done() and bg.seconds == 0.0
    gate.set()
    assert bg.result(timeout=30) == 42 and bg.seconds >= 0.05

    def bad():
        raise KeyError("no scene")

    failed = sw._Background(bad)
    with pytest.raises(KeyError, match="no scene"):
        failed.result(timeout=30)
    assert failed.seconds > 0.0


def test_sigint_prints_one_line_and_no_traceback(tmp_path):
    """Ctrl-C reaches the whole process group: only the client reports it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "sweep", SCENE, "--trials", "40", "--noise",
         "0.01,0.02", "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (tmp_path / "trials").exists():
        time.sleep(0.2)  # the store appears with the first finished task
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and err.strip().endswith("modal-harness sweep: interrupted")
    assert sum("interrupted" in line for line in err.splitlines()) == 1


def test_median_interval_has_its_nominal_coverage_and_needs_five_trials():
    """The order-statistics interval of the median covers the population median in at least
    90 % of samples (it is exact-conservative: 90-95 % at n = 50 on a skewed law), and
    below 5 trials no pair of order statistics reaches 90 %."""
    rng = np.random.default_rng(7)
    true_median = np.log(2.0)  # exponential(1)
    hits = 0
    for _ in range(2000):
        lo, hi = sr.median_interval(rng.exponential(1.0, 50))
        hits += lo <= true_median <= hi
    assert 0.90 <= hits / 2000 <= 0.95
    assert sr.median_interval(np.arange(4.0)) == (None, None)
    assert sr.median_interval(np.arange(5.0)) == (0.0, 4.0)  # coverage 1 - 2/32 = 0.9375


def test_fraction_interval_reference_values():
    """Clopper-Pearson at the edges in closed form: k = n gives [(0.05)^(1/n), 1], k = 0
    gives [0, 1 - 0.05^(1/n)]; inside it brackets the observed fraction."""
    lo, hi = sr.fraction_interval(50, 50)
    assert hi == 1.0 and lo == pytest.approx(0.05 ** (1 / 50), rel=1e-9)
    lo, hi = sr.fraction_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.05 ** (1 / 20), rel=1e-9)
    lo, hi = sr.fraction_interval(27, 50)
    assert lo < 27 / 50 < hi and lo < 0.5 < hi  # 27 of 50 is not evidence either way
    assert sr.fraction_interval(0, 0) == (None, None)
