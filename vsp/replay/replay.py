"""Open-loop replay of a recording: the recorded frames through tracker -> features -> law again.

The frames are fixed (open loop): each recorded frame goes through :meth:`vsp.pipeline.step.ServoStep.process`, the
very code the live loop runs, on a fresh step built from the recording's scenario (the goal is taught again from
the rendered desired view, the pixel-noise generator starts from the scenario's seed), and the velocity it would
send is compared with the recorded one: within a tolerance relative to the run's largest velocity component
(rounding, e.g. another build of the same code), and bit for bit (a separate finding).

What-if replay: the same frames through another configuration (law, interaction matrix, depth, gain, tracker
settings, ``[errors]`` of the controller); the commands it would have sent are written to a new MCAP next to the
recorded messages, on ``/replay/*`` topics.

Frames are read in a background thread while the main thread processes the previous ones (decompression and the
native detector both release the GIL).
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vsp import __version__
from vsp.analysis.recording import (
    MissingChannels,
    ReadReport,
    RecordedFrame,
    RecordingError,
    RecordingHeader,
    iter_frames,
)
from vsp.layout import payloads, topics
from vsp.layout.payloads import CommandRecord, FeaturesRecord
from vsp.pipeline.compose import build_step
from vsp.pipeline.step import ServoStep, StepResult
from vsp.recorder import Recorder
from vsp.recorder.output import check_output
from vsp.replay.whatif import replay_scenario
from vsp.robot.actuation import actuation_matrix
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario
from vsp.source.frame import Frame

log = logging.getLogger(__name__)


#: Default tolerance of the command comparison, relative to the run's largest recorded |v| component: rounding
#: differences (another compiler or BLAS, the same code) are ~1e-15 of it, a real change is far larger.
DEFAULT_TOLERANCE = 1e-12
_COMPONENTS = ("vx", "vy", "vz", "wx", "wy", "wz")


@dataclass
class ReplayResult:
    """What a replay found (``vsp replay --json`` prints :meth:`to_json`).

    Attributes
    ----------
    frames_replayed:
        Frames that went through the pipeline.
    commands_compared:
        Of those, frames whose recorded command was there to compare with.
    identical:
        Every recomputed velocity equals the recorded one bit for bit (and at least one was compared).
    matches:
        Every recomputed velocity is within ``tolerance * velocity_scale`` of the recorded one, component by
        component (and at least one was compared): the replay reproduces the run up to rounding.
    tolerance:
        The comparison's tolerance, relative to ``velocity_scale``.
    velocity_scale:
        The run's largest recorded |v| component (m/s or rad/s as recorded).
    max_diff, max_diff_relative, max_diff_frame, max_diff_component:
        The largest |replayed - recorded| over every frame and component, the same divided by ``velocity_scale``
        (None when the scale is 0), and where it is.
    max_abs_diff:
        Per velocity component (vx, vy, vz, wx, wy, wz), the largest |replayed - recorded|.
    first_differing_frame:
        The first frame whose velocity differs in any bit (None when none does).
    first_frame_beyond_tolerance:
        The first frame whose velocity differs by more than the tolerance (None when none does).
    features_identical, first_features_differing_frame:
        The same comparison for the measured features (indices and pixels).
    goal_identical:
        The desired features taught again equal the recorded ones.
    outcomes:
        How many frames ended with each outcome (``continue``, ``converged``, ...).
    first_stop:
        The first frame at which the replayed configuration would have stopped the robot, and why.
    what_if:
        True when overrides were given.
    """

    recording: str
    law: str
    overrides: dict[str, Any]
    what_if: bool
    frames_replayed: int = 0
    commands_compared: int = 0
    identical: bool = False
    matches: bool = False
    tolerance: float = DEFAULT_TOLERANCE
    velocity_scale: float = 0.0
    max_diff: float = 0.0
    max_diff_relative: float | None = None
    max_diff_frame: int | None = None
    max_diff_component: str | None = None
    max_abs_diff: list[float] = field(default_factory=lambda: [0.0] * 6)
    first_differing_frame: int | None = None
    first_frame_beyond_tolerance: int | None = None
    features_compared: int = 0
    features_identical: bool = True
    first_features_differing_frame: int | None = None
    goal_identical: bool | None = None
    outcomes: dict[str, int] = field(default_factory=dict)
    first_stop: dict[str, Any] | None = None
    complete: bool = False
    read: dict[str, Any] = field(default_factory=dict)
    out: str | None = None
    wall_s: float = 0.0
    frames_per_s: float = 0.0
    realtime_factor: float = 0.0
    recorded_vsp_version: str | None = None
    vsp_version: str = __version__
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> str:
        """The JSON text of :meth:`to_dict` (what ``vsp replay --json`` prints)."""
        return json.dumps(self.to_dict(), allow_nan=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain data, JSON-ready (a non-finite number is None)."""
        d = dict(self.__dict__)
        for k in ("wall_s", "frames_per_s", "realtime_factor", "max_diff"):
            v = d[k]
            d[k] = v if math.isfinite(v) else None
        d["max_abs_diff"] = [v if math.isfinite(v) else None for v in self.max_abs_diff]
        return d


