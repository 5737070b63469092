"""Simulation throughput on the 36-DOF truss and MCAP write/read rates.

Simulation: samples/s of the truss pulse test (default dt, 16 RK4 sub-steps per sample)
through ``mujoco.rollout`` (batch, one thread per core), a Python ``mj_step`` loop, and the
scipy exact ZOH recursion. MCAP: one test with 36 outputs x 20 000 samples.
BLAS is pinned to one thread (threadpoolctl) so the figures are repeatable.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def _best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_simulation(n_samples: int = 4000, batch: int = 4) -> dict[str, float]:
    import mujoco

    import scenes
    from harness.simulation.mujoco_tests import (
        compile_model,
        exact_response,
        mujoco_response,
        pulse,
    )

    s = scenes.load("planar_truss_36dof")
    u1 = pulse(len(s.inputs), 0, n_samples)
    u = np.stack([u1] * batch)
    t_roll = _best(lambda: mujoco_response(s, u), repeat=2)
    m = compile_model(s, substeps=s.substeps, dt=s.dt)

    def loop() -> None:
        d = mujoco.MjData(m)
        y = np.empty((n_samples, m.nsensordata))
        for k in range(n_samples):
            d.ctrl[:] = u1[k]
            for _ in range(s.substeps):
                mujoco.mj_step(m, d)
            # sensordata after a step belongs to the state before it
            y[k] = d.sensordata

    t_loop = _best(loop, repeat=2)
    t_exact = _best(lambda: exact_response(s, u))
    return {
        "substeps": s.substeps,
        "rollout": batch * n_samples / t_roll,
        "loop": n_samples / t_loop,
        "exact": batch * n_samples / t_exact,
    }


def bench_mcap(n_samples: int = 20000, n_outputs: int = 36) -> dict[str, float]:
    import harness

    rng = np.random.default_rng(0)
    t = np.arange(n_samples) * 1e-3
    u = np.zeros((n_samples, 1))
    u[0, 0] = 1.0
    test = harness.Test("f1", "pulse", t, u, rng.standard_normal((n_samples, n_outputs)))
    exp = harness.Experiment(dt=1e-3, inputs=("f1",),
                             outputs=tuple(f"q{i}" for i in range(n_outputs)),
                             output_quantity="displacement", collocated={}, tests=(test,))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        t_write = _best(lambda: harness.write_experiment(path, exp))
        t_read = _best(lambda: harness.read_experiment(path))
        size = os.path.getsize(path)
    return {"write_s": t_write, "read_s": t_read, "size_mb": size / 1e6,
            "write_rate": n_samples / t_write, "read_rate": n_samples / t_read}


def main() -> None:
    with threadpool_limits(limits=1):
        sim = bench_simulation()
        io = bench_mcap()
    print(f"truss 36 DOF, {sim['substeps']} RK4 sub-steps per sample "
          f"(BLAS 1 thread, {os.cpu_count()} cores):")
    print(f"  mujoco.rollout (batch 4) {sim['rollout']:10.0f} samples/s  "
          f"({sim['rollout'] * sim['substeps']:.0f} steps/s)")
    print(f"  Python mj_step loop      {sim['loop']:10.0f} samples/s  "
          f"({sim['loop'] * sim['substeps']:.0f} steps/s)")
    print(f"  scipy exact recursion    {sim['exact']:10.0f} samples/s")
    print(f"  ratios: rollout/loop {sim['rollout'] / sim['loop']:.2f}, "
          f"exact/rollout {sim['exact'] / sim['rollout']:.1f}")
    print("MCAP, one test of 36 outputs x 20000 samples (JSON per sample, zstd):")
    print(f"  write {io['write_s']:.2f} s ({io['write_rate']:.0f} samples/s), "
          f"read {io['read_s']:.2f} s ({io['read_rate']:.0f} samples/s), "
          f"{io['size_mb']:.1f} MB; read/write speed ratio {io['write_s'] / io['read_s']:.2f}")


if __name__ == "__main__":
    main()
