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
matrices, :func:`vsp.control.task.solve_task`); the live ``compute`` is its N = 1 case. The homography depth keeps
each run's observed plane normal (:class:`vsp.features.partial_pose.ObservedNormals`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import BatchedControlLaw, Goal, ServoSettings
from vsp.control.registry import DEPTHS, INTERACTIONS
from vsp.control.task import BatchCommand, pinv_batch, solve_task
from vsp.features.observation import BatchObservation
from vsp.features.partial_pose import PartialPoseEstimator
from vsp.features.points import point_interaction_matrix
from vsp.run_states import RunStates


def check_interaction_and_depth(interaction: str, depth: str) -> None:
    """Raise ValueError naming the option when ``interaction`` or ``depth`` is not one the IBVS laws know."""
    if interaction not in INTERACTIONS:
        raise ValueError(f"interaction must be current, desired or mean, got {interaction!r}")
    if depth not in DEPTHS:
        raise ValueError(f"depth must be one of {', '.join(DEPTHS)}, got {depth!r}")


class IBVSPoints(BatchedControlLaw):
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
        self.L_star_all = point_interaction_matrix(self._xy_star, self._Z_star)
        self._L_star_inverse = pinv_batch(self.L_star_all[None])
        st = self.settings
        self._task = (st.gain, st.max_condition_number, st.max_linear_velocity, st.max_angular_velocity)
        self._partial_pose = (
            PartialPoseEstimator("homography", goal.uv_star) if depth == "homography" and interaction != "desired"
            else None
        )

    def initial_state(self, n: int) -> RunStates | None:
        """The homography depth keeps each run's observed plane normal; the other sources keep nothing."""
        return None if self._partial_pose is None else self._partial_pose.initial_state(n)

    def depths(self, obs: BatchObservation, state: RunStates | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, m) Z(t) of the measured points from the law's depth source and (N,) why a run has none ('' where it
        has; its depths are then nan): the homography's Z = (Z/Z*) (Z*/d*) d^* with the controller's d^*."""
        if self.depth == "homography":
            assert self._partial_pose is not None
            pp = self._partial_pose.estimate_batch(obs, state)
            xy_star = self._xy_star[obs.indices][None]
            Z = pp.depth_ratio(xy_star) * pp.rho_star(xy_star) * self.goal.d_star
            return np.where((pp.failed != "")[:, None], np.nan, Z), pp.failed
        return obs.depths(self.depth, self._Z_star)

    def interaction_matrices(
        self, obs: BatchObservation, state: RunStates | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 2m, 6) the matrices the law inverts for the points seen in ``obs``, (N,) why a run has none ('' where
        it has: no depth, or a depth <= 0) and (N,) the smallest depth of a run stopped for a depth <= 0 (nan
        elsewhere)."""
        idx = obs.indices
        n = len(obs)
        L_star = self.L_star_all[_rows(idx)] if len(idx) != len(self._xy_star) else self.L_star_all
        if self.interaction == "desired":
            return np.broadcast_to(L_star, (n,) + L_star.shape), np.full(n, "", dtype=object), np.full(n, np.nan)
        Z, no_depth = self.depths(obs, state)
        with np.errstate(invalid="ignore"):
            bad = np.asarray(~(Z > 0.0).all(axis=1))  # nan compares False
        reason, min_depth = no_depth, np.full(n, np.nan)
        if bad.any():
            bad_depth = bad & (no_depth == "")
            min_depth = np.where(bad_depth, np.min(Z, axis=1), np.nan)
            reason = np.where(bad_depth, "depth <= 0", no_depth)
            Z = np.where(bad[:, None], 1.0, Z)
        L = point_interaction_matrix(obs.xy, Z)
        if self.interaction == "mean":
            L = 0.5 * (L + L_star)
        return L, reason, min_depth

    def compute_batch(
        self, obs: BatchObservation, t: np.ndarray | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands of N runs: ``v = -lambda L^+ (s - s*)`` for each."""
        idx = obs.indices
        n = len(obs)
        error = (obs.xy - self._xy_star[idx]).reshape(n, -1)
        if self.interaction == "desired" and len(idx) == len(self._xy_star):
            # L(s*, Z*) is constant: inverted once (the same pseudo-inverse, bit for bit, as inverting it each time)
            return solve_task(self.L_star_all[None], error, *self._task, inverse=self._L_star_inverse)
        L, reason, min_depth = self.interaction_matrices(obs, state)
        cmd = solve_task(L, error, *self._task)
        stopped = reason != ""
        if stopped.any():
            cmd.stop(stopped, "singular", reason[stopped])
            if not np.isnan(min_depth).all():
                cmd.extras["min_depth"] = min_depth
        return cmd


def _rows(indices: np.ndarray) -> np.ndarray:
    """Rows (2m,) of a stacked point interaction matrix for the points ``indices``."""
    return np.stack([2 * indices, 2 * indices + 1], axis=1).reshape(-1)


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
    return IBVSPoints(
        goal,
        interaction=scenario.interaction,
        depth=scenario.depth,
        settings=ServoSettings.from_scenario(scenario),
    )
