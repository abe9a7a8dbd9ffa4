"""Claim 4 (seeds 003 Section 6 and 000 Section 3): 2 1/2 D visual servoing under camera calibration errors.

2 1/2 D (x, y, log Z, theta-u) on the homography between the current and the desired image (unknown planar target,
d^* from the scenario), reference point: the law's default, the point of the target plane whose desired image is the
centroid of the desired corners (seed 000 suggests a point near the centre of gravity to keep the target in view).
The displacement is seed 003's (Table 1, exact calibration): a rotation theta-u of (28.1, -33.8, 96.1) deg between
the initial and the desired camera and a translation of direction (-0.11, 0.99, 0.10), of 0.527 m (the paper gives
no length).

Runs: exact calibration; coarse (focal lengths +20%, principal point -20%); bad (+50%, -50%); exact intrinsics with
a rough d^* (twice the true one). Each runs as the pipeline does (``out_of_view = "stop"``: the run ends when a corner
leaves the image); a run that stops that way is run again in ideal mode with ``out_of_view = "continue"`` (the
points still measured outside the image), which separates the law's convergence from the target's visibility.

With exact calibration the reference point's image error decreases as e(t) = e(0) exp(-lambda t) (the triangular
interaction matrix decouples it, seed 000): its image path is a straight line. Measured: the largest distance of the
path (the true projection of the reference point, frame by frame) from the segment joining its ends; the exact case
again at 4x the camera rate (what remains is the sampling's); and, for the bad calibration, the same run with
corner 0 as the reference point (how much the choice of point matters). Seed 003 says the coarse path "looks like a
straight line": measured as the same distance relative to the segment's length; it counts as straight-looking below
5 %.

The classical laws on the same scene, start and calibrations (seed 003: "image-based and position-based visual
servoings fail in that case"): IBVS with L(s(t)) (depths from the pose estimated with the controller's intrinsics),
IBVS with L(s*) and PBVS (pose of the known target), each with the exact, coarse and bad intrinsics, as the
pipeline runs them and again with ``out_of_view = "continue"`` (ideal only).

Scenarios: ``paper:hybrid-calibration-exact``, ``-coarse``, ``-bad``, ``-rough-depth``;
``paper:calibration-ibvs-current``, ``-ibvs-desired``, ``-pbvs`` (coarse calibration; the others are the same with the
exact and bad intrinsics).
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
CLASSICAL = ("ibvs-current", "ibvs-desired", "pbvs")
CLASSICAL_TITLES = {"ibvs-current": "IBVS L(s(t))", "ibvs-desired": "IBVS L(s*)", "pbvs": "PBVS"}
CALIBRATIONS = {"exact": (1.0, 1.0, 1.0, 1.0), "coarse": (1.2, 1.2, 0.8, 0.8), "bad": (1.5, 1.5, 0.5, 0.5)}
#: Below this deviation from the straight segment, relative to its length, a path "looks like a straight line".
STRAIGHT_LOOKING = 0.05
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


def reference_point_o(scenario: Scenario) -> np.ndarray:
    """The law's reference point in the target frame: a corner, or for ``"centroid"`` the point of the target plane
    whose desired pixel is the centroid of the desired corners' pixels (the centroid of pixels does not depend on
    the intrinsics, so this is the point the law drives whatever its calibration)."""
    ref = scenario.reference_point
    P = scenario.target.model.points
    if isinstance(ref, int):
        return P[ref]
    if ref != "centroid":
        raise ValueError(f"reference point {ref!r}: the path measure takes a corner index or 'centroid'")
    cam = scenario.camera.intrinsics
    cdMo = scenario.pose.desired.cMo
    centre = cam.to_pixels(project_points(cdMo, P)[0]).mean(axis=0)
    ray = np.append(cam.to_normalized(centre[None])[0], 1.0)
    R, t = cdMo[:3, :3], cdMo[:3, 3]
    depth = float(R[:, 2] @ t) / float(R[:, 2] @ ray)  # where the ray meets the plane z_o = 0
    return R.T @ (depth * ray - t)


def reference_path_px(run: RecordedRun) -> np.ndarray:
    """(n + 1, 2) true pixel positions of the reference point, start to after the last command."""
    X = reference_point_o(run.scenario)
    cMo = run.cMo
    P = np.einsum("nij,j->ni", cMo[:, :3, :3], X) + cMo[:, :3, 3]
    return run.scenario.camera.intrinsics.to_pixels(P[:, :2] / P[:, 2:3])


def reference_path_deviation(run: RecordedRun) -> float:
    """Largest distance (px) of the reference point's image path from the segment joining its ends."""
    return line_deviation(reference_path_px(run))


