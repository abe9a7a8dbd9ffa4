"""The servo loop: frame -> tracker -> features -> law -> robot, once per frame, recorded to MCAP.

:meth:`ServoLoop.process` is one frame's work (tracker, features, law; no clock, no robot, no recorder), reused by
offline replay. :meth:`ServoLoop.run` drives it: it takes the newest frame from the source (paced by the wall clock
at the camera rate in real time, as fast as possible in batch), processes it, sends the velocity to the robot and
hands the frame's messages to the recording thread. Frames the source captured while the loop was busy are counted
as dropped (the frame index says how many), per-stage times and the capture-to-command latency are measured.

The loop ends when the feature error is below ``tolerance_px`` ("converged"), at ``max_iterations``, when the
target is lost ("target_lost"), when the law refuses to move ("singular"), the target gets too far ("diverged"),
the source ends ("end_of_stream"), ``max_duration_s`` of frames have been taken ("max_duration"), or on an
exception ("error", "interrupted"; re-raised). On every ending the robot is stopped, what is queued is written and
the summary goes into the recording.
"""

from __future__ import annotations

import gc
import json
import logging
import math
import platform
import sys
import time
from array import array
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vsp import __version__
from vsp._core import estimate_pose
from vsp.camera import CameraIntrinsics
from vsp.control.base import Command, ControlLaw, Goal, desired_depth_estimates, make_law
from vsp.features.observation import Observation
from vsp.features.points import project_points
from vsp.geometry import pose_error
from vsp.recorder import Recorder, topics
from vsp.recorder.frame_record import FrameRecord, FrameWriter, RunConstants
from vsp.recorder.writer import BackgroundWriter, RecorderError, WriterStats
from vsp.robot.base import Robot
from vsp.robot.null import NullRobot
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario
from vsp.source.base import FrameClock, FrameSource
from vsp.source.frame import Frame
from vsp.source.occlusion import Occlusion
from vsp.source.simulated import IdealSource, RenderedSource
from vsp.source.synthetic import SyntheticCamera
from vsp.tracker.apriltag import Detections, TagTracker
from vsp.tracker.ideal import IdealTracker

log = logging.getLogger(__name__)


@dataclass
class RunSummary:
    """What ``vsp run --json`` prints (and what the recording's ``/vsp/summary`` holds).

    Real-time fields: ``realtime`` (paced by the wall clock) and ``target_rate_hz``; ``achieved_rate_hz`` (processed
    frames per second between the first and the last command); ``frames`` processed and ``frames_captured`` by the
    source (``dropped_frames`` = captured but not processed: the loop was still busy when a newer one came);
    ``latency_ms`` (frame capture to command: p50, p99, max) and its two parts, ``latency_world_ms`` (capture to
    the frame being available to the controller: the camera's own delay, the rendering in simulation; p50, p99, max,
    mean) and ``latency_controller_ms`` (available to command); ``stages_ms`` (per stage: p50, p99, max, mean);
    ``recorder`` (how the writer thread kept up, see :class:`~vsp.recorder.writer.WriterStats`). ``lost_frames``:
    frames processed with the target lost (zero velocity sent, see ``occlusion.lost_timeout_s``).
    """

    status: str
    iterations: int
    final_error_px: float
    final_translation_error_m: float
    final_rotation_error_deg: float
    min_border_margin_px: float
    camera_path_length_m: float
    max_target_distance_m: float
    min_target_distance_m: float
    loop_rate_hz: float
    recording: str | None
    law: str
    scenario: str
    condition_number_min: float | None = None
    condition_number_max: float | None = None
    frames: int = 0
    reason: str = ""
    source: str = "simulated"
    realtime: bool = False
    target_rate_hz: float = math.nan
    achieved_rate_hz: float = math.nan
    frames_captured: int = 0
    dropped_frames: int = 0
    lost_frames: int = 0
    latency_ms: dict[str, float | None] = field(default_factory=dict)
    latency_world_ms: dict[str, float | None] = field(default_factory=dict)
    latency_controller_ms: dict[str, float | None] = field(default_factory=dict)
    stages_ms: dict[str, dict[str, float | None]] = field(default_factory=dict)
    recorder: dict[str, Any] | None = None
    world: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        return _finite_or_none(asdict(self))


def _finite_or_none(x: Any) -> Any:
    """JSON-ready copy: non-finite floats become None (JSON has no nan/inf)."""
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def percentiles(values: Sequence[float]) -> dict[str, float | None]:
    """p50, p99, max and mean of ``values`` (None when empty)."""
    if not values:
        return {"p50": None, "p99": None, "max": None, "mean": None}
    a = np.asarray(values, dtype=float)
    p50, p99 = np.percentile(a, [50.0, 99.0])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max()), "mean": float(a.mean())}


