"""What a sweep found: per-trial results, per-level statistics, verdicts, and the files
that report them (``sweep.json``, ``sweep.csv``, ``trials.csv``, ``sweep.png``, ``sweep.md``).

Pure functions of the trial results (nothing here runs a trial); :mod:`harness.studies.sweep`
runs the trials and re-exports these names.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from harness.config.pipeline import MPC_COMPLEX
from harness.data.atomic import write_text

#: The three ways to get normal modes the sweep compares.
METHODS = ("standard", "cbsi", "corrected")

#: Per-trial metrics, in the order of ``trials.csv`` and the summary.
METRICS: tuple[str, ...] = (
    # mean MAC against the exact normal modes over the modes the correction coupled
    # (the low-MPC modes), matched to exact modes by the scorer's pairing
    "mac_low_standard", "mac_low_cbsi", "mac_low_corrected",
    # mean MAC over every paired mode
    "mac_all_standard", "mac_all_cbsi", "mac_all_corrected",
    # relative Frobenius error of Xi: whole model and the block of the coupled modes
    "xi_error_cbsi", "xi_error_corrected",
    "xi_error_subset_cbsi", "xi_error_subset_corrected",
    # median over paired modes of |f_id / f_exact - 1| and |zeta_id / zeta_exact - 1|
    "freq_error_cbsi", "freq_error_corrected", "zeta_error",
    "n_paired", "n_unpaired_exact", "n_unpaired_identified", "n_coupled", "n_low",
    "era_order", "correction_failed",
)

#: The corrections the report puts next to the sweep's own ("corrected": the pipeline's,
#: by default the constrained one): :func:`harness.studies.sweep_alternatives.
#: alternative_corrections`. "paper" (the paper's unweighted solve, the pipeline default
#: until the decision of docs/uncertainty.md section 3) was added after the other two.
ALTERNATIVES = ("weighted", "constrained", "paper")

#: Per-trial metrics of each alternative correction, after :data:`METRICS` in
#: ``trials.csv``: the same quantities with the alternative's suffix; ``*_cbsi_<name>``
#: is CBSI on the alternative's coupled modes (the constrained one may couple more).
ALT_METRICS: tuple[str, ...] = tuple(
    f"{k}_{name}" for name in ALTERNATIVES
    for k in ("mac_low", "mac_all", "xi_error", "xi_error_subset", "mac_low_cbsi",
              "xi_error_subset_cbsi", "correction_failed"))

#: (metric, higher is better) pairs the report uses to decide whether the correction
#: beats CBSI at a noise level.
VERDICT_METRICS: tuple[tuple[str, str, bool], ...] = (
    ("mac_low", "MAC on the low-MPC (coupled) modes", True),
    ("xi_error_subset", "Xi error on the coupled block", False),
)


@dataclass(frozen=True)
class TrialResult:
    """The metrics of one (noise, seed) trial, or the message of its failure.

    ``metrics`` has every key of :data:`METRICS` (None where undefined: a failed trial,
    or corrected metrics when the correction failed); ``coupled_exact`` are the exact
    modes the correction coupled; ``seconds`` is the identification + scoring time.
    """

    noise: float
    seed: int
    metrics: Mapping[str, float | None]
    error: str | None = None
    coupled_exact: tuple[int, ...] = ()
    seconds: float = 0.0

    @property
    def failed(self) -> bool:
        return self.error is not None

    def to_json(self) -> dict:
        d = asdict(self)
        d["metrics"] = dict(self.metrics)
        d["coupled_exact"] = list(self.coupled_exact)
        return d

    @classmethod
    def from_json(cls, d: Mapping) -> TrialResult:
        return cls(noise=float(d["noise"]), seed=int(d["seed"]), metrics=dict(d["metrics"]),
                   error=d.get("error"), coupled_exact=tuple(d.get("coupled_exact", ())),
                   seconds=float(d.get("seconds", 0.0)))


#: Confidence level of the intervals the sweep puts on its own statistics (the median of a
#: metric, the fraction of trials the correction wins).
SWEEP_LEVEL = 0.90


@dataclass(frozen=True)
class Stat:
    """Median and the 10th / 90th percentiles over the trials where a metric is defined,
    and a distribution-free 90 % confidence interval of the median (``median_lo90``,
    ``median_hi90``: order statistics, see :func:`median_interval`; None below 5 trials,
    where no pair of order statistics reaches 90 %)."""

    median: float | None
    p10: float | None
    p90: float | None
    n: int
    median_lo90: float | None = None
    median_hi90: float | None = None


def median_interval(values: np.ndarray, level: float = SWEEP_LEVEL
                    ) -> tuple[float | None, float | None]:
    """Distribution-free ``level`` confidence interval of the population median.

    ``[x_(j), x_(n+1-j)]`` of the sorted sample with the largest ``j`` whose coverage
    ``P(j <= Binomial(n, 1/2) <= n - j) >= level`` (the sign-test interval; Conover,
    *Practical Nonparametric Statistics*, 3rd ed., section 3.2). It assumes nothing about
    the distribution, which matters for the sweep's metrics: an error across Monte Carlo
    trials is skewed and heavy-tailed (a few trials whose correction barely passed).
    Returns (None, None) when even ``[x_(1), x_(n)]`` covers less than ``level`` (n < 5 at
    90 %).
    """
    from scipy.stats import binom

    v = np.sort(np.asarray(values, dtype=float))
    n = v.size
    if n == 0:
        return None, None
    # coverage of [x_(j), x_(n+1-j)] is 1 - 2 P(B <= j - 1); j = 1 is the whole range
    j = int(binom.ppf((1.0 - level) / 2.0, n, 0.5))  # largest j with 2 P(B <= j-1) <= 1-level
    while j >= 1 and 1.0 - 2.0 * binom.cdf(j - 1, n, 0.5) < level:
        j -= 1
    if j < 1:
        return None, None
    return float(v[j - 1]), float(v[n - j])


def fraction_interval(k: int, n: int, level: float = SWEEP_LEVEL
                      ) -> tuple[float | None, float | None]:
    """Clopper-Pearson ``level`` confidence interval of a binomial fraction from ``k``
    successes in ``n`` trials (exact, conservative: its coverage is at least ``level``
    for every true fraction). (None, None) without trials."""
    from scipy.stats import beta

    if n <= 0:
        return None, None
    a = (1.0 - level) / 2.0
    lo = 0.0 if k <= 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k >= n else float(beta.ppf(1.0 - a, k + 1, n - k))
    return lo, hi


@dataclass(frozen=True)
class LevelSummary:
    """One noise level: trials asked for, trials failed, correction failures, statistics,
    per-trial wins of the correction over CBSI."""

    noise: float
    trials: int
    failed: int
    correction_failed: int
    stats: Mapping[str, Stat]
    #: per verdict metric: trials (not failed) where the corrected value is strictly better
    #: than CBSI's; a failed correction counts as not better (the medians skip it instead)
    wins: Mapping[str, int] = field(default_factory=dict)
    #: per alternative correction (:data:`ALTERNATIVES`): trials where it raised
    alt_failed: Mapping[str, int] = field(default_factory=dict)
    #: per verdict metric and alternative, key "<metric>_<alternative>": trials where the
    #: alternative is strictly better than CBSI on its coupled modes
    alt_wins: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    """Where the correction stops beating CBSI on one metric (None: it beats it everywhere)."""

    metric: str
    label: str
    stops_at: float | None
    beats_at: tuple[float, ...]
    text: str


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did and found.

    ``trials`` holds the requested trials found on disk (finished now or earlier);
    ``computed`` counts those run by this call, ``resumed`` those found finished,
    ``missing`` those still missing (a task lost to a worker failure: rerun to resume).
    """

    scene: str
    noise_levels: tuple[float, ...]
    seeds: tuple[int, ...]
    trials: tuple[TrialResult, ...]
    summary: tuple[LevelSummary, ...]
    verdicts: tuple[Verdict, ...]
    computed: int
    resumed: int
    missing: int
    wall_time_s: float
    files: Mapping[str, Path] = field(default_factory=dict)


