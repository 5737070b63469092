"""Lab files -> :class:`Experiment` (MCAP format v1): CSV tables and UFF 58 records.

(Over 500 lines on purpose: the two file kinds share the options, the unit table, the
channel selection and every check of what a file does not state; a split would restate them.)

A lab file says less than an experiment record needs: which columns are forces and which are
responses, what the responses measure, in what units, which force is collocated with which
sensor, and often the sampling. Nothing of that is guessed here: what the file does not state
unambiguously is a required option, and the error names it. Data are converted to SI
(N; m, m/s, m/s^2) with the units and scale factors given, because CBSI's mass normalization
makes the mode shapes and the modal damping carry the units of force and response.

Time records become tests with ``excitation: "arbitrary"`` (identified through OKID, or the FRF
route when the period is given at identification). FRF records (UFF 58, function type 4)
become the equivalent *pulse test*: the ZOH pulse response from the inverse FFT of the FRF
(see :func:`frf_to_zoh_pulse`), one test per reference; it is periodic with the record length
``1 / df`` (wrap-around), which the description of the experiment states.
"""

from __future__ import annotations

import csv
import gzip
import lzma
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.data.experiment import (
    OUTPUT_QUANTITIES,
    SI_INPUT_UNITS,
    SI_OUTPUT_UNITS,
    Experiment,
    ExperimentError,
    Test,
)

#: Units accepted for forces, and their factor to N.
FORCE_UNITS = {"N": 1.0, "kN": 1e3, "mN": 1e-3, "lbf": 4.4482216152605}
_G = 9.80665
_IN = 0.0254
#: Units accepted per output quantity, and their factor to SI (m, m/s, m/s^2).
OUTPUT_UNITS = {
    "displacement": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "in": _IN},
    "velocity": {"m/s": 1.0, "mm/s": 1e-3, "in/s": _IN},
    "acceleration": {"m/s^2": 1.0, "mm/s^2": 1e-3, "g": _G, "in/s^2": _IN},
}
#: Relative deviation from uniform sampling that is refused (the MCAP reader's bound).
_UNIFORM_TOL = 1e-6


class ImportOptionError(ExperimentError):
    """An :class:`ImportOptions` value is missing, conflicting or wrong for the file.

    ``fields`` names the :class:`ImportOptions` fields (or the ``frf`` argument of
    :func:`import_uff`) the fix is in, so a front end can name its own spelling of them (the
    CLI adds its flags); the message names them as fields.
    """

    def __init__(self, message: str, fields: Sequence[str] = ()):
        super().__init__(message)
        self.fields = tuple(fields)


@dataclass(frozen=True)
class Table:
    """Named columns of equal length read from a lab file.

    Attributes
    ----------
    names : column names, in file order.
    columns : {name: (N,) float array}; an empty cell is NaN.
    source : where the table came from (for messages).
    dt : sampling interval the file states, s, or None if it states none.
    """

    names: tuple[str, ...]
    columns: dict[str, np.ndarray]
    source: str
    dt: float | None = None


