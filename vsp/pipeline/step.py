"""The per-frame step: tracker -> features -> law, and what to send; no I/O, no clock, no robot, no recorder.

:class:`ServoStep` is one frame's work, the same for the live loop (:mod:`vsp.pipeline.driver`), offline replay
(:mod:`vsp.replay`) and the atlas. Given the same scenario, goal and frames, a fresh step returns the same commands
bit for bit: its only state is the tracker's, the law's, the seeded pixel-noise generator and the time the target
has been lost. The stage timings it returns are informational (they decide nothing).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal
from vsp.control.registry import make_law
from vsp.features.degenerate import DegenerateGeometry
from vsp.features.measure import Features, PointFeatures
from vsp.features.observation import Observation
from vsp.scenario import Scenario
from vsp.source.frame import Frame
from vsp.source.occlusion import Occlusion
from vsp.tracker.base import Tracker
from vsp.tracker.detections import Detections

log = logging.getLogger(__name__)


@dataclass
class StepResult:
    """What :meth:`ServoStep.process` made of one frame.

    Attributes
    ----------
    frame:
        The frame processed (occluders painted in, when the scenario has some).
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


class ServoStep:
    """Tracker -> features -> law on one frame at a time, for one scenario and goal (the features stage is
    :class:`~vsp.features.measure.PointFeatures`: the target's points, with the scenario's pixel noise).

    Parameters
    ----------
    scenario:
        The validated scenario (features mode, noise, occlusion, tolerance, out-of-view policy).
    tracker:
        The scenario's tracker (see :func:`vsp.pipeline.compose.build_tracker`).
    goal:
        The desired features as the controller knows them (see :mod:`vsp.pipeline.goal`).
    law:
        The control law; default: the scenario's, built from the registry for ``goal``.
    """

    def __init__(
        self, scenario: Scenario, tracker: Tracker, goal: Goal, law: ControlLaw | None = None
    ) -> None:
        self.scenario = scenario
        self.tracker = tracker
        self.goal = goal
        self.target = goal.target
        self.intrinsics = goal.intrinsics
        self.law: ControlLaw = law if law is not None else make_law(scenario, goal)
        self.features: Features = PointFeatures(
            goal.target, goal.intrinsics, scenario.errors.pixel_noise_std, scenario.errors.seed
        )
        occlusion = Occlusion(scenario.occlusion)
        self._occlusion: Occlusion | None = None if occlusion.empty else occlusion
        self._lost_since: float | None = None  # frame time of the first frame of the current loss of the target

    def _why_lost(self, frame: Frame, left_view: bool) -> str:
        """The ``reason`` of a lost target, in the atlas's words where they say more (a point behind the camera,
        known from the ground-truth pose of a simulated frame)."""
        if frame.cMo_true is not None:
            cMo = frame.cMo_true
            if np.any(self.target.points @ cMo[:3, :3].T[:, 2] + cMo[2, 3] <= 0.0):
                return "a target point is behind the camera"
        return "a tag left the image" if left_view else "fewer than 4 target points measured"

    def process(self, frame: Frame) -> StepResult:
        """Run tracker -> features -> law on one frame and decide what to send.

        Contract
        --------
        - Input: one :class:`Frame` (an image, or none in ideal-feature mode, in which case ``frame.cMo_true`` is
          required). ``frame.t`` is the time the law sees.
        - Output: a :class:`StepResult` with the detections, the observation, the law's command, the velocity to
          send (zero when converged, when the target is lost or the law refuses), the max pixel error, the outcome
          and the per-stage timings.
        - Nothing here reads the wall clock for a decision, touches the robot, the source or the recorder: the
          result depends only on the frame and on the step's state (tracker state, law state, the seeded
          pixel-noise generator), so re-running ``process`` on a fresh step of the same scenario over the recorded
          frames reproduces the recorded commands bit for bit. ``timings_ms`` is the only wall-clock output and is
          informational.
        """
        s = self.scenario
        t1 = time.perf_counter()
        occlusion = self._occlusion
        left_view = False
        if frame.image is not None and occlusion is not None:
            frame = occlusion.apply(frame)  # the tracker (and the recording) see the occluded frame
        detections = self.tracker.process(frame)
        if frame.image is None:
            # out_of_view = "stop": a tag that left the image (not one hidden by an occluder) stops the servo.
            if s.out_of_view == "stop":
                left_view = len(detections.model_points(self.target)[0]) < len(self.target.points)
            if occlusion is not None and occlusion.active(frame.t):
                keep = occlusion.visible(detections.corners, frame.t)
                detections = Detections(detections.ids[keep], detections.corners[keep], detections.path)
        t2 = time.perf_counter()
        obs = self.features.observe(detections, frame)
        t3 = time.perf_counter()
        lost = len(obs.indices) < 4 or left_view
        if lost:
            cmd = Command.stop(np.zeros(0), "target_lost")
        else:
            cmd = self.compute(obs, frame.t)
        t4 = time.perf_counter()
        error_px = self.error_px(obs)
        converged = not lost and obs.complete and error_px < s.tolerance_px
        if not lost:
            self._lost_since = None  # re-acquired: servoing resumes
        velocity = np.zeros(6) if (converged or cmd.status != "ok") else cmd.velocity
        if lost:
            # Zero velocity from this very frame; the run ends once the target has been lost for lost_timeout_s.
            if self._lost_since is None:
                self._lost_since = frame.t
            waited = frame.t - self._lost_since
            what = self._why_lost(frame, left_view)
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

    def compute(self, obs: Observation, t: float) -> Command:
        """The law's command, or a ``"singular"`` stop (zero velocity) when the law finds this geometry degenerate
        (:class:`~vsp.features.degenerate.DegenerateGeometry`, or numpy's ``LinAlgError``) or returns a non-finite
        velocity or error: whatever the numbers, the robot never receives nan or inf. Any other exception (a law
        refusing its input, or a bug) propagates: the run ends with status "error" and the exception's message.
        """
        try:
            cmd = self.law.compute(obs, t)
        except (DegenerateGeometry, np.linalg.LinAlgError) as e:
            log.debug("law %s found the geometry degenerate at t = %.3f s: %s", self.law.name, t, e)
            return Command.stop(np.zeros(0), "singular", reason=f"{self.law.name}: {type(e).__name__}: {e}")
        if cmd.status == "ok" and not (np.isfinite(cmd.velocity).all() and np.isfinite(cmd.error).all()):
            return Command.stop(np.zeros(0), "singular", cmd.condition_number, reason="non-finite velocity or error")
        return cmd

    def error_px(self, obs: Observation) -> float:
        """Max over the measured features of |uv - uv*| (pixels); nan when nothing was measured."""
        if len(obs.indices) == 0:
            return math.nan
        d = obs.uv - self.goal.uv_star[obs.indices]
        return float(np.max(np.abs(d)))
