"""Robot stage: what executes the camera velocity screw."""

from vsp.robot.base import Robot
from vsp.robot.null import NullRobot
from vsp.robot.simulated import SimulatedRobot

__all__ = ["NullRobot", "Robot", "SimulatedRobot"]
