"""IBVS tracking of planned image trajectories (Mezouar & Chaumette 2000, seed 002, Section 4).

At the first frame the law plans the image trajectories s*(t) of every target point from the initial image to the
desired one (:mod:`vsp.planning`), then tracks them with the task function e = L^+ (s(t) - s*(t)) (seed eq. (14)):

    v = -lambda L^+ (s_k - s*_k) + L^+ (s*_k - s*_{k-1}) / dt        (seed, discretized law after eq. (16))

with L = L(s*_k, Z*_k) (known target: Z*_k from the planned configuration and the model) or L(s*_k, d^*) (unknown
planar target: Z*_k = rho_k d^*).

The seed estimates ds*/dt by the backward difference (s*_k - s*_{k-1}) / dt (``planning.feed_forward =
"backward"``, the default). The command computed at t_k moves the camera over [t_k, t_k + dt], so the error obeys
e_{k+1} = (1 - lambda dt) e_k - (s*_{k+1} - 2 s*_k + s*_{k-1}) + O(dt^2): the plan's acceleration stays as a
tracking lag of about s*'' dt / lambda. As the whole plan is known in advance, ``"forward"`` uses the motion over
the coming period, L(s*_{k+1/2}, Z*_{k+1/2})^+ (s*_{k+1} - s*_k) / dt, with L taken at the middle of the period so
that the chord s*_{k+1} - s*_k matches the camera's constant-velocity motion to second order (L(s*_k)^+ leaves a
first-order error that the feedback turns into a lag of a few pixels at lambda = 0.5). The feedback term always
uses L(s*_k, Z*_k) as in the seed. ``docs/planning.md`` gives the measured tracking errors of both. Features are
normalized coordinates (the controller's intrinsics). Once the plan
has ended the law servoes on the desired features s* with the small gain ``planning.final_gain`` and
L = L(s*, Z^*), Z^* the taught desired depths (the goal's, as law ``ibvs`` with ``interaction = "desired"``):
"servoing is prolonged with a small gain and a constant reference" (seed Section 5).

Where the start Y_i comes from (``planning.target``):

- ``"known"``: the poses of the target estimated from the initial and the desired images (vpPose, controller's
  intrinsics): c*Mc = c*Mo (cMo)^-1 (seed Section 2);
- ``"planar"``: the homography between the desired and the initial images, p ~ G p*, H = A^-1 G A decomposed into
  cRc*, ct_c*/d*, n* (seed Section 3, eq. (6)-(7)); the depth estimate d^* is the goal's ``d_star`` (the scenario's
  ``errors.depth_factor`` times the true one).
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.control.base import Command, ControlLaw, Goal, damped_pinv
from vsp.control.gain import saturate_velocity
from vsp.features.observation import Observation
from vsp.features.points import point_interaction_matrix
from vsp.planning.planner import (
    PlannerSettings,
    PlanningError,
    TimedPlan,
    plan_image_trajectories,
    planned_camera_velocities,
    resample_in_time,
)
from vsp.planning.scene import KnownTargetScene, PlanarTargetScene, PlanningScene

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

TARGET_MODELS = ("known", "planar")
FEED_FORWARD = ("backward", "forward")
MAX_DRAWN_VERTICES = 100
VELOCITY_HEADROOM = 0.8  # planned velocities use at most this fraction of the [safety] saturation bounds


class PlannedIBVS(ControlLaw):
    """Plan the image trajectories at the first frame, then track them by IBVS with a feed-forward term.

    Parameters
    ----------
    goal:
        Desired features (and, for ``target = "known"``, the desired pose of the target).
    gain:
        lambda (1/s) of the tracking.
    dt:
        Camera period (s): the plan is sampled at it and the feed-forward term divides by it.
    planner:
        Planner settings (margin, influence distance, alpha, step, max steps).
    duration_s:
        Time the planned trajectories take.
    final_gain:
        Gain of the servo on s* once the plan has ended.
    target:
        ``"known"`` or ``"planar"`` (see the module doc).
    feed_forward:
        ``"backward"``: the seed's L(s*_k)^+ (s*_k - s*_{k-1}) / dt; ``"forward"``: L(s*_{k+1/2})^+ (s*_{k+1} - s*_k)
        / dt, the planned motion over the period the command is applied (see the module doc).
    max_condition_number:
        Above it the law stops the robot with status ``"singular"``.
    max_linear_velocity, max_angular_velocity:
        Saturation of the command (m/s, rad/s; 0 = none). The plan is stretched in time beyond ``duration_s`` when
        it would ask for more than ``VELOCITY_HEADROOM`` of them (a saturated command would fall behind the plan).
    """

    name = "planned"

    def __init__(
        self,
        goal: Goal,
        gain: float,
        dt: float,
        planner: PlannerSettings = PlannerSettings(),
        duration_s: float = 10.0,
        final_gain: float = 0.3,
        target: str = "known",
        feed_forward: str = "backward",
        max_condition_number: float = 1e6,
        max_linear_velocity: float = 0.0,
        max_angular_velocity: float = 0.0,
    ) -> None:
        if target not in TARGET_MODELS:
            raise ValueError(f"planning target must be one of {', '.join(TARGET_MODELS)}, got {target!r}")
        if feed_forward not in FEED_FORWARD:
            raise ValueError(f"feed_forward must be one of {', '.join(FEED_FORWARD)}, got {feed_forward!r}")
        for name, value in (("gain", gain), ("dt", dt), ("duration_s", duration_s), ("final_gain", final_gain)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        self.goal = goal
        self.gain = float(gain)
        self.dt = float(dt)
        self.planner = planner
        self.duration_s = float(duration_s)
        self.final_gain = float(final_gain)
        self.target = target
        self.feed_forward = feed_forward
        self.max_condition_number = float(max_condition_number)
        self.max_linear_velocity = float(max_linear_velocity)
        self.max_angular_velocity = float(max_angular_velocity)
        self._xy_star = goal.xy_star
        self._Z_star = goal.Z_star  # the taught Z^*, as law ibvs with interaction "desired"
        self.reset()

    # -- state -----------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the plan: the next frame plans again from what it sees."""
        self.plan: TimedPlan | None = None
        self.planning_time_s: float = math.nan
        self.planning_error: str = ""
        self._t_start = 0.0

    def planned_image_paths(self) -> list[Array] | None:
        """The planned trajectory of every point in pixels, one polyline per point (at most
        ``MAX_DRAWN_VERTICES`` vertices, first and last included, for drawing), or None before planning."""
        if self.plan is None:
            return None
        n = len(self.plan.t)
        keep = np.unique(np.linspace(0, n - 1, min(n, MAX_DRAWN_VERTICES)).round().astype(int))
        return [self.plan.uv[keep, j].copy() for j in range(self.plan.uv.shape[1])]

    def plan_record(self) -> dict[str, Any] | None:
        """The plan as plain data (for the recording), or None before planning."""
        p = self.plan
        if p is None:
            return None
        return {
            "target": self.target,
            "t_start": self._t_start,
            "duration_s": p.duration,
            "dt": self.dt,
            "planning_time_ms": self.planning_time_s * 1e3,
            "steps": p.path.steps,
            "repulsive_steps": p.path.repulsive_steps,
            "margin_px": self.planner.margin_px,
            "min_margin_px": p.min_margin_px,
            "Y_initial": p.path.Y[0].tolist(),
            "t": p.t.tolist(),
            "uv": p.uv.tolist(),
        }

    # -- planning --------------------------------------------------------------------------------------------------
    def _scene(self, obs: Observation) -> tuple[PlanningScene, Array]:
        """The planning scene and Y_i from the first observation and the goal."""
        g = self.goal
        if self.target == "known":
            return KnownTargetScene.from_poses(obs.pose(), g.cdMo, g.target.points)
        from vsp.features.homography import HomographyDecomposition  # needs the native homography functions

        uv_star = g.uv_star[obs.indices]
        decomposition = HomographyDecomposition.from_pixels(uv_star, obs.uv, g.intrinsics)
        d_star = _d_star(g)
        return PlanarTargetScene.from_homography(
            decomposition.R, decomposition.t_over_d, decomposition.n_star, self._xy_star, d_star
        )

    def _make_plan(self, obs: Observation, t: float) -> None:
        if not obs.complete:
            raise PlanningError("the first frame must show every target point to plan their trajectories")
        start = time.perf_counter()
        scene, Y_initial = self._scene(obs)
        cam = self.goal.intrinsics
        plan = plan_image_trajectories(scene, Y_initial, cam, self.planner, self.duration_s, self.dt)
        stretch = self._stretch_for_velocity_limits(plan, scene)
        if stretch > 1.0:
            log.info("plan stretched from %.2f s to %.2f s to stay within the velocity limits", plan.duration,
                     plan.duration * stretch)
            plan = resample_in_time(plan.path, scene, cam, plan.duration * stretch, self.dt)
        self.planning_time_s = time.perf_counter() - start
        self.plan = plan
        self._t_start = float(t)
        log.info(
            "planned %d steps (%d repulsive) in %.1f ms; min planned margin %.1f px",
            plan.path.steps, plan.path.repulsive_steps, self.planning_time_s * 1e3, plan.min_margin_px,
        )

    def _stretch_for_velocity_limits(self, plan: TimedPlan, scene: PlanningScene) -> float:
        """How much longer the plan must take for its camera velocities to stay within ``VELOCITY_HEADROOM`` of the
        saturation bounds (the rest is left to the feedback); 1 without bounds. Planned velocities scale as
        1 / duration (min-jerk time scaling)."""
        if self.max_linear_velocity <= 0.0 and self.max_angular_velocity <= 0.0 or len(plan.t) < 2:
            return 1.0
        T = planned_camera_velocities(plan, scene)
        stretch = 1.0
        if self.max_linear_velocity > 0.0:
            peak = float(np.linalg.norm(T[:, :3], axis=1).max())
            stretch = max(stretch, peak / (VELOCITY_HEADROOM * self.max_linear_velocity))
        if self.max_angular_velocity > 0.0:
            peak = float(np.linalg.norm(T[:, 3:], axis=1).max())
            stretch = max(stretch, peak / (VELOCITY_HEADROOM * self.max_angular_velocity))
        return stretch

    # -- control ---------------------------------------------------------------------------------------------------
    def compute(self, obs: Observation, t: float) -> Command:
        idx = obs.indices
        if self.plan is None:
            try:
                self._make_plan(obs, t)
            except (PlanningError, ValueError, RuntimeError) as e:
                self.planning_error = str(e)
                error = (obs.xy - self._xy_star[idx]).reshape(-1)
                return Command.stop(error, "planning_failed", reason=f"planning failed: {e}")
        plan = self.plan
        assert plan is not None
        tau = float(t) - self._t_start
        rows = np.stack([2 * idx, 2 * idx + 1], axis=1).reshape(-1)
        if tau <= plan.t[-1] + 1e-9:
            xy_k, Z_k = plan.at(tau)
            L = point_interaction_matrix(xy_k, Z_k)[rows]
            error = (obs.xy - xy_k[idx]).reshape(-1)
            if self.feed_forward == "backward":  # the seed's estimate (s*_k - s*_{k-1}) / dt, through L(s*_k)
                xy_prev, _ = plan.at(tau - self.dt)
                ds = xy_k - xy_prev
                L_ff = None
            else:  # (s*_{k+1} - s*_k) / dt through L at the middle of the period (second-order accurate)
                xy_next, _ = plan.at(tau + self.dt)
                ds = xy_next - xy_k
                xy_mid, Z_mid = plan.at(tau + 0.5 * self.dt)
                L_ff = point_interaction_matrix(xy_mid, Z_mid)[rows]
            ds_dt = ds[idx].reshape(-1) / self.dt
            gain, phase = self.gain, "tracking"
        else:
            # L(s*, Z^*) with the taught Z^*, not the plan's last depths: for the planar target those are
            # rho d^* with the normal n^* of the first homography, which calibration errors can turn by tens of
            # degrees (depths 1.5-2 times too large on seed 002's scene with 20 % focal errors, and a final
            # loop with an eigenvalue of negative real part: it drifted instead of converging)
            xy_k, Z_k = self._xy_star, self._Z_star
            L = point_interaction_matrix(xy_k, Z_k)[rows]
            error = (obs.xy - xy_k[idx]).reshape(-1)
            ds_dt, L_ff = None, None
            gain, phase = self.final_gain, "final"
        cam = self.goal.intrinsics
        uv_k = cam.to_pixels(xy_k[idx])
        error_px = obs.uv - uv_k
        extras: dict[str, Any] = {
            "tracking": {
                "phase": phase,
                "t_plan": tau,
                "indices": idx.tolist(),
                "uv_planned": uv_k.tolist(),
                "error_px": error_px.tolist(),
                "max_px": float(np.max(np.abs(error_px))) if len(idx) else 0.0,
            }
        }
        L_pinv, cond = damped_pinv(L)
        if not np.isfinite(cond) or cond > self.max_condition_number:
            return Command.stop(error, "singular", cond, reason="ill-conditioned interaction matrix", **extras)
        velocity = -gain * L_pinv @ error
        if ds_dt is not None:
            velocity = velocity + (L_pinv if L_ff is None else damped_pinv(L_ff)[0]) @ ds_dt
        velocity, factor = saturate_velocity(velocity, self.max_linear_velocity, self.max_angular_velocity)
        extras["saturation"] = factor
        return Command(velocity, error, cond, "ok", extras)


def _d_star(goal: Goal) -> float:
    """The controller's d^*: the goal's estimate when it has one, else the plane distance in its desired pose."""
    d = getattr(goal, "d_star", None)
    if d is not None:
        return float(d)
    return abs(float(goal.cdMo[:3, 2] @ goal.cdMo[:3, 3]))


def make(scenario: Any, goal: Goal) -> ControlLaw:
    p = scenario.planning
    return PlannedIBVS(
        goal,
        scenario.gain,
        scenario.dt,
        PlannerSettings(
            alpha=p.alpha, step=p.step, max_steps=p.max_steps, margin_px=p.margin_px, influence_px=p.influence_px,
            repulsive=p.repulsive,
        ),
        duration_s=p.duration_s,
        final_gain=p.final_gain,
        target=p.target,
        feed_forward=p.feed_forward,
        max_condition_number=scenario.safety.max_condition_number,
        max_linear_velocity=scenario.safety.max_linear_velocity,
        max_angular_velocity=scenario.safety.max_angular_velocity,
    )