@dataclass(frozen=True)
class ImportOptions:
    """What the user says about the file (the command-line options).

    Attributes
    ----------
    inputs, outputs : column names or 0-based indices (as strings) of the forces and responses.
    quantity : what the outputs measure: "displacement", "velocity" or "acceleration".
    input_units, output_units : units of the file's numbers after scaling (see FORCE_UNITS,
        OUTPUT_UNITS); "SI" for numbers already in N and m, m/s or m/s^2.
    collocated : {input column: output column} driving-point pairs.
    dt : sampling interval, s (or None: from ``fs``, ``time_column`` or the file).
    fs : sampling frequency, Hz (alternative to ``dt``).
    time_column : a column of sample times in s, checked for uniform steps.
    input_scale, output_scale : factors applied to the numbers before the units (e.g. a
        sensor sensitivity, V -> g): one per column or one for all.
    scene, description : labels for the experiment record.
    excitation : "arbitrary" (identified through OKID) or "pulse": an impulse (hammer) test,
        made a pulse test by :func:`pulse_test_from_record` so ERA reads it directly.
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    quantity: str
    input_units: str
    output_units: str
    collocated: dict[str, str]
    dt: float | None = None
    fs: float | None = None
    time_column: str | None = None
    input_scale: tuple[float, ...] = (1.0,)
    output_scale: tuple[float, ...] = (1.0,)
    scene: str | None = None
    description: str | None = None
    excitation: str = "arbitrary"


# --------------------------------------------------------------------------- reading


def _number(cell: str, where: str) -> float:
    cell = cell.strip()
    if cell == "":
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise ExperimentError(f"{where}: {cell!r} is not a number") from None


def read_csv(path: str | os.PathLike, delimiter: str | None = None) -> Table:
    """Read a CSV table with a header row of column names.

    Parameters
    ----------
    path : the file; a name ending in ``.xz`` or ``.gz`` is decompressed as it is read.
    delimiter : field separator; default sniffed from the header among ``,;<tab>``.

    Returns
    -------
    Table; empty cells are NaN (a column that is empty past a first-row-only value, like the
    F-16 file's ``Fs``, is kept: only the columns selected for import must be complete).
    A trailing empty column (a line ending in the delimiter) is dropped.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    # a compressed table (the F-16 record ships as .csv.xz) is read as the text it holds
    opener = {".xz": lzma.open, ".gz": gzip.open}.get(path.suffix, open)
    with opener(path, "rt", newline="", encoding="utf-8-sig") as f:
        head = f.readline()
        if delimiter is None:
            counts = {d: head.count(d) for d in (",", ";", "\t")}
            delimiter = max(counts, key=counts.get)
            if counts[delimiter] == 0:
                raise ExperimentError(
                    f"{path}: the first line has no ',', ';' or tab: expected a header row of "
                    "column names; pass the delimiter if it is another one"
                )
        f.seek(0)
        rows = list(csv.reader(f, delimiter=delimiter))
    # blank lines at the end of the file are not samples (one in the middle is an empty row)
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    if len(rows) < 3:
        raise ExperimentError(f"{path}: needs a header row and at least two data rows")
    header = [h.strip() for h in rows[0]]
    while header and header[-1] == "":
        header.pop()
    if any(h == "" for h in header):
        raise ExperimentError(f"{path}: the header has an unnamed column (position "
                              f"{header.index('')}): name every column")
    if any(_is_number(h) for h in header):
        raise ExperimentError(f"{path}: the first row {header[:4]}... looks like data, not "
                              "column names: add a header row")
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise ExperimentError(f"{path}: duplicate column names {dup}")
    n_col = len(header)
    data = np.full((len(rows) - 1, n_col), np.nan)
    for i, row in enumerate(rows[1:]):
        line = i + 2
        cells = row[:n_col]
        extra = [c for c in row[n_col:] if c.strip()]
        if extra:
            raise ExperimentError(f"{path}, line {line}: {len(row)} fields but the header "
                                  f"names {n_col} columns")
        for j, cell in enumerate(cells):
            data[i, j] = _number(cell, f"{path}, line {line}, column {header[j]!r}")
    return Table(tuple(header), {h: data[:, j] for j, h in enumerate(header)}, str(path))


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_uff58(path: str | os.PathLike) -> list[dict]:
    """The UFF 58 data sets of a universal file (through ``pyuff``), other types skipped."""
    import pyuff

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # pyuff raises bare Exceptions on malformed files
        raise ExperimentError(f"{path}: not a readable universal file ({exc})") from exc
    if isinstance(sets, dict):
        sets = [sets]
    out = [s for s in sets if int(s.get("type", 0)) == 58]
    if not out:
        raise ExperimentError(f"{path}: no UFF 58 (function at nodal DOF) data set")
    return out


def _dof_name(node: object, direction: object) -> str:
    # UFF direction codes: 1..3 = +X..+Z, -1..-3 = -X..-Z, 4..6 rotations
    axes = {1: "+X", 2: "+Y", 3: "+Z", 4: "+RX", 5: "+RY", 6: "+RZ",
            -1: "-X", -2: "-Y", -3: "-Z", -4: "-RX", -5: "-RY", -6: "-RZ"}
    return f"{int(node)}{axes.get(int(direction), f':{int(direction)}')}"


def uff_time_table(sets: Sequence[dict], source: str) -> Table:
    """Time records (function type 1) of UFF 58 sets as a table, one column per set.

    Columns are named ``<node><dir>`` of the response (e.g. ``12+Z``); the sampling interval
    is the sets' abscissa increment, which must agree.
    """
    time_sets = [s for s in sets if int(s.get("func_type", 0)) == 1]
    if not time_sets:
        kinds = sorted({int(s.get("func_type", 0)) for s in sets})
        raise ImportOptionError(f"{source}: no time-response record (UFF 58 function type 1); "
                                f"function types present: {kinds} (4 = FRF: import the FRF "
                                "records, frf=True)", fields=("frf",))
    names, cols, incs = [], {}, []
    for s in time_sets:
        name = _dof_name(s["rsp_node"], s["rsp_dir"])
        if name in cols:
            raise ExperimentError(f"{source}: two time records for DOF {name}: one per DOF")
        names.append(name)
        cols[name] = np.asarray(s["data"], dtype=float)
        incs.append(float(s.get("abscissa_inc", 0.0)))
    lengths = {c.size for c in cols.values()}
    if len(lengths) != 1:
        raise ExperimentError(f"{source}: time records of different lengths {sorted(lengths)}")
    inc = incs[0]
    if not inc > 0 or any(abs(i - inc) > _UNIFORM_TOL * inc for i in incs):
        raise ExperimentError(f"{source}: the records' abscissa increments {sorted(set(incs))} "
                              "are not one positive sampling interval: repair the records' "
                              "abscissa increments")
    return Table(tuple(names), cols, source, dt=inc)


# --------------------------------------------------------------------------- selecting


def _column(table: Table, key: str) -> str:
    if key in table.columns:
        return key
    if key.isdigit() and int(key) < len(table.names):
        return table.names[int(key)]
    raise ExperimentError(
        f"{table.source}: no column {key!r}; columns are {list(table.names)} (or 0-based "
        "indices)"
    )


def _scales(values: Sequence[float], n: int, option: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        v = np.full(n, float(v[0]))
    if v.size != n:
        raise ImportOptionError(f"{option} needs one factor or one per column ({n}), got "
                                f"{v.size}", fields=(option,))
    if not np.all(np.isfinite(v)) or np.any(v == 0):
        raise ImportOptionError(f"{option} factors must be finite and non-zero, got "
                                f"{v.tolist()}", fields=(option,))
    return v


def unit_factor(unit: str, kind: str) -> float:
    """Factor from ``unit`` to SI for ``kind`` ("force" or an output quantity)."""
    table = FORCE_UNITS if kind == "force" else OUTPUT_UNITS[kind]
    if unit == "SI":
        return 1.0
    if unit not in table:
        what = "input (force)" if kind == "force" else f"{kind} output"
        raise ExperimentError(
            f"unknown {what} unit {unit!r}: use one of {list(table)} or 'SI' (numbers already "
            f"in SI), and a scale factor for anything else"
        )
    return table[unit]


def _sampling(table: Table, opts: ImportOptions) -> tuple[float, np.ndarray | None]:
    """The sampling interval and the time stamps (None: t = k dt)."""
    given = [x for x in (opts.dt, opts.fs, opts.time_column) if x is not None]
    if len(given) > 1:
        raise ImportOptionError("the sampling is given more than once: set only one of dt, fs "
                                "and time_column", fields=("dt", "fs", "time_column"))
    if opts.time_column is not None:
        t = table.columns[_column(table, opts.time_column)]
        if np.isnan(t).any():
            raise ExperimentError(f"{table.source}: the time column has empty/NaN cells "
                                  f"(first at data row {int(np.argmax(np.isnan(t))) + 1})")
        steps = np.diff(t)
        dt = float(np.median(steps))
        if not dt > 0:
            raise ExperimentError(f"{table.source}: the time column does not increase")
        dev = np.abs(t - (t[0] + np.arange(t.size) * dt))
        if dev.max() > _UNIFORM_TOL * dt:
            k = int(np.argmax(dev > _UNIFORM_TOL * dt))
            raise ExperimentError(
                f"{table.source}: time stamps are not uniform (data row {k + 1}: t = {t[k]!r}, "
                f"expected {t[0] + k * dt!r} for dt = {dt!r} s): resample the record to a "
                "uniform grid first"
            )
        return dt, t - t[0]
    if opts.fs is not None:
        dt = 1.0 / float(opts.fs) if float(opts.fs) > 0 else math.nan
    elif opts.dt is not None:
        dt = float(opts.dt)
    elif table.dt is not None:
        dt = table.dt
    else:
        hint = ""
        for name in table.names:
            if name.lower() in ("fs", "rate", "sampling", "sample_rate", "dt"):
                first = table.columns[name][0]
                hint = (f" (column {name!r} holds {first:g} in its first row: if that is the "
                        f"rate in Hz, set fs = {first:g})")
                break
        raise ImportOptionError(
            f"{table.source} does not state the sampling unambiguously: set dt (s), fs (Hz) or "
            f"time_column (a column of times in s){hint}", fields=("dt", "fs", "time_column")
        )
    if not (math.isfinite(dt) and dt > 0):
        raise ExperimentError(f"the sampling interval must be positive, got dt = {dt!r}")
    if table.dt is not None and abs(table.dt - dt) > _UNIFORM_TOL * dt:
        raise ExperimentError(f"{table.source} states dt = {table.dt!r} s but {dt!r} s was "
                              "given: drop the option or fix it")
    return dt, None


#: An impulse record's force is the "hit" where |u| exceeds this fraction of its peak.
_HIT_FRACTION = 0.05
#: ... and the hit may last at most this fraction of the record (else it is not an impulse).
_HIT_MAX_FRACTION = 0.02


def pulse_test_from_record(u: np.ndarray, y: np.ndarray,
                           names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, str]:
    """An impulse (hammer) record as a pulse test: (u, y, a note for the description).

    The hit is the samples where |u| is above 5 % of its peak. It is replaced by a one-sample
    pulse of the same impulse (``sum(u) dt``, so amplitude ``sum(u)`` over the hit) at the
    sample nearest the hit's centre (its impulse-weighted mean time; the first sample for a
    hit whose impulse cancels), and the record is cut to start there: exact when the force
    already is a one-sample pulse, an approximation good to the hit's duration otherwise
    (a hit of w samples shapes the spectrum above ~1 / (w dt), and a centre between two
    samples leaves half a sample of timing; the note states both). Refused when the force is on more
    than one input or lasts more than 2 % of the record: that is arbitrary excitation.
    """
    peak = np.abs(u).max(axis=0)
    if not np.any(peak > 0):
        raise ExperimentError("excitation 'pulse': the force is zero throughout")
    hit = np.abs(u) > _HIT_FRACTION * peak.max()
    chans = np.flatnonzero(hit.any(axis=0))
    if chans.size != 1:
        raise ExperimentError(
            f"excitation 'pulse': the force acts on {chans.size} inputs "
            f"({[names[c] for c in chans]}); a pulse test excites one: import each hit "
            "separately or use excitation 'arbitrary'")
    j = int(chans[0])
    rows = np.flatnonzero(hit[:, j])
    k0, k1 = int(rows[0]), int(rows[-1]) + 1
    width = k1 - k0
    if width > max(1, _HIT_MAX_FRACTION * u.shape[0]):
        raise ExperimentError(
            f"excitation 'pulse': the force on {names[j]!r} lasts {width} samples "
            f"({100 * width / u.shape[0]:.1f} % of the record, more than "
            f"{100 * _HIT_MAX_FRACTION:.0f} %): not an impulse; use excitation 'arbitrary' "
            "(OKID) or cut the record to one hit")
    a = float(u[k0:k1, j].sum())
    # the pulse goes where the hit's impulse is centred: put at a wide hit's first sample
    # it leads the response by (width - 1) / 2 samples, and the diagnosis found that as a
    # record-wide sample offset (a 2-sample hit at 0.1 s: 0.045 s)
    w = u[k0:k1, j]
    c = float(np.arange(k0, k1) @ w / a) if abs(a) > 1e-9 * np.abs(w).sum() else float(k0)
    # half-way rounds to the earlier sample: the response is then late, a positive delay
    # the diagnosis can fit (a sample_offset), never an early one it cannot
    kc = int(np.clip(np.ceil(c - 0.5), k0, k1 - 1))
    pulse = np.zeros((u.shape[0] - kc, u.shape[1]))
    pulse[0, j] = a
    where = (f"at sample {kc}" if width == 1 else
             f"at samples {k0}-{k1 - 1}, impulse centred at {c:.3g}")
    note = (f"impulse on {names[j]!r} {where} ({width} sample(s) wide) taken as a one-sample "
            f"pulse of {a:.6g} N (same impulse) at sample {kc}, record cut to start there"
            + ("" if c == kc else f" (the hit's centre is {c - kc:+.3g} sample from it)"))
    return pulse, np.array(y[kc:], dtype=float), note


def experiment_from_table(table: Table, opts: ImportOptions) -> Experiment:
    """One test with arbitrary excitation from a table's columns, in SI units.

    Raises
    ------
    ExperimentError
        Unknown columns or units, a column used twice, empty/NaN cells in a selected column
        (with the first row), non-uniform or missing sampling, bad collocation.
    """
    if opts.quantity not in OUTPUT_QUANTITIES:
        raise ImportOptionError(f"quantity must be one of {OUTPUT_QUANTITIES}, got "
                                f"{opts.quantity!r}", fields=("quantity",))
    if not opts.inputs or not opts.outputs:
        raise ImportOptionError("name at least one input and one output column (inputs, "
                                "outputs)", fields=("inputs", "outputs"))
    ins = [_column(table, c) for c in opts.inputs]
    outs = [_column(table, c) for c in opts.outputs]
    used = ins + outs + ([_column(table, opts.time_column)] if opts.time_column else [])
    if len(set(used)) != len(used):
        dup = sorted({c for c in used if used.count(c) > 1})
        raise ExperimentError(f"column(s) {dup} selected more than once")
    f_in = unit_factor(opts.input_units, "force")
    f_out = unit_factor(opts.output_units, opts.quantity)
    s_in = _scales(opts.input_scale, len(ins), "input_scale") * f_in
    s_out = _scales(opts.output_scale, len(outs), "output_scale") * f_out
    u = np.column_stack([table.columns[c] for c in ins]) * s_in
    y = np.column_stack([table.columns[c] for c in outs]) * s_out
    for label, arr, names in (("input", u, ins), ("output", y, outs)):
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = (int(v) for v in np.argwhere(bad)[0])
            raise ExperimentError(
                f"{table.source}: {int(bad.any(axis=1).sum())} row(s) with empty/NaN {label} "
                f"values (first: data row {row + 1}, column {names[col]!r}): ERA needs every "
                "sample; cut the record to the complete rows or repair them"
            )
    dt, t = _sampling(table, opts)
    n = u.shape[0]
    colloc = {}
    for i, o in opts.collocated.items():
        ci, co = _column(table, i), _column(table, o)
        if ci not in ins or co not in outs:
            raise ImportOptionError(f"collocated pair {i}={o}: {ci!r} must be an input and "
                                    f"{co!r} an output", fields=("collocated",))
        colloc[ci] = co
    desc = opts.description or (
        f"imported from {Path(table.source).name}: inputs {ins} in {opts.input_units} x "
        f"{s_in.tolist()} -> N, outputs {outs} ({opts.quantity}) in {opts.output_units} x "
        f"{s_out.tolist()} -> SI")
    if opts.excitation == "pulse":
        u, y, note = pulse_test_from_record(u, y, ins)
        t, desc = None, f"{desc}; {note}"
        n = u.shape[0]
    elif opts.excitation != "arbitrary":
        raise ExperimentError(f"excitation must be 'pulse' or 'arbitrary', got "
                              f"{opts.excitation!r}")
    test = Test(input=ins[int(np.argmax(np.abs(u[0])))] if opts.excitation == "pulse"
                else ins[0], excitation=opts.excitation,
                t=np.arange(n) * dt if t is None else t, u=u, y=y, topic="/test/0")
    return Experiment(dt=dt, inputs=tuple(ins), outputs=tuple(outs),
                      output_quantity=opts.quantity, collocated=colloc, tests=(test,),
                      scene=opts.scene, description=desc,
                      # the numbers were scaled to SI above, whatever units the file used
                      input_units=SI_INPUT_UNITS, output_units=SI_OUTPUT_UNITS[opts.quantity])


# --------------------------------------------------------------------------- FRF records


@dataclass(frozen=True)
class FrfTable:
    """FRF matrix from UFF 58 function-type-4 records.

    Attributes
    ----------
    freqs_hz : (L,) uniform lines, Hz.
    frf : (L, p, m) complex, output units per input unit as stored in the file.
    inputs, outputs : reference and response DOF names (``<node><dir>``).
    source : file name.
    """

    freqs_hz: np.ndarray
    frf: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    source: str


def uff_frf_table(sets: Sequence[dict], source: str) -> FrfTable:
    """The FRF records (function type 4) of UFF 58 sets as an (L, p, m) matrix."""
    frf_sets = [s for s in sets if int(s.get("func_type", 0)) == 4]
    if not frf_sets:
        kinds = sorted({int(s.get("func_type", 0)) for s in sets})
        raise ImportOptionError(f"{source}: no FRF record (UFF 58 function type 4); function "
                                f"types present: {kinds} (1 = time response: import the time "
                                "records, frf=False)", fields=("frf",))
    ins, outs, cells = [], [], {}
    for s in frf_sets:
        i, o = _dof_name(s["ref_node"], s["ref_dir"]), _dof_name(s["rsp_node"], s["rsp_dir"])
        ins += [i] if i not in ins else []
        outs += [o] if o not in outs else []
        if (o, i) in cells:
            raise ExperimentError(f"{source}: two FRF records for response {o}, reference {i}")
        cells[(o, i)] = s
    missing = [(o, i) for o in outs for i in ins if (o, i) not in cells]
    if missing:
        raise ExperimentError(f"{source}: the FRF matrix is incomplete, no record for "
                              f"(response, reference) {missing[:4]}: every pair is needed")
    x0 = np.asarray(frf_sets[0]["x"], dtype=float)
    for s in frf_sets:
        x = np.asarray(s["x"], dtype=float)
        if x.shape != x0.shape or np.max(np.abs(x - x0)) > _UNIFORM_TOL * max(x0.max(), 1.0):
            raise ExperimentError(f"{source}: the FRF records have different frequency lines")
    H = np.zeros((x0.size, len(outs), len(ins)), dtype=complex)
    for (o, i), s in cells.items():
        H[:, outs.index(o), ins.index(i)] = np.asarray(s["data"], dtype=complex)
    return FrfTable(x0, H, tuple(ins), tuple(outs), source)


def frf_to_zoh_pulse(freqs_hz: np.ndarray, frf: np.ndarray, dt: float | None = None):
    """ZOH pulse response (Markov parameters) of a continuous-time FRF, by inverse FFT.

    A unit force pulse held over one sample has the spectrum
    ``P(f) = (1 - exp(-i 2 pi f dt)) / (i 2 pi f)``, so the sampled ZOH pulse response is the
    inverse transform of ``H(f) P(f) / dt`` (the IFFT of :func:`identification.frf.markov_from_frf`
    carries the factor ``dt``). Exact to the extent ``H`` is negligible above ``1 / (2 dt)``;
    periodic with the record length ``1 / df`` (wrap-around, see identification.frf).

    Returns
    -------
    identification.frf.FrfMarkov of the ZOH pulse response.
    """
    from identification.frf import markov_from_frf

    f = np.asarray(freqs_hz, dtype=float)
    if dt is None:
        dt = 1.0 / (2.0 * f[-1])
    w = 2 * np.pi * f * dt
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(w > 0, (1 - np.exp(-1j * w)) / (1j * np.where(w > 0, w, 1.0)), 1.0)
    return markov_from_frf(f, np.asarray(frf) * p[:, None, None], dt=dt)


def experiment_from_frf(tab: FrfTable, opts: ImportOptions) -> Experiment:
    """Pulse tests (one per reference) equivalent to an FRF matrix, in SI units.

    Column selection uses the DOF names of the records (``opts.inputs``/``opts.outputs`` may be
    empty to take all); the sampling interval is ``opts.dt`` or ``1 / (2 f_max)``.
    """
    if opts.quantity not in OUTPUT_QUANTITIES:
        raise ImportOptionError(f"quantity must be one of {OUTPUT_QUANTITIES}, got "
                                f"{opts.quantity!r}", fields=("quantity",))
    pick_in = list(tab.inputs) if not opts.inputs else list(opts.inputs)
    pick_out = list(tab.outputs) if not opts.outputs else list(opts.outputs)
    for names, have, what in ((pick_in, tab.inputs, "reference"),
                              (pick_out, tab.outputs, "response")):
        unknown = [n for n in names if n not in have]
        if unknown:
            raise ExperimentError(f"{tab.source}: no {what} DOF {unknown}; the file has "
                                  f"{list(have)}")
    H = tab.frf[:, [tab.outputs.index(o) for o in pick_out]][:, :, [tab.inputs.index(i)
                                                                      for i in pick_in]]
    s_in = _scales(opts.input_scale, len(pick_in), "input_scale") * unit_factor(
        opts.input_units, "force")
    s_out = _scales(opts.output_scale, len(pick_out), "output_scale") * unit_factor(
        opts.output_units, opts.quantity)
    H = H * s_out[None, :, None] / s_in[None, None, :]
    if not np.all(np.isfinite(H)):
        raise ExperimentError(f"{tab.source}: the FRF has NaN/inf values")
    fm = frf_to_zoh_pulse(tab.freqs_hz, H, opts.dt)
    n, m = fm.markov.shape[0], len(pick_in)
    t = np.arange(n) * fm.dt
    tests = []
    for j, name in enumerate(pick_in):
        u = np.zeros((n, m))
        u[0, j] = 1.0
        tests.append(Test(input=name, excitation="pulse", t=t, u=u, y=fm.markov[:, :, j],
                          topic=f"/test/{j}"))
    colloc = dict(opts.collocated)
    for i, o in colloc.items():
        if i not in pick_in or o not in pick_out:
            raise ImportOptionError(f"collocated pair {i}={o}: {i!r} must be a reference and "
                                    f"{o!r} a response DOF", fields=("collocated",))
    desc = opts.description or (
        f"imported from {Path(tab.source).name}: FRF records as equivalent ZOH pulse tests "
        f"(inverse FFT, dt {fm.dt:g} s, periodic with the record length {fm.period * fm.dt:g} s:"
        f" wrap-around), {opts.quantity} per force, SI")
    return Experiment(dt=fm.dt, inputs=tuple(pick_in), outputs=tuple(pick_out),
                      output_quantity=opts.quantity, collocated=colloc, tests=tuple(tests),
                      scene=opts.scene, description=desc,
                      # the numbers were scaled to SI above, whatever units the file used
                      input_units=SI_INPUT_UNITS, output_units=SI_OUTPUT_UNITS[opts.quantity])


def import_csv(path: str | os.PathLike, opts: ImportOptions,
               delimiter: str | None = None) -> Experiment:
    """A CSV file of time records as an experiment (see :func:`experiment_from_table`)."""
    return experiment_from_table(read_csv(path, delimiter), opts)


def import_uff(path: str | os.PathLike, opts: ImportOptions, frf: bool = False) -> Experiment:
    """A universal file's UFF 58 time records (or, with ``frf``, FRF records) as an experiment."""
    sets = read_uff58(path)
    if frf:
        return experiment_from_frf(uff_frf_table(sets, str(path)), opts)
    return experiment_from_table(uff_time_table(sets, str(path)), opts)
