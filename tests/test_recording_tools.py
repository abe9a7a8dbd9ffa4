"""``vsp info`` and ``vsp check`` on good, truncated and corrupted recordings, and the shipped Foxglove layout."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vsp.cli import main
from vsp.pipeline import run_scenario
from vsp.recorder import Recorder, topics

LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A finished recording of 20 frames of the default servo."""
    from vsp.scenario import load_scenario
    from vsp.scenarios import resolve

    path = tmp_path_factory.mktemp("tools") / "good.mcap"
    summary = run_scenario(load_scenario(resolve("default")).replace(max_iterations=20), path)
    assert summary.frames == 20
    return path


def _copy(src: Path, dst: Path, edit=None) -> Path:
    data = bytearray(src.read_bytes())
    if edit is not None:
        data = edit(data)
    dst.write_bytes(bytes(data))
    return dst


def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


def test_check_passes_a_finished_recording_and_exits_0(good, capsys):
    assert main(["check", str(good)]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"{good}: OK:") and "verified" in out


def test_info_lists_every_channel_with_its_count_rate_duration_and_the_scenario(good, capsys):
    assert main(["info", str(good)]) == 0
    out = capsys.readouterr().out
    assert "'default'" in out and "law ibvs" in out and "finished" in out
    for topic in (topics.IMAGE, topics.COMMAND, topics.TF_TARGET, topics.TIMING):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(topic + " "))
        assert " 20 " in line and "30.00" in line  # 20 frames at 30 Hz of simulated time
    assert "duration 0.633 s" in out  # frames 0..19 at 1/30 s
    assert main(["info", str(good), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["scenario"]["name"] == "default" and info["summary"]["frames"] == 20
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert counts[topics.IMAGE] == counts[topics.FEATURES] == 20 and counts[topics.SCENARIO] == 1


def test_a_truncated_recording_fails_the_check_and_info_describes_what_is_readable(good, tmp_path, capsys):
    cut = _copy(good, tmp_path / "cut.mcap", lambda d: d[: len(d) * 6 // 10])
    assert main(["check", str(cut)]) == 1
    out = capsys.readouterr().out
    assert "TRUNCATED" in out and "truncated:" in out and "no /vsp/summary" in out
    assert main(["info", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "TRUNCATED" in out and "summary     none" in out
    images = int(next(ln for ln in out.splitlines() if ln.strip().startswith(topics.IMAGE + " ")).split()[-2])
    assert 0 < images < 20


def test_a_recording_cut_between_records_is_reported_unfinished(good, tmp_path, capsys):
    start, length = _chunk_offsets(good)[2]
    cut = _copy(good, tmp_path / "cut2.mcap", lambda d: d[: start + length])
    assert main(["check", str(cut)]) == 1
    assert "no footer: the recording was not finished" in capsys.readouterr().out


def test_a_flipped_byte_in_a_chunk_is_found_and_located(good, tmp_path, capsys):
    start, length = _chunk_offsets(good)[3]

    def flip(d: bytearray) -> bytearray:
        d[start + length // 2] ^= 0xFF
        return d

    bad = _copy(good, tmp_path / "flipped.mcap", flip)
    assert main(["check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "CORRUPTED" in out and f"byte {start}" in out
    assert "data section CRC mismatch" in out


def test_a_message_that_breaks_its_schema_or_goes_back_in_time_fails_the_check(tmp_path, capsys):
    path = tmp_path / "bad.mcap"
    with Recorder(path) as rec:
        rec.write_json(topics.COMMAND, 1_000, {"frame": 0, "t": 0.0, "velocity": [0.0] * 6, "status": "ok"})
        rec.write_json(topics.COMMAND, 2_000, {"frame": 1, "t": 0.1, "velocity": [0.0] * 5, "status": "ok"})
        rec.write_json(topics.COMMAND, 1_500, {"frame": 2, "t": 0.2, "velocity": [0.0] * 6, "status": "ok"})
    assert main(["check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "/vsp/command message #1" in out and "does not decode with schema vsp.Command" in out
    assert "/vsp/command message #2: log time 1500 ns is before the previous one (2000 ns)" in out
    assert "no /vsp/summary" in out


def test_a_missing_frame_message_breaks_the_per_frame_counts(good, tmp_path, capsys):
    """Re-write the good file without its fifth image: CRCs are fine, the counts are not."""
    path = tmp_path / "missing.mcap"
    with open(good, "rb") as f, Recorder(path) as rec:
        reader = make_reader(f)
        images = 0
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == topics.IMAGE:
                images += 1
                if images == 5:
                    continue
            rec._write(channel.topic, message.log_time, message.data)  # noqa: SLF001 (a test forging a file)
    assert main(["check", str(path)]) == 1
    assert "/camera/image: 19 messages for 20 processed frames" in capsys.readouterr().out


def test_check_rejects_a_file_that_is_not_mcap_and_errors_on_a_missing_one(tmp_path, capsys):
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    assert main(["check", str(text)]) == 1
    assert "NOT MCAP" in capsys.readouterr().out
    assert main(["check", str(tmp_path / "none.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err


def _layout_references(layout: dict) -> tuple[set[str], set[str], list[str]]:
    """(topics, frames, plot message paths) the layout names."""
    names: set[str] = set()
    frames: set[str] = set()
    paths: list[str] = []
    for _panel_id, config in layout["configById"].items():
        mode = config.get("imageMode", {})
        names.update(t for t in (mode.get("imageTopic"), mode.get("calibrationTopic")) if t)
        names.update(mode.get("annotations", {}))
        names.update(config.get("topics", {}))
        frames.update(k.removeprefix("frame:") for k in config.get("transforms", {}))
        if config.get("followTf"):
            frames.add(config["followTf"])
        for p in config.get("paths", []):
            paths.append(p["value"])
            names.add(p["value"].split(".")[0])
    text = json.dumps(layout)
    assert set(re.findall(r'"(/[A-Za-z0-9_/]+)', text)) <= names | {p.split(".")[0] for p in paths}
    return names, frames, paths


def test_the_shipped_layout_names_only_topics_frames_and_fields_a_recording_has(good):
    layout = json.loads(LAYOUT.read_text())
    names, frames, paths = _layout_references(layout)
    with open(good, "rb") as f:
        reader = make_reader(f)
        recorded = {c.topic for c in reader.get_summary().channels.values()}
        last: dict[str, object] = {}
        tf_frames: set[str] = set()
        protobuf = DecoderFactory()
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoded = protobuf.decoder_for("protobuf", schema)(message.data)
            last[channel.topic] = decoded
            if schema.name == "foxglove.FrameTransform":
                tf_frames.update({decoded.parent_frame_id, decoded.child_frame_id})
    assert names <= recorded, f"layout topics not in the recording: {names - recorded}"
    assert frames <= tf_frames, f"layout frames no transform defines: {frames - tf_frames}"
    # The panels the issue asks for.
    panel_types = {k.split("!")[0] for k in layout["configById"]}
    assert {"Image", "3D", "Plot"} <= panel_types
    assert {f"/vsp/command.velocity[{i}]" for i in range(6)} <= set(paths)
    assert any(p.startswith("/vsp/error.") for p in paths)
    # Every plotted field is a number in the recorded JSON.
    for p in paths:
        topic, _, field = p.partition(".")
        value = last[topic]
        for part in re.findall(r"[A-Za-z_]+|\[\d+\]", field):
            value = value[int(part[1:-1])] if part.startswith("[") else value[part]  # type: ignore[index]
        assert isinstance(value, (int, float)), p
