"""Claim 2 (seeds 001 Section 2.2 and 000 Section 2.2): a local minimum of IBVS with L(s(t), Z(t)), 4 coplanar points.

How the start is found (numerically, reproducibly):

1. **Equilibria.** The law v = -lambda L^+ (s - s*) stops where ``L^+ (s - s*) = 0`` with s != s* (seed 001,
   eq. (7)); for 4 points L is 8 x 6 of rank 6, so this is ``L^T (s - s*) = 0``: 6 equations in the 6 pose
   parameters. :func:`find_equilibria` solves them by Levenberg-Marquardt on the camera twist from seeded random
   camera poses looking at the target (every point in front of the camera and inside the image), and keeps the
   distinct solutions with s != s*.
2. **Stability.** Near an equilibrium the closed loop is ``d(delta)/dt = -lambda J delta`` with J the Jacobian of
   ``L^+ (s - s*)`` with respect to the camera displacement delta (finite differences); the equilibrium is a local
   minimum (attracting) when every eigenvalue of J has a positive real part. At an equilibrium J = L^+ L + (dL^+)
   e = I + O(|e|): an equilibrium with a small residual image error is always stable.
3. **A start.** Seeded random starts (camera 2-4 m from the target, any side) are run with both laws in ideal mode
   (:func:`vsp.atlas.runner.run_ideal`, the atlas's local-minimum classifier); the first start from which L(s(t))
   ends at the stable equilibrium and L(s*) converges is the shipped one.

For a planar target the small-residual equilibria sit at the mirror image of the desired pose through the plane
normal (the two-fold pose ambiguity of a planar target under weak perspective): seen obliquely (45 deg) from
2.5 m, the 16 cm square looks nearly the same from both sides, within a pixel.

Scenarios: ``paper:local-minimum-ibvs-current``, ``paper:local-minimum-ibvs-desired`` (same start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.outcome import CONVERGED, LOCAL_MINIMUM
from vsp.atlas.runner import run_ideal, teach_goal
from vsp.control.base import damped_pinv
from vsp.features.points import point_interaction_matrix, project_points
from vsp.geometry import exp_se3, inverse, pose_error, thetau_from_rotation
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, record_run
from vsp.scenario import PoseSpec, Scenario

Array = NDArray[np.float64]

SEEDS = "[001, 000]"
CLAIM = (
    "A local minimum of IBVS with L(s(t)) for a planar target of 4 points: the camera stops (velocity -> "
    "0) with a residual image error of about a pixel and a final pose far from the desired one, while "
    "L(s*) from the same initial pose reaches the global minimum. "
)
NUMBER = 2
SLUG = "local-minimum"
TITLE = "A local minimum of IBVS with L(s(t)), 4 coplanar points"
SCENARIOS = ("local-minimum-ibvs-current", "local-minimum-ibvs-desired")
SEARCH_SEED = 1


@dataclass(frozen=True)
class Equilibrium:
    """A pose where IBVS with L(s(t), Z(t)) commands zero velocity.

    Attributes
    ----------
    cMo:
        The pose of the target in the camera.
    residual_px:
        Largest |s - s*| over the 8 coordinates there (pixels).
    residual_rms_px:
        RMS of s - s* (pixels).
    translation_error_m, rotation_error_deg:
        Distance to the desired camera pose.
    eigenvalues:
        Of J = d(L^+ (s - s*))/d(delta).
    law_residual:
        |L^+ (s - s*)| reached by the solver (normalized units).
    """

    cMo: Array
    residual_px: float
    residual_rms_px: float
    translation_error_m: float
    rotation_error_deg: float
    eigenvalues: NDArray[np.complexfloating] | NDArray[np.floating]
    law_residual: float

    @property
    def stable(self) -> bool:
        """Attracting: every eigenvalue of J has a positive real part."""
        return bool(np.all(self.eigenvalues.real > 0.0))


class _Geometry:
    """The IBVS L(s(t), Z(t)) vector field of a scenario in ideal conditions (true depths, true intrinsics)."""

    def __init__(self, scenario: Scenario) -> None:
        self.points = scenario.target.model.points
        self.camera = scenario.camera.intrinsics
        self.cdMo = scenario.pose.desired.cMo
        self.xy_star, self.Z_star = project_points(self.cdMo, self.points)
        self.min_depth = 0.1 * float(self.Z_star.min())

    def visible(self, cMo: Array) -> bool:
        xy, Z = project_points(cMo, self.points)
        if float(Z.min()) <= self.min_depth:
            return False
        return self.camera.border_margin(self.camera.to_pixels(xy)) >= 0.0

    def error(self, cMo: Array) -> Array:
        xy, _ = project_points(cMo, self.points)
        return (xy - self.xy_star).reshape(-1)

    def law(self, cMo: Array) -> Array:
        """L(s, Z)^+ (s - s*) at ``cMo`` (what the law multiplies by -lambda)."""
        xy, Z = project_points(cMo, self.points)
        L = point_interaction_matrix(xy, Z)
        pinv, _ = damped_pinv(L)
        return pinv @ (xy - self.xy_star).reshape(-1)

    def jacobian(self, cMo: Array, h: float = 1e-6) -> Array:
        """d(law)/d(delta), delta the camera displacement (twist, camera frame), by forward differences."""
        r0 = self.law(cMo)
        J = np.empty((6, 6))
        for i in range(6):
            d = np.zeros(6)
            d[i] = h
            J[:, i] = (self.law(displace(cMo, d)) - r0) / h
        return J


def displace(cMo: Array, twist: Array) -> Array:
    """The target pose after the camera moved by ``twist`` (as the simulated robot moves it)."""
    return inverse(exp_se3(twist, 1.0)) @ cMo


def look_at(camera_o: Array, aim_o: Array, roll_rad: float) -> Array:
    """cMo of a camera at ``camera_o`` (target frame) whose optical axis passes through ``aim_o``, rolled."""
    z = np.asarray(aim_o, dtype=float) - np.asarray(camera_o, dtype=float)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    oRc = np.column_stack([x, y, z]) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    oMc = np.eye(4)
    oMc[:3, :3], oMc[:3, 3] = oRc, camera_o
    return inverse(oMc)


def random_view(rng: np.random.Generator, distance_m: tuple[float, float], max_elevation_deg: float) -> Array:
    """A camera looking at (about) the target centre from a random direction within ``max_elevation_deg`` of the
    target's normal (on the side the target faces), at a random distance, with a random roll."""
    d = rng.uniform(*distance_m)
    elevation = math.radians(rng.uniform(0.0, max_elevation_deg))
    azimuth = rng.uniform(-math.pi, math.pi)
    position = d * np.array([math.sin(elevation) * math.cos(azimuth), math.sin(elevation) * math.sin(azimuth),
                             -math.cos(elevation)])
    aim = rng.normal(0.0, 0.03, 3) * (1.0, 1.0, 0.0)
    return look_at(position, aim, rng.uniform(-math.pi, math.pi))


