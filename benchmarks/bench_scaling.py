"""Cost growth of the identification with DOF, sensors and record length (noise-free chains).

Each case runs in its own process (so its peak memory is its own): the chain scene
(``scenes.load("chain", n=...)``) simulated exactly (``method="exact"``, no MuJoCo), then
``harness.pipeline.identify.identify`` timed on one BLAS thread, its peak resident memory
read from ``/proc/self/status`` (VmHWM, reset before the identification with
``/proc/self/clear_refs``), and its modes scored (``harness.pipeline.scoring``: exact modes
paired by MAC and frequency). Three pairings are counted: with the CBSI pseudo-normal
modes (the harness scoring's ``modes``), with the shapes ``identify`` reports (per mode the
standard, CBSI or corrected one, :meth:`harness.pipeline.trust.Trust.reported_shapes`:
what the user gets, and what the 95 % goal is counted on) and with every corrected mode
(whether or not its gates accepted it). Four sweeps: DOF with every DOF a sensor; sensors at a
fixed DOF; record length at a fixed DOF; DOF for the chain with the root dashpot only
(``dampers=(0,)``). ``identify`` runs with ``n_boot=0`` unless ``--n-boot``. Exponents are
least-squares slopes of log(time) and log(memory) against log(size), fitted within one
regime only (one sequence of SVD passes on one Hankel layout, successful cases:
:func:`regime`), never across the regime changes. Times are CPU times in units of the CPU
time of a thin LAPACK SVD of a random 2700 x 300 matrix measured in each case's process
just before it (the unit, wall, and the load average are recorded beside each case, so a
disturbed row shows and can be re-run alone with ``--child``).

Run: ``python -m benchmarks.bench_scaling [--quick] [--max-dof N] [--plot PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.units import unit_seconds
from identification.era import _MANY_OUTPUTS  # from this many outputs the Hankel is wide

#: (n_dof, n_sensors or 0 for all, n_samples or 0 for the scene's default) per sweep.
DOF_SWEEP = (25, 50, 100, 150, 200, 300, 500, 1000)
SENSOR_SWEEP = (10, 25, 50, 100)  # at 100 DOF
RECORD_SWEEP = (2048, 4096, 8192, 16384)  # at 100 DOF, all sensors
QUICK_DOF = (25, 50, 100, 150)
#: The chain with the root dashpot only (``dampers=(0,)``): no mid-span dashpot mixing the
#: normal modes below the cut-off frequency (docs/scaling.md).
ROOT_ONLY_SWEEP = (100, 300, 500)


@dataclass(frozen=True)
class Case:
    n_dof: int
    n_sensors: int
    n_samples: int
    seconds: float
    peak_mb: float
    base_mb: float
    n_paired: int
    order: int
    hankel: tuple[int, int]
    svd: str
    error: str = ""
    #: exact modes paired with the reported shapes and with the corrected ones (-1: not
    #: measured, e.g. a JSON of an earlier run)
    n_reported: int = -1
    n_corrected: int = -1
    #: the correction's gate status ("accepted", "fallback", "none") and its failed gates
    gate: str = ""
    #: modes reported per method, "standard/cbsi/corrected"
    methods: str = ""
    #: seconds of one more ``identification.correct`` of the same CBSI model, timed alone
    correct_s: float = float("nan")
    #: the time unit (:func:`benchmarks.units.unit_seconds`, 3 repeats) measured in the
    #: child just before its identification, s, and the 1-minute load average then (nan:
    #: not measured, e.g. a JSON of an earlier run): a row whose unit is far from the
    #: run's was disturbed by the machine's load
    unit_s: float = float("nan")
    load1: float = float("nan")
    #: CPU seconds (``time.process_time``) of the identification and of the unit beside
    #: it: the time the fits use, little disturbed by other jobs on the machine
    cpu_s: float = float("nan")
    unit_cpu_s: float = float("nan")
    #: the SVDs of H(0) in order, "r200+r400+t" (randomized with 200 then 400 states
    #: asked, then a thin SVD: ``era._leading_svd_sized`` doubles the states until the
    #: spectrum ends), and their CPU seconds together ("": not recorded)
    svd_passes: str = ""
    svd_cpu_s: float = float("nan")


def _rss_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1]) / 1024
    return float("nan")


def run_one(n_dof: int, n_sensors: int, n_samples: int, n_boot: int = 0,
            root_only: int = 0) -> dict:
    """One case in this process (the child side); returns a JSON-able dict.

    ``n_boot``: bootstrap replicates of the 90 % intervals (``identify``'s default is
    :data:`harness.config.N_BOOT`); 0 measures the identification alone. Each replicate
    is one more SVD of the Hankel: on a noise-free 150-DOF chain 30 replicates were 94 %
    of ``identify``'s time (79 of 84 s, cProfile, loaded machine). ``root_only``: the chain
    with a dashpot at the root spring only (``dampers=(0,)``, plus the end dashpot)."""
    from threadpoolctl import threadpool_limits

    import scenes
    from harness.pipeline.identify import identify
    from harness.pipeline.scoring import score_experiment
    from harness.simulation.mujoco_tests import simulate_experiment

    sensors = None
    if n_sensors and n_sensors < n_dof:
        # Evenly spread, always including the driven last mass (collocation for CBSI).
        sensors = sorted({int(i) for i in np.linspace(0, n_dof - 1, n_sensors).round()})
    extra = {"dampers": (0,)} if root_only else {}
    scene = scenes.load("chain", n=n_dof, sensors=sensors, **extra)
    exp = simulate_experiment(scene, method="exact",
                              n_samples=n_samples or None)
    passes = _record_svd_passes()
    case_unit = unit_seconds(3)
    case_unit_cpu = unit_seconds(3, clock=time.process_time)
    load1 = os.getloadavg()[0]
    with threadpool_limits(limits=1):
        try:
            Path("/proc/self/clear_refs").write_text("5")
        except OSError:
            pass
        base = _rss_mb("VmRSS")
        t0, c0 = time.perf_counter(), time.process_time()
        err = ""
        try:
            ident = identify(exp, n_boot=n_boot)
        except Exception as exc:  # noqa: BLE001 - a failing case is a result, not a crash
            ident, err = None, f"{type(exc).__name__}: {exc}"
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        peak = _rss_mb("VmHWM")
    out = {"n_dof": n_dof, "n_sensors": len(scene.sensors), "n_samples": exp.tests[0].y.shape[0],
           "seconds": seconds, "peak_mb": peak, "base_mb": base, "error": err,
           "n_paired": 0, "order": 0, "hankel": [0, 0], "svd": "",
           "unit_s": case_unit, "load1": load1, "cpu_s": cpu, "unit_cpu_s": case_unit_cpu,
           "svd_passes": "+".join(f"{m[0]}{k}" if m == "randomized" else m[0]
                                  for m, k, _ in passes),
           "svd_cpu_s": sum(t for _, _, t in passes)}
    if ident is not None:
        sc = score_experiment(ident, exp, 0.0)
        p, m = ident.markov.shape[1:]
        out.update(n_paired=len(sc["modes"]), order=int(ident.era.A.shape[0]),
                   hankel=[ident.era.rows * p, ident.era.cols * m], svd=ident.era.svd_method)
        out.update(reported_pairing(ident, exp))
        with threadpool_limits(limits=1):
            out["correct_s"] = _time_correction(ident)
    return out


def _record_svd_passes() -> list[tuple[str, int, float]]:
    """Record every ``identification.era.leading_svd`` call of this process (the child's):
    its method, the states asked and its CPU seconds, appended to the list returned."""
    import identification.era  # noqa: F401 - the package's ``era`` is the function

    era = sys.modules["identification.era"]
    passes: list[tuple[str, int, float]] = []
    inner = era.leading_svd

    def recorded(h, k, *args, **kwargs):
        c0 = time.process_time()
        svd = inner(h, k, *args, **kwargs)
        passes.append((svd.method, int(k), time.process_time() - c0))
        return svd

    era.leading_svd = recorded
    return passes


def reported_pairing(ident, exp) -> dict:
    """Exact normal modes paired (harness scoring's rule: MAC >= 0.5, frequency within
    30 %, Hungarian) with the shapes ``identify`` reports and with the corrected modes,
    the gate status and the methods reported. A reported mode's frequency is the corrected
    one where its shape is, else CBSI's."""
    from harness.pipeline.scoring import exact_modes, pair_modes

    ex = exact_modes(exp.truth)
    cb, cm, tr = ident.cbsi, ident.corrected, ident.trust
    freq = np.sqrt(cb.omega2)
    if cm is not None:
        for k, how in enumerate(tr.methods):
            j = tr.corrected_index(k) if how == "corrected" else None
            if j is not None:
                freq[k] = np.sqrt(cm.omega2[j])
    shapes = tr.reported_shapes(ident.standard, cb, cm)
    counts = "/".join(str(sum(h == w for h in tr.methods))
                      for w in ("standard", "cbsi", "corrected"))
    gate = tr.gate.status + (f" ({','.join(tr.gate.failed_gates)})"
                             if tr.gate.failed_gates else "")
    return {"n_reported": len(pair_modes(shapes, freq, ex)),
            "n_corrected": len(pair_modes(cm.phi_y, np.sqrt(cm.omega2), ex)) if cm else 0,
            "gate": gate, "methods": counts}


def _time_correction(ident) -> float:
    """Seconds of the same correction again (``identification.correct`` of the CBSI model
    with the groups ``identify`` used), alone; nan when there was none."""
    import identification as idn

    groups = [list(ident.subset)] if ident.subset else []
    for note in ident.notes:
        if note.startswith("correction groups (CBSI mode indices): "):
            groups = json.loads(note.split(": ", 1)[1])
    if not groups:
        return float("nan")
    t0 = time.perf_counter()
    try:
        idn.correct(ident.cbsi, sensors=list(ident.sensors), modes=groups)
    except idn.IdentificationError:
        pass
    return time.perf_counter() - t0


def run_case(n_dof: int, n_sensors: int = 0, n_samples: int = 0, timeout: float = 3600,
             n_boot: int = 0, root_only: bool = False) -> Case:
    """One case in a fresh process (its own peak memory)."""
    cmd = [sys.executable, "-m", "benchmarks.bench_scaling", "--child",
           f"{n_dof},{n_sensors},{n_samples},{n_boot},{int(root_only)}"]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return Case(n_dof, n_sensors or n_dof, n_samples, float("nan"), float("nan"),
                    float("nan"), 0, 0, (0, 0), "", f"timeout after {timeout:.0f} s")
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        tail = (res.stderr.strip().splitlines() or ["no output"])[-1]
        return Case(n_dof, n_sensors or n_dof, n_samples, float("nan"), float("nan"),
                    float("nan"), 0, 0, (0, 0), "", f"exit {res.returncode}: {tail}")
    d = json.loads(lines[-1])
    return Case(d["n_dof"], d["n_sensors"], d["n_samples"], d["seconds"], d["peak_mb"],
                d["base_mb"], d["n_paired"], d["order"], tuple(d["hankel"]), d["svd"], d["error"],
                d.get("n_reported", -1), d.get("n_corrected", -1), d.get("gate", ""),
                d.get("methods", ""), d.get("correct_s", float("nan")),
                d.get("unit_s", float("nan")), d.get("load1", float("nan")),
                d.get("cpu_s", float("nan")), d.get("unit_cpu_s", float("nan")),
                d.get("svd_passes", ""), d.get("svd_cpu_s", float("nan")))


def exponent(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log x (nan with fewer than 2 finite points)."""
    xa, ya = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(xa) & np.isfinite(ya) & (xa > 0) & (ya > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(xa[ok]), np.log(ya[ok]), 1)[0])



SIZE_ATTR = {"DOF": "n_dof", "sensors": "n_sensors", "samples": "n_samples"}


def regime(c: Case) -> tuple:
    """The SVD method and Hankel layout of a case, the key its cost law holds within
    (``()`` for a failed case).

    ``identification.era`` picks one of two layouts (``_default_blocks``): with fewer than
    64 outputs (the chain has one input) a Hankel sized from the order, each side at least
    10x it, grown towards half the record within 8e6 entries (about 2800 x 2828 here, its
    block rows varying with the sensors); from 64 outputs a wide one of a few block rows
    (``_wide_blocks``) whose columns span the whole record unless the 8e6-entry budget
    caps them. A capped Hankel loses columns as its rows grow, so it follows another law
    than the whole-record one and is a regime of its own per column count: the cost
    (~ rows x cols x states) changes with each of these."""
    if c.error or not c.svd or not c.hankel[0]:
        return ()
    # The methods of the SVD passes, e.g. "r+r+t" (the states asked left out): a thin SVD
    # preceded by randomized passes of the doubling costs more than the thin SVD alone.
    svd = "+".join(p[0] for p in c.svd_passes.split("+")) if c.svd_passes else c.svd[0]
    rows, cols = c.hankel
    if c.n_sensors < _MANY_OUTPUTS:
        return (svd, "sized from the order")
    blocks = max(1, round(rows / c.n_sensors))
    if blocks + cols >= c.n_samples - 1:
        return (svd, "wide", blocks, "whole record")
    return (svd, "wide", blocks, cols)


def regime_label(key: tuple, cases: list[Case]) -> str:
    """Words for a regime, with the Hankel shapes of its ``cases``, e.g. "thin SVD of a
    3p x 8188 Hankel, whole record"."""
    if not key:
        return "failed"

    def span(v: list[int]) -> str:
        return f"{min(v)}" if min(v) == max(v) else f"{min(v)}-{max(v)}"

    rows = [c.hankel[0] for c in cases]
    cols = [c.hankel[1] for c in cases]
    names = {"t": "thin", "r": "randomized"}
    parts = key[0].split("+")
    if len(parts) == 1:
        svd = f"{names[parts[0]]} SVD"
    else:
        n_r = sum(q == "r" for q in parts)
        svd = (f"{n_r} randomized SVD{'s' if n_r > 1 else ''}"
               + (" then a thin one" if parts[-1] == "t" else ""))
    if key[1] == "sized from the order":
        return f"{svd} of a {span(rows)} x {span(cols)} Hankel"
    tail = "whole record" if key[3] == "whole record" else "columns capped"
    return f"{svd} of a {key[2]}p x {span(cols)} Hankel, {tail}"


def regime_short(key: tuple, cases: list[Case]) -> str:
    """A legend's few words for a regime, e.g. "2 rand.+thin, 3p x 5333 (capped)"."""
    if not key:
        return "failed"
    parts = key[0].split("+")
    n_r = sum(q == "r" for q in parts)
    svd = {(0, True): "thin", (1, False): "rand.", (1, True): "rand.+thin"}.get(
        (n_r, parts[-1] == "t"), f"{n_r} rand." + ("+thin" if parts[-1] == "t" else ""))
    rows = sorted({c.hankel[0] for c in cases})
    cols = sorted({c.hankel[1] for c in cases})
    c_txt = f"{cols[0]}" if len(cols) == 1 else f"{cols[0]}-{cols[-1]}"
    if key[1] == "sized from the order":
        r_txt = f"{rows[0]}" if len(rows) == 1 else f"{rows[0]}-{rows[-1]}"
        return f"{svd}, {r_txt} x {c_txt}"
    return f"{svd}, {key[2]}p x {c_txt}" + (" (capped)" if key[3] != "whole record" else "")


@dataclass(frozen=True)
class Fit:
    """Exponents of time and peak memory fitted over the cases of one regime."""

    key: tuple
    label: str
    cases: tuple[Case, ...]
    time: float
    memory: float
    #: x of the first and last fitted case (DOF, sensors or samples)
    lo: int
    hi: int


def case_units(c: Case, unit: float) -> float:
    """The case's time in units: its CPU time against the unit's CPU time measured in its
    own process just before it when both were measured (a loaded machine inflates wall
    times by whatever share of a core the job got), else its wall time against the unit
    measured beside it, else against the run's."""
    if np.isfinite(c.cpu_s) and np.isfinite(c.unit_cpu_s) and c.unit_cpu_s > 0:
        return c.cpu_s / c.unit_cpu_s
    own = c.unit_s if np.isfinite(c.unit_s) and c.unit_s > 0 else unit
    return c.seconds / own


def fit_regime(cases: list[Case], key: str, unit: float) -> Fit | None:
    """Fit over one regime only: the regime holding the most successful cases (at least
    2; a tie goes to the one reaching the larger size). Time in units (:func:`case_units`);
    ``None`` when no regime has 2 cases."""
    attr = SIZE_ATTR[key]
    groups: dict[tuple, list[Case]] = {}
    for c in cases:
        if regime(c):
            groups.setdefault(regime(c), []).append(c)
    groups = {k: v for k, v in groups.items() if len(v) >= 2}
    if not groups:
        return None
    best = max(groups, key=lambda k: (len(groups[k]), max(getattr(c, attr) for c in groups[k])))
    cs = sorted(groups[best], key=lambda c: getattr(c, attr))
    x = [getattr(c, attr) for c in cs]
    return Fit(best, regime_label(best, cs), tuple(cs),
               exponent(x, [case_units(c, unit) for c in cs]),
               exponent(x, [c.peak_mb for c in cs]), x[0], x[-1])


def fit_lines(cases: list[Case], key: str, unit: float) -> list[str]:
    """The printed fit: the exponents, the range and regime fitted, the cases left out."""
    attr = SIZE_ATTR[key]
    fit = fit_regime(cases, key, unit)
    if fit is None:
        return ["fitted exponents: none (no regime with 2 successful cases)"]
    out = [f"fitted exponents over {fit.lo}-{fit.hi} {key} ({fit.label}; "
           f"{len(fit.cases)} cases): time ~ {key}^{fit.time:.2f}, "
           f"peak memory ~ {key}^{fit.memory:.2f}"]
    left: dict[tuple, list[Case]] = {}
    for c in cases:
        if c not in fit.cases:
            left.setdefault(regime(c), []).append(c)
    for k, cs in left.items():
        out.append(f"  not fitted, {'failed' if not k else 'another regime'}: "
                   f"{', '.join(str(getattr(c, attr)) for c in cs)} {key}"
                   + (f" ({regime_label(k, cs)})" if k else ""))
    return out


def table(title: str, key: str, cases: list[Case], unit: float) -> list[str]:
    """The sweep's rows; "units" is the time against the unit measured beside the case
    (:func:`case_units`: CPU time over the unit's CPU time when measured), "cpu s" the
    CPU time, "unit s" the unit's wall time and "load" the 1-minute load average then."""
    lines = [title, f"{key:>8} {'DOF':>5} {'sensors':>7} {'samples':>7} {'H(0)':>11} {'svd':>10} "
             f"{'order':>5} {'CBSI':>4} {'rep.':>4} {'corr':>4} {'time s':>8} {'cpu s':>7} "
             f"{'svd passes':<14} {'svd s':>6} "
             f"{'units':>7} "
             f"{'corr s':>6} {'peak MB':>8} {'unit s':>6} {'load':>5}  {'gate':<20} "
             f"{'std/cbsi/corr':<13} error"]

    def num(v: int) -> str:
        return "-" if v < 0 else str(v)

    for c in cases:
        val = {"DOF": c.n_dof, "sensors": c.n_sensors, "samples": c.n_samples}[key]
        lines.append(
            f"{val:>8} {c.n_dof:>5} {c.n_sensors:>7} {c.n_samples:>7} "
            f"{c.hankel[0]:>5}x{c.hankel[1]:<5} {c.svd:>10} {c.order:>5} "
            f"{c.n_paired:>4} {num(c.n_reported):>4} {num(c.n_corrected):>4} "
            f"{c.seconds:>8.2f} {c.cpu_s:>7.2f} {c.svd_passes or '-':<14} {c.svd_cpu_s:>6.2f} "
            f"{case_units(c, unit):>7.1f} {c.correct_s:>6.2f} "
            f"{c.peak_mb:>8.0f} {c.unit_s:>6.3f} {c.load1:>5.1f}  {c.gate:<20} "
            f"{c.methods:<13} {c.error[:60]}")
    return lines


def plot(sweeps: dict[str, tuple[str, list[Case]]], path: Path, unit: float = float("nan")
         ) -> Path:
    """The figure: per sweep, time (units) and peak memory against size on log axes, the
    fitted regime's cases filled with the fitted line, other regimes hollow (one marker
    each), failed cases as red crosses; and the pairing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    markers = ("s", "^", "D", "v", "P", "X")
    fig, axes = plt.subplots(3, len(sweeps), figsize=(4.6 * len(sweeps), 11.5), squeeze=False)
    for j, (label, (key, cases)) in enumerate(sweeps.items()):
        attr = SIZE_ATTR[key]
        x = [getattr(c, attr) for c in cases]
        fit = fit_regime(cases, key, unit)
        others: dict[tuple, list[Case]] = {}
        for c in cases:
            if fit is None or c not in fit.cases:
                others.setdefault(regime(c), []).append(c)
        for i, (what, ylabel) in enumerate((("time", "identify time, units"),
                                            ("peak_mb", "peak memory, MB"))):
            def val(c: Case, what: str = what) -> float:
                return case_units(c, unit) if what == "time" else c.peak_mb

            ax = axes[i, j]
            ok = [k for k, c in enumerate(cases) if np.isfinite(val(c))]
            if ok:
                ax.loglog([x[k] for k in ok], [val(cases[k]) for k in ok], "-", color="0.75",
                          lw=0.8, zorder=1)
            if fit is not None:
                fx = [getattr(c, attr) for c in fit.cases]
                fy = [val(c) for c in fit.cases]
                slope = fit.time if what == "time" else fit.memory
                ax.loglog(fx, fy, "o", color="C0", zorder=3,
                          label=f"fitted: {regime_short(fit.key, list(fit.cases))}")
                xs = np.geomspace(fx[0], fx[-1], 20)
                b = np.mean(np.log(fy) - slope * np.log(fx))
                ax.loglog(xs, np.exp(b) * xs ** slope, "--", color="C0", lw=1, zorder=2)
                ax.set_title(f"{label}: {'time' if what == 'time' else 'memory'} ~ "
                             f"{key}^{slope:.2f} over {fit.lo}-{fit.hi} {key}\n"
                             f"{fit.label} ({len(fit.cases)} cases)", fontsize=8.5)
            else:
                ax.set_title(f"{label}: no regime with 2 cases to fit", fontsize=8.5)
            for n, (k, cs) in enumerate(others.items()):
                px = [getattr(c, attr) for c in cs if np.isfinite(val(c))]
                py = [val(c) for c in cs if np.isfinite(val(c))]
                if not px:
                    continue
                if k:
                    ax.loglog(px, py, markers[n % len(markers)], mfc="none",
                              color=f"C{n + 1}", zorder=3,
                              label=f"not fitted: {regime_short(k, cs)}")
                else:
                    ax.loglog(px, py, "x", color="red", zorder=3, label="failed")
            for c, xv in zip(cases, x, strict=True):
                if np.isfinite(val(c)) and (c.error or _goal_count(c) < 0.95 * c.n_dof):
                    last = xv == max(x)
                    ax.annotate(f"{_goal_count(c)}/{c.n_dof}", (xv, val(c)), fontsize=7,
                                xytext=(-4 if last else 4, -10), textcoords="offset points",
                                ha="right" if last else "left")
            ys = [val(c) for c in cases if np.isfinite(val(c)) and val(c) > 0]
            if ys:  # room above the points for the legend: they fill the lower 60 %
                lo, hi = np.log10(min(ys)), np.log10(max(ys))
                width = max(hi - lo, 0.3)
                ax.set_ylim(10 ** (lo - 0.12 * width), 10 ** (hi + 0.75 * width))
            ax.legend(fontsize=6.5, loc="upper left", framealpha=0.9)
            ax.set_ylabel(ylabel)
            _log_ticks(ax, x, key, ticker)
        ax = axes[2, j]
        ax.semilogx(x, [100 * _goal_count(c) / c.n_dof for c in cases], "o-",
                    label="reported shapes")
        ax.semilogx(x, [100 * c.n_paired / c.n_dof for c in cases], "s--", ms=4,
                    label="CBSI pseudo-normal")
        ax.axhline(95, color="k", lw=0.8, ls="--")
        ax.set_ylim(0, 102)
        ax.legend(fontsize=7, loc="lower left")
        _log_ticks(ax, x, key, ticker, y=False)
        ax.set_ylabel("exact modes paired, %")
        ax.set_title(f"{label}: paired (goal 95 %, dashed)", fontsize=8.5)
    cpu = all(np.isfinite(c.cpu_s) for _, cs in sweeps.values() for c in cs if not c.error)
    fig.suptitle("identify() on noise-free chains, one BLAS thread, n_boot=0; time: "
                 + ("CPU time in units of the CPU time" if cpu else "in units")
                 + " of a thin SVD of a random 2700 x 300 matrix measured beside each case; "
                 "exponents fitted within one SVD method and Hankel layout", fontsize=9.5)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def _log_ticks(ax, x: list[int], key: str, ticker, y: bool = True) -> None:
    """Ticks at the sweep's sizes on x and at 1, 2, 5 x 10^k on a log y, plain numbers,
    no minor labels (they collide on short ranges)."""
    ax.set_xticks(sorted(set(x)))
    ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(ticker.NullFormatter())
    ax.tick_params(axis="x", labelsize=7)
    if y:
        ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(ticker.NullFormatter())
    ax.set_xlabel(key)
    ax.grid(True, which="major", alpha=0.3)


def main(argv: list[str] | None = None) -> int:
    """Run the sweeps and print the tables (and the plot with ``--plot``)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_scaling", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="DOF sweep to 150 only, no others")
    ap.add_argument("--max-dof", type=int, default=300,
                    help="largest DOF of the DOF sweep (default 300; 1000 takes long)")
    ap.add_argument("--plot", type=Path, default=None, help="write the figure here (PNG)")
    ap.add_argument("--json", type=Path, default=None, help="write the cases here (JSON)")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="seconds per case before it is reported as a timeout")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="re-print and re-plot the cases of an earlier --json run")
    ap.add_argument("--n-boot", type=int, default=0,
                    help="bootstrap replicates of identify's intervals (default 0: the "
                         "identification alone; each replicate is one more Hankel SVD)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args([] if argv is None else argv)
    if args.child:
        n, p, s, b, r = ([int(v) for v in args.child.split(",")] + [0, 0])[:5]
        print(json.dumps(run_one(n, p, s, b, r)), flush=True)
        return 0
    if args.from_json:
        data = json.loads(args.from_json.read_text())
        unit = data["unit_s"]
        keys = {"DOF (all sensors)": "DOF", "sensors (100 DOF)": "sensors",
                "record (100 DOF)": "samples", "DOF, root dashpot only": "DOF"}
        sweeps = {k: (keys[k], [Case(**{**c, "hankel": tuple(c["hankel"])}) for c in cs])
                  for k, cs in data["sweeps"].items()}
        return _report(sweeps, unit, args)
    unit = unit_seconds()
    dofs = QUICK_DOF if args.quick else tuple(n for n in DOF_SWEEP if n <= args.max_dof)
    sweeps: dict[str, tuple[str, list[Case]]] = {}
    kw = {"timeout": args.timeout, "n_boot": args.n_boot}
    sweeps["DOF (all sensors)"] = ("DOF", [run_case(n, **kw) for n in dofs])
    if not args.quick:
        sweeps["sensors (100 DOF)"] = ("sensors", [run_case(100, p, **kw) for p in SENSOR_SWEEP])
        sweeps["record (100 DOF)"] = ("samples", [run_case(100, 0, s, **kw)
                                                    for s in RECORD_SWEEP])
        sweeps["DOF, root dashpot only"] = ("DOF", [run_case(n, root_only=True, **kw)
                                                    for n in ROOT_ONLY_SWEEP
                                                    if n <= args.max_dof])
    return _report(sweeps, unit, args)


def _report(sweeps: dict[str, tuple[str, list[Case]]], unit: float,
            args: argparse.Namespace) -> int:
    lines = [f"unit: thin SVD of a random 2700 x 300 matrix = {unit:.4f} s (one BLAS thread)"]
    for label, (key, cases) in sweeps.items():
        lines += [""] + table(label, key, cases, unit) + fit_lines(cases, key, unit)
    units = [c.unit_s for _, cs in sweeps.values() for c in cs if np.isfinite(c.unit_s)]
    if units:
        lines.append(f"unit beside the cases: {min(units):.4f} .. {max(units):.4f} s "
                     f"(max/min {max(units) / min(units):.2f}; a row whose unit is far "
                     "from the others' was disturbed)")
    print("\n".join(lines))
    if args.json and not args.from_json:
        # Before the figure, so that a plotting failure cannot lose a long run's cases.
        data = {k: [c.__dict__ for c in cs] for k, (_, cs) in sweeps.items()}
        tmp = args.json.with_suffix(".tmp.json")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps({"unit_s": unit, "sweeps": data}, indent=1))
        tmp.replace(args.json)
    if args.plot:
        print(f"figure: {plot(sweeps, args.plot, unit)}")
    # Issue 12's goal, counted on the reported shapes (what identify gives the user)
    goal = [(label, c) for label, (_, cs) in sweeps.items() for c in cs
            if c.n_dof == 300 and c.n_sensors == c.n_dof]
    for label, c in goal:
        print(f"goal (300 DOF, >= 95 % paired on the reported shapes, <= 4 GB), {label}: "
              f"{_goal_count(c)}/{c.n_dof} reported ({c.n_paired} CBSI), "
              f"{c.peak_mb / 1024:.2f} GB: "
              f"{'met' if _goal_met(c) else 'missed'}")
    ok = any(_goal_met(c) for _, c in goal) if goal else True
    return 0 if ok else 1


def _goal_count(c: Case) -> int:
    """Exact modes paired with the reported shapes (the CBSI count for an earlier JSON)."""
    return c.n_paired if c.n_reported < 0 else c.n_reported


def _goal_met(c: Case) -> bool:
    return not c.error and _goal_count(c) >= 0.95 * c.n_dof and c.peak_mb <= 4096


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
