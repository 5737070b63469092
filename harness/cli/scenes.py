"""``modal-harness scenes``: list the scenes with size, inputs, sensors and MPC."""

from __future__ import annotations

import argparse

HELP = "list the scenes: size, inputs, sensors, frequency range and MPC of the complex modes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--verbose", action="store_true", help="print every mode")


def run(args: argparse.Namespace) -> int:
    import scenes

    for name in scenes.names():
        s = scenes.load(name)
        t = s.truth()
        f = t.frequencies_hz
        print(f"{name}: {s.n} DOF, {len(s.inputs)} input(s) {list(s.input_names)}, "
              f"{len(s.sensors)} sensors, collocated {s.collocated_names}")
        print(f"    {s.description}")
        print(f"    modes {f[0]:.4g}-{f[-1]:.4g} Hz, damping {100 * t.damping_ratios.min():.2f}"
              f"-{100 * t.damping_ratios.max():.2f} %, min MPC {t.mpc.min():.3f}, "
              f"MPC<0.9: {(t.mpc < 0.9).sum()}, dt {s.dt:.4g} s x {s.n_samples} samples, "
              f"{s.substeps} sub-steps")
        if args.verbose:
            for i in range(s.n):
                print(f"      mode {i + 1:2d}: {f[i]:9.4f} Hz  zeta {t.damping_ratios[i]:.4f}  "
                      f"MPC {t.mpc[i]:.3f}")
    return 0
