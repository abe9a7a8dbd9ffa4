"""Replay (`vsp replay`): a fresh recording replays bit for bit through the live loop's code; a what-if replay with
another law gives other commands in a valid MCAP next to the recorded ones; damaged or unsuitable recordings say
what they could replay."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from vsp.cli import main
from vsp.pipeline import run_scenario
from vsp.replay import replay
from vsp.scenario import load_scenario
from vsp.scenarios import resolve

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"
REFERENCE = json.loads((RECORDINGS / "reference.json").read_text())
FRAMES = 45


@pytest.fixture(scope="module")
def noisy_recording(tmp_path_factory) -> Path:
    """Rendered frames with image noise, pixel noise on the features (seeded) and a 2-thread detector: every
    source of non-determinism the pipeline has."""
    s = load_scenario(resolve("default")).replace(
        name="noisy",
        max_iterations=FRAMES,
        errors={"pixel_noise_std": 0.3, "image_noise_std": 2.0, "seed": 11},
        tracker={"threads": 2},
    )
    path = tmp_path_factory.mktemp("replay") / "noisy.mcap"
    summary = run_scenario(s, path)
    assert summary.iterations == FRAMES
    return path


@pytest.fixture(scope="module")
def ideal_recording(tmp_path_factory) -> Path:
    """Ideal features with true depths: the law reads the ground-truth pose, which the file holds as a quaternion."""
    s = load_scenario(resolve("default")).replace(name="ideal", max_iterations=FRAMES, features="ideal", depth="true")
    path = tmp_path_factory.mktemp("replay") / "ideal.mcap"
    run_scenario(s, path)
    return path


def _replay_json(capsys, *argv: str) -> tuple[int, dict]:
    code = main(["replay", *argv, "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out)


def _commands(path: Path, topic: str = "/vsp/command") -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.mark.parametrize("fixture", ["noisy_recording", "ideal_recording"])
def test_replay_of_a_fresh_recording_is_bit_identical(fixture, request, capsys):
    path = request.getfixturevalue(fixture)
    code, r = _replay_json(capsys, str(path))
    assert code == 0
    assert r["identical"] is True and r["first_differing_frame"] is None
    assert r["matches"] is True and r["max_diff"] == 0.0 and r["max_diff_frame"] is None
    assert r["frames_replayed"] == r["commands_compared"] == FRAMES
    assert r["max_abs_diff"] == [0.0] * 6
    assert r["features_identical"] is True and r["goal_identical"] is True
    assert r["complete"] is True


def _with_changed_commands(src: Path, dst: Path, change) -> Path:
    """A copy of recording ``src`` whose /vsp/command velocities went through ``change(frame, velocity)``."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g)
        w.start()
        ids: dict[int, int] = {}
        sids: dict[int, int] = {}
        for schema, channel, m in make_reader(f).iter_messages():
            if channel.id not in ids:
                if schema is not None and schema.id not in sids:
                    sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                     sids.get(schema.id, 0) if schema else 0)
            data = m.data
            if channel.topic == "/vsp/command":
                c = json.loads(data)
                change(c["frame"], c["velocity"])
                data = json.dumps(c).encode()
            w.add_message(ids[channel.id], m.log_time, data, m.publish_time)
        w.finish()
    return dst


def _nudge(frame: int, component: int, delta: float):
    def change(f: int, v: list[float]) -> None:
        if f == frame:
            v[component] += delta
    return change


def test_a_changed_recorded_command_is_found(noisy_recording, tmp_path):
    """The comparison can fail: one recorded velocity component nudged by 1e-12 (above the default tolerance of
    1e-12 x the run's largest |v|, which is below 1 m/s) is reported at its frame."""
    changed = _with_changed_commands(noisy_recording, tmp_path / "changed.mcap", _nudge(17, 4, 1e-12))
    r = replay(changed)
    assert not r.identical and r.first_differing_frame == 17
    assert not r.matches and r.first_frame_beyond_tolerance == 17
    assert r.max_abs_diff[4] == pytest.approx(1e-12, rel=1e-3) and max(np.delete(r.max_abs_diff, 4)) == 0.0
    assert r.max_diff == pytest.approx(1e-12, rel=1e-3) and (r.max_diff_frame, r.max_diff_component) == (17, "wy")
    assert r.max_diff_relative == pytest.approx(r.max_diff / r.velocity_scale)
    assert main(["replay", str(changed)]) == 1


