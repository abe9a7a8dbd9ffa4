"""Claim 17 (seed 001, Section 2.2): three points give four poses, IBVS on three points can converge to a wrong one.

Seed 001: with three image points L is 6 x 6 of full rank, so Ker L^+ = 0 and there is no local minimum; "however,
it is well known that the same image of three points can be seen from four different camera poses. In other words,
there exist four camera poses (that is four global minima) such that s = s\\*". A unique pose needs four points.

**The poses.** Three corners (0, 1, 2) of the 16 cm tag of ``paper:three-points-ibvs``, seen fronto-parallel from
0.5 m: :func:`p3p_poses` solves s(pose) = s\\* (6 equations, 6 unknowns) by Levenberg-Marquardt from seeded random
views, keeping the distinct solutions with the three points in front of the camera.

**The servo on three points.** vsp's scenarios servo on every corner of their tags; the three-point servo is vsp's IBVS
law (:class:`vsp.control.ibvs.IBVSPoints`, L(s(t), Z(t)), true depths) fed observations of corners 0-2 only
(``Observation.indices``, as the law receives a partly hidden target), the camera moved by exp(v dt) as the simulated
robot does (:func:`servo_on_points`). A seeded search (:func:`find_start`) runs it from random views and takes the
first start that ends at a wrong pose; that start is the shipped scenario's. ``vsp run paper:three-points-ibvs``
servoes the same start on all four corners.

Scenario: ``paper:three-points-ibvs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.runner import teach_goal
from vsp.control.registry import make_law
from vsp.features.observation import Observation
from vsp.features.points import point_interaction_matrix, project_points
from vsp.geometry import exp_se3, inverse, pose_error
from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.local_minimum import random_view, spec_of
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, trace_run
from vsp.scenario import PoseSection, Scenario

__all__ = ["SUMMARY_SECTION", "find_start", "p3p_poses", "reproduce", "servo_on_points"]

Array = NDArray[np.float64]

SEEDS = "[001]"
CLAIM = (
    "The same image of three points is seen from four camera poses (four global minima, s = s*): IBVS on three "
    "points can converge to an image identical to s* at a wrong pose (numbers: the pose error, the image error)."
)
NUMBER = 17
SLUG = "three-points"
TITLE = "Three points give four poses: IBVS converges to a wrong one"
SCENARIO = "three-points-ibvs"
THREE = (0, 1, 2)
SEARCH_SEED = 3


def _residual(cMo: Array, points: Array, xy_star: Array) -> Array:
    xy, _ = project_points(cMo, points)
    return (xy - xy_star).reshape(-1)


def p3p_poses(scenario: Scenario, indices: tuple[int, ...] = THREE, starts: int = 120, seed: int = 0) -> list[Array]:
    """The distinct poses cMo (points in front) from which the ``indices`` points project exactly at their desired
    images, found by Levenberg-Marquardt from ``starts`` seeded random views (1 mm apart at least)."""
    points = scenario.target.model.points[list(indices)]
    cdMo = scenario.pose.desired.cMo
    xy_star, _ = project_points(cdMo, points)
    rng = np.random.default_rng([seed, 17])
    found: list[Array] = []
    for _ in range(starts):
        c = random_view(rng, (0.2, 1.5), 80.0)
        if project_points(c, points)[1].min() <= 0:
            continue
        r = _residual(c, points, xy_star)
        cost, damping = float(r @ r), 1e-3
        for _ in range(100):
            if cost < 1e-26:
                break
            J = np.column_stack([(_residual(inverse(exp_se3(h, 1.0)) @ c, points, xy_star) - r) / 1e-7
                                 for h in 1e-7 * np.eye(6)])
            step = -np.linalg.solve(J.T @ J + damping * np.eye(6), J.T @ r)
            trial = inverse(exp_se3(step, 1.0)) @ c
            r_trial = _residual(trial, points, xy_star)
            if project_points(trial, points)[1].min() > 0 and float(r_trial @ r_trial) < cost:
                c, r, cost = trial, r_trial, float(r_trial @ r_trial)
                damping = max(damping / 3.0, 1e-12)
            else:
                damping *= 5.0
        if cost < 1e-20 and not any(pose_error(c, q)[0] < 1e-3 for q in found):
            found.append(c)
    return sorted(found, key=lambda q: pose_error(q, cdMo)[0])


@dataclass(frozen=True)
class PointServo:
    """The end of a servo on some of the target's points."""

    cMo: Array
    iterations: int
    status: str
    error_px: float


