"""Claim 4 (seeds 003 Section 6 and 000 Section 3): 2 1/2 D visual servoing under camera calibration errors.

2 1/2 D (x, y, log Z, theta-u) on the homography between the current and the desired image (unknown planar target,
d^* from the scenario), reference point: corner 0 (a measured point, so its image path is the one plotted). The
displacement is seed 003's: a rotation theta-u of (28.1, -33.8, 96.1) deg between the initial and the desired camera
(Table 1 there), plus a translation of about 0.52 m.

Runs: exact calibration; coarse (focal lengths +20%, principal point -20%); bad (+50%, -50%); exact intrinsics with
a rough d^* (twice the true one). Each runs as the pipeline does (``out_of_view = "stop"``: the run ends when a corner
leaves the image); a run that stops that way is run again in ideal mode with ``out_of_view = "continue"`` (the
points still measured outside the image), which separates the law's convergence from the target's visibility.

With exact calibration the reference point's image error decreases as e(t) = e(0) exp(-lambda t) (the triangular
interaction matrix decouples it, seed 000): its image path is a straight line. Measured: the largest distance of the
path from the segment joining its ends.

Scenarios: ``paper:hybrid-calibration-exact``, ``-coarse``, ``-bad``, ``-rough-depth``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsp.features.partial_pose import partial_pose_from_homography
from vsp.features.points import project_points
from vsp.geometry import rotation_angle_deg, rotation_from_thetau
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import RecordedRun, line_deviation, paper_scenario, record_run
from vsp.scenario import Scenario

SEEDS = "[003, 000]"
CLAIM = (
    "2 1/2 D under camera calibration errors: converges with coarse and with bad intrinsics (e.g. 20% and"
    " 50% errors on focal lengths and principal point) and with a rough d^*; with exact calibration the "
    "reference point moves on a straight line in the image (report its largest deviation from the line). "
)
NUMBER = 4
SLUG = "hybrid-calibration"
TITLE = "2 1/2 D under camera calibration errors and a rough d^*"
CASES = ("exact", "coarse", "bad", "rough-depth")
PAPER_ROTATION = {"exact": "28.1, -33.8, 96.1", "coarse": "33.0, -32.8, 96.3", "bad": "26.9, -26.6, 99.0"}
PAPER_DIRECTION = {"exact": "-0.11, 0.99, 0.10", "coarse": "-0.20, 0.97, 0.13", "bad": "-0.25, 0.96, 0.04"}


def initial_partial_pose(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(theta-u of c*Rc in degrees, unit direction of c*tc) estimated from the homography between the initial and the
    desired image with the controller's intrinsics (ideal projections), as seed 003's Table 1 reports them."""
    cam = scenario.camera.intrinsics
    ctrl = cam.scaled(scenario.errors.intrinsics_factor)
    P = scenario.target.model.points
    uv0 = cam.to_pixels(project_points(scenario.pose.initial.cMo, P)[0])
    uv_star = cam.to_pixels(project_points(scenario.pose.desired.cMo, P)[0])
    pp, _ = partial_pose_from_homography(uv_star, uv0, ctrl)
    d = pp.cdtc_over_d
    return np.degrees(pp.thetau), d / np.linalg.norm(d)


