"""``modal-harness sweep``: noise-robustness Monte Carlo on a Dask cluster (resumable)."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from harness.pipeline.corrections import REFINEMENTS

HELP = ("Monte Carlo over noise seeds: error statistics of the standard technique, CBSI and "
        "the correction per noise level, on a local Dask cluster or a given scheduler")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene name or spec with keywords, e.g. planar_truss_36dof or "
                                 "chain:n=3 (list them with 'modal-harness scenes')")
    p.add_argument("--noise", default="0,0.005,0.01,0.02,0.05",
                   help="comma-separated measurement noise levels, fractions of each "
                        "channel's RMS (default 0,0.005,0.01,0.02,0.05)")
    p.add_argument("--trials", default="50",
                   help="seeds per noise level (default 50)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="address of an existing Dask scheduler, e.g. tcp://host:8786, "
                        "'local' for a local Dask cluster or 'processes' for a local process "
                        "pool (default: local)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder; an interrupted sweep resumes from it "
                        "(default runs/sweep-SCENE, ':' in a spec written as '_')")
    p.add_argument("--seed0", default="0", help="first seed (default 0)")
    p.add_argument("--workers", default=None,
                   help="local worker processes (default one per core; ignored with "
                        "--scheduler)")
    p.add_argument("--chunk", default=None,
                   help="seeds per task (default: sized to keep every worker busy, at most "
                        "10); the scene is simulated once for the whole sweep")
    p.add_argument("--order", default=None,
                   help="ERA state dimension passed to identify (default: chosen from the "
                        "data)")
    p.add_argument("--rows", default=None,
                   help="ERA block rows passed to identify (default: ERA's)")
    p.add_argument("--cols", default=None,
                   help="ERA block columns passed to identify (default: ERA's)")
    p.add_argument("--refine", choices=REFINEMENTS, default="none",
                   help="refine passed to identify: none (default) or ml (maximum-likelihood "
                        "estimates of the coupled modes before CBSI)")


def _int(name: str, text: str | None, minimum: int) -> int | None:
    """A CLI integer >= minimum, or a ValueError naming the option."""
    if text is None:
        return None
    try:
        v = int(text)
    except ValueError:
        raise ValueError(f"{name} must be an integer, got {text!r}") from None
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def run(args: argparse.Namespace) -> int:
    import scenes
    from harness.errors import UserError
    from harness.runner import to_stderr
    from harness.studies.sweep import parse_noise_levels, run_sweep, summary_table

    # validate everything before a cluster starts: bad input fails at once
    try:
        levels = parse_noise_levels(args.noise)
    except ValueError as exc:
        raise UserError(f"--noise: {exc}") from None
    trials = _int("--trials", args.trials, 1)
    seed0 = _int("--seed0", args.seed0, 0)
    workers = _int("--workers", args.workers, 1)
    chunk = _int("--chunk", args.chunk, 1)
    # a spec such as chain:n=3, as run/simulate/dataset take it; building the scene here
    # refuses an unknown name or keyword before a cluster starts
    name, scene_kw = scenes.parse_spec(args.scene)
    scenes.load(name, **scene_kw)
    if args.scheduler not in (None, "local", "processes") and "://" not in args.scheduler:
        raise ValueError(f"--scheduler must be an address like tcp://host:8786, 'local' or "
                         f"'processes', got {args.scheduler!r}")
    identify_kw = {k: v for k, v in (("order", _int("--order", args.order, 2)),
                                     ("rows", _int("--rows", args.rows, 1)),
                                     ("cols", _int("--cols", args.cols, 1))) if v is not None}
    if args.refine != "none":
        # only when asked: a sweep folder written without it resumes with the same config
        identify_kw["refine"] = args.refine
    out = args.out if args.out is not None else \
        Path("runs") / f"sweep-{args.scene.strip().replace(':', '_')}"
    command = "modal-harness " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if sys.argv and sys.argv[0].endswith("modal-harness") else None
    t0 = time.perf_counter()
    res = run_sweep(name, levels, trials, out, scheduler=args.scheduler, seed0=seed0,
                    n_workers=workers, progress=to_stderr, chunk=chunk, identify_kw=identify_kw,
                    command=command, scene_kw=scene_kw)
    wall = time.perf_counter() - t0
    print(summary_table(res.summary))
    print()
    print("medians over the trials; 1-MAC low = on the modes the correction coupled; "
          "Xi blk = Xi error on their block")
    for v in res.verdicts:
        print(v.text)
    print()
    print(f"computed {res.computed} trial(s), resumed {res.resumed}, missing {res.missing}; "
          f"wall time {wall:.1f} s")
    print(f"report: {res.files['sweep.md']}")
    print(f"table:  {res.files['sweep.csv']} and {res.files['sweep.json']}")
    if "sweep.png" in res.files:
        print(f"plot:   {res.files['sweep.png']}")
    n_failed = sum(lv.failed for lv in res.summary)
    if n_failed:
        print(f"{n_failed} trial(s) failed: see the report", file=sys.stderr)
    # a lost task leaves the sweep incomplete: say so in the exit status (rerun resumes)
    return 1 if res.missing else 0
