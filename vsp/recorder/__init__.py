"""Recorder: taps every stage of the loop into one MCAP file, readable in Foxglove."""

from vsp.recorder import topics
from vsp.recorder.mcap_recorder import Recorder

__all__ = ["Recorder", "topics"]
