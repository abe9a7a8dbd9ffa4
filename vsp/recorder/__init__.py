"""Recorder: taps every stage of the loop into one MCAP file, readable in Foxglove.

The layout it writes is :mod:`vsp.layout`'s; ``topics`` and ``schemas`` are re-exported here for older imports.
"""

from vsp.layout import schemas, topics
from vsp.recorder.mcap_recorder import Recorder

__all__ = ["Recorder", "schemas", "topics"]
