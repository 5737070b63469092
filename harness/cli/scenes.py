"""``modal-harness scenes``: list the scenes with size, inputs, sensors and MPC."""

from __future__ import annotations

import argparse

import numpy as np

HELP = ("list the scenes: size, inputs, sensors, frequency range and MPC of the complex modes "
        "(--verbose: every mode's |lambda|/2pi and undamped f_n, Hz)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--verbose", action="store_true",
                        help="print every mode: |lambda|/2pi of the complex mode and f_n of "
                             "the undamped normal mode ('run' shows f_n as 'f exact')")


def run(args: argparse.Namespace) -> int:
    import scenes

    for name in scenes.names():
        s = scenes.load(name)
        t = s.truth()
        f = t.frequencies_hz
        f_n = np.sqrt(np.maximum(t.omega2, 0.0)) / (2 * np.pi)
        print(f"{name}: {s.n} DOF, {len(s.inputs)} input(s) {list(s.input_names)}, "
              f"{len(s.sensors)} sensors, collocated {s.collocated_names}")
        print(f"    {s.description}")
        print(f"    modes |lambda|/2pi {f[0]:.4g}-{f[-1]:.4g} Hz, damping "
              f"{100 * t.damping_ratios.min():.2f}"
              f"-{100 * t.damping_ratios.max():.2f} %, min MPC {t.mpc.min():.3f}, "
              f"MPC<0.9: {(t.mpc < 0.9).sum()}, dt {s.dt:.4g} s x {s.n_samples} samples, "
              f"{s.substeps} sub-steps")
        if args.verbose:
            # |lambda|/2pi of the complex mode and f_n of the undamped normal mode: 'run'
            # prints f_n as "f exact"; they differ where damping is non-proportional
            for i in range(s.n):
                print(f"      mode {i + 1:2d}: |lambda|/2pi {f[i]:9.4f} Hz  f_n {f_n[i]:9.4f} Hz"
                      f"  zeta {t.damping_ratios[i]:.4f}  MPC {t.mpc[i]:.3f}")
    return 0
