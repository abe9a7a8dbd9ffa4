"""The loop as a camera-rate system: pacing, dropped frames, the recording thread, frame sources and robot sinks."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import time

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from vsp.geometry import exp_se3, inverse
from vsp.pipeline import RunSummary, ServoLoop, run_scenario
from vsp.recorder import Recorder, topics
from vsp.recorder.writer import BackgroundWriter, RecorderError
from vsp.robot import NullRobot, Robot, SimulatedRobot
from vsp.source.base import FrameClock, FrameSource
from vsp.source.camera import CameraSource, parse_device
from vsp.source.synthetic import SyntheticCamera
from vsp.source.video import ImageFolderSource, VideoFileSource


class FakeClock:
    """Simulated time: only sleeping and the stages the test slows down move it."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += max(dt, 0.0)


def _messages(data: bytes | str, topic: str | None = None) -> list[tuple[str, int, dict | bytes]]:
    stream = io.BytesIO(data) if isinstance(data, bytes) else open(data, "rb")
    with stream:
        out = []
        for _schema, channel, message in make_reader(stream).iter_messages(topics=[topic] if topic else None):
            body = json.loads(message.data) if channel.message_encoding == "json" else message.data
            out.append((channel.topic, message.log_time, body))
    return out


def _counts(messages) -> dict[str, int]:
    counts: dict[str, int] = {}
    for t, _, _ in messages:
        counts[t] = counts.get(t, 0) + 1
    return counts


def _endless(scenario, rate_hz: float, **changes):
    """The default servo, slowed down so that it is still moving after a few seconds (gain 0.2 /s)."""
    return scenario.replace(
        camera=dataclasses.replace(scenario.camera, rate_hz=rate_hz), gain=0.2, max_iterations=100_000, **changes
    )


# -- pacing ------------------------------------------------------------------------------------------------------------


def test_frame_clock_waits_for_the_next_frame_and_skips_to_the_newest_after_an_overrun():
    fake = FakeClock()
    clock = FrameClock(100.0, realtime=True, clock=fake, sleep=fake.sleep)
    assert clock.next_frame(None) == (0, 100.0)
    fake.now += 0.002  # processing took 2 ms: wait for frame 1 at +10 ms
    index, t = clock.next_frame(0)
    assert index == 1 and t == pytest.approx(100.01) and fake.now == pytest.approx(100.01)
    fake.now += 0.0351  # an overrun of 3.5 periods: frames 2, 3 and 4 are captured meanwhile, 4 is the newest
    index, t = clock.next_frame(1)
    assert index == 4 and t == pytest.approx(100.04)
    batch = FrameClock(100.0, realtime=False, clock=fake, sleep=fake.sleep)
    before = fake.now
    assert [batch.next_frame(i)[0] for i in (None, 0, 1, 2)] == [0, 1, 2, 3] and fake.now == before


def test_at_a_rate_the_machine_holds_the_loop_runs_within_2_percent_of_it_without_drops(default_scenario):
    """10 Hz with ideal features and recording: about 1 ms of work per 100 ms period. The project VM is stopped by
    its host now and then (stalls of up to ~120 ms seen, docs/performance.md), so a stall watch runs alongside:
    when the machine held the rate (no stall of 20 ms or more), the loop must too: all 20 frames, no drop, within
    2 % of 10 Hz, every command inside its period. When the machine did stall, the loop must still have lost
    nothing of its own: every drop in a stall, and the frames clear of stalls commanded within their period.
    When other processes keep more runnable threads than there are cores, no rate is one "the machine can hold"
    (sleeps overshoot by tens of ms): the test is skipped, saying so."""
    from vsp.source.pacing_probe import FrameTimes, StallWatch, drops_in_stalls, frames_clear_of_stalls

    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    if load > cores:
        pytest.skip(f"machine saturated by other processes (load average {load:.1f} on {cores} cores)")
    s = _endless(default_scenario, 10.0, features="ideal")
    out = io.BytesIO()
    with Recorder(out) as rec:
        loop = ServoLoop(s, rec, realtime=True, max_duration_s=2.0)
        times = FrameTimes.attach(loop)
        with StallWatch() as watch:
            summary = loop.run()
    assert summary.status == "max_duration"
    assert summary.frames + summary.dropped_frames == summary.frames_captured == 20
    counts = _counts(_messages(out.getvalue()))
    assert counts[topics.COMMAND] == counts[topics.TIMING] == summary.frames
    index, captured, commanded = times.arrays()
    latency_ms = 1e3 * (commanded - captured)
    clear = frames_clear_of_stalls(captured, commanded, watch.gaps)
    # A drop at 10 Hz needs the loop late by a period: ~1 ms of its work plus a stall of the rest, which the watcher
    # measures to within its 1 ms sleep, hence 90 % of the period as the stall a drop must overlap.
    assert drops_in_stalls(index, captured, 0.09, watch.gaps) == summary.dropped_frames
    assert np.all(latency_ms[clear] < 100.0)
    if watch.longest_s < 0.02:  # the machine held 10 Hz
        assert summary.dropped_frames == 0 and summary.frames == 20
        assert abs(summary.achieved_rate_hz - 10.0) / 10.0 < 0.02
        assert summary.latency_ms["p99"] < 100.0  # within one frame period


