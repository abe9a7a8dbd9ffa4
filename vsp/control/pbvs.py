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

The law is written over a leading batch dimension (:meth:`PBVS.compute_batch`: (N, 4, 4) poses, (N, 6, 6) matrices,
:func:`vsp.control.task.solve_task`); the live ``compute`` is its N = 1 case. The homography source keeps each run's
observed plane normal (:class:`vsp.features.partial_pose.ObservedNormals`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import BatchedControlLaw, Goal, ServoSettings
from vsp.control.task import BatchCommand, solve_task
from vsp.features.observation import BatchObservation
from vsp.features.partial_pose import PARTIAL_POSE_SOURCES, PartialPoseEstimator, PartialPoses
from vsp.features.thetau import thetau_interaction_matrix
from vsp.geometry import inverse, thetau_from_rotation
from vsp.run_states import RunStates


def check_partial_pose_source(law: str, depth: str) -> None:
    if depth not in PARTIAL_POSE_SOURCES:
        raise ValueError(
            f"depth: law {law!r} takes its 3-D data from {' | '.join(PARTIAL_POSE_SOURCES)}, got {depth!r}"
        )


def metric_scales(pp: PartialPoses, goal: Goal) -> np.ndarray:
    """(N,) the d* that turns each partial pose's ratios into metres: known (pose sources) or the controller's d^*
    (the homography)."""
    return np.where(np.isnan(pp.d_star), goal.d_star, pp.d_star)


class PBVS(BatchedControlLaw):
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
        st = settings
        self._task = (st.gain, st.max_condition_number, st.max_linear_velocity, st.max_angular_velocity)

    def initial_state(self, n: int) -> RunStates | None:
        return self._partial_pose.initial_state(n)

    @staticmethod
    def features(cdRc: np.ndarray, cdtc: np.ndarray) -> np.ndarray:
        """s = (c*tc (m), theta u of c*Rc (rad)): (N, 6) for (N, 3, 3) rotations c*Rc and (N, 3) positions c*tc."""
        return np.concatenate([cdtc, thetau_from_rotation(cdRc)], axis=1)

    @staticmethod
    def interaction_matrix(cdRc: np.ndarray, thetau: np.ndarray | None = None) -> np.ndarray:
        """L = [[c*Rc, 0], [0, L_w]]: (N, 6, 6) for (N, 3, 3) rotations c*Rc (seed 001, eq. (9)); ``thetau`` (N, 3)
        when the caller has it."""
        L = np.zeros((len(cdRc), 6, 6))
        L[:, :3, :3] = cdRc
        L[:, 3:, 3:] = thetau_interaction_matrix(thetau_from_rotation(cdRc) if thetau is None else thetau)
        return L

    def relative_pose(
        self, obs: BatchObservation, state: RunStates | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3, 3) c*Rc, (N, 3) c*tc (m) and (N,) why a run has none ('' where it has): for the pose sources
        c*Mc = c*Mo oMc with the pose of each run and the desired pose; for the homography c*Rc = R^T and
        c*tc = -R^T (t/d*) d^* with the controller's d^* (``state``: the runs' kept normals)."""
        if self.depth == "pose":
            cMo, failed = obs.poses()
            cdMo = self.goal.cdMo
        elif self.depth == "true":
            if obs.cMo_true is None:
                raise ValueError("depth = 'true' needs a simulated source that knows the true pose")
            cMo, failed = obs.cMo_true, np.full(len(obs), "", dtype=object)
            assert self.goal.cdMo_true is not None  # the estimator made in __init__ refuses a goal without it
            cdMo = self.goal.cdMo_true
        else:
            pp = self._partial_pose.estimate_batch(obs, state)
            return pp.cdRc, pp.cdtc_over_d * metric_scales(pp, self.goal)[:, None], pp.failed
        cdMc = np.asarray(cdMo, dtype=float) @ inverse(cMo)
        return cdMc[:, :3, :3], cdMc[:, :3, 3], failed

    def compute_batch(
        self, obs: BatchObservation, t: np.ndarray | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands of N runs."""
        return self._command(*self.relative_pose(obs, state))

    def _command(self, cdRc: np.ndarray, cdtc: np.ndarray, failed: np.ndarray) -> BatchCommand:
        """v = -lambda L^-1 (c*tc, theta u) for (N, 3, 3) c*Rc and (N, 3) c*tc (m); runs with a reason in ``failed``
        (no pose) are stopped."""
        bad = failed != ""
        if bad.any():
            cdRc, cdtc = np.where(bad[:, None, None], np.eye(3), cdRc), np.where(bad[:, None], 0.0, cdtc)
        error = self.features(cdRc, cdtc)
        cmd = solve_task(self.interaction_matrix(cdRc, error[:, 3:]), error, *self._task)
        cmd.stop(bad, "singular", failed[bad])
        return cmd


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
    return PBVS(goal, ServoSettings.from_scenario(scenario), scenario.depth)
