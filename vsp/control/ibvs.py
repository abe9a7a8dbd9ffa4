"""IBVS on image points (Chaumette 1998, seed 001, eq. (1)-(4); Chaumette & Malis 2000, seed 000, eq. (1)-(3)).

Task error e = s - s* with s the normalized coordinates of the points; the law is v = -lambda L^+ e (eq. (4) of
seed 001), with the interaction matrix L chosen as

- ``"current"``: L(s(t), Z(t)), the current features and depths;
- ``"desired"``: L(s*, Z*), constant, computed at the desired position;
- ``"mean"``: (L(s(t), Z(t)) + L(s*, Z*)) / 2.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, damped_pinv, register_law
from vsp.features.observation import Observation
from vsp.features.points import point_interaction_matrix


class IBVSPoints(ControlLaw):
    """v = -lambda L^+ (s - s*) on the target's points.

    Parameters
    ----------
    goal:
        Desired features.
    gain:
        lambda (1/s).
    interaction:
        ``"current"``, ``"desired"`` or ``"mean"``.
    depth:
        Depth source for L(s(t), Z(t)): ``"true"``, ``"pose"``, ``"homography"`` or ``"desired"``.
    max_condition_number:
        Above it the law stops the robot with status ``"singular"``.
    """

    name = "ibvs"

    def __init__(
        self,
        goal: Goal,
        gain: float,
        interaction: str = "current",
        depth: str = "pose",
        max_condition_number: float = 1e6,
    ) -> None:
        if interaction not in ("current", "desired", "mean"):
            raise ValueError(f"interaction must be current, desired or mean, got {interaction!r}")
        self.goal = goal
        self.gain = float(gain)
        self.interaction = interaction
        self.depth = depth
        self.max_condition_number = float(max_condition_number)
        self._xy_star = goal.xy_star
        self._Z_star = goal.Z_star
        self._L_star_all = point_interaction_matrix(self._xy_star, self._Z_star)

    def interaction_matrix(self, obs: Observation) -> np.ndarray:
        """The (2m, 6) matrix the law inverts for the points seen in ``obs``."""
        rows = np.stack([2 * obs.indices, 2 * obs.indices + 1], axis=1).reshape(-1)
        L_star = self._L_star_all[rows]
        if self.interaction == "desired":
            return L_star
        Z = obs.depths(self.depth, self._Z_star)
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
        L_pinv, cond = damped_pinv(L)
        if not np.isfinite(cond) or cond > self.max_condition_number:
            return Command.stop(error, "singular", cond, reason="ill-conditioned interaction matrix")
        velocity = -self.gain * L_pinv @ error
        return Command(velocity, error, cond)


class _NonPositiveDepth(Exception):
    def __init__(self, depths: np.ndarray) -> None:
        super().__init__("depth <= 0")
        self.depths = depths


@register_law("ibvs")
def _make(scenario: Any, goal: Goal) -> ControlLaw:
    return IBVSPoints(
        goal,
        scenario.gain,
        interaction=scenario.interaction,
        depth=scenario.depth,
        max_condition_number=scenario.safety.max_condition_number,
    )