def reference_path_relative_deviation(run: RecordedRun) -> float:
    """:func:`reference_path_deviation` over the length of the segment joining the path's ends."""
    path = reference_path_px(run)
    path = path[np.all(np.isfinite(path), axis=1)]
    length = float(np.linalg.norm(path[-1] - path[0]))
    return line_deviation(path) / length if length > 0.0 else float("nan")


def classical_runs(res: ClaimResult, mode: str) -> dict[str, dict[str, tuple[RecordedRun, RecordedRun | None]]]:
    """The classical laws with each calibration: {law: {calibration: (run, out-of-view-continue rerun or None)}};
    adds their quantities to ``res``."""
    out: dict[str, dict[str, tuple[RecordedRun, RecordedRun | None]]] = {}
    for law in CLASSICAL:
        out[law] = {}
        for cal, factors in CALIBRATIONS.items():
            base = paper_scenario(f"calibration-{law}", mode)
            scenario = base.replace(errors={**base.to_dict()["errors"], "intrinsics_factor": list(factors)})
            run = record_run(scenario, label=f"{law}, {cal}")
            rerun = None
            if mode == "ideal" and run.summary.status != "converged":
                rerun = record_run(scenario.replace(out_of_view="continue"), label=f"{law}, {cal}, continue")
            out[law][cal] = (run, rerun)
            s = run.summary
            text = f"{s.status}, {s.iterations} iterations, smallest border distance {s.min_border_margin_px:.1f} px"
            if rerun is not None:
                r = rerun.summary
                text += f"; with out_of_view = continue: {r.status}, {r.min_border_margin_px:.0f} px" + (
                    ", a point behind the camera" if r.point_behind_camera else "")
            res.add(f"{law}_{cal}", f"{CLASSICAL_TITLES[law]}, {cal} calibration: how the run ends", text, "",
                    "fails" if cal == "coarse" else "")
    return out


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Run the four calibration cases (and the out-of-view-continue reruns, ideal only)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SLUG}-{c}" for c in CASES]
                      + [f"paper:calibration-{law}" for law in CLASSICAL])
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
    for case in CASES:
        res.add(f"{case}_reference_relative", f"{case}: the same distance over the segment's length",
                100.0 * reference_path_relative_deviation(runs[case]), "%",
                f"'looks like a straight line' (below {100 * STRAIGHT_LOOKING:g} % here)" if case == "coarse" else "")
    res.data["runs"] = runs
    res.data["reruns"] = reruns
    classical = res.data["classical"] = classical_runs(res, mode)
    exact = runs["exact"]
    fast = record_run(exact.scenario.replace(
        camera={**exact.scenario.to_dict()["camera"], "rate_hz": 4 * exact.scenario.camera.rate_hz},
        max_iterations=4 * exact.scenario.max_iterations), label="exact, 4x rate")
    res.add("exact_reference_deviation_4x", "exact, at 4x the camera rate: the same distance",
            reference_path_deviation(fast), "px")
    res.add("reference_travel", "exact: distance the reference point travels in the image",
            float(np.linalg.norm(reference_path_px(exact)[-1] - reference_path_px(exact)[0])), "px")
    if mode == "ideal":
        corner = record_run(runs["bad"].scenario.replace(reference_point=0), label="bad, corner 0")
        c = corner.summary
        res.add("bad_corner0", "bad, with corner 0 as reference point: end, smallest border distance",
                f"{c.status}, {c.min_border_margin_px:.1f} px")
        res.data["bad_corner0"] = corner
    exact_dev = float(res.value("exact_reference_deviation"))
    limit = (0.01 if mode == "ideal" else 0.02) * float(res.value("reference_travel"))  # of the distance travelled
    res.check("exact calibration: converges, the reference point on a straight image line",
              runs["exact"].summary.status == "converged" and exact_dev < limit,
              f"{exact_dev:.3g} px off the segment over {float(res.value('reference_travel')):.3g} px "
              f"(limit {limit:.2g})")
    dev4 = float(res.value("exact_reference_deviation_4x"))
    res.check("exact calibration: the deviation left is the sampling's (it shrinks at 4x the camera rate)",
              dev4 < 0.5 * exact_dev, f"{exact_dev:.3g} px -> {dev4:.3g} px")
    for case in CASES[1:]:
        s = runs[case].summary
        detail = s.status + (f" ({s.reason})" if s.reason else "")
        if case in reruns:
            detail += f"; with out_of_view = continue: {reruns[case].summary.status}, min margin " \
                      f"{reruns[case].summary.min_border_margin_px:.0f} px"
        res.check(f"{case}: converges (the target stays in view)", s.status == "converged", detail)
    for case, run in runs.items():
        s = run.summary
        if s.status == "singular":
            res.notes.append(
                f"{case}: the law stopped ('singular': {s.reason}) {s.final_error_px:.2g} px from the goal after "
                f"{s.iterations} iterations, {1e3 * s.final_translation_error_m:.2g} mm and "
                f"{s.final_rotation_error_deg:.2g} deg from the desired pose.")
    for case, again in reruns.items():
        res.notes.append(
            f"{case}: the law itself converges (rerun with `out_of_view = \"continue\"`: {again.summary.status}, "
            f"{again.summary.iterations} iterations) but a corner leaves the image on the way (by "
            f"{-again.summary.min_border_margin_px:.0f} px), so the pipeline loses the target.")
    if mode == "ideal":
        res.notes.append(
            f"The reference point matters for visibility: with corner 0 instead of the centroid the bad calibration "
            f"run ends {res.value('bad_corner0')} (a corner leaves the image). Seed 003 shows convergence with its "
            "bad calibration and lists keeping the target in view under very large errors as future work; seed 000 "
            "recommends a reference point near the centre of gravity for that reason.")
    if mode == "ideal":
        res.notes.append(
            "Coarse calibration already bends the reference point's path "
            f"({float(res.value('coarse_reference_deviation')):.3g} px off the segment, "
            f"{float(res.value('coarse_reference_relative')):.3g} % of its length): the estimated rotation is off (see "
            "the rotation error of the initial estimate), so the rotation loop's coupling into the translation is not "
            "compensated exactly. A rough d^* bends it more "
            f"({float(res.value('rough-depth_reference_deviation')):.3g} px at d^* = 2 d*): the translation is then "
            "scaled by d^*/d* while the compensation of the rotational motion (the L_vw term) is not, the "
            "(1 - nu) L_vw L_w^-1 coupling of claim 5.")
    _verdicts(res, runs, reruns, classical)
    if figures is not None:
        from vsp.reproduce import plots

        name = f"claim4-{SLUG}{'' if mode == 'ideal' else '-' + mode}.png"
        res.figures.append(plots.calibration({**runs, **reruns}, reference_path_px, figures / name))
    return res


