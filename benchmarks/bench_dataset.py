"""Dataset generation: files per second of ``generate_dataset`` against the former path, and
whether the two write the same bytes for the same arguments (issue 12).

The former path (``harness.studies.dataset`` up to commit fbb4538) simulated every
(scene, noise level) task as one ``simulate_batch(scene, seeds, noise=...)`` and wrote its
files; the current one simulates each scene once (``harness.studies.trials.clean_run``)
and adds each file's measurement noise to that run (``with_noise``). The former path is
re-enacted here with today's simulator and writer, so that a byte difference can only come
from the path, and the SHA-256 of every file is compared. Both run in this process first
(``workers=1``: the path's cost alone), then the current one with 2 local workers.

Times are also given in units of a thin LAPACK SVD of a random 2700 x 300 matrix on one
BLAS thread measured alongside (the machines are shared).

Run: ``python -m benchmarks.bench_dataset [--seeds 8] [--scenes spring_mass_3dof,chain]
[--noise 0,0.01]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.units import unit_seconds


def former_path(scene_names: list[str], noise: list[float], seeds: int, out: Path) -> dict:
    """One ``simulate_batch`` per (scene, noise level), as the dataset did before the shared
    run; returns {file name: sha256}."""
    from threadpoolctl import threadpool_limits

    import scenes
    from harness.data.mcap_io import write_experiment
    from harness.runner import sha256_file
    from harness.simulation.mujoco_tests import simulate_batch
    from harness.studies.dataset import plan

    items = plan(scene_names, noise, seeds)
    out.mkdir(parents=True, exist_ok=True)
    sums = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for spec in dict.fromkeys(i.scene for i in items):
            scene = scenes.load(spec.name, **spec.kwargs)
            for nz in dict.fromkeys(i.noise for i in items if i.scene == spec):
                group = [i for i in items if i.scene == spec and i.noise == nz]
                exps = simulate_batch(scene, [i.seed for i in group], noise=nz)
                for it, exp in zip(group, exps, strict=True):
                    sums[it.file] = sha256_file(write_experiment(out / it.file, exp))
    return sums


def current_path(scene_names: list[str], noise: list[float], seeds: int, out: Path,
                 workers: int) -> dict:
    """``generate_dataset``; returns {file name: sha256} from its manifest."""
    from harness.studies.dataset import generate_dataset, load_dataset

    generate_dataset(scene_names, noise, seeds, out, workers=workers)
    return {r.file: r.sha256 for r in load_dataset(out).rows}


def main(argv: list[str] | None = None) -> int:
    """Run both paths, print files/s and the byte comparison; exit 1 when bytes differ."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_dataset", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=8, help="seeds per scene and noise (8)")
    ap.add_argument("--scenes", default="spring_mass_3dof,chain", help="scene specs")
    ap.add_argument("--noise", default="0,0.01", help="noise levels (0,0.01)")
    args = ap.parse_args([] if argv is None else argv)
    names = args.scenes.split(",")
    noise = [float(x) for x in args.noise.split(",")]
    lines, sums = [], {}
    runs = (("former (one simulate_batch per scene and noise), 1 process", None, 1),
            ("current (one run per scene + noise), 1 process", "current", 1),
            ("current, 2 worker processes", "current", 2))
    for label, which, workers in runs:
        with tempfile.TemporaryDirectory() as tmp:
            u0 = unit_seconds()
            t0 = time.perf_counter()
            if which is None:
                got = former_path(names, noise, args.seeds, Path(tmp) / "ds")
            else:
                got = current_path(names, noise, args.seeds, Path(tmp) / "ds", workers)
            wall = time.perf_counter() - t0
            unit = (u0 + unit_seconds()) / 2
        sums[label] = got
        lines.append(f"{label:<62} {len(got):>3} files {wall:>7.2f} s {len(got) / wall:>7.2f} "
                     f"files/s {wall / len(got) / unit:>6.2f} units/file")
    ref = sums[runs[0][0]]
    for label, _, _ in runs[1:]:
        same = sums[label] == ref
        diff = sorted(f for f in ref if sums[label].get(f) != ref[f])
        verdict = f"yes, all {len(ref)} files" if same else f"NO: {diff[:5]}"
        lines.append(f"same bytes as the former path ({label}): {verdict}")
    print(f"dataset: scenes {names}, noise {noise}, {args.seeds} seeds; unit = thin SVD "
          "2700x300 on 1 BLAS thread, measured alongside each run")
    print("\n".join(lines), flush=True)
    return 0 if all(sums[r[0]] == ref for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
