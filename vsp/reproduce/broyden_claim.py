"""Claim 19 (seed 001, Section 2): an interaction matrix estimated online "may lead to unstable results".

The law is ``ibvs-broyden`` (:class:`vsp.control.broyden.BroydenIBVS`): v = -lambda L_k^+ e with L_k updated every
frame by Broyden's rank-one rule from the commanded displacement and the observed feature motion, update rate
``broyden.alpha``, starting from L(s\\*, Z\\*).

**The instability criterion.** With the true interaction matrix L, the continuous-time error obeys
de/dt = -lambda L L_k^+ e, so d|e|^2/dt = -2 lambda kappa |e|^2 with

    kappa(t) = e^T L L_k^+ e / |e|^2.

The error decreases at t iff kappa(t) > 0 (seed 001's condition (4), L L^+ > 0, asks this for every e; with 4 points
L L^+ is 8 x 8 of rank 6 and can never be positive definite, so only its value on the current e is meaningful).
An estimate built from observed motion guarantees nothing about kappa: when L_k^+ e -> 0 with e != 0 (kappa -> 0)
the camera stops, no motion means no information, and the estimate never recovers (a stall); kappa < 0 drives the
error up. kappa is measured every frame along the runs (true e and L, the law's L_k), and its sign is compared with
the next frame's change of |e|^2.

**Runs.** Claim 3's scene (16 cm tag, 1.5 m and 30-45 deg off the desired view), ideal features, 1,500 iterations,
alpha in {0.05, 0.3, 1} and corner noise in {0, 0.1, 0.5} px; beside them the same noise with L(s\\*, Z\\*) fixed
(``ibvs``, ``interaction = "desired"``). The runs step vsp's law exactly as the atlas runner does (projection, seeded
pixel noise, exp(v dt)), to read L_k at every frame; the shipped scenarios' ends are compared with the pipeline's.

Scenarios: ``paper:broyden-ibvs`` (no noise, alpha 0.3; the sweep starts from it), ``paper:broyden-ibvs-noise`` (0.5 px,
alpha 1).
"""

from __future__ import annotations

import dataclasses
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
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, trace_run
from vsp.scenario import Scenario

__all__ = ["SUMMARY_SECTION", "KappaRun", "kappa_run", "reproduce"]

Array = NDArray[np.float64]

SEEDS = "[001]"
CLAIM = (
    "J^+ estimated online (Broyden-style updates of the interaction matrix) may lead to unstable results: where it "
    "converges, where it does not, and the instability criterion stated and measured."
)
NUMBER = 19
SLUG = "broyden"
TITLE = "IBVS with the interaction matrix estimated online (Broyden)"
ALPHAS = (0.05, 0.3, 1.0)
NOISES_PX = (0.0, 0.1, 0.5)
QUICK_ALPHAS, QUICK_NOISES_PX = (1.0,), (0.0, 0.5)
GOAL_MM = 10.0


@dataclass(frozen=True)
class KappaRun:
    """One run with kappa(t) measured at every frame.

    Attributes
    ----------
    distance_m:
        (n + 1,) camera distance to the desired camera, start to end.
    kappa:
        (n,) kappa at each frame (NaN where e = 0).
    error2:
        (n + 1,) |e|^2 of the true error (normalized coordinates), start to end.
    speed:
        (n,) |v| commanded.
    """

    label: str
    distance_m: Array
    kappa: Array
    error2: Array
    speed: Array
    cMo: Array

    @property
    def reached(self) -> bool:
        """Within ``GOAL_MM`` of the desired camera at the end."""
        return bool(self.distance_m[-1] < GOAL_MM * 1e-3)

    def agreement(self, margin: float = 0.05) -> float:
        """Share of frames with |kappa| > ``margin`` where the sign of kappa is that of -(change of |e|^2)."""
        k = self.kappa
        de = np.diff(self.error2)
        use = np.isfinite(k) & (np.abs(k) > margin) & (np.abs(de) > 0)
        return float(np.mean(np.sign(k[use]) == -np.sign(de[use]))) if np.any(use) else math.nan