def _solve(geo: _Geometry, cMo: Array, iterations: int = 80) -> tuple[Array, float]:
    """Levenberg-Marquardt on ``law(cMo) = 0`` over the camera twist, staying where every point is visible."""
    damping = 1e-3
    r = geo.law(cMo)
    cost = float(r @ r)
    for _ in range(iterations):
        if cost < 1e-26 or damping > 1e8:
            break
        J = geo.jacobian(cMo)
        step = np.asarray(-np.linalg.solve(J.T @ J + damping * np.eye(6), J.T @ r), dtype=np.float64)
        trial = displace(cMo, step)
        if not geo.visible(trial):
            damping *= 10.0
            continue
        r_trial = geo.law(trial)
        c_trial = float(r_trial @ r_trial)
        if c_trial < cost:
            cMo, r, cost = trial, r_trial, c_trial
            damping = max(damping / 3.0, 1e-9)
        else:
            damping *= 5.0
    return cMo, math.sqrt(cost)


def find_equilibria(
    scenario: Scenario, starts: int = 40, seed: int = SEARCH_SEED, distance_m: tuple[float, float] = (0.5, 4.0),
) -> list[Equilibrium]:
    """The distinct equilibria of IBVS L(s(t), Z(t)) with s != s* found from ``starts`` seeded random views.

    Each is solved to |L^+ (s - s*)| < 1e-10; solutions with every |s - s*| below 1e-3 px (the global minimum) are
    dropped, the others deduplicated (1 mm, 0.1 deg). Sorted by residual image error.
    """
    geo = _Geometry(scenario)
    rng = np.random.default_rng([seed, 2])
    px = scenario.camera.px
    found: list[Equilibrium] = []
    tried = 0
    while tried < starts:
        start = random_view(rng, distance_m, 80.0)
        if not geo.visible(start):
            continue
        tried += 1
        cMo, law_residual = _solve(geo, start)
        if law_residual > 1e-10:
            continue
        e_px = geo.error(cMo) * px
        if float(np.abs(e_px).max()) < 1e-3:
            continue
        t_err, r_err = pose_error(cMo, geo.cdMo)
        if any(abs(q.translation_error_m - t_err) < 1e-3 and abs(q.rotation_error_deg - r_err) < 0.1 and
               pose_error(cMo, q.cMo)[0] < 1e-3 for q in found):
            continue
        found.append(Equilibrium(cMo, float(np.abs(e_px).max()), float(np.sqrt(np.mean(e_px ** 2))), t_err, r_err,
                                 np.linalg.eigvals(geo.jacobian(cMo)), law_residual))
    return sorted(found, key=lambda q: q.residual_px)


