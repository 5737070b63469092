"""CPU time of one round of candidate scoring on the 36-DOF truss: the first-order scoring
of large models (force responses by convolution, dry friction by its slip regressor)
against the old path (a linear simulation per force response, dry friction's grid and
trial fit of nonlinear simulations) in the same run, with the ranking of both.

The record: the truss with a cubic spring at node7_y (k3 = 3e16), pulses of 1 and 3 N at
each input, 1 % noise, seed 1 (as ``tests/test_diagnose_large.py``); the linear model: the
diagnosis' own start (``harness.diagnosis.search._start``: the every-mode start, split
modes merged), fitted by the modal route. The new path scores the whole round. The old
path is timed kind by kind: every record-wide kind except the relative ones in full, the
per-channel kinds at ``--channels`` (their mean times the 18 channels), the relative kinds
by ``--relative`` of the four (their mean times four; the four cost 55-65 s each in a
full old round), so the old round's total is an estimate from measured parts, printed
with them.

Run: ``PYTHONPATH=. python -m benchmarks.bench_truss_scoring`` (about 3 min of CPU for the fit
and the new round, plus ~25 s per old per-channel friction and ~60 s per relative kind).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

import harness
import scenes
from harness.config.diagnosis import DEFAULT
from harness.diagnosis.fit import fit
from harness.diagnosis.search import Context, _start, score_candidates
from harness.effects import registry


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--channels", default="0,5", help="output indices timed on the old path")
    ap.add_argument("--relative", type=int, default=1, help="relative kinds timed on the old path")
    args = ap.parse_args()
    chans = [int(c) for c in args.channels.split(",")]
    with threadpool_limits(limits=1, user_api="blas"):
        exp = harness.simulate_experiment(scenes.load("planar_truss_36dof"), noise=0.01,
                                          seed=1, amplitudes=(1.0, 3.0),
                                          effects=("cubic_stiffness:node7_y:k3=3e16",))
        # the diagnosis' own start (data, every-mode start with split modes merged, notes)
        d, mm, notes, _ = _start(exp, None, None, None, DEFAULT)
        merged = [n for n in notes if n.startswith("split modes merged")] or ["none merged"]
        t = time.process_time()
        f = fit(d, mm)
        print(f"linear fit: {mm.n} modes ({merged[0]}), {time.process_time() - t:.1f} s CPU")
        t = time.process_time()
        cands, _ = score_candidates(d, f)
        new = time.process_time() - t
        print(f"new: one round, {len(cands)} candidates, {new:.1f} s CPU")
        for c in cands[:5]:
            print(f"  {c.effect.kind} {c.effect.channel} {getattr(c.effect, 'other', '')} "
                  f"{c.explained:.4f}")
        old = replace(Context.of(d, f), first_order=False)
        p = d.y.shape[-1]
        per, wide, rel = {}, 0.0, []
        for k in registry.KINDS.values():
            if k.per_channel:
                times = []
                for j in chans:
                    t = time.process_time()
                    with np.errstate(all="ignore"):
                        got = k.signature(old, j)
                    times.append(time.process_time() - t)
                    print(f"  old {k.name} at {j}: {times[-1]:.2f} s "
                          f"{[round(c.explained, 4) for c in got]}", flush=True)
                per[k.name] = float(np.mean(times))
            elif getattr(k, "relative", False):
                if len(rel) < args.relative:
                    t = time.process_time()
                    with np.errstate(all="ignore"):
                        k.signature(old, None)
                    rel.append(time.process_time() - t)
                    print(f"  old {k.name}: {rel[-1]:.1f} s", flush=True)
            else:
                t = time.process_time()
                with np.errstate(all="ignore"):
                    k.signature(old, None)
                wide += time.process_time() - t
        n_rel = sum(getattr(k, "relative", False) for k in registry.KINDS.values())
        est = p * sum(per.values()) + wide + n_rel * float(np.mean(rel))
        print(f"old: per channel {per} (x {p}), record-wide {wide:.1f} s, relative "
              f"{np.mean(rel):.1f} s (x {n_rel}): one round ~{est:.0f} s CPU")
        print(f"ratio old / new: {est / new:.1f}")


if __name__ == "__main__":
    main()
