"""Open-loop replay of recordings through the live pipeline, and what-if replays with other settings.

The package is callable: ``vsp.replay(path, **options)`` is :func:`vsp.api.replay` (options and what-if keys as
keywords); :func:`vsp.replay.replay.replay` is the function underneath (overrides as one dict).
"""

import sys
import types
from typing import Any

from vsp.replay.replay import ReplayResult, replay
from vsp.replay.whatif import replay_scenario

__all__ = ["ReplayResult", "replay", "replay_scenario"]


class _CallablePackage(types.ModuleType):
    """This package, which ``vsp.replay(path, **options)`` calls (the name is the top-level API's too)."""

    def __call__(self, path: Any, **options: Any) -> ReplayResult:
        from vsp.api import replay as api_replay

        return api_replay(path, **options)


sys.modules[__name__].__class__ = _CallablePackage
