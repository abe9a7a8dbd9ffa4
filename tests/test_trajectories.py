"""Trajectory extraction (`vsp trajectories`, vsp.analysis): the CSV agrees with the recorded detections, the poses
with the recorded ground truth and commands, the figure is a PNG of the documented size, the shipped recordings
give their reference values, and damaged recordings say what they could read."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from mcap.reader import make_reader
from mcap.writer import Writer

from vsp.analysis import MissingChannels, RecordingError, feature_table, load_recording, pose_table, read_csv
from vsp.analysis.plots import DPI, FIGSIZE_IN
from vsp.analysis.trajectories import FEATURE_COLUMNS, POSE_COLUMNS
from vsp.cli import main
from vsp.geometry import rotation_from_thetau

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"
REFERENCE = json.loads((RECORDINGS / "reference.json").read_text())
IBVS = RECORDINGS / "ibvs.mcap"


def _messages(path: Path, topic: str) -> list[tuple[int, bytes]]:
    """(log_time, data) of every message on ``topic``, read with the mcap library (not vsp's reader)."""
    with open(path, "rb") as f:
        return [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def _copy_without(src: Path, dst: Path, drop: set[str]) -> None:
    """A copy of ``src`` without the channels in ``drop`` (written with mcap's own writer)."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, m in reader.iter_messages():
            if channel.topic in drop:
                continue
            if channel.id not in channels:
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id] if schema is not None else 0
                )
            w.add_message(channels[channel.id], m.log_time, m.data, m.publish_time)
        w.finish()


# ----------------------------------------------------------------------------------------------------------------


def test_csv_rows_are_the_detections_stored_in_the_recording(tmp_path):
    out = tmp_path / "points.csv"
    assert main(["trajectories", str(IBVS), "--csv", str(out)]) == 0
    with open(out) as f:
        assert f.readline().strip().split(",") == list(FEATURE_COLUMNS)
    table = read_csv(out)
    features = [json.loads(d) for _, d in _messages(IBVS, "/vsp/features")]
    scenario = json.loads(_messages(IBVS, "/vsp/scenario")[0][1])["scenario"]
    tag_ids = [t["id"] for t in scenario["target"]["tags"]]
    expected = [
        (f["t"], f["frame"], tag_ids[i // 4], i % 4, uv[0], uv[1], f["uv_star"][i][0], f["uv_star"][i][1])
        for f in features
        for i, uv in zip(f["indices"], f["uv"], strict=False)
    ]
    assert len(table["u"]) == len(expected) == REFERENCE["ibvs"]["csv_rows"]
    got = list(zip(*(table[c].tolist() for c in FEATURE_COLUMNS), strict=False))
    assert got == expected  # exact: floats are written in shortest round-trip form


def test_pose_table_has_one_row_per_frame_with_the_recorded_pose_and_velocity(tmp_path):
    out = tmp_path / "poses.csv"
    assert main(["trajectories", str(IBVS), "--poses", str(out)]) == 0
    table = read_csv(out)
    assert list(table) == list(POSE_COLUMNS)
    commands = [json.loads(d) for _, d in _messages(IBVS, "/vsp/command")]
    assert len(table["t"]) == len(commands) == REFERENCE["ibvs"]["frames"]
    v = np.column_stack([table[c] for c in ("vx", "vy", "vz", "wx", "wy", "wz")])
    assert np.array_equal(v, np.array([c["velocity"] for c in commands]))
    # cMo rebuilt from (t, theta-u) is the recorded transform (its quaternion, to rounding).
    transforms = [FrameTransform.FromString(d) for _, d in _messages(IBVS, "/tf/target")]
    for k in (0, len(transforms) // 2, len(transforms) - 1):
        tr = transforms[k]
        tu = np.array([table[f"cMo_tu{a}_rad"][k] for a in "xyz"])
        R = rotation_from_thetau(tu)
        x, y, z, w = tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w
        R_q = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(R, R_q, atol=1e-12)
        assert [table[f"cMo_t{a}"][k] for a in "xyz"] == [tr.translation.x, tr.translation.y, tr.translation.z]
    # The world frame is the initial camera frame.
    world = ("wMc_tx", "wMc_ty", "wMc_tz", "wMc_tux_rad", "wMc_tuy_rad", "wMc_tuz_rad")
    assert [table[c][0] for c in world] == [0.0] * 6


def test_plot_is_a_png_of_the_documented_size(tmp_path):
    out = tmp_path / "run.png"
    assert main(["trajectories", str(IBVS), "--plot", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI))
    assert len(data) > 20_000  # four panels of curves, not a blank canvas


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_extraction_of_the_shipped_recordings_matches_the_reference_values(name):
    ref = REFERENCE[name]
    rec = load_recording(RECORDINGS / ref["file"])
    assert rec.report.complete and not rec.report.incomplete_frames
    assert rec.n_frames == ref["frames"] and rec.frame[0] == ref["first_frame"] and rec.frame[-1] == ref["last_frame"]
    assert rec.header.summary["status"] == ref["status"]
    assert rec.uv[0].tolist() == ref["first_uv"] and rec.uv[-1].tolist() == ref["last_uv"]
    assert rec.uv_star[0].tolist() == ref["uv_star"]
    assert rec.velocity[0].tolist() == ref["first_velocity"] and rec.velocity[-1].tolist() == ref["last_velocity"]
    assert np.allclose(np.abs(rec.velocity).sum(axis=0), ref["sum_abs_velocity"], rtol=1e-12, atol=0)
    assert rec.cMo_true[0, :3, 3].tolist() == ref["first_cMo_t"] and rec.cMo_true[-1, :3,
                                                                                  3].tolist() == ref["last_cMo_t"]
    assert len(feature_table(rec)["u"]) == ref["csv_rows"]
    assert (rec.uv_plan is not None) == ref["has_plan"]


def test_python_api_gives_numpy_columns_of_equal_length():
    rec = load_recording(IBVS)
    points, poses = feature_table(rec), pose_table(rec)
    assert all(isinstance(c, np.ndarray) and len(c) == len(points["u"]) for c in points.values())
    assert all(isinstance(c, np.ndarray) and len(c) == rec.n_frames for c in poses.values())
    assert rec.uv.shape == (rec.n_frames, rec.n_points, 2) and rec.velocity.shape == (rec.n_frames, 6)


# -- damaged and unsuitable inputs --------------------------------------------------------------------------------


def test_truncated_recording_gives_the_frames_before_the_cut_and_exits_1(tmp_path, capsys):
    data = IBVS.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "points.csv"
    assert main(["trajectories", str(cut), "--csv", str(out), "--json"]) == 1
    captured = capsys.readouterr()
    assert "truncated" in captured.err
    info = json.loads(captured.out)
    assert info["complete"] is False and info["read"]["stopped_at"] <= len(data) // 2
    full, part = load_recording(IBVS), load_recording(cut)
    assert 0 < part.n_frames < full.n_frames
    # What was read is exactly the start of the run.
    assert np.array_equal(part.uv, full.uv[: part.n_frames], equal_nan=True)
    assert np.array_equal(part.velocity[:-1], full.velocity[: part.n_frames - 1])
    assert info["csv"]["rows"] == len(read_csv(out)["u"]) > 0


def _chunk_middle(path: Path, k: int) -> int:
    """Offset of a byte in the middle of the k-th chunk's (compressed) payload."""
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    c = sorted(chunks, key=lambda c: c.chunk_start_offset)[k]
    return c.chunk_start_offset + c.chunk_length // 2


def test_corrupted_chunk_loses_only_its_frames_and_reading_goes_on_after_it(tmp_path, capsys):
    data = bytearray(IBVS.read_bytes())
    data[_chunk_middle(IBVS, 20)] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    assert main(["trajectories", str(bad)]) == 1
    out = capsys.readouterr()
    assert "corrupted" in out.err and "reading resumed at byte" in out.out
    full, rec = load_recording(IBVS), load_recording(bad)
    lost = full.n_frames - rec.n_frames
    assert rec.report.lost and 0 < lost < 10 and rec.report.frames_lost == lost
    assert f"{lost} frame(s) lost" in out.out + out.err
    assert rec.report.chunks == len(full.report.damages) + full.report.chunks - 1  # every chunk but the damaged one
    # The frames after the damage are read as recorded.
    kept = np.isin(full.frame, rec.frame)
    assert rec.frame[-1] == full.frame[-1]
    assert np.array_equal(rec.uv, full.uv[kept], equal_nan=True)
    assert np.array_equal(rec.velocity, full.velocity[kept], equal_nan=True)


def test_a_single_flipped_bit_loses_one_chunk_not_the_rest_of_the_file(tmp_path):
    with open(IBVS, "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    c = chunks[len(chunks) // 2]  # a chunk in the middle of the file: one bit of its compressed records flipped
    data = bytearray(IBVS.read_bytes())
    data[c.chunk_start_offset + c.chunk_length // 2] ^= 0x01
    bad = tmp_path / "bit.mcap"
    bad.write_bytes(bytes(data))
    rec = load_recording(bad)
    assert rec.report.lost and len(rec.report.damages) == 1
    assert 0 < rec.report.frames_lost < 10 and rec.n_frames + rec.report.frames_lost == REFERENCE["ibvs"]["frames"]


def test_damage_outside_the_chunks_loses_no_message(tmp_path):
    """A flipped byte in a chunk's message index fails the data-section CRC only; every chunk is intact."""
    with open(IBVS, "rb") as f:
        summary = make_reader(f).get_summary()
    c = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[10]
    data = bytearray(IBVS.read_bytes())
    index = c.chunk_start_offset + c.chunk_length  # the first MessageIndex record after the chunk
    assert data[index] == 0x07  # MessageIndex opcode
    # opcode (1), record length (8), channel id (2), entries length (4), then (log time, offset) entries
    data[index + 1 + 8 + 2 + 4 + 3] ^= 0xFF  # a byte of the first entry's log time
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(data))
    rec = load_recording(bad)
    assert rec.report.complete and "CRC" in rec.report.warning
    assert rec.n_frames == REFERENCE["ibvs"]["frames"]


def test_damaged_summary_section_loses_no_message(tmp_path):
    data = IBVS.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-40])  # the footer and part of the summary index
    rec = load_recording(cut)
    assert rec.report.complete and rec.report.warning and rec.n_frames == REFERENCE["ibvs"]["frames"]
    assert main(["trajectories", str(cut)]) == 1  # every frame is there, but the file is damaged: said, exit 1


def test_not_an_mcap_file_is_rejected_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "notes.mcap"
    bad.write_text("these are not the frames you are looking for")
    assert main(["trajectories", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    with pytest.raises(RecordingError):
        load_recording(bad)
    assert main(["trajectories", str(tmp_path / "missing.mcap")]) == 2


def test_recording_without_features_names_the_missing_channel(tmp_path, capsys):
    src = tmp_path / "no_features.mcap"
    _copy_without(IBVS, src, {"/vsp/features"})
    assert main(["trajectories", str(src), "--csv", str(tmp_path / "x.csv")]) == 2
    assert "/vsp/features" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_pose_table_without_ground_truth_names_the_missing_channels(tmp_path):
    src = tmp_path / "no_truth.mcap"
    _copy_without(IBVS, src, {"/tf/camera", "/tf/target"})
    rec = load_recording(src)
    assert len(feature_table(rec)["u"]) == REFERENCE["ibvs"]["csv_rows"]  # the points are still there
    with pytest.raises(MissingChannels, match="/tf/camera, /tf/target"):
        pose_table(rec)
