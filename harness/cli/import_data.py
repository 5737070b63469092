"""``modal-harness import``: a lab file (CSV or UFF 58) -> an MCAP v1 experiment file.

The verb is ``import`` (a Python keyword, hence this module's name; see ``harness.cli``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "import a lab file (CSV time records, UFF 58 time or FRF records) as an MCAP file"


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("csv", "uff"), help="file format")
    parser.add_argument("file", help="the lab file")
    parser.add_argument("--out", required=True, help="output .mcap file (written atomically)")
    parser.add_argument("--inputs", type=_names, default=(),
                        help="force columns: names or 0-based indices, comma-separated "
                             "(UFF: reference DOFs like 1+Z; FRF default all)")
    parser.add_argument("--outputs", type=_names, default=(),
                        help="response columns, as --inputs (UFF FRF default all)")
    parser.add_argument("--quantity", required=True,
                        choices=("displacement", "velocity", "acceleration"),
                        help="what the outputs measure")
    parser.add_argument("--input-units", default=None,
                        help="force units after --input-scale: N, kN, mN, lbf or SI (required)")
    parser.add_argument("--output-units", default=None,
                        help="output units after --output-scale, e.g. m/s^2, g, mm/s^2; m/s; "
                             "m, mm; or SI (required)")
    parser.add_argument("--units", default=None,
                        help="shorthand IN,OUT for --input-units and --output-units")
    parser.add_argument("--input-scale", type=_floats, default=(1.0,),
                        help="factor(s) on the input numbers, one or one per column")
    parser.add_argument("--output-scale", type=_floats, default=(1.0,),
                        help="factor(s) on the output numbers (e.g. sensor sensitivities)")
    parser.add_argument("--collocated", action="append", default=[], metavar="IN=OUT",
                        help="driving-point pair (repeat for several)")
    parser.add_argument("--dt", type=float, default=None, help="sampling interval, s")
    parser.add_argument("--fs", type=float, default=None, help="sampling frequency, Hz")
    parser.add_argument("--time", default=None, help="column of sample times, s (CSV)")
    parser.add_argument("--frf", action="store_true",
                        help="UFF: import the FRF records (function type 4) as equivalent "
                             "pulse tests instead of time records")
    parser.add_argument("--delimiter", default=None, help="CSV field separator (default sniffed)")
    parser.add_argument("--rows", default=None, metavar="START:STOP",
                        help="CSV/UFF time records: keep data rows START..STOP-1 (0-based)")
    parser.add_argument("--excitation", choices=("arbitrary", "pulse"), default="arbitrary",
                        help="arbitrary: identified through OKID; pulse: an impulse (hammer) "
                             "test, cut at the hit and taken as a one-sample pulse of the "
                             "same impulse, identified by ERA directly (time records only)")
    parser.add_argument("--scene", default=None, help="structure name for the record")
    parser.add_argument("--description", default=None, help="free text for the record")


def options_from_args(args: argparse.Namespace):
    """The :class:`harness.data.lab_import.ImportOptions` the command line says."""
    from harness.data.lab_import import ImportOptions
    from harness.errors import UserError

    in_u, out_u = args.input_units, args.output_units
    if args.units:
        parts = _names(args.units)
        if len(parts) != 2 or in_u or out_u:
            raise UserError("--units takes IN,OUT (e.g. N,m/s^2) and replaces --input-units/"
                            "--output-units")
        in_u, out_u = parts
    if in_u is None or out_u is None:
        example = {"acceleration": "m/s^2 or g", "velocity": "m/s"}.get(args.quantity, "m")
        raise UserError(
            "the file does not state its units: pass --input-units (e.g. N) and --output-units "
            f"(e.g. {example}), "
            "or --units IN,OUT; 'SI' if the numbers are already in N and m(/s, /s^2)"
        )
    colloc = {}
    for pair in args.collocated:
        if pair.count("=") != 1 or not all(pair.split("=")):
            raise UserError(f"--collocated takes IN=OUT, got {pair!r}")
        i, o = (s.strip() for s in pair.split("="))
        colloc[i] = o
    return ImportOptions(
        inputs=args.inputs, outputs=args.outputs, quantity=args.quantity, input_units=in_u,
        output_units=out_u, collocated=colloc, dt=args.dt, fs=args.fs, time_column=args.time,
        input_scale=args.input_scale, output_scale=args.output_scale, scene=args.scene,
        description=args.description, excitation=args.excitation)


#: The flag of each ImportOptions field (and of import_uff's ``frf``) the library may name.
FLAGS = {"dt": "--dt SECONDS", "fs": "--fs HZ", "time_column": "--time COLUMN",
         "quantity": "--quantity", "inputs": "--inputs", "outputs": "--outputs",
         "input_scale": "--input-scale", "output_scale": "--output-scale",
         "collocated": "--collocated IN=OUT", "frf": "--frf"}


def flag_error(exc) -> Exception:
    """A library :class:`~harness.data.lab_import.ImportOptionError` as the CLI says it: the
    message, then the flags of the fields it names."""
    from harness.errors import UserError

    flags = [FLAGS.get(f, f) for f in exc.fields]
    if not flags:
        return UserError(str(exc))
    said = flags[0] if len(flags) == 1 else ", ".join(flags[:-1]) + " or " + flags[-1]
    return UserError(f"{exc} [command line: {said}]")


def _cut(table, rows: str | None):
    import dataclasses

    from harness.errors import UserError

    if rows is None:
        return table
    try:
        start, stop = (int(v) if v else None for v in rows.split(":"))
    except ValueError:
        raise UserError(f"--rows takes START:STOP, got {rows!r}") from None
    return dataclasses.replace(table, columns={k: v[start:stop] for k, v in table.columns.items()})


def _import(args: argparse.Namespace, opts):
    """The experiment the lab file and the command line describe."""
    from harness.data import lab_import as li
    from harness.errors import UserError

    if args.format == "csv":
        if args.frf:
            raise UserError("--frf is for UFF files; a CSV holds time records")
        if not opts.inputs or not opts.outputs:
            raise UserError("name the force and response columns: --inputs COLS --outputs COLS")
        exp = li.experiment_from_table(_cut(li.read_csv(args.file, args.delimiter), args.rows),
                                       opts)
    else:
        sets = li.read_uff58(args.file)
        if args.frf:
            exp = li.experiment_from_frf(li.uff_frf_table(sets, args.file), opts)
        else:
            if not opts.inputs or not opts.outputs:
                raise UserError("name the force and response records: --inputs DOFS "
                                "--outputs DOFS (e.g. 1+Z)")
            exp = li.experiment_from_table(_cut(li.uff_time_table(sets, args.file), args.rows),
                                           opts)
    return exp


def run(args: argparse.Namespace) -> int:
    import harness
    from harness.data import lab_import as li
    from harness.errors import UserError

    out = Path(args.out)
    if out.suffix != ".mcap":
        raise UserError(f"--out must name a .mcap file, got {args.out!r}")
    if not out.parent.exists():
        raise UserError(f"the directory of --out ({out.parent}) does not exist")
    opts = options_from_args(args)
    try:
        exp = _import(args, opts)
    except li.ImportOptionError as exc:
        raise flag_error(exc) from exc
    harness.write_experiment(out, exp)
    n = sum(t.y.shape[0] for t in exp.tests)
    print(f"wrote {out}: {len(exp.tests)} test(s), {n} samples, inputs {list(exp.inputs)}, "
          f"outputs {list(exp.outputs)} ({exp.output_quantity}), dt {exp.dt:g} s")
    return 0
