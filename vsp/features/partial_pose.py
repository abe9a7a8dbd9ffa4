"""The partial pose between the current camera c and the desired camera c*, for a planar target.

Malis, Chaumette & Boudet 1998 (seed 003), eq. (3)-(5): the Euclidean homography of the target plane between the
desired and the current view (normalized coordinates, ``Z p = Z* H p*``) decomposes as

    H = R + (t / d*) n*^T,      R = cRc*,  t = c t c*,  n* the unit normal of the plane in c* (n*^T X* = d* > 0),

and gives, without knowing the target's size, the ratios

    r = d / d* = 1 + n^T t / d* = det(H)  (n = R n*),      rho = Z / d* = r / (n^T p)      (eq. (4), (5))

and, for a point of the plane whose desired image is p*, ``Z / Z* = (H p*)_z`` and ``Z* / d* = 1 / (n*^T p*)``.

:class:`PartialPose` holds (R, t/d*, n*, H) and these derived quantities. It comes from one of two sources:

- the homography between the current and the desired image (unknown planar target, d* unknown: a law multiplies the
  ratios by its own estimate d^*), :func:`partial_poses_from_homographies` (:func:`partial_pose_from_homography` for
  one run), on the native DLT estimation and decomposition of N runs (``vsp._core.run_homographies``);
- a pose estimate of the known target, current and desired (d* then is known), :func:`partial_pose_from_poses`;
  with ``depth = "true"`` the simulation's true poses.

:class:`PartialPoses` holds the same for N runs ((N, 3, 3) rotations, ...), the form the laws compute with (the
live loop's one run is N = 1). :class:`PartialPoseEstimator` picks the source a scenario's ``depth`` key names. For
the homography it keeps, for each run (:class:`ObservedNormals`), one estimate of the plane normal n* (a constant of
the desired view): the decomposition's normal from the frame that observed it best so far (largest |t/d*|; near the
goal t -> 0 and n* is not observable, measurement noise then makes the decomposition's normal wander by tens of
degrees), and computes every frame's (R, t/d*) from H and that normal.
The first frame's normal is the physical solution closest to the desired optical axis (the target faces the desired
camera).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsp.camera import CameraIntrinsics
from vsp.features.observation import BatchObservation, DegenerateGeometry
from vsp.geometry import inverse, thetau_from_rotation
from vsp.run_states import RunStates

Array = NDArray[np.float64]

log = logging.getLogger(__name__)

PARTIAL_POSE_SOURCES = ("homography", "pose", "true")


def _homogeneous(xy: ArrayLike) -> Array:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.ones(len(xy))])


@dataclass(frozen=True)
class PartialPose:
    """Rotation, scaled translation and plane between the current and the desired camera.

    Attributes
    ----------
    R:
        cRc*.
    t_over_d:
        c t c* / d*.
    n_star:
        Unit normal of the target plane in c*, pointing from the camera to the plane.
    H:
        The Euclidean homography R + t_over_d n*^T (for the homography source: the measured one, scaled so that
        ``Z p = Z* H p*``).
    d_star:
        The distance d* (m) from c* to the plane when the source knows it (pose sources), else None.
    source:
        ``"homography"``, ``"pose"`` or ``"true"``.
    """

    R: Array
    t_over_d: Array
    n_star: Array
    H: Array
    d_star: float | None
    source: str

    def batch(self) -> "PartialPoses":
        """This partial pose as a batch of one."""
        return PartialPoses(self.R[None], self.t_over_d[None], self.n_star[None], self.H[None],
                            np.array([np.nan if self.d_star is None else self.d_star]),
                            np.full(1, "", dtype=object), self.source)

    @property
    def n(self) -> Array:
        """The plane normal in the current camera frame, R n*."""
        return self.batch().n[0]

    @property
    def r(self) -> float:
        """d / d* = 1 + n^T t / d* (seed 003, eq. (4))."""
        return float(self.batch().r[0])

    @property
    def cdRc(self) -> Array:
        """c*Rc = R^T."""
        return self.R.T

    @property
    def cdtc_over_d(self) -> Array:
        """c*tc / d* = -R^T t / d*: the current camera's position in the desired frame, in units of d*."""
        return self.batch().cdtc_over_d[0]

    @property
    def thetau(self) -> Array:
        """theta u of c*Rc (the rotation feature, see :mod:`vsp.features.thetau`)."""
        return self.batch().thetau[0]

    def rho(self, xy: ArrayLike) -> Array:
        """Z / d* of plane points seen at the current normalized coordinates ``xy`` (n, 2) (seed 003, eq. (5))."""
        return self.batch().rho(np.asarray(xy, dtype=float).reshape(1, -1, 2))[0]

    def rho_star(self, xy_star: ArrayLike) -> Array:
        """Z* / d* of plane points seen at ``xy_star`` (n, 2) in the desired view."""
        return self.batch().rho_star(np.asarray(xy_star, dtype=float).reshape(1, -1, 2))[0]

    def depth_ratio(self, xy_star: ArrayLike) -> Array:
        """Z / Z* of plane points whose desired images are ``xy_star`` (n, 2): (H p*)_z."""
        return self.batch().depth_ratio(np.asarray(xy_star, dtype=float).reshape(1, -1, 2))[0]

    def transfer(self, xy_star: ArrayLike) -> Array:
        """Current normalized coordinates (n, 2) of plane points whose desired images are ``xy_star``."""
        return self.batch().transfer(np.asarray(xy_star, dtype=float).reshape(1, -1, 2))[0]