@dataclass(frozen=True)
class StartSearch:
    """The seeded search for a start.

    Attributes
    ----------
    start:
        The first start from which L(s(t)) reaches the equilibrium and L(s*) converges (None if none).
    tried:
        Starts run.
    to_equilibrium:
        Of those, how many ended (L(s(t))) in a local minimum at the equilibrium.
    both:
        How many also converged with L(s*).
    """

    start: PoseSpec | None
    tried: int
    to_equilibrium: int
    both: int


def spec_of(cMo: Array) -> PoseSpec:
    """A scenario pose (translation m, theta-u deg) for ``cMo``."""
    tu = np.degrees(thetau_from_rotation(cMo[:3, :3]))
    return PoseSpec(t=tuple(float(v) for v in cMo[:3, 3]), tu_deg=tuple(float(v) for v in tu))  # type: ignore[arg-type]


def _near(cMo: Array, other: Array, t_tol: float = 0.01, r_tol: float = 1.0) -> bool:
    t, r = pose_error(cMo, other)
    return t < t_tol and r < r_tol


def find_start(
    current: Scenario, desired: Scenario, equilibrium: Equilibrium, starts: int = 40, seed: int = SEARCH_SEED,
    stop_at_first: bool = True,
) -> StartSearch:
    """Seeded random starts (camera 2-4 m away, within 80 deg of the normal) run with both laws (ideal features);
    the first from which ``current`` ends in a local minimum at ``equilibrium`` and ``desired`` converges."""
    geo = _Geometry(current)
    rng = np.random.default_rng([seed, 3])
    goal_current, goal_desired = teach_goal(current), teach_goal(desired)
    first: PoseSpec | None = None
    tried = reached = both = 0
    while tried < starts:
        spec = spec_of(random_view(rng, (2.0, 4.0), 80.0))
        cMo = spec.cMo  # as a scenario file rebuilds it
        if not geo.visible(cMo):
            continue
        tried += 1
        outcome, t_err, r_err = _run_to_end(current, goal_current, spec)
        # at the equilibrium: the same distance and rotation from the desired camera (1 cm, 1 deg)
        if outcome != LOCAL_MINIMUM or abs(t_err - equilibrium.translation_error_m) > 0.01 or \
                abs(r_err - equilibrium.rotation_error_deg) > 1.0:
            continue
        reached += 1
        if _run_to_end(desired, goal_desired, spec)[0] != CONVERGED:
            continue
        both += 1
        if first is None:
            first = spec
            if stop_at_first:
                break
    return StartSearch(first, tried, reached, both)


