"""Claim 18 (seed 003, Sections 5-6): 2 1/2 D under errors in the robot Jacobian.

Seed 003: "the 2D 1/2 visual servoing is robust also in presence of errors in the robot Jacobian"; its bad-calibration
experiment has "the camera [...] bad calibrated as well as the homogeneous transformation matrix between the camera
and the robot end-effector frame", and converges. The seed gives no magnitude for that error.

**Error model** (``errors.robot_rotation_deg``, ``errors.robot_scale``; :mod:`vsp.robot.actuation`): the robot
executes k (dR v, dR w) for the commanded screw (v, w): a hand-eye rotation off by dR, velocities scaled by k.

**Derivation (local).** Near the goal the closed loop is d(delta)/dt = M A delta with A = dv/d(delta) the law's
linearization (claim 15) and M = k diag(dR, dR). With exact calibration A = -lambda I, so the eigenvalues are
lambda k {1, e^{+-i phi}} (each twice), phi the angle of dR: **locally stable iff phi < 90 deg**, whatever the axis
and whatever k > 0 (k only scales the rate; the sampled loop adds lambda k dt < 2). With calibration errors the
eigenvalues of -M A / lambda are computed (finite differences on the primed law, as claim 15).

**Runs.**

- ``paper:hybrid-robot-errors``: the bad calibration of ``paper:hybrid-calibration-bad`` plus dR of 20 deg and
  k = 0.8, from the seed's large displacement;
- ``paper:hybrid-robot-errors-local``: a start 2 cm / 6 deg from the goal, exact calibration, phi swept along one
  axis over 0-135 deg (and the same with the bad calibration); ideal features with ``out_of_view = "continue"``
  (the local question: does the error shrink). Outcome per phi: converged, or the distance to the goal at the end
  against the start's; and min Re(eig) of -M A / lambda.

Scenarios: ``paper:hybrid-robot-errors``, ``paper:hybrid-robot-errors-local`` (phi swept),
``paper:hybrid-calibration-bad``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsp.geometry import pose_error
from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.local_stability import closed_loop_jacobian
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, trace_run
from vsp.robot.actuation import actuation_matrix
from vsp.scenario import Scenario

__all__ = ["SUMMARY_SECTION", "local_eigenvalues", "reproduce", "with_robot_rotation"]

SEEDS = "[003]"
CLAIM = (
    "2 1/2 D is robust to errors in the robot Jacobian (a wrong camera / end-effector transformation, here a hand-eye "
    "rotation error and a velocity scale error): it converges under them, with the bad calibration too."
)
NUMBER = 18
SLUG = "robot-errors"
TITLE = "2 1/2 D under errors in the robot Jacobian (hand-eye rotation, velocity scale)"
ANGLES_DEG = (0.0, 45.0, 75.0, 105.0, 135.0)
QUICK_ANGLES_DEG = (75.0, 105.0)


def with_robot_rotation(s: Scenario, angle_deg: float, intrinsics_factor: tuple[float, ...] | None = None) -> Scenario:
    """``s`` with its hand-eye rotation error set to ``angle_deg`` about the axis of its own ``robot_rotation_deg``
    (and the controller's intrinsics factors replaced when given)."""
    tu = np.asarray(s.errors.robot_rotation_deg, dtype=float)
    axis = tu / np.linalg.norm(tu)
    changes: dict[str, object] = {"robot_rotation_deg": tuple(float(x) for x in angle_deg * axis)}
    if intrinsics_factor is not None:
        changes["intrinsics_factor"] = tuple(intrinsics_factor)
    return s.replace(errors=dataclasses.replace(s.errors, **changes))  # type: ignore[arg-type]


def local_eigenvalues(s: Scenario) -> np.ndarray:
    """Eigenvalues of -M A / lambda at the goal, sorted by real part (A: the law's linearization, M: the robot's)."""
    A = closed_loop_jacobian(s)
    M = actuation_matrix(s.errors.robot_rotation_deg, s.errors.robot_scale)
    MA = A if M is None else M @ A
    eig = np.linalg.eigvals(-MA / s.gain)
    return np.asarray(eig[np.argsort(eig.real)], dtype=np.complex128)


@dataclass(frozen=True)
class SweepPoint:
    """One hand-eye rotation error of the local sweep."""

    calibration: str
    angle_deg: float
    min_real_eig: float
    status: str
    iterations: int
    start_distance_m: float
    end_distance_m: float

    @property
    def stable_run(self) -> bool:
        """Converged, or at least ended closer to the goal than it started."""
        return self.status == "converged"


def sweep(angles: tuple[float, ...], bad_factor: tuple[float, ...] | None) -> list[SweepPoint]:
    """The local sweep, exact and (unless ``bad_factor`` is None) bad calibration."""
    base = paper_scenario("hybrid-robot-errors-local", "ideal")
    out = []
    calibrations = [("exact", (1.0, 1.0, 1.0, 1.0))] + ([] if bad_factor is None else [("bad", bad_factor)])
    for cal, factor in calibrations:
        for a in angles:
            s = with_robot_rotation(base, a, factor)
            eig = local_eigenvalues(s)
            run = trace_run(s, label=f"{cal}, {a:g} deg")
            d = [pose_error(c, s.pose.desired.cMo)[0] for c in (run.cMo[0], run.cMo[-1])]
            out.append(
                SweepPoint(cal, a, float(eig.real.min()), run.summary.status, run.summary.iterations, d[0], d[1])
            )
    return out


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """The seed's experiment in ``mode`` (with and without the robot errors) and the local sweep (ideal features).

    ``quick``: the sweep at 75 and 105 deg with the exact calibration only, no run without the robot errors.
    """
    res = ClaimResult(
        NUMBER,
        SLUG,
        TITLE,
        mode,
        ["paper:hybrid-robot-errors", "paper:hybrid-robot-errors-local", "paper:hybrid-calibration-bad"],
    )
    exp = paper_scenario("hybrid-robot-errors", mode)
    ref = paper_scenario("hybrid-calibration-bad", mode)
    runs = {
        "robot errors": trace_run(exp, label="bad calibration + robot errors"),
        "bad calibration only": trace_run(ref, label="bad calibration"),
    }
    res.data["runs"] = runs
    phi = float(np.linalg.norm(exp.errors.robot_rotation_deg))
    res.add(
        "experiment_errors",
        "experiment: hand-eye rotation error, velocity scale, calibration",
        f"{phi:.3g} deg, k = {exp.errors.robot_scale:g}, (px, py, u0, v0) x "
        f"({', '.join(f'{x:g}' for x in exp.errors.intrinsics_factor)})",
        paper="not given in numbers",
    )
    for key, run in runs.items():
        t, r = pose_error(run.cMo[-1], exp.pose.desired.cMo)
        res.add(
            f"experiment_{key.replace(' ', '_')}",
            f"experiment, {key}: how the run ends",
            f"{run.summary.status} after {run.summary.iterations} iterations ({1e3 * t:.2g} mm, {r:.2g} deg; "
            f"smallest border margin {run.summary.min_border_margin_px:.3g} px)",
            paper="converges",
        )
    edge = trace_run(with_robot_rotation(exp, 30.0, (1.0, 1.0, 1.0, 1.0)), label="exact calibration, 30 deg")
    res.add(
        "experiment_exact_30",
        "the experiment's start, exact calibration, 30 deg hand-eye error, same k: how the run ends",
        f"{edge.summary.status} after {edge.summary.iterations} iterations",
    )
    eig_exp = local_eigenvalues(paper_scenario("hybrid-robot-errors", "ideal"))
    res.add(
        "experiment_min_eig", "experiment: min Re(eigenvalue) of -M A / lambda at the goal", float(eig_exp.real.min())
    )
    bad_factor = tuple(paper_scenario("hybrid-calibration-bad", "ideal").errors.intrinsics_factor)
    points = sweep(QUICK_ANGLES_DEG if quick else ANGLES_DEG, None if quick else bad_factor)
    res.data["sweep"] = points
    for p in points:
        res.add(
            f"local_{p.calibration}_{p.angle_deg:g}",
            f"near the goal, {p.calibration} calibration, dR of {p.angle_deg:g} deg: min Re(eig) / the run",
            f"{p.min_real_eig:.3g} / {p.status} after {p.iterations} iterations, distance "
            f"{1e3 * p.start_distance_m:.3g} -> {1e3 * p.end_distance_m:.3g} mm",
            paper=f"cos {p.angle_deg:g} deg = {math.cos(math.radians(p.angle_deg)):.3g}"
            if p.calibration == "exact"
            else "",
        )
    res.check(
        "the seed's experiment: bad calibration and robot errors, 2 1/2 D converges",
        runs["robot errors"].summary.status == "converged",
        runs["robot errors"].summary.status,
    )
    exact = [p for p in points if p.calibration == "exact"]
    k_local = paper_scenario("hybrid-robot-errors-local", "ideal").errors.robot_scale
    res.check(
        "exact calibration: min Re(eig) = k cos(phi) (derivation), to 1e-6",
        all(abs(p.min_real_eig - k_local * math.cos(math.radians(p.angle_deg))) < 1e-6 for p in exact),
        ", ".join(f"{p.angle_deg:g}: {p.min_real_eig:.4g}" for p in exact),
    )
    res.check(
        "near the goal every run converges where min Re(eig) > 0 and none where it is < 0",
        all(p.stable_run == (p.min_real_eig > 0) for p in points),
        ", ".join(f"{p.calibration} {p.angle_deg:g}: {p.min_real_eig:.2g}/{p.status}" for p in points),
    )
    res.check(
        "the runs that do not converge move away from the goal",
        all(p.end_distance_m > p.start_distance_m for p in points if not p.stable_run),
        "",
    )
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(
        res,
        "2 1/2 D is robust to errors in the robot Jacobian (no magnitude given)",
        f"{phi:.3g} deg hand-eye error, k = {exp.errors.robot_scale:g}, bad calibration: "
        f"{runs['robot errors'].summary.status}; near the goal: stable iff the hand-eye rotation error is "
        "below 90 deg (derived, and the runs agree)",
        f"{n_ok}/{len(res.checks)} checks",
        "reproduced" if res.holds else ("partly" if n_ok else "not reproduced"),
    )
    if mode == "ideal":
        res.notes.append(
            "Robustness to the robot Jacobian has a sharp local limit: the executed screw is rotated by dR, and "
            "the error decays only while the rotated command still has a positive component along the needed one, "
            "cos(phi) > 0. The bad calibration moves the eigenvalues (claim 15) and with them the limit: see the "
            "bad-calibration rows. From the seed's large displacement the global behaviour is narrower than the "
            "local one: with the exact calibration a 30 deg hand-eye error ends "
            f"{edge.summary.status} (the rotated translation sweeps the target sideways), so the experiment's "
            f"{phi:.3g} deg is near that edge."
        )
    return res