def kappa_run(s: Scenario, label: str = "") -> KappaRun:
    """Run ``s``'s law (ideal features) for ``s.max_iterations`` frames, measuring kappa each frame."""
    goal = teach_goal(s)
    law = make_law(s, goal)
    cam = s.camera.intrinsics
    rng = np.random.default_rng(s.errors.seed)
    points = goal.target.points
    idx = np.arange(len(points), dtype=np.int64)
    xy_true_star, _ = project_points(s.pose.desired.cMo, points)
    cMo = s.pose.initial.cMo
    dist, kap, err2, speed = [pose_error(cMo, s.pose.desired.cMo)[0]], [], [], []
    for k in range(s.max_iterations):
        xy, Z = project_points(cMo, points)
        uv = cam.to_pixels(xy)
        if s.errors.pixel_noise_std > 0.0:
            uv = uv + rng.normal(0.0, s.errors.pixel_noise_std, uv.shape)
        cmd = law.compute(Observation(idx, uv, goal.intrinsics, goal.target, cMo_true=cMo), k * s.dt)
        e = (xy - xy_true_star).reshape(-1)
        e2 = float(e @ e)
        L_hat = getattr(law, "L", None)
        M = point_interaction_matrix(xy, Z) @ np.linalg.pinv(L_hat if L_hat is not None else
                                                             point_interaction_matrix(goal.xy_star, goal.Z_star))
        kap.append(float(e @ M @ e) / e2 if e2 > 0 else math.nan)
        err2.append(e2)
        speed.append(float(np.linalg.norm(cmd.velocity)))
        cMo = inverse(exp_se3(cmd.velocity, s.dt)) @ cMo
        dist.append(pose_error(cMo, s.pose.desired.cMo)[0])
    xy, _ = project_points(cMo, points)
    e = (xy - xy_true_star).reshape(-1)
    err2.append(float(e @ e))
    return KappaRun(label or s.name, np.array(dist), np.array(kap), np.array(err2), np.array(speed), cMo)


