"""Claim 1 (seeds 001 Section 2.1 and 000 Section 2.1): a pure 180 deg rotation about the optical axis.

Four coplanar points (the corners of one tag) seen at 0.5 m, the desired view rotated by 180 deg about the optical
axis (the image is its point reflection through the principal point). Seed 001: with L(s(t), Z(t)) every point goes
straight to the principal point and the camera retreats along the optical axis without turning, toward the rank-2
singularity (eq. (5)) at infinity; with L(s*, Z*) it moves straight toward the target; with the (rho, theta)
parameters of 4 lines through the points the rho errors stay 0 and the theta errors go from 180 deg to 0 by a pure
rotation (Fig. 3). Seed 000: 2 1/2 D rotates in place.

Scenarios: ``paper:rotation180-ibvs-current``, ``paper:rotation180-ibvs-desired``, ``paper:rotation180-lines``,
``paper:rotation180-hybrid``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import RecordedRun, deviation_from_line_through, paper_scenario, record_run

SEEDS = "[001, 000]"
CLAIM = (
    "Pure 180 deg rotation about the optical axis, 4 coplanar points: with L(s(t)) the points move "
    "straight to the principal point and the camera retreats (report the largest distance reached, and "
    "what stops the run); with L(s*) the camera moves toward the target; with (rho, theta) lines (4 lines"
    " from the 4 points) the rho errors stay at zero and theta converges by a pure rotation; 2 1/2 D also"
    " rotates in place. "
)
NUMBER = 1
SLUG = "rotation180"
TITLE = "180 deg rotation about the optical axis"
SCENARIOS = ("rotation180-ibvs-current", "rotation180-ibvs-desired", "rotation180-lines", "rotation180-hybrid")


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Run the four scenarios in ``mode`` and measure the claim (``quick`` changes nothing here: four short runs)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{n}" for n in SCENARIOS])
    runs = {n: record_run(paper_scenario(n, mode), label=n.replace("rotation180-", "")) for n in SCENARIOS}
    # The same IBVS L(s(t)) run with the safety distance lifted: what stops the retreat then.
    unbounded = record_run(
        paper_scenario("rotation180-ibvs-current", mode, safety={"max_target_distance_m": 1e9}),
        label="ibvs-current, no distance bound",
    )
    res.data["runs"] = runs
    res.data["unbounded"] = unbounded
    _ibvs_current(res, runs["rotation180-ibvs-current"], unbounded)
    _ibvs_desired(res, runs["rotation180-ibvs-desired"])
    _lines(res, runs["rotation180-lines"])
    _hybrid(res, runs["rotation180-hybrid"])
    _notes(res, runs, unbounded)
    res.verdict_from_checks("IBVS L(s(t)): the points go straight to the principal point and the camera retreats "
                            "along the optical axis without turning (toward infinity)", "IBVS with L(s(t))")
    res.verdict_from_checks("IBVS L(s*): the camera moves toward the target and the features leave the image",
                            "IBVS with L(s*)")
    res.verdict_from_checks("lines (rho, theta): rho stays 0, theta from 180 deg to 0 by a pure rotation", "lines:")
    res.verdict_from_checks("2 1/2 D: rotates in place", "2 1/2 D:")
    if figures is not None:
        from vsp.reproduce import plots

        res.figures.append(plots.rotation180(runs, unbounded, figures / f"claim1-{SLUG}{_suffix(mode)}.png",
                                             line_errors=line_errors))
    return res


def _notes(res: ClaimResult, runs: dict[str, RecordedRun], unbounded: RecordedRun) -> None:
    cur = runs["rotation180-ibvs-current"]
    lam = cur.scenario.gain
    u = unbounded.summary
    what = {"singular": "the condition number of L(s, Z) passes `safety.max_condition_number` "
                        f"({cur.scenario.safety.max_condition_number:g}) and the law refuses to move ('singular'): the "
                        "rank-2 singularity of seed 001's eq. (5), at infinity, is near",
            "target_lost": "the tag is too small for the detector and the target is lost"}.get(u.status, u.status)
    lifted = (f"With that bound lifted the run reaches {res.value('ibvs_current_unbounded_distance'):.3g} m, where "
              f"{what}.")
    if cur.scenario.features != "ideal":
        res.notes.append(f"IBVS with L(s(t)), safety distance lifted: {lifted[len('With that bound lifted '):]}")
        return
    res.notes.append(
        f"IBVS with L(s(t)): the camera backs away along the optical axis without turning; the safety distance "
        f"(`safety.max_target_distance_m` = {cur.scenario.safety.max_target_distance_m:g} m) stops it after "
        f"{cur.summary.iterations} iterations, {res.value('ibvs_current_max_distance'):.3g} m from the target. "
        f"{lifted} In continuous time every point would reach the principal point at t = ln 2 / lambda = "
        f"{math.log(2) / lam:.2f} s (s(t) = -s0 + 2 s0 exp(-lambda t)) with Z infinite; the sampled loop gets within "
        f"{res.value('ibvs_current_closest_px'):.3g} px of it. (docs/laws.md quotes the same start in the default "
        "scenario, gain 0.8: 11.5 m after 27 frames; here the gain is "
        f"{lam:g}.)")
    des = runs["rotation180-ibvs-desired"]
    res.notes.append(
        f"IBVS with L(s*): a pure forward translation; the run ends when a corner leaves the image at "
        f"{res.value('ibvs_desired_min_distance'):.3g} m from the target ({des.summary.iterations} iterations) - "
        "seed 001: 'the collision is avoided thanks to the getting out of the visual features from the image'.")
    res.notes.append(
        f"Lines and 2 1/2 D both turn the camera about its optical axis only, theta-u (and every theta error) "
        f"decreasing as exp(-lambda t): {res.value('lines_iterations')} iterations to the "
        f"{cur.scenario.tolerance_px:g} px "
        "tolerance for both, the camera centre not moving.")


def _suffix(mode: str) -> str:
    return "" if mode == "ideal" else f"-{mode}"


def _rotation_done_deg(run: RecordedRun) -> float:
    """How far the camera turned toward the goal: 180 deg minus the final rotation error."""
    return 180.0 - float(run.summary.final_rotation_error_deg)


def _ibvs_current(res: ClaimResult, run: RecordedRun, unbounded: RecordedRun) -> None:
    s = run.summary
    d0 = float(run.target_distance_after[0])
    dmax = float(run.target_distance_after.max())
    res.add("ibvs_current_status", "IBVS L(s(t)): how the run ends",
            f"{s.status} ({s.reason})" if s.reason else s.status)
    res.add("ibvs_current_iterations", "IBVS L(s(t)): iterations", s.iterations)
    res.add("ibvs_current_max_distance", "IBVS L(s(t)): largest target distance reached", dmax, "m",
            "camera moved to infinity")
    res.add("ibvs_current_rotation", "IBVS L(s(t)): rotation about the optical axis performed",
            _rotation_done_deg(run), "deg", "0 (no rotation)")
    uv, cam = run.rec.uv, run.scenario.camera
    principal = np.array([cam.u0, cam.v0])
    # Each point's image path, against the line from its start to the principal point.
    dev = max(deviation_from_line_through(uv[:, i], uv[0, i], principal) for i in range(run.rec.n_points))
    closest = float(np.nanmin(np.linalg.norm(uv - principal, axis=2)))
    res.add("ibvs_current_path_deviation", "IBVS L(s(t)): largest distance of a point's image path from the line "
            "through its start and the principal point", dev, "px", "straight lines")
    res.add("ibvs_current_closest_px", "IBVS L(s(t)): closest approach of a point to the principal point", closest,
            "px", "all points reach it at the same instant")
    u = unbounded.summary
    res.add("ibvs_current_unbounded_status", "IBVS L(s(t)), safety distance lifted: how the run ends",
            f"{u.status} ({u.reason})" if u.reason else u.status)
    res.add("ibvs_current_unbounded_distance", "IBVS L(s(t)), safety distance lifted: largest target distance",
            float(unbounded.target_distance_after.max()), "m")
    res.add("ibvs_current_unbounded_condition", "IBVS L(s(t)), safety distance lifted: largest condition number of L",
            float(u.condition_number_max or math.nan), "", "rank 2 at infinity (eq. 5)")
    res.check("IBVS with L(s(t)): the camera retreats (target more than 5x farther than at the start)",
              dmax > 5.0 * d0, f"{d0:.3g} m -> {dmax:.3g} m")
    res.check("IBVS with L(s(t)): no rotation about the optical axis (less than 1 deg performed)",
              abs(_rotation_done_deg(run)) < 1.0, f"{_rotation_done_deg(run):.3g} deg")
    limit = 1.0 if run.scenario.features == "ideal" else 3.0
    res.check("IBVS with L(s(t)): the points move on straight lines to the principal point",
              dev < limit and closest < 0.2 * float(np.linalg.norm(uv[0, 0] - principal)),
              f"deviation {dev:.3g} px (limit {limit:g}), closest {closest:.3g} px")
    res.check("IBVS with L(s(t)): the run is stopped before converging", s.status != "converged",
              f"{s.status}; without the distance bound: {u.status}")


def _ibvs_desired(res: ClaimResult, run: RecordedRun) -> None:
    s = run.summary
    dist = run.target_distance_after
    res.add("ibvs_desired_status", "IBVS L(s*): how the run ends", f"{s.status} ({s.reason})" if s.reason else s.status)
    res.add("ibvs_desired_min_distance", "IBVS L(s*): closest target distance", float(dist.min()), "m",
            "moves toward the target")
    res.add("ibvs_desired_rotation", "IBVS L(s*): rotation about the optical axis performed", _rotation_done_deg(run),
            "deg", "0 (no rotation)")
    res.check("IBVS with L(s*): the camera moves toward the target and never away",
              float(dist.min()) < 0.8 * float(dist[0]) and float(dist.max()) <= float(dist[0]) + 1e-3,
              f"{dist[0]:.3g} m -> {dist.min():.3g} m")
    res.check("IBVS with L(s*): no rotation, and the run ends with the target out of view",
              abs(_rotation_done_deg(run)) < 1.0 and s.status == "target_lost",
              f"{_rotation_done_deg(run):.3g} deg, {s.status}")


def line_errors(run: RecordedRun) -> tuple[np.ndarray, np.ndarray]:
    """(n, 4) rho - rho* (px: normalized rho times px) and (n, 4) theta - theta* (deg) of the law's task error."""
    e = run.task_error
    px = run.scenario.camera.px
    return e[:, 0::2] * px, np.degrees(e[:, 1::2])


