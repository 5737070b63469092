"""Regression suite: fixed scene/noise/seed cases scored against committed baselines.

Each :class:`Case` runs the whole pipeline (:func:`harness.pipeline.run_job.run`, in memory) and
reduces its scores to a handful of scalar metrics (:data:`METRICS`). A baseline file
``harness/baselines/<case>.json`` holds the metric values and, per metric, the direction
(higher or lower is better) and the tolerance. :func:`compare` judges a new run against a
baseline: a metric is *worse* when it moved in the bad direction by more than
``abs + rel * |baseline|``; improvements beyond the same band are reported as *better* and
never fail the suite.

The pipeline is deterministic (seeded noise, seeded randomized SVD), so on one machine a
re-run reproduces the baseline to rounding; the tolerances absorb BLAS / platform
differences, not run-to-run noise.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from harness.config.pipeline import MPC_COMPLEX
from harness.data.atomic import write_text

#: Where the committed baselines live (package data, see pyproject.toml).
BASELINE_DIR = Path(__file__).parent / "baselines"
#: Baseline file layout version (bump when the metric definitions change meaning).
BASELINE_VERSION = 1
#: Exact modes below this MPC count as "complex" (the one low-MPC threshold,
#: :data:`harness.config.pipeline.MPC_COMPLEX`): the modes the paper's correction is about.
LOW_MPC = MPC_COMPLEX
METHODS = ("standard", "cbsi", "corrected")

HIGHER, LOWER = "higher", "lower"
OK, BETTER, WORSE, NEW = "ok", "better", "WORSE", "new"


@dataclass(frozen=True)
class Case:
    """One regression case: a scene (with factory keywords), a noise level and a seed.

    ``fast`` cases run in about a second each and form the subset ``make test`` runs;
    ``options`` go to :func:`harness.pipeline.run_job.run` (e.g. ``{"subset": "all"}``).
    """

    name: str
    scene: str
    noise: float
    seed: int
    fast: bool
    scene_kwargs: Mapping[str, object] = field(default_factory=dict)
    options: Mapping[str, object] = field(default_factory=dict)


#: The fixed suite. The noisy 3-DOF and chain cases identify only some modes today
#: (the noise-floor order choice keeps ~280 states on these short records); they pin that
#: state so a fix shows up as "better" and a further loss as "WORSE".
CASES: tuple[Case, ...] = (
    Case("spring_mass_3dof-noise0-seed0", "spring_mass_3dof", 0.0, 0, fast=True),
    Case("spring_mass_3dof-noise0.01-seed1", "spring_mass_3dof", 0.01, 1, fast=True),
    Case("chain-noise0-seed0", "chain", 0.0, 0, fast=True),
    Case("chain-noise0.005-seed1", "chain", 0.005, 1, fast=True),
    Case("random-noise0-seed0", "random", 0.0, 0, fast=True, scene_kwargs={"seed": 0, "n": 6}),
    Case("planar_truss_36dof-noise0-seed0", "planar_truss_36dof", 0.0, 0, fast=False),
    Case("planar_truss_36dof-noise0.01-seed0", "planar_truss_36dof", 0.01, 0, fast=False),
)


@dataclass(frozen=True)
class Metric:
    """A scalar reduced from a scores dict, with its good direction and tolerance.

    The allowed change is ``abs_tol + rel_tol * |baseline|``.
    """

    name: str
    direction: str
    abs_tol: float
    rel_tol: float
    extract: Callable[[dict], float | None]
    description: str


def _modes(scores: dict) -> list[dict]:
    return scores.get("modes", [])


def _mode_values(scores: dict, method: str, low_mpc: bool = False) -> list[float]:
    from harness.pipeline.scoring import Scores

    typed = Scores.from_dict(scores)
    # the exact MPC selects the low-MPC modes: the set must not move with the noise
    modes = typed.low_mpc_modes(LOW_MPC) if low_mpc else typed.modes
    vals = [m.mac(method) for m in modes]
    return [float(v) for v in vals if v is not None and math.isfinite(v)]


def _min(vals: Sequence[float]) -> float | None:
    return min(vals) if vals else None


def _mean(vals: Sequence[float]) -> float | None:
    return sum(vals) / len(vals) if vals else None


def _nested(scores: dict, key: str, sub: str) -> float | None:
    v = (scores.get(key) or {}).get(sub)
    return None if v is None or not math.isfinite(v) else float(v)


def _freq_err_max(scores: dict) -> float | None:
    errs = [abs(m["freq_hz"]["identified"] / m["freq_hz"]["exact"] - 1.0)
            for m in _modes(scores)]
    return _max(errs)


def _zeta_err_max(scores: dict) -> float | None:
    errs = [abs(m["zeta"]["identified"] - m["zeta"]["exact"]) for m in _modes(scores)]
    return _max(errs)


def _max(vals: Sequence[float]) -> float | None:
    return max(vals) if vals else None


def _spurious(scores: dict) -> float:
    return float(sum(1 for u in scores.get("unpaired", []) if "identified" in u))


def _metrics() -> tuple[Metric, ...]:
    # MAC is bounded by 1 and sits at 0.99..1 here: an absolute band. Errors span decades
    # (4e-4 .. 0.7): a relative band plus a small absolute floor for the near-zero ones.
    # Counts are exact: losing a paired mode is always a regression.
    out = [Metric("n_paired", HIGHER, 0, 0,
                  lambda s: float(s.get("n_paired_all", len(_modes(s)))),
                  "exact modes paired with an identified mode"),
           Metric("n_spurious", LOWER, 0, 0, _spurious,
                  "identified modes that match no exact mode")]
    for meth in METHODS:
        out += [
            Metric(f"mac_min.{meth}", HIGHER, 2e-3, 0,
                   lambda s, m=meth: _min(_mode_values(s, m)),
                   f"lowest MAC ({meth}) over the paired modes"),
            Metric(f"mac_mean.{meth}", HIGHER, 1e-3, 0,
                   lambda s, m=meth: _mean(_mode_values(s, m)),
                   f"mean MAC ({meth}) over the paired modes"),
            Metric(f"mac_mean_low_mpc.{meth}", HIGHER, 2e-3, 0,
                   lambda s, m=meth: _mean(_mode_values(s, m, low_mpc=True)),
                   f"mean MAC ({meth}) over the paired modes with exact MPC < {LOW_MPC}"),
        ]
    for key, sub in (("xi_error", "cbsi"), ("xi_error", "corrected"),
                     ("xi_error_subset", "corrected"), ("xi_error_offdiag", "corrected")):
        out.append(Metric(f"{key}.{sub}", LOWER, 2e-3, 0.1,
                          lambda s, k=key, b=sub: _nested(s, k, b),
                          f"relative Frobenius error of Xi ({key}, {sub})"))
    out += [
        Metric("freq_rel_err_max", LOWER, 5e-4, 0.1, _freq_err_max,
               "largest |f_identified / f_exact - 1| over the paired modes"),
        Metric("zeta_err_max", LOWER, 5e-4, 0.1, _zeta_err_max,
               "largest |zeta_identified - zeta_exact| over the paired modes"),
    ]
    return tuple(out)


#: The metrics every case is judged on (name -> definition in :func:`_metrics`).
METRICS: tuple[Metric, ...] = _metrics()
_METRIC_BY_NAME = {m.name: m for m in METRICS}


@dataclass(frozen=True)
class Row:
    """One line of the diff table."""

    metric: str
    baseline: float | None
    now: float | None
    tolerance: str
    verdict: str


@dataclass(frozen=True)
class CaseReport:
    """A case's metrics, its rows against the baseline and how long the run took."""

    case: Case
    metrics: dict[str, float | None]
    rows: tuple[Row, ...]
    seconds: float
    error: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def failed(self) -> bool:
        return self.error is not None or any(r.verdict == WORSE for r in self.rows)


