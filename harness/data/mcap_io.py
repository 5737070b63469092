"""MCAP files, format v1 (docs/mcap-format.md): write atomically, read with validation."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from harness.data.atomic import atomic_path
from harness.data.experiment import Experiment, ExperimentError, Test, TruthRecord

FORMAT_VERSION = "1"
EXPERIMENT_RECORD = "modal_harness/experiment"
TRUTH_RECORD = "modal_harness/truth"
SCHEMA_NAME = "modal_harness.Sample"
#: JSON schema of one message (one sample of one test).
SAMPLE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA_NAME,
    "description": "One sample of a modal test: time, input forces, sensor outputs.",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "sample time, seconds"},
        "u": {"type": "array", "items": {"type": "number"},
              "description": "input forces, in the order of the 'inputs' metadata"},
        "y": {"type": "array", "items": {"type": "number"},
              "description": "outputs, in the order of the 'outputs' metadata"},
    },
    "required": ["t", "u", "y"],
}


class MCAPFormatError(ExperimentError):
    """A file that is not a valid modal_harness MCAP v1 file; the message says why."""


def _ns(t: float) -> int:
    # log_time must be an int: a float corrupts the mcap writer state
    return int(round(t * 1e9))


def _matrix(a: np.ndarray) -> str:
    return json.dumps(np.asarray(a, dtype=float).tolist())


def write_experiment(path: str | os.PathLike, exp: Experiment, *,
                     chunk_size: int = 4 * 2**20) -> Path:
    """Write ``exp`` as an MCAP v1 file (zstd chunks, summary, index), atomically.

    The file appears under ``path`` only when complete (temp file in the same directory,
    fsync, rename), so a crash never leaves a partial file behind.
    """
    from mcap.writer import CompressionType, Writer

    if not isinstance(exp, Experiment):
        raise TypeError(f"write_experiment needs an Experiment, got {type(exp).__name__}")
    path = Path(path)
    if not path.parent.exists():
        raise FileNotFoundError(f"directory {path.parent} does not exist")
    meta = {
        "format_version": FORMAT_VERSION,
        "dt": repr(exp.dt),
        "inputs": json.dumps(list(exp.inputs)),
        "outputs": json.dumps(list(exp.outputs)),
        "output_quantity": exp.output_quantity,
        "collocated": json.dumps(exp.collocated),
        "tests": json.dumps([{"topic": t.topic, "input": t.input, "excitation": t.excitation}
                             for t in exp.tests]),
    }
    if exp.scene is not None:
        meta["scene"] = exp.scene
    if exp.description is not None:
        meta["description"] = exp.description
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="", library="modal-harness")
        schema = w.register_schema(SCHEMA_NAME, "jsonschema",
                                   json.dumps(SAMPLE_SCHEMA).encode())
        w.add_metadata(EXPERIMENT_RECORD, meta)
        if exp.truth is not None:
            tr = exp.truth
            w.add_metadata(TRUTH_RECORD, {
                "M": _matrix(tr.M), "D": _matrix(tr.D), "K": _matrix(tr.K),
                "B": _matrix(tr.B), "H": _matrix(tr.H),
                "noise": json.dumps(tr.noise), "effects": json.dumps(list(tr.effects)),
            })
        dumps = json.dumps
        for test in exp.tests:
            ch = w.register_channel(test.topic, "json", schema)
            for k, (t, u, y) in enumerate(zip(test.t.tolist(), test.u.tolist(),
                                              test.y.tolist(), strict=True)):
                ns = _ns(t)
                w.add_message(ch, log_time=ns, publish_time=ns, sequence=k,
                              data=dumps({"t": t, "u": u, "y": y}).encode())
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    return path


def _json_field(meta: dict[str, str], key: str, record: str, kind: type):
    if key not in meta:
        raise MCAPFormatError(f"metadata record {record!r} lacks the key {key!r}")
    try:
        value = json.loads(meta[key])
    except json.JSONDecodeError as exc:
        raise MCAPFormatError(f"{record}.{key} is not valid JSON ({exc})") from None
    if not isinstance(value, kind):
        raise MCAPFormatError(f"{record}.{key} must be a JSON {kind.__name__}, got {meta[key]!r}")
    return value


def _read_truth(meta: dict[str, str]) -> TruthRecord:
    arrays = {}
    for key in ("M", "D", "K", "B", "H"):
        value = _json_field(meta, key, TRUTH_RECORD, list)
        try:
            arrays[key] = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise MCAPFormatError(f"{TRUTH_RECORD}.{key} is not a numeric matrix") from None
    noise = _json_field(meta, "noise", TRUTH_RECORD, dict) if "noise" in meta else {}
    effects = _json_field(meta, "effects", TRUTH_RECORD, list) if "effects" in meta else []
    return TruthRecord(noise=noise, effects=tuple(effects), **arrays)


def read_experiment(path: str | os.PathLike) -> Experiment:
    """Read and validate an MCAP v1 experiment file.

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    MCAPFormatError (a ValueError)
        Naming the problem: not MCAP / truncated / corrupted, missing metadata record or
        key, unknown format version, a test without a channel or messages, a message with
        the wrong number of inputs or outputs, NaN, non-uniform or inconsistent times.
    """
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    hint = "; the file is truncated or corrupted: re-export it (a partial file is not used)"
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise MCAPFormatError(f"{path}: MCAP file has no summary section{hint}")
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            meta = metadata.get(EXPERIMENT_RECORD)
            if meta is None:
                raise MCAPFormatError(
                    f"{path}: missing metadata record {EXPERIMENT_RECORD!r}; it is not a "
                    "modal_harness experiment (see docs/mcap-format.md)")
            version = meta.get("format_version")
            if version != FORMAT_VERSION:
                raise MCAPFormatError(
                    f"{path}: unknown format_version {version!r}; this reader understands "
                    f"{FORMAT_VERSION!r} (upgrade modal-harness or re-export as v1)")
            tests_meta = _json_field(meta, "tests", EXPERIMENT_RECORD, list)
            topics = {}
            for k, tm in enumerate(tests_meta):
                if not isinstance(tm, dict) or not {"topic", "input", "excitation"} <= set(tm):
                    raise MCAPFormatError(
                        f"{path}: tests[{k}] must be an object with topic, input, excitation")
                topics[tm["topic"]] = []
            for _, channel, message in reader.iter_messages(topics=list(topics),
                                                            log_time_order=False):
                if channel.message_encoding != "json":
                    raise MCAPFormatError(f"{path}: channel {channel.topic} has message "
                                          f"encoding {channel.message_encoding!r}, need 'json'")
                topics[channel.topic].append((message.log_time, message.data))
    except MCAPFormatError:
        raise
    except Exception as exc:  # the mcap library raises many types on damaged input
        raise MCAPFormatError(f"{path}: cannot read MCAP ({type(exc).__name__}: {exc}){hint}") \
            from None
    try:
        dt = float(meta["dt"])
    except KeyError:
        raise MCAPFormatError(f"metadata record {EXPERIMENT_RECORD!r} lacks the key 'dt'") \
            from None
    except ValueError:
        raise MCAPFormatError(f"{path}: dt {meta['dt']!r} is not a number of seconds") from None
    inputs = _json_field(meta, "inputs", EXPERIMENT_RECORD, list)
    outputs = _json_field(meta, "outputs", EXPERIMENT_RECORD, list)
    collocated = _json_field(meta, "collocated", EXPERIMENT_RECORD, dict)
    if "output_quantity" not in meta:
        raise MCAPFormatError(f"metadata record {EXPERIMENT_RECORD!r} lacks 'output_quantity'")
    tests = []
    for tm in tests_meta:
        tests.append(_decode_test(path, tm, topics[tm["topic"]], len(inputs), len(outputs)))
    truth = _read_truth(metadata[TRUTH_RECORD]) if TRUTH_RECORD in metadata else None
    try:
        return Experiment(dt=dt, inputs=tuple(inputs), outputs=tuple(outputs),
                          output_quantity=meta["output_quantity"], collocated=collocated,
                          tests=tuple(tests), scene=meta.get("scene"),
                          description=meta.get("description"), truth=truth)
    except MCAPFormatError:
        raise
    except ExperimentError as exc:
        raise MCAPFormatError(f"{path}: {exc}") from None


def _decode_test(path: Path, tm: dict, messages: list, m: int, p: int) -> Test:
    topic = tm["topic"]
    if not messages:
        raise MCAPFormatError(f"{path}: test {topic} has no messages (no channel or empty)")
    messages.sort(key=lambda lm: lm[0])
    n = len(messages)
    t = np.empty(n)
    u = np.empty((n, m))
    y = np.empty((n, p))
    for k, (log_time, data) in enumerate(messages):
        try:
            msg = json.loads(data)
            t[k] = msg["t"]
            uk, yk = msg["u"], msg["y"]
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise MCAPFormatError(f"{path}: {topic} sample {k} is not a "
                                  f"{{'t', 'u', 'y'}} JSON object ({exc})") from None
        if len(uk) != m or len(yk) != p:
            raise MCAPFormatError(
                f"{path}: {topic} sample {k} has {len(uk)} inputs and {len(yk)} outputs; the "
                f"metadata lists {m} inputs and {p} outputs (mismatched lengths)")
        try:
            u[k] = uk
            y[k] = yk
        except (TypeError, ValueError):
            raise MCAPFormatError(f"{path}: {topic} sample {k} has non-numeric u or y") from None
        if log_time != _ns(t[k]) and abs(log_time - t[k] * 1e9) > 1.0:
            raise MCAPFormatError(
                f"{path}: {topic} sample {k}: log_time {log_time} ns does not match "
                f"t = {t[k]!r} s (must be round(t * 1e9))")
    for label, a in (("t", t), ("u", u), ("y", y)):
        if not np.all(np.isfinite(a)):
            k = int(np.argwhere(~np.isfinite(a))[0][0])
            raise MCAPFormatError(f"{path}: {topic} sample {k}: {label} contains NaN or inf")
    return Test(input=tm["input"], excitation=tm["excitation"], t=t, u=u, y=y, topic=topic)
