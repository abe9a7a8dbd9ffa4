"""IBVS on image points (Chaumette 1998, seed 001, eq. (1)-(4); Chaumette & Malis 2000, seed 000, eq. (1)-(3)).

Task error e = s - s* with s the normalized coordinates of the points; the law is v = -lambda L^+ e (seed 001,
eq. (3) with a proportional gain), with the interaction matrix L (seed 001, eq. (2)) chosen as

- ``"current"``: L(s(t), Z(t)), the current features and depths;
- ``"desired"``: L(s*, Z*), constant, computed at the desired position with the controller's Z^*;
- ``"mean"``: (L(s(t), Z(t)) + L(s*, Z*)) / 2.

Depth Z(t) (scenario key ``depth``): ``"true"`` (simulation only), ``"pose"`` (pose of the known target),
``"homography"`` (Z = rho d^*, rho = Z/d* from the homography between the current and the desired image, seed 003
eq. (5), d^* the controller's estimate) or ``"desired"`` (the constant Z^*).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, ServoSettings, servo_command
from vsp.control.registry import DEPTHS, INTERACTIONS
from vsp.features.observation import Observation
from vsp.features.partial_pose import DegenerateGeometry, PartialPoseEstimator
from vsp.features.points import point_interaction_matrix


def check_interaction_and_depth(interaction: str, depth: str) -> None:
    """Raise ValueError naming the option when ``interaction`` or ``depth`` is not one the IBVS laws know."""
    if interaction not in INTERACTIONS:
        raise ValueError(f"interaction must be current, desired or mean, got {interaction!r}")
    if depth not in DEPTHS:
        raise ValueError(f"depth must be one of {', '.join(DEPTHS)}, got {depth!r}")


class IBVSPoints(ControlLaw):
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
        self._partial_pose = (
            PartialPoseEstimator("homography", goal.uv_star) if depth == "homography" and interaction != "desired"
            else None
        )

    def reset(self) -> None:
        if self._partial_pose is not None:
            self._partial_pose.reset()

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
        rows = np.stack([2 * obs.indices, 2 * obs.indices + 1], axis=1).reshape(-1)
        L_star = self._L_star_all[rows]
        if self.interaction == "desired":
            return L_star
        Z = self.depths(obs)
        if np.any(~np.isfinite(Z)) or np.any(Z <= 0.0):
            raise _NonPositiveDepth(Z)
        L = point_interaction_matrix(obs.xy, Z)
        return L if self.interaction == "current" else 0.5 * (L + L_star)

    def compute(self, obs: Observation, t: float) -> Command:
        error = (obs.xy - self._xy_star[obs.indices]).reshape(-1)
        try:
            L = self.interaction_matrix(obs)
        except _NonPositiveDepth as e:
            return Command.stop(error, "singular", reason="depth <= 0", min_depth=float(np.min(e.depths)))
        except DegenerateGeometry as e:
            return Command.stop(error, "singular", reason=str(e))
        return servo_command(L, error, self.settings)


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
