"""The simulated robot: a free-flying camera, as ViSP's vpSimulatorCamera."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vsp.geometry import exp_se3, inverse

# Advances shorter than this (s) are rounding noise between ``time`` and ``index / rate_hz``: ignored.
_TIME_EPS = 1e-9


class SimulatedRobot:
    """Integrates the camera velocity exactly over each period: ``cMo <- exp(v dt)^-1 cMo``.

    The robot has its own simulated clock ``time``: ``send_velocity(v, dt)`` moves it at ``v`` for ``dt`` (the
    zero-order hold of one frame period) and keeps ``v`` as the held command; ``advance_to(t)`` keeps executing
    the held command up to time ``t`` (frames dropped in real time: the robot does not stop between commands).

    Parameters
    ----------
    cMo:
        Initial pose of the target in the camera frame.
    """

    def __init__(self, cMo: NDArray[np.float64]) -> None:
        self._cMo = np.array(cMo, dtype=float)
        self.wMc = np.eye(4)  # camera pose in a fixed world frame = the initial camera frame
        self.path_length_m = 0.0
        self.time = 0.0
        self._held = np.zeros(6)

    def _move(self, v: NDArray[np.float64], dt: float) -> None:
        cMc_next = exp_se3(v, dt)  # c(t) M c(t+dt)
        self._cMo = inverse(cMc_next) @ self._cMo
        self.wMc = self.wMc @ cMc_next
        self.path_length_m += float(np.linalg.norm(cMc_next[:3, 3]))
        self.time += dt

    def send_velocity(self, v: NDArray[np.float64], dt: float) -> None:
        v = np.asarray(v, dtype=float).reshape(6)
        if not np.isfinite(v).all():
            raise ValueError(f"velocity command is not finite: {v}")
        if not dt >= 0.0:
            raise ValueError(f"velocity command duration must be >= 0 s, got {dt!r}")
        self._held = v.copy()
        self._move(v, dt)

    def advance_to(self, t: float) -> None:
        """Keep executing the held command until simulated time ``t`` (no-op when ``t`` is not later)."""
        if t > self.time + _TIME_EPS and np.any(self._held != 0.0):
            self._move(self._held, t - self.time)
        self.time = max(self.time, t)

    def target_pose(self) -> NDArray[np.float64]:
        return self._cMo.copy()

    def stop(self) -> None:
        """A simulated camera stops at once."""
        self._held = np.zeros(6)
