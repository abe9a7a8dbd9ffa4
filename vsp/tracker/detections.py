"""What a tracker returns: the tags found in one frame (:class:`Detections`), and the poses that explain them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.target import TargetModel


@dataclass(frozen=True)
class PoseHypothesis:
    """One pose of the target that explains the detected corners.

    Attributes
    ----------
    cMo:
        (4, 4) pose of the target frame in the camera frame.
    residual_px:
        RMS reprojection error of the target's corners, pixels.
    """

    cMo: NDArray[np.float64]
    residual_px: float


@dataclass(frozen=True)
class Detections:
    """Tags found in one frame.

    Attributes
    ----------
    ids:
        (n,) tag ids, in detection order. Tags not in the target model are reported too.
    corners:
        (n, 4, 2) corners in full-image pixels, in the model's corner order (see :mod:`vsp.target`), ViSP's pixel
        convention (pixel centres at integer coordinates).
    path:
        How the frame was searched: ``"full"`` (whole frame), ``"roi"`` (around the corners predicted from the
        previous frame) or ``"ideal"`` (no image: :class:`vsp.tracker.ideal.IdealTracker`).
    """

    ids: NDArray[np.int32]
    corners: NDArray[np.float64]
    path: str = "full"

    def model_points(self, target: TargetModel) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Corners of the tags that belong to ``target``.

        Returns
        -------
        (indices, uv):
            ``indices`` into ``target.points`` (tag position * 4 + corner) and the matching (m, 2) pixels, sorted
            by index. Tags not in the model are left out; a tag id seen twice is used once (its first detection).
        """
        found: dict[int, NDArray[np.float64]] = {}  # tag position -> its corners (the first detection of an id)
        for tag_id, c in zip(np.asarray(self.ids).tolist(), self.corners, strict=False):
            i = target.tag_index(int(tag_id))
            if i is not None and i not in found:
                found[i] = c
        if not found:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
        tags = sorted(found)  # indices 4 i + corner: ordered by tag, then corner
        idx = (4 * np.asarray(tags, dtype=np.int64)[:, None] + np.arange(4, dtype=np.int64)).reshape(-1)
        uv = np.concatenate([found[i] for i in tags]) if len(tags) > 1 else np.array(found[tags[0]], dtype=float)
        return idx, uv

    def pose_hypotheses(self, target: TargetModel, intrinsics: CameraIntrinsics) -> list[PoseHypothesis]:
        """Both poses of the (planar) target that fit the detected corners, best first.

        A planar target seen small or nearly fronto-parallel has two poses with similar reprojection errors (the
        "flip" ambiguity); the second hypothesis lets a caller choose, e.g. the one closest to a pose prediction.
        When ``hypotheses[1].residual_px`` is much larger than ``hypotheses[0].residual_px`` there is no ambiguity.

        Parameters
        ----------
        target:
            The target model; only its tags found in this frame are used.
        intrinsics:
            Camera intrinsics (pixels).

        Returns
        -------
        list of PoseHypothesis
            Two hypotheses sorted by residual, or an empty list when no tag of the target was found.
        """
        indices, uv = self.model_points(target)
        if len(indices) == 0:
            return []
        from vsp._core import estimate_pose_hypotheses  # native (vpPose): loaded when asked for

        cam = intrinsics
        found = estimate_pose_hypotheses(target.points[indices], uv, cam.px, cam.py, cam.u0, cam.v0)
        return [PoseHypothesis(cMo, float(res)) for cMo, res in found]
