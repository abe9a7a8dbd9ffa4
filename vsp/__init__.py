"""vsp: a real-time visual-servoing pipeline on ViSP.

Data flow: ``source`` (frames) -> ``tracker`` (AprilTag corners) -> ``features`` -> ``control`` (laws) -> ``robot``,
with ``recorder`` tapping each stage and ``pipeline`` running the loop at camera rate.

The Python API (:mod:`vsp.api`): ``vsp.load_scenario(name_or_path, **overrides)``, ``vsp.run(scenario, out=None,
realtime=False, force=False, stop=None)``, ``vsp.load_recording(path)``, ``vsp.replay(path, **options)``; with
``vsp.Scenario``, ``vsp.RunSummary``, ``vsp.StopRequest``. They, and the native module's functions, are imported
on first use (module ``__getattr__``), so ``import vsp`` is cheap.
"""

from __future__ import annotations

import importlib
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

#: The Python API, name -> module, imported on first access. ``vsp.replay`` is the replay package, which is callable
#: as :func:`vsp.api.replay` (a function of that name here would be replaced by the package once it is imported).
_API = {
    "load_scenario": "vsp.api",
    "run": "vsp.api",
    "load_recording": "vsp.api",
    "Scenario": "vsp.scenario",
    "ScenarioError": "vsp.scenario",
    "RunSummary": "vsp.pipeline.summary",
    "StopRequest": "vsp.pipeline.driver",
}


def __getattr__(name: str) -> Any:
    if name in _NATIVE:
        from vsp import _core

        return getattr(_core, name)
    if name == "replay":
        return importlib.import_module("vsp.replay")
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'vsp' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


#: Built from the two tables above, so that each public name is written once.
__all__ = [*_API, "replay", *sorted(_NATIVE), "__version__"]
