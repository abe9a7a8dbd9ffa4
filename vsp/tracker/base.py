"""The interface of the tracker stage: a frame in, the target's tags found in it out."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from vsp.source.frame import Frame
from vsp.tracker.detections import Detections


@runtime_checkable
class Tracker(Protocol):
    """Finds the target's tags in one frame after another.

    The AprilTag tracker (:class:`~vsp.tracker.apriltag.TagTracker`) reads ``frame.image``; the ideal tracker
    (:class:`~vsp.tracker.ideal.IdealTracker`) projects the target at ``frame.cMo_true``. ``reset()`` forgets what
    earlier frames taught (the next frame is searched whole).
    """

    def process(self, frame: Frame) -> Detections: ...

    def reset(self) -> None: ...