@dataclass(frozen=True)
class PartialPoses:
    """The partial poses of N runs (:class:`PartialPose` over a leading batch dimension).

    Attributes
    ----------
    R, t_over_d, n_star, H:
        (N, 3, 3) cRc*, (N, 3) c t c* / d*, (N, 3) the unit normal n* in c*, (N, 3, 3) the homography.
    d_star:
        (N,) the distance d* (m) where the source knows it, nan where it does not (the homography).
    failed:
        (N,) why a run has no partial pose ('' where it has; its arrays are then the identity motion).
    source:
        ``"homography"``, ``"pose"`` or ``"true"``.

    Methods taking image points take (N or 1, m, 2) normalized coordinates and return (N, m). The derived arrays
    (n, r, c*Rc, theta u) are computed once.
    """

    R: Array
    t_over_d: Array
    n_star: Array
    H: Array
    d_star: Array
    failed: NDArray[np.object_]
    source: str

    def __len__(self) -> int:
        return len(self.R)

    @cached_property
    def n(self) -> Array:
        """(N, 3) the plane normal in the current camera frame, R n*."""
        return np.einsum("nij,nj->ni", self.R, self.n_star)

    @cached_property
    def r(self) -> Array:
        """(N,) d / d* = 1 + n^T t / d* (seed 003, eq. (4))."""
        return 1.0 + np.einsum("ni,ni->n", self.n, self.t_over_d)

    @cached_property
    def cdRc(self) -> Array:
        """(N, 3, 3) c*Rc = R^T."""
        return np.swapaxes(self.R, 1, 2)

    @property
    def cdtc_over_d(self) -> Array:
        """(N, 3) c*tc / d* = -R^T t / d*."""
        return -np.einsum("nji,nj->ni", self.R, self.t_over_d)

    @cached_property
    def thetau(self) -> Array:
        """(N, 3) theta u of c*Rc."""
        return thetau_from_rotation(self.cdRc)

    def rho(self, xy: Array) -> Array:
        """(N, m) Z / d* of plane points seen at the current normalized coordinates ``xy`` (seed 003, eq. (5))."""
        n = self.n
        return self.r[:, None] / (xy[..., 0] * n[:, None, 0] + xy[..., 1] * n[:, None, 1] + n[:, None, 2])

    def rho_star(self, xy_star: Array) -> Array:
        """(N, m) Z* / d* of plane points seen at ``xy_star`` in the desired view."""
        n = self.n_star
        return 1.0 / (xy_star[..., 0] * n[:, None, 0] + xy_star[..., 1] * n[:, None, 1] + n[:, None, 2])

    def depth_ratio(self, xy_star: Array) -> Array:
        """(N, m) Z / Z* of plane points whose desired images are ``xy_star``: (H p*)_z."""
        return self._image(xy_star, 2)

    def transfer(self, xy_star: Array) -> Array:
        """(N, m, 2) current normalized coordinates of plane points whose desired images are ``xy_star``."""
        w = self._image(xy_star, 2)
        return np.stack([self._image(xy_star, 0) / w, self._image(xy_star, 1) / w], axis=-1)

    def _image(self, xy_star: Array, row: int) -> Array:
        """(N, m) row ``row`` of H p*."""
        h = self.H[:, row]
        return xy_star[..., 0] * h[:, None, 0] + xy_star[..., 1] * h[:, None, 1] + h[:, None, 2]