def servo_on_points(scenario: Scenario, cMo: Array, indices: tuple[int, ...] = THREE, tolerance_px: float | None = None
                    ) -> PointServo:
    """Run ``scenario``'s law (ideal features) from ``cMo`` on the ``indices`` points only, until their image error is
    below ``tolerance_px`` (default: the scenario's), a point leaves the image or is behind the camera, or the law
    stops; at most ``scenario.max_iterations`` frames."""
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    idx = np.asarray(indices, dtype=np.int64)
    points = goal.target.points[idx]
    cam = scenario.camera.intrinsics
    tol = scenario.tolerance_px if tolerance_px is None else tolerance_px
    error_px = math.nan
    for k in range(scenario.max_iterations):
        xy, Z = project_points(cMo, points)
        if Z.min() <= 0:
            return PointServo(cMo, k, "behind_camera", error_px)
        uv = cam.to_pixels(xy)
        if cam.border_margin(uv) < 0:
            return PointServo(cMo, k, "target_lost", error_px)
        error_px = float(np.abs(uv - goal.uv_star[idx]).max())
        if error_px < tol:
            return PointServo(cMo, k, "converged", error_px)
        cmd = law.compute(Observation(idx, uv, goal.intrinsics, goal.target, cMo_true=cMo), k * scenario.dt)
        if cmd.status != "ok":
            return PointServo(cMo, k, cmd.status, error_px)
        cMo = inverse(exp_se3(cmd.velocity, scenario.dt)) @ cMo
    return PointServo(cMo, scenario.max_iterations, "max_iterations", error_px)


@dataclass(frozen=True)
class StartSearch:
    """The seeded search: the first start whose three-point servo ends at a wrong pose (None if none)."""

    start: Array | None
    tried: int
    ended_wrong: int


def find_start(scenario: Scenario, wrong: list[Array], starts: int = 40, seed: int = SEARCH_SEED) -> StartSearch:
    """Seeded views 0.3-1 m from the target within 50 deg of its normal; the three-point servo is run from each, and
    the first that converges (image error below tolerance) within 1 mm and 0.1 deg of a pose in ``wrong`` is taken."""
    rng = np.random.default_rng([seed, 171])
    cam = scenario.camera.intrinsics
    points = scenario.target.model.points
    tried = 0
    while tried < starts:
        cMo = spec_of(random_view(rng, (0.3, 1.0), 50.0)).cMo  # as a scenario file rebuilds it
        xy, Z = project_points(cMo, points)
        if Z.min() <= 0 or cam.border_margin(cam.to_pixels(xy)) < 0:
            continue
        tried += 1
        end = servo_on_points(scenario, cMo)
        if end.status == "converged" and any(_near(end.cMo, w) for w in wrong):
            return StartSearch(cMo, tried, 1)
    return StartSearch(None, tried, 0)


