"""MCAP recordings: what is written (channels, schemas, times, sequences, metadata), the JSON export that
Foxglove opens (every message valid against its channel's JSON Schema), files cut short, recovery."""

from __future__ import annotations

import json
import time

import jsonschema
import msgpack
import pytest
from mcap.reader import make_reader

from shared.bus import messages as M
from shared.bus.catalog import json_schema, model_for_key, topic_models
from shared.bus.fuzzing import example
from shared.bus.keys import Keys
from shared.bus.mcap_io import (
    JSON,
    JSONSCHEMA,
    MSGPACK,
    RecordingError,
    RecordingWriter,
    export_json,
    is_complete,
    load_recording,
    recover,
    redact,
    summarise,
)

K = Keys("walker1")
TOPIC_KEYS = {M.Odometry: K.odometry, M.WheelState: K.wheels, M.MotorState: K.motor_state, M.Pose: K.pose,
              M.InitialPose: K.initial_pose, M.Confidence: K.confidence, M.SteeringCommand: K.steering,
              M.ControllerDiagnostics: K.controller_diag, M.Mission: K.mission, M.PathWindow: K.window,
              M.Heartbeat: K.heartbeat("controller"), M.ServiceStatus: K.status("controller"), M.SimEvent: K.sim_event}


PAYLOADS = {model: M.encode(example(model)) for model in TOPIC_KEYS}


def write_sample(path, n=50, chunk_bytes=1_000_000):
    t0 = time.time_ns()
    w = RecordingWriter(path, chunk_bytes=chunk_bytes, metadata={"humanav": {"robot_id": "walker1", "git_revision": "abc"}})
    for i in range(n):
        for j, (model, key) in enumerate(TOPIC_KEYS.items()):
            w.write(key, PAYLOADS[model], t0 + (i * len(TOPIC_KEYS) + j) * 1000, t0 - 5, i + 1)
    w.write("humanav/walker1/somebody/else", msgpack.packb({"free": [1, 2]}), t0 + 10**9, t0, 1)
    w.close()
    return t0


def test_catalog_knows_every_published_topic():
    assert model_for_key(K.motor_state) is M.MotorState and model_for_key(K.heartbeat("x")) is M.Heartbeat
    assert model_for_key(K.initial_pose) is M.InitialPose and model_for_key("humanav/walker1/nothing") is None
    assert model_for_key("other/walker1/pose") is None and model_for_key(K.heartbeat("x") + "/y") is None
    assert set(topic_models().values()) | {M.Heartbeat, M.ServiceStatus} >= set(TOPIC_KEYS)
    for model in M.ALL_MESSAGES:  # every example validates against its model's JSON Schema, which has no $ref
        jsonschema.Draft202012Validator(json_schema(model)).validate(M.to_dict(example(model)))
        assert "$ref" not in json.dumps(json_schema(model))


def test_recording_has_channels_schemas_times_sequences_and_metadata(tmp_path):
    path = tmp_path / "r.mcap"
    t0 = write_sample(path)
    assert is_complete(path)
    with open(path, "rb") as f:  # any MCAP reader: the indexed summary of the official library
        r = make_reader(f)
        summary = r.get_summary()
        assert summary.statistics.message_count == 50 * len(TOPIC_KEYS) + 1
        chans = {c.topic: c for c in summary.channels.values()}
        assert chans[K.odometry].message_encoding == MSGPACK
        schema = summary.schemas[chans[K.odometry].schema_id]
        assert schema.encoding == JSONSCHEMA and schema.name == "humanav.Odometry"
        assert json.loads(schema.data)["properties"]["ticks_left"]["type"] == "integer"
        assert chans[K.odometry].metadata["model"] == "Odometry"
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta["humanav"]["git_revision"] == "abc"
    info, msgs = load_recording(path)
    assert info.complete and info.error is None
    odo = [m for m in msgs if m.key == K.odometry]
    assert [m.sequence for m in odo] == list(range(1, 51))
    assert odo[0].data == PAYLOADS[M.Odometry]  # the payload bytes unchanged
    assert odo[0].log_ns >= t0 and odo[0].publish_ns == t0 - 5


def test_json_export_validates_against_its_schemas(tmp_path):
    """What Foxglove needs: message encoding json, schema encoding jsonschema, every field decodable."""
    src, out = tmp_path / "r.mcap", tmp_path / "r.json.mcap"
    write_sample(src)
    res = export_json(src, out)
    assert res["messages"] == 50 * len(TOPIC_KEYS) + 1
    n = 0
    with open(out, "rb") as f:
        r = make_reader(f)
        for schema, channel, message in r.iter_messages():
            assert channel.message_encoding == JSON and schema.encoding == JSONSCHEMA
            doc = json.loads(message.data)
            jsonschema.Draft202012Validator(json.loads(schema.data)).validate(doc)
            if channel.topic == K.pose:
                assert doc["x_m"] == example(M.Pose).x_m and doc["schema"] == 1
            n += 1
        assert {m.name for m in r.iter_metadata()} >= {"humanav", "export"}
    assert n == res["messages"]


def test_a_file_cut_short_reads_up_to_its_last_whole_chunk_and_recovers(tmp_path):
    path = tmp_path / "r.mcap"
    write_sample(path, n=400, chunk_bytes=20_000)  # many chunks
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # in the middle of the data, no summary, no footer
    assert not is_complete(cut)
    info, msgs = load_recording(cut)
    assert not info.complete and info.error and 0 < len(msgs) < 400 * len(TOPIC_KEYS)
    full = load_recording(path)[1]
    assert [m.data for m in msgs] == [m.data for m in full[: len(msgs)]]  # a prefix, nothing garbled
    res = recover(cut)
    assert res["messages"] == len(msgs) and not res["was_complete"] and is_complete(cut)
    info2, msgs2 = load_recording(cut)
    assert info2.complete and len(msgs2) == len(msgs) and "recovered" in info2.metadata
    assert summarise(cut)["channels"][K.odometry]["messages"] == sum(1 for m in msgs if m.key == K.odometry)


def test_not_an_mcap_file_is_a_clear_error(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        load_recording(p)
    p.write_bytes(b"")  # a file the recorder has just opened
    info, msgs = load_recording(p)
    assert msgs == [] and not info.complete and info.error == "no data yet"


def test_settings_metadata_hides_secrets():
    d = redact({"bus": {"password": "pw", "user": "u"}, "api": {"token": "t", "port": 1}, "x": [{"token": ""}]})
    assert d == {"bus": {"password": "***", "user": "u"}, "api": {"token": "***", "port": 1}, "x": [{"token": ""}]}


def test_the_batch_path_writes_the_same_bytes_as_the_library(tmp_path):
    rows = [(key, PAYLOADS[model], 10**18 + i * 997, 10**18 - i, i + 1)
            for i in range(3000) for model, key in list(TOPIC_KEYS.items())[i % 3: i % 3 + 2]]  # fmt: skip
    one, batch = tmp_path / "one.mcap", tmp_path / "batch.mcap"
    w = RecordingWriter(one, chunk_bytes=30_000)
    for r in rows:
        w.write(*r)  # mcap's own Writer.add_message, message by message
    w.close()
    w = RecordingWriter(batch, chunk_bytes=30_000)
    for i in range(0, len(rows), 77):
        w.write_batch(rows[i:i + 77])
    w.close()
    assert one.read_bytes() == batch.read_bytes()
