"""Noise-robustness sweeps: Monte Carlo over noise seeds on a Dask cluster, resumable.

(Just over 500 lines: the trial, its metrics and the resumable run; the statistics and the
report are in :mod:`harness.studies.sweep_results`.)

A sweep runs trials (noise, seed) with seeds ``seed0 .. seed0 + trials - 1`` at every noise
level. Trials are batched into tasks of ``chunk`` seeds at one noise level: one
:func:`~harness.simulation.mujoco_tests.simulate_batch` per task (without process noise the
structure is simulated once and only the measurement noise differs per seed), then
identification and scoring of each seed. Dask's per-task overhead (~5 ms) is then
negligible next to a task (seconds).

Every finished task is written atomically to ``out/trials/<chunk>.json`` by the client as
soon as it completes, so an interrupted sweep resumes by skipping the (noise, seed) pairs
already on disk. The client writes, not the workers: with a remote scheduler the workers
may not share the client's file system.

The default executor is a local Dask ``LocalCluster`` (worker processes with one thread
each) created and closed by the sweep; ``scheduler="tcp://host:port"`` connects a
``Client`` to an existing scheduler instead and runs the same code. The workers need this
package importable (it is installed editable in the project's venv).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

import scenes
from harness import runner
from harness.config.studies import STUDIES
from harness.runner import Progress, RecordStore
from harness.studies.sweep_alternatives import alternative_metrics
from harness.studies.sweep_results import (
    ALT_METRICS,
    METHODS,
    METRICS,
    VERDICT_METRICS,
    LevelSummary,
    Stat,
    SweepResult,
    TrialResult,
    Verdict,
    summarize,
    summary_csv,
    summary_table,
    trials_csv,
    verdicts,
    write_outputs,
)
from scenes import Scene

#: Identifies the chunk files of this layout; files of another format are ignored.
CHUNK_FORMAT = "modal-harness sweep chunk v1"
#: Most seeds per task (:attr:`harness.config.studies.TaskSizing.sweep_chunk`).
DEFAULT_CHUNK = STUDIES.tasks.sweep_chunk
#: Fewest tasks per worker when the chunk is chosen automatically (:func:`task_size`).
TASKS_PER_WORKER = STUDIES.tasks.tasks_per_worker
@dataclass(frozen=True)
class Chunk:
    """One task: the seeds of one noise level that share a simulation."""

    noise: float
    seeds: tuple[int, ...]

    @property
    def name(self) -> str:
        """File stem, unique per (noise, seed set) even for non-contiguous seeds."""
        digest = hashlib.sha1(json.dumps([self.noise, list(self.seeds)]).encode()).hexdigest()
        return f"noise{self.noise:g}_seeds{self.seeds[0]}-{self.seeds[-1]}_{digest[:8]}"


# --------------------------------------------------------------------------- trial metrics

def _mean(values: Sequence[float | None]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


def _median(values: Sequence[float | None]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else None


def trial_metrics(ident, exp, scores, exact=None) -> tuple[dict[str, float | None],
                                                         tuple[int, ...]]:
    """:func:`_base_metrics` plus :func:`alternative_metrics` (the side-by-side columns);
    ``exact``: ``exact_modes(exp.truth)`` when the caller has them (computed once here
    otherwise, for the trial and its alternatives)."""
    from harness.pipeline.scoring import Scores, exact_modes

    sc = scores if isinstance(scores, Scores) else Scores.from_dict(scores)
    ex = exact_modes(exp.truth) if exact is None else exact
    m, coupled = _base_metrics(ident, exp, sc, ex)
    m.update(alternative_metrics(ident, exp, sc, _base_metrics, ex))
    return m, coupled


def _base_metrics(ident, exp, scores, exact=None) -> tuple[dict[str, float | None],
                                                         tuple[int, ...]]:
    """The :data:`METRICS` of one scored identification, and the coupled exact modes.

    ``scores`` is a :class:`harness.pipeline.scoring.Scores` or its ``scores.json`` dict.
    The coupled modes (``ident.subset``, indices into the CBSI modes: the modes the
    correction coupled, chosen by the identified MPC) are mapped to exact modes with the
    scorer's own pairing, so the MAC and the Xi-block metrics are over the same modes.
    (The regression's "low-MPC" metrics average instead over the modes whose *exact* MPC
    is low, :meth:`~harness.pipeline.scoring.Scores.low_mpc_modes`.) ``exact``:
    ``exact_modes(exp.truth)`` when the caller has them.
    """
    from harness.pipeline.scoring import Scores, exact_modes, pair_modes

    sc = scores if isinstance(scores, Scores) else Scores.from_dict(scores)
    cb = ident.cbsi
    ex = exact_modes(exp.truth) if exact is None else exact
    pairs = pair_modes(cb.phi_y, np.sqrt(cb.omega2), ex)
    exact_of = {k: e for e, k in pairs.items()}
    coupled = tuple(sorted(exact_of[k] for k in ident.subset if k in exact_of))
    by_exact = sc.by_exact()
    low = [by_exact[e] for e in coupled if e in by_exact]
    m: dict[str, float | None] = {}
    for method in METHODS:
        m[f"mac_low_{method}"] = _mean([x.mac(method) for x in low])
        m[f"mac_all_{method}"] = _mean([x.mac(method) for x in sc.modes])
    for method in ("cbsi", "corrected"):
        m[f"xi_error_{method}"] = getattr(sc.xi_error, method)
        m[f"xi_error_subset_{method}"] = getattr(sc.xi_error_subset, method)

    def rel(a: float, b: float) -> float:
        return abs(a / b - 1.0) if b else float("nan")

    m["freq_error_cbsi"] = _median([rel(x.freq_cbsi_hz, x.freq_exact_hz) for x in sc.modes])
    # "identified" is the corrected frequency when the corrected mode paired, else CBSI's
    m["freq_error_corrected"] = (
        None if ident.corrected is None else
        _median([rel(x.freq_identified_hz, x.freq_exact_hz) for x in sc.modes]))
    m["zeta_error"] = _median([rel(x.zeta_identified, x.zeta_exact) for x in sc.modes])
    m["n_paired"] = len(sc.modes)
    m["n_unpaired_exact"] = len(sc.unpaired_exact)
    m["n_unpaired_identified"] = len(sc.unpaired_identified)
    m["n_coupled"] = len(ident.subset)
    m["n_low"] = len(low)
    m["era_order"] = int(sc.era_order)
    m["correction_failed"] = int(ident.corrected is None)
    return m, coupled


def _empty_metrics() -> dict[str, float | None]:
    return dict.fromkeys(METRICS + ALT_METRICS)


def run_trial(exp, noise: float, seed: int, identify_kw: Mapping | None = None,
              identify_fn: Callable | None = None) -> TrialResult:
    """Identify and score one experiment; any exception becomes a failed trial.

    Every exception is caught, not only the documented ``ValueError`` subclasses: a
    numerical corner case in one of thousands of trials must not end a long sweep. The
    message keeps the exception type, so a systematic bug shows as a wall of identical
    failures in the report rather than disappearing.
    """
    from harness.pipeline.identify import identify
    from harness.pipeline.scoring import exact_modes, score_typed_experiment

    fn = identify if identify_fn is None else identify_fn
    t0 = time.perf_counter()
    try:
        # point estimates against the truth: the bootstrap intervals are not what a sweep
        # scores (n_boot=N in identify_kw asks for them)
        ident = fn(exp, **{"n_boot": 0, **dict(identify_kw or {})})
        # the trial and its alternative corrections are scored against one truth
        ex = exact_modes(exp.truth)
        scores = score_typed_experiment(ident, exp, noise, exact=ex)
        metrics, coupled = trial_metrics(ident, exp, scores, exact=ex)
    except Exception as exc:  # noqa: BLE001 - recorded, see the docstring
        return TrialResult(noise, seed, _empty_metrics(), f"{type(exc).__name__}: {exc}",
                           seconds=time.perf_counter() - t0)
    return TrialResult(noise, seed, metrics, None, coupled, time.perf_counter() - t0)


def run_chunk(scene: Scene, noise: float, seeds: Sequence[int],
              identify_kw: Mapping | None = None,
              simulate_kw: Mapping | None = None, clean=None) -> dict:
    """One task (runs on a worker): identify and score each seed of the chunk.

    ``clean`` is the noise-free run the seeds share (:func:`harness.studies.trials.clean_run`):
    each seed's experiment is it plus that seed's measurement noise, the same values as
    simulating the seed. Without it (process noise: the dynamics differ per seed) the
    chunk's seeds are simulated in one ``simulate_batch``. Without noise (and without
    process noise or effects) the seeds are the same experiment: it is identified once and
    its metrics recorded for every seed (``seconds`` 0 on the copies).

    Returns the JSON-ready chunk record (``trials``: one :meth:`TrialResult.to_json` per
    seed; ``simulate_s``, ``seconds`` (wall), ``cpu_s`` (this process, all threads),
    ``host``, ``pid`` for the timing summary; ``code``, see :func:`code_fingerprint`).
    BLAS is pinned to one thread: the workers already use every core (with 2 BLAS threads
    per worker on 2 cores the same SVD varied from 5 ms to 1.6 s, engineering facts). For
    the same reason a bootstrap a trial asks for (``n_boot`` in ``identify_kw``) runs its
    replicates one after the other (``boot_workers=1`` unless ``identify_kw`` says
    otherwise; the intervals are the same).
    """
    from threadpoolctl import threadpool_limits

    from harness.simulation.mujoco_tests import simulate_batch
    from harness.studies.trials import with_noise

    t0, c0 = time.perf_counter(), time.process_time()
    simulate_kw = dict(simulate_kw or {})
    identify_kw = {"boot_workers": 1, **dict(identify_kw or {})}
    with threadpool_limits(limits=1, user_api="blas"):
        sim_error = None
        if clean is not None:
            # one seed's experiment at a time: a truss experiment is ~10 MB
            exps = (with_noise(clean, noise, s) for s in seeds)
        else:
            try:
                exps = simulate_batch(scene, list(seeds), noise=noise, **simulate_kw)
            except Exception as exc:  # noqa: BLE001 - every seed of the chunk fails with it
                exps, sim_error = None, f"simulation: {type(exc).__name__}: {exc}"
        t_sim = time.perf_counter() - t0
        if exps is None:
            trials = [TrialResult(noise, s, _empty_metrics(), sim_error) for s in seeds]
        elif noise == 0 and not any(simulate_kw.get(k) for k in ("process_noise", "effects")):
            # no randomness at all: every seed is the same experiment and identification
            # is deterministic, so identify once (a fifth of a 5-level sweep otherwise)
            first = run_trial(next(iter(exps)), noise, seeds[0], identify_kw)
            trials = [first] + [replace(first, seed=s, seconds=0.0) for s in seeds[1:]]
        else:
            trials = [run_trial(e, noise, s, identify_kw) for e, s in zip(exps, seeds,
                                                                          strict=True)]
    return {"format": CHUNK_FORMAT, "noise": float(noise), "seeds": [int(s) for s in seeds],
            "trials": [t.to_json() for t in trials], "simulate_s": t_sim,
            "seconds": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "host": os.uname().nodename,
            "pid": os.getpid(), "code": code_fingerprint()}


def _chunk_task(c: Chunk, *, scene: Scene, identify_kw: Mapping, simulate_kw: Mapping,
                clean) -> dict:
    """The runner's task: :func:`run_chunk` of one :class:`Chunk`."""
    return run_chunk(scene, c.noise, c.seeds, identify_kw, simulate_kw, clean)


