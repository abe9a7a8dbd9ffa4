"""Claim 16 (seed 000, Section 3 and Conclusion): the noise sensitivity of 2 1/2 D against IBVS.

Seed 000: the 3-D part of 2 1/2 D comes from a pose estimation (target model known) or from the homography between
the current and the desired images; the latter "is less robust with respect to image measurement errors", and
"this lack of knowledge implies that the corresponding control laws are more sensitive to image noise than
classical image-based visual servoing. Indeed, this latter scheme directly uses visual features as input of the
control law without any supplementary estimation step."

**Runs.** Claim 3's scene (one 16 cm tag seen from 1.5 m, 30-45 deg off the desired fronto-parallel view at 0.5 m),
ideal features with Gaussian corner noise (``errors.pixel_noise_std``) at 0.25, 0.5 and 1 px, seeds 0..7, 600
iterations (20 s: the noise-free runs are within 0.1 mm of the goal by then), for three laws on the same frames:

- IBVS with L(s\\*, Z\\*) (``paper:noise-ibvs``): no estimation step at all;
- 2 1/2 D from the homography (``paper:noise-hybrid``): the seeds' unknown-target case;
- 2 1/2 D from the pose of the known target (``paper:noise-hybrid`` with ``depth = "pose"``).

Measured per law and level, over the seeds: the **final pose** (RMS of the translation error, mm, and of the
rotation error, deg, of the last frame's camera against the desired one; the noise-free runs end at the goal) and
the **trajectory** (RMS over the seeds of the camera centre's distance from the noise-free run's, at every frame;
its largest value over the run, mm).

Scenarios: ``paper:noise-ibvs``, ``paper:noise-hybrid`` (levels and seeds vary ``[errors]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.geometry import pose_error
from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import TracedRun, paper_scenario, trace_run
from vsp.scenario import Scenario

__all__ = ["SUMMARY_SECTION", "Spread", "reproduce", "spread"]

Array = NDArray[np.float64]

SEEDS = "[000]"
CLAIM = (
    "2 1/2 D, and especially its homography (no-model) form, is more sensitive to image noise than IBVS, which uses "
    "the image features without any estimation step: same scene, same noise, the spread of the final pose and of "
    "the trajectory."
)
NUMBER = 16
SLUG = "noise-hybrid"
TITLE = "Noise sensitivity of 2 1/2 D against IBVS"
LEVELS_PX = (0.25, 0.5, 1.0)
QUICK_LEVELS_PX = (1.0,)
N_SEEDS, QUICK_SEEDS = 8, 2
LAWS = {"ibvs": ("noise-ibvs", {}), "hybrid-homography": ("noise-hybrid", {}),
        "hybrid-pose": ("noise-hybrid", {"depth": "pose"})}


def with_noise(s: Scenario, std: float, seed: int) -> Scenario:
    """``s`` with pixel noise ``std`` and noise seed ``seed``."""
    return s.replace(errors=dataclasses.replace(s.errors, pixel_noise_std=std, seed=seed))


@dataclass(frozen=True)
class Spread:
    """The scatter of one law at one noise level.

    Attributes
    ----------
    final_translation_mm, final_rotation_deg:
        RMS over the seeds of the last frame's pose error.
    trajectory_mm:
        Largest over the run of the RMS (over the seeds) distance of the camera centre from the noise-free run's.
    converged:
        Runs that reached ``max_iterations`` or converged without another ending (lost target, singular).
    """

    final_translation_mm: float
    final_rotation_deg: float
    trajectory_mm: float
    converged: int
    runs: int


def spread(reference: TracedRun, noisy: list[TracedRun]) -> Spread:
    """The scatter of ``noisy`` runs around the noise-free ``reference``."""
    desired = reference.scenario.pose.desired.cMo
    finals = np.array([pose_error(r.cMo[-1], desired) for r in noisy])
    ref = reference.wMc[:, :3, 3]  # camera centres, world = initial camera frame
    dist = []
    for r in noisy:
        p = r.wMc[:, :3, 3]
        n = min(len(p), len(ref))
        d = np.full(len(ref), np.nan)
        d[:n] = np.linalg.norm(p[:n] - ref[:n], axis=1)
        dist.append(d)
    rms = np.sqrt(np.nanmean(np.array(dist) ** 2, axis=0))
    ok = sum(r.summary.status in ("converged", "max_iterations") for r in noisy)
    return Spread(1e3 * math.sqrt(float(np.mean(finals[:, 0] ** 2))), math.sqrt(float(np.mean(finals[:, 1] ** 2))),
                  1e3 * float(np.nanmax(rms)), ok, len(noisy))


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """The three laws at every noise level and seed (ideal features in both modes: the level is a pixel noise).

    ``quick``: 1 px only, 2 seeds.
    """
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, ["paper:noise-ibvs", "paper:noise-hybrid"])
    levels = QUICK_LEVELS_PX if quick else LEVELS_PX
    seeds = range(QUICK_SEEDS if quick else N_SEEDS)
    table: dict[tuple[str, float], Spread] = {}
    refs: dict[str, TracedRun] = {}
    for law, (name, changes) in LAWS.items():
        base = paper_scenario(name, "ideal", **changes)
        refs[law] = trace_run(with_noise(base, 0.0, 0), label=f"{law}, no noise")
        for std in levels:
            noisy = [trace_run(with_noise(base, std, k), label=f"{law}, {std:g} px, seed {k}") for k in seeds]
            table[(law, std)] = spread(refs[law], noisy)
    res.data["table"], res.data["references"] = table, refs
    for law, ref in refs.items():
        t, r = pose_error(ref.cMo[-1], ref.scenario.pose.desired.cMo)
        res.add(f"{law}_reference", f"{law}, no noise: how the run ends, final error",
                f"{ref.summary.status}, {1e3 * t:.2g} mm, {r:.2g} deg")
    for (law, std), sp in table.items():
        res.add(f"{law}_{std:g}_final", f"{law}, {std:g} px: final pose, RMS over {sp.runs} seeds",
                f"{sp.final_translation_mm:.3g} mm, {sp.final_rotation_deg:.3g} deg")
        res.add(f"{law}_{std:g}_trajectory", f"{law}, {std:g} px: largest RMS distance from the noise-free path",
                sp.trajectory_mm, "mm")
    res.check("every run ends normally (no lost target, no singular command) and the noise-free runs reach the goal",
              all(sp.converged == sp.runs for sp in table.values()) and
              all(pose_error(r.cMo[-1], r.scenario.pose.desired.cMo)[0] < 1e-3 for r in refs.values()),
              ", ".join(f"{k[0]} {k[1]:g}: {v.converged}/{v.runs}" for k, v in table.items()))
    worst = max(levels)
    ib, hh, hp = (table[(law, worst)] for law in LAWS)
    res.check(f"2 1/2 D from the homography: its trajectory scatters more than IBVS's at {worst:g} px (by 2x or "
              "more)", hh.trajectory_mm > 2.0 * ib.trajectory_mm,
              f"{hh.trajectory_mm:.3g} vs {ib.trajectory_mm:.3g} mm")
    res.check(f"2 1/2 D from the homography: its final pose scatters more than IBVS's at {worst:g} px (by 20 % or "
              "more, translation and rotation)",
              hh.final_translation_mm > 1.2 * ib.final_translation_mm and
              hh.final_rotation_deg > 1.2 * ib.final_rotation_deg,
              f"{hh.final_translation_mm:.3g} vs {ib.final_translation_mm:.3g} mm, {hh.final_rotation_deg:.3g} vs "
              f"{ib.final_rotation_deg:.3g} deg")
    res.check(f"the homography form scatters more than the pose form at {worst:g} px (trajectory)",
              hh.trajectory_mm > hp.trajectory_mm, f"{hh.trajectory_mm:.3g} vs {hp.trajectory_mm:.3g} mm")
    if len(levels) > 1:
        res.check("every spread grows with the noise level", all(
            table[(law, a)].trajectory_mm < table[(law, b)].trajectory_mm
            for law in LAWS for a, b in zip(levels, levels[1:], strict=False)))
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(res, "2 1/2 D (homography) is more sensitive to image noise than IBVS (no estimation step)",
                f"at {worst:g} px: final {hh.final_translation_mm:.3g} mm / {hh.final_rotation_deg:.3g} deg against "
                f"{ib.final_translation_mm:.3g} mm / {ib.final_rotation_deg:.3g} deg; path {hh.trajectory_mm:.3g} "
                f"against {ib.trajectory_mm:.3g} mm",
                f"{n_ok}/{len(res.checks)} checks",
                "reproduced" if res.holds else ("partly" if n_ok else "contradicts"))
    res.notes.append(
        f"The trajectory is where the laws differ: at {worst:g} px the camera path of 2 1/2 D from the homography "
        f"strays {hh.trajectory_mm:.3g} mm (RMS over the seeds, at its worst) from its noise-free path, against "
        f"{hp.trajectory_mm:.3g} mm with the pose of the known target and {ib.trajectory_mm:.3g} mm for IBVS: far "
        "from the goal the homography of a small target seen at 1.5 m is poorly conditioned, and its rotation and "
        "t/d* drive the camera. At the goal the three are alike (final pose "
        f"{ib.final_translation_mm:.3g} / {hh.final_translation_mm:.3g} / {hp.final_translation_mm:.3g} mm for IBVS / "
        "homography / pose): there every law is v = -lambda L^-1 e with L^-1 L = I, so the same per-frame corner "
        "noise moves the camera by the same amount; the seed's 'more sensitive' holds for the path, not for the "
        "final accuracy.")
    if mode != "ideal":
        res.notes.append("The noise is a pixel noise on the corners; the runs use ideal features in both modes.")
    if figures is not None and mode == "ideal" and len(levels) > 1:  # the same runs in both modes
        res.figures.append(_figure(table, levels, figures / f"claim{NUMBER}-{SLUG}"
                                   f"{'' if mode == 'ideal' else '-' + mode}.png"))
    return res


def _figure(table: dict[tuple[str, float], Spread], levels: tuple[float, ...], path: Path) -> Path:
    from vsp.reproduce import figures as F

    fig = F.new_figure(12.0, 4.0)
    panels = (("final_translation_mm", "final translation error, RMS (mm)"),
              ("final_rotation_deg", "final rotation error, RMS (deg)"),
              ("trajectory_mm", "largest RMS distance from the noise-free path (mm)"))
    for j, (attr, title) in enumerate(panels):
        ax = fig.add_subplot(1, 3, j + 1)
        for k, law in enumerate(LAWS):
            ax.plot(levels, [getattr(table[(law, s)], attr) for s in levels], "o-", color=f"C{k}", label=law)
        ax.set_xlabel("corner noise (px)")
        ax.set_title(title, fontsize=9)
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if j == 0:
            ax.legend(fontsize=8)
    return F.save(fig, path)
