"""vsp: a real-time visual-servoing pipeline on ViSP.

Data flow: ``source`` (frames) -> ``tracker`` (AprilTag corners) -> ``features`` -> ``control`` (laws) -> ``robot``,
with ``recorder`` tapping each stage and ``pipeline`` running the loop at camera rate.
"""

from __future__ import annotations

from vsp._core import (
    AprilTagDetector,
    apriltag_families,
    decompose_homography,
    estimate_homography,
    estimate_pose,
    estimate_pose_hypotheses,
    refine_tag_corners,
    visp_version,
)

__version__ = "0.1.0"

__all__ = [
    "AprilTagDetector",
    "apriltag_families",
    "decompose_homography",
    "estimate_homography",
    "estimate_pose",
    "estimate_pose_hypotheses",
    "refine_tag_corners",
    "visp_version",
    "__version__",
]