def select_cases(names: Iterable[str] | None = None, fast: bool = False) -> tuple[Case, ...]:
    """The cases to run: all of them, the fast ones, or those named (in suite order).

    Raises
    ------
    ValueError
        For a name that is not a case, listing the valid ones.
    """
    cases = CASES
    if names is not None:
        wanted = [n.strip() for n in names if n.strip()]
        known = {c.name for c in CASES}
        bad = [n for n in wanted if n not in known]
        if bad:
            raise ValueError(f"unknown regression case(s) {', '.join(bad)}; choose from "
                             f"{', '.join(c.name for c in CASES)}")
        cases = tuple(c for c in CASES if c.name in wanted)
    if fast:
        cases = tuple(c for c in cases if c.fast)
    return cases


def paired_modes(scores: dict) -> tuple[int, ...]:
    """Exact-mode indices the scorer paired with an identified mode."""
    return tuple(int(m["exact"]) for m in _modes(scores))


def metrics_from_scores(scores: dict,
                        modes: Iterable[int] | None = None) -> dict[str, float | None]:
    """All :data:`METRICS` of one scores dict (None where a metric is undefined).

    ``modes`` restricts the per-mode aggregates (MAC, frequency and damping errors) to
    those exact modes; ``n_paired`` and the whole-model Xi errors are not restricted.
    """
    if modes is not None:
        keep = set(modes)
        scores = {**scores, "modes": [m for m in _modes(scores) if m["exact"] in keep],
                  "n_paired_all": len(_modes(scores))}
    out = {}
    for m in METRICS:
        v = m.extract(scores)
        out[m.name] = None if v is None or not math.isfinite(v) else float(v)
    return out