# ----------------------------------------------------------------------------------------------------------------
# Output file


def _open_output(path: Path, force: bool = False) -> Recorder:
    """The what-if file: written by the Recorder like any recording (its library says ``replay``), put in place
    when finished (:mod:`vsp.recorder.output`)."""
    return Recorder(path, library="replay", force=force)


def _write_step(w: Recorder, fr: RecordedFrame, step: StepResult, servo: ServoStep) -> None:
    """The replay's messages of one frame, in the layout the loop records (``docs/recording.md``)."""
    obs, cmd, det = step.observation, step.command, step.detections
    w.write_json(topics.REPLAY_FEATURES, fr.t_ns, payloads.features_payload(
        fr.index, fr.t, obs.indices, det.ids, obs.uv, servo.goal.uv_star, det.path))
    w.write_json(topics.REPLAY_ERROR, fr.t_ns, payloads.error_payload(fr.index, fr.t, cmd.error, step.error_px))
    tracking = cmd.extras.get("tracking")
    if tracking is not None:
        w.write_json(topics.REPLAY_TRACKING, fr.t_ns, payloads.tracking_payload(fr.index, fr.t, tracking))
    w.write_json(topics.REPLAY_COMMAND, fr.t_ns, payloads.command_payload(
        fr.index, fr.t, step.velocity, cmd.status, cmd.condition_number, servo.law.name, step.outcome))


# ----------------------------------------------------------------------------------------------------------------
# Reading ahead


_END = object()


