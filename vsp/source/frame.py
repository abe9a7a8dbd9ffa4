"""The unit a frame source produces."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Frame:
    """One acquired frame.

    Attributes
    ----------
    index:
        Frame number from the start of the run, counted by the source: a gap between two processed frames is the
        number of frames the camera delivered that the loop did not process (dropped).
    t:
        Capture time in seconds since the start of the run: simulated time ``index / rate_hz`` for simulated and
        recorded sources, wall-clock time for a live camera.
    image:
        The grayscale frame, or None in ideal-feature mode.
    cMo_true:
        Ground-truth target pose when the source knows it (simulation), else None.
    capture_wall:
        ``time.perf_counter()`` seconds at which the frame was captured (its exposure as the pacing clock
        schedules it, or when a live camera delivered it); the end-to-end latency is measured from here. None when
        the source does not know (the loop then uses the time it asked for the frame).
    available_wall:
        ``time.perf_counter()`` seconds at which the frame became available to the controller (a frame ring: when
        the producer published it); the latency's first part (the camera's own delay) is capture to available.
        None: when the source returned it.
    """

    index: int
    t: float
    image: NDArray[np.uint8] | None
    cMo_true: NDArray[np.float64] | None = None
    capture_wall: float | None = None
    available_wall: float | None = None
