"""A robot sink for open-loop sources (a recorded video, an image folder): commands are kept, nothing moves."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class NullRobot:
    """Accepts velocity commands and discards them; knows no pose.

    Used when frames do not depend on the commands (offline video), so the loop can still run the tracker and the
    law on every frame and record what it would have sent.

    Attributes
    ----------
    commands:
        Number of commands received.
    last_velocity:
        The last screw received (zero after :meth:`stop`).
    """

    def __init__(self) -> None:
        self.commands = 0
        self.last_velocity = np.zeros(6)
        self.path_length_m = float("nan")
        self.wMc: NDArray[np.float64] | None = None

    def send_velocity(self, v: NDArray[np.float64], dt: float) -> None:
        v = np.asarray(v, dtype=float).reshape(6)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity command is not finite: {v}")
        self.commands += 1
        self.last_velocity = v.copy()

    def target_pose(self) -> None:
        return None

    def stop(self) -> None:
        self.last_velocity = np.zeros(6)
