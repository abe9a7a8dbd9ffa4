"""vsp: a real-time visual-servoing pipeline on ViSP.

Data flow: ``source`` (frames) -> ``tracker`` (AprilTag corners) -> ``features`` -> ``control`` (laws) -> ``robot``,
with ``recorder`` tapping each stage and ``pipeline`` running the loop at camera rate.
"""

from __future__ import annotations

try:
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
except KeyboardInterrupt:  # Ctrl-C while the native module loads (start-up): one line and 130, not a traceback
    import sys

    sys.stderr.write("vsp: interrupted\n")
    raise SystemExit(130) from None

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
