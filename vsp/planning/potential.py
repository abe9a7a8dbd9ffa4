"""Potentials of the image-space path planner (Mezouar & Chaumette 2000, seed 002, Section 2).

The planner moves a configuration Y (the camera relative to the desired frame, see :mod:`vsp.planning.planner`)
along the force F = F_a + F_r derived from two potentials:

- the attractive potential V_a = 1/2 alpha ||Y||^2 with force F_a = -alpha Y (seed eq. (2));
- the repulsive potential V_r(s) of the image borders (seed eq. (3)), a logarithmic barrier on the distance of every
  point to every border, with force F_r = -M^T L^T (dV_r/ds)^T (seed eq. after (3)).

Seed eq. (3) switches the barrier on as soon as any point is within the influence distance of a border, which makes
V_r jump there. Here each (point, border) pair contributes its own term, zero beyond the influence distance ``a`` and

    phi(delta) = -log(delta / a) + delta / a - 1,    0 < delta < a,

with ``delta`` the distance (pixels) of the point beyond the *barrier*, a line ``margin`` pixels inside the image
border. phi is zero with a zero slope at delta = a (so V_r and F_r are continuous) and grows without bound as
delta -> 0 (a point never crosses the barrier). The repulsive gain is 1: only the ratio alpha sets the balance of
the two forces, because the planner steps along F / ||F||.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# (u, v) -> the signed distances to the left, right, top and bottom borders, up to the offsets.
_SIDES = np.array([[1.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]])


def attractive_force(Y: ArrayLike, alpha: float) -> Array:
    """F_a = -grad V_a = -alpha Y (seed 002, eq. (2))."""
    return -float(alpha) * np.asarray(Y, dtype=float)


class ImageBorderPotential:
    """The repulsive potential V_r of the image borders (seed 002, eq. (3), made continuous, see the module doc).

    Parameters
    ----------
    width, height:
        Image size in pixels; the image spans u in [0, width - 1], v in [0, height - 1] (pixel centres).
    margin_px:
        Distance of the barrier from the border: V_r is infinite for a point closer than this to the border.
    influence_px:
        Distance beyond the barrier over which V_r acts (the seed's ``a``); V_r = 0 farther inside. A number, or
        an (n, 4) array: one distance per point and border (left, right, top, bottom).
    """

    def __init__(self, width: int, height: int, margin_px: float, influence_px: float | ArrayLike) -> None:
        if not (width > 0 and height > 0):
            raise ValueError(f"image size must be positive, got {width} x {height}")
        if not (np.isfinite(margin_px) and margin_px >= 0.0):
            raise ValueError(f"margin_px must be >= 0, got {margin_px}")
        a = np.asarray(influence_px, dtype=float)
        if a.ndim not in (0, 2) or (a.ndim == 2 and a.shape[1] != 4):
            raise ValueError(f"influence_px must be a number or an (n, 4) array, got shape {a.shape}")
        if not np.all(np.isfinite(a) & (a > 0.0)):
            raise ValueError(f"influence_px must be > 0, got {influence_px!r}")
        if 2.0 * margin_px >= min(width, height) - 1:
            raise ValueError(f"margin_px = {margin_px} px leaves no free region in a {width} x {height} image")
        self.width = int(width)
        self.height = int(height)
        self.margin_px = float(margin_px)
        self.influence_px = a
        m = self.margin_px
        self._offsets = np.array([-m, self.width - 1 - m, -m, self.height - 1 - m])

    def capped_at(self, uv_goal: ArrayLike) -> "ImageBorderPotential":
        """The same barrier with each (point, border) influence distance capped at the point's distance in the goal
        image ``uv_goal`` (n, 2), so that V_r and its gradient vanish at the goal.

        Raises
        ------
        ValueError
            When a goal point is on or beyond the barrier.
        """
        d = self.distances(uv_goal)
        if np.any(d <= 0.0):
            raise ValueError("a goal point is on or beyond the planning barrier")
        return ImageBorderPotential(self.width, self.height, self.margin_px, np.minimum(self.influence_px, d))

    def distances(self, uv: ArrayLike) -> Array:
        """(n, 4) distance delta (px) of each point beyond the barrier, to the left, right, top and bottom borders.

        Negative once a point has crossed the barrier.
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        return uv @ _SIDES + self._offsets

    def admissible(self, uv: ArrayLike) -> bool:
        """True when every point is strictly inside the barrier (V_r finite)."""
        return bool(self.distances(uv).min() > 0.0)

    def value(self, uv: ArrayLike) -> float:
        """V_r(s) for the pixels ``uv`` (n, 2); ``inf`` once a point is on or beyond the barrier."""
        d = self.distances(uv)
        if np.any(d <= 0.0):
            return float("inf")
        r = np.minimum(d / self.influence_px, 1.0)
        return float(np.sum(-np.log(r) + r - 1.0))

    def gradient(self, uv: ArrayLike) -> Array:
        """dV_r/ds as an (n, 2) array (d/du, d/dv per point), in 1/pixel.

        Raises
        ------
        ValueError
            When a point is on or beyond the barrier (the gradient does not exist there).
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        d = self.distances(uv)
        if np.any(d <= 0.0):
            raise ValueError("a point is on or beyond the planning barrier: the repulsive potential is infinite")
        a = self.influence_px
        dphi = np.where(d < a, 1.0 / a - 1.0 / d, 0.0)  # d phi / d delta, <= 0
        # delta_left = u - m, delta_right = W-1-m - u, delta_top = v - m, delta_bottom = H-1-m - v: chain rule.
        return dphi @ _SIDES.T


def repulsive_force(gradient_uv: ArrayLike, pixel_jacobian: ArrayLike) -> Array:
    """F_r = -(dV_r/dY)^T = -J^T (dV_r/ds)^T with J = ds/dY = L M (seed 002, force after eq. (3)).

    Parameters
    ----------
    gradient_uv:
        (n, 2) dV_r/ds from :meth:`ImageBorderPotential.gradient`.
    pixel_jacobian:
        (2n, 6) ds/dY in pixels: the pixel-scaled interaction matrix times M.
    """
    g = np.asarray(gradient_uv, dtype=float).reshape(-1)
    J = np.asarray(pixel_jacobian, dtype=float)
    if J.shape != (g.size, 6):
        raise ValueError(f"pixel_jacobian must be ({g.size}, 6) for {g.size // 2} points, got {J.shape}")
    return -(J.T @ g)
