"""Frame sources of the simulation: the rendered camera and the ideal (analytic) one, both looking through the
simulated robot's current pose."""

from __future__ import annotations

from vsp.robot.simulated import SimulatedRobot
from vsp.source.frame import Frame
from vsp.source.synthetic import SyntheticCamera


class RenderedSource:
    """Renders what the camera carried by ``robot`` sees."""

    def __init__(self, robot: SimulatedRobot, camera: SyntheticCamera, rate_hz: float) -> None:
        self.robot = robot
        self.camera = camera
        self.dt = 1.0 / rate_hz
        self._index = 0

    def grab(self) -> Frame:
        cMo = self.robot.target_pose()
        frame = Frame(self._index, self._index * self.dt, self.camera.render(cMo), cMo)
        self._index += 1
        return frame


class IdealSource:
    """No image: the tracker stage projects the model analytically from the true pose (``features = "ideal"``)."""

    def __init__(self, robot: SimulatedRobot, rate_hz: float) -> None:
        self.robot = robot
        self.dt = 1.0 / rate_hz
        self._index = 0

    def grab(self) -> Frame:
        frame = Frame(self._index, self._index * self.dt, None, self.robot.target_pose())
        self._index += 1
        return frame