def partial_poses_from_poses(cMo: Array, cdMo: ArrayLike, failed: NDArray[np.object_], source: str) -> PartialPoses:
    """The partial poses of N runs from their current poses (N, 4, 4) and the desired pose of the target plane
    z = 0 (known target); runs with a reason in ``failed`` (no pose) get the identity motion."""
    cdMo = np.asarray(cdMo, dtype=float)
    n_star, d_star = _plane_in_desired(cdMo)
    bad = failed != ""
    if bad.any():
        cMo = np.where(bad[:, None, None], cdMo, cMo)
    cMcd = cMo @ inverse(cdMo)
    R = cMcd[:, :3, :3]
    t_over_d = cMcd[:, :3, 3] / d_star
    H = R + t_over_d[:, :, None] * n_star
    n = len(R)
    return PartialPoses(R, t_over_d, np.broadcast_to(n_star, (n, 3)), H, np.full(n, d_star), failed, source)


def _plane_in_desired(cdMo: Array) -> tuple[Array, float]:
    """(n*, d*) of the target plane z = 0 in the desired camera frame, n* pointing from the camera to the plane."""
    n_star = cdMo[:3, 2].copy()
    d_star = float(n_star @ cdMo[:3, 3])
    if d_star < 0.0:
        n_star, d_star = -n_star, -d_star
    if not d_star > 0.0:
        raise DegenerateGeometry("the desired camera lies on the target plane (d* = 0)")
    return n_star, d_star


def partial_pose_from_poses(cMo: ArrayLike, cdMo: ArrayLike, source: str = "pose") -> PartialPose:
    """Partial pose from the current and the desired pose of the target plane z = 0 (known target)."""
    pp = partial_poses_from_poses(np.asarray(cMo, dtype=float)[None], cdMo, np.full(1, "", dtype=object), source)
    return PartialPose(pp.R[0], pp.t_over_d[0], pp.n_star[0].copy(), pp.H[0], float(pp.d_star[0]), source)


def motion_from_homography(H: ArrayLike, n_star: ArrayLike) -> tuple[Array, Array]:
    """(R, t/d*) from a Euclidean homography ``H = R + (t/d*) n*^T`` (scaled, middle singular value 1) and a known
    plane normal ``n_star``: the N = 1 case of :func:`motions_from_homographies`."""
    R, t_over_d = motions_from_homographies(np.asarray(H, dtype=float).reshape(1, 3, 3),
                                            np.asarray(n_star, dtype=float).reshape(1, 3))
    return R[0], t_over_d[0]


