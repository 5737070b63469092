"""The truss noise sweep on an existing Dask scheduler: trials per second with 1, 2 and 4
local single-threaded worker processes, and the speed-up per worker (issue 12).

For each worker count a ``distributed.LocalCluster`` (worker processes, one thread each) is
started here and the same sweep (``harness.studies.sweep.run_sweep``, no figures) is run
through the harness's executor with the cluster's scheduler *address*, i.e. the code path
of ``sweep ... --scheduler tcp://host:port`` on a cluster someone else runs: the sweep's
client connects to it, simulates the truss once on a worker, scatters that run and maps
the identification tasks. The workers import the package before the clock starts (a
cluster that already runs has done so), so the figure is the sweep's throughput, not the
workers' start-up. Trials per second are wall-clock over the whole sweep, the one shared
simulation included (a serial part that bounds the speed-up, Amdahl).

Speed-up is against 1 worker in the same run; per worker it is ``speed-up / workers``
(1.0 = linear). "cores used" is the CPU time the tasks got over the wall time: on a
machine other jobs share it shows whether the workers got the cores at all (a speed-up
cannot exceed it). The machine's cores are stated: with fewer cores than workers the extra
workers only time-share the cores (on 2 cores 4 workers cannot beat 2). Times are also
given in units of a thin LAPACK SVD of a random 2700 x 300 matrix on one BLAS thread,
measured before and after each sweep (the machines are shared; only ratios repeat).

``--cli`` also runs the CLI end to end against the last cluster: ``python -m harness.cli
sweep planar_truss_36dof --scheduler tcp://... --trials 2 --noise 0.01`` in a subprocess,
and checks its exit status and the trials it wrote.

Run: ``python -m benchmarks.bench_dask [--workers 1,2,4] [--trials 12] [--noise 0.01]
[--cli]``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.units import unit_seconds

SCENE = "planar_truss_36dof"


def _warm_up() -> int:
    """On a worker: import what a sweep task imports (a running cluster already has)."""
    import harness.pipeline.identify  # noqa: F401
    import harness.simulation.mujoco_tests  # noqa: F401
    import harness.studies.sweep  # noqa: F401

    return os.getpid()


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def sweep_on(address: str, trials: int, noise: tuple[float, ...], out: Path) -> dict:
    """The sweep through the harness's executor on the scheduler at ``address``."""
    from harness.studies.sweep import run_sweep

    t0 = time.perf_counter()
    res = run_sweep(SCENE, noise, trials, out, scheduler=address, progress=False,
                    figures=False)
    wall = time.perf_counter() - t0
    run = json.loads((out / "sweep.json").read_text()).get("run", {})
    n = len(res.trials)
    return {"wall_s": wall, "trials": n, "failed": sum(t.failed for t in res.trials),
            "trials_per_s": n / wall, "simulate_s": run.get("simulate_wall_s", float("nan")),
            "cores_used": run.get("task_cpu_s", float("nan")) / wall}


def run_cli(address: str, out: Path) -> tuple[int, int, str]:
    """``harness.cli sweep`` against the scheduler at ``address``: (exit status, trials
    written, last stderr line)."""
    cmd = [sys.executable, "-m", "harness.cli", "sweep", SCENE, "--scheduler", address,
           "--trials", "2", "--noise", "0.01", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
    n = 0
    if (out / "sweep.json").exists():
        run = json.loads((out / "sweep.json").read_text()).get("run", {})
        n = int(run.get("computed", 0)) + int(run.get("resumed", 0))
    tail = (res.stderr.strip().splitlines() or [""])[-1]
    return res.returncode, n, tail


def bench(workers: tuple[int, ...], trials: int, noise: tuple[float, ...],
          cli: bool = False) -> list[str]:
    """Run the sweep on a fresh LocalCluster per worker count; the report lines."""
    from distributed import Client, LocalCluster

    lines = [f"machine: {cores()} cores available to this process; sweep: {SCENE}, "
             f"{trials} trials x noise {','.join(f'{x:g}' for x in noise)}, figures off, "
             "one single-threaded worker process per worker"]
    rows = []
    cli_line = ""
    for n in workers:
        with tempfile.TemporaryDirectory() as tmp:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
            try:
                with Client(cluster) as client:
                    client.wait_for_workers(n, timeout=120)
                    client.run(_warm_up)
                u0 = unit_seconds()
                r = sweep_on(cluster.scheduler_address, trials, noise, Path(tmp) / "sweep")
                unit = (u0 + unit_seconds()) / 2
                if cli and n == workers[-1]:
                    code, written, tail = run_cli(cluster.scheduler_address,
                                                  Path(tmp) / "cli")
                    cli_line = (f"CLI: sweep {SCENE} --scheduler {cluster.scheduler_address} "
                                f"--trials 2 --noise 0.01: exit {code}, {written} trials in "
                                f"sweep.json ({'ok' if code == 0 and written == 2 else tail})")
            finally:
                cluster.close()
        rows.append((n, r, unit))
    base = rows[0][1]["trials_per_s"] if rows and rows[0][0] == 1 else float("nan")
    lines.append(f"{'workers':>7} {'wall s':>8} {'trials/s':>9} {'s/trial':>8} "
                 f"{'units/trial':>11} {'speed-up':>9} {'per worker':>10} {'sim s':>6} "
                 f"{'cores used':>10} {'failed':>6}")
    for n, r, unit in rows:
        sp = r["trials_per_s"] / base
        lines.append(f"{n:>7} {r['wall_s']:>8.1f} {r['trials_per_s']:>9.3f} "
                     f"{1 / r['trials_per_s']:>8.2f} {1 / r['trials_per_s'] / unit:>11.1f} "
                     f"{sp:>9.2f} {sp / n:>10.2f} {r['simulate_s']:>6.1f} "
                     f"{r['cores_used']:>10.2f} {r['failed']:>6}")
    lines.append(f"unit: thin SVD 2700x300, 1 BLAS thread = {rows[-1][2] * 1e3:.1f} ms "
                 "(mean of before and after the last sweep)")
    lines.append("cores used: CPU seconds the tasks got over the sweep's wall time (1 per "
                 "busy worker on an idle machine; less when other jobs take the cores)")
    if any(n > cores() for n, _, _ in rows):
        lines.append(f"note: {cores()} cores: worker counts above {cores()} time-share them "
                     "and cannot be faster than "
                     f"{cores()} workers; their row measures the overhead of oversubscription")
    if cli_line:
        lines.append(cli_line)
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_dask", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", default="1,2,4", help="worker counts (1,2,4); the first "
                    "should be 1, the reference of the speed-up")
    ap.add_argument("--trials", type=int, default=12, help="seeds per noise level (12)")
    ap.add_argument("--noise", default="0.01", help="noise levels (0.01)")
    ap.add_argument("--cli", action="store_true",
                    help="also run `harness.cli sweep --scheduler ADDRESS` on the last cluster")
    args = ap.parse_args([] if argv is None else argv)
    workers = tuple(int(x) for x in args.workers.split(","))
    noise = tuple(float(x) for x in args.noise.split(","))
    lines = bench(workers, args.trials, noise, cli=args.cli)
    print("\n".join(lines), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
