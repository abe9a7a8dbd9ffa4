"""IBVS on image points (Chaumette 1998, seed 001, eq. (1)-(4); Chaumette & Malis 2000, seed 000, eq. (1)-(3)).

Task error e = s - s* with s the normalized coordinates of the points; the law is v = -lambda L^+ e (seed 001,
eq. (3) with a proportional gain), with the interaction matrix L (seed 001, eq. (2)) chosen as

- ``"current"``: L(s(t), Z(t)), the current features and depths;
- ``"desired"``: L(s*, Z*), constant, computed at the desired position with the controller's Z^*;
- ``"mean"``: (L(s(t), Z(t)) + L(s*, Z*)) / 2.

Depth Z(t) (scenario key ``depth``): ``"true"`` (simulation only), ``"pose"`` (pose of the known planar target,
:func:`vsp.features.planar_pose.planar_poses`: homography then Gauss-Newton, N runs at once),
``"homography"`` (Z = rho d^*, rho = Z/d* from the homography between the current and the desired image, seed 003
eq. (5), d^* the controller's estimate) or ``"desired"`` (the constant Z^*).

The law is written over a leading batch dimension (:meth:`IBVSPoints.compute_batch`: (N, m, 2) points, (N, 2m, 6)
matrices, :func:`vsp.control.task.solve_task`); the live :meth:`IBVSPoints.compute` is its N = 1 case.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, ServoSettings, single_command
from vsp.control.registry import DEPTHS, INTERACTIONS
from vsp.control.task import BatchCommand, BatchedLaw, pinv_batch, solve_task
from vsp.features.observation import BatchObservation, Observation
from vsp.features.partial_pose import DegenerateGeometry, PartialPoseEstimator
from vsp.features.points import point_interaction_matrix


def check_interaction_and_depth(interaction: str, depth: str) -> None:
    """Raise ValueError naming the option when ``interaction`` or ``depth`` is not one the IBVS laws know."""
    if interaction not in INTERACTIONS:
        raise ValueError(f"interaction must be current, desired or mean, got {interaction!r}")
    if depth not in DEPTHS:
        raise ValueError(f"depth must be one of {', '.join(DEPTHS)}, got {depth!r}")


class IBVSPoints(ControlLaw, BatchedLaw):
    """v = -lambda L^+ (s - s*) on the target's points.

    Parameters
    ----------
    goal:
        Desired features.
    gain:
        lambda (1/s); ignored when ``settings`` is given.
    interaction:
        ``"current"``, ``"desired"`` or ``"mean"``.
    depth:
        Depth source for L(s(t), Z(t)): ``"true"``, ``"pose"``, ``"homography"`` or ``"desired"``.
    max_condition_number:
        Above it the law stops the robot with status ``"singular"``; ignored when ``settings`` is given.
    settings:
        Gain (constant or adaptive), condition bound and saturation (default: constant ``gain``).
    """

    name = "ibvs"

    def __init__(
        self,
        goal: Goal,
        gain: float = 0.5,
        interaction: str = "current",
        depth: str = "pose",
        max_condition_number: float = 1e6,
        settings: ServoSettings | None = None,
    ) -> None:
        check_interaction_and_depth(interaction, depth)
        self.goal = goal
        self.settings = settings if settings is not None else ServoSettings.constant(gain, max_condition_number)
        self.interaction = interaction
        self.depth = depth
        self._xy_star = goal.xy_star
        self._Z_star = goal.Z_star
        self._L_star_all = point_interaction_matrix(self._xy_star, self._Z_star)
        self._L_star_inverse = pinv_batch(self._L_star_all[None])
        st = self.settings
        self._task = (st.gain, st.max_condition_number, st.max_linear_velocity, st.max_angular_velocity)
        self._partial_pose = (
            PartialPoseEstimator("homography", goal.uv_star) if depth == "homography" and interaction != "desired"
            else None
        )

    def reset(self) -> None:
        if self._partial_pose is not None:
            self._partial_pose.reset()

    @property
    def batchable(self) -> bool:
        """True when :meth:`compute_batch` serves this law: it keeps no state between frames (the homography depth
        keeps the plane normal of its run, so that law is stepped run by run)."""
        return self._partial_pose is None

    def depths(self, obs: Observation) -> np.ndarray:
        """Z(t) of the measured points from the law's depth source."""
        if self.depth == "homography":
            assert self._partial_pose is not None
            pp = self._partial_pose.estimate(obs)
            xy_star = self._xy_star[obs.indices]
            return pp.depth_ratio(xy_star) * pp.rho_star(xy_star) * self.goal.d_star
        return obs.depths(self.depth, self._Z_star)

    def interaction_matrix(self, obs: Observation) -> np.ndarray:
        """The (2m, 6) matrix the law inverts for the points seen in ``obs``."""
        L_star = self._L_star_all[_rows(obs.indices)]
        if self.interaction == "desired":
            return L_star
        Z = self.depths(obs)
        if np.any(~np.isfinite(Z)) or np.any(Z <= 0.0):
            raise _NonPositiveDepth(Z)
        L = point_interaction_matrix(obs.xy, Z)
        return L if self.interaction == "current" else 0.5 * (L + L_star)

    def compute(self, obs: Observation, t: float) -> Command:
        """The N = 1 case of :meth:`compute_batch` (the homography depth estimated here, with the law's state)."""
        batch = BatchObservation.of(obs)
        if self._partial_pose is None or self.interaction == "desired":
            return single_command(self._command(batch))
        try:
            Z = self.depths(obs)[None]
        except DegenerateGeometry as e:
            error = (obs.xy - self._xy_star[obs.indices]).reshape(-1)
            return Command.stop(error, "singular", reason=str(e))
        return single_command(self._command(batch, Z, np.full(1, "", dtype=object)))

    def compute_batch(self, obs: BatchObservation, t: np.ndarray | float = 0.0) -> BatchCommand:
        """The commands of N runs (``batchable`` laws only): ``v = -lambda L^+ (s - s*)`` for each."""
        if not self.batchable:
            raise ValueError("IBVS with depth = 'homography' keeps per-run state: step it run by run")
        return self._command(obs)

    def _command(
        self, obs: BatchObservation, Z: np.ndarray | None = None, no_depth: np.ndarray | None = None
    ) -> BatchCommand:
        idx = obs.indices
        n = len(obs)
        error = (obs.xy - self._xy_star[idx]).reshape(n, -1)
        L_star = self._L_star_all[_rows(idx)] if len(idx) != len(self._xy_star) else self._L_star_all
        if self.interaction == "desired":
            if len(idx) != len(self._xy_star):
                return solve_task(np.broadcast_to(L_star, (n,) + L_star.shape), error, *self._task)
            # L(s*, Z*) is constant: inverted once (the same pseudo-inverse, bit for bit, as inverting it each time)
            return solve_task(L_star[None], error, *self._task, inverse=self._L_star_inverse)
        if Z is None:
            Z, no_depth = obs.depths(self.depth, self._Z_star)
        assert no_depth is not None
        with np.errstate(invalid="ignore"):
            bad = np.asarray(~(Z > 0.0).all(axis=1))  # nan compares False
        if bad.any():
            no_pose = no_depth != ""
            bad_depth = bad & ~no_pose
            min_depth = np.where(bad_depth, np.min(Z, axis=1), np.nan)
            Z = np.where(bad[:, None], 1.0, Z)
        L = point_interaction_matrix(obs.xy, Z)
        if self.interaction == "mean":
            L = 0.5 * (L + L_star)
        cmd = solve_task(L, error, *self._task)
        if bad.any():
            cmd.stop(no_pose, "singular", no_depth[no_pose])
            cmd.stop(bad_depth, "singular", "depth <= 0")
            if bad_depth.any():
                cmd.extras["min_depth"] = min_depth
        return cmd


def _rows(indices: np.ndarray) -> np.ndarray:
    """Rows (2m,) of a stacked point interaction matrix for the points ``indices``."""
    return np.stack([2 * indices, 2 * indices + 1], axis=1).reshape(-1)


class _NonPositiveDepth(Exception):
    def __init__(self, depths: np.ndarray) -> None:
        super().__init__("depth <= 0")
        self.depths = depths


def make(scenario: Any, goal: Goal) -> ControlLaw:
    return IBVSPoints(
        goal,
        interaction=scenario.interaction,
        depth=scenario.depth,
        settings=ServoSettings.from_scenario(scenario),
    )
