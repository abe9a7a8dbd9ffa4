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

Each run plans at its first frame (run by run: the planner is an iterative search), then the plans of N runs are
tracked together (:meth:`PlannedIBVS.compute_batch`, the samples of every run's plan stacked in
:class:`PlannedRuns`); the live ``compute`` is the N = 1 case.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.control.base import BatchedControlLaw, Goal
from vsp.control.task import BatchCommand, pinv_batch, solve_task
from vsp.features.observation import BatchObservation, Observation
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
from vsp.run_states import RunStates

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

TARGET_MODELS = ("known", "planar")
FEED_FORWARD = ("backward", "forward")
MAX_DRAWN_VERTICES = 100
VELOCITY_HEADROOM = 0.8  # planned velocities use at most this fraction of the [safety] saturation bounds


@dataclass
class PlannedRuns(RunStates):
    """Each run's plan: the samples of its timed plan stacked over the runs, padded to the longest (the padding is
    never read: :meth:`at` holds a plan at its own last sample).

    Attributes
    ----------
    planned:
        (N,) True once the run has its plan.
    t_start:
        (N,) the run's time at its first frame (the plan's t = 0).
    plan:
        (N,) the :class:`~vsp.planning.planner.TimedPlan` of each run (None before), for the recording.
    planning_time_s:
        (N,) how long planning took (nan before).
    planning_error:
        (N,) why the last attempt to plan failed ('' if none did).
    length:
        (N,) samples in each run's plan (0 before).
    t, xy, depth:
        (N, K) sample times, (N, K, n, 2) planned normalized coordinates, (N, K, n) planned depths.
    """

    planned: NDArray[np.bool_]
    t_start: Array
    plan: NDArray[np.object_]
    planning_time_s: Array
    planning_error: NDArray[np.object_]
    length: NDArray[np.int64]
    t: Array
    xy: Array
    depth: Array

    @staticmethod
    def empty(n: int, n_points: int) -> "PlannedRuns":
        return PlannedRuns(np.zeros(n, dtype=bool), np.zeros(n), np.full(n, None, dtype=object), np.full(n, np.nan),
                           np.full(n, "", dtype=object), np.zeros(n, dtype=np.int64), np.zeros((n, 1)),
                           np.zeros((n, 1, n_points, 2)), np.zeros((n, 1, n_points)))

    def padded(self, k: int) -> "PlannedRuns":
        """These runs with room for ``k`` samples (a copy if they had fewer)."""
        extra = k - self.t.shape[1]
        if extra <= 0:
            return self
        pad = [(0, 0), (0, extra)]
        return PlannedRuns(self.planned, self.t_start, self.plan, self.planning_time_s, self.planning_error,
                           self.length, np.pad(self.t, pad, mode="edge"), np.pad(self.xy, pad + [(0, 0)] * 2,
                           mode="edge"), np.pad(self.depth, pad + [(0, 0)], mode="edge"))

    def appended(self, other: "PlannedRuns") -> "PlannedRuns":
        k = max(self.t.shape[1], other.t.shape[1])
        return RunStates.appended(self.padded(k), other.padded(k))

    def assign(self, rows: NDArray[Any], other: RunStates) -> None:
        assert isinstance(other, PlannedRuns)
        k = max(self.t.shape[1], other.t.shape[1])
        if k > self.t.shape[1]:
            grown = self.padded(k)
            self.t, self.xy, self.depth = grown.t, grown.xy, grown.depth
        RunStates.assign(self, rows, other.padded(k))

    def store(self, j: int, plan: TimedPlan, t_start: float, planning_time_s: float) -> None:
        """Make ``plan`` run ``j``'s."""
        k = len(plan.t)
        if k > self.t.shape[1]:
            grown = self.padded(k)
            self.t, self.xy, self.depth = grown.t, grown.xy, grown.depth
        self.planned[j], self.t_start[j], self.plan[j] = True, t_start, plan
        self.planning_time_s[j], self.planning_error[j], self.length[j] = planning_time_s, "", k
        self.t[j, :k], self.xy[j, :k], self.depth[j, :k] = plan.t, plan.xy, plan.depth
        self.t[j, k:], self.xy[j, k:], self.depth[j, k:] = plan.t[-1], plan.xy[-1], plan.depth[-1]

    def at(self, tau: Array) -> tuple[Array, Array]:
        """(N, n, 2) s*(tau) and (N, n) Z*(tau) of each run at its plan time ``tau`` (N,), linearly interpolated
        between samples, held at the ends (:meth:`vsp.planning.planner.TimedPlan.at` for each run)."""
        rows = np.arange(len(tau))
        last = np.maximum(self.length - 1, 0)
        t0, t_end = self.t[:, 0], self.t[rows, last]
        dt = np.where(self.length > 1, self.t[:, min(1, self.t.shape[1] - 1)] - t0, 1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.clip(np.minimum(np.floor_divide(tau, dt), self.length - 2), 0, None).astype(np.int64)
            w = (tau - self.t[rows, k]) / dt
        # held at the ends: both samples the end one, weight 0 ((1 - 0) a + 0 a = a)
        start, end = tau <= t0, tau >= t_end
        held = start | end
        k = np.where(start, 0, np.where(end, last, k))
        k1 = np.where(held, k, np.minimum(k + 1, self.t.shape[1] - 1))
        w = np.where(held, 0.0, w)
        xy = (1.0 - w)[:, None, None] * self.xy[rows, k] + w[:, None, None] * self.xy[rows, k1]
        depth = (1.0 - w)[:, None] * self.depth[rows, k] + w[:, None] * self.depth[rows, k1]
        return xy, depth


class PlannedIBVS(BatchedControlLaw):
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
    def initial_state(self, n: int) -> RunStates:
        return PlannedRuns.empty(n, len(self.goal.target.points))

    def _live(self, field: str) -> Any:
        state = self.live_state
        return getattr(state, field)[0] if isinstance(state, PlannedRuns) else None

    @property
    def plan(self) -> TimedPlan | None:
        """The live run's plan (None before its first frame)."""
        plan: TimedPlan | None = self._live("plan")
        return plan

    @property
    def planning_time_s(self) -> float:
        """How long the live run's planning took (nan before)."""
        value = self._live("planning_time_s")
        return math.nan if value is None else float(value)

    @property
    def planning_error(self) -> str:
        """Why the live run's last attempt to plan failed ('' if none did)."""
        return str(self._live("planning_error") or "")

    def planned_image_paths(self) -> list[Array] | None:
        """The planned trajectory of every point in pixels, one polyline per point (at most
        ``MAX_DRAWN_VERTICES`` vertices, first and last included, for drawing), or None before planning."""
        plan = self.plan
        if plan is None:
            return None
        n = len(plan.t)
        keep = np.unique(np.linspace(0, n - 1, min(n, MAX_DRAWN_VERTICES)).round().astype(int))
        return [plan.uv[keep, j].copy() for j in range(plan.uv.shape[1])]

    def plan_record(self) -> dict[str, Any] | None:
        """The plan as plain data (for the recording), or None before planning."""
        p = self.plan
        if p is None:
            return None
        return {
            "target": self.target,
            "t_start": float(self._live("t_start")),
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

    def make_plan(self, obs: Observation) -> tuple[TimedPlan, float]:
        """The plan from the first observation of a run, and the seconds planning took."""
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
        elapsed = time.perf_counter() - start
        log.debug(
            "planned %d steps (%d repulsive) in %.1f ms; min planned margin %.1f px",
            plan.path.steps, plan.path.repulsive_steps, elapsed * 1e3, plan.min_margin_px,
        )
        return plan, elapsed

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
    def _plan_new_runs(self, obs: BatchObservation, state: PlannedRuns, t: Array) -> NDArray[np.bool_]:
        """Plan the runs of ``obs`` that have no plan yet (run by run); (N,) True where planning failed."""
        failed = np.zeros(len(obs), dtype=bool)
        for j in np.flatnonzero(~state.planned):
            try:
                plan, elapsed = self.make_plan(obs.run(int(j)))
            except (PlanningError, ValueError, RuntimeError) as e:
                state.planning_error[j] = str(e)
                failed[j] = True
                continue
            state.store(int(j), plan, float(t[j]), elapsed)
        return failed

    def compute_batch(
        self, obs: BatchObservation, t: np.ndarray | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands of N runs, each tracking its own plan (``state``: :meth:`initial_state`, the plans made at
        each run's first frame)."""
        if not isinstance(state, PlannedRuns):
            raise TypeError("the planned law needs each run's PlannedRuns (initial_state)")
        idx = obs.indices
        n = len(obs)
        t = np.broadcast_to(np.asarray(t, dtype=float), (n,))
        failed = self._plan_new_runs(obs, state, t)
        rows = np.stack([2 * idx, 2 * idx + 1], axis=1).reshape(-1)
        tau = t - state.t_start
        t_end = state.t[np.arange(n), np.maximum(state.length - 1, 0)]
        tracking = ~failed & (tau <= t_end + 1e-9)
        xy_k, Z_k = state.at(tau)
        # After the plan: L(s*, Z^*) with the taught Z^*, not the plan's last depths: for the planar target those
        # are rho d^* with the normal n^* of the first homography, which calibration errors can turn by tens of
        # degrees (depths 1.5-2 times too large on seed 002's scene with 20 % focal errors, and a final loop with
        # an eigenvalue of negative real part: it drifted instead of converging)
        xy_k = np.where(tracking[:, None, None], xy_k, self._xy_star)
        Z_k = np.where(tracking[:, None], Z_k, self._Z_star)
        L = point_interaction_matrix(xy_k, Z_k)[:, rows]
        error = (obs.xy - xy_k[:, idx]).reshape(n, -1)
        P, cond = pinv_batch(L)
        feed_forward = np.zeros((n, 6))
        g = np.flatnonzero(tracking)
        if len(g):
            if self.feed_forward == "backward":  # the seed's estimate (s*_k - s*_{k-1}) / dt, through L(s*_k)
                xy_prev, _ = state.select(g).at(tau[g] - self.dt)
                ds, P_ff = xy_k[g] - xy_prev, P[g]
            else:  # (s*_{k+1} - s*_k) / dt through L at the middle of the period (second-order accurate)
                ahead = state.select(g)
                xy_next, _ = ahead.at(tau[g] + self.dt)
                xy_mid, Z_mid = ahead.at(tau[g] + 0.5 * self.dt)
                ds, P_ff = xy_next - xy_k[g], pinv_batch(point_interaction_matrix(xy_mid, Z_mid)[:, rows])[0]
            ds_dt = ds[:, idx].reshape(len(g), -1) / self.dt
            feed_forward[g] = (P_ff @ ds_dt[:, :, None])[:, :, 0]
        gain = np.where(tracking, self.gain, self.final_gain)
        cmd = solve_task(L, error, gain, self.max_condition_number, self.max_linear_velocity,
                         self.max_angular_velocity, feed_forward=feed_forward, inverse=(P, cond))
        if failed.any():
            cmd.error[failed] = (obs.xy[failed] - self._xy_star[idx]).reshape(int(failed.sum()), -1)
            reasons = np.array([f"planning failed: {e}" for e in state.planning_error[failed]], dtype=object)
            cmd.stop(failed, "planning_failed", reasons)
        if n == 1:  # the recording's view of the live run (vsp.Tracking); the atlas records none
            uv_k = self.goal.intrinsics.to_pixels(xy_k[0, idx])
            error_px = obs.uv[0] - uv_k
            cmd.extras["tracking"] = [None if failed[0] else {
                "phase": "tracking" if tracking[0] else "final",
                "t_plan": float(tau[0]),
                "indices": idx.tolist(),
                "uv_planned": uv_k.tolist(),
                "error_px": error_px.tolist(),
                "max_px": float(np.max(np.abs(error_px))) if len(idx) else 0.0,
            }]
        return cmd


def _d_star(goal: Goal) -> float:
    """The controller's d^*: the goal's estimate when it has one, else the plane distance in its desired pose."""
    d = getattr(goal, "d_star", None)
    if d is not None:
        return float(d)
    return abs(float(goal.cdMo[:3, 2] @ goal.cdMo[:3, 3]))


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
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