def run_case(case: Case) -> tuple[dict, float]:
    """Run one case in memory; returns (scores dict, wall seconds)."""
    import scenes
    from harness.pipeline import run_job as pipeline

    t0 = time.perf_counter()
    scene = scenes.load(case.scene, **dict(case.scene_kwargs))
    result = pipeline.run(scene, noise=case.noise, seed=case.seed, **dict(case.options))
    return result.scores, time.perf_counter() - t0


def baseline_path(case: Case, directory: str | os.PathLike | None = None) -> Path:
    return Path(directory or BASELINE_DIR) / f"{case.name}.json"


def load_baseline(case: Case, directory: str | os.PathLike | None = None) -> dict | None:
    """The stored baseline of ``case`` (None when there is none yet)."""
    path = baseline_path(case, directory)
    if not path.exists():
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("version") != BASELINE_VERSION:
        raise ValueError(f"{path}: baseline version {data.get('version')!r}, this code "
                         f"expects {BASELINE_VERSION}; regenerate the baselines "
                         "(run_suite(..., update=True))")
    return data


def baseline_document(case: Case, metrics: Mapping[str, float | None],
                      modes: Sequence[int] = ()) -> dict:
    """The JSON document ``--update`` writes: the case, the paired exact modes and, per
    metric, value, direction and tolerance."""
    return {
        "paired_modes": [int(e) for e in modes],
        "version": BASELINE_VERSION,
        "case": case.name,
        "scene": case.scene,
        "scene_kwargs": dict(case.scene_kwargs),
        "noise": case.noise,
        "seed": case.seed,
        "options": dict(case.options),
        "fast": case.fast,
        "metrics": {
            m.name: {"value": metrics.get(m.name), "direction": m.direction,
                     "abs_tol": m.abs_tol, "rel_tol": m.rel_tol, "description": m.description}
            for m in METRICS
        },
    }


def write_baseline(case: Case, metrics: Mapping[str, float | None],
                   directory: str | os.PathLike | None = None,
                   modes: Sequence[int] = ()) -> Path:
    """Write ``<directory>/<case>.json`` atomically (sorted keys: stable diffs in git)."""
    doc = baseline_document(case, metrics, modes)
    return write_text(baseline_path(case, directory),
                      json.dumps(doc, indent=2, sort_keys=True) + "\n")


def _judge(base: float | None, now: float | None, direction: str, abs_tol: float,
           rel_tol: float) -> str:
    if base is None and now is None:
        return OK
    if base is None:
        return BETTER  # a metric that became defined (e.g. a mode now pairs)
    if now is None:
        return WORSE  # it was defined and is gone: the case lost what it measured
    allowed = abs_tol + rel_tol * abs(base)
    delta = now - base if direction == HIGHER else base - now
    if delta < -allowed:
        return WORSE
    if delta > allowed:
        return BETTER
    return OK


def _tol_text(abs_tol: float, rel_tol: float) -> str:
    if abs_tol == 0 and rel_tol == 0:
        return "exact"
    parts = [f"{abs_tol:.0e}"] if abs_tol else []
    if rel_tol:
        parts.append(f"{100 * rel_tol:g}%")
    return "+".join(parts)


def compare(baseline: Mapping, metrics: Mapping[str, float | None]) -> tuple[Row, ...]:
    """Rows of the diff table: every metric of the baseline and every new metric.

    The direction and tolerance come from the baseline file (what was committed), so a
    tolerance is changed deliberately with ``--update``, not by editing code alone.
    """
    rows = []
    stored = baseline.get("metrics", {})
    for name, spec in stored.items():
        now = metrics.get(name)
        verdict = _judge(spec.get("value"), now, spec["direction"], spec["abs_tol"],
                         spec["rel_tol"])
        rows.append(Row(name, spec.get("value"), now, _tol_text(spec["abs_tol"],
                        spec["rel_tol"]), verdict))
    for name, now in metrics.items():
        if name not in stored:
            m = _METRIC_BY_NAME.get(name)
            tol = _tol_text(m.abs_tol, m.rel_tol) if m else "-"
            rows.append(Row(name, None, now, tol, NEW))
    return tuple(rows)


def _judge_against(baseline: Mapping, scores: dict) -> tuple[tuple[Row, ...], tuple[str, ...]]:
    """Rows like for like: the per-mode aggregates over the modes paired in both.

    A mode that newly pairs must not lower "min MAC" and read as a regression, and a lost
    mode is caught by ``n_paired`` (exact) and named in the notes.
    """
    before, now = set(baseline.get("paired_modes", [])), set(paired_modes(scores))
    notes = []
    if before != now:
        if before - now:
            notes.append(f"exact mode(s) no longer paired: {sorted(e + 1 for e in before - now)}")
        if now - before:
            notes.append(f"exact mode(s) newly paired: {sorted(e + 1 for e in now - before)}")
        notes.append(f"per-mode metrics over the {len(before & now)} mode(s) paired in both; "
                     "the Xi errors cover every paired mode, so they compare different sets")
    metrics = metrics_from_scores(scores, before & now)
    return compare(baseline, metrics), tuple(notes)


