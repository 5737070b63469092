"""``modal-harness run``: the main job on one scene."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from harness.pipeline.corrections import CORRECTIONS, REFINEMENTS

HELP = ("simulate a scene, write and read back the MCAP file, identify (ERA, CBSI, correction), "
        "score against the truth and write a report")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?", default="planar_truss_36dof",
                   help="scene name (default: planar_truss_36dof; list them with "
                        "'modal-harness scenes')")
    p.add_argument("--noise", type=float, default=0.0,
                   help="measurement noise std as a fraction of each channel's RMS (default 0)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--sensors", type=str, default=None,
                   help="comma-separated output indices or names the correction uses "
                        "(default all)")
    p.add_argument("--order", type=int, default=None,
                   help="ERA state dimension (default: from the singular values)")
    p.add_argument("--subset", default="auto",
                   help="modes the correction couples: auto (the modes with MPC < 0.85, at "
                        "most two thirds of the sensor count), all, or a count (default auto)")
    p.add_argument("--correction", choices=CORRECTIONS, default="constrained",
                   help="how Eq. 22 is solved: constrained (default: close low-EMAC modes "
                        "joined, generalized mass kept positive definite) or paper (the "
                        "paper's unweighted least squares)")
    p.add_argument("--refine", choices=REFINEMENTS, default="none",
                   help="the coupled modes before CBSI: none (default, ERA's) or ml (their "
                        "maximum-likelihood estimates on the Markov parameters; truss at 5 %% "
                        "noise: coupled-block Xi error 0.035 -> 0.014, docs/uncertainty.md)")
    p.add_argument("--out", type=Path, default=Path("runs/latest"),
                   help="output folder (default runs/latest)")


def parse_sensors(text: str | None, outputs: tuple[str, ...]) -> list[int] | None:
    if text is None:
        return None
    out = []
    for tok in (t.strip() for t in text.split(",") if t.strip()):
        if tok.isdigit():
            out.append(int(tok))
        elif tok in outputs:
            out.append(outputs.index(tok))
        else:
            raise ValueError(f"--sensors: {tok!r} is neither an index nor an output name "
                             f"({', '.join(outputs)})")
    return out


def parse_subset(text: str) -> str | int:
    if text in ("auto", "all"):
        return text
    if text.isdigit() and int(text) > 0:
        return int(text)
    raise ValueError(f"--subset must be auto, all or a positive count, got {text!r}")


def run(args: argparse.Namespace) -> int:
    import scenes
    from harness.pipeline.run_job import modal_table
    from harness.pipeline.run_job import run as run_job

    sc = scenes.load_spec(args.scene)
    result = run_job(sc, noise=args.noise, seed=args.seed,
                     sensors=parse_sensors(args.sensors, sc.output_names), out=args.out,
                     order=args.order, subset=parse_subset(args.subset), progress=True,
                     correction=args.correction,
                     refine=args.refine)
    print(modal_table(result.scores, result.experiment))
    for note in result.identification.refine_notes:  # what --refine did, or why not
        print(note)
    print()
    print(f"report: {result.files['report']}")
    print(f"scores: {result.files['scores.json']} and {result.files['scores.csv']}")
    print(f"data:   {result.files['mcap']}")
    if result.scores.get("verdict") == "too_noisy":
        print(f"modal-harness run: error: the data are too noisy for their modes "
              f"({result.scores.get('verdict_reason')}): lower the noise or record longer",
              file=sys.stderr)
        return 3
    explicit = args.sensors is not None or args.subset != "auto"
    if explicit and result.scores.get("correction_error"):
        # the correction the user asked for failed: nonzero exit, one line why (with the
        # automatic subset the modes fall back to CBSI/standard and the table says so)
        print(f"modal-harness run: error: correction failed: {result.scores['correction_error']}",
              file=sys.stderr)
        return 1
    return 0
