"""Image-space path planning (Mezouar & Chaumette 2000, seed 002): potential-field planning of the image
trajectories of the target's points, tracked by the ``planned`` law (:mod:`vsp.control.planned`)."""

from vsp.planning.planner import (
    PlannedPath,
    PlannerSettings,
    PlanningError,
    TimedPlan,
    plan_image_trajectories,
    plan_path,
    resample_in_time,
)
from vsp.planning.potential import ImageBorderPotential
from vsp.planning.scene import KnownTargetScene, PlanarTargetScene

__all__ = [
    "ImageBorderPotential",
    "KnownTargetScene",
    "PlannedPath",
    "PlannerSettings",
    "PlanarTargetScene",
    "PlanningError",
    "TimedPlan",
    "plan_image_trajectories",
    "plan_path",
    "resample_in_time",
]