def test_a_slow_stage_drops_frames_counts_them_and_the_loop_always_takes_the_newest(default_scenario):
    """100 Hz camera, a tracker that takes 30 ms (simulated clock): after each frame three periods have passed, so
    the loop takes every third frame, the newest, and counts the two in between as dropped."""
    fake = FakeClock()
    s = _endless(default_scenario, 100.0, features="ideal")
    out = io.BytesIO()
    with Recorder(out) as rec:
        loop = ServoLoop(s, rec, realtime=True, max_duration_s=0.3, clock=FrameClock(100.0, True, fake, fake.sleep))
        track = loop.tracker.process

        def slow_tracker(frame):
            fake.now += 0.030
            return track(frame)

        loop.tracker.process = slow_tracker  # type: ignore[method-assign]
        summary = loop.run()
    processed = [m["frame"] for _, _, m in _messages(out.getvalue(), topics.TIMING)]
    assert processed == list(range(0, 30, 3))
    assert summary.frames == 10 and summary.dropped_frames == 18 and summary.frames_captured == 28
    timing = [m for _, _, m in _messages(out.getvalue(), topics.TIMING)]
    assert [m["dropped_before"] for m in timing] == [0] + [2] * 9
    assert timing[-1]["dropped_total"] == summary.dropped_frames
    # Captured at k * 10 ms and commanded 30 ms later: the newest frame, never an older one.
    assert summary.latency_ms["max"] == pytest.approx(30.0, abs=1e-6)
    # The robot kept executing the held command over the dropped frames: its clock followed the camera's frames
    # to the last one taken (0.30 s, where the run stopped), not ten commands of one period each (0.10 s).
    assert loop.robot.time == pytest.approx(0.30)  # type: ignore[attr-defined]


def test_on_the_wall_clock_an_overrunning_stage_shows_as_drops_in_the_summary_and_the_recording(default_scenario):
    s = _endless(default_scenario, 100.0, features="ideal")
    out = io.BytesIO()
    with Recorder(out) as rec:
        loop = ServoLoop(s, rec, realtime=True, max_duration_s=0.6)
        compute = loop.law.compute
        loop.law.compute = lambda obs, t: (time.sleep(0.025), compute(obs, t))[1]  # type: ignore[method-assign]
        summary = loop.run()
    timing = [m for _, _, m in _messages(out.getvalue(), topics.TIMING)]
    gaps = [b["frame"] - a["frame"] - 1 for a, b in zip(timing, timing[1:], strict=False)]
    assert min(gaps) >= 1  # 25 ms of work at 10 ms per frame: frame k + 2 is the newest when k is done
    assert summary.dropped_frames == sum(gaps) == sum(m["dropped_before"] for m in timing)
    assert summary.frames_captured == summary.frames + summary.dropped_frames
    assert summary.stages_ms["law"]["p50"] >= 25.0


def test_the_held_command_moves_the_simulated_robot_over_dropped_frames():
    v = np.array([0.01, -0.02, 0.03, 0.1, -0.05, 0.2])
    cMo = np.eye(4)
    cMo[2, 3] = 0.5
    held, exact = SimulatedRobot(cMo), SimulatedRobot(cMo)
    held.send_velocity(v, 0.01)
    held.advance_to(0.04)  # three more periods without a new command
    exact.send_velocity(v, 0.04)
    np.testing.assert_allclose(held.target_pose(), exact.target_pose(), atol=1e-12)
    np.testing.assert_allclose(held.target_pose(), inverse(exp_se3(v, 0.04)) @ cMo, atol=1e-12)
    held.stop()
    before = held.target_pose()
    held.advance_to(1.0)
    np.testing.assert_array_equal(held.target_pose(), before)  # stopped: nothing held


