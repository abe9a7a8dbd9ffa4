"""AprilTag tracker on the native ViSP detector."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vsp._core import AprilTagDetector
from vsp.target import TargetModel


@dataclass(frozen=True)
class Detections:
    """Tags found in one frame.

    Attributes
    ----------
    ids:
        (n,) tag ids, in detection order.
    corners:
        (n, 4, 2) corners in pixels, in the model's corner order (see :mod:`vsp.target`).
    path:
        How the frame was searched: ``"full"`` (whole frame) or ``"roi"`` (around the predicted corners).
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
            by index. Tags not in the model are left out.
        """
        idx: list[int] = []
        uv: list[NDArray[np.float64]] = []
        seen: set[int] = set()
        for tag_id, c in zip(self.ids, self.corners):
            i = target.tag_index(int(tag_id))
            if i is None or i in seen:
                continue
            seen.add(i)
            idx.extend(range(4 * i, 4 * i + 4))
            uv.append(c)
        if not idx:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
        order = np.argsort(idx)
        return np.asarray(idx, dtype=np.int64)[order], np.concatenate(uv)[order]


class TagTracker:
    """Detects the target's tags frame after frame.

    Parameters
    ----------
    family, quad_decimate, quad_sigma, threads, refine_edges, decode_sharpening:
        vpDetectorAprilTag settings.
    """

    def __init__(
        self,
        family: str = "tag36h11",
        quad_decimate: float = 1.0,
        quad_sigma: float = 0.0,
        threads: int = 1,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
    ) -> None:
        self._detector = AprilTagDetector(
            family=family,
            quad_decimate=quad_decimate,
            quad_sigma=quad_sigma,
            threads=threads,
            refine_edges=refine_edges,
            decode_sharpening=decode_sharpening,
        )

    def process(self, frame: NDArray[np.uint8]) -> Detections:
        """Find the tags in ``frame`` (2-D uint8)."""
        ids, corners = self._detector.detect(frame)
        return Detections(ids=ids, corners=corners, path="full")

    def reset(self) -> None:
        """Forget any state kept between frames."""
