"""``modal-harness paper``: the paper's 3-DOF example (Eqs. 34-42) from exact pulse data."""

from __future__ import annotations

import argparse

import numpy as np

HELP = "reproduce the paper's 3-DOF example (Eqs. 35-42) through era -> cbsi -> correct"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dt", type=float, default=0.1, help="sampling interval, s (default 0.1)")
    p.add_argument("--samples", type=int, default=400, help="Markov parameters (default 400)")


def _show(label: str, a: np.ndarray) -> None:
    print(f"{label}:")
    print(np.array2string(np.atleast_2d(a), precision=4, suppress_small=True,
                          floatmode="fixed"))


def run(args: argparse.Namespace) -> int:
    import identification as idn
    import scenes

    s = scenes.load("spring_mass_3dof")
    markov = scenes.markov_parameters(s, dt=args.dt, n=args.samples)
    r = idn.era(markov, dt=args.dt, order=6)
    cb = idn.cbsi(r, collocated=s.collocated)
    print("Symmetric CBSI (Eq. 37); mode signs are a convention (driving point > 0):")
    _show("Om2~", cb.omega2)
    _show("Xi~", cb.xi)
    _show("phi_y~", cb.phi_y)
    _show("H2", cb.h2)
    for title, kw in (("all three sensors (Eqs. 38, 35, 36)", {}),
                      ("q2 sensor only, SQP (Eqs. 39, 40)", {"sensors": [1]}),
                      ("q2 only, modes 1-2 coupled (Eqs. 41, 42)",
                       {"sensors": [1], "modes": [0, 1]})):
        cm = idn.correct(cb, **kw)
        print(f"\nCorrection with {title}: {cm.case}, Eq. 29 residual "
              f"{cm.residual_consistency:.1e}")
        _show("Vd", cm.Vd)
        _show("Om2", cm.omega2)
        _show("Phi_y" if not kw else "Phi_y at q2", cm.phi_y if not kw else cm.phi_y[1])
        _show("Xi", cm.Xi)
    return 0
