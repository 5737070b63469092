"""``modal-harness diagnose``: residual of the identified linear model -> undeclared effects."""

from __future__ import annotations

import argparse

HELP = ("diagnose an MCAP experiment: linear-model residual, noise test, and the undeclared "
        "effects (bias, delay, offset, missing mode, friction, cubic spring, v|v| damping) "
        "that explain it")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .periodic_args import add_periodic_arguments

    parser.add_argument("file", help="experiment .mcap file (format v1)")
    parser.add_argument("--json", default=None, metavar="OUT",
                        help="write the diagnosis as JSON (atomically) to OUT")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="plot the last test's residual before/after the effects to PNG")
    parser.add_argument("--order", type=int, default=None,
                        help="ERA order of the initial linear model (default 2 * outputs + 4)")
    parser.add_argument("--max-effects", type=int, default=3,
                        help="at most this many effects are added (default 3)")
    parser.add_argument("--input-hold", choices=("zoh", "foh"), default=None,
                        help="the input between samples: held (zoh) or linear (foh); default "
                             "zoh for pulse tests, foh for arbitrary excitation")
    add_periodic_arguments(parser, "periodic excitation: ")


def run(args: argparse.Namespace) -> int:
    import sys

    import harness
    from harness.data.atomic import write_text
    from harness.diagnosis import diagnose

    if args.max_effects < 0:
        raise ValueError(f"--max-effects must be >= 0, got {args.max_effects}")
    if args.order is not None and (args.order < 2 or args.order % 2):
        raise ValueError(f"--order must be a positive even number, got {args.order}")
    from .periodic_args import periodic_from_args

    periodic = periodic_from_args(args)
    exp = harness.read_experiment(args.file)
    dg = diagnose(exp, order=args.order, max_effects=args.max_effects, periodic=periodic,
                  hold=args.input_hold,
                  progress=lambda line: print(line, file=sys.stderr, flush=True))
    for note in dg.notes:
        print(f"  {note}")
    print(f"NRMSE before {dg.nrmse_before:.4g}, after {dg.nrmse_after:.4g}, noise floor "
          f"{dg.noise_floor:.4g}; consistent with noise: {dg.consistent_with_noise} "
          f"({dg.noise_test} p {dg.noise_test_p:.3g})")
    ho = dg.heldout or {}
    if "nrmse_before" in ho:
        print(f"NRMSE on held-out data ({ho['held_out']}): before {ho['nrmse_before']:.4g}, "
              f"after {ho['nrmse_after']:.4g}")
    elif "note" in ho:
        print(f"  held-out check: {ho['note']}")
    for e in dg.effects:
        prm = ", ".join(f"{k}={v:.4g} +- {e.parameters_std.get(k, float('nan')):.2g}"
                        for k, v in e.parameters.items())
        removes = 1 - (e.nrmse_after / e.nrmse_before) ** 2 if e.nrmse_before else 0.0
        print(f"  {e.kind} at {e.location or 'record'}: {prm}; NRMSE {e.nrmse_before:.4g} -> "
              f"{e.nrmse_after:.4g} (removes {100 * removes:.1f}% of the residual energy); "
              f"{e.evidence}")
    if not dg.effects:
        print("  no effect beyond noise found")
    for t in dg.trials:
        if "failure" in t:
            print(f"  round {t['round']}: {t['kind']} at {t['location'] or 'record'} failed "
                  f"({t['failure']}); skipped")
        elif not t["kept"]:
            print(f"  round {t['round']}: {t['kind']} at {t['location'] or 'record'} not kept "
                  f"(removes {100 * t['sse_gain']:.1f}% of the residual energy, BIC "
                  f"{t['bic_change']:+.0f}" + ("; linear model held)" if t["linear_held"]
                                                else "; joint)" if t.get("joint") else ")"))
    if dg.truth_error_before is not None:
        print(f"  vs truth before: {dg.truth_error_before}")
        print(f"  vs truth after:  {dg.truth_error_after}")
    if args.json:
        write_text(args.json, dg.to_json())
        print(f"wrote {args.json}")
    if args.plot:
        from harness.diagnosis import plot_residuals

        plot_residuals(dg, exp.outputs, exp.dt, args.plot)
        print(f"wrote {args.plot}")
    return 0
