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
        Frame number from the start of the run.
    t:
        Capture time in seconds since the start of the run.
    image:
        The grayscale frame, or None in ideal-feature mode.
    cMo_true:
        Ground-truth target pose when the source knows it (simulation), else None.
    """

    index: int
    t: float
    image: NDArray[np.uint8] | None
    cMo_true: NDArray[np.float64] | None = None
