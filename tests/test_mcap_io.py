"""MCAP format v1: bit-exact round trip, files written by hand per docs/mcap-format.md, and
clear errors for every way a file can be wrong."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import harness
import scenes
from harness.data import mcap_io
from harness.data.mcap_io import SAMPLE_SCHEMA, MCAPFormatError
from harness.simulation.mujoco_tests import simulate_experiment


@pytest.fixture(scope="module")
def truss_exp():
    s = scenes.load("planar_truss_36dof")
    return simulate_experiment(s, noise=0.02, seed=0, n_samples=300, method="exact")


def assert_same(a: harness.Experiment, b: harness.Experiment) -> None:
    assert (a.dt, a.inputs, a.outputs, a.output_quantity, a.collocated, a.scene,
            a.description) == (b.dt, b.inputs, b.outputs, b.output_quantity, b.collocated,
                               b.scene, b.description)
    assert len(a.tests) == len(b.tests)
    for x, y in zip(a.tests, b.tests, strict=True):
        assert (x.input, x.excitation, x.topic) == (y.input, y.excitation, y.topic)
        for f in ("t", "u", "y"):
            # bit-exact: same bytes, not just close
            assert getattr(x, f).tobytes() == getattr(y, f).tobytes()
    if a.truth is None:
        assert b.truth is None
        return
    for f in ("M", "D", "K", "B", "H"):
        assert getattr(a.truth, f).tobytes() == getattr(b.truth, f).tobytes()
    assert a.truth.noise == b.truth.noise and a.truth.effects == b.truth.effects


def test_round_trip_is_bit_exact(tmp_path, truss_exp):
    path = tmp_path / "run.mcap"
    harness.write_experiment(path, truss_exp)
    back = harness.read_experiment(path)
    assert_same(truss_exp, back)
    # rewriting what was read gives the same experiment again
    harness.write_experiment(tmp_path / "again.mcap", back)
    assert_same(back, harness.read_experiment(tmp_path / "again.mcap"))


def test_file_layout_follows_the_doc(tmp_path, truss_exp):
    path = harness.write_experiment(tmp_path / "run.mcap", truss_exp)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        (schema,) = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("modal_harness.Sample", "jsonschema")
        assert json.loads(schema.data) == SAMPLE_SCHEMA
        topics = sorted(ch.topic for ch in summary.channels.values())
        assert topics == ["/test/0", "/test/1"]
        assert all(ch.message_encoding == "json" for ch in summary.channels.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["modal_harness/experiment"]["format_version"] == "1"
        assert set(meta["modal_harness/truth"]) == {"M", "D", "K", "B", "H", "noise", "effects"}
        for _, _, msg in reader.iter_messages(topics=["/test/1"]):
            body = json.loads(msg.data)
            assert isinstance(msg.log_time, int)
            assert msg.log_time == msg.publish_time == round(body["t"] * 1e9)
            assert len(body["u"]) == 2 and len(body["y"]) == 18


def write_by_hand(path, *, meta=None, truth=None, samples=None, topic="/test/0",
                  encoding="json", schema_encoding="jsonschema"):
    """A file written with the plain mcap writer, following docs/mcap-format.md only."""
    dt = 0.01
    if meta is None:
        meta = {
            "format_version": "1", "dt": "0.01", "inputs": '["f1"]',
            "outputs": '["q1", "q2"]', "output_quantity": "displacement",
            "collocated": '{"f1": "q1"}',
            "tests": json.dumps([{"topic": topic, "input": "f1", "excitation": "pulse"}]),
            "scene": "handmade",
        }
    if samples is None:
        samples = [{"t": k * dt, "u": [1.0 if k == 0 else 0.0],
                    "y": [0.5 * np.exp(-k * dt) * np.sin(k), 0.25 * k]} for k in range(50)]
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("modal_harness.Sample", schema_encoding,
                                json.dumps({"type": "object"}).encode())
        ch = w.register_channel(topic, encoding, sid)
        if meta is not False:
            w.add_metadata("modal_harness/experiment", meta)
        if truth is not None:
            w.add_metadata("modal_harness/truth", truth)
        for k, s in enumerate(samples):
            ns = round(s["t"] * 1e9) if isinstance(s.get("t"), float | int) else k
            w.add_message(ch, log_time=ns, publish_time=ns, sequence=k,
                          data=json.dumps(s).encode())
        w.finish()
    return path


def test_hand_written_file_reads_back(tmp_path):
    truth = {"M": "[[1.0, 0.0], [0.0, 2.0]]", "D": "[[0.1, 0.0], [0.0, 0.2]]",
             "K": "[[3.0, -1.0], [-1.0, 2.0]]", "B": "[[1.0], [0.0]]",
             "H": "[[1.0, 0.0], [0.0, 1.0]]", "noise": "{}", "effects": "[]"}
    exp = harness.read_experiment(write_by_hand(tmp_path / "hand.mcap", truth=truth))
    assert exp.dt == 0.01 and exp.inputs == ("f1",) and exp.outputs == ("q1", "q2")
    assert exp.collocated == {"f1": "q1"} and exp.scene == "handmade"
    (test,) = exp.tests
    assert test.u.shape == (50, 1) and test.y.shape == (50, 2)
    assert test.y[7, 1] == 0.25 * 7 and test.u[0, 0] == 1.0
    np.testing.assert_array_equal(exp.truth.K, [[3.0, -1.0], [-1.0, 2.0]])


def test_truncated_file_is_reported(tmp_path, truss_exp):
    path = harness.write_experiment(tmp_path / "run.mcap", truss_exp)
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 20, 40):
        bad = tmp_path / f"cut{cut}.mcap"
        bad.write_bytes(data[:cut])
        with pytest.raises(MCAPFormatError, match="truncated or corrupted"):
            harness.read_experiment(bad)


def test_corrupted_chunk_is_reported(tmp_path, truss_exp):
    path = harness.write_experiment(tmp_path / "run.mcap", truss_exp)
    data = bytearray(path.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(MCAPFormatError, match="truncated or corrupted"):
        harness.read_experiment(bad)


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "notes.mcap"
    p.write_text("hello")
    with pytest.raises(MCAPFormatError, match="cannot read MCAP"):
        harness.read_experiment(p)
    with pytest.raises(FileNotFoundError, match="no such file"):
        harness.read_experiment(tmp_path / "missing.mcap")


def test_missing_record(tmp_path):
    with pytest.raises(MCAPFormatError, match="missing metadata record 'modal_harness/experiment'"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", meta=False))


def test_missing_key(tmp_path):
    meta = {"format_version": "1", "dt": "0.01", "inputs": '["f1"]', "outputs": '["q1", "q2"]',
            "output_quantity": "displacement",
            "tests": '[{"topic": "/test/0", "input": "f1", "excitation": "pulse"}]'}
    with pytest.raises(MCAPFormatError, match="lacks the key 'collocated'"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", meta=meta))


def test_unknown_format_version(tmp_path):
    # "2" is known since the CDR variant; the first unknown version is now "3"
    meta = {"format_version": "3", "dt": "0.01"}
    with pytest.raises(MCAPFormatError, match="unknown format_version '3'"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", meta=meta))


def test_mismatched_lengths(tmp_path):
    samples = [{"t": k * 0.01, "u": [0.0], "y": [0.0, 1.0]} for k in range(10)]
    samples[4]["y"] = [0.0]
    with pytest.raises(MCAPFormatError, match="sample 4 has 1 inputs and 1 outputs.*mismatched"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", samples=samples))


def test_nan_is_reported(tmp_path):
    samples = [{"t": k * 0.01, "u": [0.0], "y": [0.0, 1.0]} for k in range(10)]
    samples[6]["y"] = [float("nan"), 1.0]
    with pytest.raises(MCAPFormatError, match="sample 6: y contains NaN"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", samples=samples))


def test_non_uniform_time_stamps(tmp_path):
    samples = [{"t": k * 0.01, "u": [0.0], "y": [0.0, 1.0]} for k in range(10)]
    samples[5]["t"] = 0.0512
    with pytest.raises(MCAPFormatError, match="not uniform with dt = 0.01 s"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", samples=samples))


def test_log_time_must_match_t(tmp_path):
    path = tmp_path / "x.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("modal_harness.Sample", "jsonschema", b"{}")
        ch = w.register_channel("/test/0", "json", sid)
        w.add_metadata("modal_harness/experiment", {
            "format_version": "1", "dt": "0.01", "inputs": '["f1"]', "outputs": '["q1"]',
            "output_quantity": "displacement", "collocated": "{}",
            "tests": '[{"topic": "/test/0", "input": "f1", "excitation": "pulse"}]'})
        for k in range(5):
            w.add_message(ch, log_time=k * 1000, publish_time=k * 1000,
                          data=json.dumps({"t": k * 0.01, "u": [0.0], "y": [0.0]}).encode())
        w.finish()
    with pytest.raises(MCAPFormatError, match="log_time .* does not match"):
        harness.read_experiment(path)


def test_test_without_messages(tmp_path):
    with pytest.raises(MCAPFormatError, match="test /test/0 has no messages"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", samples=[]))


def test_wrong_message_encoding(tmp_path):
    with pytest.raises(MCAPFormatError, match="need 'json'"):
        harness.read_experiment(write_by_hand(tmp_path / "x.mcap", encoding="protobuf"))


def test_write_is_atomic(tmp_path, truss_exp, monkeypatch):
    path = harness.write_experiment(tmp_path / "run.mcap", truss_exp)
    before = path.read_bytes()

    def boom(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Writer, "finish", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        harness.write_experiment(path, truss_exp)
    assert path.read_bytes() == before  # the old file is untouched
    assert os.listdir(tmp_path) == ["run.mcap"]  # no temp file left behind


def test_write_refuses_a_missing_directory(tmp_path, truss_exp):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        harness.write_experiment(tmp_path / "nope" / "x.mcap", truss_exp)


# --- fast v1 encoder: the same bytes as json.dumps per sample ---------------------------

_SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 2.225073858507201e-308,
            1.7976931348623157e308, -1.7976931348623157e308, 1e16, 9999999999999998.0,
            1e-4, 9.999999999999999e-5, 1e-5, 0.1, 1 / 3, 2.0**-1074, 2.0**52, 2.0**53 + 2,
            123456789012345678.0, 1e22, 1e23, -1e-300, 0.30000000000000004]


def _random_doubles(rng: np.random.Generator, shape) -> np.ndarray:
    """Doubles from random bit patterns (every exponent, subnormals, both zeros), finite."""
    bits = rng.integers(0, 2**64, size=shape, dtype=np.uint64, endpoint=False)
    x = bits.view(np.float64)
    return np.where(np.isfinite(x), x, -0.0)


def test_fast_encoder_gives_the_bytes_of_json_dumps():
    rng = np.random.default_rng(12)
    for n, m, p in ((1, 1, 1), (7, 2, 3), (500, 1, 36)):
        t = np.arange(n) * 1e-3
        u = _random_doubles(rng, (n, m))
        y = _random_doubles(rng, (n, p))
        y.flat[: len(_SPECIAL)] = _SPECIAL[: y.size]
        fast = mcap_io.encode_json_samples(t, u, y)
        assert fast == mcap_io._encode_json_reference(t, u, y)
        # and a normal scale: noisy responses around 1e-6 .. 1e3
        y = rng.standard_normal((n, p)) * 10.0 ** rng.integers(-9, 4, (n, p))
        assert mcap_io.encode_json_samples(t, u, y) == mcap_io._encode_json_reference(t, u, y)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=30))
def test_fast_encoder_matches_json_dumps_on_any_float(values):
    """Any float, NaN and infinity included (they keep json.dumps' NaN/Infinity spelling)."""
    a = np.array(values[: len(values) // 3 * 3]).reshape(-1, 3)
    t, u, y = a[:, 0], a[:, 1:2], a[:, 2:]
    assert mcap_io.encode_json_samples(t, u, y) == mcap_io._encode_json_reference(t, u, y)


def test_log_times_are_round_t_times_1e9(tmp_path, truss_exp):
    path = harness.write_experiment(tmp_path / "run.mcap", truss_exp)
    with open(path, "rb") as f:
        for _, _, msg in make_reader(f).iter_messages():
            t = json.loads(msg.data)["t"]
            assert msg.log_time == int(round(t * 1e9))


def test_writing_is_deterministic(tmp_path, truss_exp):
    a = harness.write_experiment(tmp_path / "a.mcap", truss_exp).read_bytes()
    assert harness.write_experiment(tmp_path / "b.mcap", truss_exp).read_bytes() == a


# --- integrity: digests of the metadata records, file CRCs ------------------------------

@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    exp = simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01, seed=0,
                              n_samples=200, method="exact")
    path = harness.write_experiment(tmp_path_factory.mktemp("flip") / "a.mcap", exp)
    return path, exp


def _zero_file_crcs(raw: bytes) -> bytes:
    """The same file with the summary and data-section CRCs set to 0 ("not written")."""
    b = bytearray(raw)
    footer = len(b) - 8 - 29
    summary_start = int.from_bytes(b[footer + 9: footer + 17], "little")
    b[footer + 25: footer + 29] = bytes(4)
    assert b[summary_start - 13] == 0x0F  # the DataEnd record
    b[summary_start - 4: summary_start] = bytes(4)
    return bytes(b)


@pytest.mark.parametrize("crcs", ["with file CRCs", "digests only"])
def test_bit_flips_never_give_a_silently_different_experiment(tmp_path, small_file, crcs):
    """300 random single-bit flips: each reads the identical experiment or raises an
    MCAPFormatError (2 of 300 used to change the truth). With the file CRCs the error says
    the file is corrupted; with digests only, another check may name the damage first."""
    path, exp = small_file
    raw = path.read_bytes()
    if crcs == "digests only":
        raw = _zero_file_crcs(raw)
    identical, refused = _flip_300(tmp_path, raw, exp, seed=7,
                                   need_corrupted=crcs == "with file CRCs")
    assert refused > 150 and identical + refused == 300


def _flip_300(tmp_path, raw: bytes, exp, *, seed: int, need_corrupted: bool):
    """Read 300 copies of ``raw`` with one random bit flipped each; (identical, refused)."""
    rng = np.random.default_rng(seed)
    bad = tmp_path / "flipped.mcap"
    identical = refused = 0
    for _ in range(300):
        data = bytearray(raw)
        data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
        bad.write_bytes(bytes(data))
        try:
            back = harness.read_experiment(bad)
        except MCAPFormatError as exc:
            assert not need_corrupted or "corrupted" in str(exc)
            refused += 1
            continue
        assert_same(exp, back)
        identical += 1
    return identical, refused


def _rewrite(src, dst, edit):
    """Copy an MCAP file record by record, passing each metadata dict through ``edit``."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = [(m.name, edit(m.name, dict(m.metadata))) for m in reader.iter_metadata()]
        messages = list(reader.iter_messages(log_time_order=False))
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ids = {}
        for sid, s in summary.schemas.items():
            ids[sid] = w.register_schema(s.name, s.encoding, s.data)
        chans = {cid: w.register_channel(c.topic, c.message_encoding, ids[c.schema_id])
                 for cid, c in summary.channels.items()}
        for name, meta in metadata:
            w.add_metadata(name, meta)
        for _, ch, msg in messages:
            w.add_message(chans[ch.id], log_time=msg.log_time, publish_time=msg.publish_time,
                          sequence=msg.sequence, data=msg.data)
        w.finish()
    return dst


def test_changed_truth_record_is_refused(tmp_path, small_file):
    path, _ = small_file

    def six(name, meta):  # the corruption seen before digests: D[0,0] 2.0 -> 6.0
        if name == "modal_harness/truth":
            D = json.loads(meta["D"])
            D[0][0] = 6.0
            meta["D"] = json.dumps(D)
        return meta

    bad = _rewrite(path, tmp_path / "six.mcap", six)
    with pytest.raises(MCAPFormatError, match=r"'modal_harness/truth' does not match its "
                                              r"sha256 digest.*corrupted"):
        harness.read_experiment(bad)


def test_changed_or_missing_records_are_refused(tmp_path, small_file):
    path, _ = small_file

    def dt(name, meta):
        if name == "modal_harness/experiment":
            meta["dt"] = "0.02"
        return meta

    with pytest.raises(MCAPFormatError, match=r"'modal_harness/experiment' does not match"):
        harness.read_experiment(_rewrite(path, tmp_path / "dt.mcap", dt))
    renamed = path.read_bytes().replace(b"modal_harness/truth", b"modal_harness/truti")
    (tmp_path / "renamed.mcap").write_bytes(_zero_file_crcs(renamed))
    with pytest.raises(MCAPFormatError, match=r"'modal_harness/truth' is missing.*corrupted"):
        harness.read_experiment(tmp_path / "renamed.mcap")


def test_files_without_digests_still_read(tmp_path, small_file):
    """v1 files from before the digest keys (and hand-written ones) read as before."""
    path, exp = small_file
    keys = (mcap_io.DIGEST_KEY, mcap_io.TRUTH_DIGEST_KEY, mcap_io.N_SAMPLES_KEY)

    def strip(name, meta):
        return {k: v for k, v in meta.items() if k not in keys}

    assert_same(exp, harness.read_experiment(_rewrite(path, tmp_path / "old.mcap", strip)))


def test_digest_covers_every_key_but_itself():
    meta = {"a": "1", "b": "[2]"}
    d = mcap_io.record_digest(meta)
    assert mcap_io.record_digest({**meta, "sha256": "whatever"}) == d
    assert mcap_io.record_digest({"a": "1", "b": "[3]"}) != d
    assert mcap_io.record_digest({"a": "1", "c": "[2]"}) != d


# --- format v2: the same experiment with CDR messages -----------------------------------

def test_v2_round_trip_is_bit_exact_and_v1_stays_the_default(tmp_path, truss_exp):
    v2 = harness.write_experiment(tmp_path / "v2.mcap", truss_exp, format_version="2")
    assert_same(truss_exp, harness.read_experiment(v2))
    with open(v2, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        (schema,) = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("modal_harness/msg/Sample", "ros2msg")
        assert schema.data.decode() == "float64 t\nfloat64[] u\nfloat64[] y\n"
        assert {ch.message_encoding for ch in summary.channels.values()} == {"cdr"}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["modal_harness/experiment"]["format_version"] == "2"
    v1 = harness.write_experiment(tmp_path / "v1.mcap", truss_exp)
    with open(v1, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        assert meta["modal_harness/experiment"]["format_version"] == "1"


def test_v2_message_layout_is_ros2_cdr():
    """XCDR1 little endian: header, t, len(u), pad to 8, u, len(y), pad to 8, y."""
    import struct

    (msg,) = mcap_io.encode_cdr_samples(np.array([0.25]), np.array([[1.5]]),
                                        np.array([[-2.0, 3e-300]]))
    expected = (b"\x00\x01\x00\x00" + struct.pack("<d", 0.25) + struct.pack("<I", 1)
                + bytes(4) + struct.pack("<d", 1.5) + struct.pack("<I", 2) + bytes(4)
                + struct.pack("<2d", -2.0, 3e-300))
    assert msg == expected


def _write_v2_by_hand(path, payloads, m=1, p=2):
    meta = {"format_version": "2", "dt": "0.01", "inputs": json.dumps(["f1"][:m]),
            "outputs": json.dumps(["q1", "q2"][:p]), "output_quantity": "displacement",
            "collocated": "{}",
            "tests": json.dumps([{"topic": "/test/0", "input": "f1", "excitation": "pulse"}])}
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema(mcap_io.ROS2MSG_NAME, "ros2msg", mcap_io.ROS2MSG_SCHEMA.encode())
        ch = w.register_channel("/test/0", "cdr", sid)
        w.add_metadata("modal_harness/experiment", meta)
        for k, data in enumerate(payloads):
            ns = round(k * 0.01 * 1e9)
            w.add_message(ch, log_time=ns, publish_time=ns, sequence=k, data=data)
        w.finish()
    return path


def test_v2_bad_messages_are_reported(tmp_path):
    t = np.arange(20) * 0.01
    u = np.zeros((20, 1))
    y = np.ones((20, 2))
    ok = mcap_io.encode_cdr_samples(t, u, y)
    back = harness.read_experiment(_write_v2_by_hand(tmp_path / "ok.mcap", ok))
    assert back.tests[0].y[3, 1] == 1
    short = mcap_io.encode_cdr_samples(t, u, y[:, :1])
    with pytest.raises(MCAPFormatError, match="sample 5 has 44 bytes; 1 inputs and 2 "
                                              "outputs make 52"):
        harness.read_experiment(_write_v2_by_hand(tmp_path / "short.mcap", ok[:5] + short[5:]))
    y_nan = y.copy()
    y_nan[7, 0] = np.nan
    with pytest.raises(MCAPFormatError, match="sample 7: y contains NaN"):
        harness.read_experiment(_write_v2_by_hand(tmp_path / "nan.mcap",
                                                  mcap_io.encode_cdr_samples(t, u, y_nan)))
    big_endian = [b"\x00\x00" + d[2:] for d in ok]
    with pytest.raises(MCAPFormatError, match="sample 0 is not a little-endian CDR"):
        harness.read_experiment(_write_v2_by_hand(tmp_path / "be.mcap", big_endian))
    with pytest.raises(ValueError, match="format_version must be one of"):
        harness.write_experiment(tmp_path / "x.mcap", harness.read_experiment(
            tmp_path / "ok.mcap"), format_version="3")


def test_v2_bit_flips_never_give_a_silently_different_experiment(tmp_path, small_file):
    _, exp = small_file
    raw = harness.write_experiment(tmp_path / "v2.mcap", exp, format_version="2").read_bytes()
    identical, refused = _flip_300(tmp_path, raw, exp, seed=8, need_corrupted=True)
    assert refused > 150
