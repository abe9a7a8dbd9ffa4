"""2 1/2 D visual servoing, second form (Chaumette & Malis 2000, seed 000, eq. (13)-(14)).

Task error, for a reference point of the target plane:

    e = (t, x - x*, y - y*, theta u_z)

t = c*tc, the current camera's position in the desired frame (the translation to realize, up to sign; d^* (t/d*)
from the homography), theta u_z the third component of theta u of c*Rc. Interaction matrix (seed 000, eq. (13)):

    L = [[ R      , 0   ],         J_v = [[-1,  0, x],        J_w = [[  x y  , -(1 + x^2),  y ],
         [ J_v / Z, J_w ]]                [ 0, -1, y],                [1 + y^2,    -x y   , -x ],
                                          [ 0,  0, 0]]                [  l_1  ,     l_2   , l_3]]

with R = c*Rc ("the rotation from the current to the desired camera frame"), (l_1, l_2, l_3) the third row of L_w
and Z = rho d^*. The finite-difference test (tests/test_interaction_matrices.py) checks every block against the
simulator: with t = c*tc the top block is +c*Rc (with t = -c*tc, "the translation to realize", it would be -c*Rc).
The law v = -lambda L^-1 e (eq. (14) is this inverse written by blocks: [[R^T, 0], [-J_w^-1 J_v R^T / Z, J_w^-1]])
makes d(c*tc)/dt = -lambda c*tc: the camera moves on a straight line in Cartesian space; with the reference point
nearest the image border, pan and tilt keep the target in view.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import BatchedControlLaw, Goal, ServoSettings
from vsp.control.hybrid import Hybrid
from vsp.control.pbvs import metric_scales
from vsp.features.extended_point import rotation_block, translation_block
from vsp.features.partial_pose import PartialPoses
from vsp.features.reference_point import ReferencePoints
from vsp.features.thetau import thetau_interaction_matrix


class HybridT(Hybrid):
    """2 1/2 D, second form: v = -lambda L^-1 (c*tc, x - x*, y - y*, theta u_z)."""

    name = "hybrid-t"

    def task_error(self, ref: ReferencePoints, pp: PartialPoses) -> np.ndarray:
        """(N, 6) e = (c*tc (m), x - x*, y - y*, theta u_z)."""
        t = pp.cdtc_over_d * metric_scales(pp, self.goal)[:, None]
        return np.concatenate([t, ref.xy - ref.xy_star, pp.thetau[:, 2:3]], axis=1)

    @staticmethod
    def interaction_matrix(ref: ReferencePoints, pp: PartialPoses, Z: np.ndarray) -> np.ndarray:
        """(N, 6, 6) L = [[c*Rc, 0], [J_v / Z, J_w]] for (N,) reference depths Z."""
        x, y = ref.xy[:, 0], ref.xy[:, 1]
        L = np.zeros((len(Z), 6, 6))
        L[:, :3, :3] = pp.cdRc
        L[:, 3:5, :3] = translation_block(x, y)[:, :2] / Z[:, None, None]
        L[:, 3:5, 3:] = rotation_block(x, y)[:, :2]
        L[:, 5, 3:] = thetau_interaction_matrix(pp.thetau)[:, 2]
        return L


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
    return HybridT(goal, ServoSettings.from_scenario(scenario), scenario.depth, scenario.reference_point)
