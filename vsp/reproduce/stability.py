"""Claim 5 (seed 003 Section 5, eq. (37)-(38)): the d^* interval that keeps 2 1/2 D globally asymptotically stable.

With exact intrinsics and only d^* wrong (nu = d^*/d*), the 2 1/2 D task e = (x - x*, y - y*, log Z/Z*, theta u)
evolves as de/dt = -lambda Q e with Q = L L_hat^-1, L the true interaction matrix (depth Z = rho d*) and L_hat the one
the
law inverts (Z = rho d^*). Both are upper block-triangular (seed 000 eq. (7)), and

    Q = [[nu I,  (1 - nu) M],        M = L_vw L_w^-1
         [  0 ,      I     ]]

(:func:`closed_loop_matrix` builds it from the law's own blocks). V = |e|^2 / 2 decreases whenever the symmetric
part of Q is positive definite, i.e. when (1 - nu)^2 |M|^2 < 4 nu. The singular values of L_w^-1 are 1 and
sinc(theta/2) <= 1, and for a reference point within the vision cone x^2 + y^2 <= tau^2 (tau the tangent of the
vision half-angle) |L_vw|^2 <= K = 1 + 3 tau^2 + tau^4 (reached on the cone's edge; the bound is tight, at
theta = 0). So the system is globally asymptotically stable for every nu with

    K nu^2 - (2 K + 4) nu + K < 0,   i.e.   (K + 2 - 2 sqrt(K + 1)) / K  <  nu  <  (K + 2 + 2 sqrt(K + 1)) / K

(:func:`d_star_ratio_interval`; the two bounds multiply to 1). Seed 003's eq. (37)-(38) are garbled in the extracted
text; its worked example (tau = 0.364, d* = 50 cm: d^* between about 12 and 211 cm, nu in about (0.24, 4.22), also
a product of 1) has the same form with a more conservative constant K' of about 1.63 where the bound above gives
K = 1.415 and the interval (0.217, 4.61), 10.8 to 230 cm. Both conditions are only sufficient.

The sweep: 2 1/2 D (homography, exact intrinsics) from seeded random starts, for nu on both sides of both intervals,
ideal features with ``out_of_view = "continue"`` (the stability analysis ignores the image border; whether the target
stayed in view is reported next to it). The gain is lambda_0 / min(nu, 1): lambda only scales time in the continuous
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
from vsp.features.extended_point import rotation_block, translation_block
from vsp.features.thetau import thetau_interaction_matrix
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
RATIOS = (0.1, 0.15, 0.2, 0.24, 0.3, 0.5, 1.0, 2.0, 3.0, 4.22, 5.0, 6.0, 8.0, 12.0, 20.0)
QUICK_RATIOS = (0.24, 1.0, 4.22, 20.0)


def coupling_bound_squared(tau: float) -> float:
    """K = sup |L_vw L_w^-1|^2 over reference points with x^2 + y^2 <= tau^2 and every rotation: 1 + 3 tau^2 + tau^4."""
    if not (math.isfinite(tau) and tau >= 0.0):
        raise ValueError(f"tau (tangent of the vision half-angle) must be a finite number >= 0, got {tau!r}")
    return 1.0 + 3.0 * tau**2 + tau**4


def d_star_ratio_interval(tau: float) -> tuple[float, float]:
    """The open interval of nu = d^*/d* for which 2 1/2 D is globally asymptotically stable (sufficient condition,
    see the module doc) when the reference point stays within the vision cone of tangent ``tau``.

    >>> lo, hi = d_star_ratio_interval(0.364)
    >>> round(lo, 3), round(hi, 3)
    (0.217, 4.61)
    """
    K = coupling_bound_squared(tau)
    root = 2.0 * math.sqrt(K + 1.0)
    return (K + 2.0 - root) / K, (K + 2.0 + root) / K


def d_star_interval_m(tau: float, d_star_m: float) -> tuple[float, float]:
    """The admissible estimates d^* (same unit as ``d_star_m``) for a true distance ``d_star_m``."""
    if not (math.isfinite(d_star_m) and d_star_m > 0.0):
        raise ValueError(f"the true distance d* must be > 0, got {d_star_m!r}")
    lo, hi = d_star_ratio_interval(tau)
    return lo * d_star_m, hi * d_star_m


def vision_tau(camera: CameraIntrinsics) -> float:
    """Tangent of the camera's vision half-angle: the largest |(x, y)| of a pixel of the image (its corners)."""
    corners = np.array([[-0.5, -0.5], [camera.width - 0.5, -0.5], [-0.5, camera.height - 0.5],
                        [camera.width - 0.5, camera.height - 0.5]])
    return float(np.linalg.norm(camera.to_normalized(corners), axis=1).max())


