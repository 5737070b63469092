"""MCAP files, format v1 and v2 (docs/mcap-format.md): write atomically, read with validation.

v1 (the default) has JSON messages, v2 the same file with CDR messages. Both carry sha256
digests of their metadata records and every MCAP CRC, all checked on reading.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np

from harness.data.atomic import atomic_path
from harness.data.experiment import Experiment, ExperimentError, Test, TruthRecord

#: the version written by default (JSON messages); "2" (CDR messages) is written on request
FORMAT_VERSION = "1"
#: versions this reader understands: v2 is v1 with binary CDR messages (docs/mcap-format.md)
FORMAT_VERSIONS = ("1", "2")
#: v2 message schema (ROS 2 .msg, CDR-encoded): Foxglove plots ``/test/0.y[3]`` as for v1
ROS2MSG_NAME = "modal_harness/msg/Sample"
ROS2MSG_SCHEMA = "float64 t\nfloat64[] u\nfloat64[] y\n"
_MESSAGE_ENCODING = {"1": "json", "2": "cdr"}
_CDR_HEADER = b"\x00\x01\x00\x00"  # CDR, little endian, no options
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


#: Metadata key of the experiment record holding the sha256 of its other keys; optional, so
#: files written before it (and by hand) still read, and v1 readers ignore it.
DIGEST_KEY = "sha256"
#: Experiment-record key holding the sha256 of the truth record (ties the two together).
TRUTH_DIGEST_KEY = "truth_sha256"
#: Experiment-record key: JSON list of the number of samples of each test (a dropped chunk).
N_SAMPLES_KEY = "n_samples"
_CORRUPTED = ("the file is truncated or corrupted: re-export or re-simulate it (its data "
              "cannot be trusted)")


class MCAPFormatError(ExperimentError):
    """A file that is not a valid modal_harness MCAP v1 file; the message says why."""


def record_digest(meta: dict[str, str]) -> str:
    """sha256 (hex) of a metadata record's keys and values, except the digest key itself.

    Canonical form: the JSON text of the sorted (key, value) pairs, UTF-8. MCAP metadata has
    no CRC of its own: this is what catches a flipped bit in the truth or experiment record.
    """
    items = sorted((k, v) for k, v in meta.items() if k != DIGEST_KEY)
    return hashlib.sha256(json.dumps(items).encode()).hexdigest()


def _ns(t: float) -> int:
    # log_time must be an int: a float corrupts the mcap writer state
    return int(round(t * 1e9))


def _matrix(a: np.ndarray) -> str:
    return json.dumps(np.asarray(a, dtype=float).tolist())


def _encode_json_reference(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> list[bytes]:
    """One ``json.dumps`` per sample: the v1 definition the fast encoder must equal."""
    dumps = json.dumps
    return [dumps({"t": tk, "u": uk, "y": yk}).encode()
            for tk, uk, yk in zip(t.tolist(), u.tolist(), y.tolist(), strict=True)]


def encode_json_samples(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> list[bytes]:
    """The v1 message payloads of a test, byte-identical to ``json.dumps`` per sample.

    ``json.dumps`` writes a finite float as ``float.__repr__``, which ``%r`` also calls, so
    one ``%`` over a template repeated N times gives the same bytes without building a dict
    and two lists per sample. Non-finite values (which :class:`Experiment` refuses) take the
    ``json.dumps`` path, so they are written as ``NaN``/``Infinity`` exactly as before.
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    n = t.shape[0]
    if n == 0:
        return []
    if not (np.isfinite(t).all() and np.isfinite(u).all() and np.isfinite(y).all()):
        return _encode_json_reference(t, u, y)
    row = ('{"t": %r, "u": [' + ", ".join(["%r"] * u.shape[1]) + '], "y": ['
           + ", ".join(["%r"] * y.shape[1]) + "]}\n")
    flat = np.column_stack([t, u.reshape(n, -1), y.reshape(n, -1)]).ravel().tolist()
    # "\n" never occurs inside a payload: it separates the samples
    return ((row * n) % tuple(flat)).encode().split(b"\n")[:n]


