"""AprilTag tracker on the native ViSP detector: ROI tracking with a full-frame fallback, sub-pixel corners, and the
two pose hypotheses of a planar target."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vsp.source.frame import Frame
from vsp.tracker.detections import Detections

#: ``roi_quad_decimate`` value of :class:`TagTracker` meaning "choose per frame from the predicted tag size".
AUTO = "auto"
#: Smallest tag side, in decimated pixels, that the automatic ROI decimation keeps.
AUTO_MIN_TAG_SIDE_PX = 48.0


class TagTracker:
    """Finds the target's tags frame after frame.

    After a frame where tags were found, the next frame is first searched inside a region of interest around the
    predicted corners (the last corners extrapolated with the last image motion, plus a margin); when a tag of the
    previous frame is not found there, the whole frame is searched. ``Detections.path`` tells which search gave the
    result. Corners are in full-image coordinates either way.

    Parameters
    ----------
    family, quad_decimate, quad_sigma, threads, refine_edges, decode_sharpening:
        vpDetectorAprilTag settings for the full-frame search (``family``: one of
        :func:`vsp._core.apriltag_families`).
    refine_corners:
        Re-measure the four sides of each tag on the full-resolution frame and intersect them (vsp's sub-pixel
        step, about 5x lower corner error than ViSP's alone; see docs/performance.md). Makes the corners
        independent of the decimation used to find the tag.
    tracking:
        Search around the previous corners first. False: every frame is a full-frame detection.
    roi_margin, roi_min_margin_px:
        Margin added around the predicted corners' bounding box: this fraction of its larger side, and at least
        this many pixels.
    predict_motion:
        Extrapolate the corners with their last image motion (constant velocity) to place the ROI.
    roi_quad_decimate:
        Quad decimation inside the ROI: ``"auto"`` (the largest integer up to 4 that keeps the smallest predicted tag
        side at 48 decimated pixels or more; only sensible with ``refine_corners``), ``None`` (same as
        ``quad_decimate``), or a number >= 1.
    redetect_interval:
        When > 0, a full-frame search at least every this many frames, to pick up tags that entered the image
        outside the ROI.
    """

    def __init__(
        self,
        family: str = "tag36h11",
        quad_decimate: float = 1.0,
        quad_sigma: float = 0.0,
        threads: int = 1,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
        *,
        refine_corners: bool = True,
        tracking: bool = True,
        roi_margin: float = 0.3,
        roi_min_margin_px: float = 24.0,
        predict_motion: bool = True,
        roi_quad_decimate: float | str | None = AUTO,
        redetect_interval: int = 0,
    ) -> None:
        if roi_quad_decimate == AUTO:
            # Without vsp's refinement, decimating would cost corner accuracy: keep quad_decimate then.
            roi_decimate_code = -AUTO_MIN_TAG_SIDE_PX if refine_corners else 0.0
        elif roi_quad_decimate is None:
            roi_decimate_code = 0.0
        elif isinstance(roi_quad_decimate, str):
            raise ValueError(f"roi_quad_decimate must be 'auto', None or a number >= 1, got {roi_quad_decimate!r}")
        else:
            roi_decimate_code = float(roi_quad_decimate)
            if not roi_decimate_code >= 1.0:
                raise ValueError(f"roi_quad_decimate must be 'auto', None or a number >= 1, got {roi_quad_decimate}")
        self.family = family
        from vsp._core import TagTrackerCore  # native (ViSP's AprilTag detector), loaded at first use

        self._core = TagTrackerCore(
            family=family,
            quad_decimate=quad_decimate,
            quad_sigma=quad_sigma,
            threads=threads,
            refine_edges=refine_edges,
            decode_sharpening=decode_sharpening,
            refine_corners=refine_corners,
            use_roi=tracking,
            roi_margin=roi_margin,
            roi_min_margin_px=roi_min_margin_px,
            predict_motion=predict_motion,
            roi_quad_decimate=roi_decimate_code,
            redetect_interval=redetect_interval,
        )

    def process(self, frame: Frame) -> Detections:
        """Find the tags in the frame's image (the :class:`~vsp.tracker.base.Tracker` stage)."""
        if frame.image is None:
            raise ValueError(f"frame {frame.index} has no image: the AprilTag tracker needs images")
        return self.detect(frame.image)

    def detect(self, image: NDArray[np.uint8]) -> Detections:
        """Find the tags in ``image`` (2-D uint8, C-contiguous; not copied)."""
        ids, corners, path = self._core.process(image)
        return Detections(ids=ids, corners=corners, path=path)

    def reset(self) -> None:
        """Forget the previous frames: the next frame is searched whole."""
        self._core.reset()

    @property
    def stats(self) -> dict[str, int]:
        """Frames processed, frames answered by the ROI search, and ROI searches that fell back to the full frame."""
        c = self._core
        return {"frames": c.frames, "roi_frames": c.roi_frames, "fallbacks": c.fallbacks}
