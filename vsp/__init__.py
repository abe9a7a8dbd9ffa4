"""vsp: a real-time visual-servoing pipeline on ViSP.

Data flow: ``source`` (frames) -> ``tracker`` (AprilTag corners) -> ``features`` -> ``control`` (laws) -> ``robot``,
with ``recorder`` tapping each stage and ``pipeline`` running the loop at camera rate.
"""

from __future__ import annotations

from importlib import metadata as _metadata
from typing import Any

from vsp import _startup

if _startup.is_cli():  # Ctrl-C while the command starts: one line and 130 (see vsp/_startup.py)
    _startup.defer_sigint()

try:
    __version__ = _metadata.version("vsp")  # written once, in pyproject.toml
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

#: What ``vsp`` re-exports from the native module; it is loaded at the first use of one of them (reading
#: recordings, ``vsp info``, ``vsp check`` and ``vsp trajectories`` work where the ViSP build is absent).
_NATIVE = frozenset({
    "AprilTagDetector",
    "apriltag_families",
    "decompose_homography",
    "estimate_homography",
    "estimate_pose",
    "estimate_pose_hypotheses",
    "refine_tag_corners",
    "visp_version",
})


def __getattr__(name: str) -> Any:
    if name in _NATIVE:
        from vsp import _core

        return getattr(_core, name)
    raise AttributeError(f"module 'vsp' has no attribute {name!r}")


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