# --------------------------------------------------------------------------- storage

def scene_fingerprint(scene: Scene) -> str:
    """Hash of what makes a scene's data: matrices, sensors, inputs and sampling."""
    h = hashlib.sha256()
    for a in (scene.M, scene.D, scene.K):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(repr((scene.name, scene.inputs, scene.sensors, scene.collocated, scene.dt,
                   scene.n_samples, scene.substeps)).encode())
    return h.hexdigest()[:16]


#: The code a trial's result depends on: packages and harness modules, hashed by source.
_CODE_PACKAGES = ("identification", "scenes", "harness.effects")  # effects: one module a kind
_CODE_MODULES = ("harness.pipeline.identify", "harness.pipeline.scoring",
                 "harness.simulation.mujoco_tests", "harness.simulation.effect_injection",
                 "harness.pipeline.markov", "harness.data.experiment", "harness.studies.sweep",
                 "harness.studies.trials", "harness.studies.sweep_results",
                 "harness.studies.sweep_alternatives")


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of the source of everything a trial runs (identification, scenes, the harness
    modules of simulation, identification and scoring).

    Resume refuses trials made by other code (a changed identification would otherwise be
    averaged with the old one), and the client refuses records from workers that run
    other code than itself (an existing scheduler's workers may have another install).
    """
    import importlib

    h = hashlib.sha256()
    files: list[Path] = []
    for pkg in _CODE_PACKAGES:
        root = Path(importlib.import_module(pkg).__file__).parent
        files += sorted(root.rglob("*.py"))
    for m in _CODE_MODULES:
        try:
            files.append(Path(importlib.import_module(m).__file__))
        except ImportError:  # a module this version of the package does not have
            h.update(f"no {m}".encode())
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def sweep_config(scene: Scene, identify_kw: Mapping, simulate_kw: Mapping) -> dict:
    """What a stored trial depends on besides (noise, seed): resume only reuses equal ones."""
    cfg = {"scene": scene.name, "scene_fingerprint": scene_fingerprint(scene),
           "code": code_fingerprint(),
           "identify": {k: identify_kw[k] for k in sorted(identify_kw)},
           "simulate": {k: simulate_kw[k] for k in sorted(simulate_kw)}}
    # as it reads back from JSON (tuples become lists), so a resume compares equal
    return json.loads(json.dumps(cfg))


def _store(out: Path, config: Mapping) -> RecordStore:
    return RecordStore(out / "trials", CHUNK_FORMAT, config)


def load_finished(out: Path, config: Mapping) -> dict[tuple[float, int], TrialResult]:
    """Trials stored in ``out/trials``, keyed by (noise, seed).

    Raises HarnessError (a ValueError) when the folder holds trials of another sweep
    configuration (mixing them would silently average different experiments). Unreadable
    files and records whose checksum fails are skipped with a warning: their trials are
    simply run again.
    """
    found: dict[tuple[float, int], TrialResult] = {}
    for _path, rec in _store(out, config).load(
            "trials of another sweep",
            "; 'code' differs when the identification code changed): choose another output "
            "folder or remove that one"):
        for t in rec["trials"]:
            tr = TrialResult.from_json(t)
            found[(tr.noise, tr.seed)] = tr
    return found


def plan_chunks(noise_levels: Sequence[float], seeds: Sequence[int],
                done: Mapping[tuple[float, int], object] | set, chunk: int) -> list[Chunk]:
    """Tasks for the (noise, seed) pairs not in ``done``: consecutive runs of ``chunk``."""
    out = []
    for nz in noise_levels:
        todo = [s for s in seeds if (nz, s) not in done]
        out += [Chunk(nz, tuple(todo[i:i + chunk])) for i in range(0, len(todo), chunk)]
    return out


def task_size(n_todo: int, workers: int, most: int = DEFAULT_CHUNK) -> int:
    """Seeds per task that keep every worker busy to the end.

    At least :data:`TASKS_PER_WORKER` tasks per worker, so the last tasks are short and
    no worker idles while another finishes a long one (one of two workers idled 39 % of a
    12-trial sweep with one chunk of 10 and one of 2), and at most ``most`` seeds (the work
    an interruption loses). The simulation is shared, so small tasks cost only the
    runner's per-task overhead (milliseconds against seconds of identification).
    """
    return max(1, min(int(most), math.ceil(n_todo / (TASKS_PER_WORKER * max(1, workers)))))


def folder_lock(out: Path) -> contextlib.AbstractContextManager:
    """One sweep at a time per folder (:func:`harness.runner.folder_lock`)."""
    return runner.folder_lock(out, "sweep")


default_workers = runner.default_workers


def _fmt_s(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}m{s:02d}s" if m else f"{s}s"


# --------------------------------------------------------------------------- entry point

#: What a trial imports (:func:`run_chunk`), preloaded on local workers.
_TRIAL_MODULES = ("harness.pipeline.identify", "harness.pipeline.scoring",
                  "harness.simulation.mujoco_tests", "harness.studies.sweep")
#: Backends whose workers start on this machine (:func:`harness.runner.choose_backend`).
_LOCAL_KINDS = ("dask-local", "processes")


class _Background(Future):
    """``fn(*args)`` in a daemon thread of this process, started at once, as a
    :class:`concurrent.futures.Future`: ``result()`` waits for it and returns its value or
    raises its exception; ``seconds`` is the call's wall time, set before the result is.
    MuJoCo's rollout releases the GIL, so a local cluster starts meanwhile. A daemon
    thread, not a ``ThreadPoolExecutor``'s: the interpreter joins an executor's threads at
    exit, so a Ctrl-C would wait for the simulation."""

    def __init__(self, fn: Callable, *args) -> None:
        super().__init__()
        self.seconds = 0.0
        threading.Thread(target=self._run, args=(fn, args), daemon=True).start()

    def _run(self, fn: Callable, args: tuple) -> None:
        t0 = time.perf_counter()
        try:
            value = fn(*args)
        except BaseException as exc:  # noqa: BLE001 - raised by result()
            self.seconds = time.perf_counter() - t0
            self.set_exception(exc)
        else:
            self.seconds = time.perf_counter() - t0
            self.set_result(value)


def parse_noise_levels(text: str) -> tuple[float, ...]:
    """'0,0.005,0.01' -> (0.0, 0.005, 0.01); ValueError with a clear message otherwise."""
    out = []
    for tok in (t.strip() for t in str(text).split(",")):
        if not tok:
            continue
        try:
            v = float(tok)
        except ValueError:
            raise ValueError(f"noise levels: {tok!r} is not a number (expected a comma-separated "
                             "list such as 0,0.005,0.01)") from None
        out.append(v)
    return validate_noise_levels(out)


def validate_noise_levels(levels: Sequence[float]) -> tuple[float, ...]:
    """Finite, non-negative, distinct levels, sorted ascending."""
    levels = [float(x) for x in levels]
    if not levels:
        raise ValueError("noise levels: give at least one noise level")
    bad = [x for x in levels if not (math.isfinite(x) and x >= 0)]
    if bad:
        raise ValueError(f"noise levels: levels must be finite fractions >= 0, got {bad}")
    if len(set(levels)) != len(levels):
        raise ValueError(f"noise levels: levels repeat: {levels}")
    return tuple(sorted(levels))


def run_sweep(
    scene: str | Scene,
    noise_levels: Sequence[float],
    trials: int,
    out: str | os.PathLike,
    scheduler: str | None = None,
    seed0: int = 0,
    n_workers: int | None = None,
    progress: Progress | bool = True,
    chunk: int | None = None,
    identify_kw: Mapping | None = None,
    simulate_kw: Mapping | None = None,
    scene_kw: Mapping | None = None,
    command: str | None = None,
    figures: bool = True,
) -> SweepResult:
    """Monte Carlo over noise seeds: error statistics of each method per noise level.

    Parameters
    ----------
    scene : scene name (``scenes.load(scene, **scene_kw)``) or a :class:`scenes.Scene`.
    noise_levels : measurement noise std levels, fractions of each channel's RMS.
    trials : seeds per level: ``seed0 .. seed0 + trials - 1``.
    out : folder for ``trials/*.json`` (the resumable store), ``trials.csv``,
        ``sweep.csv``, ``sweep.json``, ``sweep.png`` and ``sweep.md``.
    scheduler : None or ``"local"``: a local Dask ``LocalCluster`` of ``n_workers``
        single-threaded worker processes; ``"processes"``: a local process pool (less
        overhead per task); or the address of an existing Dask scheduler
        (``tcp://host:8786``). See :func:`harness.runner.choose_backend`.
    n_workers : local workers (default one per core); ignored with an address.
    progress : a callback taking one line per finished task (:data:`harness.runner.Progress`),
        or True (stderr) / False.
    chunk : most seeds per task; None chooses them to keep every worker busy
        (:func:`task_size`, at most :data:`DEFAULT_CHUNK`).
    identify_kw : keyword arguments of :func:`harness.pipeline.identify.identify` (e.g. rows, cols).
    simulate_kw : keyword arguments of :func:`harness.simulation.mujoco_tests.simulate_batch`.
        Without process noise the scene is simulated once for the whole sweep and each
        trial adds its measurement noise (seeded as a simulation of that seed would be).
    command : the command line, quoted in the report.
    figures : write ``sweep.png`` (the report links it).

    Returns
    -------
    SweepResult; the trials already in ``out`` are not recomputed (resume).
    """
    from harness.studies.trials import clean_run, shares_simulation

    t0 = time.perf_counter()
    say = runner.as_progress(progress)
    levels = validate_noise_levels(noise_levels)
    if isinstance(trials, bool) or int(trials) != trials or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    if chunk is not None and int(chunk) < 1:
        raise ValueError(f"chunk must be a positive integer, got {chunk!r}")
    if int(seed0) < 0:
        raise ValueError(f"seed0 must be >= 0 (numpy seeds are non-negative), got {seed0!r}")
    backend = runner.choose_backend(scheduler, n_workers, default="local")
    sc = scenes.load(scene, **dict(scene_kw or {})) if isinstance(scene, str) else scene
    identify_kw, simulate_kw = dict(identify_kw or {}), dict(simulate_kw or {})
    if "noise" in simulate_kw or "seeds" in simulate_kw:
        raise ValueError("simulate_kw must not set noise or seeds: the sweep sets them")
    out = Path(out)
    seeds = tuple(range(int(seed0), int(seed0) + int(trials)))
    config = sweep_config(sc, identify_kw, simulate_kw)
    # one sweep at a time per folder: two would compute the same trials twice
    with folder_lock(out):
        found = load_finished(out, config)
        resumed = sum(1 for nz in levels for s in seeds if (nz, s) in found)
        n_todo = len(levels) * len(seeds) - resumed
        timing = {"simulate_s": 0.0, "identify_s": 0.0, "task_s": 0.0, "cpu_s": 0.0, "n": 0,
                  "identified": 0}
        if n_todo:
            # On local workers the client simulates the shared run while they start (the
            # cluster's start and the simulation each took about as long as 10 truss trials
            # on 2 workers, one after the other); a remote cluster simulates on a worker.
            early = (_Background(clean_run, sc, simulate_kw)
                     if shares_simulation(simulate_kw) and backend.kind in _LOCAL_KINDS
                     else None)
            # no cluster is contacted when everything is on disk
            with runner.open_runner(backend) as r:
                size = int(chunk) if chunk is not None else task_size(n_todo, r.workers)
                chunks = plan_chunks(levels, seeds, found, size)
                say(f"sweep {sc.name}: {len(levels)} noise level(s) x {len(seeds)} trial(s); "
                    f"{resumed} already in {out}, {n_todo} to run in {len(chunks)} task(s) on "
                    f"{backend.description}")
                _execute(r, sc, chunks, identify_kw, simulate_kw, found, config, out, timing,
                         say, shared_run=shares_simulation(simulate_kw) and clean_run,
                         early=early)
        trial_list = tuple(found[(nz, s)] for nz in levels for s in seeds if (nz, s) in found)
        summary = summarize(trial_list, levels, len(seeds))
        vs = verdicts(summary)
        timing["per_trial_s"] = timing["identify_s"] / max(timing["identified"], 1)
        computed = int(timing["n"])
        missing = len(levels) * len(seeds) - len(trial_list)
        res = SweepResult(sc.name, levels, seeds, trial_list, summary, vs, computed, resumed,
                          missing, time.perf_counter() - t0)
        files = write_outputs(out, res, config, timing, command, figures)
        return replace(res, files=files, wall_time_s=time.perf_counter() - t0)


def _execute(r: runner.Runner, sc: Scene, chunks: Sequence[Chunk], identify_kw: Mapping,
             simulate_kw: Mapping, found: dict, config: Mapping, out: Path, timing: dict,
             say: Progress, shared_run, early: _Background | None = None) -> None:
    """Run the chunks on ``r``; the client stores each finished record at once (resume).

    ``early``: the shared run already started in this process (:class:`_Background`).
    A lost task (worker died, or a bug) is reported and its trials stay missing: a rerun
    resumes them.
    """
    store = _store(out, config)
    clean = None
    if early is not None:
        # the workers import what a trial runs while the client simulates
        with contextlib.suppress(Exception):
            r.preload(_TRIAL_MODULES)
        try:
            clean = early.result()
        except Exception:  # noqa: BLE001 - the chunks simulate and record the error per trial
            clean = None
        timing["simulate_s"] += early.seconds
    elif shared_run:
        t_sim = time.perf_counter()
        try:
            clean = r.call(shared_run, sc, simulate_kw)
        except Exception:  # noqa: BLE001 - the chunks simulate and record the error per trial
            clean = None
        timing["simulate_s"] += time.perf_counter() - t_sim
    # one copy of the scene and the shared run per worker instead of one per task
    shared = {"scene": r.share(sc), "clean": None if clean is None else r.share(clean),
              "identify_kw": dict(identify_kw), "simulate_kw": dict(simulate_kw)}
    t0, done = time.perf_counter(), {"tasks": 0, "trials": 0}
    total = sum(len(c.seeds) for c in chunks)

    def on_result(c: Chunk, rec: dict) -> None:
        if rec.get("code") != config["code"]:
            raise ValueError(
                f"worker {rec.get('host')} (pid {rec.get('pid')}) runs other code than this "
                f"client (fingerprint {rec.get('code')} vs {config['code']}): install the "
                "same version of the package on the workers")
        store.save(c.name, rec)
        for t in rec["trials"]:
            tr = TrialResult.from_json(t)
            found[(tr.noise, tr.seed)] = tr
            timing["identify_s"] += tr.seconds
            timing["identified"] += tr.seconds > 0  # noise-free copies took no time
        timing["simulate_s"] += rec["simulate_s"]
        timing["task_s"] += rec["seconds"]
        timing["cpu_s"] += rec.get("cpu_s", 0.0)
        timing["n"] += len(rec["trials"])
        done["tasks"] += 1
        done["trials"] += len(c.seeds)
        el = time.perf_counter() - t0
        eta = el / done["trials"] * (total - done["trials"])
        nf = sum(1 for t in rec["trials"] if t["error"])
        say(f"[{done['tasks']:>3}/{len(chunks)}] noise {c.noise:g} seeds {c.seeds[0]}-"
            f"{c.seeds[-1]}: {len(c.seeds) - nf} ok, {nf} failed, "
            f"simulate {rec['simulate_s']:.1f} s + identify "
            f"{rec['seconds'] - rec['simulate_s']:.1f} s; "
            f"elapsed {_fmt_s(el)}, ETA {_fmt_s(eta)}")

    def on_error(c: Chunk, exc: BaseException) -> None:
        say(f"sweep: task noise {c.noise:g} seeds {c.seeds[0]}-{c.seeds[-1]} was lost "
            f"({type(exc).__name__}: {exc}); rerun the sweep to resume it")

    r.map(_chunk_task, chunks, on_result, shared=shared, on_error=on_error)


__all__ = ["ALT_METRICS", "Chunk", "LevelSummary", "METRICS", "Stat", "SweepResult", "TrialResult",
           "Verdict", "code_fingerprint", "folder_lock", "load_finished", "task_size",
           "parse_noise_levels", "plan_chunks", "run_chunk", "run_sweep", "run_trial",
           "summarize", "summary_table", "trial_metrics", "validate_noise_levels",
           "verdicts", "summary_csv", "trials_csv", "METHODS", "VERDICT_METRICS"]
