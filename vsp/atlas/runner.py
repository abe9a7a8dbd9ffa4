"""The lean ideal-feature runner: one atlas run with no recording and little per-iteration overhead.

It does what :class:`vsp.pipeline.loop.ServoLoop` does in ideal-feature mode (``features = "ideal"``), step for step:
project the target with the true intrinsics from the true pose, add the seeded pixel noise, build an
:class:`~vsp.features.observation.Observation` with the controller's intrinsics, call the law built by
:func:`vsp.control.registry.make_law`, and move the simulated camera by ``exp(v dt)``; but without frames, trackers,
recorders or wall-clock reads, and with the geometry inlined. Laws are never re-implemented here: every law in the
registry runs as it is. ``tests/test_atlas.py`` checks that both give the same run.

A run is a pure function of the sweep and the run index, so any engine, in any process, gives the same result.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.outcome import DIVERGED, INVALID_START, ITERATION_LIMIT, LOCAL_MINIMUM, OutcomeClassifier
from vsp.atlas.sampling import SampledPose, sample_pose
from vsp.atlas.sweep import Sweep, with_initial_pose
from vsp.camera import CameraIntrinsics
from vsp.control.base import Goal
from vsp.control.registry import make_law
from vsp.features.observation import Observation
from vsp.geometry import pose_error
from vsp.scenario import Scenario
from vsp.target import TargetModel

Array = NDArray[np.float64]

#: Columns of a result row, in file order.
COLUMNS = (
    "run", "pose", "law_index", "errors_index", "law", "errors", "seed",
    "distance_m", "rotation_deg", "tilt_deg", "axis_x", "axis_y", "axis_z", "lateral_x_m", "lateral_y_m",
    "straight_line_m", "outcome", "reason", "iterations", "initial_error_px", "final_error_px",
    "final_translation_error_m", "final_rotation_error_deg", "min_border_margin_px", "camera_path_length_m",
    "path_ratio", "max_target_distance_m", "max_condition_number", "min_velocity_ratio",
)


@dataclass
class RunOutcome:
    """The end of one run (the dynamic part of a result row)."""

    outcome: str
    reason: str
    iterations: int
    initial_error_px: float
    final_error_px: float
    final_translation_error_m: float
    final_rotation_error_deg: float
    min_border_margin_px: float
    camera_path_length_m: float
    max_target_distance_m: float
    max_condition_number: float
    min_velocity_ratio: float


def teach_goal(scenario: Scenario, target: TargetModel | None = None) -> Goal:
    """The goal exactly as :class:`~vsp.pipeline.loop.ServoLoop` teaches it for ``scenario`` (ideal features: the
    desired pixels, the desired pose estimated with the controller's intrinsics, the controller's Z*, d*), with
    ``target`` (an equal model) in place of the loop's."""
    from vsp.pipeline.loop import ServoLoop

    goal = ServoLoop(scenario).goal
    return goal if target is None else dataclasses.replace(goal, target=target)


