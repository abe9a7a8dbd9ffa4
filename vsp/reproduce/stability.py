"""Claim 5 (seed 003 Section 5, eq. (37)-(38)): the d^* interval that keeps 2 1/2 D globally asymptotically stable.

The bound is reconstructed from condition (32) with exact calibration in :mod:`vsp.reproduce.d_star_bound` (derivation
in its docstring): de/dt = -lambda Q e, Q = [[nu I, (1 - nu) L_vw L_w^-1], [0, I]] with nu = d^*/d*, sym(Q) > 0 iff
(1 - nu)^2 |L_vw L_w^-1|^2 < 4 nu, and sup |L_vw L_w^-1|^2 = K = 1 + 3 tau^2 + tau^4 over the vision cone of tangent
tau (tight), so nu must lie between the roots (K + 2 -+ 2 sqrt(K + 1)) / K of K nu^2 - (2 K + 4) nu + K. Three
numerical checks: Q against the law itself by finite differences (the law's command applied for 1 us, its task
error differentiated); condition (32) evaluated on a grid of nu x reference points on the cone x rotations (where the
smallest eigenvalue of sym(Q) changes sign); and the interval's edges by random sampling of the cone's edge.

The sweep, in the paper's geometry: d* = 50 cm, the target's corners on the 20 deg cone at the desired pose
(a 25.7 cm square, tau = 0.364; scenario ``paper:hybrid-d-star``), 2 1/2 D from the homography with exact
intrinsics, nu on a log grid from 0.05 to 20, seeded random starts (the atlas's sampling: 0.4-1.5 m, rotations up
to 150 deg about any axis tilted up to 90 deg from the optical axis, lateral offsets up to 10 cm), ideal features
with ``out_of_view = "continue"`` so that each run goes on when a corner leaves the image (the stability analysis
ignores the image border). A run converges when the image error is below tolerance (0.1 px) within 2,000
iterations; it converges *in view* when, besides, every corner stayed inside the image all along. The atlas's
early local-minimum stop is off (a small nu makes the translation slow, which it would take for a stall), so every
run gets its 2,000 iterations. The gain is lambda_0 / min(nu, 1): lambda only scales time in the continuous
closed loop (the path is the same), and this keeps the slower of the translational (lambda nu) and rotational
(lambda) rates at lambda_0, so every run gets the same time to converge.

Scenario: ``paper:hybrid-d-star`` (one point of the sweep: nu = 3, inside both intervals).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.sampling import SampledPose, sample_pose
from vsp.atlas.sweep import PosesSection
from vsp.camera import CameraIntrinsics
from vsp.reproduce.d_star_bound import (
    closed_loop_matrix,
    condition_on_grid,
    coupling_bound_squared,
    coupling_candidates,
    d_star_interval_m,
    d_star_ratio_interval,
    finite_difference_closed_loop,
    grid_interval,
    implied_coupling_constant,
    min_symmetric_eigenvalue,
    worst_case_eigenvalue,
)
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, record_run
from vsp.scenario import Scenario

Array = NDArray[np.float64]

SEEDS = "[003]"
CLAIM = (
    "The sufficient condition for global asymptotic stability of 2 1/2 D with respect to the d^* estimate"
    " (eq. 37-38): a function that returns the admissible interval of d^*/d* for a given vision angle, "
    "and the paper's example: 20 deg vision angle (tau = tan(phi) = 0.364) and d = 50 cm give d^* between"
    " about 12 and 211 cm. A sweep of simulated runs over d^*/d* and initial poses shows convergence "
    "everywhere inside the interval (and where it starts to fail outside it, if it does). "
)
NUMBER = 5
SLUG = "d-star-stability"
TITLE = "The d^* interval of global asymptotic stability of 2 1/2 D"
SCENARIO = "hybrid-d-star"
PAPER_TAU = 0.364
PAPER_D_CM = 50.0
PAPER_INTERVAL_CM = (12.0, 211.0)
RATIOS = tuple(float(x) for x in np.geomspace(0.05, 20.0, 13))  # 0.05 ... 1 ... 20, a factor 1.65 apart
QUICK_RATIOS = (0.05, 1.0, 3.0, 20.0)
STARTS = 100
QUICK_STARTS = 3
SWEEP_ITERATIONS = 2000

__all__ = ["closed_loop_matrix", "coupling_bound_squared", "d_star_interval_m", "d_star_ratio_interval",
           "min_symmetric_eigenvalue", "reproduce", "sweep", "vision_tau", "worst_case_eigenvalue"]


def vision_tau(camera: CameraIntrinsics) -> float:
    """Tangent of the camera's vision half-angle: the largest |(x, y)| of a pixel of the image (its corners)."""
    corners = np.array([[-0.5, -0.5], [camera.width - 0.5, -0.5], [-0.5, camera.height - 0.5],
                        [camera.width - 0.5, camera.height - 0.5]])
    return float(np.linalg.norm(camera.to_normalized(corners), axis=1).max())


