"""Initial poses of an atlas: a grid or seeded random samples of (distance, rotation angle, axis, lateral offset).

Pose ``i`` of a sweep depends only on the sweep seed and ``i`` (its own generator,
``numpy.random.default_rng([seed, 0, i])``), never on which other poses were drawn or in which process.

Geometry: the initial camera c is the desired camera cd rotated by ``cdRc = R(axis, angle)`` about an axis through
the target centroid, and placed so that the centroid lies at ``(lateral_x, lateral_y, distance)`` in c. So the
rotation error at the start is exactly ``angle`` and the target starts at depth ``distance``. A start where a corner
is behind the camera or outside the image, or where the target shows its back, is redrawn (axis azimuth and tilt,
lateral direction and size; never distance or angle) up to ``max_tries`` times, then marked invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.sweep import PosesSection
from vsp.camera import CameraIntrinsics
from vsp.geometry import inverse, rotation_from_thetau, thetau_from_rotation
from vsp.scenario import PoseSpec

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SampledPose:
    """One initial pose of the atlas.

    Attributes
    ----------
    index:
        Pose index in the sweep.
    distance_m, rotation_deg:
        Depth of the target centroid and rotation angle between the initial and the desired camera.
    axis:
        (3,) unit rotation axis (camera frame; ``cdRc = R(axis, rotation)``).
    tilt_deg:
        Angle between the axis and the optical axis.
    lateral_m:
        (2,) offset of the target centroid from the optical axis at the start.
    cMo:
        Initial pose of the target in the camera frame (as rebuilt from :attr:`spec`, so a scenario file gives the
        same start).
    spec:
        The same pose as a scenario ``PoseSpec`` (translation, theta-u in degrees).
    straight_line_m:
        Distance between the initial and the desired camera centres.
    valid:
        False when no draw gave a start with the whole target in view.
    """

    index: int
    distance_m: float
    rotation_deg: float
    axis: Array
    tilt_deg: float
    lateral_m: Array
    cMo: Array
    spec: PoseSpec
    straight_line_m: float
    valid: bool


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(lo if lo == hi else rng.uniform(lo, hi))


def start_visible(cMo: Array, points_o: Array, intrinsics: CameraIntrinsics) -> bool:
    """True when every point is in front of the camera and inside the image, and the target faces the camera."""
    P = points_o @ cMo[:3, :3].T + cMo[:3, 3]
    if np.any(P[:, 2] <= 0.0):
        return False
    uv = intrinsics.project(P)
    if intrinsics.border_margin(uv) < 0.0:
        return False
    normal = cMo[:3, 2]  # the target's z axis: the camera sees the tags' front when it looks along +z of o
    return float(normal @ P.mean(axis=0)) > 0.0


def sample_pose(
    spec: PosesSection,
    index: int,
    seed: int,
    cdMo: Array,
    points_o: Array,
    intrinsics: CameraIntrinsics,
) -> SampledPose:
    """Initial pose number ``index`` of the sweep (see the module docstring)."""
    if not 0 <= index < spec.n_poses:
        raise IndexError(f"pose index {index} outside 0..{spec.n_poses - 1}")
    rng = np.random.default_rng([seed, 0, index])
    if spec.sampling == "grid":
        n_r, reps = spec.rotation_steps, spec.repeats
        i_d, rest = divmod(index, n_r * reps)
        i_r = rest // reps
        distance = float(np.linspace(*spec.distance_m, spec.distance_steps)[i_d])
        angle = float(np.linspace(*spec.rotation_deg, spec.rotation_steps)[i_r])
    else:
        distance = _uniform(rng, *spec.distance_m)
        angle = _uniform(rng, *spec.rotation_deg)
    centroid_o = points_o.mean(axis=0)
    cdRo = cdMo[:3, :3]
    c_lo, c_hi = (math.cos(math.radians(a)) for a in spec.axis_tilt_deg)
    r_lo2, r_hi2 = spec.lateral_m[0] ** 2, spec.lateral_m[1] ** 2
    pose = None
    for _ in range(spec.max_tries):
        cos_tilt = _uniform(rng, c_hi, c_lo)  # uniform over the sphere zone between the two tilts
        azimuth = rng.uniform(0.0, 2.0 * math.pi)
        sin_tilt = math.sqrt(max(0.0, 1.0 - cos_tilt * cos_tilt))
        axis = np.array([sin_tilt * math.cos(azimuth), sin_tilt * math.sin(azimuth), cos_tilt])
        radius = math.sqrt(_uniform(rng, r_lo2, r_hi2))
        direction = rng.uniform(0.0, 2.0 * math.pi)
        lateral = np.array([radius * math.cos(direction), radius * math.sin(direction)])
        cdRc = rotation_from_thetau(axis * math.radians(angle))
        cRo = cdRc.T @ cdRo
        t = np.array([lateral[0], lateral[1], distance]) - cRo @ centroid_o
        pose_spec = PoseSpec(
            t=(float(t[0]), float(t[1]), float(t[2])),
            tu_deg=tuple(float(a) for a in np.degrees(thetau_from_rotation(cRo))),  # type: ignore[arg-type]
        )
        cMo = pose_spec.cMo
        ok = start_visible(cMo, points_o, intrinsics)
        pose = (axis, lateral, cMo, pose_spec)
        if ok:
            break
    assert pose is not None
    axis, lateral, cMo, pose_spec = pose
    straight = float(np.linalg.norm((cdMo @ inverse(cMo))[:3, 3]))
    return SampledPose(
        index=index,
        distance_m=distance,
        rotation_deg=angle,
        axis=axis,
        tilt_deg=float(math.degrees(math.acos(max(-1.0, min(1.0, float(axis[2])))))),
        lateral_m=lateral,
        cMo=cMo,
        spec=pose_spec,
        straight_line_m=straight,
        valid=bool(ok),
    )

