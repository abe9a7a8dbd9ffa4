"""Recorder: taps every stage of the loop into one MCAP file, readable in Foxglove."""

from vsp.recorder.mcap_recorder import Recorder
from vsp.recorder import topics

__all__ = ["Recorder", "topics"]