@dataclass(frozen=True)
class SweepRun:
    """One run of the sweep."""

    ratio: float
    pose: int
    outcome: str
    iterations: int
    final_error_px: float
    min_border_margin_px: float
    rotation_deg: float
    distance_m: float
    start_tangent: float = math.nan  # |(x, y)| of the target centroid in the initial camera (the reference point)


def _sweep_scenario(ratio: float, mode: str = "ideal") -> Scenario:
    """The sweep's scenario for nu = ``ratio``: ``out_of_view = "continue"``, gain lambda_0 / min(nu, 1)."""
    base = paper_scenario(SCENARIO, mode)
    return base.replace(
        out_of_view="continue", gain=base.gain / min(ratio, 1.0), max_iterations=SWEEP_ITERATIONS,
        errors={**base.to_dict()["errors"], "depth_factor": ratio},
    )


def _pose(index: int, count: int, seed: int) -> SampledPose:
    """Start ``index`` of the sweep's ``count`` seeded random starts (the atlas's sampling)."""
    base = paper_scenario(SCENARIO)
    spec = PosesSection(sampling="random", count=count, distance_m=(0.4, 1.5), rotation_deg=(0.0, 150.0),
                        axis_tilt_deg=(0.0, 90.0), lateral_m=(0.0, 0.1))
    return sample_pose(spec, index, seed, base.pose.desired.cMo, base.target.model.points, base.camera.intrinsics)


def _run_ratio(job: tuple[float, int, int]) -> list[SweepRun]:
    """Every start of one ratio, stepped together by the atlas's batch engine (module level: process pools pickle
    it); a run's result is the one it has alone (``vsp.atlas.batch``)."""
    from vsp.atlas.batch import run_batch
    from vsp.atlas.runner import teach_goal
    from vsp.atlas.sweep import with_initial_pose
    from vsp.control.registry import make_law

    ratio, count, seed = job
    scenario = _sweep_scenario(ratio)
    poses = [_pose(i, count, seed) for i in range(count)]
    valid = [i for i, p in enumerate(poses) if p.valid]
    ends = run_batch([with_initial_pose(scenario, poses[i].spec, 0) for i in valid], teach_goal(scenario),
                     [poses[i].cMo for i in valid], make_law,
                     local_minimum_ratio=1e-300)  # no early stop: every run gets its iterations
    by_start = dict(zip(valid, ends, strict=True))
    out = []
    for i, pose in enumerate(poses):
        if i not in by_start:
            out.append(SweepRun(ratio, i, "invalid_start", 0, math.nan, math.nan, pose.rotation_deg, pose.distance_m))
            continue
        end = by_start[i]
        c = pose.cMo[:3, :3] @ scenario.target.model.centroid + pose.cMo[:3, 3]
        out.append(SweepRun(ratio, i, end.outcome, end.iterations, end.final_error_px, end.min_border_margin_px,
                            pose.rotation_deg, pose.distance_m, math.hypot(float(c[0]), float(c[1])) / float(c[2])))
    return out