STAGES = ("acquire", "detect", "features", "law", "robot", "record")
_LOOP_SWITCH_INTERVAL_S = 5e-4


class TargetLost(ValueError):
    """The desired image shows no usable target (a scenario problem: the message says what the view shows)."""


class StopRequest:
    """Asks a running :class:`ServoLoop` to stop before its next frame, with status ``"interrupted"``.

    Safe to call from a signal handler or another thread: :meth:`request` only sets an attribute, which the loop
    reads once per frame. The first reason given is kept.
    """

    def __init__(self) -> None:
        self.reason: str | None = None

    def request(self, reason: str) -> None:
        """Stop before the next frame because of ``reason`` (e.g. ``"SIGTERM"``)."""
        if self.reason is None:
            self.reason = reason

    @property
    def requested(self) -> bool:
        return self.reason is not None


def _nan_to_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass
class _Stats:
    min_margin: float = math.inf
    max_dist: float = -math.inf
    min_dist: float = math.inf
    cond_min: float = math.inf
    cond_max: float = -math.inf
    last_error_px: float = math.nan


@dataclass
class StepResult:
    """What :meth:`ServoLoop.process` made of one frame.

    Attributes
    ----------
    frame:
        The frame processed.
    detections:
        The tracker's output.
    observation:
        The measured features (with the scenario's pixel noise) as the controller sees them.
    command:
        The law's output (its velocity may be non-zero even when ``velocity`` is zero, e.g. converged).
    velocity:
        (6,) the screw to send to the robot: the law's velocity, or zero when converged, lost or refused.
    error_px:
        Max over measured features of |uv - uv*| (pixels); nan when nothing was measured.
    outcome:
        ``"continue"``, ``"converged"``, ``"target_lost"``, or the law's non-ok status (e.g. ``"singular"``).
    reason:
        Why the run ends, when it does.
    timings_ms:
        Wall-clock milliseconds of the ``detect``, ``features`` and ``law`` stages (informational only).
    target_lost:
        Fewer than 4 target points were measured (or, ideal features with ``out_of_view = "stop"``, a tag left the
        image): the velocity is zero; the run goes on (outcome ``"continue"``) while the target has been lost for
        less than ``occlusion.lost_timeout_s``, and ends with ``"target_lost"`` after.
    """

    frame: Frame
    detections: Detections
    observation: Observation
    command: Command
    velocity: np.ndarray
    error_px: float
    outcome: str
    reason: str = ""
    timings_ms: dict[str, float] = field(default_factory=dict)
    target_lost: bool = False

    @property
    def done(self) -> bool:
        """True when the run ends at this frame."""
        return self.outcome != "continue"


