"""Image points in normalized coordinates and their interaction matrix.

Chaumette 1998 (seed 001), eq. (3) / Chaumette & Malis 2000 (seed 000), eq. (2): for a point of depth Z with
normalized coordinates (x, y),

    L = [[-1/Z,    0, x/Z,     x y, -(1 + x^2),  y],
         [   0, -1/Z, y/Z, 1 + y^2,      -x y,  -x]]

so that ds/dt = L v for the camera velocity screw v = (v, w) expressed in the camera frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def point_interaction_matrix(xy: ArrayLike, Z: ArrayLike) -> Array:
    """Stacked interaction matrix of points ``xy`` at depths ``Z``: (2n, 6) for (n, 2) and (n,); over a leading
    batch dimension, (N, 2n, 6) for (N, n, 2) and (N, n) (``Z`` broadcasts against ``xy[..., 0]``)."""
    xy = np.asarray(xy, dtype=float)
    if xy.ndim < 2:
        xy = xy.reshape(-1, 2)
    x, y = xy[..., 0], xy[..., 1]
    inv_z = 1.0 / np.broadcast_to(np.asarray(Z, dtype=float), x.shape)
    L = np.zeros(x.shape + (2, 6))
    L[..., 0, 0] = -inv_z
    L[..., 0, 2] = x * inv_z
    xy_ = x * y
    L[..., 0, 3] = xy_
    L[..., 0, 4] = -(1.0 + x * x)
    L[..., 0, 5] = y
    L[..., 1, 1] = -inv_z
    L[..., 1, 2] = y * inv_z
    L[..., 1, 3] = 1.0 + y * y
    L[..., 1, 4] = -xy_
    L[..., 1, 5] = -x
    return L.reshape(x.shape[:-1] + (-1, 6))


def project_points(cMo: ArrayLike, points_o: ArrayLike) -> tuple[Array, Array]:
    """Normalized coordinates and depths of target points ``points_o`` (n, 3) seen from ``cMo``: (n, 2) and (n,) for
    one pose (4, 4), (N, n, 2) and (N, n) for a batch of poses (N, 4, 4)."""
    cMo = np.asarray(cMo, dtype=float)
    P = np.asarray(points_o, dtype=float) @ np.swapaxes(cMo[..., :3, :3], -1, -2) + cMo[..., None, :3, 3]
    return P[..., :2] / P[..., 2:3], P[..., 2].copy()