# -- recording thread ----------------------------------------------------------------------------------------------


def test_batch_recordings_of_a_scenario_are_identical_apart_from_timing(default_scenario, tmp_path):
    s = default_scenario.replace(max_iterations=15)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    run_scenario(s, a)
    run_scenario(s, b)
    wall_clock_topics = {topics.TIMING, topics.SUMMARY}
    ma = [m for m in _messages(str(a)) if m[0] not in wall_clock_topics]
    mb = [m for m in _messages(str(b)) if m[0] not in wall_clock_topics]
    assert len(ma) == len(mb) > 15 * 7
    assert ma == mb


def test_a_writer_that_falls_behind_makes_the_loop_wait_and_every_frame_is_still_recorded(default_scenario):
    s = default_scenario.replace(max_iterations=12, features="ideal")
    out = io.BytesIO()
    with Recorder(out) as rec:
        write = rec.write_json

        def slow_write(topic, t_ns, msg):
            if topic == topics.COMMAND:
                time.sleep(0.01)
            write(topic, t_ns, msg)

        rec.write_json = slow_write  # type: ignore[method-assign]
        summary = ServoLoop(s, rec, queue_frames=2).run()
    assert summary.recorder is not None
    assert summary.recorder["fell_behind"] and summary.recorder["blocked_count"] > 0
    assert summary.recorder["max_queue_frames"] == 2 and summary.recorder["blocked_ms"] > 0
    messages = _messages(out.getvalue())
    counts = _counts(messages)
    assert counts[topics.COMMAND] == counts[topics.FEATURES] == summary.frames == 12
    recorded_summary = [m for t, _, m in messages if t == topics.SUMMARY][0]
    assert recorded_summary["recorder"]["fell_behind"] is True
    assert max(m["queue_frames"] for t, _, m in messages if t == topics.TIMING) >= 1


def test_an_exception_in_the_loop_stops_the_robot_and_leaves_a_finished_recording(default_scenario):
    s = default_scenario.replace(features="ideal")
    out = io.BytesIO()
    rec = Recorder(out)
    loop = ServoLoop(s, rec)
    compute = loop.law.compute
    stops = []
    loop.robot.stop = lambda: stops.append(True)  # type: ignore[method-assign]

    def failing(obs, t):
        if t >= 9 * s.dt - 1e-9:
            raise ZeroDivisionError("law exploded")
        return compute(obs, t)

    loop.law.compute = failing  # type: ignore[method-assign]
    with pytest.raises(ZeroDivisionError):
        loop.run()
    rec.close()
    assert stops == [True]
    messages = _messages(out.getvalue())  # reads the summary section: the file was finished
    counts = _counts(messages)
    assert counts[topics.COMMAND] == 9
    summary = [m for t, _, m in messages if t == topics.SUMMARY][0]
    assert summary["status"] == "error" and "law exploded" in summary["reason"] and summary["iterations"] == 9


def test_a_failing_writer_is_reported_and_the_file_still_closes(default_scenario, tmp_path):
    path = tmp_path / "full.mcap"
    rec = Recorder(path)
    image = rec.image
    calls = []

    def disk_full(t_ns, frame):
        calls.append(t_ns)
        if len(calls) > 3:
            raise OSError(28, "No space left on device")
        image(t_ns, frame)

    rec.image = disk_full  # type: ignore[method-assign]
    with pytest.raises(RecorderError, match="No space left"):
        ServoLoop(default_scenario.replace(max_iterations=40), rec).run()
    rec.close()
    assert _counts(_messages(str(path)))[topics.IMAGE] == 3


def test_background_writer_runs_jobs_in_order_and_bounds_its_queue():
    writer = BackgroundWriter(max_frames=3, max_bytes=10_000)
    done: list[int] = []
    for i in range(20):
        writer.submit(lambda i=i: (time.sleep(0.001), done.append(i)), nbytes=1000, frame=True)
        assert writer.queued_frames() <= 3
    writer.close()
    assert done == list(range(20))
    assert writer.stats.frames == 20 and writer.stats.max_queue_frames <= 3
    with pytest.raises(RecorderError):
        writer.submit(lambda: None)