# --------------------------------------------------------------------------- aggregation

def _stat(values: Sequence[float | None]) -> Stat:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return Stat(None, None, None, 0)
    p10, med, p90 = np.percentile(v, [10, 50, 90])
    lo, hi = median_interval(v)
    return Stat(float(med), float(p10), float(p90), int(v.size), lo, hi)


def _better(corrected: float | None, cbsi: float | None, higher: bool) -> bool:
    """Whether the corrected value is strictly better; a missing value never is."""
    if corrected is None or cbsi is None:
        return False
    return corrected > cbsi if higher else corrected < cbsi


def summarize(trials: Sequence[TrialResult], noise_levels: Sequence[float],
              n_trials: int) -> tuple[LevelSummary, ...]:
    """Per noise level and metric: median, 10th and 90th percentiles, failure counts."""
    out = []
    for nz in noise_levels:
        ts = [t for t in trials if t.noise == nz]
        ok = [t for t in ts if not t.failed]
        stats = {k: _stat([t.metrics.get(k) for t in ok]) for k in METRICS + ALT_METRICS}
        wins = {key: sum(_better(t.metrics.get(f"{key}_corrected"),
                                 t.metrics.get(f"{key}_cbsi"), higher) for t in ok)
                for key, _, higher in VERDICT_METRICS}
        # the alternatives against CBSI on their own coupled modes, keys "<metric>_<name>"
        alt_wins = ({f"{key}_{name}": sum(_better(t.metrics.get(f"{key}_{name}"),
                                                  t.metrics.get(f"{key}_cbsi_{name}"), higher)
                                          for t in ok)
                     for name in ALTERNATIVES for key, _, higher in VERDICT_METRICS})
        alt_failed = {a: sum(1 for t in ok if t.metrics.get(f"correction_failed_{a}"))
                      for a in ALTERNATIVES}
        out.append(LevelSummary(nz, n_trials, sum(t.failed for t in ts),
                                sum(1 for t in ok if t.metrics.get("correction_failed")),
                                stats, wins, alt_failed, alt_wins))
    return tuple(out)


