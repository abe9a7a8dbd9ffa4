"""The pose of a planar target (z = 0 in its frame) from its image points, for N runs at once.

For each run: the homography from the target plane to the normalized image (linear least squares with H[2, 2] = 1,
all runs in one batched solve), its closed-form pose ``[r1 r2 t] ~ H`` (r1, r2 made orthonormal), then
Gauss-Newton on the reprojection error in normalized coordinates: ``v = -L^+ e`` with the points' interaction matrix
(:func:`vsp.features.points.point_interaction_matrix`) and ``cMo <- exp(v)^-1 cMo`` (:func:`vsp.geometry.move_target`),
which is ViSP's virtual visual servoing (``vpPose::VIRTUAL_VS``) with gain 1. A run stops iterating after a step
below ``STEP_TOL`` (m and rad; Gauss-Newton shrinks the step about a hundredfold per iteration here, so the pose is
then within about 1e-10 of the minimiser), a test on its own step, so that a run's estimate does not depend on the
others of the batch; at most ``MAX_ITERATIONS`` steps. The result is the minimiser of the reprojection error that
vpPose's VVS approaches (vpPose stops when the squared residual changes by less than 1e-8, i.e. earlier): the two
agree to better than 1e-4 in depth on noisy points, and the pose is exact on exact ones
(tests/test_atlas_batch.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vsp.features.points import point_interaction_matrix
from vsp.geometry import move_target

Array = NDArray[np.float64]

STEP_TOL = 1e-8
MAX_ITERATIONS = 20


def planar_poses(points_o: Array, xy: Array) -> tuple[Array, NDArray[np.object_]]:
    """(N, 4, 4) poses cMo of the planar target ``points_o`` (m, 3), z = 0, seen at ``xy`` (N, m, 2) (normalized
    coordinates), and (N,) why each failed ('' where it did not; the pose is then nan).

    Needs m >= 4 points, not collinear; a run whose points do not determine a pose in front of the camera fails.
    """
    P = np.asarray(points_o, dtype=float)
    xy = np.asarray(xy, dtype=float)
    n, m = xy.shape[0], xy.shape[1]
    failed = np.full(n, "", dtype=object)
    if m < 4:
        failed[:] = f"pose estimation needs at least 4 points, got {m}"
        return np.full((n, 4, 4), np.nan), failed
    centre = P[:, :2].mean(axis=0)
    spread = float(np.sqrt(((P[:, :2] - centre) ** 2).sum(axis=1).mean())) or 1.0
    Xn, Yn = ((P[:, :2] - centre) / spread).T
    x, y = xy[..., 0], xy[..., 1]
    A = np.zeros((n, m, 2, 9))
    A[:, :, 0, 0] = Xn
    A[:, :, 0, 1] = Yn
    A[:, :, 0, 2] = 1.0
    A[:, :, 0, 6] = -x * Xn
    A[:, :, 0, 7] = -x * Yn
    A[:, :, 0, 8] = -x
    A[:, :, 1, 3] = Xn
    A[:, :, 1, 4] = Yn
    A[:, :, 1, 5] = 1.0
    A[:, :, 1, 6] = -y * Xn
    A[:, :, 1, 7] = -y * Yn
    A[:, :, 1, 8] = -y
    finite = np.isfinite(A).all(axis=(1, 2, 3))
    A[~finite] = 0.0
    # H[2, 2] = 1 (the centroid of the target, the origin of the normalised plane coordinates, is seen at a finite
    # point) and least squares on the other eight entries: normal equations, one batched solve.
    A2 = A.reshape(n, 2 * m, 9)
    A8 = A2[:, :, :8]
    At = np.swapaxes(A8, 1, 2)
    N8 = At @ A8
    det_ok = np.abs(np.linalg.det(N8)) > 1e-300
    N8[~det_ok] = np.eye(8)
    h = np.linalg.solve(N8, -(At @ A2[:, :, 8:9]))[:, :, 0]
    Hn = np.concatenate([h, np.ones((n, 1))], axis=1).reshape(n, 3, 3)
    T = np.array([[1.0 / spread, 0.0, -centre[0] / spread], [0.0, 1.0 / spread, -centre[1] / spread], [0, 0, 1.0]])
    H = Hn @ T  # plane (X, Y, 1) -> image
    h1, h2, h3 = H[:, :, 0], H[:, :, 1], H[:, :, 2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lam = 2.0 / (np.linalg.norm(h1, axis=1) + np.linalg.norm(h2, axis=1))
        lam = lam * np.where(h3[:, 2] < 0.0, -1.0, 1.0)
        # The rotation's first two columns from h1, h2 by symmetric Gram-Schmidt (Gauss-Newton then refines).
        a = h1 / np.linalg.norm(h1, axis=1)[:, None]
        b = h2 / np.linalg.norm(h2, axis=1)[:, None]
        p, q = a + b, a - b
        p = p / np.linalg.norm(p, axis=1)[:, None]
        q = q / np.linalg.norm(q, axis=1)[:, None]
        r1, r2 = (p + q) / np.sqrt(2.0), (p - q) / np.sqrt(2.0)
        r1, r2 = r1 * np.sign(lam)[:, None], r2 * np.sign(lam)[:, None]
        R = np.stack([r1, r2, np.cross(r1, r2)], axis=2)
        t = lam[:, None] * h3
    degenerate = ~finite | ~det_ok | ~np.isfinite(R).all(axis=(1, 2)) | ~np.isfinite(t).all(axis=1)
    cMo = np.zeros((n, 4, 4))
    cMo[:, :3, :3] = np.where(degenerate[:, None, None], np.eye(3), R)
    cMo[:, :3, 3] = np.where(degenerate[:, None], (0.0, 0.0, 1.0), t)
    cMo[:, 3, 3] = 1.0
    active = np.flatnonzero(~degenerate)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for _ in range(MAX_ITERATIONS):
            k = len(active)
            if not k:
                break
            full = k == n
            pose = cMo if full else cMo[active]
            Pc = P @ np.swapaxes(pose[:, :3, :3], 1, 2) + pose[:, None, :3, 3]
            Z = Pc[:, :, 2]
            behind = ~(Z.min(axis=1) > 0.0)
            if behind.any():
                Z = np.where(behind[:, None], 1.0, Z)
            proj = Pc[:, :, :2] / Z[:, :, None]
            e = (proj - (xy if full else xy[active])).reshape(k, 2 * m, 1)
            L = point_interaction_matrix(proj, Z)
            Lt = np.swapaxes(L, 1, 2)
            v = -np.linalg.solve(Lt @ L, Lt @ e)[:, :, 0]
            bad = behind | ~np.isfinite(v).all(axis=1)
            if bad.any():
                degenerate[active[bad]] = True
                v[bad] = 0.0
            moved, _ = move_target(pose, v, 1.0)
            if full:
                cMo = moved
            else:
                cMo[active] = moved
            step = np.abs(v).max(axis=1)
            active = active[~bad & (step >= STEP_TOL)]
    failed[degenerate] = "pose estimation: the points do not determine a pose in front of the camera"
    cMo[degenerate] = np.nan
    return cMo, failed