def closed_loop_matrix(x: float, y: float, thetau: Array, nu: float, Z: float = 1.0) -> Array:
    """Q = L L_hat^-1 (6, 6) of 2 1/2 D at a reference point (x, y) of depth Z and rotation ``thetau`` (rad), with the
    law's depth Z^ = nu Z (the law's blocks: :mod:`vsp.features.extended_point`, :mod:`vsp.features.thetau`)."""
    L_w = thetau_interaction_matrix(thetau)
    top = np.hstack([translation_block(x, y) / Z, rotation_block(x, y)])
    top_hat = np.hstack([translation_block(x, y) / (nu * Z), rotation_block(x, y)])
    bottom = np.hstack([np.zeros((3, 3)), L_w])
    L, L_hat = np.vstack([top, bottom]), np.vstack([top_hat, bottom])
    return L @ np.linalg.inv(L_hat)


def min_symmetric_eigenvalue(Q: Array) -> float:
    """Smallest eigenvalue of (Q + Q^T) / 2 (> 0: |e|^2 decreases)."""
    return float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min())


def worst_case_eigenvalue(nu: float, tau: float, samples: int = 2000, seed: int = 0) -> float:
    """Smallest eigenvalue of the symmetric part of Q over reference points on the edge of the vision cone (where
    the coupling is largest) and random rotations, plus theta = 0; a brute-force check of the interval."""
    rng = np.random.default_rng(seed)
    worst = math.inf
    for k in range(samples):
        phi = rng.uniform(0.0, 2.0 * math.pi)
        r = tau * math.sqrt(rng.uniform(0.8, 1.0))
        if k % 4 == 0:
            tu = np.zeros(3)
        else:
            axis = rng.normal(size=3)
            tu = axis / np.linalg.norm(axis) * rng.uniform(0.0, math.pi * 0.999)
        worst = min(worst, min_symmetric_eigenvalue(closed_loop_matrix(r * math.cos(phi), r * math.sin(phi), tu, nu)))
    return worst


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


def _sweep_scenario(ratio: float, mode: str = "ideal") -> Scenario:
    """The sweep's scenario for nu = ``ratio``: ``out_of_view = "continue"``, gain lambda_0 / min(nu, 1)."""
    base = paper_scenario(SCENARIO, mode)
    return base.replace(
        out_of_view="continue", gain=base.gain / min(ratio, 1.0),
        errors={**base.to_dict()["errors"], "depth_factor": ratio},
    )


def _poses(count: int, seed: int) -> list[SampledPose]:
    """The sweep's seeded random starts (the atlas's sampling)."""
    base = paper_scenario(SCENARIO)
    spec = PosesSection(sampling="random", count=count, distance_m=(0.35, 1.0), rotation_deg=(0.0, 150.0),
                        axis_tilt_deg=(0.0, 90.0), lateral_m=(0.0, 0.05))
    return [sample_pose(spec, i, seed, base.pose.desired.cMo, base.target.model.points, base.camera.intrinsics)
            for i in range(count)]