# -- frame sources -------------------------------------------------------------------------------------------------


def _write_servo_video(scenario, path, n: int) -> list[np.ndarray]:
    """n frames of the target moving from the initial to the desired pose, written as MJPG."""
    cam = scenario.camera.intrinsics
    renderer = SyntheticCamera(cam, scenario.target.model)
    a, b = scenario.pose.initial.cMo, scenario.pose.desired.cMo
    frames = []
    for k in range(n):
        cMo = a.copy()
        cMo[:3, 3] = a[:3, 3] + (b[:3, 3] - a[:3, 3]) * k / (n - 1)
        frames.append(renderer.render(cMo))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (cam.width, cam.height), False)
    assert writer.isOpened(), "this OpenCV cannot write MJPG .avi files"
    for f in frames:
        writer.write(f)
    writer.release()
    return frames


def test_a_video_file_is_servoed_frame_by_frame_in_batch(default_scenario, tmp_path):
    video = tmp_path / "servo.avi"
    _write_servo_video(default_scenario, video, 20)
    source = VideoFileSource(video, size=(640, 480))
    assert isinstance(source, FrameSource) and source.rate_hz == pytest.approx(25.0)
    out = io.BytesIO()
    with Recorder(out) as rec:
        loop = ServoLoop(default_scenario, rec, source=source)
        summary = loop.run()
    source.close()
    assert isinstance(loop.robot, NullRobot) and loop.robot.commands == 20
    assert summary.status == "end_of_stream" and summary.frames == 20 and summary.dropped_frames == 0
    counts = _counts(_messages(out.getvalue()))
    assert counts[topics.IMAGE] == counts[topics.COMMAND] == 20
    assert topics.TF_TARGET not in counts  # no ground truth from a video
    assert counts[topics.TF_TARGET_ESTIMATED] == 20  # the estimated pose instead
    assert math.isnan(summary.final_translation_error_m)


def test_the_live_camera_path_reads_a_video_file_through_videocapture_newest_frame_first(default_scenario, tmp_path):
    """No camera here: cv2.VideoCapture on a file stands in for a device. The grabber thread reads as fast as the
    decoder goes, so the loop sees increasing indices with gaps (the frames it was too slow for), wall-clock times,
    and the end of the stream."""
    video = tmp_path / "live.avi"
    _write_servo_video(default_scenario, video, 40)
    assert parse_device("0") == 0 and parse_device("rtsp://cam/1") == "rtsp://cam/1"
    source = CameraSource(str(video), size=(640, 480))
    assert source.live
    frames = []
    while (frame := source.grab()) is not None:
        frames.append(frame)
        time.sleep(0.005)  # a loop slower than the decoder
    source.close()
    indices = [f.index for f in frames]
    assert len(frames) >= 1 and indices == sorted(set(indices)) and indices[-1] <= 39
    assert source.frames_read == 40
    assert all(b.t >= a.t for a, b in zip(frames, frames[1:], strict=False)) and frames[0].t == 0.0
    assert all(f.image is not None and f.image.shape == (480, 640) for f in frames)


def test_an_image_folder_plays_in_name_order_and_rejects_a_frame_of_the_wrong_size(default_scenario, tmp_path):
    frames = _write_servo_video(default_scenario, tmp_path / "unused.avi", 5)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{k:04d}.png"), f)
    (folder / "notes.txt").write_text("not a frame")
    source = ImageFolderSource(folder, rate_hz=10.0, size=(640, 480))
    got = [source.grab() for _ in range(6)]
    assert [f.index for f in got[:5]] == list(range(5)) and got[5] is None
    np.testing.assert_array_equal(got[3].image, frames[3])
    assert got[2].t == pytest.approx(0.2)
    cv2.imwrite(str(folder / "0002.png"), frames[2][:240, :320])
    with pytest.raises(ValueError, match="0002.png.*320x240.*640x480"):
        s2 = ImageFolderSource(folder, size=(640, 480))
        [s2.grab() for _ in range(3)]
    with pytest.raises(FileNotFoundError, match="no such image folder"):
        ImageFolderSource(tmp_path / "nowhere")


# -- robot sinks ---------------------------------------------------------------------------------------------------


