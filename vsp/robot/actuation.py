"""Errors in the robot Jacobian: the simulated robot executes a distorted version of the commanded screw.

A controller commands the camera velocity screw (v, w) in the camera frame; a real arm turns it into joint velocities
through its Jacobian and the hand-eye calibration eMc. With a hand-eye rotation known only up to a rotation dR, and a
velocity scale off by a factor k (seed 003, Section 5: "the 2D 1/2 visual servoing is robust also in presence of
errors in the robot Jacobian"), the camera moves with

    (v_executed, w_executed) = k (dR v, dR w)

(the translation part of a hand-eye error, which adds [t]x dR w to v, is not modelled). The scenario keys are
``errors.robot_rotation_deg`` (theta-u of dR) and ``errors.robot_scale`` (k); :func:`actuation_matrix` builds the
6 x 6 map and :class:`ActuatedRobot` applies it to every command of a wrapped robot (the simulated one: a real robot
has its own errors).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.geometry import rotation_from_thetau
from vsp.robot.base import Robot

Array = NDArray[np.float64]


def actuation_matrix(rotation_deg: Any, scale: float) -> Array | None:
    """The 6 x 6 map k diag(dR, dR) from the commanded to the executed screw; None when it is the identity.

    Raises
    ------
    ValueError
        When ``scale`` is not a positive finite number or ``rotation_deg`` not 3 finite numbers.
    """
    tu = np.asarray(rotation_deg, dtype=float).reshape(-1)
    if tu.shape != (3,) or not np.all(np.isfinite(tu)):
        raise ValueError(f"errors.robot_rotation_deg must be 3 finite numbers (theta-u, deg), got {rotation_deg!r}")
    if not (np.isfinite(scale) and scale > 0.0):
        raise ValueError(f"errors.robot_scale must be > 0, got {scale!r}")
    if not np.any(tu) and scale == 1.0:
        return None
    R = rotation_from_thetau(np.radians(tu))
    M = np.zeros((6, 6))
    M[:3, :3] = M[3:, 3:] = scale * R
    return M


class ActuatedRobot:
    """A robot whose every command is distorted by ``M`` before it is executed (see the module doc).

    Everything else (``target_pose``, ``stop``, the simulated robot's ``wMc``, ``path_length_m``, ``advance_to``,
    ...) is the wrapped robot's.

    Parameters
    ----------
    robot:
        The robot that executes the distorted commands.
    M:
        (6, 6) commanded -> executed screw.
    """

    def __init__(self, robot: Robot, M: Array) -> None:
        self.robot = robot
        self.M = np.asarray(M, dtype=float).reshape(6, 6)

    def send_velocity(self, v: Array, dt: float) -> None:
        self.robot.send_velocity(self.M @ np.asarray(v, dtype=float).reshape(6), dt)

    def target_pose(self) -> Array | None:
        return self.robot.target_pose()

    def stop(self) -> None:
        self.robot.stop()

    def __getattr__(self, name: str) -> Any:
        if name == "robot":  # not yet set (copy, pickling): do not recurse
            raise AttributeError(name)
        return getattr(self.robot, name)
