"""False-alarm rate of ``diagnose`` on clean records (issue 14): the share of seeds on which
the search keeps any effect although the record has none.

Each record: the scene's pulse tests at amplitudes 1 and 3 (as tests/test_diagnose.py),
measurement noise at the given level, seeds 100..100+N-1, no effect injected. A record is a
false alarm when ``diagnose(record).effects`` is not empty.

Run: ``PYTHONPATH=. python docs/studies/false_alarms.py --scenes spring_mass_3dof,chain
--noise 0.01,0.02 --seeds 20`` (prints one row per scene and noise level, and the effects
kept on each alarm).
"""

from __future__ import annotations

import argparse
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
    args = ap.parse_args()
    print(f"{'scene':<20} {'noise':>6} {'seeds':>6} {'alarms':>7} {'s/record':>9}  kept")
    with threadpool_limits(1):
        for name in args.scenes.split(","):
            sc = scenes.load(name)
            for noise in (float(x) for x in args.noise.split(",")):
                alarms, kept, t0 = 0, [], time.perf_counter()
                for seed in range(100, 100 + args.seeds):
                    exp = harness.simulate_experiment(sc, noise=noise, seed=seed,
                                                      amplitudes=(1.0, 3.0))
                    dg = diagnose(exp)
                    if dg.effects:
                        alarms += 1
                        kept.append((seed, [(e.kind, e.location) for e in dg.effects]))
                per = (time.perf_counter() - t0) / args.seeds
                print(f"{name:<20} {noise:>6g} {args.seeds:>6} {alarms:>7} {per:>9.1f}  {kept}",
                      flush=True)


if __name__ == "__main__":
    main()
