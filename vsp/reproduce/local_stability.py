"""Claim 15 (seed 003, Section 5, Theorem 1): the local stability of 2 1/2 D under calibration errors, eigenvalues.

Seed 003, Theorem 1: the closed loop de/dt = -lambda Q(e) e, Q = L L^-1 (the true interaction matrix times the
inverse of the one the controller computes with its wrong intrinsics and d^\\*), is locally asymptotically stable
around the goal if and only if the eigenvalues of Q at the goal are positive (eq. (29)-(31); the printed closed forms
are garbled in the extracted text, so they are not retyped here: the eigenvalues are computed).

**How they are computed, on vsp's own law.** The 2 1/2 D law of ``paper:hybrid-calibration-exact``, ``-coarse`` and
``-bad`` (and the same scene with d^\\* = 2 d\\*, ``-rough-depth``) is evaluated at camera poses displaced from the
desired one by small screws delta (the target projected with the true intrinsics, measured with the controller's, as
in ideal mode); the command v(delta) gives A = dv/d(delta) at delta = 0 by central differences (h = 10^-6). Near the
goal the camera moves by d(delta)/dt = v, so the linearized closed loop is d(delta)/dt = A delta, and the eigenvalues
of Q are those of -A / lambda (similar matrices: Q = L L^-1 and L^-1 L). Theorem 1: every Re(eig) > 0.

**Next to the runs.** Each scenario is run (ideal features) to convergence; near the goal the error decays as
exp(-lambda mu_min t) with mu_min the smallest Re(eig) (the slowest mode; the sampled loop: a factor 1 - lambda mu dt
per frame). The decay rate of the camera's distance to the goal, fitted over the run's tail, is compared with
lambda mu_min.

The law is primed first with one command at the scenario's start, as a run does it: the 2 1/2 D laws keep the plane
normal n\\* of the best-observed frame (n\\* is not observable from the homography near the goal); a fresh law at the
goal would take its normal from the tiny displacement itself. Then the linearity of v(delta) is tested on 20 random
screws of norm 10^-5 (|v(delta) - A delta| / |A delta|).

Scenarios: ``paper:hybrid-calibration-exact``, ``paper:hybrid-calibration-coarse``, ``paper:hybrid-calibration-bad``,
``paper:hybrid-calibration-rough-depth``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.runner import teach_goal
from vsp.control.base import ControlLaw, Goal
from vsp.control.registry import make_law
from vsp.features.homography import HomographyDecomposition
from vsp.features.observation import Observation
from vsp.features.points import project_points
from vsp.geometry import exp_se3, inverse, log_se3
from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, trace_run
from vsp.scenario import Scenario

__all__ = ["SUMMARY_SECTION", "closed_loop_jacobian", "reproduce"]

Array = NDArray[np.float64]

SEEDS = "[003]"
CLAIM = (
    "Theorem 1: 2 1/2 D is locally asymptotically stable under calibration errors iff the eigenvalues of "
    "Q = L L^-1 at the goal are positive; computed for the coarse and bad calibrations, next to the runs."
)
NUMBER = 15
SLUG = "local-stability"
TITLE = "Malis Theorem 1: the eigenvalues of L L^-1 under calibration errors, next to the runs"
CASES = ("exact", "coarse", "bad", "rough-depth")


def primed_law(scenario: Scenario) -> tuple[ControlLaw, Goal]:
    """The scenario's law, after one command at its initial pose (as in a run: the 2 1/2 D laws keep the plane
    normal n* from the best-observed frame, the start, since n* is not observable from the homography near the goal).
    """
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    command_at(scenario, law, goal, scenario.pose.initial.cMo)
    return law, goal


def command_at(scenario: Scenario, law: ControlLaw, goal: Goal, cMo: Array) -> Array:
    """The velocity screw ``law`` commands with the target at ``cMo`` (ideal features: projected with the true
    intrinsics, measured with the controller's)."""
    xy, Z = project_points(cMo, goal.target.points)
    if np.any(Z <= 0.0):
        raise ValueError(f"{scenario.name}: a target point is behind the camera")
    uv = scenario.camera.intrinsics.to_pixels(xy)
    obs = Observation(np.arange(len(uv), dtype=np.int64), uv, goal.intrinsics, goal.target, cMo_true=cMo)
    cmd = law.compute(obs, 0.0)
    if cmd.status != "ok":
        raise ValueError(f"{scenario.name}: the law refused to move ({cmd.status})")
    return np.asarray(cmd.velocity, dtype=float)


def closed_loop_jacobian(scenario: Scenario, h: float = 1e-6) -> Array:
    """A = dv/d(delta) at the desired pose, delta the camera displacement (twist, camera frame), central differences
    on the primed law (:func:`primed_law`)."""
    law, goal = primed_law(scenario)
    cdMo = scenario.pose.desired.cMo
    A = np.empty((6, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        plus = command_at(scenario, law, goal, inverse(exp_se3(d, 1.0)) @ cdMo)
        minus = command_at(scenario, law, goal, inverse(exp_se3(-d, 1.0)) @ cdMo)
        A[:, i] = (plus - minus) / (2 * h)
    return A


def linearity_defect(scenario: Scenario, A: Array, count: int = 20, size: float = 1e-5, seed: int = 0) -> float:
    """Largest |v(delta) - A delta| / |A delta| over ``count`` seeded random screws of norm ``size`` (0 when the
    command is differentiable at the goal and A is its Jacobian)."""
    law, goal = primed_law(scenario)
    cdMo = scenario.pose.desired.cMo
    rng = np.random.default_rng([seed, 15])
    worst = 0.0
    for _ in range(count):
        d = rng.normal(size=6)
        d *= size / np.linalg.norm(d)
        v = command_at(scenario, law, goal, inverse(exp_se3(d, 1.0)) @ cdMo)
        worst = max(worst, float(np.linalg.norm(v - A @ d) / np.linalg.norm(A @ d)))
    return worst


def decay_rate(run_cMo: Array, cdMo: Array, dt: float, lo: float = 1e-6, hi: float = 1e-3) -> float:
    """Decay rate (1/s) of |log(cdMo cMo^-1)| fitted (log-linear least squares) where it lies in [lo, hi] of its
    initial value; NaN with fewer than 10 samples there."""
    d = np.array([float(np.linalg.norm(log_se3(cdMo @ inverse(c)))) for c in run_cMo])
    rel = d / d[0]
    k = np.nonzero((rel > lo) & (rel < hi))[0]
    if len(k) < 10:
        return math.nan
    slope = np.polyfit(k * dt, np.log(d[k]), 1)[0]
    return float(-slope)


def r_additivity_defect(scenario: Scenario, count: int = 10, size: float = 1e-5, seed: int = 0) -> float:
    """Largest |f(d1) + f(d2) - f(d1 + d2)| / max |f| over ``count`` seeded pairs of random screws of norm ``size``,
    f(d) = det(H^) - 1 the controller's d/d* - 1 after the camera moved by d from the goal (0 when f is linear)."""
    true, ctrl = scenario.camera.intrinsics, scenario.camera.intrinsics.scaled(scenario.errors.intrinsics_factor)
    cdMo, pts = scenario.pose.desired.cMo, scenario.target.model.points
    p_star = true.to_pixels(project_points(cdMo, pts)[0])

    def f(d: Array) -> float:
        p = true.to_pixels(project_points(inverse(exp_se3(d, 1.0)) @ cdMo, pts)[0])
        return HomographyDecomposition.from_pixels(p_star, p, ctrl).r - 1.0

    rng = np.random.default_rng([seed, 151])
    worst = 0.0
    for _ in range(count):
        d1, d2 = (size * u / np.linalg.norm(u) for u in rng.normal(size=(2, 6)))
        a, b, c = f(d1), f(d2), f(d1 + d2)
        worst = max(worst, abs(a + b - c) / max(abs(a), abs(b), abs(c)))
    return worst


@dataclass(frozen=True)
class Case:
    """One calibration: the eigenvalues of Q at the goal and its run."""

    name: str
    factors: str
    eigenvalues: NDArray[np.complex128]
    status: str
    iterations: int
    measured_rate: float
    predicted_rate: float
    linearity_defect: float
    r_defect: float


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Eigenvalues and runs of the four calibrations (the eigenvalues with ideal features; the runs in ``mode``
    are not repeated rendered: the fit needs the error far below the detector's noise). ``quick`` changes nothing."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:hybrid-calibration-{c}" for c in CASES])
    cases: dict[str, Case] = {}
    for c in CASES:
        s = paper_scenario(f"hybrid-calibration-{c}", "ideal")
        A = closed_loop_jacobian(s)
        eig = np.asarray(np.linalg.eigvals(-A / s.gain), dtype=np.complex128)
        eig = eig[np.argsort(eig.real)]
        run = trace_run(s.replace(tolerance_px=1e-6, max_iterations=4000), label=c)
        rate = decay_rate(run.cMo, s.pose.desired.cMo, s.dt)
        mu = float(eig.real.min())
        predicted = -math.log(1.0 - s.gain * mu * s.dt) / s.dt  # the sampled loop's rate of the slowest mode
        f = s.errors.intrinsics_factor
        cases[c] = Case(c, f"({', '.join(f'{x:g}' for x in f)}), d^*/d* {s.errors.depth_factor:g}", eig,
                        run.summary.status, run.summary.iterations, rate, predicted, linearity_defect(s, A),
                        r_additivity_defect(s))
    res.data["cases"] = cases
    for c, k in cases.items():
        res.add(f"{c}_factors", f"{c}: controller's (px, py, u0, v0) / true, d^*/d*", k.factors)
        res.add(f"{c}_eigenvalues", f"{c}: eigenvalues of Q = L L^-1 at the goal",
                ", ".join(_fmt(z) for z in k.eigenvalues), paper="all > 0 (Theorem 1)")
        res.add(f"{c}_min_eig", f"{c}: smallest Re(eigenvalue)", float(k.eigenvalues.real.min()), "", "> 0")
        res.add(f"{c}_status", f"{c}: the run (ideal, to 1e-6 px)", f"{k.status} after {k.iterations} iterations")
        res.add(f"{c}_rate", f"{c}: decay rate of the distance to the goal over the run's tail / lambda mu_min "
                "(sampled)", f"{k.measured_rate:.4g} / {k.predicted_rate:.4g} 1/s")
        res.add(f"{c}_linearity", f"{c}: |v(delta) - A delta| / |A delta| over 20 random screws of 1e-5",
                k.linearity_defect, "", "0 (a differentiable closed loop)")
        res.add(f"{c}_r_additivity", f"{c}: r^ - 1 = det(H^) - 1 near the goal, |f(d1) + f(d2) - f(d1 + d2)| / max|f|",
                k.r_defect, "", "0 if linear")
    exact = cases["exact"]
    res.check("exact calibration: Q = I at the goal (every eigenvalue 1 within 1e-6)",
              bool(np.allclose(exact.eigenvalues, 1.0, atol=1e-6)), ", ".join(_fmt(z) for z in exact.eigenvalues))
    res.check("Theorem 1's condition holds for every calibration (all Re(eig) > 0) and every run converges",
              all(k.eigenvalues.real.min() > 0 and k.status == "converged" for k in cases.values()),
              ", ".join(f"{c}: {k.eigenvalues.real.min():.3g}, {k.status}" for c, k in cases.items()))
    res.check("the coarse and bad calibrations change the eigenvalues (some more than 5 % from 1)",
              all(np.abs(cases[c].eigenvalues - 1.0).max() > 0.05 for c in ("coarse", "bad")), "")
    res.check("each run's final decay rate is lambda mu_min of its eigenvalues (within 5 %)",
              all(abs(k.measured_rate / k.predicted_rate - 1.0) < 0.05 for k in cases.values()),
              ", ".join(f"{c}: {k.measured_rate / k.predicted_rate:.3f}" for c, k in cases.items()))
    res.check("Theorem 1's linearization exists: the command is linear in the displacement near the goal (1 %)",
              all(k.linearity_defect < 0.01 for k in cases.values()),
              ", ".join(f"{c}: {k.linearity_defect:.2g}" for c, k in cases.items()))
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(res, "Theorem 1: locally stable iff the eigenvalues of L L^-1 at the goal are positive",
                "; ".join(f"{c}: min Re {k.eigenvalues.real.min():.3g}, {k.status}" for c, k in cases.items()),
                f"{n_ok}/{len(res.checks)} checks; the tail decay of every run matches lambda mu_min; under "
                "calibration errors vsp's law is not differentiable at the goal",
                "reproduced" if res.holds else ("partly" if n_ok else "not reproduced"))
    bad, co = cases["bad"], cases["coarse"]
    res.notes.append(
        f"The eigenvalues come from vsp's law itself (finite differences of the command around the goal), not from "
        f"the seed's closed forms. d^* = 2 d* alone multiplies the three translational eigenvalues by d^*/d* = 2 "
        f"and leaves the rotational ones at 1 (the slowest mode, hence the decay, unchanged); the coarse calibration "
        f"spreads them over {co.eigenvalues.real.min():.3g} - {co.eigenvalues.real.max():.3g}, the bad one over "
        f"{bad.eigenvalues.real.min():.3g} - {bad.eigenvalues.real.max():.3g}. Each run's slowest mode decays at the "
        "rate these predict (the fit over the tail where the distance to the goal is 1e-6 to 1e-3 of its start). "
        "Theorem 1 is an iff, but none of the four calibrations gives a non-positive eigenvalue: only the 'if' side "
        "is exercised.")
    res.notes.append(
        f"Under calibration errors the command is odd in the displacement but not linear ({co.linearity_defect:.1%} "
        f"coarse, {bad.linearity_defect:.1%} bad, against {cases['exact'].linearity_defect:.0e} exact): the "
        "closed loop is not differentiable at the goal, so the linearization Theorem 1 rests on does not exist there "
        "and A is a matrix of directional derivatives along the six axes. One cause, checked numerically (r^ - 1 is "
        f"not additive in the displacement: {bad.r_defect:.2g} of its size, bad; {cases['exact'].r_defect:.1g} "
        "exact), is the normalization of the "
        "estimated homography (middle singular value 1, which makes det H = d/d*): at the goal H^ = I, and the "
        "middle singular value of I + eps M moves with the middle eigenvalue of (M + M^T)/2, a non-linear function "
        "of M. A Euclidean H keeps sigma_2 = 1 exactly; dA H dA^-1 does not (the same cause as claim 14's r^ != r). "
        "The 2 1/2 D law reads log(Z/Z*) from that r^, hence the kink.")
    if mode != "ideal":
        res.notes.append("The eigenvalues and the runs are computed with ideal features in both modes.")
    return res


def _fmt(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.4g}" if abs(z.imag) < 1e-9 else f"{z.real:.4g}{z.imag:+.3g}i"
