"""Claim 11 (seed 001 Section 2.1): below 180 deg about the optical axis, IBVS with L(s(t)) nears the singularity
and comes back.

Seed 001: "the reaching of the singularity can be avoided if the camera rotation is less important. However, the
coupling between translational and rotational camera motion implies a really unsatisfactory camera trajectory, by
the nearing (and then the moving away) of the singularity". The issue puts a number on it: the retreat distance as a
function of the rotation angle alpha about the optical axis, 150-179 deg.

**Derivation (continuous time).** Four coplanar points forming a square centred on the optical axis, fronto-parallel
at depth Z\\*, desired view rotated by alpha. Written as complex numbers the error of each point is
e_i = (e^{i alpha} - 1) s\\*_i: a radial and a tangential component, both in the range of L(s, Z) (the columns of
v_z and w_z), so with L(s(t)) the image moves on straight lines, s(t) = s\\* + k e(0) with k = exp(-lambda t), i.e.
s_i(t) = (1 - k + k e^{i alpha}) s\\*_i. Every image radius scales by |1 - k + k e^{i alpha}|, whose minimum over
k in [0, 1] is at k = 1/2 and equals cos(alpha / 2). The target stays fronto-parallel (no w_x, w_y by symmetry),
so its depth is inversely proportional to the image radius: the largest distance is
**Z_max = Z\\* / cos(alpha / 2)** (2.0 m at 150 deg, 5.7 m at 170 deg, 57 m at 179 deg, infinite at 180 deg),
reached at t = ln 2 / lambda whatever alpha. There the image turns fastest: the phase of 1 - k + k e^{i alpha}
changes by 2 tan(alpha/2) per unit k, so the peak rotation rate is |w_z| = lambda tan(alpha/2).

**Runs.** ``paper:below180-ibvs-current`` (170 deg) and the same scene with alpha swept over 150-179 deg, the
safety bounds lifted (target distance 10^9 m, condition number 10^12) so that only the law decides; once at the
shipped 30 Hz (lambda dt = 1/60) and once at 300 Hz, where the sampled loop should approach the continuous-time
formula.

Scenarios: ``paper:below180-ibvs-current`` (its angle swept).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import TracedRun, paper_scenario, record_run, trace_run
from vsp.scenario import PoseSection, PoseSpec, Scenario

__all__ = ["SUMMARY_SECTION", "predicted_retreat_m", "reproduce"]

SEEDS = "[001]"
CLAIM = (
    "Below 180 deg about the optical axis, IBVS with L(s(t)) avoids the singularity but nears it and comes back: "
    "the camera retreats (several metres at 170 deg) and then converges. The retreat distance as a function of the "
    "angle, 150-179 deg."
)
NUMBER = 11
SLUG = "below180"
TITLE = "Below 180 deg: the retreat of IBVS L(s(t)) against the rotation angle"
SCENARIO = "below180-ibvs-current"
ANGLES_DEG = (150.0, 155.0, 160.0, 165.0, 170.0, 172.0, 174.0, 175.0, 176.0, 177.0, 178.0, 179.0)
QUICK_ANGLES_DEG = (150.0, 170.0, 175.0)
FINE_RATE_HZ = 300.0


def predicted_retreat_m(z_star_m: float, angle_deg: float) -> float:
    """Largest target distance of continuous-time IBVS L(s(t)) for a rotation of ``angle_deg`` about the optical
    axis (centred fronto-parallel square at ``z_star_m``): Z* / cos(alpha / 2); inf at 180 deg."""
    c = math.cos(math.radians(angle_deg) / 2.0)
    return math.inf if c <= 1e-15 else z_star_m / c


def at_angle(base: Scenario, angle_deg: float, rate_hz: float | None = None) -> Scenario:
    """``base`` with the initial pose rotated by ``angle_deg`` about the optical axis from the desired one, the
    safety bounds lifted, and the camera rate (and iterations, in proportion) changed to ``rate_hz``."""
    desired = base.pose.desired
    initial = PoseSpec(t=desired.t, tu_deg=(0.0, 0.0, float(angle_deg)))
    changes: dict[str, object] = {
        "pose": PoseSection(initial=initial, desired=desired),
        "safety": dataclasses.replace(base.safety, max_target_distance_m=1e9, max_condition_number=1e12),
    }
    if rate_hz is not None and rate_hz != base.camera.rate_hz:
        changes["camera"] = dataclasses.replace(base.camera, rate_hz=rate_hz)
        changes["max_iterations"] = int(math.ceil(base.max_iterations * rate_hz / base.camera.rate_hz))
    return base.replace(**changes)


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One angle of the sweep: how the run ended and how far the camera went."""

    angle_deg: float
    rate_hz: float
    status: str
    iterations: int
    max_distance_m: float
    final_distance_m: float
    condition_max: float
    predicted_m: float
    peak_wz: float

    @property
    def ratio(self) -> float:
        """Measured over predicted largest distance."""
        return self.max_distance_m / self.predicted_m


