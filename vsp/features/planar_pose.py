"""The pose of a planar target (z = 0 in its frame) from its image points, for N runs at once.

For each run: the homography from the target plane to the normalized image (linear least squares with H[2, 2] = 1 on
the model points normalised to their centroid and RMS distance, by the normal equations), its closed-form pose
``[r1 r2 t] ~ H`` (r1, r2 made orthonormal by symmetric Gram-Schmidt, t's sign putting the target in front), then
Gauss-Newton on the reprojection error in normalized coordinates: ``v = -L^+ e`` with the points' interaction matrix
(as :func:`vsp.features.points.point_interaction_matrix`) and ``cMo <- exp(v)^-1 cMo`` (as
:func:`vsp.geometry.move_target`), which is ViSP's virtual visual servoing (``vpPose::VIRTUAL_VS``) with gain 1. A run
stops iterating after a step below ``STEP_TOL`` (m and rad; Gauss-Newton shrinks the step about a hundredfold per
iteration here, so the pose is then within about 1e-10 of the minimiser), a test on its own step, so that a run's
estimate does not depend on the others of the batch; at most ``MAX_ITERATIONS`` steps. The result is the minimiser of
the reprojection error that vpPose's VVS approaches (vpPose stops when the squared residual changes by less than
1e-8, i.e. earlier): the two agree to better than 1e-4 in depth on noisy points, and the pose is exact on exact ones
(tests/test_atlas_batch.py).

The computation is native (:func:`vsp._core.planar_poses`, one call for the whole batch, run by run in C++ without
the GIL): about 2 us a run, where the same algorithm in numpy cost about 0.5 ms at N = 1 (docs/performance.md).
This module is its typed entry point: it maps the native status codes to the failure messages.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

STEP_TOL = 1e-8
MAX_ITERATIONS = 20

#: The native status codes of :func:`vsp._core.planar_poses`.
_TOO_FEW_POINTS = 1
_DEGENERATE = 2
_NOT_IN_FRONT = "pose estimation: the points do not determine a pose in front of the camera"


def planar_poses(points_o: Array, xy: Array) -> tuple[Array, NDArray[np.object_]]:
    """(N, 4, 4) poses cMo of the planar target ``points_o`` (m, 3), z = 0, seen at ``xy`` (N, m, 2) (normalized
    coordinates), and (N,) why each failed ('' where it did not; the pose is then nan).

    Needs m >= 4 points, not collinear; a run whose points do not determine a pose in front of the camera (or are
    not finite) fails.
    """
    P = np.ascontiguousarray(points_o, dtype=float)
    xy = np.ascontiguousarray(xy, dtype=float)
    from vsp._core import planar_poses as native  # loaded at first use

    cMo, status = native(P, xy, STEP_TOL, MAX_ITERATIONS)
    failed = np.full(len(status), "", dtype=object)
    failed[status == _TOO_FEW_POINTS] = f"pose estimation needs at least 4 points, got {xy.shape[1]}"
    failed[status == _DEGENERATE] = _NOT_IN_FRONT
    return cMo, failed