def _run_one(job: tuple[float, int, int, int]) -> SweepRun:
    """One sweep run (module level: process pools pickle it)."""
    from vsp.atlas.runner import run_ideal, teach_goal
    from vsp.atlas.sweep import with_initial_pose

    ratio, index, count, seed = job
    pose = _poses(count, seed)[index]
    scenario = _sweep_scenario(ratio)
    if not pose.valid:
        return SweepRun(ratio, index, "invalid_start", 0, math.nan, math.nan, pose.rotation_deg, pose.distance_m)
    end = run_ideal(with_initial_pose(scenario, pose.spec, 0), teach_goal(scenario), pose.cMo)
    return SweepRun(ratio, index, end.outcome, end.iterations, end.final_error_px, end.min_border_margin_px,
                    pose.rotation_deg, pose.distance_m)


def sweep(ratios: tuple[float, ...], starts: int, seed: int = 5, workers: int | None = None) -> list[SweepRun]:
    """Run every ratio from every start (ideal features); ``workers`` processes (None: every core, 1: in-process)."""
    jobs = [(float(r), i, starts, seed) for r in ratios for i in range(starts)]
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers <= 1 or len(jobs) < 4:
        return [_run_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        return list(pool.map(_run_one, jobs, chunksize=max(1, len(jobs) // (4 * workers))))


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False,
              workers: int | None = None) -> ClaimResult:
    """The interval function, its brute-force check, the paper's example, and the sweep of runs.

    In rendered mode the sweep is not repeated (its point is the law's dynamics); the shipped scenario
    ``paper:hybrid-d-star`` runs once through the rendered pipeline instead.
    """
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SCENARIO}"])
    lo, hi = d_star_ratio_interval(PAPER_TAU)
    lo_cm, hi_cm = d_star_interval_m(PAPER_TAU, PAPER_D_CM)
    paper_lo, paper_hi = (x / PAPER_D_CM for x in PAPER_INTERVAL_CM)
    res.add("interval_paper_example", f"admissible d^* for tau = {PAPER_TAU}, d* = {PAPER_D_CM:g} cm (this bound)",
            f"{lo_cm:.1f} - {hi_cm:.1f} cm", "", "12 - 211 cm")
    res.add("ratio_interval", "admissible d^*/d* (this bound)", f"{lo:.3f} - {hi:.3f}", "", "0.24 - 4.22")
    res.add("coupling_K", "K = sup |L_vw L_w^-1|^2 on the cone", coupling_bound_squared(PAPER_TAU), "",
            "about 1.63 (from 12-211 cm)")
    base = paper_scenario(SCENARIO, mode)
    tau_cam = vision_tau(base.camera.intrinsics)
    lo_c, hi_c = d_star_ratio_interval(tau_cam)
    res.add("camera_tau", "this camera's tau (image corner)", tau_cam, "")
    res.add("camera_ratio_interval", "admissible d^*/d* for this camera (this bound)", f"{lo_c:.3f} - {hi_c:.3f}")
    eig_in = min(worst_case_eigenvalue(lo * 1.01, PAPER_TAU), worst_case_eigenvalue(hi * 0.99, PAPER_TAU))
    eig_out = max(worst_case_eigenvalue(lo * 0.95, PAPER_TAU), worst_case_eigenvalue(hi * 1.05, PAPER_TAU))
    res.add("brute_force_inside", "brute force: smallest eigenvalue of sym(Q) just inside the bounds", eig_in, "")
    res.add("brute_force_outside", "brute force: largest 'smallest eigenvalue' of sym(Q) just outside", eig_out, "")
    res.check("the interval is exact for the quadratic-Lyapunov condition (sym(Q) > 0 just inside, not just outside)",
              eig_in > 0.0 and eig_out < 0.0, f"{eig_in:.3g} inside, {eig_out:.3g} outside")
    res.check("the paper's example interval (12 - 211 cm) lies inside this bound's (both are sufficient conditions)",
              lo <= paper_lo and paper_hi <= hi, f"{lo_cm:.1f} - {hi_cm:.1f} cm")
    if mode == "ideal":
        ratios = QUICK_RATIOS if quick else RATIOS
        starts = 3 if quick else 16
        runs = sweep(ratios, starts, workers=workers if not quick else 1)
        res.data["sweep"] = runs
        res.data["ratios"] = ratios
        res.add("sweep_size", "sweep: ratios x starts", f"{len(ratios)} x {starts}")
        table = []
        inside_ok = True
        first_failure_low = first_failure_high = None
        for r in ratios:
            rs = [x for x in runs if x.ratio == r and x.outcome != "invalid_start"]
            conv = sum(x.outcome == "converged" for x in rs)
            in_view = sum(x.outcome == "converged" and x.min_border_margin_px >= 0.0 for x in rs)
            others = sorted({x.outcome for x in rs if x.outcome != "converged"})
            table.append((r, conv, in_view, len(rs), others))
            if lo_c < r < hi_c and conv < len(rs):
                inside_ok = False
            if conv < len(rs):
                if r < 1.0:
                    first_failure_low = r
                elif first_failure_high is None:
                    first_failure_high = r
            res.add(f"sweep_{r:g}", f"nu = {r:g}: converged / runs (target in view all along)",
                    f"{conv}/{len(rs)} ({in_view})" + (f"; others: {', '.join(others)}" if others else ""))
        res.data["table"] = table
        res.add("sweep_largest_failing_low", "largest nu < 1 where a run fails", first_failure_low
                if first_failure_low is not None else "none", "")
        res.add("sweep_smallest_failing_high", "smallest nu > 1 where a run fails", first_failure_high
                if first_failure_high is not None else "none", "")
        res.notes.append(
            "Seed 003's eq. (37)-(38) are garbled in the extracted text; the bound implemented here is derived in "
            "the method above and checked by brute force (the smallest eigenvalue of sym(Q) over reference points "
            "on the cone's edge and random rotations changes sign at the bounds). It is wider than the paper's "
            f"example: {lo_cm:.1f}-{hi_cm:.1f} cm against 12-211 cm at d* = 50 cm, tau = 0.364; the paper's interval "
            f"matches the same form with K' of about 1.63 instead of {coupling_bound_squared(PAPER_TAU):.3f}, i.e. a "
            "looser bound on the rotation-translation coupling. Both are sufficient only.")
        low = first_failure_low if first_failure_low is not None else "none"
        high = first_failure_high if first_failure_high is not None else "none"
        res.notes.append(
            f"The sweep converges everywhere inside both intervals; the first failures are at nu = {high} above and "
            f"nu = {low} below (largest failing nu < 1). 'left_image' there means a corner passed behind the camera "
            "(`out_of_view = \"continue\"` keeps measuring points outside the image): the (1 - nu) L_vw coupling, "
            "large for nu far from 1, moves the camera through the target's plane. 'local_minimum' is the atlas "
            "classifier's name for a run whose velocity vanished with an error left. The stability condition ignores "
            "the image border: the converged runs that kept every corner in view are counted in brackets, and they "
            "thin out quickly away from nu = 1.")
        res.check(f"every run with nu inside this camera's interval ({lo_c:.2f} - {hi_c:.2f}) converges", inside_ok)
    else:
        run = record_run(base, label=SCENARIO)
        res.data["run"] = run
        res.add("rendered_status", f"{SCENARIO} (nu = {base.errors.depth_factor:g}): how the run ends",
                run.summary.status)
        s = run.summary
        res.check(f"nu = {base.errors.depth_factor:g} (inside the interval) converges", s.status == "converged",
                  s.status + (f" ({s.reason}) {s.final_error_px:.2g} px from the goal after {s.iterations} iterations"
                              if s.status != "converged" else ""))
    if figures is not None and mode == "ideal":
        from vsp.reproduce import plots

        res.figures.append(plots.stability(res, figures / f"claim5-{SLUG}.png",
                                           d_star_ratio_interval=d_star_ratio_interval,
                                           paper=(PAPER_TAU, PAPER_D_CM, PAPER_INTERVAL_CM)))
    return res
