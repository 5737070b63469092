"""The periodic-excitation flags shared by ``measured periodic`` and ``diagnose``."""

from __future__ import annotations

import argparse


def add_periodic_arguments(parser: argparse.ArgumentParser, label: str) -> None:
    """--period, --discard, --band LO,HI and --markov-dt; ``label`` prefixes each help."""
    parser.add_argument("--period", type=int, default=None,
                        help=f"{label}samples per period of the excitation")
    parser.add_argument("--discard", type=int, default=1,
                        help=f"{label}leading periods dropped as transient (default 1)")
    parser.add_argument("--band", default=None, metavar="LO,HI",
                        help=f"{label}excited band in Hz (default all lines)")
    parser.add_argument("--markov-dt", type=float, default=None,
                        help=f"{label}interval of the Markov parameters, s, a multiple of "
                             "dt dividing the period (default dt)")


def periodic_from_args(args: argparse.Namespace):
    """The :class:`~harness.pipeline.markov.Periodic` the flags describe (None without it)."""
    from harness.errors import UserError
    from harness.pipeline.markov import Periodic

    if args.period is None:
        if args.band is not None or args.markov_dt is not None:
            raise UserError("--band and --markov-dt describe a periodic excitation: give "
                            "--period SAMPLES too")
        return None
    if args.period < 2 or args.discard < 0:
        raise UserError(f"--period must be >= 2 and --discard >= 0, got {args.period} and "
                        f"{args.discard}")
    band = None
    if args.band:
        try:
            lo, hi = (float(v) for v in args.band.split(","))
        except ValueError:
            raise UserError(f"--band takes LO,HI in Hz, got {args.band!r}") from None
        if not 0 <= lo < hi:
            raise UserError(f"--band needs 0 <= LO < HI, got {args.band!r}")
        band = (lo, hi)
    return Periodic(period=args.period, discard_periods=args.discard, band_hz=band,
                    markov_dt=args.markov_dt)
