"""The main job: simulate -> MCAP -> read back -> identify -> score -> report."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import scenes
from harness.data.atomic import write_text
from harness.data.experiment import SI_OUTPUT_UNITS, Experiment, unit_label
from harness.data.mcap_io import read_experiment, write_experiment
from harness.errors import HarnessError
from harness.pipeline import figures as plots
from harness.pipeline.corrections import check_refine
from harness.pipeline.identify import Identification, identify
from harness.pipeline.scoring import exact_modes, pair_modes, score_experiment, scores_csv
from harness.runner import Progress, as_progress
from harness.simulation.mujoco_tests import simulate_experiment
from scenes.scene import Scene

DEFAULT_SCENE = "planar_truss_36dof"
#: What a run's folder holds; a folder with anything else is not replaced.
RUN_ENTRIES = frozenset({"data.mcap", "scores.json", "scores.csv", "report.md", "figures"})


@dataclass(frozen=True)
class RunResult:
    """Everything one run produced: the experiment as read back, the identification, the
    scores (the ``scores.json`` dictionary) and the files written (empty without ``out``)."""

    scene: Scene
    experiment: Experiment
    identification: Identification
    scores: dict
    files: dict[str, Path]


def _log(progress, msg: str) -> None:
    as_progress(progress)(msg)


def run(
    scene: str | Scene = DEFAULT_SCENE,
    noise: float = 0.0,
    seed: int = 0,
    sensors: list[int] | None = None,
    out: str | Path | None = None,
    order: int | None = None,
    subset: str | int | list[int] = "auto",
    progress: Progress | bool = False,
    figures: bool = True,
    correction: str = "constrained",
    n_boot: int | None = None,
    boot_workers: int | None = None,
    refine: str = "none",
) -> RunResult:
    """Run one end-to-end test of the identification on a scene.

    Parameters
    ----------
    scene : scene name (see ``modal-harness scenes``) or a :class:`scenes.Scene`.
    noise : measurement noise std as a fraction of each channel's RMS.
    seed : noise seed.
    sensors : output indices the correction uses (default all).
    out : folder for ``data.mcap``, ``scores.json``, ``scores.csv``, ``report.md`` and
        ``figures/*.png``; None keeps everything in memory (the MCAP round trip is skipped).
        It is replaced as a whole when the run succeeds and left as it was when it fails.
    order, subset, correction, refine : see :func:`harness.pipeline.identify.identify`
        (``correction="paper"``: the paper's unweighted solve of Eq. 22; ``refine="ml"``:
        maximum-likelihood estimates of the coupled modes before CBSI).
    progress : a callback taking one line per step (:data:`harness.runner.Progress`), or
        True to print the steps on stderr.
    figures : draw ``figures/*.png`` (about 0.8 s of a truss run); the report lists those
        drawn.
    n_boot : bootstrap replicates of the 90 % intervals (None: ``identify``'s default,
        :data:`harness.pipeline.trust.N_BOOT`; 0: none, the gates, methods and verdict then
        from the point values and the scores without intervals).
    boot_workers : threads of the bootstrap (default the cores available; the results do
        not depend on it), see :func:`harness.pipeline.identify.identify`.
    """
    check_refine(refine)  # before the simulation, not after it
    sc = scenes.load(scene) if isinstance(scene, str) else scene
    if out is None:
        return _run(sc, noise, seed, sensors, None, order, subset, progress, figures,
                    correction, n_boot, boot_workers, refine)
    out = Path(out)
    # built in a hidden sibling and renamed onto ``out`` at the end: a failing run leaves
    # the previous one whole, never new data beside an old report
    with replaced_folder(out) as tmp:
        res = _run(sc, noise, seed, sensors, tmp, order, subset, progress, figures,
                   correction, n_boot, boot_workers, refine)
    files = {k: out / v.relative_to(tmp) for k, v in res.files.items()}
    return dataclasses.replace(res, files=files)


@contextlib.contextmanager
def replaced_folder(out: Path):
    """Yield an empty hidden folder beside ``out``; on success it replaces ``out`` whole.

    On an exception the temporary folder is removed and ``out`` is left as it was. The
    old folder is renamed aside, the new one renamed in, then the old one removed: a
    reader sees the old run or the new one, never a mixture.
    """
    if out.exists():
        if not out.is_dir():
            raise HarnessError(f"{out} is a file, not a folder: choose a folder for the run")
        foreign = sorted(p.name for p in out.iterdir() if p.name not in RUN_ENTRIES)
        if foreign:
            # replacing the folder whole would delete them
            raise HarnessError(f"{out} holds files that are not a run's ({', '.join(foreign[:5])}"
                               f"{', ...' if len(foreign) > 5 else ''}): choose an empty "
                               "folder or the folder of an earlier run")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".run-tmp", dir=out.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755)  # mkdtemp makes it 0700; a run's folder is for sharing
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".run-old",
                                        dir=out.parent))
            os.replace(out, old / out.name)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _run(sc: Scene, noise: float, seed: int, sensors: list[int] | None, out: Path | None,
         order: int | None, subset: str | int | list[int], progress: Progress | bool,
         figures: bool, correction: str = "constrained", n_boot: int | None = None,
         boot_workers: int | None = None, refine: str = "none") -> RunResult:
    t0 = time.perf_counter()
    _log(progress, f"[1/4] simulating {sc.name} ({sc.n} DOF, {sc.n_samples} samples, "
                   f"noise {noise:g}, seed {seed})")
    exp = simulate_experiment(sc, noise=noise, seed=seed)
    files: dict[str, Path] = {}
    if out is not None:
        files["mcap"] = write_experiment(out / "data.mcap", exp)
        exp = read_experiment(out / "data.mcap")
        _log(progress, "[2/4] wrote and read back data.mcap")
    _log(progress, "[3/4] identifying: ERA -> complex modes -> CBSI -> correction")
    boot = {} if n_boot is None else {"n_boot": int(n_boot)}
    ident = identify(exp, order=order, sensors=sensors, subset=subset, seed=seed,
                     correction=correction, boot_workers=boot_workers, refine=refine, **boot)
    scores = score_experiment(ident, exp, noise)
    scores["seed"] = int(seed)
    # what refine did, in the files as on the console (extends the pinned keys)
    scores["refine"] = {"method": refine, "notes": ident.refine_notes}
    scores["wall_time_s"] = round(time.perf_counter() - t0, 3)
    if out is not None:
        _log(progress, "[4/4] writing scores, figures and report")
        files.update(write_report(out, sc, exp, ident, scores, figures=figures))
    return RunResult(sc, exp, ident, scores, files)


def _half_width(ci: list | None) -> str:
    return "" if not ci else f"+-{(ci[1] - ci[0]) / 2:.2g}"


#: The run table's columns: (name, unit); "-" dimensionless.
RUN_COLUMNS = (("mode", "", 4), ("f exact", "Hz", 10), ("f ident", "Hz", 10), ("90%", "Hz", 8),
               ("zeta ex", "-", 8), ("zeta id", "-", 8), ("90%", "-", 8), ("MPC", "-", 6),
               ("MAC std", "-", 8), ("MAC CBSI", "-", 8), ("MAC corr", "-", 8),
               ("method", "", 9))


def data_units_line(exp: Experiment) -> str:
    """One line naming the units of u and y as the experiment records them (or that the
    file does not say: files written before the units keys existed)."""
    if exp.input_units is None and exp.output_units is None:
        return (f"units of u and y: not recorded in the file (harness data are SI: u in N, "
                f"y in {SI_OUTPUT_UNITS[exp.output_quantity]})")
    return (f"units: u{unit_label(exp.input_units) or ' [not recorded]'}, "
            f"y{unit_label(exp.output_units) or ' [not recorded]'} ({exp.output_quantity})")


def correction_lines(d: dict) -> list[str]:
    """The correction's residuals (Eqs. 22, 29), its error and what its gates decided, from
    a dictionary with the ``residuals``, ``correction_error`` and ``correction`` keys (the
    scores, or ``identify``'s truth-free summary)."""
    lines = []
    res = d.get("residuals")
    if res:
        lines.append(f"correction: {res['case']}, Eq. 22 residuals theta_y {res['theta_y']:.2e} "
                     f"theta_u {res['theta_u']:.2e}, Eq. 29 residual {res['consistency']:.2e}, "
                     f"K>0 {res['k_positive_definite']}, M>0 {res['m_positive_definite']}, "
                     f"D>=0 {res['d_positive_semidefinite']}")
    if d.get("correction_error"):
        lines.append(f"correction failed: {d['correction_error']}")
    gate = d.get("correction")
    if gate:
        why = f": {gate['reason']}" if gate["reason"] else ""
        lines.append(f"correction gates (Eqs. 22, 29, Mh > 0, Xi >= 0): {gate['status']}{why}")
    if d.get("verdict"):
        why = f": {d['verdict_reason']}" if d.get("verdict_reason") else ""
        lines.append(f"verdict: {d['verdict']}{why}")
    return lines


def modal_table(scores: dict, exp: Experiment | None = None) -> str:
    """The modal table the CLI prints: one line per paired exact mode, with the 90 %
    half-widths of the identified frequency and damping and the method reported. The
    header's second line gives each column's unit; with ``exp``, a first line gives the
    units of u and y (:func:`data_units_line`)."""
    head = " ".join(f"{n:>{w}}" for n, _, w in RUN_COLUMNS)
    unit_row = " ".join(f"{('[' + u + ']') if u else '':>{w}}"
                        for _, u, w in RUN_COLUMNS).rstrip()
    lines = ([] if exp is None else [data_units_line(exp)]) + [head, unit_row, "-" * len(head)]
    for m in scores["modes"]:
        corr = m["mac"]["corrected"]
        lines.append(
            f"{m['exact'] + 1:>4} {m['freq_hz']['exact']:>10.4f} "
            f"{m['freq_hz']['identified']:>10.4f} {_half_width(m['freq_hz'].get('ci90')):>8} "
            f"{m['zeta']['exact']:>8.5f} {m['zeta']['identified']:>8.5f} "
            f"{_half_width(m['zeta'].get('ci90')):>8} {m['mpc']:>6.3f} "
            f"{m['mac']['standard']:>8.4f} {m['mac']['cbsi']:>8.4f} "
            f"{'-' if corr is None else f'{corr:.4f}':>8} {m.get('method') or '-':>9}"
        )
    if any(m["freq_hz"].get("ci90_of") == "pole" for m in scores["modes"]):
        # The interval covers what was identified; for a mode the correction did not couple
        # that is the complex pole, whose |lambda| differs from the undamped "f exact" by the
        # damping coupling, so a reader must not expect the interval to contain it.
        lines.append("90%: noise-only half-widths; for uncoupled modes f ident is the pole's "
                     "|lambda|/2pi (scores.json freq_hz.exact_pole), not the undamped f exact")
    xe = scores["xi_error"]
    fmt = lambda v: "-" if v is None else f"{v:.3g}"  # noqa: E731
    lines.append("")
    lines.append(f"modal damping matrix error (relative Frobenius): CBSI {fmt(xe['cbsi'])}, "
                 f"corrected {fmt(xe['corrected'])}; off-diagonal: CBSI "
                 f"{fmt(scores['xi_error_offdiag']['cbsi'])}, corrected "
                 f"{fmt(scores['xi_error_offdiag']['corrected'])}")
    xs = scores.get("xi_error_subset") or {}
    if xs.get("corrected") is not None:
        lines.append(f"  on the {len(scores['subset'])} coupled modes alone: CBSI "
                     f"{fmt(xs['cbsi'])}, corrected {fmt(xs['corrected'])}")
    lines += correction_lines(scores)
    reported = [m["mac"].get("reported") for m in scores["modes"]]
    if reported and all(r is not None for r in reported):
        mean = lambda key: sum(m["mac"][key] for m in scores["modes"]) / len(reported)  # noqa: E731
        lines.append(f"mean MAC of the reported shapes {sum(reported) / len(reported):.4f} "
                     f"(standard {mean('standard'):.4f}, CBSI {mean('cbsi'):.4f})")
    if scores["unpaired"]:
        ex = [u for u in scores["unpaired"] if "exact" in u]
        idd = [u for u in scores["unpaired"] if "identified" in u]
        lines.append(f"unpaired: {len(ex)} exact mode(s) "
                     f"{[u['exact'] + 1 for u in ex]}, {len(idd)} identified mode(s)")
    return "\n".join(lines)


def write_report(out: Path, sc: Scene, exp: Experiment, ident: Identification,
                 scores: dict, figures: bool = True) -> dict[str, Path]:
    """scores.json, scores.csv, figures/*.png (unless ``figures`` is False) and report.md."""
    files: dict[str, Path] = {}
    files["scores.json"] = write_text(out / "scores.json", json.dumps(scores, indent=2) + "\n")
    files["scores.csv"] = write_text(out / "scores.csv", scores_csv(scores))
    if not figures:
        files["report"] = write_text(out / "report.md", _report_text(sc, exp, scores, files, out))
        return files
    fig = out / "figures"
    ex = exact_modes(exp.truth)
    cb, cm = ident.cbsi, ident.corrected
    labels = list(exp.outputs)
    vmax = float(np.abs(ex.Xi).max())
    files["fig_xi_exact"] = plots.damping_matrix(
        ex.Xi, f"{sc.name}: exact modal damping Phi^T D Phi", fig / "xi_exact.png", vmax)
    if cm is not None:
        files["fig_xi_corrected"] = plots.damping_matrix(
            cm.Xi, "corrected modal damping Xi", fig / "xi_corrected.png", vmax)
    k = int(np.argmin(ident.mpc[ident.physical]))
    f_k = ident.frequencies_hz[k]
    files["fig_polar"] = plots.polar_mode(
        ident.modes.c[:, k], labels,
        f"most complex mode: {f_k:.2f} Hz, MPC {ident.mpc[ident.physical][k]:.3f}",
        fig / "polar_most_complex.png")
    pairs = pair_modes(cb.phi_y, np.sqrt(cb.omega2), ex)
    inv = {v: e for e, v in pairs.items()}
    if k in inv:
        e = inv[k]
        corrected = None
        if cm is not None:
            pc = pair_modes(cm.phi_y, np.sqrt(cm.omega2), ex)
            corrected = cm.phi_y[:, pc[e]] if e in pc else None
        files["fig_shape"] = plots.mode_shapes(
            ex.phi_s[:, e], cb.phi_y[:, k], corrected, labels,
            f"mode {e + 1} ({f_k:.2f} Hz): exact, CBSI and corrected shape",
            fig / "shape_most_complex.png", units=exp.output_units)
    if cm is not None:
        files["fig_mac"] = plots.mac_matrix(
            ex.phi_s, cm.phi_y, "corrected mode", "exact mode", "MAC: exact vs corrected",
            fig / "mac_corrected.png")
    files.update(_stabilization_figure(ident, sc.name, fig))
    files["report"] = write_text(out / "report.md", _report_text(sc, exp, scores, files, out))
    return files


def _stabilization_figure(ident: Identification, name: str, fig: Path) -> dict[str, Path]:
    """The stabilization diagram the identification chose its order from; for data that
    needed none (noise-free), one computed over the orders up to the one used."""
    import identification as idn

    d = ident.stabilization
    if d is None:
        top = ident.era.order
        d = idn.stabilization(ident.markov, ident.era.dt, list(range(2, top + 9, 2)),
                              rows=ident.era.rows, cols=ident.era.cols)
    path = plots.stabilization([lv.order for lv in d.levels],
                                 [lv.frequency for lv in d.levels],
                                 [lv.stable for lv in d.levels], d.singular_values,
                                 f"{name}: Hankel singular values and stabilization",
                                 fig / "stabilization.png")
    return {"fig_stabilization": path}


def refine_lines(notes: list[str]) -> list[str]:
    """A report's lines on what ``refine`` did (``Identification.refine_notes``), then a
    blank line; none for ``refine="none"``."""
    return [*(f"{n}." for n in notes), ""] if notes else []


def _report_text(sc: Scene, exp: Experiment, scores: dict, files: dict[str, Path],
                 out: Path) -> str:
    rel = {k: v.relative_to(out).as_posix() for k, v in files.items() if k.startswith("fig_")}
    lines = [
        f"# Identification report: {sc.name}",
        "",
        f"{sc.description}. {sc.n} DOF, {len(exp.inputs)} input(s) {list(exp.inputs)}, "
        f"{len(exp.outputs)} {exp.output_quantity} sensors{unit_label(exp.output_units)}, "
        f"dt = {exp.dt:g} s, "
        f"{exp.tests[0].y.shape[0]} samples per test, measurement noise "
        f"{scores['noise']:g} of RMS (seed {scores.get('seed')}).",
        "",
        f"ERA order {scores['era_order']}, {scores['n_identified']} physical modes kept "
        f"(EMAC), correction subset {len(scores['subset'])} lowest-MPC modes.",
        "",
        *refine_lines((scores.get("refine") or {}).get("notes", [])),
        "```",
        modal_table(scores, exp),
        "```",
        "",
    ]
    captions = {
        "fig_xi_exact": "Exact modal damping matrix (the paper's Fig. 2)",
        "fig_xi_corrected": "Corrected modal damping matrix (the paper's Fig. 4)",
        "fig_polar": "Most complex identified mode, magnitude vs phase (the paper's Fig. 3)",
        "fig_shape": "Exact, CBSI and corrected shape of that mode (the paper's Fig. 5)",
        "fig_mac": "MAC of the corrected modes against the exact normal modes",
        "fig_stabilization": "Hankel singular values and stabilization diagram",
    }
    for key, cap in captions.items():
        if key in rel:
            lines += [f"## {cap}", "", f"![{cap}]({rel[key]})", ""]
    return "\n".join(lines)