def _verdicts(res: ClaimResult, runs: dict[str, RecordedRun], reruns: dict[str, RecordedRun],
              classical: dict[str, dict[str, tuple[RecordedRun, RecordedRun | None]]]) -> None:
    """The claim's rows of the summary table."""
    for case, seed in (("coarse", "2 1/2 D converges with a coarse calibration (Fig. 4-5)"),
                       ("bad", "2 1/2 D converges with a bad calibration (Fig. 6-7)"),
                       ("rough-depth", "a rough d^* does not prevent convergence")):
        s = runs[case].summary
        text = f"{s.status}, smallest border distance {s.min_border_margin_px:.1f} px"
        rerun = reruns.get(case)
        if rerun is not None:
            text += f"; with the image border ignored: {rerun.summary.status}"
        in_view = s.min_border_margin_px >= 0.0
        if s.status == "converged" and not in_view:
            text += " (a corner outside the image on the way)"
        verdict = ("reproduced" if s.status == "converged" and in_view else
                   "partly" if s.status == "converged" or (rerun is not None and rerun.summary.status == "converged")
                   else "not reproduced")
        res.verdict(seed, text, f"paper:{SLUG}-{case}, errors {res.value(case + '_errors')}", verdict)
    dev = float(res.value("exact_reference_deviation"))
    exact_ok = runs["exact"].summary.status == "converged" and dev < 0.01 * float(res.value("reference_travel"))
    res.verdict("exact calibration: the reference point moves on a straight image line",
                f"{dev:.3g} px off the segment over {float(res.value('reference_travel')):.3g} px",
                "largest distance from the segment < 1 % of it", "reproduced" if exact_ok else "not reproduced")
    rel = float(res.value("coarse_reference_relative"))
    res.verdict("coarse calibration: the reference point's path 'looks like a straight line'",
                f"{float(res.value('coarse_reference_deviation')):.3g} px off the segment, {rel:.3g} % of its length",
                f"straight-looking below {100 * STRAIGHT_LOOKING:g} %",
                "reproduced" if rel < 100 * STRAIGHT_LOOKING else
                "partly" if rel < 300 * STRAIGHT_LOOKING else "contradicts")
    for laws, seed in ((("ibvs-current", "ibvs-desired"), "IBVS fails on this displacement"),
                       (("pbvs",), "PBVS fails on this displacement")):
        parts, failed, total = [], 0, 0
        for law in laws:
            ends = [classical[law][cal][0].summary.status for cal in CALIBRATIONS]
            failed += sum(e != "converged" for e in ends)
            total += len(ends)
            parts.append(f"{CLASSICAL_TITLES[law]}: " + ", ".join(f"{cal} {e}" for cal, e in zip(CALIBRATIONS, ends,
                                                                                                strict=True)))
        res.verdict(seed, "; ".join(parts), "the same scene, start and calibrations as 2 1/2 D, as the pipeline runs",
                    "reproduced" if failed == total else "contradicts" if failed == 0 else "partly")