def target_distances(cMo: np.ndarray, scenario: Scenario) -> np.ndarray:
    """(n,) distance from the camera to the target's centroid for each pose ``cMo`` (n, 4, 4), m."""
    c = scenario.target.model.centroid
    return np.linalg.norm(cMo[:, :3, :3] @ c + cMo[:, :3, 3], axis=1)


def sweep_point(base: Scenario, angle_deg: float, rate_hz: float) -> SweepPoint:
    """Run ``base`` at ``angle_deg`` and ``rate_hz`` (ideal features, safety lifted) and measure the retreat."""
    s = at_angle(base, angle_deg, rate_hz)
    run: TracedRun = trace_run(s, label=f"{angle_deg:g} deg, {rate_hz:g} Hz")
    d = target_distances(run.cMo, base)
    z_star = float(np.linalg.norm(base.pose.desired.cMo[:3, 3]))
    cond = run.summary.condition_number_max
    wz = float(np.abs(run.velocity[:, 5]).max()) if len(run.velocity) else math.nan
    return SweepPoint(float(angle_deg), float(rate_hz), run.summary.status, run.summary.iterations, float(d.max()),
                      float(d[-1]), math.nan if cond is None else float(cond), predicted_retreat_m(z_star, angle_deg),
                      wz)


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Run the shipped 170 deg scenario in ``mode`` and the angle sweep (ideal features) at 30 Hz and 300 Hz.

    ``quick``: 3 angles at 30 Hz and only 170 deg at 300 Hz.
    """
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SCENARIO}"])
    base = paper_scenario(SCENARIO, "ideal")
    angles = QUICK_ANGLES_DEG if quick else ANGLES_DEG
    coarse = [sweep_point(base, a, base.camera.rate_hz) for a in angles]
    fine = [sweep_point(base, a, FINE_RATE_HZ) for a in ((170.0,) if quick else angles)]
    res.data["coarse"], res.data["fine"] = coarse, fine
    shipped = record_run(paper_scenario(SCENARIO, mode), label="170 deg")
    res.data["run"] = shipped
    d = shipped.target_distance_after
    z_star = float(np.linalg.norm(base.pose.desired.cMo[:3, 3]))
    s = shipped.summary
    res.add("shipped_status", "170 deg as shipped (safety bounds on): how the run ends", s.status,
            paper="converges")
    res.add("shipped_iterations", "170 deg as shipped: iterations", s.iterations)
    res.add("shipped_max_distance", "170 deg as shipped: largest target distance", float(d.max()), "m",
            "several metres (the issue)")
    res.add("shipped_predicted", "170 deg: continuous-time Z*/cos(alpha/2)", predicted_retreat_m(z_star, 170.0), "m")
    for p in coarse:
        res.add(f"retreat_{p.angle_deg:g}", f"{p.angle_deg:g} deg, {p.rate_hz:g} Hz: largest distance (run end)",
                f"{p.max_distance_m:.3g} m ({p.status})", paper=f"{p.predicted_m:.3g} m (Z*/cos(alpha/2))")
    for p in fine:
        res.add(f"retreat_fine_{p.angle_deg:g}", f"{p.angle_deg:g} deg, {p.rate_hz:g} Hz: largest distance / "
                "Z*/cos(alpha/2)", p.ratio, "", "1", digits=4)
    for p in fine:
        res.add(f"peak_wz_fine_{p.angle_deg:g}", f"{p.angle_deg:g} deg, {p.rate_hz:g} Hz: largest |w_z| / "
                "(lambda tan(alpha/2))", p.peak_wz / (base.gain * math.tan(math.radians(p.angle_deg) / 2)), "", "1",
                digits=4)
    converged = [p for p in coarse if p.status == "converged"]
    res.add("largest_converging_angle", f"largest angle that converges at {base.camera.rate_hz:g} Hz",
            max((p.angle_deg for p in converged), default=math.nan), "deg")
    first_bad = [p for p in coarse if p.max_distance_m > base.safety.max_target_distance_m or
                 p.condition_max > base.safety.max_condition_number]
    res.add("first_angle_beyond_safety", "smallest angle the default safety bounds (10 m, cond 1e6) would stop",
            min((p.angle_deg for p in first_bad), default=math.nan), "deg")

    res.check("170 deg as shipped converges after retreating several metres (> 3 m, 6x its start)",
              s.status == "converged" and float(d.max()) > 3.0, f"{s.status}, {float(d.max()):.3g} m")
    up_to_175 = [p for p in coarse if p.angle_deg <= 175.0]
    res.check("every angle up to 175 deg retreats and comes back (converged, final distance within 1 mm of Z*)",
              all(p.status == "converged" and abs(p.final_distance_m - z_star) < 1e-3 for p in up_to_175),
              ", ".join(f"{p.angle_deg:g}: {p.status}" for p in up_to_175))
    dist = [p.max_distance_m for p in coarse]
    res.check("the retreat grows with the angle", all(b > a for a, b in zip(dist, dist[1:], strict=False)),
              " < ".join(f"{x:.3g}" for x in dist))
    worst_coarse = max(abs(p.ratio - 1.0) for p in up_to_175)
    res.check("at 30 Hz the retreat is Z*/cos(alpha/2) within 20 % up to 175 deg", worst_coarse < 0.2,
              f"worst {100 * worst_coarse:.3g} %")
    fine_170 = [p for p in fine if p.angle_deg <= 175.0]
    worst_fine = max(abs(p.ratio - 1.0) for p in fine_170)
    res.check(f"at {FINE_RATE_HZ:g} Hz the sampled loop approaches the derivation (within 2 % up to 175 deg)",
              worst_fine < 0.02 and worst_fine < worst_coarse, f"worst {100 * worst_fine:.3g} %")
    wz_ratio = [p.peak_wz / (base.gain * math.tan(math.radians(p.angle_deg) / 2)) for p in fine_170]
    res.check(f"at {FINE_RATE_HZ:g} Hz the peak rotation rate is lambda tan(alpha/2) (within 3 % up to 175 deg)",
              all(abs(r - 1.0) < 0.03 for r in wz_ratio), ", ".join(f"{r:.3g}" for r in wz_ratio))
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(res, "below 180 deg the camera nears the singularity and moves away from it again (no number; the "
                "issue: several metres at 170 deg)",
                f"170 deg: retreats to {float(d.max()):.3g} m, {s.status}; every angle up to "
                f"{res.value('largest_converging_angle'):g} deg converges; largest distance Z*/cos(alpha/2) (derived; "
                f"{100 * worst_fine:.2g} % at {FINE_RATE_HZ:g} Hz)",
                f"{n_ok}/{len(res.checks)} checks (runs against the derivation)",
                "reproduced" if res.holds else ("partly" if n_ok else "not reproduced"))
    if mode == "ideal":
        _notes(res, coarse, fine, base)
    if figures is not None and mode == "ideal":  # the sweep is the same in both modes
        res.figures.append(_figure(coarse, fine, z_star, figures / f"claim{NUMBER}-{SLUG}"
                                   f"{'' if mode == 'ideal' else '-' + mode}.png"))
    return res


def _notes(res: ClaimResult, coarse: list[SweepPoint], fine: list[SweepPoint], base: Scenario) -> None:
    beyond = [p for p in coarse if p.status != "converged"]
    lam, dt = base.gain, base.dt
    tail = ("" if not beyond else " At 30 Hz the runs at " + ", ".join(
        f"{p.angle_deg:g} deg end {p.status} ({p.max_distance_m:.3g} m)" for p in beyond) +
        ": the rotation rate peaks at k = 1/2 at |w_z| = lambda tan(alpha/2), i.e. " + ", ".join(
            f"{math.degrees(lam * math.tan(math.radians(p.angle_deg) / 2) * dt):.3g} deg per frame at "
            f"{p.angle_deg:g} deg" for p in beyond) +
        ", too much for one constant command per frame: the sampled loop leaves the straight-line solution.")
    res.notes.append(
        "The seed gives no number for angles below 180 deg; the closed form Z*/cos(alpha/2) above is this "
        "reproduction's derivation, checked by the runs: at 300 Hz the measured largest distance is within "
        f"{100 * max(abs(p.ratio - 1) for p in fine if p.angle_deg <= 175.0):.2g} % of it up to 175 deg; at the "
        f"shipped 30 Hz the sampled loop overshoots it (by {100 * (coarse[0].ratio - 1):.2g} % at "
        f"{coarse[0].angle_deg:g} deg, growing with the angle)." + tail)
    res.notes.append(
        f"With the default safety bounds ({base.safety.max_target_distance_m:g} m, condition number "
        f"{base.safety.max_condition_number:g}) the runs from {res.value('first_angle_beyond_safety'):g} deg on "
        "would be stopped as `diverged` or `singular`, like the 180 deg case of claim 1: near 180 deg the retreat is "
        "practically the singularity at infinity.")


def _figure(coarse: list[SweepPoint], fine: list[SweepPoint], z_star: float, path: Path) -> Path:
    from vsp.reproduce import figures as F

    fig = F.new_figure(7.5, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    grid = np.linspace(150.0, 179.5, 200)
    ax.plot(grid, [predicted_retreat_m(z_star, a) for a in grid], "-", color="0.4", lw=1.2,
            label="Z*/cos(alpha/2) (continuous time)")
    for pts, mark, label in ((coarse, "o", "30 Hz"), (fine, "x", f"{FINE_RATE_HZ:g} Hz")):
        ok = [p for p in pts if p.status == "converged"]
        bad = [p for p in pts if p.status != "converged"]
        ax.plot([p.angle_deg for p in ok], [p.max_distance_m for p in ok], mark, label=f"{label}: converged")
        if bad:
            ax.plot([p.angle_deg for p in bad], [p.max_distance_m for p in bad], mark, color="red",
                    label=f"{label}: did not converge")
    ax.set_yscale("log")
    ax.set_xlabel("rotation about the optical axis (deg)")
    ax.set_ylabel("largest target distance (m)")
    ax.set_title("IBVS L(s(t)): retreat before converging", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return F.save(fig, path)
