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
for scale. Last, where ``harness.run``'s simulation goes: ``simulate_experiment`` of the
truss at 1 % noise (the call ``harness.run`` makes) against the time inside MuJoCo's
``Batch.rollout``, in units (:mod:`benchmarks.units`). BLAS is pinned to one thread
(threadpoolctl). Run: ``python -m benchmarks.bench_simulation``.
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


def bench_experiment(runs: int = 3) -> dict:
    """Median s of ``simulate_experiment`` (truss, 1 % noise) and of the ``Batch.rollout``
    calls inside it, the RK4 steps taken and the unit measured beside them."""
    import scenes
    from benchmarks.units import unit_seconds
    from harness.simulation import mujoco_tests as mt

    sc = scenes.load("planar_truss_36dof")
    inner: list[float] = []
    steps: list[int] = []
    real = mt._rollout

    def timed(models, u, substeps, pf, nthread=None):
        t0 = time.perf_counter()
        y = real(models, u, substeps, pf, nthread)
        inner.append(time.perf_counter() - t0)
        steps.append(u.shape[0] * u.shape[1] * substeps)
        return y

    total, units = [], []
    mt._rollout = timed
    try:
        for _ in range(runs):
            units.append(unit_seconds(3))
            t0 = time.perf_counter()
            mt.simulate_experiment(sc, noise=0.01, seed=0)
            total.append(time.perf_counter() - t0)
    finally:
        mt._rollout = real
    return {"total_s": float(np.median(total)), "rollout_s": float(np.median(inner)),
            "steps": steps[0], "unit_s": float(np.median(units))}


def main() -> None:
    with threadpool_limits(limits=1):
        e = bench_experiment()
        u = e["unit_s"]
        print(f"harness.run's simulation (truss, 1 % noise, {e['steps']} RK4 steps): "
              f"{e['total_s']:.2f} s = {e['total_s'] / u:.1f} units, of which "
              f"Batch.rollout {e['rollout_s']:.2f} s ({e['rollout_s'] / e['total_s']:.0%}), "
              f"{e['steps'] / e['rollout_s']:.0f} steps/s on {min(os.cpu_count() or 1, 2)} "
              f"threads (unit {u * 1e3:.0f} ms)")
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
