"""Partial pose from the homography between the current and the desired images (2 1/2 D visual servoing).

The target plane seen from the desired camera c* and the current camera c: a plane point ``X*`` (in c*) maps to
``X = R X* + t`` (in c), ``R = cRc*``, ``t = c t c*``. With ``n*`` the unit normal of the plane in c* pointing from the
camera to the plane and ``d* > 0`` its distance (``n*^T X* = d*``),

    ``X = H X*``,  ``H = R + (t / d*) n*^T`` (the Euclidean homography),

and in pixels ``p ~ G p*`` with ``G = A H A^-1`` (A the intrinsics), i.e. ``H = A^-1 G A``.

Malis' ratios, verified numerically in tests/test_homography.py: with H scaled so that its middle singular value is 1
and signed so that ``(H x*)_z > 0``,

- ``r = d / d* = det(H)``, with ``d = n^T (c t_o) > 0`` the distance of the *current* camera to the plane and
  ``n = R n*`` the normal in c (``det(H) = 1 + n^T t / d*`` and ``d = d* + n^T t``);
- ``rho = Z / d* = r / (n^T x)`` for a plane point seen at normalized coordinates ``x = (x, y, 1)`` in the current
  image, Z its depth in c.

(If H were taken the other way, ``p* ~ H' p``, then ``det(H') = d*/d``: the direction matters, not the scale.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsp.camera import CameraIntrinsics

Array = NDArray[np.float64]


@dataclass(frozen=True)
class HomographySolution:
    """One motion/plane pair consistent with H: ``H = R + t_over_d n_star^T``.

    Attributes
    ----------
    R:
        (3, 3) ``cRc*``.
    t_over_d:
        (3,) ``c t c* / d*``.
    n_star:
        (3,) unit normal of the plane in c*, pointing from the camera to the plane.
    violations:
        Correspondences that this solution puts behind one of the two cameras (0 for a physical solution).
    """

    R: Array
    t_over_d: Array
    n_star: Array
    violations: int


@dataclass(frozen=True)
class HomographyDecomposition:
    """The selected solution of ``H = R + (t/d*) n*^T``, Malis' ratios, and the other candidates.

    Attributes
    ----------
    R, t_over_d, n_star:
        The selected solution (see :class:`HomographySolution`): the physical one (every correspondence in front of
        both cameras) whose ``n_star`` is closest to the reference normal (default: the desired optical axis z).
    H:
        (3, 3) Euclidean homography ``x ~ H x*`` scaled so that its middle singular value is 1, ``(H x*)_z > 0``.
    solutions:
        Every candidate, best first (``solutions[0]`` is the selected one). Two are physical in general; without a
        reference normal they cannot be told apart from the correspondences alone.
    pure_rotation:
        True when H is a rotation (t = 0): ``n_star`` is then not observable and reported as the reference normal.
    G:
        (3, 3) pixel homography ``p ~ G p*`` when built from pixels, else None.
    inliers:
        (n,) bool, the correspondences used (all of them unless estimated robustly), else None.
    """

    R: Array
    t_over_d: Array
    n_star: Array
    H: Array
    solutions: tuple[HomographySolution, ...]
    pure_rotation: bool = False
    G: Array | None = None
    inliers: NDArray[np.bool_] | None = field(default=None)

    @property
    def r(self) -> float:
        """``d / d* = det(H)``: distance of the current camera to the plane over that of the desired camera."""
        return float(np.linalg.det(self.H))

    @property
    def n(self) -> Array:
        """The plane normal in the current camera frame, ``R n*``."""
        return self.R @ self.n_star

    def rho(self, x: ArrayLike) -> Array | float:
        """``Z / d* = r / (n^T x)`` of plane points seen at normalized coordinates ``x`` in the current image.

        Parameters
        ----------
        x:
            (2,) or (m, 2) normalized coordinates ``(x, y)`` in the current image (not pixels).

        Returns
        -------
        float or (m,) array
            Depth of each point in the current camera over the desired camera's distance to the plane.
        """
        xa = np.asarray(x, dtype=float)
        single = xa.ndim == 1
        xa = xa.reshape(-1, 2)
        if not np.all(np.isfinite(xa)):
            raise ValueError("x: coordinates must be finite")
        n = self.n
        denom = xa @ n[:2] + n[2]
        with np.errstate(divide="ignore"):
            out = self.r / denom
        return float(out[0]) if single else out

    @classmethod
    def from_homography(
        cls,
        H: ArrayLike,
        x_star: ArrayLike,
        x: ArrayLike,
        reference_normal: ArrayLike | None = None,
    ) -> "HomographyDecomposition":
        """Decompose a Euclidean homography ``x ~ H x*`` (any scale and sign).

        Parameters
        ----------
        H:
            (3, 3) Euclidean homography.
        x_star, x:
            (n, 2) normalized coordinates of correspondences in the desired and current images (n >= 1), used to
            fix the sign of H and to keep the solutions that put the points in front of both cameras.
        reference_normal:
            (3,) expected ``n_star``; the physical solution closest to it is selected.
        """
        from vsp._core import decompose_homography  # native, loaded at first use

        Hn, sols, pure = decompose_homography(
            np.asarray(H, dtype=float), x_star, x, None if reference_normal is None else np.asarray(reference_normal)
        )
        solutions = tuple(HomographySolution(R, t, n, int(v)) for R, t, n, v in sols)
        best = solutions[0]
        return cls(best.R, best.t_over_d, best.n_star, Hn, solutions, bool(pure))

    @classmethod
    def from_pixels(
        cls,
        p_star: ArrayLike,
        p: ArrayLike,
        intrinsics: CameraIntrinsics,
        reference_normal: ArrayLike | None = None,
        robust: bool = False,
        threshold_px: float = 2.0,
        seed: int = 0,
    ) -> "HomographyDecomposition":
        """Estimate ``p ~ G p*`` from pixel correspondences, then decompose ``H = A^-1 G A``.

        Parameters
        ----------
        p_star, p:
            (n, 2) pixels of the same plane points in the desired and current images, n >= 4, not collinear.
        intrinsics:
            The camera's intrinsics (the same camera in both views).
        reference_normal:
            (3,) expected ``n_star`` (see :meth:`from_homography`).
        robust:
            RANSAC (inliers within ``threshold_px`` of ``G p*``) instead of the normalised DLT on all points.
        seed:
            Seed of RANSAC's sampling (results are deterministic for a given seed).
        """
        from vsp._core import estimate_homography  # native, loaded at first use

        G, inliers = estimate_homography(
            p_star, p, method="ransac" if robust else "dlt", threshold=threshold_px, seed=seed
        )
        A = intrinsics.matrix
        H = np.linalg.solve(A, G @ A)
        x_star = intrinsics.to_normalized(np.asarray(p_star, dtype=float)[inliers])
        x = intrinsics.to_normalized(np.asarray(p, dtype=float)[inliers])
        d = cls.from_homography(H, x_star, x, reference_normal)
        return cls(d.R, d.t_over_d, d.n_star, d.H, d.solutions, d.pure_rotation, G, inliers)
