"""The driver: acquire, step, command, record, once per frame until the run ends; pacing, drops and latency.

:class:`Driver` takes the newest frame from the source (paced by the source's clock in real time, as fast as
possible in batch), hands it to the per-frame step, sends the velocity to the robot and the frame's messages to the
recording tap. Frames the source captured while the loop was busy are counted as dropped (the frame index says how
many); per-stage times and the capture-to-command latency are measured on the pacing clock.

The run ends when the step says so ("converged", "target_lost", "singular", ...), at ``max_iterations``, when the
target gets too far ("diverged"), the source ends ("end_of_stream"), ``max_duration_s`` of frames have been taken
("max_duration"), on a :class:`StopRequest` ("interrupted"), or on an exception ("error", "interrupted";
re-raised). On every ending the robot is stopped, what is queued is written and the summary goes into the
recording. The interpreter-wide settings a run changes (:func:`interpreter_settings`) are restored on every exit.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import time
from array import array
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from vsp.geometry import pose_error
from vsp.layout.schemas import STAGES
from vsp.pipeline.step import StepResult
from vsp.pipeline.summary import RunStats, RunSummary, nan_to_none, percentiles, run_metadata
from vsp.recorder.base import RecordingTap
from vsp.recorder.writer import RecorderError, WriterStats
from vsp.robot.base import Robot, TrackedRobot
from vsp.scenario import Scenario
from vsp.source.base import FrameSource, idle_window
from vsp.source.frame import Frame
from vsp.target import TargetModel

log = logging.getLogger(__name__)

#: The interpreter's thread switch interval during a run with a writer thread or a pacing clock (s).
LOOP_SWITCH_INTERVAL_S = 5e-4


@dataclass(frozen=True)
class Progress:
    """What a progress hook (``ServoLoop(progress=...)``) is given after each frame, off the latency path.

    Attributes
    ----------
    iterations, max_iterations:
        Frames processed so far, and the scenario's limit.
    frame, t:
        The frame's index and time (s).
    error_px:
        Its largest feature error (NaN when nothing was measured).
    dropped_frames, lost_frames:
        So far: frames captured but not processed, frames processed with the target lost.
    wall_s:
        Seconds on the loop's clock since the run started.
    """

    iterations: int
    max_iterations: int
    frame: int
    t: float
    error_px: float
    dropped_frames: int
    lost_frames: int
    wall_s: float


ProgressHook = Callable[[Progress], None]


class StopRequest:
    """Asks a running loop to stop before its next frame, with status ``"interrupted"``.

    Safe to call from a signal handler or another thread: :meth:`request` only sets an attribute, which the loop
    reads once per frame. The first reason given is kept.
    """

    def __init__(self) -> None:
        self.reason: str | None = None

    def request(self, reason: str) -> None:
        """Stop before the next frame because of ``reason`` (e.g. ``"SIGTERM"``)."""
        if self.reason is None:
            self.reason = reason


@contextmanager
def interpreter_settings(fast_switch: bool, freeze: bool) -> Iterator[None]:
    """The interpreter-wide settings of a run, restored on exit whatever ends it.

    ``fast_switch``: the writer thread runs Python too: hand the GIL back and forth every 0.5 ms rather than every
    5 ms, so the loop thread (waking up for a frame, or back from a native call) does not wait for the writer's
    slice to end. ``freeze`` (a paced run): everything built so far lives for the whole run: out of the collector's
    way (``gc.freeze``), so that its collections during the run only traverse the run's own objects (pauses of a
    few ms otherwise).
    """
    switch_interval = sys.getswitchinterval()
    try:
        if fast_switch:
            sys.setswitchinterval(min(switch_interval, LOOP_SWITCH_INTERVAL_S))
        if freeze:
            gc.collect()
            gc.freeze()
        yield
    finally:
        sys.setswitchinterval(switch_interval)
        if freeze:
            gc.unfreeze()


@dataclass
class RunState:
    """What the driver accumulates over a run."""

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
    stats: RunStats = field(default_factory=RunStats)
    # Per-frame timings as packed doubles (8 bytes a value, not a float object each: long runs stay small).
    latency_ms: array = field(default_factory=lambda: array("d"))
    latency_world_ms: array = field(default_factory=lambda: array("d"))
    latency_controller_ms: array = field(default_factory=lambda: array("d"))
    stages_ms: dict[str, array] = field(default_factory=lambda: {k: array("d") for k in STAGES})


class Driver:
    """Runs ``process`` on the frames of ``source`` and sends its velocities to ``robot`` until the run ends.

    Parameters
    ----------
    scenario:
        The run's scenario (iteration limit, safety distance, frame period, summary fields).
    process:
        The per-frame step (:meth:`~vsp.pipeline.step.ServoStep.process`).
    source, robot:
        Where frames come from and commands go.
    target:
        The target model (ground-truth statistics).
    now:
        The clock of latency and stage times (the pacing clock's).
    paced:
        The run follows a clock (real time): interpreter settings for it, the writer works in idle windows.
    owns_source:
        Close the source when the run ends.
    tap:
        Where the run's records go (:class:`~vsp.recorder.base.RecordingTap`; None: not recorded).
    max_duration_s, stop_request, progress:
        As :class:`~vsp.pipeline.loop.ServoLoop` takes them.
    """

    def __init__(
        self,
        scenario: Scenario,
        process: Callable[[Frame], StepResult],
        source: FrameSource,
        robot: Robot,
        *,
        target: TargetModel,
        now: Callable[[], float],
        paced: bool,
        owns_source: bool,
        tap: RecordingTap | None = None,
        max_duration_s: float | None = None,
        stop_request: StopRequest | None = None,
        progress: ProgressHook | None = None,
    ) -> None:
        self.scenario = scenario
        self.process = process
        self.progress = progress
        self.source = source
        self.robot = robot
        self.target = target
        self.now = now
        self.paced = paced
        self.owns_source = owns_source
        self.tap = tap
        self.max_duration_s = max_duration_s
        self.stop_request = stop_request

    def run(self) -> RunSummary:
        """Drive the loop until the run ends. The robot is stopped and everything recorded so far is written,
        whatever ends the run (an exception included, re-raised after the recording is finished)."""
        run = RunState(time_base_ns=time.time_ns() if self.source.live else 0)
        if self.tap is not None:
            idle = idle_window(self.source) if self.paced else None
            self.tap.start(self.source.simulated, run.time_base_ns, self._metadata(), idle)
        with interpreter_settings(fast_switch=self.tap is not None or self.paced, freeze=self.paced):
            try:
                self._loop(run)
            except BaseException as e:
                ending = self._ending(e)
                if ending is None:
                    run.status = "interrupted" if isinstance(e, KeyboardInterrupt) else "error"
                    run.reason = f"{type(e).__name__}: {e}"
                    try:
                        self._finish(run, failing=True)
                    except BaseException as e2:  # the original error matters more
                        log.error("could not finish the run cleanly after %s: %s", run.reason, e2)
                    raise
                run.status, run.reason = ending
                log.error("run ended: %s: %s", run.status, run.reason)
        return self._finish(run, failing=False)

    def _ending(self, e: BaseException) -> tuple[str, str] | None:
        """The status and reason of a run that ``e`` ends cleanly (a process of the run failing, see
        :mod:`vsp.pipeline.processes`), or None: ``e`` is an error, re-raised (one process has none of the former)."""
        return None


    def _rate_hz(self) -> float:
        return float(self.source.rate_hz)

    def _metadata(self) -> dict[str, str]:
        return run_metadata(type(self.source).__name__, self.paced, self.source.live, self._rate_hz())

    def _loop(self, run: RunState) -> None:
        s = self.scenario
        source_rate = float(self.source.rate_hz)
        dt = 1.0 / source_rate if math.isfinite(source_rate) and source_rate > 0 else s.dt  # the frame period
        perf = self.now
        true_intrinsics = s.camera.intrinsics
        run.wall_start = perf()
        last_index: int | None = None
        # Whether the robot knows its camera pose: asked once (a protocol check costs tens of microseconds a frame).
        tracked = self.robot if isinstance(self.robot, TrackedRobot) else None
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
            wMc = tracked.wMc if tracked is not None else None  # camera pose at capture, before the command moves it
            step = self.process(frame)
            run.stats.observe_step(step)
            run.iterations += 1
            run.lost += step.target_lost
            t_r0 = perf()
            if step.outcome == "continue":
                self.robot.send_velocity(step.velocity, dt)
            t_cmd = perf()
            latency_ms = (t_cmd - capture) * 1e3
            if frame.cMo_true is not None:  # statistics only: after the command, off the latency path
                run.stats.observe_ground_truth(frame.cMo_true, true_intrinsics, self.target)
            stages = {"acquire": (t_got - max(t_call, capture)) * 1e3, **step.timings_ms, "robot": (t_cmd - t_r0) * 1e3}
            if run.t_cmd_first is None:
                run.t_cmd_first = t_cmd
            run.t_cmd_last = t_cmd
            if self.tap is not None:
                t_ns = run.time_base_ns + int(round(frame.t * 1e9))
                stages["record"] = self.tap.frame(t_ns, step, wMc, dropped_before, run.dropped, latency_ms, stages)
            else:
                stages["record"] = 0.0
            run.latency_ms.append(latency_ms)
            # The two parts: the camera's own delay (capture -> available), then the controller's (-> command).
            available = frame.available_wall if frame.available_wall is not None else t_got
            run.latency_world_ms.append((available - capture) * 1e3)
            run.latency_controller_ms.append((t_cmd - available) * 1e3)
            for k in STAGES:
                run.stages_ms[k].append(stages[k])
            if self.progress is not None:
                self._report(run, frame, step, perf() - run.wall_start)
            if step.done:
                run.status, run.reason = step.outcome, step.reason
                return
            cMo = self.robot.target_pose()
            if cMo is not None:
                dist = float(np.linalg.norm(cMo[:3, 3]))
                if not math.isfinite(dist) or dist > s.safety.max_target_distance_m:
                    run.status = "diverged"
                    run.reason = (
                        f"target distance {dist:.3g} m beyond {s.safety.max_target_distance_m} m"
                        if math.isfinite(dist) else "the camera pose is no longer finite (the command overflowed)"
                    )
                    return
        run.status, run.reason = "max_iterations", ""

    def _report(self, run: RunState, frame: Frame, step: StepResult, wall_s: float) -> None:
        """Hand the progress hook this frame's :class:`Progress`; a hook that raises is logged and dropped (a
        status display must not end a run)."""
        assert self.progress is not None
        try:
            self.progress(Progress(run.iterations, self.scenario.max_iterations, frame.index, frame.t,
                                   float(step.error_px), run.dropped, run.lost, wall_s))
        except Exception as e:
            log.warning("progress hook failed, no more progress reports this run: %s", e)
            self.progress = None

    def _finish(self, run: RunState, failing: bool) -> RunSummary:
        """Stop the robot, drain the writer, write the summary; raise what went wrong unless already failing."""
        errors: list[BaseException] = []
        try:
            self.robot.stop()
        except Exception as e:
            log.error("robot.stop() failed: %s", e)
            errors.append(e)
        run.wall_end = self.now()
        if self.owns_source:
            try:
                self.source.close()
            except Exception as e:
                log.error("closing the frame source failed: %s", e)
        writer_stats, failed = self.tap.drain() if self.tap is not None else (None, None)
        if failed is not None:
            errors.append(RecorderError(f"recording failed: {failed}"))
        summary = self._summary(run, writer_stats)
        if self.tap is not None and failed is None:
            try:
                t_ns = run.time_base_ns + (int(round(run.last_frame.t * 1e9)) if run.last_frame is not None else 0)
                self.tap.finish(t_ns, summary, writer_stats, failing=failing)
            except Exception as e:
                log.error("writing the summary failed: %s", e)
                errors.append(e)
        if errors and not failing:
            raise errors[0]
        return summary

    def _summary(self, run: RunState, writer_stats: WriterStats | None) -> RunSummary:
        s = self.scenario
        stats = run.stats
        stats.flush()
        wall = run.wall_end - run.wall_start if run.wall_start is not None else math.nan
        cMo = self.robot.target_pose()
        t_err, r_err = pose_error(cMo, s.pose.desired.cMo) if cMo is not None else (math.nan, math.nan)
        if run.t_cmd_first is not None and run.t_cmd_last is not None and run.iterations > 1:
            achieved = (run.iterations - 1) / (run.t_cmd_last - run.t_cmd_first)
        else:
            achieved = math.nan
        captured = run.last_frame.index - run.first_index + 1 if run.last_frame is not None else 0
        latency = percentiles(run.latency_ms)
        latency.pop("mean")
        latency_world, latency_controller = percentiles(run.latency_world_ms), percentiles(run.latency_controller_ms)
        path = self.tap.path if self.tap is not None else None
        return RunSummary(
            status=run.status,
            iterations=run.iterations,
            final_error_px=stats.last_error_px,
            final_translation_error_m=t_err,
            final_rotation_error_deg=r_err,
            min_border_margin_px=stats.min_margin,
            point_behind_camera=stats.behind_camera,
            camera_path_length_m=self.robot.path_length_m if isinstance(self.robot, TrackedRobot) else math.nan,
            max_target_distance_m=stats.max_dist,
            min_target_distance_m=stats.min_dist,
            loop_rate_hz=run.iterations / wall if wall > 0 else math.nan,
            recording=str(path) if path is not None else None,
            law=s.law,
            scenario=s.name,
            condition_number_min=nan_to_none(stats.cond_min),
            condition_number_max=nan_to_none(stats.cond_max),
            frames=run.iterations,
            reason=run.reason,
            source=type(self.source).__name__,
            realtime=self.paced,
            target_rate_hz=self._rate_hz(),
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