def _near(a: Array, b: Array) -> bool:
    t, r = pose_error(a, b)
    return t < 1e-3 and r < 0.1


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Find the four poses, the start, run the three-point servo and the scenario (all four corners) in ``mode``.

    ``quick``: 60 random views for the poses instead of 120.
    """
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SCENARIO}"])
    s = paper_scenario(SCENARIO, "ideal")
    cdMo = s.pose.desired.cMo
    poses = p3p_poses(s, starts=60 if quick else 120)
    wrong = [q for q in poses if not _near(q, cdMo)]
    res.data["poses"] = poses
    res.add("poses_found", "poses with the same image of the three points (the desired one included)", len(poses),
            paper="4")
    errs = [pose_error(q, cdMo) for q in wrong]
    res.add("wrong_pose_errors", "the other poses: distance and rotation from the desired camera",
            "; ".join(f"{t:.3g} m, {r:.3g} deg" for t, r in errs))
    search = find_start(s, wrong)
    shipped = s.pose.initial.cMo
    matches = search.start is not None and _near(search.start, shipped)
    res.add("start_search", "start search: views tried until one ended at a wrong pose", search.tried)
    res.add("start_matches_shipped", "the search's start is the shipped scenario's start", "yes" if matches else "no")
    end = servo_on_points(s, shipped, tolerance_px=1e-6)
    t_err, r_err = pose_error(end.cMo, cdMo)
    fourth = _fourth_corner_px(s, end.cMo)
    L = point_interaction_matrix(*project_points(end.cMo, s.target.model.points[list(THREE)]))
    cond = float(np.linalg.cond(L))
    res.add("servo_status", "IBVS on three points: how it ends", f"{end.status} after {end.iterations} iterations")
    res.add("servo_image_error", "IBVS on three points: final image error (largest |s - s*|)", end.error_px, "px",
            "0 (s = s*)")
    res.add("servo_pose_error", "IBVS on three points: final pose error", f"{1e3 * t_err:.4g} mm, {r_err:.3g} deg",
            "a wrong pose")
    res.add("servo_condition", "IBVS on three points: condition number of L (6 x 6) there", cond, "",
            "full rank: Ker L^+ = 0")
    res.add("fourth_corner_px", "the fourth corner's image error at that pose", fourth, "px")
    four = trace_run(paper_scenario(SCENARIO, mode), label="four corners")
    t4, r4 = pose_error(four.cMo[-1], cdMo)
    res.add("four_status", f"the same start on all four corners ({mode}): how it ends",
            f"{four.summary.status} after {four.summary.iterations} iterations")
    res.add("four_pose_error", "the same start on all four corners: final pose error", f"{1e3 * t4:.3g} mm, "
            f"{r4:.3g} deg", "unique pose")
    res.check("four poses give the same image of the three points", len(poses) == 4, f"{len(poses)}")
    res.check("the shipped start is the one the seeded search finds", matches)
    res.check("IBVS on three points converges (image error below 1e-6 px) at a wrong pose (more than 5 cm off)",
              end.status == "converged" and t_err > 0.05 and any(_near(end.cMo, w) for w in wrong),
              f"{end.error_px:.2g} px, {1e3 * t_err:.3g} mm")
    res.check("there L is of full rank (condition number below 1e3): a global minimum, not a local one", cond < 1e3,
              f"{cond:.3g}")
    res.check("the same start on four corners reaches the desired pose (1 mm)",
              four.summary.status == "converged" and t4 < 1e-3, f"{four.summary.status}, {1e3 * t4:.3g} mm")
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(res, "three points: four camera poses with s = s* (four global minima); a unique pose needs four",
                f"{len(poses)} poses; IBVS on 3 points ends at {end.error_px:.1g} px, {1e3 * t_err:.3g} mm / "
                f"{r_err:.3g} deg off (the 4th corner {fourth:.3g} px off); on 4 corners: {1e3 * t4:.2g} mm",
                f"{n_ok}/{len(res.checks)} checks", "reproduced" if res.holds else ("partly" if n_ok else
                                                                                     "not reproduced"))
    if mode == "ideal":
        res.notes.append(
            f"The three wrong poses lie {', '.join(f'{t * 1e3:.3g} mm / {r:.3g} deg' for t, r in errs)} from the "
            "desired camera; the seeded search (`find_start`) found a start ending at one of them after "
            f"{search.tried} views. From there IBVS on the three corners stops with the three image points exactly at "
            f"s* ({end.error_px:.1g} px) and L(s, Z) well conditioned ({cond:.3g}): nothing in the three-point image "
            f"tells the law it is wrong, while the fourth corner is {fourth:.3g} px from its desired image. On all "
            "four corners the same start reaches the desired pose.")
    else:
        res.notes.append("The three-point servo uses ideal features in both modes; the four-corner run is rendered.")
    return res


def _fourth_corner_px(s: Scenario, cMo: Array) -> float:
    cam = s.camera.intrinsics
    p = s.target.model.points[3:4]
    return float(np.linalg.norm(cam.to_pixels(project_points(cMo, p)[0]) -
                                cam.to_pixels(project_points(s.pose.desired.cMo, p)[0])))


def shipped_with(s: Scenario, cMo: Array) -> Scenario:
    """``s`` with its initial pose set to ``cMo`` (what the scenario file records)."""
    return s.replace(pose=PoseSection(initial=spec_of(cMo), desired=s.pose.desired))