def reference_path_deviation(run: RecordedRun) -> float:
    """Largest distance (px) of the reference point's image path from the segment joining its ends."""
    ref = run.scenario.reference_point
    if not isinstance(ref, int):
        raise ValueError("the straight-line measure needs a corner index as reference point")
    return line_deviation(run.rec.uv[:, ref])


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Run the four calibration cases (and the out-of-view-continue reruns, ideal only)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SLUG}-{c}" for c in CASES])
    true_R = (paper_scenario(f"{SLUG}-exact").pose.desired.cMo @ np.linalg.inv(
        paper_scenario(f"{SLUG}-exact").pose.initial.cMo))[:3, :3]  # c*Rc
    runs: dict[str, RecordedRun] = {}
    reruns: dict[str, RecordedRun] = {}
    for case in CASES:
        scenario = paper_scenario(f"{SLUG}-{case}", mode)
        run = runs[case] = record_run(scenario, label=case)
        s = run.summary
        f = scenario.errors.intrinsics_factor
        res.add(f"{case}_errors", f"{case}: controller's (px, py, u0, v0) / true, d^*/d*",
                f"({', '.join(f'{x:g}' for x in f)}), {scenario.errors.depth_factor:g}")
        tu, direction = initial_partial_pose(scenario)
        res.add(f"{case}_initial_rotation", f"{case}: theta-u estimated from the initial homography",
                ", ".join(f"{x:.1f}" for x in tu), "deg", PAPER_ROTATION.get(case, ""))
        res.add(f"{case}_initial_rotation_error", f"{case}: rotation error of that estimate",
                rotation_angle_deg(rotation_from_thetau(np.radians(tu)).T @ true_R), "deg",
                {"coarse": "about 5 (largest over the run)", "bad": "about 7 (largest over the run)"}.get(case, ""))
        res.add(f"{case}_initial_direction", f"{case}: translation direction estimated from it",
                ", ".join(f"{x:.2f}" for x in direction), "", PAPER_DIRECTION.get(case, ""))
        res.add(f"{case}_status", f"{case}: how the run ends", f"{s.status} ({s.reason})" if s.reason else s.status)
        res.add(f"{case}_iterations", f"{case}: iterations", s.iterations)
        res.add(f"{case}_min_margin", f"{case}: smallest distance of a corner to the image border",
                s.min_border_margin_px, "px")
        res.add(f"{case}_reference_deviation", f"{case}: reference point's image path, largest distance from the "
                "straight segment", reference_path_deviation(run), "px",
                "straight line" if case == "exact" else ("'looks like a straight line'" if case == "coarse" else
                                                         "no more a straight line" if case == "bad" else ""))
        if s.status != "converged" and mode == "ideal":
            rerun = reruns[case] = record_run(scenario.replace(out_of_view="continue"), label=f"{case}, continue")
            r = rerun.summary
            res.add(f"{case}_continue_status", f"{case}, out_of_view = continue: how the run ends", r.status)
            res.add(f"{case}_continue_min_margin", f"{case}, out_of_view = continue: smallest border distance",
                    r.min_border_margin_px, "px")
    res.data["runs"] = runs
    res.data["reruns"] = reruns
    exact_dev = float(res.value("exact_reference_deviation"))
    limit = 1.0 if mode == "ideal" else 2.0
    res.check("exact calibration: converges, the reference point on a straight image line",
              runs["exact"].summary.status == "converged" and exact_dev < limit,
              f"{exact_dev:.3g} px off the segment (limit {limit:g})")
    for case in CASES[1:]:
        s = runs[case].summary
        detail = s.status + (f" ({s.reason})" if s.reason else "")
        if case in reruns:
            detail += f"; with out_of_view = continue: {reruns[case].summary.status}, min margin " \
                      f"{reruns[case].summary.min_border_margin_px:.0f} px"
        res.check(f"{case}: converges (the target stays in view)", s.status == "converged", detail)
    if "bad" in reruns:
        r = reruns["bad"].summary
        res.notes.append(
            f"Bad calibration: the law itself converges (rerun with `out_of_view = \"continue\"`: {r.status}, "
            f"{r.iterations} iterations) but a corner leaves the image on the way (by {-r.min_border_margin_px:.0f} px), "
            "so the pipeline loses the target: seed 003 shows convergence with its bad calibration and lists keeping the "
            "target in view under very large errors as future work.")
    if mode == "ideal":
        res.notes.append(
            f"Coarse calibration already bends the reference point's path ({float(res.value('coarse_reference_deviation')):.3g}"
            " px off the segment): the estimated rotation is off (see the rotation error of the initial estimate), so the "
            "rotation loop's coupling into the translation is not compensated exactly. A rough d^* bends it more "
            f"({float(res.value('rough-depth_reference_deviation')):.3g} px at d^* = 2 d*): the translation is then scaled "
            "by d^*/d* while the compensation of the rotational motion (the L_vw term) is not, the (1 - nu) L_vw L_w^-1 "
            "coupling of claim 5.")
    if figures is not None:
        from vsp.reproduce import plots

        res.figures.append(plots.calibration({**runs, **reruns}, figures / f"claim4-{SLUG}{'' if mode == 'ideal' else '-' + mode}.png"))
    return res
