"""The ``modal-harness`` console script: one entry point for the whole product.

Each verb lives in its own module under :mod:`harness.cli` and exposes
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from pathlib import Path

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
    "identify",
)


#: Verbs whose module name differs from the verb (``import`` is a Python keyword).
_MODULES: dict[str, str] = {"import": "import_data"}


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default unless its help already states one, or it has none to
    show (None, False or an empty list)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        # identity, not ==: 0.0 == False, and a default of 0 is worth showing
        if "default" in text.lower() or d is None or d is False or (
                isinstance(d, (list, tuple)) and not d):
            return text
        if action.default is argparse.SUPPRESS or not action.option_strings:
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="modal-harness",
        description=(
            "Normal modes and the full modal damping matrix from complex modes "
            "(Alvin, Peterson & Park 1997), validated on simulated and measured data."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    for verb in VERBS:
        module = importlib.import_module(f"harness.cli.{_MODULES.get(verb, verb)}")
        # every option's default shown in --help (options without one show nothing)
        p = sub.add_parser(verb, help=module.HELP, description=module.HELP,
                           formatter_class=_DefaultsFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("modal-harness")
    except PackageNotFoundError:
        return "unknown (not installed)"


#: Options naming a file or folder the verb writes.
_OUTPUT_OPTIONS = ("out", "json", "plot")


def _check_writable(flag: str, target: object) -> None:
    """Refuse before computing when ``target`` (a file or folder to be made or replaced)
    cannot be written. Atomic writes create a temporary sibling and rename it, so the
    nearest existing ancestor of its parent must be a writable folder (and an existing
    folder itself writable)."""
    path = Path(str(target)).expanduser().absolute()
    probe = path.parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise UserError(f"{flag}: {probe} is a file, not a folder: choose another path")
    for folder in (probe, path) if path.is_dir() else (probe,):
        if not _can_create_in(folder):
            raise UserError(f"{flag}: cannot write to {folder} (permission denied or "
                            "read-only): choose a writable folder")


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder``: tried, because permission bits do not
    tell (root ignores them; read-only mounts and immutable folders ignore root)."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder, prefix=".modal-harness-probe-"):
            return True
    except OSError:
        return False


def precheck(args: argparse.Namespace) -> None:
    """Checks every verb shares, made before any computing: the outputs can be written and
    seeds are non-negative (numpy refuses negative seeds deep inside a worker)."""
    for name in _OUTPUT_OPTIONS:
        value = getattr(args, name, None)
        if value is not None and value is not False:
            _check_writable(f"--{name}", value)
    seed = getattr(args, "seed", None)
    if isinstance(seed, int) and seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {seed}")
    order, scene = getattr(args, "order", None), getattr(args, "scene", None)
    if isinstance(order, int) and isinstance(scene, str):
        _check_order(order, scene, getattr(args, "samples", None))
    for name in ("fs", "dt"):
        value = getattr(args, name, None)
        if isinstance(value, float) and not (value > 0 and value != float("inf")):
            raise UserError(f"--{name} must be a positive finite number, got {value}")


def _check_order(order: int, spec: str, samples: int | None) -> None:
    """An ERA order the scene's record cannot carry, refused before simulating: a block
    Hankel with rows + cols + 1 <= N Markov parameters has rank at most
    max over the split of min(rows p, cols m) <= (N - 1) p m / (p + m)."""
    import scenes

    if order < 1:
        raise UserError(f"--order must be a positive integer, got {order}")
    sc = scenes.load_spec(spec)
    n = samples or sc.n_samples
    p, m = len(sc.sensors), len(sc.inputs)
    bound = (n - 1) * p * m // (p + m)
    if order > bound:
        raise UserError(f"--order {order} is more than {n} samples of {p} output(s) and {m} "
                        f"input(s) can identify (at most {bound}): use a lower --order")


_NP_SCALAR = re.compile(r"np\.(?:float|int|uint|complex|bool_?)\d*\(([^()]*)\)")


def _plain(message: str) -> str:
    """The message with numpy scalar reprs (``np.float64(0.5)``) shown as plain numbers."""
    return re.sub(r"np\.(True|False)_", r"\1", _NP_SCALAR.sub(r"\1", message))


def main(argv: list[str] | None = None) -> int:
    from threadpoolctl import threadpool_limits

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        precheck(args)
        # One BLAS thread per process (see harness.pipeline.identify.identify): the verbs'
        # linear algebra is on skinny blocks, and oversubscribed threads cost up to 10x.
        with threadpool_limits(limits=1, user_api="blas"):
            return int(args._run(args) or 0)
    except (HarnessError, ValueError, FileNotFoundError, PermissionError) as exc:
        print(f"modal-harness {args.verb}: error: {_plain(str(exc))}", file=sys.stderr)
        # a verdict on the data (too noisy) is not a usage error: its own exit code
        return 3 if getattr(exc, "verdict", None) == "too_noisy" else 2
    except KeyboardInterrupt:
        print(f"modal-harness {args.verb}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader (e.g. `| head`) closed the pipe: stop quietly, and keep Python from
        # raising again when it flushes stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