def evaluate(case: Case, scores: dict, seconds: float = 0.0,
             directory: str | os.PathLike | None = None) -> CaseReport:
    """Judge one case's scores against its stored baseline."""
    metrics = metrics_from_scores(scores)
    baseline = load_baseline(case, directory)
    if baseline is None:
        return CaseReport(case, metrics, (), seconds,
                          error=f"no baseline {baseline_path(case, directory)}; record it "
                                "(run_suite(..., update=True))")
    rows, notes = _judge_against(baseline, scores)
    return CaseReport(case, metrics, rows, seconds, notes=notes)


def run_suite(cases: Sequence[Case], directory: str | os.PathLike | None = None,
              update: bool = False,
              progress: Callable[[str], None] | None = None) -> tuple[CaseReport, ...]:
    """Run ``cases`` and compare each with its baseline; with ``update`` rewrite them.

    With ``update`` the reports still hold the rows against the previous baseline (what
    the update changes); a case that raises is reported with ``error`` and, under
    ``update``, leaves its old baseline untouched.
    """
    from threadpoolctl import threadpool_limits

    reports = []
    # one BLAS thread: on 2 cores more threads only contend (see tests/conftest.py), and
    # runtimes stay comparable between the CLI and the test suite
    with threadpool_limits(limits=1, user_api="blas"):
        for case in cases:
            if progress:
                progress(f"running {case.name} ...")
            try:
                scores, seconds = run_case(case)
            except Exception as exc:  # a crash is a regression too: report it, go on
                reports.append(CaseReport(case, {}, (), 0.0,
                                          error=f"run failed: {type(exc).__name__}: {exc}"))
                continue
            report = evaluate(case, scores, seconds, directory)
            if update:
                write_baseline(case, report.metrics, directory, paired_modes(scores))
                # keep the rows against the old baseline: they show what the update changed
                report = CaseReport(case, report.metrics, report.rows, seconds,
                                    notes=report.notes)
            reports.append(report)
    return tuple(reports)


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    if float(v).is_integer() and abs(v) < 1e6:
        return f"{int(v)}"
    return f"{v:.6g}"


def format_report(report: CaseReport, only_changes: bool = False) -> str:
    """The diff table of one case: metric, baseline, now, tolerance, verdict."""
    status = "FAIL" if report.failed else "pass"
    lines = [f"== {report.case.name} ({report.seconds:.1f} s): {status}"]
    if report.error:
        lines.append(f"   {report.error}")
    lines += [f"   note: {n}" for n in report.notes]
    # a metric undefined before and now (e.g. no low-MPC mode paired) says nothing
    rows = [r for r in report.rows if r.baseline is not None or r.now is not None]
    hidden = len(report.rows) - len(rows)
    if only_changes:
        rows = [r for r in rows if r.verdict != OK]
    if rows:
        w = max(len("metric"), *(len(r.metric) for r in rows))
        lines.append(f"   {'metric':<{w}}  {'baseline':>12}  {'now':>12}  {'tolerance':>10}  "
                     "verdict")
        for r in rows:
            lines.append(f"   {r.metric:<{w}}  {_fmt(r.baseline):>12}  {_fmt(r.now):>12}  "
                         f"{r.tolerance:>10}  {r.verdict}")
    if hidden and not only_changes:
        lines.append(f"   ({hidden} metric(s) undefined in the baseline and now)")
    return "\n".join(lines)


def summary(reports: Sequence[CaseReport]) -> str:
    """One line: how many cases passed, metrics got worse / better."""
    worse = sum(r.verdict == WORSE for rep in reports for r in rep.rows)
    better = sum(r.verdict == BETTER for rep in reports for r in rep.rows)
    failed = [rep.case.name for rep in reports if rep.failed]
    total = sum(rep.seconds for rep in reports)
    text = (f"{len(reports) - len(failed)}/{len(reports)} case(s) passed, {worse} metric(s) "
            f"worse, {better} better ({total:.1f} s)")
    if failed:
        text += f"; failed: {', '.join(failed)}"
    return text


__all__ = ["BASELINE_DIR", "CASES", "METRICS", "Case", "CaseReport", "Metric", "Row",
           "baseline_path", "compare", "evaluate", "format_report", "load_baseline",
           "metrics_from_scores", "paired_modes", "run_case", "run_suite", "select_cases",
           "summary", "write_baseline"]
