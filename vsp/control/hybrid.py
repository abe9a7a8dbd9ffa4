"""2 1/2 D visual servoing (Chaumette & Malis 2000, seed 000, eq. (7)-(12); Malis et al. 1998, seed 003, eq. (12)-(22)).

Task error, for a reference point of the target plane (:mod:`vsp.features.reference_point`):

    e = (x - x*, y - y*, log(Z / Z*), theta u)                                     (seed 000, Section 3; seed 003 (20))

with theta u of c*Rc (:mod:`vsp.features.thetau`). Its interaction matrix is upper block-triangular (seed 000 eq. (7),
seed 003 eq. (19)):

    L = [[ L_v / (rho d^*),  L_vw ],
         [       0        ,  L_w  ]]

L_v, L_vw of the extended coordinates (x, y, log Z) (:mod:`vsp.features.extended_point`), L_w of theta u; Z = rho d^*
with rho = Z/d* and Z/Z* from the homography (seed 003, eq. (4)-(5)) and d^* the controller's estimate of the
desired distance (known when the partial pose comes from the pose of a known target). The law is
v = -lambda L^-1 e (seed 000, eq. (11)-(12)); L^-1 is upper triangular and never singular for Z > 0 (seed 000, eq. (9)).

The partial pose's source is the scenario's ``depth`` key: ``"homography"`` (unknown planar target, the seeds' case),
``"pose"`` (known target) or ``"true"`` (simulation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, ServoSettings, servo_command
from vsp.control.pbvs import check_partial_pose_source, metric_scale
from vsp.features.extended_point import extended_point_interaction_matrix
from vsp.features.observation import Observation
from vsp.features.partial_pose import DegenerateGeometry, PartialPose, PartialPoseEstimator
from vsp.features.reference_point import ReferencePoint, check_reference_point, select_reference_point
from vsp.features.thetau import thetau_interaction_matrix


class Hybrid(ControlLaw):
    """2 1/2 D: v = -lambda L^-1 (x - x*, y - y*, log(Z/Z*), theta u).

    Parameters
    ----------
    goal:
        Desired features.
    settings:
        Gain, condition bound, saturation.
    depth:
        Partial-pose source: ``"homography"``, ``"pose"`` or ``"true"``.
    reference_point:
        ``"centroid"``, ``"nearest_border"`` or a corner index.
    """

    name = "hybrid"

    def __init__(
        self, goal: Goal, settings: ServoSettings, depth: str = "homography", reference_point: str | int = "centroid"
    ) -> None:
        check_partial_pose_source(self.name, depth)
        check_reference_point(reference_point, len(goal.target.points))
        self.goal = goal
        self.settings = settings
        self.depth = depth
        self.reference_point = reference_point
        self._xy_star = goal.xy_star
        self._partial_pose = PartialPoseEstimator(depth, goal.uv_star, goal.cdMo, goal.cdMo_true)

    def reset(self) -> None:
        self._partial_pose.reset()

    def partial_pose(self, obs: Observation) -> PartialPose:
        """This frame's partial pose from the law's source (raises DegenerateGeometry when there is none)."""
        return self._partial_pose.estimate(obs)

    def reference(self, obs: Observation, pp: PartialPose) -> ReferencePoint:
        return select_reference_point(self.reference_point, obs, self._xy_star, pp)

    def task_error(self, ref: ReferencePoint, pp: PartialPose) -> np.ndarray:
        """e = (x - x*, y - y*, log(Z/Z*), theta u)."""
        return np.concatenate([ref.xy - ref.xy_star, [np.log(ref.depth_ratio)], pp.thetau])

    @staticmethod
    def interaction_matrix(ref: ReferencePoint, pp: PartialPose, Z: float) -> np.ndarray:
        """L = [[L_v / Z, L_vw], [0, L_w]] (6, 6)."""
        top = extended_point_interaction_matrix(float(ref.xy[0]), float(ref.xy[1]), Z)
        bottom = np.hstack([np.zeros((3, 3)), thetau_interaction_matrix(pp.thetau)])
        return np.vstack([top, bottom])

    def compute(self, obs: Observation, t: float) -> Command:
        try:
            pp = self.partial_pose(obs)
            ref = self.reference(obs, pp)
        except DegenerateGeometry as e:
            return Command.stop(np.zeros(6), "singular", reason=str(e))
        Z = ref.rho * metric_scale(pp, self.goal)
        if not (np.isfinite(Z) and Z > 0.0 and ref.depth_ratio > 0.0):
            return Command.stop(np.zeros(6), "singular", reason="depth <= 0", depth=float(Z))
        error = self.task_error(ref, pp)
        extras = {"reference_point": -1 if ref.index is None else ref.index, "reference_depth": float(Z)}
        return servo_command(self.interaction_matrix(ref, pp, Z), error, self.settings, **extras)


def make(scenario: Any, goal: Goal) -> ControlLaw:
    return Hybrid(goal, ServoSettings.from_scenario(scenario), scenario.depth, scenario.reference_point)
