"""The servo loop with the world and the recorder in their own processes: the same recording in batch, two-part
latency, and every failure (a process killed with a real signal, a recorder too slow) ending cleanly and saying so."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from mcap.reader import make_reader

from vsp.cli.bench import bench_scenario
from vsp.pipeline import run_scenario
from vsp.pipeline.processes import ProcessServoLoop, run_in_processes
from vsp.recorder.process import RecorderProcess
from vsp.recorder.validate import scan
from vsp.scenario import Scenario


def _scene(default_scenario: Scenario, rate_hz: float = 30.0) -> Scenario:
    return bench_scenario(default_scenario, 320, 240, rate_hz, None)


def _messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((m.log_time, m.data))
    return out


def _valid(path: Path) -> bool:
    report = scan(path)
    return report.finished and not report.problems


def _at_frame(loop: ProcessServoLoop, n: int, action: Callable[[], None]) -> None:
    """Do ``action`` once, when the loop is about to process its ``n``-th frame."""
    process, seen = loop.process, []

    def wrapped(frame: Any) -> Any:
        seen.append(frame.index)
        if len(seen) == n:
            action()
        return process(frame)

    loop.process = wrapped  # type: ignore[method-assign]


def test_batch_with_the_world_and_the_recorder_in_processes_records_the_same_messages(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    s = _scene(default_scenario, 240.0).replace(max_iterations=40)
    a = run_in_processes(s, tmp_path / "processes.mcap", supersample=2)
    b = run_scenario(s, tmp_path / "one.mcap", supersample=2)
    assert (a.status, a.iterations, a.final_error_px) == (b.status, b.iterations, b.final_error_px)
    ma, mb = _messages(tmp_path / "processes.mcap"), _messages(tmp_path / "one.mcap")
    assert sorted(ma) == sorted(mb)
    for topic in ma:
        if topic not in ("/vsp/timing", "/vsp/summary"):  # timings differ from run to run
            assert ma[topic] == mb[topic], topic
    assert len(ma["/camera/image"]) == 40


def test_a_paced_run_in_processes_reports_the_world_and_the_controller_latency(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "paced.mcap"
    summary = run_in_processes(_scene(default_scenario), out, realtime=True, supersample=2, max_duration_s=1.0)
    assert summary.status == "max_duration" and summary.realtime
    assert summary.frames > 5 and summary.frames + summary.dropped_frames == summary.frames_captured
    world, controller = summary.latency_world_ms, summary.latency_controller_ms
    assert world["p50"] is not None and controller["p50"] is not None
    assert 0.0 <= world["p50"] <= summary.latency_ms["max"] and 0.0 <= controller["p50"] <= summary.latency_ms["max"]
    # Per frame the parts add up to the total: so do their means.
    timing = [__import__("json").loads(d) for _, d in _messages(out)["/vsp/timing"]]
    total_mean = float(np.mean([t["latency_ms"] for t in timing]))
    assert world["mean"] + controller["mean"] == pytest.approx(total_mean, rel=1e-6, abs=1e-6)
    assert summary.world is not None and summary.world["process"] and summary.world["watchdog_periods"] == 3
    # Frame 0 was answered before the world's clock started, and the summary says how long that took.
    assert 0.0 < summary.world["acquisition_ms"] < 1e3
    assert _valid(out)


def test_the_controller_stops_the_robot_and_says_so_when_the_world_is_killed(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "world_killed.mcap"
    loop = ProcessServoLoop(_scene(default_scenario), out, realtime=True, supersample=2, max_duration_s=20.0)
    assert loop.world is not None
    pid = loop.world.process.pid
    assert pid is not None
    _at_frame(loop, 10, lambda: os.kill(pid, signal.SIGKILL))
    summary = loop.run()
    assert summary.status == "world_failed"
    assert "SIGKILL" in summary.reason and "robot was stopped" in summary.reason
    assert 9 <= summary.frames <= 11
    assert _valid(out)  # the recorder was not affected
    assert len(_messages(out)["/camera/image"]) == summary.frames


def test_a_controller_too_slow_to_acquire_the_target_ends_the_run_saying_so(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "never_acquired.mcap"
    loop = ProcessServoLoop(_scene(default_scenario), out, realtime=True, supersample=2, max_duration_s=20.0,
                            acquire_timeout_s=0.3)
    _at_frame(loop, 1, lambda: time.sleep(1.0))  # frame 0 answered after 1 s: the world gave up at 0.3 s
    summary = loop.run()
    assert summary.status == "world_failed"
    assert "no command answered the acquisition frame (frame 0) within 0.3 s" in summary.reason
    assert summary.frames == 1 and summary.dropped_frames == 0
    assert _valid(out)


def test_the_controller_stops_the_robot_and_says_so_when_the_recorder_is_killed(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    loop = ProcessServoLoop(_scene(default_scenario), tmp_path / "x.mcap", realtime=True, supersample=2,
                            max_duration_s=20.0)
    assert loop.recorder_process is not None and loop.world is not None
    pid = loop.recorder_process.process.pid
    assert pid is not None
    _at_frame(loop, 10, lambda: os.kill(pid, signal.SIGKILL))
    world = loop.world
    seen: dict[str, Any] = {}
    stop = world.stop

    def stop_and_look() -> None:
        seen["command"] = world.mailbox.command()
        stop()
        seen["state"] = world.mailbox.state()
        seen["exit"] = world.process.exitcode

    world.stop = stop_and_look  # type: ignore[method-assign]
    summary = loop.run()
    assert summary.status == "recorder_failed"
    assert "SIGKILL" in summary.reason and "robot was stopped" in summary.reason
    assert summary.frames <= 12
    assert seen["command"].stop  # the controller told the robot to stop...
    assert np.all(seen["state"].velocity_now == 0.0) and seen["exit"] == 0  # ...and the world did, and ended


def _controller_that_dies(scenario: Scenario, out: str, frames: int, pids: "mp.Queue[int]") -> None:
    """A controller process that SIGKILLs itself as it is about to process frame ``frames`` + 1."""
    loop = ProcessServoLoop(scenario, out, realtime=True, supersample=2, max_duration_s=30.0)
    assert loop.recorder_process is not None and loop.world is not None
    pids.put(loop.recorder_process.process.pid or 0)
    pids.put(loop.world.process.pid or 0)
    _at_frame(loop, frames + 1, lambda: os.kill(os.getpid(), signal.SIGKILL))
    loop.run()


def test_the_recorder_closes_a_valid_file_with_every_frame_it_received_when_the_controller_is_killed(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "controller_killed.mcap"
    ctx = mp.get_context("spawn")
    pids: mp.Queue[int] = ctx.Queue()
    controller = ctx.Process(target=_controller_that_dies, args=(_scene(default_scenario), str(out), 12, pids))
    controller.start()
    recorder_pid, world_pid = pids.get(timeout=120), pids.get(timeout=10)
    controller.join(120)
    assert controller.exitcode == -signal.SIGKILL
    deadline = time.perf_counter() + 30
    while any(_alive(p) for p in (recorder_pid, world_pid)) and time.perf_counter() < deadline:
        time.sleep(0.05)
    assert not _alive(recorder_pid) and not _alive(world_pid)  # both noticed and ended on their own
    assert _valid(out)
    messages = _messages(out)
    assert len(messages["/camera/image"]) == 12 and len(messages["/vsp/command"]) == 12
    summary = __import__("json").loads(messages["/vsp/summary"][0][1])  # the recorder wrote what it knows
    assert summary["status"] == "controller_lost" and summary["frames"] == 12


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (not reaped yet: its parent was the killed controller) counts as ended
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def slow_sink(scenario: dict[str, Any] | None) -> Callable[[str, str, str, bytes, int], None]:
    """A live-view tap that takes 60 ms per image (loaded into the recorder process by name)."""

    def sink(topic: str, schema: str, encoding: str, data: bytes, log_time: int) -> None:
        if topic == "/camera/image":
            time.sleep(0.06)

    return sink


def test_the_recorder_process_has_loaded_the_native_module_before_it_says_ready(tmp_path: Path) -> None:
    import vsp._core

    rp = RecorderProcess(tmp_path / "warm.mcap", {})
    try:
        rp.wait_ready()
        # Its first frame's pose estimate (vpPose) then costs what any frame's does: the module's load (about 0.24 s
        # of CPU) is not made after a paced run's clock started.
        assert Path(vsp._core.__file__).name in Path(f"/proc/{rp.process.pid}/maps").read_text()
    finally:
        rp.close()


def test_a_slow_recorder_never_delays_the_controller_in_a_paced_run(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "slow.mcap"
    summary = run_in_processes(
        _scene(default_scenario, 60.0), out, realtime=True, supersample=2, max_duration_s=1.0,
        sinks=(f"{__name__}:slow_sink",),
    )
    assert summary.status == "max_duration"
    assert summary.recorder is not None
    assert summary.frames >= 25  # the controller went on at its own rate...
    assert summary.recorder["max_lag_ms"] > 200  # ...while the recorder fell far behind (60 ms a frame)...
    # ...and the controller never waited for it: handing a frame over stays far below the recorder's 60 ms a frame
    # (a loaded machine may preempt a few hand-overs: the median and the p99 say it)
    record = summary.stages_ms["record"]
    assert record["p50"] is not None and record["p50"] < 1.0
    assert record["p99"] is not None and record["p99"] < 20.0
    assert summary.recorder["blocked_count"] == 0
    assert _valid(out)
    assert len(_messages(out)["/camera/image"]) == summary.frames  # and every frame is in the file


def test_a_paced_run_ends_with_a_clear_error_and_a_valid_file_when_the_recorder_falls_a_queue_behind(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "behind.mcap"
    summary = run_in_processes(
        _scene(default_scenario, 60.0), out, realtime=True, supersample=2, max_duration_s=10.0, queue_frames=4,
        sinks=(f"{__name__}:slow_sink",),
    )
    assert summary.status == "recorder_behind"
    assert "4 frames behind" in summary.reason
    assert _valid(out)
    messages = _messages(out)
    assert len(messages["/camera/image"]) == summary.frames  # every frame processed is recorded
    assert "/vsp/summary" in messages


def test_annotations_with_their_constant_parts_encoded_once_are_the_bytes_protobuf_writes() -> None:
    import io

    from vsp.layout import foxglove
    from vsp.recorder import Recorder

    rec = Recorder(io.BytesIO())
    written: list[bytes] = []
    rec.sinks.append(lambda topic, schema, encoding, data, t: written.append(data))
    rng = np.random.default_rng(3)
    desired = rng.uniform(0, 640, (8, 2))
    planned = [rng.uniform(0, 600, (50, 2)) for _ in range(4)]
    for t_ns in (0, 1, 999_999_999, 12_345_678_901_234):
        measured = rng.uniform(0, 640, (8, 2))
        for args in ((measured, desired, planned), (measured, desired, None), (None, desired, None),
                     (measured, None, None), (np.zeros((0, 2)), desired, planned)):
            rec.annotations(t_ns, *args)
            assert written[-1] == foxglove.annotations_message(t_ns, *args).SerializeToString()
    assert rec.schema_of("/camera/annotations") == ("foxglove.ImageAnnotations", "protobuf")


def test_vsp_run_realtime_stops_on_sigint_with_a_valid_recording_and_no_process_left(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    out = tmp_path / "rt.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vsp", "run", "default", "--realtime", "--out", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 120
    while not (out.exists() and out.stat().st_size > 100_000):
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, "vsp run --realtime wrote nothing in 120 s"
        time.sleep(0.05)
    children = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
    assert len(children) >= 2  # the world and the recorder (and the multiprocessing tracker, if any)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["status"] == "interrupted" and summary["iterations"] > 3
    assert "Traceback" not in stderr
    assert _valid(out)
    assert len(_messages(out)["/camera/image"]) == summary["iterations"]
    assert not [c for c in children if _alive(c)]


def test_frames_of_another_source_reach_the_recorder_process_through_its_recording_ring(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    import cv2

    from vsp.layout.foxglove import decode_image
    from vsp.source.synthetic import SyntheticCamera
    from vsp.source.video import ImageFolderSource

    s = _scene(default_scenario).replace(max_iterations=6)
    camera = SyntheticCamera(s.camera.intrinsics, s.target.model, supersample=1)
    folder = tmp_path / "frames"
    folder.mkdir()
    images = [camera.render(s.pose.initial.cMo) for _ in range(6)]
    for k, image in enumerate(images):
        image[0, k] = 7  # each frame its own
        cv2.imwrite(str(folder / f"{k:03d}.png"), image)
    out = tmp_path / "folder.mcap"
    source = ImageFolderSource(folder, rate_hz=30.0, size=(s.camera.width, s.camera.height))
    summary = run_in_processes(s, out, source=source, queue_frames=2)  # 5 ring slots for 6 frames: slots reused
    source.close()
    assert summary.frames == 6 and summary.source == "ImageFolderSource"
    assert _valid(out)
    recorded = [decode_image(d) for _, d in _messages(out)["/camera/image"]]
    assert len(recorded) == 6 and all(np.array_equal(a, b) for a, b in zip(recorded, images, strict=True))


def test_the_features_message_with_its_desired_points_encoded_once_is_the_same_text() -> None:
    import json

    from vsp.layout import payloads

    rng = np.random.default_rng(5)
    uv_star = rng.uniform(0, 640, (8, 2))
    for n in (0, 4, 8):
        indices = np.arange(n, dtype=np.int64)
        uv = rng.uniform(0, 640, (n, 2))
        for path in ("tracked", 'a "quoted" path'):
            whole = payloads.features_payload(7, 0.25, indices, np.array([0, 3]), uv, uv_star, path)
            text = payloads.features_json(7, 0.25, indices, np.array([0, 3]), uv,
                                          payloads.compact_json(uv_star.tolist()), path)
            assert text == json.dumps(whole, allow_nan=False, separators=(",", ":"))


def test_a_paced_ideal_feature_run_in_processes_records_every_topic(default_scenario: Scenario, tmp_path: Path) -> None:
    out = tmp_path / "ideal.mcap"
    s = _scene(default_scenario).replace(features="ideal")
    summary = run_in_processes(s, out, realtime=True, max_duration_s=0.5)
    assert summary.status == "max_duration" and summary.frames > 3
    assert _valid(out)
    messages = _messages(out)
    assert "/camera/image" not in messages
    assert len(messages["/tf/camera"]) == len(messages["/tf/target"]) == summary.frames


def test_in_batch_the_controller_waits_for_a_recorder_a_queue_behind_and_loses_no_frame(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "batch_wait.mcap"
    s = _scene(default_scenario, 240.0).replace(max_iterations=15)
    summary = run_in_processes(s, out, supersample=2, queue_frames=2, sinks=(f"{__name__}:slow_sink",))
    assert summary.status == "max_iterations" and summary.frames == 15
    assert summary.recorder is not None
    assert summary.recorder["blocked_count"] > 0 and summary.recorder["blocked_ms"] > 100  # it waited...
    assert summary.recorder["max_queue_frames"] <= 2
    assert _valid(out) and len(_messages(out)["/camera/image"]) == 15  # ...and lost nothing


def test_a_frame_record_crosses_the_pipe_unchanged() -> None:
    """A frame's record, pickled compactly for the recorder process, reads back field for field: every array with
    its dtype, shape and values (and writable), the rest as it was."""
    import dataclasses
    import pickle

    from vsp.recorder.frame_record import FrameRecord

    rng = np.random.default_rng(0)
    record = FrameRecord(
        t_ns=123, frame=7, t=0.25, wMc=rng.normal(size=(4, 4)), cMo_true=None,
        indices=np.array([0, 1, 3], dtype=np.int64), uv=rng.normal(size=(3, 2)), tag_ids=[0],
        tracker_path="roi", error=rng.normal(size=6), velocity=rng.normal(size=6), status="ok",
        condition_number=12.5, error_px=0.75, outcome="continue", plan=None, tracking={"s": [1.0, 2.0]},
        timing={"stages_ms": {"detect": 0.4}, "latency_ms": 1.5}, planned=[rng.normal(size=(5, 2))],
        planned_changed=True,
    )
    back = pickle.loads(pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL))
    for f in dataclasses.fields(FrameRecord):
        a, b = getattr(record, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            assert b.dtype == a.dtype and b.shape == a.shape and b.flags.writeable, f.name
            np.testing.assert_array_equal(b, a)
        elif f.name == "planned":
            np.testing.assert_array_equal(b[0], a[0])
        else:
            assert b == a, f.name


class _UnpluggedCamera:
    """A frame source whose first grab fails (the camera unplugged before the run's first frame)."""

    rate_hz = 30.0
    live = False
    simulated = False

    def grab(self) -> Any:
        raise RuntimeError("camera unplugged")

    def close(self) -> None:
        pass


def test_a_batch_run_failing_before_its_first_frame_leaves_no_file_and_an_existing_one_as_it_was(tmp_path) -> None:
    """Batch records through the recorder process; a run whose first grab raises re-raises it and keeps nothing:
    no file (nor a temporary one) is left, and with --force an existing file is untouched."""
    from vsp.scenario import load_scenario
    from vsp.scenarios import resolve

    s = load_scenario(resolve("default")).replace(max_iterations=5)
    out = tmp_path / "r.mcap"
    with pytest.raises(RuntimeError, match="camera unplugged"):
        run_scenario(s, out, source=_UnpluggedCamera())
    assert list(tmp_path.iterdir()) == []
    out.write_bytes(b"an earlier recording")
    with pytest.raises(RuntimeError, match="camera unplugged"):
        run_scenario(s, out, source=_UnpluggedCamera(), force=True)
    assert list(tmp_path.iterdir()) == [out] and out.read_bytes() == b"an earlier recording"


def test_a_batch_run_hands_its_frames_over_a_few_at_a_time_and_records_every_one_in_order(
    default_scenario: Scenario, tmp_path: Path
) -> None:
    """Batch hands the recorder process 8 frames per message: a run of 21 frames (not a multiple of 8) records all
    21, in order, each with its image, and the summary after them."""
    from vsp.pipeline.processes import BATCH_FRAMES_PER_SEND

    assert BATCH_FRAMES_PER_SEND > 1
    out = tmp_path / "batched.mcap"
    summary = run_scenario(default_scenario.replace(max_iterations=21), out, supersample=2)
    assert summary.status == "max_iterations" and summary.recorder is not None and summary.recorder["frames"] == 21
    msgs = _messages(out)
    assert len(msgs["/camera/image"]) == 21
    frames = [json.loads(data)["frame"] for _, data in msgs["/vsp/timing"]]
    assert frames == list(range(21))
    assert len(msgs["/vsp/summary"]) == 1