def _cdr_layout(m: int, p: int) -> tuple[int, int, int]:
    """Byte offsets of u's data, y's length and the message size of a v2 sample.

    CDR (XCDR1) aligns each primitive to its size, counted from after the 4-byte
    encapsulation header: t at 4, len(u) at 12, u at 20 (8-aligned: 16 + 4),
    len(y) right after u, y at the next 8-aligned offset.
    """
    u0 = 4 + 16
    ylen = u0 + 8 * m
    y0 = 4 + ((ylen - 4 + 4 + 7) // 8) * 8
    return u0, ylen, y0 + 8 * p


def encode_cdr_samples(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> list[bytes]:
    """v2 message payloads: one CDR ``modal_harness/msg/Sample`` per sample, built with numpy."""
    t = np.asarray(t, dtype="<f8")
    n, m, p = t.shape[0], u.shape[1], y.shape[1]
    u0, ylen, size = _cdr_layout(m, p)
    y0 = size - 8 * p
    buf = np.zeros((n, size), dtype=np.uint8)
    buf[:, :4] = np.frombuffer(_CDR_HEADER, dtype=np.uint8)
    buf[:, 4:12] = t.reshape(n, 1).view(np.uint8)
    buf[:, 12:16] = np.array([m], dtype="<u4").view(np.uint8)
    buf[:, u0:ylen] = np.ascontiguousarray(u, dtype="<f8").view(np.uint8).reshape(n, -1)
    buf[:, ylen:ylen + 4] = np.array([p], dtype="<u4").view(np.uint8)
    buf[:, y0:] = np.ascontiguousarray(y, dtype="<f8").view(np.uint8).reshape(n, -1)
    raw = buf.tobytes()
    return [raw[k * size:(k + 1) * size] for k in range(n)]


def _decode_cdr(datas: list[bytes], m: int, p: int):
    """(t, u, y) of v2 payloads, or a string saying what is wrong with them."""
    u0, ylen, size = _cdr_layout(m, p)
    if any(len(d) != size for d in datas):
        k = next(k for k, d in enumerate(datas) if len(d) != size)
        return (f"sample {k} has {len(datas[k])} bytes; {m} inputs and {p} outputs make "
                f"{size} (mismatched lengths, or not a CDR {ROS2MSG_NAME})")
    buf = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), size)
    header = np.frombuffer(_CDR_HEADER, dtype=np.uint8)
    lens = np.ascontiguousarray(buf[:, [12, 13, 14, 15, ylen, ylen + 1, ylen + 2, ylen + 3]])
    bad = ~((buf[:, :4] == header).all(axis=1)
            & (lens.view("<u4") == np.array([m, p], dtype="<u4")).all(axis=1))
    if bad.any():
        return (f"sample {int(np.argmax(bad))} is not a little-endian CDR {ROS2MSG_NAME} with "
                f"{m} inputs and {p} outputs")
    def f8(a, b):
        return np.ascontiguousarray(buf[:, a:b]).view("<f8").astype(float)
    return f8(4, 12)[:, 0], f8(u0, ylen), f8(size - 8 * p, size)


def write_experiment(path: str | os.PathLike, exp: Experiment, *,
                     chunk_size: int = 4 * 2**20, format_version: str = FORMAT_VERSION) -> Path:
    """Write ``exp`` as an MCAP v1 file (zstd chunks, summary, index), atomically.

    ``format_version="2"`` writes the same file with binary CDR messages (ROS 2 schema
    ``modal_harness/msg/Sample``): bit-exact too, faster to write and read, still plotted by
    Foxglove, but not readable by a modal-harness older than v2 support.

    The file appears under ``path`` only when complete (temp file in the same directory,
    fsync, rename), so a crash never leaves a partial file behind.
    """
    from mcap.writer import CompressionType, Writer

    if not isinstance(exp, Experiment):
        raise TypeError(f"write_experiment needs an Experiment, got {type(exp).__name__}")
    if format_version not in FORMAT_VERSIONS:
        raise ValueError(f"format_version must be one of {FORMAT_VERSIONS}, "
                         f"got {format_version!r}")
    path = Path(path)
    if not path.parent.exists():
        raise FileNotFoundError(f"directory {path.parent} does not exist")
    meta = {
        "format_version": format_version,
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
    # optional keys (v1 readers ignore unknown keys): written only when the units are known
    if exp.input_units is not None:
        meta["input_units"] = exp.input_units
    if exp.output_units is not None:
        meta["output_units"] = exp.output_units
    truth_meta = None
    if exp.truth is not None:
        tr = exp.truth
        truth_meta = {
            "M": _matrix(tr.M), "D": _matrix(tr.D), "K": _matrix(tr.K),
            "B": _matrix(tr.B), "H": _matrix(tr.H),
            "noise": json.dumps(tr.noise), "effects": json.dumps(list(tr.effects)),
        }
        meta[TRUTH_DIGEST_KEY] = record_digest(truth_meta)
    meta[N_SAMPLES_KEY] = json.dumps([len(t.t) for t in exp.tests])
    meta[DIGEST_KEY] = record_digest(meta)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        # data-section CRC on: with the summary CRC it covers every byte the reader uses
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                   enable_data_crcs=True)
        w.start(profile="", library="modal-harness")
        if format_version == "1":
            schema = w.register_schema(SCHEMA_NAME, "jsonschema",
                                       json.dumps(SAMPLE_SCHEMA).encode())
            encode = encode_json_samples
        else:
            schema = w.register_schema(ROS2MSG_NAME, "ros2msg", ROS2MSG_SCHEMA.encode())
            encode = encode_cdr_samples
        w.add_metadata(EXPERIMENT_RECORD, meta)
        if truth_meta is not None:
            w.add_metadata(TRUTH_RECORD, truth_meta)
        add = w.add_message
        for test in exp.tests:
            ch = w.register_channel(test.topic, _MESSAGE_ENCODING[format_version], schema)
            log_times = np.rint(np.asarray(test.t, dtype=float) * 1e9).astype(np.int64).tolist()
            for k, (ns, data) in enumerate(zip(
                    log_times, encode(test.t, test.u, test.y), strict=True)):
                add(ch, log_time=ns, publish_time=ns, sequence=k, data=data)
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    return path


