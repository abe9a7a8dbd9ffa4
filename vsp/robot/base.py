"""The protocol a robot driver implements for vsp (eye-in-hand, 6 dof, velocity control).

A driver for a real arm needs three methods and no base class (``isinstance(driver, Robot)`` checks them)::

    class MyArmDriver:
        def send_velocity(self, v, dt):   # v = (vx, vy, vz, wx, wy, wz) in the camera frame, m/s and rad/s
            self.arm.set_camera_velocity(v, timeout=3 * dt)
        def target_pose(self):            # cMo when known (calibrated arm + known target pose), else None
            return None
        def stop(self):
            self.arm.set_camera_velocity([0.0] * 6)

The loop calls ``send_velocity`` once per processed frame, right after the law, and ``stop`` once when the run ends
for any reason (converged, lost, error, interrupt). It never calls them from another thread.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@runtime_checkable
class Robot(Protocol):
    """A velocity-controlled eye-in-hand robot.

    ``send_velocity(v, dt)`` commands the camera velocity screw ``v = (vx, vy, vz, wx, wy, wz)`` (m/s, rad/s,
    camera frame). The robot holds it until the next command; ``dt`` is the frame period, the time until the next
    command is expected (a driver may use a small multiple of it as its watchdog: if no command follows, stop). A
    zero screw must stop the robot. ``target_pose()`` returns the target pose in the camera frame (cMo) when the
    robot can give one (a simulator, or a calibrated arm with a known target), else None. ``stop()`` brings the
    robot to rest; it is called when a run ends for any reason, and must not raise when the robot is already at rest.
    """

    def send_velocity(self, v: NDArray[np.float64], dt: float) -> None: ...

    def target_pose(self) -> NDArray[np.float64] | None: ...

    def stop(self) -> None: ...


@runtime_checkable
class TrackedRobot(Robot, Protocol):
    """A robot that knows where its camera went (the simulated one): ``wMc``, the camera pose in a fixed world
    frame before the next command moves it (None when unknown); ``path_length_m``, the distance the camera has
    travelled (nan when unknown)."""

    wMc: NDArray[np.float64] | None
    path_length_m: float


def robot_wMc(robot: Robot) -> NDArray[np.float64] | None:
    """The camera pose of ``robot`` in its world frame when it knows it (a :class:`TrackedRobot`), else None."""
    return robot.wMc if isinstance(robot, TrackedRobot) else None
