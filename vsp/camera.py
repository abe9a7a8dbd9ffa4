"""Pinhole camera intrinsics (no distortion) and the pixel <-> normalized coordinate maps.

ViSP's convention: ``u = u0 + px x``, ``v = v0 + py y`` with ``(x, y) = (X/Z, Y/Z)``; pixel centres lie at integer
``(u, v)``, ``u`` along the columns and ``v`` down the rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels and the image size."""

    width: int
    height: int
    px: float
    py: float
    u0: float
    v0: float

    def scaled(self, factors: ArrayLike) -> "CameraIntrinsics":
        """Intrinsics with (px, py, u0, v0) multiplied by ``factors`` (a calibration error model)."""
        k = np.asarray(factors, dtype=float).reshape(4)
        return CameraIntrinsics(
            self.width, self.height, self.px * k[0], self.py * k[1], self.u0 * k[2], self.v0 * k[3]
        )

    @property
    def matrix(self) -> Array:
        """The 3x3 matrix A with ``p = A (x, y, 1)``."""
        return np.array([[self.px, 0.0, self.u0], [0.0, self.py, self.v0], [0.0, 0.0, 1.0]])

    def to_normalized(self, uv: ArrayLike) -> Array:
        """Pixels (n, 2) -> normalized coordinates (n, 2)."""
        uv = np.asarray(uv, dtype=float)
        return np.stack([(uv[..., 0] - self.u0) / self.px, (uv[..., 1] - self.v0) / self.py], axis=-1)

    def to_pixels(self, xy: ArrayLike) -> Array:
        """Normalized coordinates (n, 2) -> pixels (n, 2)."""
        xy = np.asarray(xy, dtype=float)
        return np.stack([self.u0 + self.px * xy[..., 0], self.v0 + self.py * xy[..., 1]], axis=-1)

    def project(self, points_c: ArrayLike) -> Array:
        """Pixels of (n, 3) points given in the camera frame (Z must be > 0)."""
        P = np.asarray(points_c, dtype=float)
        return self.to_pixels(P[..., :2] / P[..., 2:3])

    def border_margin(self, uv: ArrayLike) -> float:
        """Smallest distance in pixels of any point to the image border; negative once a point is outside."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if uv.size == 0:
            return float("nan")
        margins = np.concatenate(
            [uv[:, 0], (self.width - 1) - uv[:, 0], uv[:, 1], (self.height - 1) - uv[:, 1]]
        )
        return float(margins.min())
