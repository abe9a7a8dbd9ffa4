"""vsp: a real-time visual-servoing pipeline on ViSP.

Data flow: ``source`` (frames) -> ``tracker`` (AprilTag corners) -> ``features`` -> ``control`` (laws) -> ``robot``,
with ``recorder`` tapping each stage and ``pipeline`` running the loop at camera rate.
"""

from __future__ import annotations

from vsp import _startup

if _startup.is_cli():  # Ctrl-C while the command starts: one line and 130 (see vsp/_startup.py)
    _startup.defer_sigint()

from vsp._core import (  # noqa: E402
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
