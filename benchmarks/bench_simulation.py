"""Simulation throughput on the 36-DOF truss: ``mujoco.rollout`` against a Python loop.

Three ways to run the same B pulse tests (default dt, 16 RK4 sub-steps per sample), timed
interleaved (A B C, A B C, ...) over ``runs`` rounds so that load on a shared machine hits
all of them alike; the ratios are per round:

- ``rollout.rollout``: one ``mujoco.rollout.rollout`` call, one MjData per thread, which
  returns the full state and sensordata at every sub-step (the code before the batch);
- ``batch``: :func:`mujoco_response` as the harness runs it (``mujoco.batch.Batch.rollout``
  recording sensordata only, in bounded segments, one thread per core);
- ``loop``: a Python ``mj_step`` loop, one run after another on one thread.

All three give bit-identical outputs (checked). The scipy exact ZOH recursion is timed once
for scale. BLAS is pinned to one thread (threadpoolctl). Run: ``python -m
benchmarks.bench_simulation``.
"""

from __future__ import annotations

import os
import time

import numpy as np
from threadpoolctl import threadpool_limits


def _old_rollout(model, u: np.ndarray, substeps: int) -> np.ndarray:
    """The pre-batch path: ``mujoco.rollout.rollout`` storing the state at every sub-step."""
    import mujoco
    from mujoco import rollout

    n_b, n, _ = u.shape
    d0 = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d0, x0, spec)
    datas = [mujoco.MjData(model) for _ in range(min(os.cpu_count() or 1, n_b))]
    _, sens = rollout.rollout([model] * n_b, datas, np.tile(x0, (n_b, 1)),
                              np.repeat(u, substeps, axis=1), nstep=n * substeps)
    return sens[:, ::substeps]


def _loop(model, u: np.ndarray, substeps: int) -> np.ndarray:
    import mujoco

    n_b, n, _ = u.shape
    y = np.empty((n_b, n, model.nsensordata))
    for b in range(n_b):
        d = mujoco.MjData(model)
        for k in range(n):
            d.ctrl[:] = u[b, k]
            mujoco.mj_step(model, d)
            # sensordata after a step belongs to the state before it: sample k
            y[b, k] = d.sensordata
            if substeps > 1:
                mujoco.mj_step(model, d, substeps - 1)
    return y


def bench_simulation(n_samples: int = 2000, batch: int = 2, runs: int = 5) -> dict:
    """Times (s) per round of the three methods on ``batch`` truss tests, and the ratios."""
    import scenes
    from harness.simulation.mujoco_tests import (
        compile_model,
        exact_response,
        mujoco_response,
        pulse,
    )

    s = scenes.load("planar_truss_36dof")
    m = compile_model(s, substeps=s.substeps, dt=s.dt)
    u = np.stack([pulse(len(s.inputs), b % len(s.inputs), n_samples) for b in range(batch)])
    methods = {
        "rollout.rollout": lambda: _old_rollout(m, u, s.substeps),
        "batch": lambda: mujoco_response(s, u),
        "loop": lambda: _loop(m, u, s.substeps),
    }
    times: dict[str, list[float]] = {k: [] for k in methods}
    ref = None
    for _ in range(runs):
        for name, fn in methods.items():
            t0 = time.perf_counter()
            y = fn()
            times[name].append(time.perf_counter() - t0)
            if ref is None:
                ref = y
            elif not np.array_equal(y, ref):
                raise AssertionError(f"{name} differs from rollout.rollout")
    t0 = time.perf_counter()
    exact_response(s, u)
    t_exact = time.perf_counter() - t0
    loop = np.array(times["loop"])
    return {"substeps": s.substeps, "n_samples": n_samples, "batch": batch, "times": times,
            "speedup": {k: loop / np.array(v) for k, v in times.items()},
            "exact_s": t_exact}


def main() -> None:
    with threadpool_limits(limits=1):
        for n_samples, batch in ((2000, 2), (1000, 8)):
            r = bench_simulation(n_samples, batch)
            steps = r["batch"] * r["n_samples"] * r["substeps"]
            print(f"truss 36 DOF, {r['batch']} tests x {r['n_samples']} samples x "
                  f"{r['substeps']} RK4 sub-steps (BLAS 1 thread, {os.cpu_count()} cores), "
                  f"{len(r['times']['loop'])} interleaved rounds:")
            print(f"  {'method':16s} {'median s':>9s} {'steps/s':>9s}  speed-up over the loop "
                  "per round")
            for name, ts in r["times"].items():
                med = float(np.median(ts))
                ratios = " ".join(f"{x:.2f}" for x in r["speedup"][name])
                print(f"  {name:16s} {med:9.2f} {steps / med:9.0f}  {ratios}")
            print(f"  scipy exact recursion: {r['exact_s']:.2f} s")


if __name__ == "__main__":
    main()