def test_rounding_differences_match_within_the_tolerance_but_are_not_bit_identical(noisy_recording, tmp_path,
                                                                                     capsys):
    """Rounding (1e-16) in a mid-run command and at the last, converged one, whose velocity is exactly 0 (where a
    per-value relative test would fail): the replay matches, exit 0, and says it is not bit for bit."""
    def change(frame: int, v: list[float]) -> None:
        if frame == 17:
            v[0] += 1e-16
        if frame == FRAMES - 1:
            v[2] = 1e-16 if v[2] == 0.0 else v[2] * (1 + 4e-16)
    rounded = _with_changed_commands(noisy_recording, tmp_path / "rounded.mcap", change)
    code, r = _replay_json(capsys, str(rounded))
    assert code == 0
    assert r["matches"] is True and r["first_frame_beyond_tolerance"] is None
    assert r["identical"] is False and r["first_differing_frame"] == 17
    assert 0 < r["max_diff"] < 1e-15 and r["tolerance"] == 1e-12
    assert main(["replay", str(rounded)]) == 0
    text = capsys.readouterr().out
    assert "match the recorded ones" in text and "not identical; first difference at frame 17" in text
    # --tolerance 0 asks for bit identity: the same file then differs.
    assert main(["replay", str(rounded), "--tolerance", "0"]) == 1
    assert "differ beyond" in capsys.readouterr().out


def test_a_larger_tolerance_accepts_a_larger_difference(noisy_recording, tmp_path, capsys):
    changed = _with_changed_commands(noisy_recording, tmp_path / "changed.mcap", _nudge(17, 4, 1e-9))
    assert main(["replay", str(changed)]) == 1
    assert main(["replay", str(changed), "--tolerance", "1e-6"]) == 0
    assert main(["replay", str(changed), "--tolerance", "-1"]) == 2
    assert "--tolerance" in capsys.readouterr().err


def test_what_if_with_another_law_gives_other_commands_in_a_valid_mcap(noisy_recording, tmp_path, capsys):
    out = tmp_path / "pbvs.mcap"
    code, r = _replay_json(capsys, str(noisy_recording), "--law", "pbvs", "--out", str(out))
    assert code == 0 and r["what_if"] is True and r["law"] == "pbvs"
    assert r["identical"] is False and r["first_differing_frame"] == 0
    assert min(r["max_abs_diff"]) > 1e-4  # every component differs, not just rounding
    assert r["features_identical"] is True  # same frames, same tracker: the same detections
    # A valid MCAP: every JSON message validates against its schema; the recorded messages are all there.
    counts: dict[str, int] = {}
    with open(out, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "json":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    assert counts["/replay/command"] == counts["/vsp/command"] == counts["/camera/image"] == FRAMES
    assert counts["/replay/scenario"] == counts["/replay/summary"] == 1
    assert _commands(out) == _commands(noisy_recording)
    replayed = _commands(out, "/replay/command")
    assert {c["law"] for c in replayed} == {"pbvs"}
    assert [c["frame"] for c in replayed] == [c["frame"] for c in _commands(noisy_recording)]
    # ... and the trajectory tools read the replayed side.
    csv = tmp_path / "replayed.csv"
    assert main(["trajectories", str(out), "--source", "replay", "--csv", str(csv)]) == 0
    capsys.readouterr()


def test_what_if_tracker_and_errors_overrides_change_the_features(noisy_recording, capsys):
    code, r = _replay_json(capsys, str(noisy_recording), "--tracker", "quad_decimate=2", "--errors",
                           "pixel_noise_std=1.0")
    assert code == 0 and r["overrides"] == {"tracker": {"quad_decimate": 2}, "errors": {"pixel_noise_std": 1.0}}
    assert r["features_identical"] is False and r["identical"] is False


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--errors", "image_noise_std=1"], "errors.image_noise_std"),
        (["--set", "pose.initial.t=[0, 0, 1]"], "pose"),
        (["--tracker", "quad_decimate=0.5"], "tracker.quad_decimate"),
        (["--law", "telepathy"], "law"),
    ],
)
def test_bad_what_if_is_refused_naming_the_key(noisy_recording, argv, names, capsys):
    assert main(["replay", str(noisy_recording), *argv]) == 2
    assert names in capsys.readouterr().err


def test_truncated_recording_replays_the_frames_before_the_cut_and_exits_1(noisy_recording, tmp_path, capsys):
    data = noisy_recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    code, r = _replay_json(capsys, str(cut))
    assert code == 1
    assert r["complete"] is False and "truncated" in r["read"]["error"]
    assert 0 < r["frames_replayed"] < FRAMES and r["read"]["stopped_at"] <= len(cut.read_bytes())
    assert r["identical"] is True  # what could be read replays bit for bit


