"""Teach by showing: the desired features from the desired view, and the desired pose the controller estimates."""

from __future__ import annotations

import numpy as np

from vsp.control.base import Goal, desired_depth_estimates
from vsp.features.points import project_points
from vsp.scenario import Scenario
from vsp.source.frame import Frame
from vsp.source.synthetic import SyntheticCamera
from vsp.target import TargetModel
from vsp.tracker.base import Tracker


class TargetLost(ValueError):
    """The desired image shows no usable target (a scenario problem: the message says what the view shows)."""


class GoalImageRefused(ValueError):
    """A goal image given where the features are not measured in images (ideal features)."""


def teach_goal(
    scenario: Scenario,
    tracker: Tracker,
    camera: SyntheticCamera | None,
    goal_image: np.ndarray | None = None,
    *,
    target: TargetModel | None = None,
) -> Goal:
    """Desired features taught from the desired view (teach by showing), and the desired pose estimated from them
    with the controller's intrinsics.

    The desired view is ``goal_image`` when given, else the scenario's desired pose rendered by ``camera`` (rendered
    features) or projected exactly (ideal features). The tracker is reset after an image. ``target``: the model
    the tracker and the camera were built with (default: the scenario's).

    Raises
    ------
    TargetLost
        The desired view does not show every tag of the target.
    GoalImageRefused
        ``goal_image`` with ideal features (the ideal tracker reads no image).
    """
    target = target if target is not None else scenario.target.model
    cdMo = scenario.pose.desired.cMo
    if goal_image is not None:
        if scenario.features != "rendered":
            raise GoalImageRefused(
                'a goal image was given, but features = "ideal" reads no image: the goal is the exact projection '
                "of pose.desired (give no goal image, or use a rendered scenario or recording)"
            )
        detections = tracker.process(Frame(-1, 0.0, np.ascontiguousarray(goal_image), None))
        tracker.reset()
    elif camera is not None:
        detections = tracker.process(Frame(-1, 0.0, camera.render(cdMo), cdMo))
        tracker.reset()
    else:
        detections = tracker.process(Frame(-1, 0.0, None, cdMo))
    indices, uv = detections.model_points(target)
    if len(indices) != len(target.points):
        seen = sorted({int(i) for i in detections.ids} & set(target.ids))
        raise TargetLost(
            f"the desired view shows {len(seen)} of the target's {len(target.tags)} tags "
            f"(seen: {seen or 'none'}){_desired_view_hint(scenario, goal_image is not None)}"
        )
    cam = scenario.camera.intrinsics.scaled(scenario.errors.intrinsics_factor)
    from vsp._core import estimate_pose  # native (vpPose), loaded at first use

    cdMo_est, _ = estimate_pose(target.points, uv, cam.px, cam.py, cam.u0, cam.v0)
    Z_star, d_star = desired_depth_estimates(cdMo, target, scenario.errors.depth_factor)
    return Goal(
        uv_star=uv, cdMo=cdMo_est, intrinsics=cam, target=target, Z_star_estimate=Z_star,
        d_star_estimate=d_star, cdMo_true=cdMo,
    )


#: Below this side, AprilTag detection of a rendered tag becomes unreliable (about 10 px is the hard floor).
_RELIABLE_TAG_SIDE_PX = 20.0


def _desired_view_hint(scenario: Scenario, from_image: bool) -> str:
    """Why a desired view may show too little: the smallest tag's side in pixels at the desired pose."""
    if from_image:
        return " in the goal image"
    xy, Z = project_points(scenario.pose.desired.cMo, scenario.target.model.points)
    if not np.all(Z > 0):
        return ""
    uv = scenario.camera.intrinsics.to_pixels(xy).reshape(-1, 4, 2)
    side = float(np.min(np.linalg.norm(uv - np.roll(uv, 1, axis=1), axis=2)))
    cam = scenario.camera
    u, v = uv[..., 0], uv[..., 1]
    inside = np.all((u >= 0) & (u <= cam.width - 1) & (v >= 0) & (v <= cam.height - 1))
    if not inside:
        return f"; part of the target is outside the {cam.width} x {cam.height} image at pose.desired"
    if side < _RELIABLE_TAG_SIDE_PX:
        return (
            f"; the smallest tag is {side:.3g} px wide at pose.desired, and tags narrower than about "
            f"{_RELIABLE_TAG_SIDE_PX:.0f} px are often missed: bring pose.desired closer or use larger tags"
        )
    return f"; the smallest tag is {side:.3g} px wide and inside the image at pose.desired (seen too obliquely?)"
