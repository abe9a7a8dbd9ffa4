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

The law is written over a leading batch dimension (:meth:`IBVSLines.compute_batch`: (N, m, 2) lines, (N, 2m, 6)
matrices, :func:`vsp.control.task.solve_task`); the live ``compute`` is its N = 1 case. The homography depth keeps
each run's observed plane normal (:class:`vsp.features.partial_pose.ObservedNormals`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import BatchedControlLaw, Goal, ServoSettings
from vsp.control.ibvs import check_interaction_and_depth
from vsp.control.task import BatchCommand, solve_task
from vsp.features.lines import (
    DEGENERATE_LINE,
    line_error,
    line_interaction_matrix,
    line_parameters,
    line_parameters_batch,
    plane_in_camera,
    target_edges,
)
from vsp.features.observation import BatchObservation
from vsp.features.partial_pose import PartialPoseEstimator
from vsp.run_states import RunStates

_BEHIND = "depth <= 0 (camera on or behind the target plane)"


class IBVSLines(BatchedControlLaw):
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
        st = settings
        self._task = (st.gain, st.max_condition_number, st.max_linear_velocity, st.max_angular_velocity)

    def initial_state(self, n: int) -> RunStates | None:
        """The homography keeps each run's observed plane normal; the other sources keep nothing."""
        return None if self._partial_pose is None else self._partial_pose.initial_state(n)

    def _lines(self, indices: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position = {int(i): j for j, i in enumerate(indices)}
        keep = [k for k, (a, b) in enumerate(self.edges) if int(a) in position and int(b) in position]
        keep_a = np.asarray(keep, dtype=np.int64)
        p1 = xy[:, [position[int(a)] for a in self.edges[keep_a, 0]]]
        p2 = xy[:, [position[int(b)] for b in self.edges[keep_a, 1]]]
        lines, degenerate = line_parameters_batch(p1, p2)
        return keep_a, lines, degenerate

    def planes(self, obs: BatchObservation, state: RunStates | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) planes (A, B, C, D) of the target in the current camera frames, and (N,) why a run has none ('' if
        it has): from the pose sources; from the homography, n = R n* and d = r d^* with the controller's d^*
        (``state``: the runs' kept normals); or the desired plane."""
        n = len(obs)
        none = np.full(n, "", dtype=object)
        if self.depth == "homography":
            assert self._partial_pose is not None
            pp = self._partial_pose.estimate_batch(obs, state)
            return np.concatenate([pp.n, -pp.r[:, None] * self.goal.d_star], axis=1), pp.failed
        if self.depth == "true":
            if obs.cMo_true is None:
                raise ValueError("depth = 'true' needs a simulated source that knows the true pose")
            return plane_in_camera(obs.cMo_true), none
        if self.depth == "pose":
            cMo, failed = obs.poses()
            with np.errstate(invalid="ignore"):
                return plane_in_camera(cMo), failed
        return np.broadcast_to(self._plane_star, (n, 4)), none

    def compute_batch(
        self, obs: BatchObservation, t: np.ndarray | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands of N runs: ``v = -lambda L^+ (s - s*)`` on the edges' lines."""
        return self._command(obs, state)

    def _command(self, obs: BatchObservation, state: RunStates | None) -> BatchCommand:
        keep, lines, degenerate = self._lines(obs.indices, obs.xy)
        error = line_error(lines, self._lines_star[keep])
        rows = np.stack([2 * keep, 2 * keep + 1], axis=1).reshape(-1)
        L_star = self._L_star_all[rows]
        n = len(obs)
        no_plane = np.zeros(n, dtype=bool)
        behind = np.zeros(n, dtype=bool)
        failed: np.ndarray | None = None
        if self.interaction == "desired":
            L = np.broadcast_to(L_star, (n,) + L_star.shape)
        else:
            plane, failed = self.planes(obs, state)
            no_plane = failed != ""
            with np.errstate(invalid="ignore"):
                behind = ~no_plane & ~(plane[:, 3] < -1e-12)  # on the plane or behind it (nan compares False)
            usable = ~(no_plane | behind | degenerate)
            safe_plane = np.where(usable[:, None], plane, self._plane_star)
            safe_lines = np.where(usable[:, None, None], lines, self._lines_star[keep])
            L = line_interaction_matrix(safe_lines, safe_plane)
            if self.interaction == "mean":
                L = 0.5 * (L + L_star)
        cmd = solve_task(L, np.where(degenerate[:, None], 0.0, error), *self._task)
        cmd.error = error
        cmd.extras["lines"] = len(keep)
        cmd.stop(degenerate, "singular", DEGENERATE_LINE)
        if failed is not None:
            cmd.stop(no_plane & ~degenerate, "singular", failed[no_plane & ~degenerate])
        cmd.stop(behind & ~degenerate, "singular", _BEHIND)
        return cmd


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
    return IBVSLines(goal, ServoSettings.from_scenario(scenario), scenario.interaction, scenario.depth)
