"""The servo loop: frame -> tracker -> features -> law -> robot, once per frame, recorded to MCAP.

:class:`ServoLoop` puts the pieces together: the composition root (:mod:`vsp.pipeline.compose`) builds the
camera, tracker, robot and source of a scenario, the goal is taught (:mod:`vsp.pipeline.goal`), the per-frame step
(:mod:`vsp.pipeline.step`) is what :meth:`ServoLoop.process` runs, and :meth:`ServoLoop.run` hands all of it to the
driver (:mod:`vsp.pipeline.driver`: pacing, drops, latency, endings), which records through the recording tap
(:mod:`vsp.pipeline.tap`) and returns the summary (:mod:`vsp.pipeline.summary`).
"""

from __future__ import annotations

import numpy as np

from vsp.camera import CameraIntrinsics
from vsp.control.base import Command, ControlLaw, Goal
from vsp.features.observation import Observation
from vsp.pipeline.compose import build_camera, build_stages, build_tracker
from vsp.pipeline.driver import STAGES, Driver, Progress, ProgressHook, StopRequest
from vsp.pipeline.goal import TargetLost, teach_goal
from vsp.pipeline.step import ServoStep, StepResult
from vsp.pipeline.summary import RunSummary, percentiles
from vsp.pipeline.tap import RecordingTap
from vsp.recorder import Recorder
from vsp.robot.base import Robot
from vsp.scenario import Scenario
from vsp.source.base import FrameClock, FrameSource
from vsp.source.frame import Frame
from vsp.tracker.base import Tracker

__all__ = [
    "STAGES", "Progress", "RunSummary", "ServoLoop", "SetupError", "StepResult", "StopRequest", "TargetLost",
    "percentiles",
]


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
    progress:
        Called after each frame with a :class:`~vsp.pipeline.driver.Progress` (frame, error, drops, ...), off the
        latency path; e.g. ``vsp run``'s status line. It should return quickly (it runs on the loop's thread).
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
        progress: ProgressHook | None = None,
    ) -> None:
        self.scenario = scenario
        self.progress = progress
        self.recorder = recorder
        self.realtime = bool(realtime)
        if max_duration_s is not None and not max_duration_s > 0:
            raise ValueError(f"max_duration_s must be > 0 s, got {max_duration_s!r}")
        self.max_duration_s = max_duration_s
        self.queue_frames = int(queue_frames)
        self.queue_bytes = int(queue_bytes)
        self.true_intrinsics: CameraIntrinsics = scenario.camera.intrinsics
        self.target = scenario.target.model
        self.cdMo_true = scenario.pose.desired.cMo
        self._camera = build_camera(scenario, self.target, supersample)
        tracker = build_tracker(scenario, self.target)
        stages = build_stages(
            scenario, camera=self._camera, source=source, robot=robot, realtime=self.realtime, clock=clock
        )
        self.robot: Robot = stages.robot
        self.source: FrameSource = stages.source
        self._owns_source = stages.owns_source
        self.paced = stages.paced
        self._now = stages.now
        self.stop_request = stop_request
        goal = teach_goal(scenario, tracker, self._camera, goal_image, target=self.target)
        self.step = ServoStep(scenario, tracker, goal)
        self.intrinsics: CameraIntrinsics = goal.intrinsics

    # -- the step's parts, as attributes of the loop ---------------------------------------------------------------
    @property
    def goal(self) -> Goal:
        return self.step.goal

    @property
    def law(self) -> ControlLaw:
        return self.step.law

    @property
    def tracker(self) -> Tracker:
        return self.step.tracker

    @tracker.setter
    def tracker(self, tracker: Tracker) -> None:
        self.step.tracker = tracker

    def process(self, frame: Frame) -> StepResult:
        """One frame through tracker -> features -> law (see :meth:`vsp.pipeline.step.ServoStep.process`)."""
        return self.step.process(frame)

    def _compute(self, obs: Observation, t: float) -> Command:
        return self.step.compute(obs, t)

    def run(self) -> RunSummary:
        """Drive the loop until the run ends (see :mod:`vsp.pipeline.driver`): acquire (paced in real time),
        :meth:`process`, send to the robot, record. The robot is stopped and everything recorded so far is written,
        whatever ends the run (an exception included, re-raised after the recording is finished)."""
        tap = None
        if self.recorder is not None:
            tap = RecordingTap(
                self.recorder, self.scenario, self.goal, self.law, queue_frames=self.queue_frames,
                queue_bytes=self.queue_bytes,
            )
        driver = Driver(
            self.scenario, self.process, self.source, self.robot, target=self.target, now=self._now,
            paced=self.paced, owns_source=self._owns_source, tap=tap, max_duration_s=self.max_duration_s,
            stop_request=self.stop_request, progress=self.progress,
        )
        return driver.run()


class SetupError(ValueError):
    """The scenario cannot be set up (a law's or a stage's refusal of its settings); raised before any output."""