def _lines(res: ClaimResult, run: RecordedRun) -> None:
    s = run.summary
    rho, theta = line_errors(run)
    v = run.rec.velocity
    w_axis = float(np.nanmax(np.abs(v[:, 5])))
    w_other = float(np.nanmax(np.abs(v[:, 3:5])))
    v_lin = float(np.nanmax(np.linalg.norm(v[:, :3], axis=1)))
    res.add("lines_status", "lines: how the run ends", s.status)
    res.add("lines_iterations", "lines: iterations", s.iterations)
    res.add("lines_max_rho_error", "lines: largest |rho - rho*| over the run", float(np.nanmax(np.abs(rho))), "px", "0")
    res.add("lines_initial_theta_error", "lines: initial |theta - theta*|", float(np.nanmin(np.abs(theta[0]))), "deg",
            "180")
    res.add("lines_final_theta_error", "lines: final |theta - theta*|", float(np.nanmax(np.abs(theta[-1]))), "deg", "0")
    res.add("lines_path_length", "lines: camera path length", 1e3 * s.camera_path_length_m, "mm", "0 (pure rotation)")
    res.add("lines_off_axis_rotation", "lines: largest |w_x|, |w_y| over largest |w_z|",
            w_other / w_axis if w_axis > 0 else math.nan, "", "0")
    res.add("lines_max_linear_velocity", "lines: largest |v|", v_lin, "m/s", "0")
    rho_limit = 0.5 if run.scenario.features == "ideal" else 2.0
    res.check("lines: the run converges", s.status == "converged", s.status)
    res.check("lines: the rho errors stay at zero", float(np.nanmax(np.abs(rho))) < rho_limit,
              f"{np.nanmax(np.abs(rho)):.3g} px (limit {rho_limit:g})")
    res.check("lines: theta converges from 180 deg to 0 by a pure rotation about the optical axis "
              "(camera moves < 1 mm)",
              float(np.nanmin(np.abs(theta[0]))) > 179.0 and s.camera_path_length_m < 1e-3,
              f"theta {np.nanmin(np.abs(theta[0])):.4g} -> {np.nanmax(np.abs(theta[-1])):.3g} deg, path "
              f"{1e3 * s.camera_path_length_m:.3g} mm")


def _hybrid(res: ClaimResult, run: RecordedRun) -> None:
    s = run.summary
    v = run.rec.velocity
    res.add("hybrid_status", "2 1/2 D: how the run ends", s.status)
    res.add("hybrid_iterations", "2 1/2 D: iterations", s.iterations)
    res.add("hybrid_path_length", "2 1/2 D: camera path length", 1e3 * s.camera_path_length_m, "mm", "0 (in place)")
    res.add("hybrid_max_linear_velocity", "2 1/2 D: largest |v|", float(np.nanmax(np.linalg.norm(v[:, :3], axis=1))),
            "m/s", "0")
    res.check("2 1/2 D: converges rotating in place (camera moves < 1 mm)",
              s.status == "converged" and s.camera_path_length_m < 1e-3,
              f"{s.status}, path {1e3 * s.camera_path_length_m:.3g} mm")