class ServoLoop:
    """One servo run of a :class:`Scenario`.

    Parameters
    ----------
    scenario:
        The validated scenario.
    recorder:
        Where frames and commands go (None: not recorded). The loop writes to it from its recording thread while
        :meth:`run` runs; the caller closes it.
    source:
        Where frames come from (:class:`~vsp.source.base.FrameSource`); default: the synthetic camera (or the ideal
        projection) looking through the simulated robot, paced by ``realtime``.
    robot:
        Where commands go (:class:`~vsp.robot.base.Robot`); default: the simulated robot with the default source,
        a :class:`~vsp.robot.null.NullRobot` with a given source.
    realtime:
        Pace the default source by the wall clock at ``camera.rate_hz`` (newest frame wins, drops counted);
        False: batch, every frame in turn as fast as the loop runs (deterministic).
    max_duration_s:
        Stop before the first frame captured at or after this time (s of frame time).
    goal_image:
        Teach the desired features from this grey image instead of rendering the scenario's desired pose.
    supersample:
        Samples per pixel and axis of the synthetic camera (4: corner-accurate; 1-2: faster rendering).
    queue_frames, queue_bytes:
        Bounds of the recording queue.
    clock:
        The pacing clock of the default source (default: the wall clock, ``FrameClock(camera.rate_hz, realtime)``);
        the loop measures latency and stage times on the same clock.
    stop_request:
        When its :meth:`StopRequest.request` is called (e.g. by a signal handler), the loop ends before its next
        frame with status ``"interrupted"``, finishing the run as on any other ending (robot stopped, everything
        processed so far recorded, the summary written).
    """

    def __init__(
        self,
        scenario: Scenario,
        recorder: Recorder | None = None,
        *,
        source: FrameSource | None = None,
        robot: Robot | None = None,
        realtime: bool = False,
        max_duration_s: float | None = None,
        goal_image: np.ndarray | None = None,
        supersample: int = 4,
        queue_frames: int = 256,
        queue_bytes: int = 256 << 20,
        clock: FrameClock | None = None,
        stop_request: StopRequest | None = None,
    ) -> None:
        self.scenario = scenario
        self.recorder = recorder
        self.realtime = bool(realtime)
        if max_duration_s is not None and not max_duration_s > 0:
            raise ValueError(f"max_duration_s must be > 0 s, got {max_duration_s!r}")
        self.max_duration_s = max_duration_s
        self.queue_frames = int(queue_frames)
        self.queue_bytes = int(queue_bytes)
        self.true_intrinsics: CameraIntrinsics = scenario.camera.intrinsics
        self.intrinsics: CameraIntrinsics = self.true_intrinsics.scaled(scenario.errors.intrinsics_factor)
        self.target = scenario.target.model
        self.cdMo_true = scenario.pose.desired.cMo
        self._noise_rng = np.random.default_rng(scenario.errors.seed)
        self._camera: SyntheticCamera | None = None
        if scenario.features == "rendered":
            self._camera = SyntheticCamera(
                self.true_intrinsics,
                self.target,
                supersample=supersample,
                image_noise_std=scenario.errors.image_noise_std,
                blur_sigma=scenario.errors.blur_sigma,
                seed=scenario.errors.seed + 1,
            )
            tr = scenario.tracker
            self.tracker: TagTracker | IdealTracker = TagTracker(
                scenario.target.family, tr.quad_decimate, tr.quad_sigma, tr.threads, tr.refine_edges,
                tr.decode_sharpening,
            )
        else:
            if source is not None and not getattr(source, "simulated", False):
                raise ValueError('features = "ideal" needs the simulated source (it projects the true pose)')
            self.tracker = IdealTracker(
                self.true_intrinsics, self.target, keep_out_of_view=scenario.out_of_view == "continue"
            )
        self._owns_source = source is None
        if source is None:
            if robot is not None and not isinstance(robot, SimulatedRobot):
                raise ValueError("the simulated camera needs the simulated robot; give a frame source with a robot")
            self.robot: Robot = robot if robot is not None else SimulatedRobot(scenario.pose.initial.cMo)
            if clock is None:
                clock = FrameClock(scenario.camera.rate_hz, realtime=self.realtime)
            elif clock.realtime != self.realtime:
                raise ValueError("the pacing clock and realtime disagree")
            if self._camera is not None:
                self.source: FrameSource = RenderedSource(self.robot, self._camera, scenario.camera.rate_hz, clock)
            else:
                self.source = IdealSource(self.robot, scenario.camera.rate_hz, clock)
        else:
            self.source = source
            self.robot = robot if robot is not None else NullRobot()
            clock = clock if clock is not None else getattr(source, "clock", None)
        # The loop reads the same clock as the pacing (a simulated clock in tests), for latency and stage times.
        self._now = clock.clock if clock is not None else time.perf_counter
        self.paced = (
            self.realtime or bool(getattr(self.source, "live", False)) or (clock is not None and clock.realtime)
        )
        self._goal_image = goal_image
        self.stop_request = stop_request
        self.goal = self._teach_goal()
        self.law: ControlLaw = make_law(scenario, self.goal)
        self.stats = _Stats()
        self._plan_recorded = False  # law "planned": its plan goes into the recording once
        self._planned_key: object = None  # the plan whose image paths were last handed to the recorder
        self._frame_writer: FrameWriter | None = None
        occlusion = Occlusion(scenario.occlusion)
        self._occlusion: Occlusion | None = None if occlusion.empty else occlusion
        self._lost_since: float | None = None  # frame time of the first frame of the current loss of the target

    # -- set-up ----------------------------------------------------------------------------------------------------
    def _teach_goal(self) -> Goal:
        """Desired features taught from the desired view (teach by showing), and the desired pose estimated from
        them with the controller's intrinsics."""
        cdMo = self.cdMo_true
        if self._goal_image is not None:
            detections = self.tracker.process(np.ascontiguousarray(self._goal_image))  # type: ignore[arg-type]
            self.tracker.reset()
        elif self._camera is not None:
            frame = Frame(-1, 0.0, self._camera.render(cdMo), cdMo)
            detections = self.tracker.process(frame.image)  # type: ignore[arg-type]
            self.tracker.reset()
        else:
            detections = self.tracker.process(Frame(-1, 0.0, None, cdMo))  # type: ignore[arg-type]
        indices, uv = detections.model_points(self.target)
        if len(indices) != len(self.target.points):
            seen = sorted({int(i) for i in detections.ids} & set(self.target.ids))
            raise TargetLost(
                f"the desired view shows {len(seen)} of the target's {len(self.target.tags)} tags "
                f"(seen: {seen or 'none'}){self._desired_view_hint()}"
            )
        cam = self.intrinsics
        cdMo_est, _ = estimate_pose(self.target.points, uv, cam.px, cam.py, cam.u0, cam.v0)
        Z_star, d_star = desired_depth_estimates(self.cdMo_true, self.target, self.scenario.errors.depth_factor)
        return Goal(
            uv_star=uv, cdMo=cdMo_est, intrinsics=cam, target=self.target, Z_star_estimate=Z_star,
            d_star_estimate=d_star, cdMo_true=self.cdMo_true,
        )

    def _desired_view_hint(self) -> str:
        """Why a desired view may show too little: the smallest tag's side in pixels at the desired pose."""
        if self._goal_image is not None:
            return " in the goal image"
        xy, Z = project_points(self.cdMo_true, self.target.points)
        if not np.all(Z > 0):
            return ""
        uv = self.true_intrinsics.to_pixels(xy).reshape(-1, 4, 2)
        side = float(np.min(np.linalg.norm(uv - np.roll(uv, 1, axis=1), axis=2)))
        return f"; the smallest tag is {side:.3g} px wide at pose.desired (the detector needs about 10 px or more)"

    # -- one frame -------------------------------------------------------------------------------------------------
    def process(self, frame: Frame) -> StepResult:
        """Run tracker -> features -> law on one frame and decide what to send; the reusable core of the loop.

        Contract
        --------
        - Input: one :class:`Frame` (an image, or none in ideal-feature mode, in which case ``frame.cMo_true`` is
          required). ``frame.t`` is the time the law sees.
        - Output: a :class:`StepResult` with the detections, the observation, the law's command, the velocity to
          send (zero when converged, when the target is lost or the law refuses), the max pixel error, the outcome
          and the per-stage timings.
        - Nothing here reads the wall clock for a decision, touches the robot, the source or the recorder: the
          result depends only on the frame and on the loop's state (tracker state, law state, the seeded pixel-noise
          generator), so re-running ``process`` on a fresh :class:`ServoLoop` of the same scenario over the recorded
          frames reproduces the recorded commands bit for bit. ``timings_ms`` is the only wall-clock output and is
          informational.
        - Statistics kept by the loop (error, condition-number range) are updated; the ground-truth statistics are
          not (the caller owns them, see :meth:`run`).
        """
        s = self.scenario
        t1 = time.perf_counter()
        occlusion = self._occlusion
        left_view = False
        if frame.image is not None:
            if occlusion is not None:
                frame = occlusion.apply(frame)  # the tracker (and the recording) see the occluded frame
            detections = self.tracker.process(frame.image)  # type: ignore[arg-type]
        else:
            detections = self.tracker.process(frame)  # type: ignore[arg-type]
            # out_of_view = "stop": a tag that left the image (not one hidden by an occluder) stops the servo.
            if s.out_of_view == "stop":
                left_view = len(detections.model_points(self.target)[0]) < len(self.target.points)
            if occlusion is not None and occlusion.active(frame.t):
                keep = occlusion.visible(detections.corners, frame.t)
                detections = Detections(detections.ids[keep], detections.corners[keep], detections.path)
        t2 = time.perf_counter()
        indices, uv = detections.model_points(self.target)
        if s.errors.pixel_noise_std > 0 and len(uv):
            uv = uv + self._noise_rng.normal(0.0, s.errors.pixel_noise_std, uv.shape)
        finite = np.all(np.isfinite(uv), axis=1)
        if not np.all(finite):  # a point measured at nan/inf (a foreign tracker) is not measured
            indices, uv = indices[finite], uv[finite]
        obs = Observation(indices, uv, self.intrinsics, self.target, cMo_true=frame.cMo_true)
        t3 = time.perf_counter()
        lost = len(obs.indices) < 4 or left_view
        if lost:
            cmd = Command.stop(np.zeros(0), "target_lost")
        else:
            cmd = self._compute(obs, frame.t)
        t4 = time.perf_counter()
        error_px = self._error_px(obs)
        self.stats.last_error_px = error_px
        if not math.isnan(cmd.condition_number):  # +inf (an exactly singular matrix) belongs to the range
            self.stats.cond_min = min(self.stats.cond_min, cmd.condition_number)
            self.stats.cond_max = max(self.stats.cond_max, cmd.condition_number)
        converged = not lost and obs.complete and error_px < s.tolerance_px
        if not lost:
            self._lost_since = None  # re-acquired: servoing resumes
        velocity = np.zeros(6) if (converged or cmd.status != "ok") else cmd.velocity
        if lost:
            # Zero velocity from this very frame; the run ends once the target has been lost for lost_timeout_s.
            if self._lost_since is None:
                self._lost_since = frame.t
            waited = frame.t - self._lost_since
            what = "a tag left the image" if left_view else "fewer than 4 target points measured"
            if waited + 1e-9 >= s.occlusion.lost_timeout_s:
                outcome = "target_lost"
                reason = what if s.occlusion.lost_timeout_s == 0 else f"{what} for {waited:.3g} s"
            else:
                outcome, reason = "continue", ""
        elif cmd.status != "ok":
            outcome, reason = cmd.status, str(cmd.extras.get("reason", ""))
        elif converged:
            outcome, reason = "converged", ""
        else:
            outcome, reason = "continue", ""
        return StepResult(
            frame=frame,
            detections=detections,
            observation=obs,
            command=cmd,
            velocity=velocity,
            error_px=error_px,
            outcome=outcome,
            reason=reason,
            timings_ms={"detect": (t2 - t1) * 1e3, "features": (t3 - t2) * 1e3, "law": (t4 - t3) * 1e3},
            target_lost=lost,
        )

    def _compute(self, obs: Observation, t: float) -> Command:
        """The law's command, or a ``"singular"`` stop (zero velocity) when the law refuses this geometry with a
        ValueError (degenerate points, numpy's LinAlgError) or returns a non-finite velocity or error: whatever the
        numbers, the robot never receives nan or inf. Other exceptions (bugs) end the run with status "error".
        """
        try:
            cmd = self.law.compute(obs, t)
        except ValueError as e:  # numpy's LinAlgError and DegenerateGeometry are ValueErrors
            log.debug("law %s failed at t = %.3f s: %s", self.law.name, t, e)
            return Command.stop(np.zeros(0), "singular", reason=f"{self.law.name}: {type(e).__name__}: {e}")
        if cmd.status == "ok" and not (np.all(np.isfinite(cmd.velocity)) and np.all(np.isfinite(cmd.error))):
            return Command.stop(np.zeros(0), "singular", cmd.condition_number, reason="non-finite velocity or error")
        return cmd

    def _ground_truth_stats(self, cMo: np.ndarray) -> None:
        xy, Z = project_points(cMo, self.target.points)
        if np.all(Z > 0):
            uv = self.true_intrinsics.to_pixels(xy)
            self.stats.min_margin = min(self.stats.min_margin, self.true_intrinsics.border_margin(uv))
        else:
            self.stats.min_margin = min(self.stats.min_margin, -math.inf)
        dist = float(np.linalg.norm(cMo[:3, :3] @ self.target.centroid + cMo[:3, 3]))
        self.stats.max_dist = max(self.stats.max_dist, dist)
        self.stats.min_dist = min(self.stats.min_dist, dist)

    def run(self) -> RunSummary:
        """Drive the loop: acquire (paced in real time), :meth:`process`, send to the robot, record; until the run
        ends. The robot is stopped and everything recorded so far is written, whatever ends the run (an exception
        included, re-raised after the recording is finished)."""
        run = _RunState(time_base_ns=time.time_ns() if getattr(self.source, "live", False) else 0)
        writer = self._open_writer(run)
        # The writer thread runs Python too: hand the GIL back and forth every 0.5 ms rather than every 5 ms, so the
        # loop thread (waking up for a frame, or back from a native call) does not wait for the writer's slice to end.
        switch_interval = sys.getswitchinterval()
        if writer is not None or self.paced:
            sys.setswitchinterval(min(switch_interval, _LOOP_SWITCH_INTERVAL_S))
        if self.paced:
            # Everything built so far lives for the whole run: out of the collector's way, so that its collections
            # during the run only traverse the run's own objects (pauses of a few ms otherwise).
            gc.collect()
            gc.freeze()
        try:
            self._loop(run, writer)
        except BaseException as e:
            ending = self._ending(e)
            if ending is None:
                run.status = "interrupted" if isinstance(e, KeyboardInterrupt) else "error"
                run.reason = f"{type(e).__name__}: {e}"
                try:
                    self._finish(run, writer, failing=True)
                except BaseException as e2:  # the original error matters more
                    log.error("could not finish the run cleanly after %s: %s", run.reason, e2)
                raise
            run.status, run.reason = ending
            log.error("run ended: %s: %s", run.status, run.reason)
        finally:
            sys.setswitchinterval(switch_interval)
            if self.paced:
                gc.unfreeze()
        return self._finish(run, writer, failing=False)

    def _open_writer(self, run: "_RunState") -> Any:
        """The recording thread, its header (scenario, metadata) queued; None when not recording."""
        if self.recorder is None:
            return None
        s = self.scenario
        rec = self.recorder
        rec.prepare(self._recorded_topics())
        idle = getattr(self.source, "idle", None) or getattr(getattr(self.source, "clock", None), "idle", None)
        idle = idle if self.paced else None
        writer = BackgroundWriter(self.queue_frames, self.queue_bytes, idle=idle)
        scenario_msg = {"scenario": s.to_dict(), "vsp_version": __version__}
        meta = self._run_metadata()
        t0_ns = run.time_base_ns

        def header() -> None:
            rec.write_json(topics.SCENARIO, t0_ns, scenario_msg)
            rec.metadata("scenario", {"toml_json": json.dumps(s.to_dict()), "vsp_version": __version__})
            rec.metadata("vsp", meta)

        writer.submit(header)
        return writer

    def _ending(self, e: BaseException) -> tuple[str, str] | None:
        """The status and reason of a run that ``e`` ends cleanly (a process of the run failing), or None: ``e``
        is an error, re-raised (the in-process loop has none of the former)."""
        return None

    def _recorded_topics(self) -> list[str]:
        """The topics this run writes (registered before the first frame)."""
        names = [topics.SCENARIO, topics.CALIBRATION, topics.ANNOTATIONS, topics.FEATURES, topics.ERROR,
                 topics.COMMAND, topics.TIMING, topics.SUMMARY, topics.TF_TARGET_ESTIMATED]
        if self.scenario.features == "rendered":
            names.append(topics.IMAGE)
        if getattr(self.source, "simulated", False):
            names += [topics.TF_CAMERA, topics.TF_TARGET]
        if callable(getattr(self.law, "plan_record", None)):
            names += [topics.PLAN, topics.TRACKING]
        return names

    def _loop(self, run: "_RunState", writer: BackgroundWriter | None) -> None:
        s = self.scenario
        source_rate = float(getattr(self.source, "rate_hz", math.nan))
        dt = 1.0 / source_rate if math.isfinite(source_rate) and source_rate > 0 else s.dt  # the frame period
        perf = self._now
        run.wall_start = perf()
        last_index: int | None = None
        while run.iterations < s.max_iterations:
            if self.stop_request is not None and self.stop_request.reason is not None:
                run.status, run.reason = "interrupted", self.stop_request.reason
                return
            t_call = perf()
            frame = self.source.grab()
            t_got = perf()
            if frame is None:
                run.status, run.reason = "end_of_stream", "the source has no more frames"
                return
            if self.max_duration_s is not None and frame.t >= self.max_duration_s:
                run.status, run.reason = "max_duration", f"ran for {self.max_duration_s:g} s"
                return
            capture = frame.capture_wall if frame.capture_wall is not None else t_call
            if last_index is not None:
                gap = frame.index - last_index - 1
                if gap < 0:
                    raise RuntimeError(f"the frame source went back in time: frame {frame.index} after {last_index}")
                run.dropped += gap
                dropped_before = gap
            else:
                dropped_before = 0
                run.first_index = frame.index
            last_index = frame.index
            run.last_frame = frame
            wMc = getattr(self.robot, "wMc", None)  # camera pose at capture, before the command moves it
            step = self.process(frame)
            run.iterations += 1
            run.lost += step.target_lost
            t_r0 = perf()
            if step.outcome == "continue":
                self.robot.send_velocity(step.velocity, dt)
            t_cmd = perf()
            latency_ms = (t_cmd - capture) * 1e3
            if frame.cMo_true is not None:  # statistics only: after the command, off the latency path
                self._ground_truth_stats(frame.cMo_true)
            stages = {"acquire": (t_got - max(t_call, capture)) * 1e3, **step.timings_ms, "robot": (t_cmd - t_r0) * 1e3}
            if run.t_cmd_first is None:
                run.t_cmd_first = t_cmd
            run.t_cmd_last = t_cmd
            if writer is not None:
                t_ns = run.time_base_ns + int(round(frame.t * 1e9))
                stages["record"] = self._submit_frame(writer, t_ns, step, wMc, dropped_before, run.dropped,
                                                      latency_ms, stages)
            else:
                stages["record"] = 0.0
            run.latency_ms.append(latency_ms)
            # The two parts: the camera's own delay (capture -> available), then the controller's (-> command).
            available = frame.available_wall if frame.available_wall is not None else t_got
            run.latency_world_ms.append((available - capture) * 1e3)
            run.latency_controller_ms.append((t_cmd - available) * 1e3)
            for k in STAGES:
                run.stages_ms[k].append(stages[k])
            if step.done:
                run.status, run.reason = step.outcome, step.reason
                return
            cMo = self.robot.target_pose()
            if cMo is not None:
                dist = float(np.linalg.norm(cMo[:3, 3]))
                if not math.isfinite(dist) or dist > s.safety.max_target_distance_m:
                    run.status = "diverged"
                    run.reason = f"target distance {dist:.3g} m beyond {s.safety.max_target_distance_m} m"
                    return
        run.status, run.reason = "max_iterations", ""

    def _finish(self, run: "_RunState", writer: BackgroundWriter | None, failing: bool) -> RunSummary:
        """Stop the robot, drain the writer, write the summary; raise what went wrong unless already failing."""
        errors: list[BaseException] = []
        try:
            self.robot.stop()
        except Exception as e:
            log.error("robot.stop() failed: %s", e)
            errors.append(e)
        run.wall_end = self._now()
        if self._owns_source:
            try:
                self.source.close()
            except Exception as e:
                log.error("closing the frame source failed: %s", e)
        writer_stats = None
        if writer is not None:
            writer.close(raise_errors=False)
            writer_stats = writer.stats
            if writer.error is not None:
                errors.append(RecorderError(f"recording failed: {writer.error}"))
        summary = self._summary(run, writer_stats)
        rec = self.recorder
        if rec is not None and (writer is None or writer.error is None):
            try:
                t_ns = run.time_base_ns + (int(round(run.last_frame.t * 1e9)) if run.last_frame is not None else 0)
                rec.write_json(topics.SUMMARY, t_ns, summary.to_json())
                if writer_stats is not None:
                    rec.metadata("recorder", {k: json.dumps(v) for k, v in writer_stats.to_json().items()})
            except Exception as e:
                log.error("writing the summary failed: %s", e)
                errors.append(e)
        if errors and not failing:
            raise errors[0]
        return summary

    def _summary(self, run: "_RunState", writer_stats: WriterStats | None) -> RunSummary:
        s = self.scenario
        wall = run.wall_end - run.wall_start if run.wall_start is not None else math.nan
        cMo = self.robot.target_pose()
        t_err, r_err = pose_error(cMo, self.cdMo_true) if cMo is not None else (math.nan, math.nan)
        if run.t_cmd_first is not None and run.t_cmd_last is not None and run.iterations > 1:
            achieved = (run.iterations - 1) / (run.t_cmd_last - run.t_cmd_first)
        else:
            achieved = math.nan
        captured = run.last_frame.index - run.first_index + 1 if run.last_frame is not None else 0
        latency = percentiles(run.latency_ms)
        latency.pop("mean")
        latency_world = percentiles(run.latency_world_ms)
        latency_controller = percentiles(run.latency_controller_ms)
        return RunSummary(
            status=run.status,
            iterations=run.iterations,
            final_error_px=self.stats.last_error_px,
            final_translation_error_m=t_err,
            final_rotation_error_deg=r_err,
            min_border_margin_px=self.stats.min_margin,
            camera_path_length_m=float(getattr(self.robot, "path_length_m", math.nan)),
            max_target_distance_m=self.stats.max_dist,
            min_target_distance_m=self.stats.min_dist,
            loop_rate_hz=run.iterations / wall if wall > 0 else math.nan,
            recording=str(self.recorder.path) if self.recorder is not None and self.recorder.path is not None else None,
            law=s.law,
            scenario=s.name,
            condition_number_min=_nan_to_none(self.stats.cond_min),
            condition_number_max=_nan_to_none(self.stats.cond_max),
            frames=run.iterations,
            reason=run.reason,
            source=type(self.source).__name__,
            realtime=self.paced,
            target_rate_hz=float(getattr(self.source, "rate_hz", s.camera.rate_hz)),
            achieved_rate_hz=achieved,
            frames_captured=captured,
            dropped_frames=run.dropped,
            lost_frames=run.lost,
            latency_ms=latency,
            latency_world_ms=latency_world,
            latency_controller_ms=latency_controller,
            stages_ms={k: percentiles(v) for k, v in run.stages_ms.items()},
            recorder=writer_stats.to_json() if writer_stats is not None else None,
        )

    def _run_metadata(self) -> dict[str, str]:
        import cv2

        from vsp._core import visp_version

        live = bool(getattr(self.source, "live", False))
        return {
            "vsp_version": __version__,
            "visp_version": str(visp_version),
            "opencv_version": cv2.__version__,
            "numpy_version": np.__version__,
            "python_version": platform.python_version(),
            "source": type(self.source).__name__,
            "mode": "realtime" if self.paced else "batch",
            "clock": "wall (log_time = Unix ns)" if live else "simulated (log_time = ns since the first frame)",
            "rate_hz": repr(float(getattr(self.source, "rate_hz", self.scenario.camera.rate_hz))),
        }

    def _error_px(self, obs: Observation) -> float:
        if len(obs.indices) == 0:
            return math.nan
        d = obs.uv - self.goal.uv_star[obs.indices]
        return float(np.max(np.abs(d)))

    def frame_record(
        self,
        t_ns: int,
        step: StepResult,
        wMc: np.ndarray | None,
        dropped_before: int,
        dropped_total: int,
        latency_ms: float,
        stages: dict[str, float],
        queue_frames: int,
    ) -> FrameRecord:
        """The frame's :class:`~vsp.recorder.frame_record.FrameRecord`: what the recorder writes for it."""
        frame, obs, cmd, detections = step.frame, step.observation, step.command, step.detections
        law = self.law
        planned_fn = getattr(law, "planned_image_paths", None)
        planned, changed = None, False
        if callable(planned_fn):
            # The planned paths change only when the law (re)plans: handed over then, not every frame.
            plan_key = getattr(law, "plan", None)
            if plan_key is not self._planned_key:
                self._planned_key = plan_key
                planned, changed = planned_fn(), True
        plan_fn = getattr(law, "plan_record", None)
        plan_msg = plan_fn() if callable(plan_fn) and not self._plan_recorded else None
        self._plan_recorded = self._plan_recorded or plan_msg is not None
        return FrameRecord(
            t_ns=t_ns, frame=frame.index, t=frame.t, wMc=wMc, cMo_true=frame.cMo_true, indices=obs.indices,
            uv=obs.uv, tag_ids=[int(i) for i in detections.ids], tracker_path=detections.path, error=cmd.error,
            velocity=step.velocity, status=cmd.status, condition_number=cmd.condition_number, error_px=step.error_px,
            plan=plan_msg, tracking=cmd.extras.get("tracking"), planned=planned, planned_changed=changed,
            timing={
                "frame": frame.index,
                "t": frame.t,
                "stages_ms": stages,
                "latency_ms": latency_ms,
                "dropped_before": dropped_before,
                "dropped_total": dropped_total,
                "queue_frames": queue_frames,
            },
        )

    def run_constants(self) -> RunConstants:
        """What every frame's messages share (the recorder encodes it once)."""
        occlusion = self.scenario.occlusion if self._occlusion is not None else None
        return RunConstants(
            camera=self.true_intrinsics, intrinsics=self.intrinsics, target=self.target, uv_star=self.goal.uv_star,
            law=self.law.name, occlusion=occlusion,
        )

    def _submit_frame(
        self,
        writer: BackgroundWriter,
        t_ns: int,
        step: StepResult,
        wMc: np.ndarray | None,
        dropped_before: int,
        dropped_total: int,
        latency_ms: float,
        stages: dict[str, float],
    ) -> float:
        """Hand the frame's messages to the writer thread; returns the milliseconds that took (the record stage)."""
        t0 = time.perf_counter()
        if self._frame_writer is None:
            assert self.recorder is not None
            self._frame_writer = FrameWriter(self.recorder, self.run_constants())
        frame_writer = self._frame_writer
        record = self.frame_record(
            t_ns, step, wMc, dropped_before, dropped_total, latency_ms, stages, writer.queued_frames()
        )
        image = step.frame.image
        # A generator: the writer may pause at each yield while the loop is busy (see BackgroundWriter).
        writer.submit(lambda: frame_writer.messages(record, image), nbytes=image.nbytes if image is not None else 0,
                      frame=True)
        record_ms = (time.perf_counter() - t0) * 1e3
        record.timing["stages_ms"] = {**stages, "record": record_ms}
        writer.submit(lambda: frame_writer.timing(record, writer.last_lag_ms, writer.last_job_ms))
        return record_ms


