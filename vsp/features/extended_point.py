"""Extended image coordinates of one point: (x, y, log Z) and their interaction matrix.

Chaumette & Malis 2000 (seed 000), eq. (7)-(8); Malis et al. 1998 (seed 003), eq. (13)-(18). A point P = (X, Y, Z)
of the camera frame moves as dP/dt = -v + [P]x w (seed 003, eq. (13)); with x = X/Z, y = Y/Z, z = log Z:

    d(x, y, log Z)/dt = [ L_v / Z , L_vw ] (v, w)

    L_v  = [[-1,  0,  x],        L_vw = [[  x y , -(1 + x^2),  y],
            [ 0, -1,  y],                [1 + y^2,    -x y   , -x],
            [ 0,  0, -1]]                [  -y   ,      x    ,  0]]

The third row is d(log Z)/dt = -v_z / Z - y w_x + x w_y. In the 2 1/2 D laws Z = rho d^*, with rho = Z/d* from the
homography and d^* an estimate of the desired distance to the target plane.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def translation_block(x: ArrayLike, y: ArrayLike) -> Array:
    """L_v (3, 3): the translational block of (x, y, log Z) times Z; (N, 3, 3) for (N,) coordinates."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    B = np.zeros(x.shape + (3, 3))
    B[..., 0, 0] = B[..., 1, 1] = B[..., 2, 2] = -1.0
    B[..., 0, 2], B[..., 1, 2] = x, y
    return B


def rotation_block(x: ArrayLike, y: ArrayLike) -> Array:
    """L_vw (3, 3): the rotational block of (x, y, log Z); (N, 3, 3) for (N,) coordinates."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    B = np.zeros(x.shape + (3, 3))
    B[..., 0, 0], B[..., 0, 1], B[..., 0, 2] = x * y, -(1.0 + x * x), y
    B[..., 1, 0], B[..., 1, 1], B[..., 1, 2] = 1.0 + y * y, -x * y, -x
    B[..., 2, 0], B[..., 2, 1] = -y, x
    return B


def extended_point_interaction_matrix(x: ArrayLike, y: ArrayLike, Z: ArrayLike) -> Array:
    """(3, 6) interaction matrix of (x, y, log Z) for a point at normalized (x, y) and depth Z > 0; (N, 3, 6) for
    (N,) points."""
    Z = np.asarray(Z, dtype=float)
    if not np.all(Z > 0.0):
        raise ValueError(f"depth must be > 0, got {Z!r}")
    return np.concatenate([translation_block(x, y) / Z[..., None, None], rotation_block(x, y)], axis=-1)
