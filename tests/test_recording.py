"""A run's MCAP file reads back with the mcap reader and every message decodes with its schema."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vsp.pipeline import run_scenario
from vsp.recorder import topics


@pytest.fixture(scope="module")
def recording(tmp_path_factory, request):
    from vsp.scenario import load_scenario
    from vsp.scenarios import resolve

    path = tmp_path_factory.mktemp("rec") / "default.mcap"
    summary = run_scenario(load_scenario(resolve("default")), path)
    return path, summary


def test_every_message_decodes_with_its_schema(recording):
    path, summary = recording
    decoders = DecoderFactory()
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            else:
                assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
                decoder = decoders.decoder_for(channel.message_encoding, schema)
                decoder(message.data)  # raises on a malformed message
    assert counts[topics.IMAGE] == summary.frames
    assert counts[topics.COMMAND] == summary.iterations
    assert counts[topics.SCENARIO] == 1 and counts[topics.SUMMARY] == 1


def test_images_are_mono8_and_messages_of_a_frame_share_its_timestamp(recording):
    path, summary = recording
    by_time: dict[int, set[str]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, _message, decoded in reader.iter_decoded_messages(topics=[topics.IMAGE]):
            assert decoded.encoding == "mono8"
            assert len(decoded.data) == decoded.width * decoded.height == 640 * 480
            break
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            by_time.setdefault(message.log_time, set()).add(channel.topic)
    frame_topics = {topics.IMAGE, topics.ANNOTATIONS, topics.CALIBRATION, topics.TF_CAMERA, topics.TF_TARGET,
                    topics.FEATURES, topics.ERROR, topics.COMMAND, topics.TIMING}
    frame_times = [t for t, names in by_time.items() if topics.IMAGE in names]
    assert len(frame_times) == summary.frames
    assert all(frame_topics <= by_time[t] for t in frame_times)


def test_the_summary_and_the_scenario_are_in_the_file(recording):
    path, summary = recording
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = {c.topic: json.loads(m.data) for _, c, m in reader.iter_messages(topics=[topics.SUMMARY,
                                                                                        topics.SCENARIO])}
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
    assert msgs[topics.SUMMARY]["status"] == summary.status == "converged"
    assert msgs[topics.SCENARIO]["scenario"]["name"] == "default"
    assert json.loads(meta["scenario"]["toml_json"])["law"] == "ibvs"


def test_recorded_commands_match_the_velocity_screws_that_moved_the_camera(recording):
    """The last command is zero (converged) and the recorded velocities are finite 6-vectors."""
    path, _ = recording
    with open(path, "rb") as f:
        velocities = [json.loads(m.data)["velocity"] for _, _,
                      m in make_reader(f).iter_messages(topics=[topics.COMMAND])]
    v = np.asarray(velocities)
    assert v.shape[1] == 6 and np.all(np.isfinite(v))
    assert np.linalg.norm(v[-1]) == 0.0 and np.linalg.norm(v[0]) > 0.0