def run_ideal(
    scenario: Scenario,
    goal: Goal,
    cMo: Array,
    local_minimum_ratio: float = 1e-2,
    local_minimum_patience: int = 10,
) -> RunOutcome:
    """Run ``scenario``'s law from ``cMo`` in ideal-feature mode until an outcome (see :mod:`vsp.atlas.outcome`).

    Parameters
    ----------
    scenario:
        The run's scenario (its ``pose.initial`` is not read; ``errors.seed`` seeds the pixel noise).
    goal:
        As :func:`teach_goal` gives it for this scenario (the same for every run of one error model).
    cMo:
        Initial true pose of the target in the camera frame.
    """
    target = goal.target
    points = target.points
    n = len(points)
    indices = np.arange(n, dtype=np.int64)
    true = scenario.camera.intrinsics
    px, py, u0, v0 = true.px, true.py, true.u0, true.v0
    w1, h1 = true.width - 1.0, true.height - 1.0
    ctrl: CameraIntrinsics = goal.intrinsics
    uv_star = goal.uv_star
    dt = scenario.dt
    noise_std = scenario.errors.pixel_noise_std
    rng = np.random.default_rng(scenario.errors.seed)
    stop_out_of_view = scenario.out_of_view == "stop"
    law = make_law(scenario, goal)
    gain = float(scenario.gain)
    classify = OutcomeClassifier(
        scenario.tolerance_px,
        scenario.safety.max_target_distance_m,
        gain,
        local_minimum_ratio,
        local_minimum_patience,
    )
    R = np.array(cMo[:3, :3], dtype=float)
    t = np.array(cMo[:3, 3], dtype=float)
    centroid_o = points.mean(axis=0)
    to_normalized = np.array([1.0 / ctrl.px, 1.0 / ctrl.py])
    path = 0.0
    min_margin = math.inf
    max_dist = -math.inf
    max_cond = -math.inf
    initial_error = math.nan
    error_px = math.nan
    outcome, reason = ITERATION_LIMIT, ""
    iterations = 0
    for k in range(scenario.max_iterations):
        iterations = k + 1
        P = points @ R.T + t
        Z = P[:, 2]
        c = R @ centroid_o + t
        max_dist = max(max_dist, math.sqrt(float(c @ c)))
        in_front = bool(Z.min() > 0.0)
        if in_front:
            uv = P[:, :2] / Z[:, None]
            uv *= (px, py)
            uv += (u0, v0)
            lo = uv.min(axis=0)
            hi = uv.max(axis=0)
            margin = min(float(lo[0]), float(lo[1]), w1 - float(hi[0]), h1 - float(hi[1]))
        else:
            margin = -math.inf
        min_margin = min(min_margin, margin)
        if not in_front or (stop_out_of_view and margin < 0.0):
            outcome = classify.before_motion(in_front, margin >= 0.0, stop_out_of_view, "ok", math.nan, math.nan, 0.0)
            reason = "a target point is behind the camera" if not in_front else "a target point left the image"
            break
        if noise_std > 0.0:
            uv = uv + rng.normal(0.0, noise_std, uv.shape)
        pose = np.empty((4, 4))
        pose[:3, :3] = R
        pose[:3, 3] = t
        pose[3] = (0.0, 0.0, 0.0, 1.0)
        cmd = law.compute(Observation(indices, uv, ctrl, target, cMo_true=pose), k * dt)
        d = uv - uv_star
        error_px = float(np.abs(d).max())
        if k == 0:
            initial_error = error_px
        cond = cmd.condition_number
        if cond > max_cond:
            max_cond = cond
        v = cmd.velocity
        ok = cmd.status == "ok"
        speed = math.sqrt(float(v @ v)) if ok else 0.0
        e = (d * to_normalized).ravel()
        classify.gain = float(cmd.extras.get("gain", gain)) if ok else gain
        decided = classify.before_motion(True, margin >= 0.0, stop_out_of_view, cmd.status, error_px,
                                         math.sqrt(float(e @ e)), speed)
        if decided is not None:
            outcome = decided
            if not ok:
                reason = str(cmd.extras.get("reason", cmd.status))
            elif decided == LOCAL_MINIMUM:
                reason = f"|v|/(gain |e|) = {classify.last_ratio:.2g} for {local_minimum_patience} iterations"
            break
        if not (math.isfinite(speed)):
            outcome, reason = DIVERGED, "velocity command is not finite"
            break
        R, t, step = _advance(R, t, v, dt)
        path += step
        target_dist = math.sqrt(float(t @ t))
        decided = classify.after_motion(target_dist)
        if decided is not None:
            outcome = decided
            reason = f"target distance {target_dist:.3g} m beyond {scenario.safety.max_target_distance_m} m"
            break
    final = np.eye(4)
    final[:3, :3], final[:3, 3] = R, t
    t_err, r_err = pose_error(final, scenario.pose.desired.cMo)
    return RunOutcome(
        outcome=outcome,
        reason=reason,
        iterations=iterations,
        initial_error_px=initial_error,
        final_error_px=error_px,
        final_translation_error_m=t_err,
        final_rotation_error_deg=r_err,
        min_border_margin_px=min_margin,
        camera_path_length_m=path,
        max_target_distance_m=max_dist,
        max_condition_number=max_cond if max_cond > -math.inf else math.nan,
        min_velocity_ratio=classify.min_ratio if classify.min_ratio < math.inf else math.nan,
    )


def _advance(R: Array, t: Array, v: Array, dt: float) -> tuple[Array, Array, float]:
    """``cMo <- exp(v dt)^-1 cMo`` (as :class:`vsp.robot.simulated.SimulatedRobot`) on (R, t); also returns the
    length of the camera's displacement.

    The formulas of :func:`vsp.geometry.exp_se3` written out with ``K^2 = w w^T - theta^2 I`` (K = [w]x):
    ``R = I + a K + b K^2``, ``V = I + b K + c K^2``, ``a = sin(theta)/theta``, ``b = (1 - cos(theta))/theta^2``,
    ``c = (theta - sin(theta))/theta^3`` (their limits 1, 1/2, 1/6 below theta = 1e-8, as there).
    """
    rx, ry, rz = float(v[0]) * dt, float(v[1]) * dt, float(v[2]) * dt
    wx, wy, wz = float(v[3]) * dt, float(v[4]) * dt, float(v[5]) * dt
    th2 = wx * wx + wy * wy + wz * wz
    theta = math.sqrt(th2)
    if theta < 1e-8:
        a, b, c = 1.0, 0.5, 1.0 / 6.0
    else:
        s, co = math.sin(theta), math.cos(theta)
        a, b, c = s / theta, (1.0 - co) / th2, (theta - s) / (th2 * theta)
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    Rc_T = np.array(
        [
            [1.0 + b * (xx - th2), a * wz + b * xy, -a * wy + b * xz],
            [-a * wz + b * xy, 1.0 + b * (yy - th2), a * wx + b * yz],
            [a * wy + b * xz, -a * wx + b * yz, 1.0 + b * (zz - th2)],
        ]
    )
    tx = (1.0 + c * (xx - th2)) * rx + (-b * wz + c * xy) * ry + (b * wy + c * xz) * rz
    ty = (b * wz + c * xy) * rx + (1.0 + c * (yy - th2)) * ry + (-b * wx + c * yz) * rz
    tz = (-b * wy + c * xz) * rx + (b * wx + c * yz) * ry + (1.0 + c * (zz - th2)) * rz
    return Rc_T @ R, Rc_T @ (t - (tx, ty, tz)), math.sqrt(tx * tx + ty * ty + tz * tz)


