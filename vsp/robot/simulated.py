"""The simulated robot: a free-flying camera, as ViSP's vpSimulatorCamera."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vsp.geometry import exp_se3, inverse


class SimulatedRobot:
    """Integrates the camera velocity exactly over each period: ``cMo <- exp(v dt)^-1 cMo``.

    Parameters
    ----------
    cMo:
        Initial pose of the target in the camera frame.
    """

    def __init__(self, cMo: NDArray[np.float64]) -> None:
        self._cMo = np.array(cMo, dtype=float)
        self.wMc = np.eye(4)  # camera pose in a fixed world frame = the initial camera frame
        self.path_length_m = 0.0

    def send_velocity(self, v: NDArray[np.float64], dt: float) -> None:
        v = np.asarray(v, dtype=float).reshape(6)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity command is not finite: {v}")
        cMc_next = exp_se3(v, dt)  # c(t) M c(t+dt)
        self._cMo = inverse(cMc_next) @ self._cMo
        self.wMc = self.wMc @ cMc_next
        self.path_length_m += float(np.linalg.norm(cMc_next[:3, 3]))

    def target_pose(self) -> NDArray[np.float64]:
        return self._cMo.copy()

    def stop(self) -> None:
        """A simulated camera stops at once."""