def verdicts(summary: Sequence[LevelSummary]) -> tuple[Verdict, ...]:
    """At which noise level the median corrected metric stops being better than CBSI's.

    "Stops" is the first level where it is not strictly better (no corrected value at
    all counts as not better); levels after it where it is better again are listed.
    """
    out = []
    for key, label, higher in VERDICT_METRICS:
        beats, medians = [], []
        for lv in summary:
            c, b = lv.stats[f"{key}_corrected"].median, lv.stats[f"{key}_cbsi"].median
            beats.append(_better(c, b, higher))
            medians.append((c, b))
        levels = [lv.noise for lv in summary]
        won = tuple(nz for nz, ok in zip(levels, beats, strict=True) if ok)
        if all(beats):
            stop, text = None, (f"{label}: the correction beats CBSI at every level tested "
                                f"(noise {', '.join(f'{x:g}' for x in levels)}).")
        else:
            i = beats.index(False)
            stop, (c, b) = levels[i], medians[i]
            later = [nz for nz in won if nz > stop]
            st_c, st_b = summary[i].stats[f"{key}_corrected"], summary[i].stats[f"{key}_cbsi"]
            why = ("no corrected value there (correction failed or no coupled mode paired)"
                   if c is None else f"median corrected {c:.4g}{_ci_text(st_c)} vs CBSI "
                   f"{_g(b, 4)}{_ci_text(st_b)}")
            text = (f"{label}: the correction stops beating CBSI at noise {stop:g} (first "
                    f"level where its median is not better: {why})")
            text += (f"; it is better again at {', '.join(f'{x:g}' for x in later)}."
                     if later else ".")
        if any(lv.wins for lv in summary):
            text += (" Per trial (a failed correction counts as not better) it is better in "
                     + ", ".join(f"{lv.wins.get(key, 0)}/{lv.trials - lv.failed}"
                                 for lv in summary)
                     + " trials at those levels")
            text += _wins_evidence(summary, key) + "."
        out.append(Verdict(key, label, stop, won, text))
    return tuple(out)


