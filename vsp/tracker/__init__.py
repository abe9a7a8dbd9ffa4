"""Tracker stage: finds the target's tags in a frame and returns their corners in pixels."""

from vsp.tracker.apriltag import Detections, PoseHypothesis, TagTracker

__all__ = ["Detections", "PoseHypothesis", "TagTracker"]