def test_a_driver_with_the_three_protocol_methods_runs_the_loop_and_is_stopped_once(default_scenario, tmp_path):
    class Driver:
        def __init__(self) -> None:
            self.sent: list[np.ndarray] = []
            self.stopped = 0

        def send_velocity(self, v, dt):
            self.sent.append(np.asarray(v))

        def target_pose(self):
            return None

        def stop(self):
            self.stopped += 1

    driver = Driver()
    assert isinstance(driver, Robot) and isinstance(SimulatedRobot(np.eye(4)), Robot) and isinstance(NullRobot(), Robot)
    video = tmp_path / "d.avi"
    _write_servo_video(default_scenario, video, 6)
    source = VideoFileSource(video)
    summary = ServoLoop(default_scenario, source=source, robot=driver).run()
    assert summary.frames == 6 and len(driver.sent) == 6 and driver.stopped == 1
    assert all(v.shape == (6,) and np.all(np.isfinite(v)) for v in driver.sent)


def test_bench_smoke_run_prints_a_json_row_per_configuration(capsys):
    from vsp.cli import main

    assert main(["bench", "--size", "320x240", "--rate", "30", "--seconds", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1
    row = rows[0]
    assert row["size"] == "320x240" and row["target_rate_hz"] == 30.0 and row["mode"] == "realtime"
    assert row["frames"] + row["dropped_frames"] == row["frames_captured"]
    for key in ("achieved_rate_hz", "cpu_percent", "record_mb_s"):
        assert key in row
    # The run summary's names (RunSummary.to_dict()), nested the same way.
    summary_keys = set(RunSummary.__dataclass_fields__)
    assert {"target_rate_hz", "achieved_rate_hz", "frames", "frames_captured", "dropped_frames", "latency_ms",
            "stages_ms", "status"} <= summary_keys & set(row)
    assert set(row["latency_ms"]) == {"p50", "p99", "max"} and row["latency_ms"]["p50"] <= row["latency_ms"]["p99"]
    assert set(row["stages_ms"]["detect"]) == {"p50", "p99", "max", "mean"}
    # The empty loop run just before at the same rate: the machine's own drops, counted the same way; and the stalls
    # seen during the run, with the drops that fell in them.
    assert isinstance(row["idle_dropped"], int) and row["idle_dropped"] >= 0
    assert 0 <= row["dropped_in_stalls"] <= row["dropped_frames"] and row["stalls"] >= 0
    assert 0 <= row["frames_hit_by_stalls"] <= row["frames"]
    assert 0.0 <= row["idle_late_p99_ms"] <= row["idle_late_max_ms"]


def test_drops_are_the_machines_when_their_gap_overlaps_a_frame_period_of_stalls():
    """100 Hz: frames 2-3 are dropped while the machine stalled 20 ms (two periods), frames 6-7 while it stalled
    5 ms (half a period: the loop's own overrun, not the machine's)."""
    from vsp.source.pacing_probe import drops_in_stalls

    index = np.array([0, 1, 4, 5, 8])
    captured = 100.0 + 0.01 * index
    stalls = np.array([[100.015, 0.020], [100.06, 0.005]])
    assert drops_in_stalls(index, captured, 0.01, stalls) == 2
    assert drops_in_stalls(index, captured, 0.01, np.zeros((0, 2))) == 0
    assert drops_in_stalls(index, captured, 0.004, stalls) == 4


def test_a_frame_is_clear_of_stalls_when_none_falls_between_its_capture_and_its_command():
    from vsp.source.pacing_probe import frames_clear_of_stalls

    captured = np.array([0.0, 0.01, 0.02, 0.03])
    commanded = np.array([0.002, 0.014, 0.023, np.nan])  # the last frame sent no command
    stalls = np.array([[0.012, 0.001], [0.0235, 0.003]])  # inside frame 1's interval; between frames 2 and 3
    assert frames_clear_of_stalls(captured, commanded, stalls).tolist() == [True, False, True, False]


def test_the_stall_watch_sees_a_stretch_in_which_it_could_not_run():
    """The watcher process is stopped (SIGSTOP) for 80 ms, as a host stops a virtual machine: it records a stall of
    at least that long, starting before it was resumed."""
    import signal as sig

    from vsp.source.pacing_probe import StallWatch

    with StallWatch() as watch:
        time.sleep(0.1)
        assert watch._proc is not None
        t_stop = time.perf_counter()
        os.kill(watch._proc.pid, sig.SIGSTOP)
        time.sleep(0.08)
        os.kill(watch._proc.pid, sig.SIGCONT)
        time.sleep(0.1)
    assert watch.gaps.ndim == 2 and watch.gaps.shape[1] == 2
    assert watch.longest_s >= 0.075
    start, duration = watch.gaps[np.argmax(watch.gaps[:, 1])]
    assert start <= t_stop + 0.005 and start + duration >= t_stop + 0.075
    assert isinstance(watch.realtime, bool)


def test_the_pacing_probe_counts_no_drop_on_a_perfect_clock_and_every_frame_a_stall_skips():
    """An empty loop paced at 100 Hz for 1 s: with sleeps that end on time it takes all 100 frames, on time; when
    the sleep until frame 10 overshoots by 35.5 ms (a machine stall), frames 10, 11 and 12 are captured meanwhile and
    dropped, and the loop gets frame 13, the newest, 5.5 ms after its capture."""
    from vsp.source.pacing_probe import probe_pacing

    fake = FakeClock()
    probe = probe_pacing(100.0, 1.0, clock=fake, sleep=fake.sleep)
    assert (probe.frames, probe.dropped, probe.late_max_ms) == (100, 0, 0.0)

    stalled = FakeClock()
    sleeps = {"n": 0}

    def stalling_sleep(dt: float) -> None:
        sleeps["n"] += 1
        stalled.sleep(dt + (0.0355 if sleeps["n"] == 10 else 0.0))

    probe = probe_pacing(100.0, 1.0, clock=stalled, sleep=stalling_sleep)
    assert probe.dropped == 3 and probe.frames == 97
    assert probe.late_max_ms == pytest.approx(5.5)
    with pytest.raises(ValueError, match="positive number of seconds"):
        probe_pacing(100.0, 0.0)


def test_an_interrupt_ends_the_run_as_interrupted_with_everything_recorded(default_scenario):
    s = default_scenario.replace(features="ideal")
    out = io.BytesIO()
    rec = Recorder(out)
    loop = ServoLoop(s, rec)
    compute = loop.law.compute

    def interrupted(obs, t):
        if t >= 4 * s.dt - 1e-9:
            raise KeyboardInterrupt
        return compute(obs, t)

    loop.law.compute = interrupted  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    rec.close()
    messages = _messages(out.getvalue())
    assert _counts(messages)[topics.COMMAND] == 4
    summary = [m for t, _, m in messages if t == topics.SUMMARY][0]
    assert summary["status"] == "interrupted" and summary["frames"] == 4


def test_a_video_played_at_its_frame_rate_skips_the_frames_a_slow_loop_cannot_take(default_scenario, tmp_path):
    """25 fps file (a frame every 40 ms), 100 ms of work per frame on a simulated clock: done with frame 0 at 100 ms,
    the newest frame is 2 (captured at 80 ms), then 5 at 200 ms, 7 at 300 ms...; the skipped frames are decoded,
    dropped and counted; frame 20 is past the end of the 20-frame file."""
    video = tmp_path / "paced.avi"
    _write_servo_video(default_scenario, video, 20)
    fake = FakeClock()
    source = VideoFileSource(video, clock=FrameClock(25.0, True, fake, fake.sleep))
    out = io.BytesIO()
    with Recorder(out) as rec:
        loop = ServoLoop(default_scenario, rec, source=source)
        track = loop.tracker.process
        loop.tracker.process = lambda image: (setattr(fake, "now", fake.now + 0.100), track(image))[1]  # type: ignore
        summary = loop.run()
    source.close()
    processed = [m["frame"] for _, _, m in _messages(out.getvalue(), topics.TIMING)]
    assert processed == [0, 2, 5, 7, 10, 12, 15, 17]  # floor(k * 100 ms * 25 fps) after each frame
    assert summary.status == "end_of_stream" and summary.realtime
    assert summary.dropped_frames == 17 - 7 and summary.frames_captured == 18


def test_sources_name_what_they_cannot_open(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such video file"):
        VideoFileSource(tmp_path / "missing.avi")
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video")
    with pytest.raises(ValueError, match="junk.avi: OpenCV cannot open"):
        VideoFileSource(junk)
    with pytest.raises(ValueError, match="cannot open it"):
        CameraSource(str(tmp_path / "no-such-device"))
    with pytest.raises(ValueError, match="frame rate must be a positive"):
        FrameClock(0.0)