def _ci_text(st: Stat) -> str:
    """' (90 % CI lo-hi)' of a median, or '' when the trials are too few for one."""
    if st.median_lo90 is None or st.median_hi90 is None:
        return ""
    return f" (90 % CI {st.median_lo90:.3g}-{st.median_hi90:.3g})"


def win_intervals(lv: LevelSummary) -> dict[str, list[float | None]]:
    """Per verdict metric: the Clopper-Pearson 90 % interval of the fraction of the level's
    (not failed) trials in which the correction beats CBSI."""
    n = lv.trials - lv.failed
    return {key: list(fraction_interval(lv.wins.get(key, 0), n)) for key in lv.wins}


def _wins_evidence(summary: Sequence[LevelSummary], key: str) -> str:
    """What the per-trial counts say beyond the medians: the win fraction's 90 % interval
    per level, and whether it lies above or below one half."""
    parts = []
    for lv in summary:
        n = lv.trials - lv.failed
        lo, hi = fraction_interval(lv.wins.get(key, 0), n)
        if lo is None or hi is None:
            continue
        side = ("better in most trials" if lo > 0.5 else
                "worse in most trials" if hi < 0.5 else "not distinguishable from even")
        parts.append(f"{lv.noise:g}: {lo:.2f}-{hi:.2f}, {side}")
    if not parts:
        return ""
    return f" (90 % CI of the fraction of trials won, per level: {'; '.join(parts)})"


#: Columns of the printed and reported summary table: (header, metric, transform).
TABLE = (
    ("1-MAC low std", "mac_low_standard", True),
    ("1-MAC low CBSI", "mac_low_cbsi", True),
    ("1-MAC low corr", "mac_low_corrected", True),
    ("Xi blk CBSI", "xi_error_subset_cbsi", False),
    ("Xi blk corr", "xi_error_subset_corrected", False),
    ("Xi CBSI", "xi_error_cbsi", False),
    ("Xi corr", "xi_error_corrected", False),
)


def _err_stat(st: Stat, one_minus: bool) -> tuple[float | None, float | None, float | None]:
    """(median, low, high) of the metric or of 1 - metric (then p90 gives the low end)."""
    if not one_minus:
        return st.median, st.p10, st.p90
    f = lambda x: None if x is None else 1.0 - x  # noqa: E731
    return f(st.median), f(st.p90), f(st.p10)


def _g(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def summary_table(summary: Sequence[LevelSummary], spread: bool = False) -> str:
    """Plain-text table: one row per noise level, medians (optionally [p10, p90])."""
    heads = ["noise", "trials", "failed"] + [h for h, _, _ in TABLE]
    rows = []
    for lv in summary:
        row = [f"{lv.noise:g}", str(lv.trials), str(lv.failed)]
        for _, key, om in TABLE:
            med, lo, hi = _err_stat(lv.stats[key], om)
            row.append(_g(med) + (f" [{_g(lo, 2)}, {_g(hi, 2)}]" if spread else ""))
        rows.append(row)
    w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(heads)]
    line = lambda cells: "  ".join(c.rjust(w[i]) for i, c in enumerate(cells))  # noqa: E731
    return "\n".join([line(heads), "-" * (sum(w) + 2 * (len(w) - 1))] + [line(r) for r in rows])