@dataclass
class _RunState:
    """What the loop accumulates over a run."""

    time_base_ns: int = 0
    status: str = "max_iterations"
    reason: str = ""
    iterations: int = 0
    dropped: int = 0
    lost: int = 0
    first_index: int = 0
    last_frame: Frame | None = None
    wall_start: float | None = None
    wall_end: float = math.nan
    t_cmd_first: float | None = None
    t_cmd_last: float | None = None
    # Per-frame timings as packed doubles (8 bytes a value, not a float object each: long runs stay small).
    latency_ms: array = field(default_factory=lambda: array("d"))
    latency_world_ms: array = field(default_factory=lambda: array("d"))
    latency_controller_ms: array = field(default_factory=lambda: array("d"))
    stages_ms: dict[str, array] = field(default_factory=lambda: {k: array("d") for k in STAGES})


def run_scenario(
    scenario: Scenario, out: str | Path | None = None, *, realtime: bool = False, **loop_options: Any
) -> RunSummary:
    """Run ``scenario`` on the simulated camera and robot, recording to ``out`` (an MCAP path) when given.

    ``realtime``: pace the synthetic camera by the wall clock at ``camera.rate_hz`` (default: batch, as fast as
    possible, deterministic). ``loop_options`` go to :class:`ServoLoop`. The recording is finished (a valid MCAP
    file) whatever ends the run.
    """
    # A run killed without warning (SIGKILL, power loss) loses the chunk being written: 1 MiB holds ~3 rendered VGA
    # frames, 64 KiB ~27 frames of an image-less (ideal) run, ~1 s at 30 Hz.
    chunk_size = (1 << 20) if scenario.features == "rendered" else (64 << 10)
    recorder = Recorder(out, chunk_size=chunk_size) if out is not None else None
    try:
        return ServoLoop(scenario, recorder, realtime=realtime, **loop_options).run()
    finally:
        if recorder is not None:
            recorder.close()