_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary_start, offset_start, crc
_MAGIC_SIZE = 8
_DATA_END = struct.Struct("<BQI")  # opcode 0x0F, record length 4, data_section_crc


def _check_file_crcs(path: Path, data: bytes) -> None:
    """Check the summary CRC (footer) and the data-section CRC (DataEnd) where written.

    The mcap reader checks only chunk CRCs (``validate_crcs=True``): a flipped bit in the
    summary (chunk index, channel table) or in a metadata record would pass. A CRC of 0
    means "not written" (MCAP spec), as in files from before this check: then it is skipped.
    """
    end = len(data) - _MAGIC_SIZE - _FOOTER.size
    if end < _MAGIC_SIZE:
        return  # too short: the mcap reader names the problem
    opcode, length, summary_start, _, summary_crc = _FOOTER.unpack_from(data, end)
    if opcode != 0x02 or length != 20 or summary_start > end:
        return
    if summary_crc and zlib.crc32(data[summary_start or end:end + _FOOTER.size - 4]) \
            != summary_crc:
        raise MCAPFormatError(f"{path}: the MCAP summary fails its CRC; {_CORRUPTED}")
    data_end = (summary_start or end) - _DATA_END.size
    if data_end < _MAGIC_SIZE:
        return
    opcode, length, data_crc = _DATA_END.unpack_from(data, data_end)
    if opcode == 0x0F and length == 4 and data_crc and zlib.crc32(data[:data_end]) != data_crc:
        raise MCAPFormatError(f"{path}: the MCAP data section fails its CRC; {_CORRUPTED}")


