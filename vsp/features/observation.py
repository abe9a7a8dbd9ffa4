"""What the controller knows at one frame: measured target points, its own intrinsics, and derived estimates.

An :class:`Observation` is built once per frame by the pipeline from the tracker's output. Derived quantities (the
pose of the known target, depths) are computed on first use and cached, so a law pays only for what it reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.features.degenerate import DegenerateGeometry
from vsp.features.planar_pose import planar_poses
from vsp.features.points import project_points
from vsp.target import TargetModel

Array = NDArray[np.float64]


@dataclass
class Observation:
    """Features measured in one frame.

    Attributes
    ----------
    indices:
        (m,) indices into ``target.points`` of the points seen in this frame.
    uv:
        (m, 2) their measured pixels (with the scenario's pixel noise, if any).
    intrinsics:
        The controller's intrinsics (the true ones times the scenario's ``errors.intrinsics_factor``).
    target:
        The target model.
    cMo_true:
        Ground-truth pose when the source knows it (simulation), else None; only ``depth = "true"`` may read it.
    """

    indices: NDArray[np.int64]
    uv: Array
    intrinsics: CameraIntrinsics
    target: TargetModel
    cMo_true: Array | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def xy(self) -> Array:
        """(m, 2) normalized coordinates computed with the controller's intrinsics."""
        if "xy" not in self._cache:
            self._cache["xy"] = self.intrinsics.to_normalized(self.uv)
        return self._cache["xy"]

    @property
    def points_o(self) -> Array:
        """(m, 3) model points (target frame) matching ``uv``."""
        return self.target.points[self.indices]

    @property
    def complete(self) -> bool:
        """True when every point of the target was measured."""
        return len(self.indices) == len(self.target.points)

    def pose(self) -> Array:
        """Pose cMo of the known target estimated from the measured points (vpPose), with the controller's intrinsics.

        Raises :class:`DegenerateGeometry` when the estimation fails.
        """
        if "cMo" not in self._cache:
            from vsp._core import estimate_pose  # native (vpPose), loaded at first use

            cam = self.intrinsics
            try:
                cMo, residual = estimate_pose(self.points_o, self.uv, cam.px, cam.py, cam.u0, cam.v0)
            except (RuntimeError, ValueError) as e:
                raise DegenerateGeometry(f"pose estimation: {e}") from None
            self._cache["cMo"] = cMo
            self._cache["pose_residual_px"] = residual
        return self._cache["cMo"]

    def depths(self, source: str, desired_depths: Array | None = None) -> Array:
        """Depth Z of each measured point, from ``source``.

        ``"true"``: ground truth (simulation only); ``"pose"``: from the estimated pose of the known target;
        ``"desired"``: the desired depths Z* (``desired_depths``, indexed like ``target.points``).
        ``"homography"`` needs the desired image and the controller's d^*: the laws compute it from the partial pose
        (:class:`vsp.features.partial_pose.PartialPoseEstimator`, Z = (Z/Z*) (Z*/d*) d^*).
        """
        if source == "true":
            if self.cMo_true is None:
                raise ValueError("depth = 'true' needs a simulated source that knows the true pose")
            return project_points(self.cMo_true, self.points_o)[1]
        if source == "pose":
            return project_points(self.pose(), self.points_o)[1]
        if source == "desired":
            if desired_depths is None:
                raise ValueError("depth = 'desired' needs the desired depths")
            return np.asarray(desired_depths, dtype=float)[self.indices]
        raise ValueError(f"depth source {source!r} is not available here")


@dataclass
class BatchObservation:
    """The features of N runs at one step, the same points measured in every run (the atlas's ideal features).

    Attributes
    ----------
    indices:
        (m,) indices into ``target.points`` of the points measured in every run.
    uv:
        (N, m, 2) measured pixels.
    intrinsics:
        The controller's intrinsics (the same for every run of the batch).
    target:
        The target model.
    cMo_true:
        (N, 4, 4) ground-truth poses when the source knows them, else None.
    """

    indices: NDArray[np.int64]
    uv: Array
    intrinsics: CameraIntrinsics
    target: TargetModel
    cMo_true: Array | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    @staticmethod
    def of(obs: Observation) -> "BatchObservation":
        """The batch of one run holding ``obs`` (N = 1)."""
        return BatchObservation(
            obs.indices, obs.uv[None], obs.intrinsics, obs.target, None if obs.cMo_true is None else obs.cMo_true[None]
        )

    def __len__(self) -> int:
        return len(self.uv)

    def select(self, rows: NDArray[np.intp]) -> "BatchObservation":
        """The batch of the runs ``rows`` (indices), without this batch's cached estimates."""
        return BatchObservation(self.indices, self.uv[rows], self.intrinsics, self.target,
                                None if self.cMo_true is None else self.cMo_true[rows])

    def run(self, j: int) -> Observation:
        """Run ``j``'s observation (a view of its pixels)."""
        return Observation(self.indices, self.uv[j], self.intrinsics, self.target,
                           None if self.cMo_true is None else self.cMo_true[j])

    @property
    def xy(self) -> Array:
        """(N, m, 2) normalized coordinates computed with the controller's intrinsics."""
        if "xy" not in self._cache:
            c = self.intrinsics
            self._cache["xy"] = (self.uv - (c.u0, c.v0)) / (c.px, c.py)
        return self._cache["xy"]

    @property
    def points_o(self) -> Array:
        """(m, 3) model points (target frame) matching ``uv``."""
        return self.target.points[self.indices]

    def poses(self) -> tuple[Array, NDArray[np.object_]]:
        """(N, 4, 4) poses cMo estimated from the measured points with the controller's intrinsics, and (N,) the
        reason each failed ('' where it did not; the pose is then nan).

        A planar target (every model point at z = 0, vsp's tag boards) gets :func:`vsp.features.planar_pose.
        planar_poses`, all runs in one native call; any other runs :meth:`Observation.pose` (vpPose) run by run.
        """
        if "cMo" not in self._cache:
            points = self.points_o
            if not points[:, 2].any():
                self._cache["cMo"] = planar_poses(points, self.xy)
            else:
                n = len(self)
                cMo = np.full((n, 4, 4), np.nan)
                failed = np.full(n, "", dtype=object)
                for j in range(n):
                    try:
                        cMo[j] = Observation(self.indices, self.uv[j], self.intrinsics, self.target).pose()
                    except DegenerateGeometry as e:
                        failed[j] = str(e)
                self._cache["cMo"] = (cMo, failed)
        return self._cache["cMo"]

    def depths(self, source: str, desired_depths: Array | None = None) -> tuple[Array, NDArray[np.object_]]:
        """(N, m) depth of each measured point from ``source`` (see :meth:`Observation.depths`) and (N,) the reason
        it is not available for a run ('' where it is; its depths are then nan)."""
        n = len(self)
        if source == "true":
            if self.cMo_true is None:
                raise ValueError("depth = 'true' needs a simulated source that knows the true pose")
            return project_points(self.cMo_true, self.points_o)[1], np.full(n, "", dtype=object)
        if source == "pose":
            cMo, failed = self.poses()
            with np.errstate(invalid="ignore"):
                return project_points(cMo, self.points_o)[1], failed
        if source == "desired":
            if desired_depths is None:
                raise ValueError("depth = 'desired' needs the desired depths")
            Z = np.asarray(desired_depths, dtype=float)[self.indices]
            return np.broadcast_to(Z, (n, len(Z))), np.full(n, "", dtype=object)
        raise ValueError(f"depth source {source!r} is not available here")