def motions_from_homographies(H: Array, n_star: Array) -> tuple[Array, Array]:
    """(N, 3, 3) R and (N, 3) t/d* from N Euclidean homographies ``H = R + (t/d*) n*^T`` (N, 3, 3) (scaled, middle
    singular value 1) and known plane normals ``n_star`` (N, 3).

    Vectors of the plane's direction (orthogonal to n*) keep their image under H: ``R a = H a``, ``R b = H b``, and
    ``R n* = H a x H b`` for a right-handed (a, b, n*); R is the rotation closest to ``[Ha, Hb, Ha x Hb] [a, b, n*]^T``
    (SVD) and ``t/d* = (H - R) n*``. Unlike the decomposition this stays well conditioned when t -> 0, where n* is
    not observable from H.
    """
    n = n_star / np.linalg.norm(n_star, axis=1, keepdims=True)
    axis = np.where((np.abs(n[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    a = np.cross(n, axis)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(n, a)
    Ha, Hb = np.einsum("nij,nj->ni", H, a), np.einsum("nij,nj->ni", H, b)
    M = np.stack([Ha, Hb, np.cross(Ha, Hb)], axis=2) @ np.swapaxes(np.stack([a, b, n], axis=2), 1, 2)
    U, _, Vt = np.linalg.svd(M)
    D = np.ones((len(H), 3))
    D[:, 2] = np.linalg.det(U @ Vt)
    R = (U * D[:, None, :]) @ Vt
    return R, np.einsum("nij,nj->ni", H - R, n)


def partial_pose_from_homography(
    uv_star: ArrayLike,
    uv: ArrayLike,
    intrinsics: CameraIntrinsics,
    reference_normal: ArrayLike | None = None,
    known_normal: ArrayLike | None = None,
) -> tuple[PartialPose, float]:
    """Partial pose from the homography between the desired (``uv_star``) and current (``uv``) pixels of the plane:
    the N = 1 case of :func:`partial_poses_from_homographies` (see there).

    Returns the partial pose and |t/d*| of the decomposition's own solution (how well this frame observes n*).
    Raises :class:`DegenerateGeometry` where that function reports the run as failed.
    """
    uv_star = np.ascontiguousarray(uv_star, dtype=float).reshape(-1, 2)
    uv = np.ascontiguousarray(uv, dtype=float).reshape(1, -1, 2)

    def row(v: ArrayLike | None) -> Array:
        return np.full((1, 3), np.nan) if v is None else np.asarray(v, dtype=float).reshape(1, 3)

    pp, observability = partial_poses_from_homographies(uv_star, uv, intrinsics, row(reference_normal),
                                                        row(known_normal))
    if pp.failed[0]:
        raise DegenerateGeometry(str(pp.failed[0]))
    return PartialPose(pp.R[0], pp.t_over_d[0], pp.n_star[0], pp.H[0], None, "homography"), float(observability[0])


def partial_poses_from_homographies(
    uv_star: Array, uv: Array, intrinsics: CameraIntrinsics, reference_normals: Array, known_normals: Array,
    homographies: tuple[Any, ...] | None = None,
) -> tuple[PartialPoses, Array]:
    """Partial poses of N runs from the homographies between the desired pixels ``uv_star`` (m, 2) of the plane and
    each run's current pixels ``uv`` (N, m, 2), and (N,) |t/d*| of each decomposition's own solution (how well the
    frame observes n*; 0 for a pure rotation).

    ``vsp._core.run_homographies`` estimates ``p ~ G p*`` (native normalised DLT), forms ``H = A^-1 G A`` with the
    controller's intrinsics ``A`` and decomposes it; of the solutions (best first: fewest points behind a camera,
    then the normal closest to the run's row of ``reference_normals``, a NaN row: the optical axis of c*) the first
    is taken. Where ``known_normals`` has a row (not NaN) the motion is computed from H and that normal instead
    (:func:`motions_from_homographies`). ``homographies``: that native call's result when the caller has it.

    A run fails (``failed`` says why, its arrays are the identity motion) on degenerate input (fewer than 4 points,
    collinear points), when the decomposition has no physical solution (every candidate puts a point behind a camera;
    checked only without a known normal: near the goal t/d* -> 0 and the candidates' normals, hence their visibility
    tests, are noise) and when d / d* = det H <= 0 (the current camera on the other side of the plane: a mirrored
    view, or wrong correspondences).
    """
    n, m = len(uv), len(uv_star)
    failed = np.full(n, "", dtype=object)
    if m < 4 or uv.shape[1] != m:
        failed[:] = f"a homography needs at least 4 matched points, got {uv.shape[1]} and {m}"
        eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        return (PartialPoses(eye, np.zeros((n, 3)), np.tile([0.0, 0.0, 1.0], (n, 1)), eye.copy(),
                             np.full(n, np.nan), failed, "homography"), np.zeros(n))
    if homographies is None:
        from vsp._core import run_homographies  # native, loaded at first use

        c = intrinsics
        homographies = run_homographies(uv_star, uv, c.px, c.py, c.u0, c.v0, reference_normals)
    ok, errors, H, R, t_over_d, n_star, violations, pure = (np.array(x, copy=True) if isinstance(x, np.ndarray)
                                                             else x for x in homographies)
    r = np.linalg.det(H)
    observability = np.where(pure, 0.0, np.sqrt(np.einsum("ij,ij->i", t_over_d, t_over_d)))
    known = ~np.isnan(known_normals[:, 0])
    for j in np.flatnonzero(~ok | ~(r > 0.0) | (~known & (violations > 0))):
        if not ok[j]:
            failed[j] = f"homography: {errors[j]}"
        elif not known[j] and violations[j]:
            failed[j] = (f"homography: no physical solution (the best puts {violations[j]} of {m} points behind a "
                         "camera)")
        else:
            failed[j] = f"homography: no physical solution (d / d* = det H = {r[j]:.3g} <= 0)"
    use = known & (failed == "")
    if use.any():
        normal = known_normals[use] / np.linalg.norm(known_normals[use], axis=1, keepdims=True)
        R[use], t_over_d[use] = motions_from_homographies(H[use], normal)
        n_star[use] = normal
    if (bad := failed != "").any():
        R[bad], t_over_d[bad], n_star[bad], H[bad] = np.eye(3), 0.0, (0.0, 0.0, 1.0), np.eye(3)
    return PartialPoses(R, t_over_d, n_star, H, np.full(n, np.nan), failed, "homography"), observability


@dataclass
class ObservedNormals(RunStates):
    """The homography source's state of each run: the plane normal n* kept from the frame that observed it best so
    far ((N, 3), nan before the first frame) and how well that frame observed it ((N,) |t/d*|, -1 before)."""

    normal: Array
    observability: Array

    @staticmethod
    def empty(n: int) -> "ObservedNormals":
        return ObservedNormals(np.full((n, 3), np.nan), np.full(n, -1.0))


class PartialPoseEstimator:
    """Per-frame partial poses of N runs from the source a scenario's ``depth`` key names.

    Parameters
    ----------
    source:
        ``"homography"`` (current vs desired image), ``"pose"`` (pose of the known target, estimated in both views
        with the controller's intrinsics) or ``"true"`` (simulation ground truth).
    uv_star:
        (n, 2) desired pixels of every target point (``target.points`` order), for the homography.
    cdMo:
        The controller's estimate of the desired pose (source ``"pose"``).
    cdMo_true:
        The true desired pose (source ``"true"``; None otherwise).

    The pose sources are arrays over the batch (one native call estimates every run's pose); the homography is
    estimated and decomposed run by run (native), each run with its own kept normal (:class:`ObservedNormals`).
    """

    def __init__(
        self, source: str, uv_star: ArrayLike, cdMo: ArrayLike | None = None, cdMo_true: ArrayLike | None = None
    ) -> None:
        if source not in PARTIAL_POSE_SOURCES:
            raise ValueError(f"depth: the partial pose comes from {' | '.join(PARTIAL_POSE_SOURCES)}, got {source!r}")
        if source == "pose" and cdMo is None:
            raise ValueError("depth = 'pose' needs the desired pose of the known target")
        if source == "true" and cdMo_true is None:
            raise ValueError("depth = 'true' needs the true desired pose (simulation only)")
        self.source = source
        self.uv_star = np.asarray(uv_star, dtype=float).reshape(-1, 2)
        self.cdMo = None if cdMo is None else np.asarray(cdMo, dtype=float)
        self.cdMo_true = None if cdMo_true is None else np.asarray(cdMo_true, dtype=float)

    def initial_state(self, n: int) -> ObservedNormals | None:
        """The state of ``n`` new runs (the homography's kept normal; None for the pose sources)."""
        return ObservedNormals.empty(n) if self.source == "homography" else None

    def estimate_batch(self, obs: BatchObservation, state: RunStates | None = None) -> PartialPoses:
        """The partial poses of the runs of ``obs`` (cached in the observation); ``state``: their
        :class:`ObservedNormals` (homography source, updated in place)."""
        key = f"partial_pose:{self.source}"
        if key in obs._cache:
            return obs._cache[key]
        if self.source == "homography":
            if not isinstance(state, ObservedNormals):
                raise TypeError("the homography source needs each run's ObservedNormals (initial_state)")
            pp = self._from_homography(obs, state)
        elif self.source == "pose":
            cMo, failed = obs.poses()
            pp = partial_poses_from_poses(cMo, self.cdMo, failed, "pose")  # type: ignore[arg-type]
        else:
            if obs.cMo_true is None:
                raise ValueError("depth = 'true' needs a simulated source that knows the true pose")
            none = np.full(len(obs), "", dtype=object)
            pp = partial_poses_from_poses(obs.cMo_true, self.cdMo_true, none, "true")  # type: ignore[arg-type]
        obs._cache[key] = pp
        return pp

    def _from_homography(self, obs: BatchObservation, state: ObservedNormals) -> PartialPoses:
        """Every run's partial pose from its homography (one native call for the batch) and the normal it keeps:
        the decomposition's own solution, with the kept normal as its reference, where it is physical and observes
        n* better than the kept normal's frame did (then kept); else the motion from the same H and the kept normal
        (:func:`partial_poses_from_homographies` both ways)."""
        from vsp._core import run_homographies  # native, loaded at first use

        uv_star, c = self.uv_star[obs.indices], obs.intrinsics
        none = np.full_like(state.normal, np.nan)
        native = None
        if len(obs.indices) >= 4:
            native = run_homographies(uv_star, obs.uv, c.px, c.py, c.u0, c.v0, state.normal)
        own, observability = partial_poses_from_homographies(uv_star, obs.uv, c, state.normal, none, native)
        better = (own.failed == "") & (observability > state.observability)
        state.normal[better], state.observability[better] = own.n_star[better], observability[better]
        from_kept = ~better & ~np.isnan(state.normal[:, 0])
        if not from_kept.any():
            return own
        kept, _ = partial_poses_from_homographies(uv_star, obs.uv, c, state.normal, state.normal, native)
        pick = from_kept[:, None]
        return PartialPoses(np.where(pick[:, :, None], kept.R, own.R), np.where(pick, kept.t_over_d, own.t_over_d),
                            np.where(pick, kept.n_star, own.n_star), np.where(pick[:, :, None], kept.H, own.H),
                            own.d_star, np.where(from_kept, kept.failed, own.failed), "homography")
