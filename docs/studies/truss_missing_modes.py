"""Why a clean truss record is not "linear model plus noise" for ``diagnose`` (issue 14):
how much of its pulse response lies in the structural modes the diagnosis' start lacks.

The pulse start of the 3-DOF and the chain (:func:`harness.diagnosis.linear.stable_start`)
keeps at most one mode per output plus 6 firm poles: on the planar truss 18 of its 36 modes
(measured with it, seed 100: the modes it lacks carry NRMSE 0.136 and 0.264 of the clean
pulse response, inputs at nodes 7 and 14, 14x and 26x the 1 % noise). A structure with more
modes than that now starts from every mode the identification finds
(:func:`harness.diagnosis.linear.every_mode_start`); this study prints what the start
:func:`harness.diagnosis.linear.initial_model` holds (all 36 on seed 100 at 1 % and 2 %) and
what it lacks. It simulates a clean record (pulses of 1 and 3 N, as
``false_alarms.py``), takes the start's modes, matches them to the truth's by frequency, and
splits the exact ZOH pulse response at the sensors (from the truth's M, D, K, B, H, state
space, so non-proportional damping is kept) into the matched modes and the rest. The NRMSE
of the rest (RMS over channels of RMS(rest) / RMS(response)) is the floor any fit of the
start's mode count meets, against the measurement noise it should be compared with.

Run: ``PYTHONPATH=. python docs/studies/truss_missing_modes.py [--noise 0.01] [--seed 100]
[--start initial|stable]``
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

import harness
import scenes
from harness.diagnosis import initial_model
from harness.diagnosis.linear import stable_start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="planar_truss_36dof")
    ap.add_argument("--noise", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--start", choices=("initial", "stable"), default="initial",
                    help="initial: the diagnosis' start; stable: the pulse start of the "
                         "small scenes (stable_start), the one the 0.136 / 0.264 are of")
    args = ap.parse_args()
    exp = harness.simulate_experiment(scenes.load(args.scene), noise=args.noise,
                                      seed=args.seed, amplitudes=(1.0, 3.0))
    tr = exp.truth
    w2 = scipy.linalg.eigh(tr.K, tr.M, eigvals_only=True)
    f_true = np.sqrt(w2) / (2 * np.pi)
    with threadpool_limits(1):
        mm0 = initial_model(exp, None) if args.start == "initial" else stable_start(exp).model
    f0 = np.sqrt(np.abs(mm0.omega2)) / (2 * np.pi)
    kept = sorted({int(np.argmin(np.abs(f_true - x))) for x in f0})
    n = len(w2)
    Minv = np.linalg.inv(tr.M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ tr.K, -Minv @ tr.D]])
    Bc = np.vstack([np.zeros((n, tr.B.shape[1])), Minv @ tr.B])
    C = np.hstack([tr.H, np.zeros_like(tr.H)])
    lam, V = np.linalg.eig(A)
    Vi = np.linalg.inv(V)
    N = exp.tests[0].y.shape[0]
    # each eigenvalue belongs to the truth mode nearest in frequency
    near = np.array([np.argmin(np.abs(f_true - abs(x.imag) / (2 * np.pi))) for x in lam])
    held = np.isin(near, kept)
    zoh = (np.exp(lam * exp.dt) - 1) / lam
    print(f"{args.scene}: {n} modes, {len(exp.outputs)} outputs; the start holds {mm0.n} "
          f"modes, matching {len(kept)} distinct truth modes")
    for j, name in enumerate(exp.inputs):
        Z = np.exp(np.outer(np.arange(N - 1), lam * exp.dt)) * ((Vi @ Bc[:, j]) * zoh)
        CV = C @ V
        full = np.real(Z @ CV.T)
        rest = np.real(Z[:, ~held] @ CV[:, ~held].T)
        rel = np.sqrt(np.mean(rest**2, axis=0) / np.mean(full**2, axis=0))
        print(f"  input {name}: response in the modes the start lacks: NRMSE "
              f"{np.sqrt(np.mean(rel**2)):.3g} (max channel {rel.max():.3g}), "
              f"{np.sqrt(np.mean(rel**2)) / args.noise:.0f}x the {args.noise:g} noise")


if __name__ == "__main__":
    main()