def summary_csv(summary: Sequence[LevelSummary]) -> str:
    """Long format: one row per (noise level, metric)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["noise", "metric", "median", "p10", "p90", "n", "trials", "failed",
                "correction_failed", "median_lo90", "median_hi90"])
    for lv in summary:
        for k in METRICS + ALT_METRICS:
            st = lv.stats[k]
            w.writerow([lv.noise, k, *("" if v is None else v for v in (st.median, st.p10,
                                                                         st.p90)),
                        st.n, lv.trials, lv.failed, lv.correction_failed,
                        *("" if v is None else v for v in (st.median_lo90, st.median_hi90))])
    return buf.getvalue()


def trials_csv(trials: Sequence[TrialResult]) -> str:
    """One row per trial: noise, seed, every metric, error."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = METRICS + ALT_METRICS
    w.writerow(["noise", "seed", *cols, "seconds", "error"])
    for t in trials:
        w.writerow([t.noise, t.seed, *("" if t.metrics.get(k) is None else t.metrics[k]
                                       for k in cols), f"{t.seconds:.3f}", t.error or ""])
    return buf.getvalue()


def _plot(summary: Sequence[LevelSummary], scene: str, n_trials: int, path: Path) -> Path:
    from harness.pipeline import figures

    x = np.array([lv.noise for lv in summary])
    series = {}
    for label, key, om in (("1 - MAC, low-MPC modes: standard", "mac_low_standard", True),
                           ("1 - MAC, low-MPC modes: CBSI", "mac_low_cbsi", True),
                           ("1 - MAC, low-MPC modes: corrected", "mac_low_corrected", True),
                           ("Xi error, coupled block: CBSI", "xi_error_subset_cbsi", False),
                           ("Xi error, coupled block: corrected", "xi_error_subset_corrected",
                            False)):
        cols = [_err_stat(lv.stats[key], om) for lv in summary]
        # a log axis cannot show 0 or a missing value: NaN leaves a gap
        arr = np.array([[np.nan if v is None or v <= 0 else v for v in c] for c in cols])
        if np.isfinite(arr[:, 0]).any():
            series[label] = (arr[:, 0], arr[:, 1], arr[:, 2])
    if not series:  # every trial failed: a labelled empty plot (log of nothing fails)
        nan = np.full(x.size, np.nan)
        series["no successful trial"] = (nan, nan, nan)
    return figures.curves(x, series, "measurement noise (fraction of channel RMS)",
                          "error (median, 10-90 % band)",
                          f"{scene}: error vs noise ({n_trials} seeds per level)", path,
                          logy="no successful trial" not in series)


def alternatives_table(summary: Sequence[LevelSummary]) -> list[str]:
    """Markdown lines: the pipeline's correction, the weighted, the constrained and the
    paper's one side by side (medians; wins = trials better than CBSI on the same coupled
    modes)."""
    lines = ["## Unweighted, weighted and constrained corrections", "",
             "Same identification per trial, four ways to solve Eq. 22: *pipeline* (the "
             "sweep's own correction: `identify`'s default, the constrained one unless "
             "`correction=\"paper\"` was asked for), *weighted* (the pipeline's groups, "
             "first-order inverse-variance weights from the noise level), *constrained* "
             "(close low-EMAC modes joined to their cluster, generalized mass kept positive "
             "definite), *paper* (the paper's unweighted least squares on the auto subset, "
             "an indefinite mass an error). Xi blk: median coupled-block Xi error (CBSI on "
             "the same block in brackets); wins: trials whose coupled shapes (mean MAC) "
             "beat CBSI's; failed: corrections that raised.", "",
             "| noise | Xi blk pipeline | Xi blk weighted | Xi blk constrained | Xi blk paper | "
             "wins pipeline / weighted / constrained / paper | failed pipeline / weighted / "
             "constrained / paper |", "|---|---|---|---|---|---|---|"]
    for lv in summary:
        s, n = lv.stats, lv.trials - lv.failed

        def blk(name: str, cb: str, s: Mapping[str, Stat] = s) -> str:
            none = Stat(None, None, None, 0)
            return f"{_g(s.get(name, none).median)} ({_g(s.get(cb, none).median)})"

        counts = [lv.correction_failed] + [lv.alt_failed.get(a, 0) for a in ALTERNATIVES]
        lines.append(
            f"| {lv.noise:g} | {blk('xi_error_subset_corrected', 'xi_error_subset_cbsi')} | "
            f"{blk('xi_error_subset_weighted', 'xi_error_subset_cbsi_weighted')} | "
            f"{blk('xi_error_subset_constrained', 'xi_error_subset_cbsi_constrained')} | "
            f"{blk('xi_error_subset_paper', 'xi_error_subset_cbsi_paper')} | "
            f"{lv.wins.get('mac_low', 0)} / {lv.alt_wins.get('mac_low_weighted', 0)} / "
            f"{lv.alt_wins.get('mac_low_constrained', 0)} / "
            f"{lv.alt_wins.get('mac_low_paper', 0)} of {n} | "
            + " / ".join(str(c) for c in counts) + " |")
    return lines + [""]


