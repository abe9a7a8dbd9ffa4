"""The servo loop: frame -> tracker -> features -> law -> robot, once per frame, recorded to MCAP.

The loop ends when the feature error is below ``tolerance_px`` ("converged"), at ``max_iterations``, when the
target is lost ("target_lost"), when the law refuses to move ("singular") or the target gets too far ("diverged").
On every ending the robot gets a zero velocity, the recording is finished and the summary written into it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vsp import __version__
from vsp.camera import CameraIntrinsics
from vsp.control.base import Command, ControlLaw, Goal, make_law
from vsp.features.observation import Observation
from vsp.features.points import project_points
from vsp.geometry import inverse, pose_error
from vsp.recorder import Recorder, topics
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario
from vsp.source.frame import Frame
from vsp.source.simulated import IdealSource, RenderedSource
from vsp.source.synthetic import SyntheticCamera
from vsp.tracker.apriltag import Detections, TagTracker
from vsp.tracker.ideal import IdealTracker
from vsp._core import estimate_pose

log = logging.getLogger(__name__)


@dataclass
class RunSummary:
    """What ``vsp run --json`` prints."""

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

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class TargetLost(Exception):
    """The desired image shows no usable target."""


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

    @property
    def done(self) -> bool:
        """True when the run ends at this frame."""
        return self.outcome != "continue"


class ServoLoop:
    """One simulated servo run of a :class:`Scenario`.

    Parameters
    ----------
    scenario:
        The validated scenario.
    recorder:
        Where frames and commands go (None: not recorded).
    """

    def __init__(self, scenario: Scenario, recorder: Recorder | None = None) -> None:
        self.scenario = scenario
        self.recorder = recorder
        self.true_intrinsics: CameraIntrinsics = scenario.camera.intrinsics
        self.intrinsics: CameraIntrinsics = self.true_intrinsics.scaled(scenario.errors.intrinsics_factor)
        self.target = scenario.target.model
        self.cdMo_true = scenario.pose.desired.cMo
        self.robot = SimulatedRobot(scenario.pose.initial.cMo)
        self._noise_rng = np.random.default_rng(scenario.errors.seed)
        if scenario.features == "rendered":
            camera = SyntheticCamera(
                self.true_intrinsics,
                self.target,
                image_noise_std=scenario.errors.image_noise_std,
                blur_sigma=scenario.errors.blur_sigma,
                seed=scenario.errors.seed + 1,
            )
            self.source: RenderedSource | IdealSource = RenderedSource(self.robot, camera, scenario.camera.rate_hz)
            tr = scenario.tracker
            self.tracker: TagTracker | IdealTracker = TagTracker(
                scenario.target.family, tr.quad_decimate, tr.quad_sigma, tr.threads, tr.refine_edges,
                tr.decode_sharpening,
            )
            self._camera = camera
        else:
            self.source = IdealSource(self.robot, scenario.camera.rate_hz)
            self.tracker = IdealTracker(
                self.true_intrinsics, self.target, keep_out_of_view=scenario.out_of_view == "continue"
            )
            self._camera = None
        self.goal = self._teach_goal()
        self.law: ControlLaw = make_law(scenario, self.goal)
        self.stats = _Stats()

    # -- set-up ----------------------------------------------------------------------------------------------------
    def _teach_goal(self) -> Goal:
        """Desired features taught from the desired view (teach by showing), and the desired pose estimated from
        them with the controller's intrinsics."""
        cdMo = self.cdMo_true
        if self._camera is not None:
            frame = Frame(-1, 0.0, self._camera.render(cdMo), cdMo)
            detections = self.tracker.process(frame.image)  # type: ignore[arg-type]
            self.tracker.reset()
        else:
            detections = self.tracker.process(Frame(-1, 0.0, None, cdMo))  # type: ignore[arg-type]
        indices, uv = detections.model_points(self.target)
        if len(indices) != len(self.target.points):
            raise TargetLost("the desired view does not show every tag of the target")
        cam = self.intrinsics
        cdMo_est, _ = estimate_pose(self.target.points, uv, cam.px, cam.py, cam.u0, cam.v0)
        return Goal(uv_star=uv, cdMo=cdMo_est, intrinsics=cam, target=self.target)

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
        if frame.image is not None:
            detections = self.tracker.process(frame.image)  # type: ignore[arg-type]
        else:
            detections = self.tracker.process(frame)  # type: ignore[arg-type]
        t2 = time.perf_counter()
        indices, uv = detections.model_points(self.target)
        if s.errors.pixel_noise_std > 0 and len(uv):
            uv = uv + self._noise_rng.normal(0.0, s.errors.pixel_noise_std, uv.shape)
        obs = Observation(indices, uv, self.intrinsics, self.target, cMo_true=frame.cMo_true)
        t3 = time.perf_counter()
        lost = len(obs.indices) < 4
        if lost:
            cmd = Command.stop(np.zeros(0), "target_lost")
        elif s.out_of_view == "stop" and len(obs.indices) < len(self.target.points) and s.features == "ideal":
            cmd = Command.stop(np.zeros(0), "target_lost")
            lost = True
        else:
            cmd = self.law.compute(obs, frame.t)
        t4 = time.perf_counter()
        error_px = self._error_px(obs)
        self.stats.last_error_px = error_px
        if math.isfinite(cmd.condition_number):
            self.stats.cond_min = min(self.stats.cond_min, cmd.condition_number)
            self.stats.cond_max = max(self.stats.cond_max, cmd.condition_number)
        converged = not lost and obs.complete and error_px < s.tolerance_px
        velocity = np.zeros(6) if (converged or cmd.status != "ok") else cmd.velocity
        if lost:
            outcome, reason = "target_lost", "fewer than 4 target points measured"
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
        )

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
        s = self.scenario
        dt = s.dt
        rec = self.recorder
        if rec is not None:
            rec.write_json(topics.SCENARIO, 0, {"scenario": s.to_dict(), "vsp_version": __version__})
            rec.metadata("scenario", {"toml_json": __import__("json").dumps(s.to_dict()), "vsp_version": __version__})
        status = "max_iterations"
        reason = ""
        iterations = 0
        wall_start = time.perf_counter()
        try:
            for k in range(s.max_iterations):
                t0 = time.perf_counter()
                frame = self.source.grab()
                t1 = time.perf_counter()
                if frame.cMo_true is not None:
                    self._ground_truth_stats(frame.cMo_true)
                step = self.process(frame)
                t3 = time.perf_counter()
                t_ns = int(round(frame.t * 1e9))
                if rec is not None:
                    self._record(
                        rec, t_ns, frame, step.detections, step.observation, step.command, step.velocity,
                        step.error_px,
                    )
                t4 = time.perf_counter()
                if rec is not None:
                    rec.write_json(
                        topics.TIMING,
                        t_ns,
                        {
                            "frame": frame.index,
                            "stages_ms": {
                                "acquire": (t1 - t0) * 1e3,
                                **step.timings_ms,
                                "record": (t4 - t3) * 1e3,
                            },
                            "latency_ms": (t4 - t0) * 1e3,
                        },
                    )
                iterations = k + 1
                if step.outcome != "continue":
                    status, reason = step.outcome, step.reason
                    break
                self.robot.send_velocity(step.velocity, dt)
                cMo = self.robot.target_pose()
                dist = float(np.linalg.norm(cMo[:3, 3]))
                if not math.isfinite(dist) or dist > s.safety.max_target_distance_m:
                    status, reason = "diverged", f"target distance {dist:.3g} m beyond {s.safety.max_target_distance_m} m"
                    break
        finally:
            self.robot.stop()
        wall = time.perf_counter() - wall_start
        cMo = self.robot.target_pose()
        t_err, r_err = pose_error(cMo, self.cdMo_true)
        summary = RunSummary(
            status=status,
            iterations=iterations,
            final_error_px=self.stats.last_error_px,
            final_translation_error_m=t_err,
            final_rotation_error_deg=r_err,
            min_border_margin_px=self.stats.min_margin,
            camera_path_length_m=self.robot.path_length_m,
            max_target_distance_m=self.stats.max_dist,
            min_target_distance_m=self.stats.min_dist,
            loop_rate_hz=iterations / wall if wall > 0 else math.nan,
            recording=str(rec.path) if rec is not None and rec.path is not None else None,
            law=s.law,
            scenario=s.name,
            condition_number_min=_nan_to_none(self.stats.cond_min),
            condition_number_max=_nan_to_none(self.stats.cond_max),
            frames=iterations,
            reason=reason,
        )
        if rec is not None:
            rec.write_json(topics.SUMMARY, int(round(max(iterations - 1, 0) * dt * 1e9)), summary.to_json())
        return summary

    def _error_px(self, obs: Observation) -> float:
        if len(obs.indices) == 0:
            return math.nan
        d = obs.uv - self.goal.uv_star[obs.indices]
        return float(np.max(np.abs(d)))

    def _record(
        self,
        rec: Recorder,
        t_ns: int,
        frame: Frame,
        detections: Detections,
        obs: Observation,
        cmd: Command,
        velocity: np.ndarray,
        error_px: float,
    ) -> None:
        if frame.image is not None:
            rec.image(t_ns, frame.image)
        rec.calibration(t_ns, self.true_intrinsics)
        rec.annotations(t_ns, obs.uv, self.goal.uv_star)
        if frame.cMo_true is not None:
            rec.transform(topics.TF_CAMERA, t_ns, topics.FRAME_WORLD, topics.FRAME_CAMERA, self.robot.wMc)
            rec.transform(topics.TF_TARGET, t_ns, topics.FRAME_CAMERA, topics.FRAME_TARGET, frame.cMo_true)
        rec.write_json(
            topics.FEATURES,
            t_ns,
            {
                "frame": frame.index,
                "t": frame.t,
                "indices": obs.indices.tolist(),
                "tag_ids": [int(i) for i in detections.ids],
                "uv": obs.uv.tolist(),
                "uv_star": self.goal.uv_star.tolist(),
                "tracker_path": detections.path,
            },
        )
        rec.write_json(
            topics.ERROR,
            t_ns,
            {
                "frame": frame.index,
                "t": frame.t,
                "error": cmd.error.tolist(),
                "norm": float(np.linalg.norm(cmd.error)) if cmd.error.size else 0.0,
                "max_px": _nan_to_none(error_px),
            },
        )
        rec.write_json(
            topics.COMMAND,
            t_ns,
            {
                "frame": frame.index,
                "t": frame.t,
                "velocity": [float(x) for x in velocity],
                "status": cmd.status,
                "condition_number": _nan_to_none(cmd.condition_number),
                "law": self.law.name,
            },
        )


def run_scenario(scenario: Scenario, out: str | Path | None = None) -> RunSummary:
    """Run ``scenario``, recording to ``out`` (an MCAP path) when given."""
    recorder = Recorder(out) if out is not None else None
    try:
        return ServoLoop(scenario, recorder).run()
    finally:
        if recorder is not None:
            recorder.close()
