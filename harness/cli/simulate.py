"""``modal-harness simulate``: impulse tests of a scene, written to an MCAP file."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

HELP = "simulate pulse tests of a scene (MuJoCo RK4 or exact) and write an MCAP file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", nargs="?", default="planar_truss_36dof",
                        help="scene name or name:key=value[:...], e.g. chain:n=3 (see "
                             "'modal-harness scenes')")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="measurement noise std as a fraction of each channel's RMS")
    parser.add_argument("--process-noise", type=float, default=0.0,
                        help="std of a random force on every DOF, force units")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the noise (default: one is drawn, printed and recorded "
                             "in the truth record, so the file can be reproduced)")
    parser.add_argument("--out", required=True, help="output .mcap file")
    parser.add_argument("--samples", type=int, default=None,
                        help="samples per test (default: the scene's)")
    parser.add_argument("--dt", type=float, default=None,
                        help="sampling interval, s (default: the scene's)")
    parser.add_argument("--substeps", type=int, default=None,
                        help="integrator steps per sample (default: the scene's)")
    parser.add_argument("--integrator", default="RK4",
                        choices=("RK4", "Euler", "implicit", "implicitfast"),
                        help="MuJoCo integrator (RK4 matches the exact response to 1e-6)")
    parser.add_argument("--amplitude", type=float, action="append", default=None,
                        help="pulse amplitude (repeat for several tests per input; default 1)")
    parser.add_argument("--exact", action="store_true",
                        help="use the exact (matrix exponential) response instead of MuJoCo")
    parser.add_argument(
        "--effect", action="append", default=None, metavar="KIND[:LOC][:k=v,...]",
        help="inject an undeclared effect (repeatable; recorded only in the truth record): "
             "sensor_bias:LOC:offset=X,drift=X/s | sensor_delay:LOC:seconds=S | "
             "sample_offset:seconds=S | unmodeled_mode[:LOC]:frequency_hz=F,damping_ratio=Z,"
             "gain=G | coulomb_friction:LOC:force=F | cubic_stiffness:LOC:k3=K "
             "(force -k3 q^3) | quadratic_damping:LOC:c2=C (force -c2 v|v|) | "
             "implicit_integrator:substeps=N; LOC is an output or DOF name, e.g. "
             "--effect coulomb_friction:q2:force=0.05 --effect sensor_delay:q1:seconds=0.004")


def run(args: argparse.Namespace) -> int:
    import harness
    import scenes
    from harness.errors import UserError

    if not args.out.endswith(".mcap"):
        raise UserError(f"--out must name a .mcap file, got {args.out!r}")
    name, kw = scenes.parse_spec(args.scene)
    if name not in scenes.names():
        raise UserError(f"unknown scene {name!r}; choose one of {', '.join(scenes.names())}")
    scene = scenes.load(name, **kw)
    seed = args.seed
    if seed is None:
        # an unseeded run is still reproducible: the drawn seed is recorded and printed
        seed = int(np.random.SeedSequence().entropy % 2**32)
        print(f"seed {seed} (drawn; --seed {seed} repeats this run)", file=sys.stderr,
              flush=True)
    start = time.perf_counter()
    exp = harness.simulate_experiment(
        scene, noise=args.noise, seed=seed, process_noise=args.process_noise,
        dt=args.dt, n_samples=args.samples, substeps=args.substeps, integrator=args.integrator,
        amplitudes=tuple(args.amplitude or (1.0,)), method="exact" if args.exact else "mujoco",
        progress=True, effects=tuple(args.effect or ()))
    print(f"simulated in {time.perf_counter() - start:.1f} s; writing {args.out}",
          file=sys.stderr)
    harness.write_experiment(args.out, exp)
    n = sum(t.y.shape[0] for t in exp.tests)
    print(f"wrote {args.out}: {len(exp.tests)} test(s), {n} samples, "
          f"{len(exp.outputs)} outputs, dt {exp.dt} s")
    return 0
