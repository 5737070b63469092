"""False-alarm rate of ``diagnose`` on clean records (issue 14): the share of seeds on which
the search keeps any effect although the record has none.

Each record: the scene's pulse tests at amplitudes 1 and 3 (as tests/test_diagnose.py),
measurement noise at the given level, seeds 100..100+N-1 (``--first-seed``), no effect
injected. A record is a
false alarm when ``diagnose(record).effects`` is not empty.

Run: ``PYTHONPATH=. python docs/studies/false_alarms.py --scenes spring_mass_3dof,chain
--noise 0.01,0.02 --seeds 20`` (prints one row per scene and noise level, and the effects
kept on each alarm; each record's outcome and time on stderr). ``--time-limit S`` ends a row
after the record that passes S seconds of wall time: the row then counts the seeds done
(``seeds`` column), never the ones not run.
"""

from __future__ import annotations

import argparse
import sys
import time

from threadpoolctl import threadpool_limits

import harness
import scenes
from harness.diagnosis import diagnose


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default="spring_mass_3dof,chain,planar_truss_36dof")
    ap.add_argument("--noise", default="0.01,0.02")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=100,
                    help="seeds first-seed .. first-seed + seeds - 1 (default 100; a long row "
                         "can be split over processes)")
    ap.add_argument("--time-limit", type=float, default=None,
                    help="seconds of wall time per row (default none)")
    args = ap.parse_args()
    print(f"{'scene':<20} {'noise':>6} {'seeds':>6} {'alarms':>7} {'s/record':>9}  kept")
    with threadpool_limits(1):
        for name in args.scenes.split(","):
            sc = scenes.load(name)
            for noise in (float(x) for x in args.noise.split(",")):
                alarms, kept, done, t0 = 0, [], 0, time.perf_counter()
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    if args.time_limit is not None and time.perf_counter() - t0 > args.time_limit:
                        break
                    t1 = time.perf_counter()
                    exp = harness.simulate_experiment(sc, noise=noise, seed=seed,
                                                      amplitudes=(1.0, 3.0))
                    dg = diagnose(exp)
                    done += 1
                    if dg.effects:
                        alarms += 1
                        kept.append((seed, [(e.kind, e.location) for e in dg.effects]))
                    print(f"  {name} {noise:g} seed {seed}: {len(dg.effects)} effect(s), NRMSE "
                          f"{dg.nrmse_after:.4g} / floor {dg.noise_floor:.4g}, "
                          f"{time.perf_counter() - t1:.1f} s", file=sys.stderr, flush=True)
                per = (time.perf_counter() - t0) / max(done, 1)
                print(f"{name:<20} {noise:>6g} {done:>6} {alarms:>7} {per:>9.1f}  {kept}",
                      flush=True)


if __name__ == "__main__":
    main()