def _check_digests(path: Path, metadata: dict[str, dict[str, str]]) -> None:
    """Compare the records with the digests stored in the experiment record (if any)."""
    meta = metadata[EXPERIMENT_RECORD]
    if DIGEST_KEY not in meta:
        return  # written before digests (or by hand): read as before
    if record_digest(meta) != meta[DIGEST_KEY]:
        raise MCAPFormatError(f"{path}: metadata record {EXPERIMENT_RECORD!r} does not match "
                              f"its sha256 digest; {_CORRUPTED}")
    expected = meta.get(TRUTH_DIGEST_KEY)
    truth = metadata.get(TRUTH_RECORD)
    if expected is None and truth is not None:
        raise MCAPFormatError(f"{path}: metadata record {TRUTH_RECORD!r} is not listed by the "
                              f"experiment record's digests; {_CORRUPTED}")
    if expected is not None and (truth is None or record_digest(truth) != expected):
        what = "is missing" if truth is None else "does not match its sha256 digest"
        raise MCAPFormatError(f"{path}: metadata record {TRUTH_RECORD!r} {what}; {_CORRUPTED}")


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
    import io

    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    hint = "; the file is truncated or corrupted: re-export it (a partial file is not used)"
    raw = path.read_bytes()
    _check_file_crcs(path, raw)
    try:
        with io.BytesIO(raw) as f:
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
            _check_digests(path, metadata)
            version = meta.get("format_version")
            if version not in FORMAT_VERSIONS:
                raise MCAPFormatError(
                    f"{path}: unknown format_version {version!r}; this reader understands "
                    f"{' and '.join(map(repr, FORMAT_VERSIONS))} (upgrade modal-harness or "
                    "re-export as v1)")
            encoding = _MESSAGE_ENCODING[version]
            tests_meta = _json_field(meta, "tests", EXPERIMENT_RECORD, list)
            topics = {}
            for k, tm in enumerate(tests_meta):
                if not isinstance(tm, dict) or not {"topic", "input", "excitation"} <= set(tm):
                    raise MCAPFormatError(
                        f"{path}: tests[{k}] must be an object with topic, input, excitation")
                topics[tm["topic"]] = []
            for _, channel, message in reader.iter_messages(topics=list(topics),
                                                            log_time_order=False):
                if channel.message_encoding != encoding:
                    raise MCAPFormatError(
                        f"{path}: channel {channel.topic} has message encoding "
                        f"{channel.message_encoding!r}, need {encoding!r} (format v{version})")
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
    counts = (_json_field(meta, N_SAMPLES_KEY, EXPERIMENT_RECORD, list)
              if N_SAMPLES_KEY in meta else None)
    found = [len(topics[tm["topic"]]) for tm in tests_meta]
    if counts is not None and counts != found:
        raise MCAPFormatError(f"{path}: the tests hold {found} messages, the experiment record "
                              f"says {counts} (a lost chunk or index); {_CORRUPTED}")
    tests = []
    for tm in tests_meta:
        tests.append(_decode_test(path, tm, topics[tm["topic"]], len(inputs), len(outputs),
                                  binary=version == "2"))
    truth = _read_truth(metadata[TRUTH_RECORD]) if TRUTH_RECORD in metadata else None
    try:
        return Experiment(dt=dt, inputs=tuple(inputs), outputs=tuple(outputs),
                          output_quantity=meta["output_quantity"], collocated=collocated,
                          tests=tuple(tests), scene=meta.get("scene"),
                          description=meta.get("description"), truth=truth,
                          input_units=meta.get("input_units"),
                          output_units=meta.get("output_units"))
    except MCAPFormatError:
        raise
    except ExperimentError as exc:
        raise MCAPFormatError(f"{path}: {exc}") from None


def _decode_test(path: Path, tm: dict, messages: list, m: int, p: int, *,
                 binary: bool = False) -> Test:
    topic = tm["topic"]
    if not messages:
        raise MCAPFormatError(f"{path}: test {topic} has no messages (no channel or empty)")
    messages.sort(key=lambda lm: lm[0])
    if binary:
        return _decode_binary_test(path, tm, messages, m, p)
    # one json.loads per sample: parsing the floats is the whole cost (a bulk parse of
    # the same text measured no faster), so the loop stays, naming a bad sample exactly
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
    return _finite_test(path, tm, t, u, y)


def _decode_binary_test(path: Path, tm: dict, messages: list, m: int, p: int) -> Test:
    """A v2 test: the same checks as v1's loop, vectorized over the samples."""
    topic = tm["topic"]
    decoded = _decode_cdr([data for _, data in messages], m, p)
    if isinstance(decoded, str):
        raise MCAPFormatError(f"{path}: {topic} {decoded}")
    t, u, y = decoded
    log_time = np.array([lt for lt, _ in messages], dtype=np.int64)
    with np.errstate(invalid="ignore", over="ignore"):
        wrong = (log_time != np.rint(t * 1e9)) & ~(np.abs(log_time - t * 1e9) <= 1.0)
    if wrong.any():
        k = int(np.argmax(wrong))
        raise MCAPFormatError(
            f"{path}: {topic} sample {k}: log_time {log_time[k]} ns does not match "
            f"t = {float(t[k])!r} s (must be round(t * 1e9))")
    return _finite_test(path, tm, t, u, y)


def _finite_test(path: Path, tm: dict, t: np.ndarray, u: np.ndarray, y: np.ndarray) -> Test:
    """The Test, once no NaN or inf is found (the first bad sample is named)."""
    for label, a in (("t", t), ("u", u), ("y", y)):
        if not np.all(np.isfinite(a)):
            k = int(np.argwhere(~np.isfinite(a))[0][0])
            raise MCAPFormatError(f"{path}: {tm['topic']} sample {k}: {label} contains NaN "
                                  "or inf")
    return Test(input=tm["input"], excitation=tm["excitation"], t=t, u=u, y=y,
                topic=tm["topic"])
