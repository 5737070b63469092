"""``modal-harness dataset``: MCAP files for every (scene, noise, seed) plus a manifest."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HELP = ("simulate a dataset: one MCAP file per scene, noise level and seed, with a manifest "
        "(parallel, deterministic, resumable)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", required=True,
                   help="comma-separated scenes, each 'name' or 'name:key=value:...' "
                        "(e.g. spring_mass_3dof,chain:n=8,random:n=4:seed=2)")
    p.add_argument("--noise", default="0",
                   help="comma-separated noise levels, fractions of each channel's RMS "
                        "(default 0)")
    p.add_argument("--seeds", type=int, default=1,
                   help="number of seeds per scene and noise level: seeds 0..N-1 (default 1)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder (created; an "
                   "existing one generated with the same arguments is resumed)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: CPU count, at most 2; 1 = in-process)")
    p.add_argument("--scheduler", default=None,
                   help="Dask scheduler address (tcp://host:8786), 'local' for a Dask "
                        "LocalCluster or 'processes' (default: a local process pool)")


def _floats(text: str, flag: str) -> list[float]:
    out = []
    for tok in (t.strip() for t in text.split(",") if t.strip()):
        try:
            out.append(float(tok))
        except ValueError:
            raise ValueError(f"{flag}: {tok!r} is not a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    from harness.studies.dataset import MANIFEST_CSV, generate_dataset

    scenes = [s for s in (t.strip() for t in args.scenes.split(",")) if s]
    start = time.perf_counter()
    res = generate_dataset(scenes, _floats(args.noise, "--noise"), args.seeds, args.out,
                           scheduler=args.scheduler, workers=args.workers,
                           progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"{len(res.generated)} file(s) generated, {len(res.skipped)} already present "
          f"({time.perf_counter() - start:.1f} s)")
    print(f"manifest: {res.manifest} (and {res.manifest.parent / MANIFEST_CSV}); read it with "
          f"harness.load_dataset({str(args.out)!r})")
    return 0
