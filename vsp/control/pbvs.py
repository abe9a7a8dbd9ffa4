"""PBVS: position-based visual servoing (Chaumette 1998, seed 001, Section 3, eq. (9)).

Features s = (c*tc, theta u of c*Rc): the current camera's position and orientation in the desired camera frame,
both zero at the goal. Their interaction matrix is block diagonal,

    L = [[c*Rc, 0], [0, L_w]]        (vsp.features.translation, vsp.features.thetau)

(seed 001's eq. (9) writes the Jacobian of the target-to-camera pose; with features in the desired frame its
off-diagonal block vanishes), so with L_w theta u = theta u (seed 000, eq. (10)) the law v = -lambda L^-1 e is

    v = -lambda c*Rc^T c*tc,        w = -lambda theta u.

The pose comes from the ``depth`` source: ``"pose"`` (default; the native pose estimate of the known target, in the
current and the desired image, with the controller's intrinsics), ``"true"`` (simulation) or ``"homography"`` (the
unknown planar target: c*tc = -R^T (t/d*) d^* with the controller's estimate d^*).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, ServoSettings, servo_command
from vsp.features.observation import Observation
from vsp.features.partial_pose import PARTIAL_POSE_SOURCES, DegenerateGeometry, PartialPose, PartialPoseEstimator
from vsp.features.thetau import thetau_interaction_matrix
from vsp.features.translation import translation_interaction_matrix


def check_partial_pose_source(law: str, depth: str) -> None:
    if depth not in PARTIAL_POSE_SOURCES:
        raise ValueError(
            f"depth: law {law!r} takes its 3-D data from {' | '.join(PARTIAL_POSE_SOURCES)}, got {depth!r}"
        )


def metric_scale(pp: PartialPose, goal: Goal) -> float:
    """The d* that turns the partial pose's ratios into metres: known (pose sources) or the controller's d^*."""
    return pp.d_star if pp.d_star is not None else goal.d_star


class PBVS(ControlLaw):
    """v = -lambda c*Rc^T c*tc, w = -lambda theta u.

    Parameters
    ----------
    goal:
        Desired features (its ``cdMo`` is the desired pose the law servoes to).
    settings:
        Gain, condition bound, saturation.
    depth:
        ``"pose"``, ``"true"`` or ``"homography"``.
    """

    name = "pbvs"

    def __init__(self, goal: Goal, settings: ServoSettings, depth: str = "pose") -> None:
        check_partial_pose_source(self.name, depth)
        self.goal = goal
        self.settings = settings
        self.depth = depth
        self._partial_pose = PartialPoseEstimator(depth, goal.uv_star, goal.cdMo, goal.cdMo_true)

    def reset(self) -> None:
        self._partial_pose.reset()

    def partial_pose(self, obs: Observation) -> PartialPose:
        """This frame's partial pose from the law's source (raises DegenerateGeometry when there is none)."""
        return self._partial_pose.estimate(obs)

    def features(self, pp: PartialPose) -> np.ndarray:
        """s = (c*tc (m), theta u of c*Rc (rad))."""
        return np.concatenate([pp.cdtc_over_d * metric_scale(pp, self.goal), pp.thetau])

    @staticmethod
    def interaction_matrix(pp: PartialPose) -> np.ndarray:
        """L = [[c*Rc, 0], [0, L_w]] (6, 6)."""
        return np.vstack([translation_interaction_matrix(pp.cdRc),
                          np.hstack([np.zeros((3, 3)), thetau_interaction_matrix(pp.thetau)])])

    def compute(self, obs: Observation, t: float) -> Command:
        try:
            pp = self.partial_pose(obs)
        except DegenerateGeometry as e:
            return Command.stop(np.zeros(6), "singular", reason=str(e))
        error = self.features(pp)
        return servo_command(self.interaction_matrix(pp), error, self.settings)


def make(scenario: Any, goal: Goal) -> ControlLaw:
    return PBVS(goal, ServoSettings.from_scenario(scenario), scenario.depth)
