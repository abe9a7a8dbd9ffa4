"""IBVS on image lines (rho, theta): the target's straight edges (Chaumette 1998, seed 001, Section 2.1, Fig. 2.c-3).

Features: the oriented lines (rho_i, theta_i) through the four edges of every measured tag (see
:mod:`vsp.features.lines`); task error e = (rho - rho*, wrap(theta - theta*)); law v = -lambda L^+ e (seed 001,
eq. (3)). The interaction matrix (ref. [6] of seed 001) needs the plane (A, B, C, D) the 3-D lines lie on, here the
target plane:

- ``interaction = "current"``: L(s(t), plane(t)), the plane from the ``depth`` source: ``"true"`` (simulation),
  ``"pose"`` (the known target's estimated pose), ``"homography"`` (n = R n*, d = r d^*, seed 003 eq. (3)-(4)) or
  ``"desired"`` (the desired plane, constant);
- ``"desired"``: L(s*, plane*), plane* = (n*, -d^*) with n* from the desired pose estimate and d^* the controller's
  estimate of the desired distance;
- ``"mean"``: the average of the two.

Under a 180 deg rotation about the optical axis every rho stays and every theta turns by pi: the law answers with a
pure rotation about the optical axis (seed 001, Fig. 3).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, ServoSettings, servo_command
from vsp.control.ibvs import check_interaction_and_depth
from vsp.features.lines import line_error, line_interaction_matrix, line_parameters, plane_in_camera, target_edges
from vsp.features.observation import Observation
from vsp.features.partial_pose import DegenerateGeometry, PartialPoseEstimator


class IBVSLines(ControlLaw):
    """v = -lambda L^+ (s - s*) on the (rho, theta) lines of the tags' edges.

    Parameters
    ----------
    goal:
        Desired features.
    settings:
        Gain, condition bound, saturation.
    interaction:
        ``"current"``, ``"desired"`` or ``"mean"``.
    depth:
        Where the current plane comes from: ``"true"``, ``"pose"``, ``"homography"`` or ``"desired"``.
    """

    name = "ibvs-lines"

    def __init__(
        self, goal: Goal, settings: ServoSettings, interaction: str = "current", depth: str = "pose"
    ) -> None:
        check_interaction_and_depth(interaction, depth)
        self.goal = goal
        self.settings = settings
        self.interaction = interaction
        self.depth = depth
        self.edges = target_edges(goal.target)
        xy_star = goal.xy_star
        self._lines_star = line_parameters(xy_star[self.edges[:, 0]], xy_star[self.edges[:, 1]])
        n_star = goal.cdMo[:3, 2].copy()
        if n_star @ goal.cdMo[:3, 3] < 0:
            n_star = -n_star
        self._plane_star = np.concatenate([n_star, [-goal.d_star]])
        self._L_star_all = line_interaction_matrix(self._lines_star, self._plane_star)
        self._partial_pose = PartialPoseEstimator("homography", goal.uv_star) if depth == "homography" else None

    def reset(self) -> None:
        if self._partial_pose is not None:
            self._partial_pose.reset()

    def measured_edges(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(k,) indices into ``self.edges`` of the edges whose both ends are measured, and their (k, 2) lines."""
        position = {int(i): j for j, i in enumerate(obs.indices)}
        keep = [k for k, (a, b) in enumerate(self.edges) if int(a) in position and int(b) in position]
        keep_a = np.asarray(keep, dtype=np.int64)
        xy = obs.xy
        p1 = xy[[position[int(a)] for a in self.edges[keep_a, 0]]]
        p2 = xy[[position[int(b)] for b in self.edges[keep_a, 1]]]
        return keep_a, line_parameters(p1, p2)

    def current_plane(self, obs: Observation) -> np.ndarray:
        """(A, B, C, D) of the target plane in the current camera frame, from the law's depth source."""
        if self.depth == "true":
            if obs.cMo_true is None:
                raise ValueError("depth = 'true' needs a simulated source that knows the true pose")
            return plane_in_camera(obs.cMo_true)
        if self.depth == "pose":
            return plane_in_camera(obs.pose())
        if self.depth == "homography":
            assert self._partial_pose is not None
            pp = self._partial_pose.estimate(obs)
            return np.concatenate([pp.n, [-pp.r * self.goal.d_star]])
        return self._plane_star

    def compute(self, obs: Observation, t: float) -> Command:
        keep, lines = self.measured_edges(obs)
        error = line_error(lines, self._lines_star[keep])
        rows = np.stack([2 * keep, 2 * keep + 1], axis=1).reshape(-1)
        L_star = self._L_star_all[rows]
        if self.interaction == "desired":
            L = L_star
        else:
            try:
                plane = self.current_plane(obs)
            except DegenerateGeometry as e:
                return Command.stop(error, "singular", reason=str(e))
            if not plane[3] < 0.0:
                return Command.stop(error, "singular", reason="depth <= 0 (camera on or behind the target plane)")
            L = line_interaction_matrix(lines, plane)
            if self.interaction == "mean":
                L = 0.5 * (L + L_star)
        return servo_command(L, error, self.settings, lines=len(keep))


def make(scenario: Any, goal: Goal) -> ControlLaw:
    return IBVSLines(goal, ServoSettings.from_scenario(scenario), scenario.interaction, scenario.depth)
