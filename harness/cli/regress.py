"""``modal-harness regress``: the regression suite against the committed baselines."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = ("run the fixed regression cases and compare their scores with the baselines "
        "(exit 1 when a metric got worse; --update rewrites them)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fast", action="store_true",
                   help="only the fast cases (a few seconds; what 'make test' runs)")
    p.add_argument("--update", action="store_true",
                   help="rewrite the baselines of the selected cases with the new scores")
    p.add_argument("--cases", default=None,
                   help="comma-separated case names (default: all; see --list)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--changes-only", action="store_true",
                   help="print only the metrics whose verdict is not 'ok'")
    p.add_argument("--baselines", type=Path, default=None,
                   help="baseline folder (default: the package's harness/baselines)")


def run(args: argparse.Namespace) -> int:
    from harness.studies import regress as regress

    names = args.cases.split(",") if args.cases is not None else None
    cases = regress.select_cases(names, fast=args.fast)
    if args.list:
        for c in cases:
            print(f"{c.name:<40} {'fast' if c.fast else 'slow'}")
        return 0
    if not cases:
        raise ValueError("no case selected (--fast with only slow --cases?)")
    reports = regress.run_suite(cases, directory=args.baselines, update=args.update,
                                progress=lambda m: print(m, file=sys.stderr, flush=True))
    for rep in reports:
        print(regress.format_report(rep, only_changes=args.changes_only))
    print(regress.summary(reports))
    if args.update:
        written = [regress.baseline_path(r.case, args.baselines) for r in reports if r.error
                   is None]
        print(f"updated {len(written)} baseline(s) in "
              f"{written[0].parent if written else args.baselines or regress.BASELINE_DIR}")
        # an update that could not run a case must not look like success
        return 1 if any(r.error for r in reports) else 0
    return 1 if any(r.failed for r in reports) else 0
