"""MCAP format v1: bit-exact round trip, files written by hand per docs/mcap-format.md, and
clear errors for every way a file can be wrong."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import harness
import scenes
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
    meta = {"format_version": "2", "dt": "0.01"}
    with pytest.raises(MCAPFormatError, match="unknown format_version '2'"):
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
