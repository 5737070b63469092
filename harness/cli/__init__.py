"""The ``modal-harness`` console script: one entry point for the whole product.

Each verb lives in its own module under :mod:`harness.cli` and exposes
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from harness.errors import HarnessError, UserError

__all__ = ["UserError", "build_parser", "main"]

#: Verbs in the order ``modal-harness --help`` lists them.
VERBS: tuple[str, ...] = (
    "run",
    "table1",
    "paper",
    "scenes",
    "simulate",
    "import",
    "measured",
    "sweep",
    "regress",
    "dataset",
    "diagnose",
)


#: Verbs whose module name differs from the verb (``import`` is a Python keyword).
_MODULES: dict[str, str] = {"import": "import_data"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="modal-harness",
        description=(
            "Normal modes and the full modal damping matrix from complex modes "
            "(Alvin, Peterson & Park 1997), validated on simulated and measured data."
        ),
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    for verb in VERBS:
        module = importlib.import_module(f"harness.cli.{_MODULES.get(verb, verb)}")
        p = sub.add_parser(verb, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (HarnessError, ValueError, FileNotFoundError) as exc:
        print(f"modal-harness {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"modal-harness {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
