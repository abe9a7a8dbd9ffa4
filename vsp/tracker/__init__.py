"""Tracker stage: finds the target's tags in a frame and returns their corners in pixels (:class:`Tracker`)."""

from vsp.tracker.apriltag import TagTracker
from vsp.tracker.base import Tracker
from vsp.tracker.detections import Detections, PoseHypothesis

__all__ = ["Detections", "PoseHypothesis", "TagTracker", "Tracker"]