def _variant(base: Scenario, alpha: float, noise: float, law: str = "ibvs-broyden") -> Scenario:
    return base.replace(law=law, broyden=dataclasses.replace(base.broyden, alpha=alpha),
                        errors=dataclasses.replace(base.errors, pixel_noise_std=noise))


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """The alpha x noise grid and the fixed-L(s*) runs (ideal features in both modes; ``quick``: alpha 1, noise 0 and
    0.5 px, 600 iterations)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, ["paper:broyden-ibvs", "paper:broyden-ibvs-noise"])
    base = paper_scenario("broyden-ibvs", "ideal")
    if quick:
        base = base.replace(max_iterations=600)
    alphas, noises = (QUICK_ALPHAS, QUICK_NOISES_PX) if quick else (ALPHAS, NOISES_PX)
    grid = {(a, n): kappa_run(_variant(base, a, n), f"alpha {a:g}, {n:g} px") for n in noises for a in alphas}
    fixed = {n: kappa_run(_variant(base, 1.0, n, law="ibvs"), f"L(s*), {n:g} px") for n in noises}
    res.data["grid"], res.data["fixed"] = grid, fixed
    for (a, n), r in grid.items():
        res.add(f"a{a:g}_n{n:g}", f"alpha {a:g}, noise {n:g} px: final distance to the goal; kappa at the end (mean "
                "of the last 50 frames); frames with kappa <= 0; final |v| / initial |v|",
                f"{1e3 * r.distance_m[-1]:.3g} mm; {np.nanmean(r.kappa[-50:]):.3g}; "
                f"{100 * np.mean(r.kappa <= 0):.2g} %; {r.speed[-1] / r.speed[0]:.2g}")
    for n, r in fixed.items():
        res.add(f"fixed_n{n:g}", f"L(s*) fixed, noise {n:g} px: final distance; kappa at the end",
                f"{1e3 * r.distance_m[-1]:.3g} mm; {np.nanmean(r.kappa[-50:]):.3g}")
    agreement = [r.agreement() for r in grid.values()]
    res.add("criterion_agreement", "frames where |kappa| > 0.05: sign of kappa = sign of the decrease of |e|^2",
            100.0 * float(np.nanmin(agreement)), "%", "the criterion (worst run)")
    clean = [r for (a, n), r in grid.items() if n == 0.0]
    noisy_fail = [r for (a, n), r in grid.items() if n > 0.0 and not r.reached]
    res.check("without noise the estimated-L servo reaches the goal for every alpha", all(r.reached for r in clean),
              ", ".join(f"{1e3 * r.distance_m[-1]:.2g} mm" for r in clean))
    res.check("with noise some runs do not reach the goal (the seed's 'may lead to unstable results')",
              len(noisy_fail) > 0, ", ".join(r.label for r in noisy_fail))
    res.check("... while L(s*) fixed reaches it at every noise level", all(r.reached for r in fixed.values()),
              ", ".join(f"{n:g}: {1e3 * r.distance_m[-1]:.2g} mm" for n, r in fixed.items()))
    res.check("the criterion: kappa's sign predicts whether |e| decreases at the next frame (>= 95 % of the frames "
              "where |kappa| > 0.05, every run)", float(np.nanmin(agreement)) >= 0.95,
              f"worst {100 * float(np.nanmin(agreement)):.3g} %")
    res.check("every run that misses the goal ends with kappa ~ 0 (|kappa| < 0.05 over its last 50 frames) or "
              "below: the estimate has stopped the camera (or drives it the wrong way)",
              all(np.nanmean(r.kappa[-50:]) < 0.05 for r in noisy_fail), "")
    shipped = paper_scenario("broyden-ibvs-noise", "ideal").replace(max_iterations=300)
    lean, loop = kappa_run(shipped), trace_run(shipped)
    same = pose_error(lean.cMo, loop.cMo[-1])[0]
    res.add("lean_vs_pipeline", "paper:broyden-ibvs-noise, 300 frames: these runs' end against the pipeline's",
            1e3 * same, "mm", "0")
    res.check("these runs are the pipeline's (same end within 1e-6 mm)", same < 1e-9, f"{1e3 * same:.2g} mm")
    n_ok = sum(c.holds for c in res.checks)
    worst = max(grid.values(), key=lambda r: r.distance_m[-1])
    add_verdict(res, "an interaction matrix estimated online may lead to unstable results",
                f"no noise: converges for every alpha; with noise {len(noisy_fail)} of "
                f"{sum(1 for k in grid if k[1] > 0)} runs miss the goal (worst {1e3 * worst.distance_m[-1]:.3g} mm, "
                f"{worst.label}), stalled at kappa ~ 0; L(s*) fixed reaches it",
                f"{n_ok}/{len(res.checks)} checks; criterion kappa = e^T L L^+ e / |e|^2 > 0",
                "reproduced" if res.holds else ("partly" if n_ok else "not reproduced"))
    if mode == "ideal":
        bad = [r for r in noisy_fail]
        res.notes.append(
            "Every pair (dq, ds) the update learns from carries the corner noise in ds, divided by |dq| in the update; "
            "with alpha large the estimate follows the noise. The failing runs ("
            + ", ".join(f"{r.label}: {1e3 * r.distance_m[-1]:.3g} mm from the goal, kappa <= 0 on "
                        f"{100 * np.mean(r.kappa <= 0):.2g} % of the frames, final |v| {r.speed[-1] / r.speed[0]:.1g} "
                        "of the initial" for r in bad)
            + ") end with kappa at or below zero and the camera almost still: little motion, little information, "
            "and an estimate that no longer points the camera toward the goal. The fixed L(s*) keeps kappa near 1 "
            "and is only jittered by the noise. The criterion is checked frame by frame: where |kappa| > 0.05 its sign "
            "gives whether |e| decreases at the next frame.")
    else:
        res.notes.append("The runs use ideal features (pixel noise on the corners) in both modes.")
    if figures is not None and mode == "ideal":  # the sweep is the same in both modes
        res.figures.append(_figure(grid, fixed, figures / f"claim{NUMBER}-{SLUG}"
                                   f"{'' if mode == 'ideal' else '-' + mode}.png"))
    return res


def _figure(grid: dict[tuple[float, float], KappaRun], fixed: dict[float, KappaRun], path: Path) -> Path:
    from vsp.reproduce import figures as F

    fig = F.new_figure(12.0, 4.5)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for k, r in enumerate(grid.values()):
        ax1.plot(1e3 * r.distance_m, color=f"C{k % 10}", lw=1.0, label=r.label)
        ax2.plot(r.kappa, color=f"C{k % 10}", lw=0.8)
    for n, r in fixed.items():
        ax1.plot(1e3 * r.distance_m, "k--", lw=0.8, label=r.label if n == max(fixed) else None)
    ax1.set_yscale("log")
    ax1.set_xlabel("iteration")
    ax1.set_ylabel("distance to the desired camera (mm)")
    ax1.legend(fontsize=6, ncol=2)
    ax2.axhline(0.0, color="k", lw=0.6)
    ax2.set_ylim(-1.0, 2.0)
    ax2.set_xlabel("iteration")
    ax2.set_ylabel("kappa = e^T L L^+ e / |e|^2")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    return F.save(fig, path)
