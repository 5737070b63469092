"""``modal-harness table1``: the paper's Table 1 on our truss."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = ("reproduce the paper's Table 1 on any scene (default the 36-DOF planar truss, the "
        "paper's example): MPC and MAC vs exact for the standard technique, CBSI and the "
        "corrected modes (over- and under-determined)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?", default="planar_truss_36dof",
                   help="any scene name that 'modal-harness scenes' lists, with its default "
                        "parameters (keywords such as chain:n=3 are not taken here; "
                        "default planar_truss_36dof)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="measurement noise, fraction of each channel's RMS (default 0)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--mpc-max", type=float, default=0.99,
                   help="list the modes with identified MPC below this (default 0.99)")
    p.add_argument("--out", type=Path, default=Path("runs/table1"),
                   help="folder for table1.json/.csv/.md (default runs/table1)")


def run(args: argparse.Namespace) -> int:
    import sys

    import scenes
    from harness.errors import UserError
    from harness.studies.table1 import format_table1, table1, write_table1

    if args.noise < 0:
        raise ValueError(f"--noise must be >= 0, got {args.noise}")
    name, kw = scenes.parse_spec(args.scene)
    if kw:
        # the study builds its scene by name with its default parameters
        raise UserError(f"table1 takes a scene name without keywords, got {args.scene!r}; "
                        f"use {name!r} (its defaults) or one of {', '.join(scenes.names())}")
    if name not in scenes.names():
        raise UserError(f"unknown scene {name!r}; choose one of {', '.join(scenes.names())}")
    print(f"simulating and identifying {args.scene} (noise {args.noise:g})...",
          file=sys.stderr, flush=True)
    t = table1(name, noise=args.noise, seed=args.seed, mpc_max=args.mpc_max)
    print(format_table1(t))
    files = write_table1(t, args.out)
    print(f"\ntable: {files['md']} (also {files['csv'].name}, {files['json'].name})")
    return 0
