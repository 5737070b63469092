"""MCAP write/read of one test, 36 outputs x 20 000 samples: the harness against the code
before the fast encoder, in the same run.

``reference`` is ``harness/data/mcap_io.py`` of commit ``REFERENCE_REV`` loaded from git
(one ``json.dumps`` / ``json.loads`` per sample, no digests or file CRCs); ``v1`` is
:func:`harness.write_experiment` / :func:`harness.read_experiment` (same message bytes);
``v2`` the same with ``format_version="2"`` (CDR messages).
Timed interleaved over ``runs`` rounds, BLAS on one thread; ratios are reference / harness
per round. Run: ``python -m benchmarks.bench_mcap``.
"""

from __future__ import annotations

import os
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

#: the commit whose harness/data/mcap_io.py is the reference (json.dumps/json.loads per
#: sample, before the fast encoder, digests and file CRCs)
REFERENCE_REV = "a46b3e4"


def reference_module(rev: str = REFERENCE_REV):
    """The reference commit's mcap_io, loaded from git; None outside a git checkout."""
    import subprocess
    import sys
    import types

    root = Path(__file__).resolve().parent.parent
    try:
        src = subprocess.run(["git", "show", f"{rev}:harness/data/mcap_io.py"], cwd=root,
                             check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    mod = types.ModuleType("mcap_io_reference")
    sys.modules[mod.__name__] = mod  # dataclasses and pickling look the module up
    exec(compile(src, f"{rev}:harness/data/mcap_io.py", "exec"), mod.__dict__)
    return mod


def experiment(n_samples: int = 20000, n_outputs: int = 36):
    import harness

    rng = np.random.default_rng(0)
    t = np.arange(n_samples) * 1e-3
    u = np.zeros((n_samples, 1))
    u[0, 0] = 1.0
    test = harness.Test("f1", "pulse", t, u, rng.standard_normal((n_samples, n_outputs)))
    return harness.Experiment(dt=1e-3, inputs=("f1",),
                              outputs=tuple(f"q{i}" for i in range(n_outputs)),
                              output_quantity="displacement", collocated={}, tests=(test,))


def bench_mcap(runs: int = 5) -> dict:
    """CPU seconds (``time.process_time``: single-threaded code, fairer than wall time on a
    loaded machine) of write and read, per round, for the reference and the harness."""
    import harness

    exp = experiment()
    ref_mod = reference_module()
    impls = {"v1": (harness.write_experiment, harness.read_experiment),
             "v2": (partial(harness.write_experiment, format_version="2"),
                    harness.read_experiment)}
    if ref_mod is not None:
        impls["reference"] = (ref_mod.write_experiment, ref_mod.read_experiment)
    times: dict[str, list[float]] = {f"{k} {op}": [] for k in impls for op in ("write", "read")}
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            for name, (write, read) in impls.items():
                path = Path(tmp) / f"{name}.mcap"
                t0 = time.process_time()
                write(path, exp)
                t1 = time.process_time()
                back = read(path)
                t2 = time.process_time()
                times[f"{name} write"].append(t1 - t0)
                times[f"{name} read"].append(t2 - t1)
                sizes[name] = os.path.getsize(path)
                assert back.tests[0].y.tobytes() == exp.tests[0].y.tobytes()
        if ref_mod is not None:
            # each reads the other's file: the digests and CRCs change no message byte
            harness.read_experiment(Path(tmp) / "reference.mcap")
            ref_mod.read_experiment(Path(tmp) / "v1.mcap")
    return {"times": times, "sizes": sizes, "n_samples": len(exp.tests[0].t),
            "p": len(exp.outputs)}


def main() -> None:
    with threadpool_limits(limits=1):
        r = bench_mcap()
    t = {k: np.array(v) for k, v in r["times"].items()}
    print(f"MCAP, one test of {r['p']} outputs x {r['n_samples']} samples, zstd, "
          f"{len(t['v1 write'])} interleaved rounds, CPU s (BLAS 1 thread):")
    for op in ("write", "read"):
        if f"reference {op}" not in t:
            print(f"  {op:5s} v1 {np.median(t[f'v1 {op}']):.3f} s, v2 "
                  f"{np.median(t[f'v2 {op}']):.3f} s (no git: no reference)")
            continue
        ref = t[f"reference {op}"]
        print(f"  {op:5s} reference ({REFERENCE_REV}) {np.median(ref):.3f} s")
        for v in ("v1", "v2"):
            print(f"        {v} {np.median(t[f'{v} {op}']):.3f} s; speed-up per round "
                  + " ".join(f"{x:.2f}" for x in ref / t[f"{v} {op}"]))
    print("  size " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in r["sizes"].items()))


if __name__ == "__main__":
    main()
