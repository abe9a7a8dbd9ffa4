"""The reference point of the 2 1/2 D laws: which point of the target plane the image part of the task drives.

Chaumette & Malis 2000 (seed 000), Section 3: the reference point moves on a straight line in the image; "we can
select as reference point the target point nearest the bounds of the image plane" (which switches point, and makes the
translational velocity discontinuous, at each change), or a point near the target's centre. Selections (scenario key
``reference_point``):

- a corner index (into ``target.points``);
- ``"centroid"``: the point of the target plane whose desired image is the centroid of the desired image points;
- ``"nearest_border"``: of the points measured in this frame, the one nearest the image border (in pixels).

The reference point's current image is the measured one when the point is measured (a corner), else its transfer
through the partial pose's homography, ``p ~ H p*`` (the centroid, or a corner not seen in this frame). Selected for
N runs at once (:func:`select_reference_points`; the live loop's one run is N = 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vsp.features.observation import BatchObservation
from vsp.features.partial_pose import PartialPoses

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReferencePoints:
    """The reference point of N runs in this frame.

    Attributes
    ----------
    index:
        (N,) index into ``target.points``, -1 for the centroid.
    xy, xy_star:
        (N, 2) current and desired normalized coordinates.
    depth_ratio:
        (N,) Z / Z* (from the partial pose).
    rho:
        (N,) Z / d*.
    measured:
        (N,) True where ``xy`` is the measurement, False where it is the homography transfer.
    """

    index: NDArray[np.int64]
    xy: Array
    xy_star: Array
    depth_ratio: Array
    rho: Array
    measured: NDArray[np.bool_]


def check_reference_point(selection: str | int, n_points: int) -> None:
    """Raise ValueError naming the problem when ``selection`` is not a valid ``reference_point``."""
    if isinstance(selection, bool) or not (
        selection in ("centroid", "nearest_border") or (isinstance(selection, int) and 0 <= selection < n_points)
    ):
        raise ValueError(
            f"reference_point: must be 'centroid', 'nearest_border' or a corner index in 0..{n_points - 1}, "
            f"got {selection!r}"
        )


def nearest_border(obs: BatchObservation) -> NDArray[np.intp]:
    """(N,) position in ``obs.indices`` of each run's measured point nearest the image border (in pixels)."""
    cam = obs.intrinsics
    u, v = obs.uv[..., 0], obs.uv[..., 1]
    margins = np.minimum(np.minimum(u, (cam.width - 1) - u), np.minimum(v, (cam.height - 1) - v))
    return np.argmin(margins, axis=1)


def select_reference_points(
    selection: str | int, obs: BatchObservation, xy_star_all: Array, partial_pose: PartialPoses
) -> ReferencePoints:
    """The reference point for ``selection`` in the frame of each run of ``obs``.

    Parameters
    ----------
    selection:
        ``"centroid"``, ``"nearest_border"`` or a corner index.
    obs:
        This frame's measurements.
    xy_star_all:
        (n, 2) desired normalized coordinates of every target point.
    partial_pose:
        This frame's partial poses (they give Z/Z*, rho and the transfer of unmeasured points).
    """
    check_reference_point(selection, len(xy_star_all))
    n = len(obs)
    rows = np.arange(n)
    if selection == "centroid":
        index = np.full(n, -1, dtype=np.int64)
        xy_star = np.broadcast_to(xy_star_all.mean(axis=0), (n, 2))
        measured = np.zeros(n, dtype=bool)
        xy = partial_pose.transfer(xy_star[:, None])[:, 0]
    elif selection == "nearest_border":
        where = nearest_border(obs)
        index = obs.indices[where].astype(np.int64)
        xy_star = xy_star_all[index]
        measured = np.ones(n, dtype=bool)
        xy = obs.xy[rows, where]
    else:
        corner = int(selection)
        index = np.full(n, corner, dtype=np.int64)
        xy_star = np.broadcast_to(xy_star_all[corner], (n, 2))
        seen = np.flatnonzero(obs.indices == corner)
        measured = np.full(n, len(seen) > 0)
        xy = obs.xy[:, int(seen[0])] if len(seen) else partial_pose.transfer(xy_star[:, None])[:, 0]
    depth_ratio = partial_pose.depth_ratio(xy_star[:, None])[:, 0]
    rho = depth_ratio * partial_pose.rho_star(xy_star[:, None])[:, 0]
    return ReferencePoints(index, np.asarray(xy, dtype=float), np.asarray(xy_star, dtype=float), depth_ratio, rho,
                           measured)