def _prefetch(frames: Iterator[RecordedFrame], depth: int = 8) -> Iterator[RecordedFrame]:
    """``frames`` read by a background thread, ``depth`` frames ahead; its exceptions re-raised here."""
    q: queue.Queue[Any] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for fr in frames:
                while not stop.is_set():
                    try:
                        q.put(fr, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(_END)
        except BaseException as e:  # noqa: BLE001  (handed to the consumer)
            q.put(e)

    thread = threading.Thread(target=work, name="vsp-replay-reader", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                break
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join()


# ----------------------------------------------------------------------------------------------------------------
# Replay


class _GroundTruth:
    """The exact ground-truth pose of each recorded frame of a simulated run.

    The recording holds the true pose as a ``foxglove.FrameTransform`` (a quaternion), which rounds it in the last
    bits. The simulated world is deterministic, so the exact pose is that of a
    :class:`~vsp.robot.simulated.SimulatedRobot` started at the scenario's initial pose and driven by the recorded
    velocities exactly as the live loop drove it (the source lets the robot run up to the frame's time, then the
    command is sent for one period). Each re-simulated pose is checked against the recorded one; past the first
    disagreement (a recording not made by the simulated robot) the recorded poses are used, and a note says so.
    """

    TOLERANCE = 1e-9  # m and rotation-matrix entries: rounding is ~1e-16, a wrong re-simulation is far larger

    def __init__(self, scenario: Scenario, recorded_errors: dict[str, Any] | None = None) -> None:
        self.robot = SimulatedRobot(scenario.pose.initial.cMo)
        e = recorded_errors or {}  # the recorded run's robot errors moved the world, whatever the what-if changes
        self.actuation = actuation_matrix(e.get("robot_rotation_deg", (0.0, 0.0, 0.0)), e.get("robot_scale", 1.0))
        self.dt = scenario.dt
        self.enabled = True
        self.note = ""

    def pose(self, fr: RecordedFrame) -> np.ndarray | None:
        if fr.cMo_true is None or not self.enabled:
            return fr.cMo_true
        self.robot.advance_to(fr.t)
        cMo = self.robot.target_pose()
        gap = float(np.max(np.abs(cMo - fr.cMo_true)))
        if not gap <= self.TOLERANCE:
            self.enabled = False
            self.note = (
                f"frame {fr.index}: the re-simulated ground-truth pose differs from /tf/target by {gap:.3g}; "
                "using the recorded (quaternion-rounded) poses from there on"
            )
            log.info(self.note)
            return fr.cMo_true
        return cMo

    def after(self, fr: RecordedFrame) -> None:
        if self.enabled and fr.command is not None:
            v = CommandRecord.read(fr.command).velocity
            self.robot.send_velocity(v if self.actuation is None else self.actuation @ v, self.dt)


def _bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def compare_commands(
    result: ReplayResult,
    frames: list[int],
    recorded: list[np.ndarray],
    replayed: list[np.ndarray],
    tolerance: float,
) -> None:
    """Fill ``result``'s comparison of the replayed velocities with the recorded ones.

    Two findings: *matches*, every component within ``tolerance * scale`` where ``scale`` is the run's largest
    recorded |v| component (a per-value relative or ulp test fails where a velocity reaches exactly 0, as every
    converging run's does); and *identical*, every component equal bit for bit.

    Parameters
    ----------
    result:
        The replay's result, updated in place.
    frames:
        The frame index of each compared pair.
    recorded, replayed:
        The recorded and the recomputed velocity screws (6 values each), in frame order.
    tolerance:
        Relative to ``scale``.
    """
    result.commands_compared = len(recorded)
    result.tolerance = float(tolerance)
    if not recorded:
        return
    rec = np.asarray(recorded, dtype=np.float64).reshape(-1, 6)
    rep = np.asarray(replayed, dtype=np.float64).reshape(-1, 6)
    diff = np.abs(rep - rec)
    diff[np.isnan(diff) & ~(np.isnan(rep) & np.isnan(rec))] = np.inf  # NaN on one side only: no match
    diff[np.isnan(diff)] = 0.0
    scale = float(np.max(np.abs(rec[np.isfinite(rec)]), initial=0.0))
    bound = tolerance * scale
    result.velocity_scale = scale
    result.max_abs_diff = [float(x) for x in diff.max(axis=0)]
    worst = np.unravel_index(int(np.argmax(diff)), diff.shape)
    result.max_diff = float(diff[worst])
    result.max_diff_relative = result.max_diff / scale if scale > 0 and math.isfinite(result.max_diff) else None
    result.max_diff_frame = frames[int(worst[0])] if result.max_diff > 0 else None
    result.max_diff_component = _COMPONENTS[int(worst[1])] if result.max_diff > 0 else None
    bitwise = [_bits_equal(a, b) for a, b in zip(rec, rep, strict=True)]
    beyond = np.any(diff > bound, axis=1)
    result.first_differing_frame = next((f for f, same in zip(frames, bitwise, strict=True) if not same), None)
    result.first_frame_beyond_tolerance = next((f for f, b in zip(frames, beyond, strict=True) if b), None)
    result.identical = result.first_differing_frame is None
    result.matches = result.first_frame_beyond_tolerance is None


def replay(
    path: str | Path,
    overrides: dict[str, Any] | None = None,
    out: str | Path | None = None,
    prefetch: bool = True,
    goal_image: np.ndarray | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    force: bool = False,
) -> ReplayResult:
    """Replay the recording at ``path`` (see the module doc).

    Parameters
    ----------
    path:
        The recording.
    overrides:
        What-if changes to the recorded scenario (nested dict; see :func:`replay_scenario`).
    out:
        Write a new MCAP here: the recorded messages and the replay's ``/replay/*`` messages.
    prefetch:
        Read frames in a background thread.
    goal_image:
        The desired image to teach the goal from (a recording of a camera or video source: the run was taught
        from an image the recording does not hold); default: the rendered desired view, as simulated runs do.
    tolerance:
        Commands match when every component is within ``tolerance`` times the run's largest recorded |v|
        component (see :func:`compare_commands`).
    force:
        ``out`` may exist (it is replaced when the new file is finished; until then it stays as it was).

    Raises
    ------
    MissingChannels
        The recording has no scenario, no commands, or neither images nor ground-truth poses.
    RecordingError
        Not a recording, or nothing could be read.
    ScenarioError
        A bad override.
    """
    p = Path(path)
    if not (math.isfinite(tolerance) and tolerance >= 0.0):
        raise ValueError(f"tolerance: must be a finite number >= 0, got {tolerance!r}")
    report = ReadReport(str(p), 0)
    header = RecordingHeader()
    overrides = overrides or {}
    writer: Recorder | None = None
    out_path = Path(out) if out is not None else None
    if out_path is not None and out_path.resolve() == p.resolve():
        raise RecordingError(f"{p}: --out must be a new file, not the recording being replayed")
    if out_path is not None:
        check_output(out_path, force=force)  # refused now, before any work
    frames: Iterator[RecordedFrame] = iter_frames(p, report, header, images=True, keep_messages=out is not None)
    if prefetch:
        frames = _prefetch(frames)
    servo: ServoStep | None = None
    truth: _GroundTruth | None = None
    result: ReplayResult | None = None
    recorded_v: list[np.ndarray] = []
    replayed_v: list[np.ndarray] = []
    compared_frames: list[int] = []
    last_t_ns = 0
    start = time.perf_counter()
    try:
        for fr in frames:
            last_t_ns = fr.t_ns
            if servo is None:
                scenario, servo, result = _start(p, header, fr, overrides, goal_image)
                truth = _GroundTruth(scenario, (header.scenario or {}).get("errors"))
                if out_path is not None:
                    writer = _open_output(out_path, force=force)
                    for raw in header.pre_frame_messages:
                        writer.copy(raw)
                    writer.write_json(topics.REPLAY_SCENARIO, 0, payloads.scenario_payload(
                        scenario.to_dict(), __version__, overrides=overrides, replay_of=str(p)))
            assert result is not None and truth is not None
            if writer is not None:
                for raw in fr.messages:
                    writer.copy(raw)
            if fr.features is None and fr.command is None:
                continue  # a frame cut off by the end of the readable data: its image only
            if scenario.features == "rendered" and fr.image is None:
                if report.damages:  # its image was in a damaged chunk: the frame is lost, the others replay
                    continue
                raise RecordingError(f"{p}: frame {fr.index} has no image to replay")
            if scenario.features == "ideal" and fr.cMo_true is None:
                raise RecordingError(f"{p}: frame {fr.index} has no ground-truth pose to replay")
            step = servo.process(Frame(fr.index, fr.t, fr.image, truth.pose(fr)))
            truth.after(fr)
            result.frames_replayed += 1
            result.outcomes[step.outcome] = result.outcomes.get(step.outcome, 0) + 1
            if step.outcome != "continue" and result.first_stop is None:
                result.first_stop = {"frame": fr.index, "outcome": step.outcome, "reason": step.reason}
            if fr.command is not None:
                rv = CommandRecord.read(fr.command).velocity
                recorded_v.append(rv)
                replayed_v.append(np.asarray(step.velocity, dtype=np.float64))
                compared_frames.append(fr.index)
            if fr.features is not None:
                result.features_compared += 1
                f = FeaturesRecord.read(fr.features)
                same = _bits_equal(f.indices.astype(np.float64), step.observation.indices.astype(np.float64)) and (
                    _bits_equal(f.uv, step.observation.uv))
                if not same and result.first_features_differing_frame is None:
                    result.first_features_differing_frame = fr.index
                    result.features_identical = False
                if result.goal_identical is None and "uv_star" in fr.features:
                    result.goal_identical = _bits_equal(f.uv_star, servo.goal.uv_star)
            if writer is not None:
                _write_step(writer, fr, step, servo)
    except BaseException:
        if writer is not None:  # no half-written what-if file is left behind (an existing one stays as it was)
            writer.abort()
        raise
    wall = time.perf_counter() - start
    if result is None:
        if report.lost:
            raise RecordingError(f"no frame could be read: {report.describe()}")
        raise RecordingError(f"{p}: the recording holds no frame")
    if writer is not None:
        for raw in header.post_frame_messages:
            writer.copy(raw)
    compare_commands(result, compared_frames, recorded_v, replayed_v, tolerance)
    result.complete = report.complete
    result.read = report.to_json()
    result.wall_s = wall
    result.frames_per_s = result.frames_replayed / wall if wall > 0 else math.nan
    rate = float((header.scenario or {}).get("camera", {}).get("rate_hz", math.nan))
    result.realtime_factor = result.frames_per_s / rate if rate > 0 else math.nan
    result.recorded_vsp_version = header.vsp_version
    if header.vsp_version is not None and header.vsp_version != __version__:
        result.notes.append(
            f"recorded with vsp {header.vsp_version}, replayed with vsp {__version__}: bit-identity is only "
            "expected with the same build"
        )
    if truth is not None and truth.note:
        result.notes.append(truth.note)
    if report.lost:
        result.notes.append(f"recording incomplete: {report.describe()}")
    if writer is not None:
        summary = {"status": (result.first_stop or {}).get("outcome", "max_iterations"),
                   "iterations": result.frames_replayed, **result.to_dict()}
        writer.write_json(topics.REPLAY_SUMMARY, last_t_ns, summary)
        writer.metadata("replay", {"replay_of": str(p), "overrides": json.dumps(overrides),
                                   "vsp_version": __version__})
        writer.close()
        result.out = str(out_path)
    return result


_SIMULATED_SOURCES = ("RenderedSource", "IdealSource")


def _start(
    p: Path, header: RecordingHeader, first: RecordedFrame, overrides: dict[str, Any],
    goal_image: np.ndarray | None = None,
) -> tuple[Scenario, ServoStep, ReplayResult]:
    """The replay's scenario and step, once the first frame is in (the scenario message comes before it)."""
    missing = []
    if header.scenario is None:
        missing.append(topics.SCENARIO)
    if topics.COMMAND not in header.channels:
        missing.append(topics.COMMAND)
    if header.scenario is not None:
        features = header.scenario.get("features", "rendered")
        if features == "rendered" and topics.IMAGE not in header.channels:
            missing.append(topics.IMAGE)
        if features == "ideal" and topics.TF_TARGET not in header.channels:
            missing.append(topics.TF_TARGET)
    if missing:
        raise MissingChannels(p, missing, header.channels, "replay")
    assert header.scenario is not None
    scenario = replay_scenario(header.scenario, overrides)
    servo = build_step(scenario, goal_image)
    result = ReplayResult(recording=str(p), law=scenario.law, overrides=overrides, what_if=bool(overrides))
    source = header.metadata.get("vsp", {}).get("source")
    if source is not None and source not in _SIMULATED_SOURCES and goal_image is None:
        result.notes.append(
            f"recorded from {source}: the run was taught from a desired image the recording does not hold; the "
            "replay teaches from the rendered desired view (give the image with --goal-image)"
        )
    return scenario, servo, result