def test_corrupted_recording_replays_every_intact_chunk_and_exits_1(noisy_recording, tmp_path, capsys):
    with open(noisy_recording, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    c = chunks[len(chunks) // 2]
    data = bytearray(noisy_recording.read_bytes())
    data[c.chunk_start_offset + c.chunk_length // 2] ^= 0x5A
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, r = _replay_json(capsys, str(bad))
    assert code == 1 and r["complete"] is False and "corrupted" in r["read"]["error"]
    assert r["read"]["stopped_at"] == c.chunk_start_offset and r["read"]["chunks"] == len(chunks) - 1
    assert r["read"]["damages"][0]["resumed_at"] == chunks[len(chunks) // 2 + 1].chunk_start_offset
    assert 0 < r["read"]["frames_lost"] and r["frames_replayed"] + r["read"]["frames_lost"] == FRAMES


def test_replay_without_images_names_the_missing_channel(noisy_recording, tmp_path, capsys):
    stripped = tmp_path / "no_images.mcap"
    with open(noisy_recording, "rb") as f, open(stripped, "wb") as g:
        w = Writer(g)
        w.start()
        ids: dict[int, int] = {}
        sids: dict[int, int] = {}
        for schema, channel, m in make_reader(f).iter_messages():
            if channel.topic == "/camera/image":
                continue
            if channel.id not in ids:
                if schema is not None and schema.id not in sids:
                    sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                     sids.get(schema.id, 0) if schema else 0)
            w.add_message(ids[channel.id], m.log_time, m.data, m.publish_time)
        w.finish()
    assert main(["replay", str(stripped)]) == 2
    assert "/camera/image" in capsys.readouterr().err


def test_goal_image_teaches_the_goal_from_the_given_desired_view(noisy_recording, tmp_path, capsys):
    """The rendered desired view, saved losslessly and given as --goal-image, teaches the same goal; a view from
    elsewhere (the initial pose) teaches another goal, and the commands differ."""
    import cv2

    from vsp.source.synthetic import SyntheticCamera

    s = load_scenario(resolve("default")).replace(errors={"pixel_noise_std": 0.3, "image_noise_std": 2.0, "seed": 11})
    camera = SyntheticCamera(s.camera.intrinsics, s.target.model, image_noise_std=2.0, seed=12)
    desired, elsewhere = tmp_path / "desired.png", tmp_path / "elsewhere.png"
    cv2.imwrite(str(desired), camera.render(s.pose.desired.cMo))
    cv2.imwrite(str(elsewhere), camera.render(s.pose.initial.cMo))
    code, r = _replay_json(capsys, str(noisy_recording), "--goal-image", str(desired))
    assert code == 0 and r["goal_identical"] is True and r["identical"] is True
    code, r = _replay_json(capsys, str(noisy_recording), "--goal-image", str(elsewhere))
    assert code == 1 and r["goal_identical"] is False and r["first_differing_frame"] == 0
    assert main(["replay", str(noisy_recording), "--goal-image", str(tmp_path / "none.png")]) == 2


def test_replay_refuses_to_overwrite_the_recording(noisy_recording, capsys):
    assert main(["replay", str(noisy_recording), "--law", "pbvs", "--out", str(noisy_recording)]) == 2
    assert "new file" in capsys.readouterr().err


SHIPPED = sorted(p.name for p in RECORDINGS.glob("*.mcap"))


def test_every_shipped_recording_has_a_reference():
    assert SHIPPED == sorted(v["file"] for v in REFERENCE.values())


@pytest.mark.parametrize("file", SHIPPED)
def test_shipped_recordings_replay_cleanly(file, capsys):
    """Every example recording replays to its recorded commands within the default tolerance on this build (bit
    identity is only expected with the build that recorded them). If vsp changed on purpose, regenerate them with
    python3 recordings/regenerate.py."""
    name = next(k for k, v in REFERENCE.items() if v["file"] == file)
    code, r = _replay_json(capsys, str(RECORDINGS / file))
    assert r["complete"] and r["frames_replayed"] == r["commands_compared"] == REFERENCE[name]["frames"]
    assert r["features_identical"] is True
    assert code == 0 and r["matches"] is True, (
        f"{file}: replay differs from the recording by {r['max_diff']:.3g} "
        f"({r['max_diff_relative']:.3g} x the largest |v|, frame {r['max_diff_frame']}); if vsp changed on purpose, "
        "regenerate the examples with python3 recordings/regenerate.py"
    )