class SweepRunner:
    """Runs the runs of one sweep; caches per process what every run of a law x error model shares.

    Parameters
    ----------
    sweep:
        The sweep.
    """

    def __init__(self, sweep: Sweep) -> None:
        self.sweep = sweep
        self._scenarios: dict[tuple[int, int], Scenario] = {}
        self._goals: dict[tuple[int, int], Goal] = {}
        self._poses: dict[int, SampledPose] = {}
        base = sweep.scenario(0, 0)
        self.target = base.target.model  # its points are computed once (TargetModel caches them)
        self.true_intrinsics = base.camera.intrinsics
        self.cdMo = base.pose.desired.cMo

    def scenario(self, law: int, errors: int) -> Scenario:
        key = (law, errors)
        if key not in self._scenarios:
            self._scenarios[key] = self.sweep.scenario(law, errors)
        return self._scenarios[key]

    def goal(self, law: int, errors: int) -> Goal:
        key = (law, errors)
        if key not in self._goals:
            self._goals[key] = teach_goal(self.scenario(law, errors), self.target)
        return self._goals[key]

    def pose(self, index: int) -> SampledPose:
        if index not in self._poses:
            if len(self._poses) > 64:
                self._poses.clear()
            self._poses[index] = sample_pose(
                self.sweep.poses, index, self.sweep.seed, self.cdMo, self.target.points, self.true_intrinsics
            )
        return self._poses[index]

    def run_seed(self, index: int) -> int:
        """The pixel-noise seed of run ``index`` (from the sweep seed and the run index only)."""
        return int(np.random.SeedSequence([self.sweep.seed, 1, index]).generate_state(1)[0])

    def scenario_for(self, index: int) -> Scenario:
        """The full scenario of run ``index`` (sampled start, derived seed): ``vsp run`` on it replays the run."""
        key = self.sweep.run_key(index)
        return with_initial_pose(self.scenario(key.law, key.errors), self.pose(key.pose).spec, self.run_seed(index))

    def run(self, index: int) -> dict[str, Any]:
        """Result row of run ``index`` (keys :data:`COLUMNS`)."""
        key = self.sweep.run_key(index)
        pose = self.pose(key.pose)
        seed = self.run_seed(index)
        row: dict[str, Any] = {
            "run": index,
            "pose": key.pose,
            "law_index": key.law,
            "errors_index": key.errors,
            "law": self.sweep.laws[key.law].label,
            "errors": self.sweep.errors[key.errors].label,
            "seed": seed,
            "distance_m": pose.distance_m,
            "rotation_deg": pose.rotation_deg,
            "tilt_deg": pose.tilt_deg,
            "axis_x": float(pose.axis[0]),
            "axis_y": float(pose.axis[1]),
            "axis_z": float(pose.axis[2]),
            "lateral_x_m": float(pose.lateral_m[0]),
            "lateral_y_m": float(pose.lateral_m[1]),
            "straight_line_m": pose.straight_line_m,
        }
        if not pose.valid:
            end = RunOutcome(INVALID_START, "no draw put the whole target in view", 0, *([math.nan] * 9))
        else:
            scenario = with_initial_pose(self.scenario(key.law, key.errors), pose.spec, seed)
            end = run_ideal(
                scenario,
                self.goal(key.law, key.errors),
                pose.cMo,
                self.sweep.outcome.local_minimum_ratio,
                self.sweep.outcome.local_minimum_patience,
            )
        row.update(dataclasses.asdict(end))
        row["path_ratio"] = (
            end.camera_path_length_m / pose.straight_line_m if pose.straight_line_m > 1e-9 else math.nan
        )
        return {c: row[c] for c in COLUMNS}
