"""``vsp export ros2`` and ``vsp export video``: what they write, read back by independent readers; and how they
refuse bad input (one line, exit 2, no file created or changed)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from vsp.analysis.recording import ReadReport, RecordingHeader, iter_frames, iter_messages
from vsp.cli import main
from vsp.export import ros2, ros2_msgs
from vsp.export.video import export_video
from vsp.layout import topics
from vsp.pipeline import run_scenario

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"
PLANNED = RECORDINGS / "planned.mcap"
IBVS = RECORDINGS / "ibvs.mcap"


def _source_counts(path: Path) -> dict[str, int]:
    report = ReadReport(str(path), 0)
    for _ in iter_messages(path, report):
        pass
    assert report.complete
    return dict(report.messages)


def _expected_counts(source: dict[str, int]) -> dict[str, int]:
    """Exported topic -> messages it must hold: the sum of its recorded topics'."""
    out: dict[str, int] = {}
    for topic, n in source.items():
        if topic in ros2.PROTO_TOPICS:
            dest = ros2.PROTO_TOPICS[topic]
            out[dest] = out.get(dest, 0) + n
        elif topic not in ros2.NOT_EXPORTED:
            out[topic] = out.get(topic, 0) + n
            if topic == topics.COMMAND:
                out[ros2.VELOCITY_TOPIC] = n
    return out


@pytest.fixture(scope="module")
def ideal_recording(tmp_path_factory) -> Path:
    """A short run with ideal features: no images recorded."""
    from vsp.scenario import load_scenario
    from vsp.scenarios import resolve

    path = tmp_path_factory.mktemp("ideal") / "ideal.mcap"
    run_scenario(load_scenario(resolve("default")).replace(features="ideal", max_iterations=40), path)
    return path


@pytest.fixture(scope="module")
def planned_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ros2") / "planned_ros2.mcap"
    assert main(["export", "ros2", str(PLANNED), str(out)]) == 0
    return out


