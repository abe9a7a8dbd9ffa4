"""Open-loop replay of recordings through the live pipeline, and what-if replays with other settings."""

from vsp.replay.replay import ReplayResult, replay
from vsp.replay.whatif import replay_scenario

__all__ = ["ReplayResult", "replay", "replay_scenario"]
