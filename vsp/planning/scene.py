"""The configuration space of image-space path planning and the scenes it plans in (Mezouar & Chaumette 2000,
seed 002, Sections 2 and 3; see :mod:`vsp.planning.planner` for the whole method).

Y = (t, theta-u) of the current camera relative to the desired one, its Jacobian M to the camera velocity screw,
and the images of the target along a path: from the model for a known target (:class:`KnownTargetScene`), from
the homography for an unknown planar one (:class:`PlanarTargetScene`).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsp.camera import CameraIntrinsics
from vsp.features.points import point_interaction_matrix
from vsp.features.thetau import sinc
from vsp.geometry import homogeneous, inverse, rotation_from_thetau, skew, thetau_from_rotation, transform_points

Array = NDArray[np.float64]


def thetau_jacobian_inverse(tu: ArrayLike) -> Array:
    """L_w^-1 = I - theta/2 sinc^2(theta/2) [u]x + (1 - sinc(theta)) [u]x^2 (closed form, for M)."""
    tu = np.asarray(tu, dtype=float).reshape(3)
    theta = float(np.linalg.norm(tu))
    if theta < 1e-9:
        return np.eye(3) - 0.5 * skew(tu)
    K = skew(tu / theta)
    return np.eye(3) - 0.5 * theta * sinc(theta / 2.0) ** 2 * K + (1.0 - sinc(theta)) * K @ K


def configuration_jacobian(Y: ArrayLike, translation_scale: float = 1.0) -> Array:
    """M (6x6) with T = M dY/dt: M = [[d c*Rc^T, 0], [0, L_w^-1]] (seed 002, after eq. (4) and eq. (10)).

    Parameters
    ----------
    Y:
        (t, theta-u), t in units of ``translation_scale`` metres.
    translation_scale:
        d: 1 for a known target (t in metres), d^* for the planar target (t = t/d*).
    """
    Y = np.asarray(Y, dtype=float).reshape(6)
    M = np.zeros((6, 6))
    M[:3, :3] = float(translation_scale) * rotation_from_thetau(Y[3:]).T
    M[3:, 3:] = thetau_jacobian_inverse(Y[3:])
    return M


def configuration_from_pose(cdMc: ArrayLike, translation_scale: float = 1.0) -> Array:
    """Y = (c*tc / d, theta-u(c*Rc)) of the current camera seen from the desired one."""
    cdMc = np.asarray(cdMc, dtype=float)
    return np.concatenate([cdMc[:3, 3] / float(translation_scale), thetau_from_rotation(cdMc[:3, :3])])


def pose_from_configuration(Y: ArrayLike, translation_scale: float = 1.0) -> Array:
    """c*Mc of a configuration Y (inverse of :func:`configuration_from_pose`)."""
    Y = np.asarray(Y, dtype=float).reshape(6)
    return homogeneous(rotation_from_thetau(Y[3:]), Y[:3] * float(translation_scale))


# ----------------------------------------------------------------------------------------------------------------
# What the planner projects


class PlanningScene(Protocol):
    """The target as the planner sees it: the image of its points at a configuration Y."""

    translation_scale: float
    """Metres per unit of Y's translation (1, or d^* for the planar target); enters M."""

    def image(self, Y: Array) -> tuple[Array, Array]:
        """Normalized coordinates (n, 2) and depths Z (n,) in metres (using the depth estimate d^* if needed)."""
        ...


