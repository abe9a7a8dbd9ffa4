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

The law is written over a leading batch dimension (:meth:`Hybrid.compute_batch`: (N, 6) errors, (N, 6, 6) matrices,
:func:`vsp.control.task.solve_task`); the live ``compute`` is its N = 1 case. The homography source keeps each run's
observed plane normal (:class:`vsp.features.partial_pose.ObservedNormals`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import BatchedControlLaw, Goal, ServoSettings
from vsp.control.pbvs import check_partial_pose_source, metric_scales
from vsp.control.task import BatchCommand, solve_task
from vsp.features.extended_point import rotation_block, translation_block
from vsp.features.observation import BatchObservation
from vsp.features.partial_pose import PartialPoseEstimator, PartialPoses
from vsp.features.reference_point import ReferencePoints, check_reference_point, select_reference_points
from vsp.features.thetau import thetau_interaction_matrix
from vsp.run_states import RunStates


class Hybrid(BatchedControlLaw):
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
        st = settings
        self._task = (st.gain, st.max_condition_number, st.max_linear_velocity, st.max_angular_velocity)

    def initial_state(self, n: int) -> RunStates | None:
        return self._partial_pose.initial_state(n)

    def partial_poses(self, obs: BatchObservation, state: RunStates | None = None) -> PartialPoses:
        """This frame's partial poses from the law's source (``failed`` says which runs have none)."""
        return self._partial_pose.estimate_batch(obs, state)

    def references(self, obs: BatchObservation, pp: PartialPoses) -> ReferencePoints:
        return select_reference_points(self.reference_point, obs, self._xy_star, pp)

    def task_error(self, ref: ReferencePoints, pp: PartialPoses) -> np.ndarray:
        """(N, 6) e = (x - x*, y - y*, log(Z/Z*), theta u)."""
        return np.concatenate([ref.xy - ref.xy_star, np.log(ref.depth_ratio)[:, None], pp.thetau], axis=1)

    @staticmethod
    def interaction_matrix(ref: ReferencePoints, pp: PartialPoses, Z: np.ndarray) -> np.ndarray:
        """(N, 6, 6) L = [[L_v / Z, L_vw], [0, L_w]] for (N,) reference depths Z."""
        x, y = ref.xy[:, 0], ref.xy[:, 1]
        L = np.zeros((len(Z), 6, 6))
        L[:, :3, :3] = translation_block(x, y) / Z[:, None, None]
        L[:, :3, 3:] = rotation_block(x, y)
        L[:, 3:, 3:] = thetau_interaction_matrix(pp.thetau)
        return L

    def compute_batch(
        self, obs: BatchObservation, t: np.ndarray | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands of N runs: runs without a partial pose, or whose reference point is not in front of the
        camera, are stopped (``"singular"``, zero task error)."""
        pp = self.partial_poses(obs, state)
        failed = pp.failed != ""
        with np.errstate(invalid="ignore", divide="ignore"):
            ref = self.references(obs, pp)
            Z = Z_measured = ref.rho * metric_scales(pp, self.goal)
            behind = ~failed & ~(np.isfinite(Z) & (Z > 0.0) & (ref.depth_ratio > 0.0))
            stopped = failed | behind
            if stopped.any():
                Z = np.where(stopped, 1.0, Z)
                ref = ReferencePoints(ref.index, np.where(stopped[:, None], ref.xy_star, ref.xy), ref.xy_star,
                                      np.where(stopped, 1.0, ref.depth_ratio), ref.rho, ref.measured)
            error = self.task_error(ref, pp)
        cmd = solve_task(self.interaction_matrix(ref, pp, Z), error, *self._task)
        cmd.stop(failed, "singular", pp.failed[failed])
        cmd.stop(behind, "singular", "depth <= 0")
        cmd.error[stopped] = 0.0
        cmd.extras.update(reference_point=ref.index, reference_depth=np.where(failed, np.nan, Z_measured),
                          reference_xy=ref.xy)
        return cmd


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
    return Hybrid(goal, ServoSettings.from_scenario(scenario), scenario.depth, scenario.reference_point)