def _report(res: SweepResult, config: Mapping, timing: Mapping, command: str | None) -> str:
    lines = [f"# Noise-robustness sweep: {res.scene}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [
        f"{len(res.noise_levels)} noise levels x {len(res.seeds)} seeds (seeds "
        f"{res.seeds[0]}..{res.seeds[-1]}); measurement noise std as a fraction of each "
        "channel's RMS. Medians over the trials, [10th, 90th percentile] in brackets "
        "(the trials' spread); the verdicts add the 90 % confidence interval of a median "
        "(order statistics, distribution-free) and of the fraction of trials won "
        "(Clopper-Pearson), with `median_lo90` / `median_hi90` per metric in `sweep.csv` "
        "and `sweep.json` and `wins_fraction_ci90` in `sweep.json`. "
        f"'low' = the modes the correction coupled (MPC < {MPC_COMPLEX:g}), matched to exact "
        "modes by the scorer's pairing; 'Xi blk' = relative Frobenius error of the modal damping "
        "matrix on the block of those modes; 'Xi' = on every mode paired by both methods. "
        "Trials whose correction failed have no corrected values: the corrected medians "
        "skip them (counts in 'correction failed' below), the per-trial counts in the "
        "verdicts count them as not better.",
        "",
        "## Where the correction stops beating CBSI", "",
    ]
    lines += [f"* {v.text}" for v in res.verdicts]
    lines += ["", "## Summary", "", "```", summary_table(res.summary, spread=True), "```", ""]
    lines += alternatives_table(res.summary)
    if "sweep.png" in res.files:
        lines += ["![error vs noise](sweep.png)", ""]
    lines += ["## Other metrics (medians)", "", "| noise | mac_all std / CBSI / corr | "
              "freq err CBSI / corr | zeta err | paired | unpaired exact / ident | coupled "
              "| ERA order | correction failed | coupled exact modes (most common set) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for lv in res.summary:
        s = lv.stats
        sets = Counter(t.coupled_exact for t in res.trials if t.noise == lv.noise
                       and not t.failed)
        common = "-"
        if sets:
            modes, k = sets.most_common(1)[0]
            names = ", ".join(str(e + 1) for e in modes) or "none"
            common = f"{names} ({k} of {sum(sets.values())})"
        lines.append(
            f"| {lv.noise:g} | {_g(s['mac_all_standard'].median, 4)} / "
            f"{_g(s['mac_all_cbsi'].median, 4)} / {_g(s['mac_all_corrected'].median, 4)} | "
            f"{_g(s['freq_error_cbsi'].median)} / {_g(s['freq_error_corrected'].median)} | "
            f"{_g(s['zeta_error'].median)} | {_g(s['n_paired'].median)} | "
            f"{_g(s['n_unpaired_exact'].median)} / {_g(s['n_unpaired_identified'].median)} | "
            f"{_g(s['n_coupled'].median)} | {_g(s['era_order'].median)} | "
            f"{lv.correction_failed} | {common} |")
    failures = [t for t in res.trials if t.failed]
    lines += ["", "## Failures", ""]
    if not failures:
        lines.append("No trial failed.")
    else:
        counts: dict[str, int] = {}
        for t in failures:
            counts[t.error] = counts.get(t.error, 0) + 1
        lines.append(f"{len(failures)} trial(s) failed (recorded, not retried):")
        lines += [f"* {n} x `{msg}`" for msg, n in sorted(counts.items(), key=lambda x: -x[1])]
    lines += ["", "## Run", "",
              f"* this run computed {res.computed} trial(s), found {res.resumed} finished on "
              f"disk (resume), {res.missing} missing; wall time {res.wall_time_s:.1f} s",
              f"* time in tasks (this run, summed over workers): {timing['task_s']:.1f} s "
              f"wall, {timing['cpu_s']:.1f} s CPU"
              + (" (wall well above CPU: the workers waited for cores held by other "
                 "processes)" if timing["task_s"] > 1.5 * timing["cpu_s"] else "")
              + f"; simulation {timing['simulate_s']:.1f} s, "
              f"identification + scoring {timing['identify_s']:.1f} s wall "
              f"({timing['per_trial_s']:.2f} s per identified trial)",
              f"* configuration: `{json.dumps(dict(config))}`",
              "* per-trial metrics: `trials.csv`; per-level statistics: `sweep.csv`, "
              "`sweep.json`; raw task records: `trials/*.json`", ""]
    return "\n".join(lines)


def write_outputs(out: Path, res: SweepResult, config: Mapping, timing: Mapping,
                   command: str | None, figures: bool = True) -> dict[str, Path]:
    files: dict[str, Path] = {}
    doc = {
        "scene": res.scene, "config": dict(config), "noise_levels": list(res.noise_levels),
        "seeds": [res.seeds[0], res.seeds[-1]], "trials_per_level": len(res.seeds),
        "summary": [{"noise": lv.noise, "trials": lv.trials, "failed": lv.failed,
                     "correction_failed": lv.correction_failed,
                     "metrics": {k: asdict(st) for k, st in lv.stats.items()},
                     # trials better than CBSI per verdict metric, the sweep's correction
                     # and ("<metric>_<alternative>") the weighted / constrained ones
                     "wins": dict(lv.wins), "wins_alternatives": dict(lv.alt_wins),
                     # Clopper-Pearson 90 % interval of the fraction won, per "wins" key
                     "wins_fraction_ci90": win_intervals(lv),
                     "correction_failed_alternatives": dict(lv.alt_failed)}
                    for lv in res.summary],
        "verdicts": [asdict(v) for v in res.verdicts],
        "failures": [{"noise": t.noise, "seed": t.seed, "error": t.error}
                     for t in res.trials if t.failed],
        "run": {"computed": res.computed, "resumed": res.resumed, "missing": res.missing,
                "wall_time_s": round(res.wall_time_s, 3),
                "task_wall_s": round(timing["task_s"], 3),
                "task_cpu_s": round(timing["cpu_s"], 3),
                "simulate_wall_s": round(timing["simulate_s"], 3),
                "identify_wall_s": round(timing["identify_s"], 3)},
    }
    files["sweep.json"] = write_text(out / "sweep.json", json.dumps(doc, indent=2) + "\n")
    files["sweep.csv"] = write_text(out / "sweep.csv", summary_csv(res.summary))
    files["trials.csv"] = write_text(out / "trials.csv", trials_csv(res.trials))
    if figures:
        files["sweep.png"] = _plot(res.summary, res.scene, len(res.seeds), out / "sweep.png")
    files["sweep.md"] = write_text(out / "sweep.md", _report(replace(res, files=files), config,
                                                             timing, command))
    return files


__all__ = ["ALTERNATIVES", "ALT_METRICS", "LevelSummary", "METHODS", "METRICS", "Stat",
           "SweepResult", "TrialResult",
           "VERDICT_METRICS", "Verdict", "summarize", "summary_csv", "summary_table",
           "trials_csv", "verdicts", "write_outputs", "alternatives_table", "median_interval",
           "fraction_interval", "win_intervals", "SWEEP_LEVEL"]
