"""The translation feature: t = c*tc, the current camera's position in the desired camera frame.

It vanishes at the goal; for a camera moving with (v, w) in its own frame, ``d(c*tc)/dt = c*Rc v``, so its
interaction matrix is ``[c*Rc, 0]`` (the first block row of the PBVS task Jacobian, Chaumette 1998 (seed 001) eq. (9),
and of the second 2 1/2 D form, Chaumette & Malis 2000 (seed 000) eq. (13) with R = c*Rc, "the rotation from the
current to the desired camera frame"). The law that drives it, ``v = -lambda c*Rc^T c*tc``, moves the camera on a
straight line towards the desired position.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def translation_interaction_matrix(cdRc: ArrayLike) -> Array:
    """(3, 6) interaction matrix ``[c*Rc, 0]`` of c*tc; (N, 3, 6) for (N, 3, 3) rotations."""
    cdRc = np.asarray(cdRc, dtype=float)
    return np.concatenate([cdRc, np.zeros(cdRc.shape)], axis=-1)
