"""The reference point of the 2 1/2 D laws: which point of the target plane the image part of the task drives.

Chaumette & Malis 2000 (seed 000), Section 3: the reference point moves on a straight line in the image; "we can
select as reference point the target point nearest the bounds of the image plane" (which switches point, and makes the
translational velocity discontinuous, at each change), or a point near the target's centre. Selections (scenario key
``reference_point``):

- a corner index (into ``target.points``);
- ``"centroid"``: the point of the target plane whose desired image is the centroid of the desired image points;
- ``"nearest_border"``: of the points measured in this frame, the one nearest the image border (in pixels).

The reference point's current image is the measured one when the point is measured (a corner), else its transfer
through the partial pose's homography, ``p ~ H p*`` (the centroid, or a corner not seen in this frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vsp.features.observation import Observation
from vsp.features.partial_pose import PartialPose

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReferencePoint:
    """The reference point in this frame.

    Attributes
    ----------
    index:
        Index into ``target.points``, or None for the centroid.
    xy, xy_star:
        Current and desired normalized coordinates.
    depth_ratio:
        Z / Z* (from the partial pose).
    rho:
        Z / d*.
    measured:
        True when ``xy`` is the measurement, False when it is the homography transfer.
    """

    index: int | None
    xy: Array
    xy_star: Array
    depth_ratio: float
    rho: float
    measured: bool


def check_reference_point(selection: str | int, n_points: int) -> None:
    """Raise ValueError naming the problem when ``selection`` is not a valid ``reference_point``."""
    if isinstance(selection, bool) or not (
        selection in ("centroid", "nearest_border") or (isinstance(selection, int) and 0 <= selection < n_points)
    ):
        raise ValueError(
            f"reference_point: must be 'centroid', 'nearest_border' or a corner index in 0..{n_points - 1}, "
            f"got {selection!r}"
        )


def nearest_border_index(obs: Observation) -> int:
    """Index (into ``target.points``) of the measured point nearest the image border."""
    cam = obs.intrinsics
    uv = obs.uv
    margins = np.min(np.column_stack([uv[:, 0], (cam.width - 1) - uv[:, 0], uv[:, 1], (cam.height - 1) - uv[:, 1]]),
                     axis=1)
    return int(obs.indices[int(np.argmin(margins))])


def select_reference_point(
    selection: str | int, obs: Observation, xy_star_all: Array, partial_pose: PartialPose
) -> ReferencePoint:
    """The reference point for ``selection`` in the frame ``obs``.

    Parameters
    ----------
    selection:
        ``"centroid"``, ``"nearest_border"`` or a corner index.
    obs:
        This frame's measurements.
    xy_star_all:
        (n, 2) desired normalized coordinates of every target point.
    partial_pose:
        This frame's partial pose (gives Z/Z*, rho and the transfer of unmeasured points).
    """
    check_reference_point(selection, len(xy_star_all))
    if selection == "centroid":
        index: int | None = None
        xy_star = xy_star_all.mean(axis=0)
    elif selection == "nearest_border":
        index = nearest_border_index(obs)
        xy_star = xy_star_all[index]
    else:
        index = int(selection)
        xy_star = xy_star_all[index]
    where = np.flatnonzero(obs.indices == index) if index is not None else np.zeros(0, dtype=int)
    if len(where):
        xy = obs.xy[int(where[0])]
        measured = True
    else:
        xy = partial_pose.transfer(xy_star[None])[0]
        measured = False
    depth_ratio = float(partial_pose.depth_ratio(xy_star[None])[0])
    rho = depth_ratio * float(partial_pose.rho_star(xy_star[None])[0])
    return ReferencePoint(index, np.asarray(xy, dtype=float), np.asarray(xy_star, dtype=float), depth_ratio, rho,
                          measured)
