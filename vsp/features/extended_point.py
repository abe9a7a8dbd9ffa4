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
from numpy.typing import NDArray

Array = NDArray[np.float64]


def translation_block(x: float, y: float) -> Array:
    """L_v (3, 3): the translational block of (x, y, log Z) times Z."""
    return np.array([[-1.0, 0.0, x], [0.0, -1.0, y], [0.0, 0.0, -1.0]])


def rotation_block(x: float, y: float) -> Array:
    """L_vw (3, 3): the rotational block of (x, y, log Z)."""
    return np.array([[x * y, -(1.0 + x * x), y], [1.0 + y * y, -x * y, -x], [-y, x, 0.0]])


def extended_point_interaction_matrix(x: float, y: float, Z: float) -> Array:
    """(3, 6) interaction matrix of (x, y, log Z) for a point at normalized (x, y) and depth Z > 0."""
    if not Z > 0.0:
        raise ValueError(f"depth must be > 0, got {Z!r}")
    return np.hstack([translation_block(x, y) / Z, rotation_block(x, y)])
