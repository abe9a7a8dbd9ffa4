"""The protocol a robot driver implements for vsp (eye-in-hand, 6 dof, velocity control)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@runtime_checkable
class Robot(Protocol):
    """A velocity-controlled eye-in-hand robot.

    ``send_velocity(v, dt)`` commands the camera velocity screw ``v = (vx, vy, vz, wx, wy, wz)`` (m/s, rad/s,
    camera frame) for the next ``dt`` seconds; a zero screw must stop the robot. ``target_pose()`` returns the
    target pose in the camera frame (cMo) when the robot can give one (a simulator, or a calibrated arm with a
    known target), else None. ``stop()`` brings the robot to rest; it is called when a run ends for any reason.
    """

    def send_velocity(self, v: NDArray[np.float64], dt: float) -> None: ...

    def target_pose(self) -> NDArray[np.float64] | None: ...

    def stop(self) -> None: ...