def _run_to_end(scenario: Scenario, goal: object, spec: PoseSpec) -> tuple[str, float, float]:
    """Outcome and final pose error (m, deg) of an ideal run from ``spec`` (the atlas's lean runner and
    classifier)."""
    import dataclasses

    from vsp.scenario import PoseSection

    s = dataclasses.replace(scenario, pose=PoseSection(initial=spec, desired=scenario.pose.desired))
    end = run_ideal(s, goal, spec.cMo)  # type: ignore[arg-type]
    return end.outcome, end.final_translation_error_m, end.final_rotation_error_deg


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Search the equilibria and the start (ideal features), then run the shipped scenarios in ``mode``.

    ``quick``: fewer random starts for the equilibrium search (the start search stops at its first hit anyway).
    """
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{n}" for n in SCENARIOS])
    current = paper_scenario(SCENARIOS[0], "ideal")
    desired = paper_scenario(SCENARIOS[1], "ideal")
    eqs = find_equilibria(current, starts=12 if quick else 40)
    stable = [q for q in eqs if q.stable and q.translation_error_m > 0.1]
    res.data["equilibria"] = eqs
    res.add("equilibria_found", "equilibria with s != s* found (in view)", len(eqs))
    res.add("equilibria_stable", "of which stable (all eigenvalues of J with Re > 0)", len(stable))
    chosen = stable[0] if stable else None
    if chosen is not None:
        res.data["equilibrium"] = chosen
        res.add("equilibrium_residual_px", "stable equilibrium: largest residual |s - s*|", chosen.residual_px, "px",
                "about 1 px on each coordinate")
        res.add("equilibrium_residual_rms_px", "stable equilibrium: RMS residual", chosen.residual_rms_px, "px")
        res.add("equilibrium_translation_m", "stable equilibrium: distance to the desired camera",
                chosen.translation_error_m, "m", "far from the desired pose")
        res.add("equilibrium_rotation_deg", "stable equilibrium: rotation from the desired camera",
                chosen.rotation_error_deg, "deg")
        res.add("equilibrium_min_eigenvalue", "stable equilibrium: smallest Re(eigenvalue) of J",
                float(chosen.eigenvalues.real.min()), "")
        search = find_start(current, desired, chosen, starts=40, stop_at_first=quick)
        res.data["search"] = search
        res.add("start_search_tried", "start search: random starts run", search.tried)
        res.add("start_search_reached", "start search: L(s(t)) ended at the equilibrium", search.to_equilibrium)
        res.add("start_search_both", "start search: ... and L(s*) converged from the same start", search.both)
        shipped = current.pose.initial
        matches = search.start is not None and _near(search.start.cMo, shipped.cMo, 1e-6, 1e-4)
        res.add("start_matches_shipped", "the search's start is the shipped scenarios' start",
                "yes" if matches else "no")
        res.check("the shipped start is the one the seeded search finds", matches)
    res.check("a stable equilibrium with s != s* exists far from the desired pose", chosen is not None,
              f"{len(eqs)} equilibria, {len(stable)} stable")
    runs = {n: record_run(paper_scenario(n, mode), label=n.replace("local-minimum-", "")) for n in SCENARIOS}
    res.data["runs"] = runs
    cur, des = runs[SCENARIOS[0]], runs[SCENARIOS[1]]
    px = current.camera.px
    e_end = cur.rec.feature_error_px[-1]
    v_end = float(np.linalg.norm(cur.rec.velocity[-1]))
    v_start = float(np.linalg.norm(cur.rec.velocity[0]))
    t_err, r_err = cur.summary.final_translation_error_m, cur.summary.final_rotation_error_deg
    res.add("current_status", "L(s(t)): how the run ends", cur.summary.status)
    res.add("current_final_velocity", "L(s(t)): final |v| (m/s and rad/s together)", v_end, "", "0")
    res.add("current_velocity_ratio", "L(s(t)): final |v| / initial |v|", v_end / v_start if v_start else math.nan)
    res.add("current_residual_px", "L(s(t)): final largest |s - s*|", float(np.nanmax(np.abs(e_end))), "px",
            "about 1 px")
    res.add("current_final_translation_m", "L(s(t)): final distance to the desired camera", t_err, "m",
            "far away")
    res.add("current_final_rotation_deg", "L(s(t)): final rotation from the desired camera", r_err, "deg")
    classified = run_ideal(current, teach_goal(current), current.pose.initial.cMo).outcome
    res.add("current_atlas_outcome", "L(s(t)): the atlas classifier's outcome (ideal)", classified)
    res.add("desired_status", "L(s*): how the run ends", des.summary.status, "", "global minimum reached")
    res.add("desired_iterations", "L(s*): iterations", des.summary.iterations)
    res.add("desired_final_translation_mm", "L(s*): final distance to the desired camera",
            1e3 * des.summary.final_translation_error_m, "mm")
    res.add("desired_min_margin_px", "L(s*): smallest distance of a point to the image border",
            des.summary.min_border_margin_px, "px")
    at_eq = chosen is not None and _near(cur.cMo[-1], chosen.cMo, 0.05, 2.0)
    res.check("L(s(t)): the camera stops (final |v| below 1% of the initial one) with the image error not zero",
              v_end < 0.01 * v_start and float(np.nanmax(np.abs(e_end))) > 5 * current.tolerance_px,
              f"|v| {v_end:.2g}, residual {np.nanmax(np.abs(e_end)):.3g} px")
    res.check("L(s(t)): the residual is about a pixel (0.3-3 px) and the final pose is far off (> 0.5 m)",
              0.3 < float(np.nanmax(np.abs(e_end))) < 3.0 and t_err > 0.5,
              f"{np.nanmax(np.abs(e_end)):.3g} px, {t_err:.3g} m, {r_err:.3g} deg")
    res.check("L(s(t)): it stops at the equilibrium the search found (within 5 cm, 2 deg)", at_eq)
    res.check("L(s*) from the same start reaches the global minimum", des.summary.status == "converged" and
              des.summary.final_translation_error_m < 0.01, f"{des.summary.status}")
    del px
    if chosen is not None and mode == "ideal":
        res.notes.append(
            f"The equilibrium search (Levenberg-Marquardt on L^+ (s - s*) = 0 from {12 if quick else 40} seeded "
            f"views, `find_equilibria`) found {len(eqs)} equilibrium(s) with every point in view; the stable one "
            f"(smallest Re(eigenvalue) of J {chosen.eigenvalues.real.min():.3g}, J = I + O(|e|) as expected for a "
            "small residual) is the desired camera's mirror image through the target's normal: "
            f"{chosen.rotation_error_deg:.3g} deg and {chosen.translation_error_m:.3g} m away, with a residual of "
            f"{chosen.residual_px:.2g} px at most ({chosen.residual_rms_px:.2g} px RMS) - seed 001's "
            "'approximately one "
            f"pixel on each X and Y coordinate'.")
        s = res.data.get("search")
        if s is not None:
            res.notes.append(
                f"Start search (`find_start`, seeded views 2-4 m from the target, within 80 deg of its normal): of "
                f"{s.tried} starts, L(s(t)) ended at this equilibrium from {s.to_equilibrium}, and L(s*) converged "
                f"from {s.both} of those; the first such start is the shipped one. The start is nearly fronto-parallel "
                "(2 m away): the straight image paths of L(s(t)) lead to the wrong one of the two poses that a small, "
                "obliquely seen square cannot tell apart.")
    res.verdict_from_checks("IBVS L(s(t)) with 4 coplanar points has a local minimum: the camera stops with about a "
                            "pixel of residual, far from the desired pose", "a stable equilibrium", "L(s(t)):")
    res.verdict_from_checks("L(s*) from the same start reaches the global minimum", "L(s*)")
    if figures is not None:
        from vsp.reproduce import plots

        name = f"claim2-{SLUG}{'' if mode == 'ideal' else '-' + mode}.png"
        res.figures.append(plots.local_minimum(runs, chosen, figures / name))
    return res