class KnownTargetScene:
    """A target whose model is known: its points in the desired camera frame (seed 002, Section 2).

    Parameters
    ----------
    points_cd:
        (n, 3) target points in the desired camera frame c*, metres (``cdMo`` applied to the model).
    """

    translation_scale = 1.0

    def __init__(self, points_cd: ArrayLike) -> None:
        P = np.asarray(points_cd, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
            raise ValueError(f"points_cd must be (n >= 3, 3), got shape {P.shape}")
        if np.any(P[:, 2] <= 0.0):
            raise ValueError("a target point is behind the desired camera (Z* <= 0)")
        self.points_cd = P

    @classmethod
    def from_poses(cls, cMo: ArrayLike, cdMo: ArrayLike, points_o: ArrayLike) -> tuple["KnownTargetScene", Array]:
        """The scene and the start Y_i from the initial and desired poses of the target (seed 002, Section 2):
        c*Rc = c*Ro cRo^T, c*tc = -c*Rc ct_o + c*t_o."""
        cdMc = np.asarray(cdMo, dtype=float) @ inverse(cMo)
        return cls(transform_points(cdMo, points_o)), configuration_from_pose(cdMc)

    def image(self, Y: Array) -> tuple[Array, Array]:
        """The model seen from Y: X = c*Rc^T (X* - c*tc)."""
        R = rotation_from_thetau(Y[3:])
        P = (self.points_cd - Y[:3]) @ R
        return P[:, :2] / P[:, 2:3], P[:, 2].copy()


class PlanarTargetScene:
    """An unknown planar target known through its desired image and the plane normal n* (seed 002, Section 3).

    Parameters
    ----------
    xy_star:
        (n, 2) desired normalized coordinates of the points (controller's intrinsics).
    n_star:
        Unit normal of the plane in c*, pointing from the camera to the plane (n*^T X* = d* > 0).
    d_star:
        The controller's estimate of d^*, the distance from c* to the plane (metres); it enters L and M only.
    """

    def __init__(self, xy_star: ArrayLike, n_star: ArrayLike, d_star: float) -> None:
        xy = np.asarray(xy_star, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 4:
            raise ValueError(f"xy_star must be (n >= 4, 2), got shape {xy.shape}")
        n = np.asarray(n_star, dtype=float).reshape(3)
        norm = float(np.linalg.norm(n))
        if not (math.isfinite(norm) and norm > 0.0):
            raise ValueError(f"n_star must be a non-zero vector, got {n}")
        if not (math.isfinite(d_star) and d_star > 0.0):
            raise ValueError(f"d_star must be > 0, got {d_star}")
        self.p_star = np.column_stack([xy, np.ones(len(xy))])
        self.n_star = n / norm
        self.translation_scale = float(d_star)
        self._nx = self.p_star @ self.n_star  # n*^T x*_j = d* / Z*_j
        if np.any(self._nx <= 0.0):
            raise ValueError("the plane normal n* does not face the desired camera (n*^T x* <= 0 for a point)")

    @classmethod
    def from_homography(
        cls, cRcd: ArrayLike, t_over_d: ArrayLike, n_star: ArrayLike, xy_star: ArrayLike, d_star: float
    ) -> tuple["PlanarTargetScene", Array]:
        """The scene and Y_i from a decomposition H = cRc* + (ct_c*/d*) n*^T (seed 002, eq. (7)):
        c*Rc = cRc*^T, c*tc / d* = -cRc*^T (ct_c* / d*)."""
        R = np.asarray(cRcd, dtype=float)
        t = np.asarray(t_over_d, dtype=float).reshape(3)
        Y_i = np.concatenate([-R.T @ t, thetau_from_rotation(R.T)])
        return cls(xy_star, n_star, d_star), Y_i

    def homography(self, Y: Array) -> Array:
        """H_k = c*Rc^T - c*Rc^T (t_k/d*) n*^T with x_k ~ H_k x* (seed 002, eq. (7) and (11))."""
        Rt = rotation_from_thetau(Y[3:]).T
        return Rt - Rt @ np.outer(Y[:3], self.n_star)

    def image(self, Y: Array) -> tuple[Array, Array]:
        """x_k ~ H_k x* (seed eq. (11)) and Z = rho d^* with rho = (H_k x*)_z / (n*^T x*) (seed eq. (8))."""
        p = self.p_star @ self.homography(Y).T
        rho = p[:, 2] / self._nx
        return p[:, :2] / p[:, 2:3], rho * self.translation_scale


def pixel_jacobian(
    scene: PlanningScene, Y: Array, intrinsics: CameraIntrinsics, image: tuple[Array, Array] | None = None
) -> Array:
    """ds/dY (2n, 6) in pixels: diag(px, py) L(s, Z) M (seed 002, the product M^T L^T of F_r).

    ``image``: ``scene.image(Y)`` when already computed.
    """
    xy, Z = scene.image(Y) if image is None else image
    L = point_interaction_matrix(xy, Z)
    J = L @ configuration_jacobian(Y, scene.translation_scale)
    J[0::2] *= intrinsics.px
    J[1::2] *= intrinsics.py
    return J


# ----------------------------------------------------------------------------------------------------------------
# The planner
