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
