"""``modal-harness identify``: identify a user's MCAP file (simulated, imported or measured).

The same stages as ``run`` (:func:`harness.pipeline.identify.identify`: ERA, EMAC/MPC,
CBSI, correction) on a file instead of a simulation. Everything printed or written is
judged without the truth: the Eq. 22 and Eq. 29 residuals, the definiteness of the
generalized matrices and EMAC/MPC per mode. When the file carries a truth record (a
harness simulation), the scores against it are added.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from harness.pipeline.corrections import CORRECTIONS, REFINEMENTS

HELP = ("identify an MCAP experiment file (harness simulation, 'import' or lab data): modal "
        "table, truth-free quality indicators, report and figures")

#: Units of the modal table's columns (SI throughout, docs/mcap-format.md).
COLUMNS = (("mode", ""), ("f |lambda|", "Hz"), ("zeta", "-"), ("MPC", "-"), ("EMAC", "-"),
           ("f_n corr", "Hz"))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="experiment .mcap file (format v1), e.g. from 'simulate' or "
                                "'import'; tests marked pulse or arbitrary")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for identification.json, modes.csv, report.md and figures/ "
                        "(nothing is written without it)")
    p.add_argument("--order", type=int, default=None,
                   help="ERA state dimension, even (default: from a stabilization diagram)")
    p.add_argument("--sensors", default=None,
                   help="comma-separated output indices or names the correction uses "
                        "(default all)")
    p.add_argument("--subset", default="auto",
                   help="modes the correction couples: auto, all or a count")
    p.add_argument("--correction", choices=CORRECTIONS, default="constrained",
                   help="how Eq. 22 is solved: constrained (default: close low-EMAC modes "
                        "joined, generalized mass kept positive definite) or paper (the "
                        "paper's unweighted least squares)")
    p.add_argument("--refine", choices=REFINEMENTS, default="none",
                   help="the coupled modes before CBSI: none (default, ERA's) or ml (their "
                        "maximum-likelihood estimates on the Markov parameters; truss at 5 %% "
                        "noise: coupled-block Xi error 0.035 -> 0.014, docs/uncertainty.md)")


def _f(x: float | None, spec: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def summary(ident) -> dict:
    """Truth-free description of an identification: per physical mode its frequency
    (|lambda| / 2 pi, which is CBSI's sqrt(Om2), and the corrected undamped value, Hz),
    damping ratio, MPC and EMAC; the correction's residuals (Eqs. 22, 29) and
    definiteness."""
    import numpy as np

    cb, cm = ident.cbsi, ident.corrected
    f_cm = np.sqrt(cm.omega2) / (2 * np.pi) if cm is not None else None
    modes = []
    for k in range(ident.modes.n_modes):
        modes.append({
            "mode": k + 1,
            "freq_hz": float(ident.frequencies_hz[k]),
            "zeta": float(ident.damping_ratios[k]),
            "mpc": float(ident.mpc[ident.physical][k]),
            "emac": float(ident.emac[ident.physical][k]),
            "freq_undamped_hz": {
                "cbsi": float(np.sqrt(cb.omega2[k]) / (2 * np.pi)),
                "corrected": None if f_cm is None else float(f_cm[k])},
        })
    trust = ident.trust
    if trust is not None:
        iv = trust.intervals
        for k, m in enumerate(modes):
            m["method"] = trust.methods[k]
            if iv is not None and np.isfinite(iv.freq_hz_lo[k]) and np.isfinite(iv.zeta_lo[k]):
                m["freq_hz_ci90"] = [float(iv.freq_hz_lo[k]), float(iv.freq_hz_hi[k])]
                m["zeta_ci90"] = [float(iv.zeta_lo[k]), float(iv.zeta_hi[k])]
    out = {"era_order": int(ident.era.order), "n_modes": len(modes), "modes": modes,
           "sensors": list(ident.sensors), "subset": list(ident.subset),
           "correction_error": ident.correction_error, "notes": list(ident.notes),
           "units": {"frequency": "Hz", "zeta": "1", "xi": "rad/s"}}
    if cm is not None:
        d = cm.definiteness
        out["residuals"] = {"case": cm.case, "theta_y": float(cm.residual_theta_y),
                            "theta_u": float(cm.residual_theta_u),
                            "consistency": float(cm.residual_consistency),
                            "k_positive_definite": bool(d.k_positive_definite),
                            "m_positive_definite": bool(d.m_positive_definite),
                            "d_positive_semidefinite": bool(d.d_positive_semidefinite)}
        out["xi"] = cm.Xi.tolist()
    if trust is not None:
        out["correction"] = trust.gate.to_json()
        out["verdict"], out["verdict_reason"] = trust.verdict.verdict, trust.verdict.reason
    return out


def table(s: dict) -> str:
    """The modal table; the header's second line gives each column's unit."""
    widths = (4, 11, 8, 6, 6, 10)
    head = " ".join(f"{n:>{w}}" for (n, _), w in zip(COLUMNS, widths, strict=True))
    units = " ".join(f"{('[' + u + ']') if u else '':>{w}}"
                     for (_, u), w in zip(COLUMNS, widths, strict=True))
    lines = [head, units, "-" * len(head)]
    for m in s["modes"]:
        fu = m["freq_undamped_hz"]
        lines.append(f"{m['mode']:>4} {m['freq_hz']:>11.4f} {m['zeta']:>8.5f} {m['mpc']:>6.3f} "
                     f"{m['emac']:>6.3f} {_f(fu['corrected'], '.4f'):>10}")
    lines.append("f |lambda|: the complex mode's natural frequency (= CBSI's sqrt(Om2)); "
                 "f_n corr: the corrected undamped normal mode's ('run' calls it f ident)")
    from harness.pipeline.run_job import correction_lines

    lines += [f"{m['mode']:>4} 90 % intervals: f {m['freq_hz_ci90'][0]:.4f}-"
              f"{m['freq_hz_ci90'][1]:.4f} Hz, zeta {m['zeta_ci90'][0]:.5f}-"
              f"{m['zeta_ci90'][1]:.5f}; reported shape: {m.get('method', '-')}"
              for m in s["modes"] if "freq_hz_ci90" in m]
    lines += correction_lines(s)
    return "\n".join(lines)


def _modes_csv(s: dict) -> str:
    rows = ["mode,freq_hz,zeta,mpc,emac,freq_undamped_cbsi_hz,freq_undamped_corrected_hz"]
    for m in s["modes"]:
        fu = m["freq_undamped_hz"]
        rows.append(f"{m['mode']},{m['freq_hz']!r},{m['zeta']!r},{m['mpc']!r},{m['emac']!r},"
                    f"{fu['cbsi']!r},{'' if fu['corrected'] is None else repr(fu['corrected'])}")
    return "\n".join(rows) + "\n"


def _write(out: Path, exp, ident, s: dict, scores: dict | None, source: str) -> list[Path]:
    import numpy as np

    from harness.data.atomic import write_text
    from harness.data.experiment import unit_label
    from harness.pipeline import figures
    from harness.pipeline.run_job import _stabilization_figure, data_units_line, refine_lines

    out.mkdir(parents=True, exist_ok=True)
    files = [write_text(out / "identification.json", json.dumps(s, indent=2) + "\n"),
             write_text(out / "modes.csv", _modes_csv(s))]
    if scores is not None:
        files.append(write_text(out / "scores.json", json.dumps(scores, indent=2) + "\n"))
    fig = out / "figures"
    figs = {}
    if ident.corrected is not None:
        figs["Corrected modal damping matrix Xi [rad/s]"] = figures.damping_matrix(
            ident.corrected.Xi, "corrected modal damping Xi [rad/s]", fig / "xi_corrected.png")
    k = int(np.argmin(ident.mpc[ident.physical]))
    figs["Most complex identified mode"] = figures.polar_mode(
        ident.modes.c[:, k], list(exp.outputs),
        f"most complex mode: {ident.frequencies_hz[k]:.2f} Hz, MPC "
        f"{ident.mpc[ident.physical][k]:.3f}", fig / "polar_most_complex.png")
    figs["Hankel singular values and stabilization"] = _stabilization_figure(
        ident, Path(source).stem, fig)["fig_stabilization"]
    files += list(figs.values())
    lines = [f"# Identification report: {source}", "",
             f"{len(exp.tests)} test(s), {len(exp.inputs)} input(s) {list(exp.inputs)}, "
             f"{len(exp.outputs)} outputs ({exp.output_quantity}"
             f"{unit_label(exp.output_units)}), dt = {exp.dt:g} s. "
             f"ERA order {s['era_order']}, {s['n_modes']} physical modes.", "",
             data_units_line(exp), "", "```", table(s), "```", ""]
    if s["correction_error"]:
        lines += [f"Correction failed: {s['correction_error']}", ""]
    lines += refine_lines(ident.refine_notes)
    for cap, path in figs.items():
        lines += [f"## {cap}", "", f"![{cap}]({path.relative_to(out).as_posix()})", ""]
    files.append(write_text(out / "report.md", "\n".join(lines)))
    return files


def run(args: argparse.Namespace) -> int:
    import harness
    from harness.pipeline.identify import identify
    from harness.pipeline.run_job import data_units_line

    from .run import parse_sensors, parse_subset

    if args.order is not None and (args.order < 2 or args.order % 2):
        raise ValueError(f"--order must be a positive even number, got {args.order}")
    print(f"reading {args.file}", file=sys.stderr, flush=True)
    exp = harness.read_experiment(args.file)
    print("identifying: ERA -> complex modes -> CBSI -> correction", file=sys.stderr,
          flush=True)
    ident = identify(exp, order=args.order, sensors=parse_sensors(args.sensors, exp.outputs),
                     subset=parse_subset(args.subset), correction=args.correction,
                     refine=args.refine)
    s = summary(ident)
    scores = None
    if exp.truth is not None:
        from harness.pipeline.scoring import score_experiment

        scores = score_experiment(ident, exp)
    print(data_units_line(exp))
    print("frequencies Hz, damping ratios, MPC and EMAC dimensionless")
    print(table(s))
    for note in ident.refine_notes:  # what --refine did (or why it kept ERA's modes)
        print(note)
    if args.out is not None:
        print(f"writing {args.out}", file=sys.stderr, flush=True)
        files = _write(args.out, exp, ident, s, scores, args.file)
        print(f"report: {files[-1]}")
    if s.get("verdict") == "too_noisy":
        print(f"modal-harness identify: error: the data are too noisy for their modes "
              f"({s.get('verdict_reason')})", file=sys.stderr)
        return 3
    explicit = args.sensors is not None or args.subset != "auto"
    if ident.correction_error and explicit:
        # the correction the user asked for failed; with the automatic subset the modes
        # fall back to CBSI / standard and the gates line says why
        print(f"modal-harness identify: error: correction failed: {ident.correction_error}",
              file=sys.stderr)
        return 1
    return 0