def sweep(ratios: tuple[float, ...], starts: int, seed: int = 5, workers: int | None = None) -> list[SweepRun]:
    """Run every ratio from every start (ideal features), the starts of a ratio as one batch; ``workers`` processes
    over the ratios (None: every core, 1: in-process)."""
    jobs = [(float(r), starts, seed) for r in ratios]
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers <= 1 or len(jobs) < 2:
        return [run for j in jobs for run in _run_ratio(j)]
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        return [run for runs in pool.map(_run_ratio, jobs) for run in runs]


def _contiguous_around_one(table: list[tuple[float, int, int, int, list[str]]], column: int) -> list[float]:
    """The ratios of the unbroken run of sweep rows around nu = 1 where every valid run counts in ``column``."""
    ok = [t[column] == t[3] and t[3] > 0 for t in table]
    centre = min(range(len(table)), key=lambda k: abs(math.log(table[k][0])))
    if not ok[centre]:
        return []
    a = b = centre
    while a > 0 and ok[a - 1]:
        a -= 1
    while b < len(table) - 1 and ok[b + 1]:
        b += 1
    return [t[0] for t in table[a:b + 1]]


def _fraction(runs: list[SweepRun], in_view: bool) -> tuple[int, int]:
    valid = [x for x in runs if x.outcome != "invalid_start"]
    ok = [x for x in valid if x.outcome == "converged" and (not in_view or x.min_border_margin_px >= 0.0)]
    return len(ok), len(valid)


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False,
              workers: int | None = None) -> ClaimResult:
    """The reconstructed bound and its numerical checks, the paper's example, and the sweep of runs.

    In rendered mode the sweep is not repeated (its point is the law's dynamics); the shipped scenario
    ``paper:hybrid-d-star`` runs once through the rendered pipeline instead.
    """
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SCENARIO}"])
    lo, hi = d_star_ratio_interval(PAPER_TAU)
    lo_cm, hi_cm = d_star_interval_m(PAPER_TAU, PAPER_D_CM)
    paper_lo, paper_hi = (x / PAPER_D_CM for x in PAPER_INTERVAL_CM)
    K = coupling_bound_squared(PAPER_TAU)
    K_lo, K_hi = implied_coupling_constant(paper_lo), implied_coupling_constant(paper_hi)
    res.add("interval_paper_example", f"admissible d^* for tau = {PAPER_TAU}, d* = {PAPER_D_CM:g} cm (reconstructed)",
            f"{lo_cm:.1f} - {hi_cm:.1f} cm", "", "12 - 211 cm")
    res.add("ratio_interval", "admissible d^*/d* (reconstructed eq. 38)", f"{lo:.3f} - {hi:.3f}", "", "0.24 - 4.22")
    res.add("coupling_K", "K = sup |L_vw L_w^-1|^2 on the cone (tight)", K, "")
    res.add("paper_K", "the K for which the printed bounds solve eq. (37): from 0.24, from 4.22",
            f"{K_lo:.3f}, {K_hi:.3f}", "", "gamma(tau)^2 (garbled)")
    cands = coupling_candidates(PAPER_TAU)
    res.add("coupling_candidates", "other bounds of |L_vw|^2 on the cone: Frobenius, sqrt(|.|_1 |.|_inf), triangle",
            ", ".join(f"{cands[k]:.3f}" for k in ("frobenius", "sqrt(norm1 norm_inf)", "triangle [p]x + q r^T")))
    grid_ratios = np.geomspace(0.15, 6.0, 60 if quick else 200)
    values = condition_on_grid(grid_ratios, PAPER_TAU, radii=3 if quick else 6, angles=12 if quick else 24,
                               rotations=10 if quick else 40)
    g_lo, g_hi = grid_interval(grid_ratios, values)
    step = float(grid_ratios[1] / grid_ratios[0])
    res.add("grid_interval", f"condition (32) on a grid ({len(grid_ratios)} nu x cone points x rotations): "
            "smallest and largest nu where it holds", f"{g_lo:.3f} - {g_hi:.3f}", "", "0.24 - 4.22")
    res.data["grid"] = (grid_ratios, values)
    base = paper_scenario(SCENARIO, mode)
    fd_err = 0.0
    for nu in (0.3, 1.0, 3.0):
        sc = base.replace(features="ideal", errors={**base.to_dict()["errors"], "depth_factor": nu})
        measured, predicted = finite_difference_closed_loop(sc, sc.pose.initial.cMo)
        fd_err = max(fd_err, float(np.abs(measured - predicted).max() / np.abs(predicted).max()))
    res.add("finite_difference", "the law's de/dt (finite difference) against -lambda Q e, nu = 0.3, 1, 3: "
            "largest relative difference", fd_err, "")
    tau_cam = vision_tau(base.camera.intrinsics)
    lo_c, hi_c = d_star_ratio_interval(tau_cam)
    res.add("camera_tau", "this camera's tau (image corner)", tau_cam, "")
    res.add("camera_ratio_interval", "admissible d^*/d* for this camera (reconstructed)", f"{lo_c:.3f} - {hi_c:.3f}")
    eig_in = min(worst_case_eigenvalue(lo * 1.01, PAPER_TAU), worst_case_eigenvalue(hi * 0.99, PAPER_TAU))
    eig_out = max(worst_case_eigenvalue(lo * 0.95, PAPER_TAU), worst_case_eigenvalue(hi * 1.05, PAPER_TAU))
    res.add("brute_force_inside", "random cone-edge points: smallest eigenvalue of sym(Q) just inside the bounds",
            eig_in, "")
    res.add("brute_force_outside", "random cone-edge points: largest 'smallest eigenvalue' just outside", eig_out, "")
    derivation_ok = (fd_err < 1e-4 and eig_in > 0.0 > eig_out
                     and lo <= g_lo <= lo * step * 1.001 and hi / (step * 1.001) <= g_hi <= hi)
    res.check("the derivation: Q is the law's closed loop (finite differences), and condition (32) holds on the grid "
              "exactly between the reconstructed bounds", derivation_ok,
              f"FD {fd_err:.1e}; grid {g_lo:.3f} - {g_hi:.3f} against {lo:.3f} - {hi:.3f}; "
              f"{eig_in:.3g} inside, {eig_out:.3g} outside")
    res.check("the printed example (0.24 - 4.22) is the reconstructed interval", abs(lo - paper_lo) < 0.005
              and abs(hi - paper_hi) < 0.005, f"{lo:.3f} - {hi:.3f} (K {K:.3f}); the printed bounds need K "
              f"{K_lo:.2f}-{K_hi:.2f}")
    res.verdict(f"eq. (37)-(38) at tau = {PAPER_TAU}, d* = 50 cm: d^* in 12 - 211 cm (0.24 - 4.22)",
                f"reconstructed: {lo_cm:.1f} - {hi_cm:.1f} cm ({lo:.3f} - {hi:.3f}), K = {K:.3f}; the printed "
                f"bounds need K = {K_hi:.2f}-{K_lo:.2f}",
                "derivation from (32) with exact calibration; Q checked against the law by finite differences, "
                "(32) on a nu grid", "partly")
    if mode == "ideal":
        ratios = QUICK_RATIOS if quick else RATIOS
        starts = QUICK_STARTS if quick else STARTS
        runs = sweep(ratios, starts, workers=workers if not quick else 1)
        res.data["sweep"] = runs
        res.data["ratios"] = ratios
        res.add("sweep_size", "sweep: nu values x seeded starts (valid starts)",
                f"{len(ratios)} x {starts} ({sum(x.outcome != 'invalid_start' for x in runs) // len(ratios)})")
        table = []
        for r in ratios:
            rs = [x for x in runs if x.ratio == r]
            conv, n = _fraction(rs, False)
            view, _ = _fraction(rs, True)
            others = sorted({x.outcome for x in rs if x.outcome not in ("converged", "invalid_start")})
            table.append((r, conv, view, n, others))
            res.add(f"sweep_{r:.3g}", f"nu = {r:.3g}: converged / runs; converged in view",
                    f"{conv}/{n}; {view}/{n}" + (f"; others: {', '.join(others)}" if others else ""))
        res.data["table"] = table

        def band(in_view: bool, inside: bool) -> tuple[int, int]:
            sel = [x for x in runs if (lo < x.ratio < hi) == inside]
            return _fraction(sel, in_view)

        def within(a: float, b: float, in_view: bool) -> tuple[int, int]:
            return _fraction([x for x in runs if a < x.ratio < b], in_view)

        p_in, pn_in = within(paper_lo, paper_hi, False)
        pv_in, _ = within(paper_lo, paper_hi, True)
        k_in, kn_in = within(lo_c, hi_c, False)
        c_in, n_in = band(False, True)
        v_in, _ = band(True, True)
        failed_in = [x for x in runs if lo < x.ratio < hi and x.outcome not in ("converged", "invalid_start")]
        outside_cone = sum(x.start_tangent > PAPER_TAU for x in failed_in)
        starts_outside = sum(x.start_tangent > PAPER_TAU for x in runs if x.ratio == ratios[0])
        c_out, n_out = band(False, False)
        v_out, _ = band(True, False)
        all_conv = _contiguous_around_one(table, 1)
        all_view = _contiguous_around_one(table, 2)
        res.add("sweep_inside_printed", "inside the printed interval 0.24 - 4.22: converged; converged in view",
                f"{p_in}/{pn_in}; {pv_in}/{pn_in}")
        res.add("sweep_inside_camera", f"inside this camera's interval {lo_c:.3g} - {hi_c:.3g}: converged",
                f"{k_in}/{kn_in}")
        res.add("sweep_inside", "inside the reconstructed 20 deg interval: converged; converged in view",
                f"{c_in}/{n_in}; {v_in}/{n_in}")
        res.add("sweep_failed_inside", "its failures; of which the reference point starts outside the 20 deg cone",
                f"{len(failed_in)}; {outside_cone}")
        res.add("sweep_starts_outside_cone", "starts with the reference point outside the 20 deg cone",
                f"{starts_outside}/{starts}")
        res.add("sweep_outside", "outside it: converged; converged in view", f"{c_out}/{n_out}; {v_out}/{n_out}")
        res.add("sweep_all_converge", "nu range where every run converges (target in view or not)",
                f"{min(all_conv):.3g} - {max(all_conv):.3g}" if all_conv else "none")
        res.add("sweep_all_in_view", "nu range where every run converges in view",
                f"{min(all_view):.3g} - {max(all_view):.3g}" if all_view else "none")
        res.check("every run with nu inside the printed interval (0.24 - 4.22) converges (target in view or not)",
                  p_in == pn_in, f"{p_in}/{pn_in}")
        res.check(f"every run with nu inside this camera's interval ({lo_c:.2f} - {hi_c:.2f}: the reference point "
                  "anywhere in the image) converges", k_in == kn_in, f"{k_in}/{kn_in}")
        res.check("some runs outside the interval converge too (the condition is only sufficient)", c_out > 0,
                  f"{c_out}/{n_out}")
        res.verdict("for d^* in 12 - 211 cm the system converges from any initial position in the task space",
                    f"inside 0.24 - 4.22: {p_in}/{pn_in} converge, {pv_in}/{pn_in} with every corner in view; inside "
                    f"the reconstructed {lo:.2f} - {hi:.2f}: {c_in}/{n_in} ({len(failed_in)} failures at the top, "
                    f"{outside_cone} of them starting outside the 20 deg cone the bound assumes)",
                    f"{len(ratios)} nu (log grid 0.05 - 20) x {starts} seeded starts, 2,000 iterations, tolerance "
                    "0.1 px, the image border ignored", "reproduced" if p_in == pn_in else "partly")
        res.verdict("condition (32) is only sufficient: convergence for larger errors too",
                    f"outside the interval {c_out}/{n_out} converge; every run converges for nu in "
                    + (f"{min(all_conv):.3g} - {max(all_conv):.3g}" if all_conv else "none of the grid"),
                    "the same sweep", "reproduced" if c_out > 0 else "not reproduced")
        res.notes.append(
            f"Reconstruction against the printed example: the same form (an interval symmetric under nu -> 1/nu; the "
            f"printed bounds multiply to {paper_lo * paper_hi:.3f}), a different constant. The tight bound of the "
            f"coupling on the 20 deg cone is K = {K:.3f}, giving {lo:.3f} - {hi:.3f} ({lo_cm:.1f} - {hi_cm:.1f} cm); "
            f"the printed 0.24 and 4.22 solve eq. (37) for K = {K_lo:.2f} and {K_hi:.2f} (rounding of 12 cm explains "
            f"the spread), so the paper's gamma(tau)^2 is about 1.63, 15 % above the tight value: a looser bound of "
            f"|L_vw L_w^-1|, which the extracted text does not let us identify (the Frobenius norm gives "
            f"{cands['frobenius']:.2f}, sqrt(|.|_1 |.|_inf) {cands['sqrt(norm1 norm_inf)']:.2f}, the triangle "
            f"inequality {cands['triangle [p]x + q r^T']:.3f}). The paper's interval lies inside the reconstructed "
            "one; both are sufficient conditions.")
        res.notes.append(
            "The sweep (figure, right): the fraction of runs that converge, and that converge with every corner in "
            "view, against nu, with both intervals shaded. Failures far from nu = 1 are mostly a corner passing "
            "behind the camera ('target_lost' with `out_of_view = \"continue\"` means exactly that): the "
            "(1 - nu) L_vw coupling moves the camera through the target's plane. The stability condition ignores the "
            "image border; the in-view fraction shows what it costs. Inside the printed interval every run converges "
            f"({p_in}/{pn_in}); inside the wider reconstructed one {len(failed_in)} runs fail, {outside_cone} of them "
            "from a start whose reference point lies outside the 20 deg cone: the bound holds for a reference point "
            f"within the cone of tangent tau all along, and {starts_outside} of the {starts} starts already put it "
            f"outside; for the whole image (tau = {tau_cam:.3g}) the interval is {lo_c:.3g} - {hi_c:.3g}, where "
            f"{k_in}/{kn_in} runs converge.")
    else:
        run = record_run(base, label=SCENARIO)
        res.data["run"] = run
        res.add("rendered_status", f"{SCENARIO} (nu = {base.errors.depth_factor:g}): how the run ends",
                run.summary.status)
        s = run.summary
        res.check(f"nu = {base.errors.depth_factor:g} (inside the interval) converges", s.status == "converged",
                  s.status + (f" ({s.reason}) {s.final_error_px:.2g} px from the goal after {s.iterations} iterations"
                              if s.status != "converged" else ""))
        res.verdict(f"d^* = {base.errors.depth_factor:g} d* (inside 12 - 211 cm): converges",
                    f"rendered pipeline: {s.status}", "one run of paper:hybrid-d-star",
                    "reproduced" if s.status == "converged" else "not reproduced")
    if figures is not None and mode == "ideal":
        from vsp.reproduce import plots

        res.figures.append(plots.stability(res, figures / f"claim5-{SLUG}.png",
                                           d_star_ratio_interval=d_star_ratio_interval,
                                           paper=(PAPER_TAU, PAPER_D_CM, PAPER_INTERVAL_CM)))
    return res