def test_ros2_bag_has_the_ros2_profile_and_every_message_decodes_with_mcap_ros2(planned_bag):
    counts: dict[str, int] = {}
    with open(planned_bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert decoded is not None
            if hasattr(decoded, "header"):
                stamp = decoded.header.stamp
                assert stamp.sec * 1_000_000_000 + stamp.nanosec == message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == _expected_counts(_source_counts(PLANNED))
    assert counts[ros2.IMAGE_TOPIC] == counts[topics.FEATURES] == 269
    assert counts[topics.SCENARIO] == counts[topics.SUMMARY] == counts[topics.PLAN] == 1


def test_rosbags_reads_the_bag_from_its_own_definitions_and_the_content_matches_the_recording(planned_bag):
    frames = list(iter_frames(PLANNED, ReadReport("", 0), RecordingHeader(), images=True))
    images = [fr.image for fr in frames]
    velocities = [fr.command["velocity"] for fr in frames]
    wMc = [fr.wMc for fr in frames]
    got_images, got_twists, got_world_camera, strings = [], [], [], 0
    with AnyReader([planned_bag]) as reader:  # no default typestore: the file's ros2msg schemas only
        assert {c.topic: c.msgtype for c in reader.connections}[ros2.TF_TOPIC] == ros2_msgs.TF_MESSAGE
        for conn, _, data in reader.messages():
            msg = reader.deserialize(data, conn.msgtype)
            if conn.msgtype == ros2_msgs.IMAGE:
                assert msg.encoding == "mono8" and msg.step == msg.width
                got_images.append(np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.width))
            elif conn.msgtype == ros2_msgs.TWIST_STAMPED:
                assert msg.header.frame_id == topics.FRAME_CAMERA
                lin, ang = msg.twist.linear, msg.twist.angular
                got_twists.append([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
            elif conn.msgtype == ros2_msgs.TF_MESSAGE:
                (tf,) = msg.transforms
                if (tf.header.frame_id, tf.child_frame_id) == (topics.FRAME_WORLD, topics.FRAME_CAMERA):
                    got_world_camera.append([tf.transform.translation.x, tf.transform.translation.y,
                                             tf.transform.translation.z])
            elif conn.msgtype == ros2_msgs.CAMERA_INFO:
                assert msg.k[0] == 600.0 and msg.k[2] == 320.0 and (msg.width, msg.height) == (640, 480)
            elif conn.msgtype == ros2_msgs.STRING:
                json.loads(msg.data)
                strings += 1
    assert len(got_images) == len(images) and all(np.array_equal(a, b) for a, b in zip(got_images, images, strict=True))
    np.testing.assert_array_equal(np.asarray(got_twists), np.asarray(velocities))
    np.testing.assert_allclose(np.asarray(got_world_camera), np.asarray([M[:3, 3] for M in wMc]), atol=1e-12)
    assert strings == sum(n for t, n in _source_counts(PLANNED).items() if t.startswith("/vsp/"))


@pytest.mark.parametrize("datatype", ros2_msgs.TYPES)
def test_message_definitions_are_those_of_ros2_humble(datatype):
    humble = get_typestore(Stores.ROS2_HUMBLE)
    ours = get_types_from_msg(ros2_msgs.msgdef(datatype), datatype)
    assert datatype in ours
    for name, (_, fields) in ours.items():
        assert [(f, t) for f, t in fields] == [(f, t) for f, t in humble.fielddefs[name][1]], name


def test_a_run_without_images_exports_no_image_topic_and_every_frame_otherwise(ideal_recording, tmp_path):
    out = tmp_path / "ideal_ros2.mcap"
    r = ros2.export_ros2(ideal_recording, out)
    source = _source_counts(ideal_recording)
    assert topics.IMAGE not in source and ros2.IMAGE_TOPIC not in r.counts
    assert r.counts == _expected_counts(source)
    with AnyReader([out]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(r.counts.values())


def test_video_has_one_frame_per_recorded_frame_at_the_recording_rate_with_the_features_drawn(tmp_path):
    out = tmp_path / "ibvs.mp4"
    assert main(["export", "video", str(IBVS), str(out)]) == 0
    frames = list(iter_frames(IBVS, ReadReport("", 0), RecordingHeader(), images=False))
    cap = cv2.VideoCapture(str(out))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0)
    video = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        video.append(img)
    cap.release()
    assert len(video) == len(frames) == 251
    assert video[0].shape == (480, 640, 3)
    last, fr = video[-1], frames[-1]
    for u, v in fr.features["uv_star"]:  # a red ring 6 px around each desired feature
        b, g, r = last[int(round(v)), int(round(u)) + 6].astype(int)
        assert r > 150 and g < 120 and b < 120
    top = last[:20, :300].astype(int)
    assert (top.min(axis=2) > 200).sum() > 50  # the white text line on its black band


def test_video_of_a_run_without_images_draws_every_frame_on_a_canvas(ideal_recording, tmp_path):
    r = export_video(ideal_recording, tmp_path / "ideal.avi", fps=10)
    assert r.frames_with_image == 0 and r.fps == 10 and r.size == (640, 480)
    cap = cv2.VideoCapture(str(tmp_path / "ideal.avi"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == r.frames == _source_counts(ideal_recording)[topics.FEATURES]


# -- bad input ------------------------------------------------------------------------------------------------------


def _truncated(tmp_path: Path) -> Path:
    p = tmp_path / "cut.mcap"
    p.write_bytes(IBVS.read_bytes()[:300_000])
    return p


def _non_vsp(tmp_path: Path) -> Path:
    p = tmp_path / "ros2.mcap"
    ros2.export_ros2(IBVS, p)
    return p


def _text(tmp_path: Path) -> Path:
    p = tmp_path / "notes.mcap"
    p.write_text("not a recording\n")
    return p


def _corrupted(tmp_path: Path) -> Path:
    data = bytearray(IBVS.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\xff" * 64
    p = tmp_path / "corrupt.mcap"
    p.write_bytes(bytes(data))
    return p


@pytest.mark.parametrize("kind,suffix", [("ros2", ".mcap"), ("video", ".mp4")])
@pytest.mark.parametrize("make_input", [_truncated, _corrupted, _non_vsp, _text], ids=lambda f: f.__name__[1:])
def test_a_bad_input_gets_one_line_exit_2_and_no_output(kind, suffix, make_input, tmp_path, capsys):
    src = make_input(tmp_path)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    capsys.readouterr()
    assert main(["export", kind, str(src), str(out_dir / f"x{suffix}")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vsp export: error: ") and str(src.name) in err
    assert list(out_dir.iterdir()) == []


@pytest.mark.parametrize("kind,suffix", [("ros2", ".mcap"), ("video", ".mp4")])
def test_an_existing_output_is_refused_unless_forced_and_left_unchanged(kind, suffix, tmp_path, capsys):
    out = tmp_path / f"x{suffix}"
    out.write_bytes(b"keep me")
    assert main(["export", kind, str(IBVS), str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert out.read_bytes() == b"keep me" and sorted(tmp_path.iterdir()) == [out]
    assert main(["export", kind, str(IBVS), str(out), "--force"]) == 0
    assert out.stat().st_size > 10_000 and sorted(tmp_path.iterdir()) == [out]


@pytest.mark.parametrize("kind,suffix", [("ros2", ".mcap"), ("video", ".mp4")])
def test_an_unwritable_output_gets_one_line_and_exit_2(kind, suffix, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a directory")
    for out in (tmp_path / "missing" / f"x{suffix}", blocker / f"x{suffix}", Path("/proc") / f"x{suffix}"):
        assert main(["export", kind, str(IBVS), str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(out) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_a_video_suffix_without_a_codec_is_refused(tmp_path, capsys):
    assert main(["export", "video", str(IBVS), str(tmp_path / "x.mkv")]) == 2
    assert ".mkv" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def _other_layout(tmp_path: Path) -> Path:
    """ibvs.mcap copied message for message, but saying it is of layout version 2.0."""
    from vsp.recorder import Recorder

    p = tmp_path / "layout2.mcap"
    with Recorder(p) as rec:
        for raw in iter_messages(IBVS):
            rec.copy(raw)
        rec.metadata("layout", {"version": "2.0"})
    return p


@pytest.mark.parametrize("kind,suffix", [("ros2", ".mcap"), ("video", ".mp4")])
def test_a_recording_of_another_major_layout_version_is_refused(kind, suffix, tmp_path, capsys):
    src = _other_layout(tmp_path)
    out = tmp_path / f"x{suffix}"
    assert main(["export", kind, str(src), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "layout version 2.0" in err and not out.exists()


def test_the_video_of_a_planned_run_draws_the_planned_paths(tmp_path):
    """Law planned: the paths of /vsp/plan (blue) are on the first frame already, before any trajectory."""
    out = tmp_path / "planned.avi"
    r = export_video(PLANNED, out)
    cap = cv2.VideoCapture(str(out))
    ok, first = cap.read()
    cap.release()
    assert ok and r.frames == 269
    b, g, red = (first[..., i].astype(int) for i in range(3))
    blue = (b > 180) & (red < 120) & (g < 170)
    assert blue.sum() > 200  # four polylines across the image

    plain = tmp_path / "ibvs.avi"
    export_video(IBVS, plain)
    cap = cv2.VideoCapture(str(plain))
    ok, first = cap.read()
    cap.release()
    b, g, red = (first[..., i].astype(int) for i in range(3))
    assert ((b > 180) & (red < 120) & (g < 170)).sum() < 20  # no plan, no blue
