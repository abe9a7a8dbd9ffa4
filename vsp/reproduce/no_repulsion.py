"""Claim 13 (seed 002, Section 5 and Fig. 4c): without the repulsive potential the planned features leave the image.

Seed 002: "Figure 5(c) shows the importance of repulsive potential without which the visual features get out
largely of the camera field of view" (the caption puts it in Fig. 4c: "trajectories planned without repulsive
potential"). The ablation is the scenario key ``planning.repulsive = false`` (usable in any scenario, see
docs/scenario.md): the planner follows the attractive force F = -alpha Y alone (a straight path in Y) with no
barrier at the image border.

The full planner (``paper:planning-planned``, claim 6's scene) and the ablation (``paper:planning-no-repulsion``,
the same file with the switch off) are run side by side; the ablation is run once as the pipeline runs it
(``out_of_view = "stop"``: a tag out of the image ends the run) and, in ideal mode, once with
``out_of_view = "continue"`` to see where the tracking would go if the points were still measured. Measured on the
plan each run makes at its first frame (``/vsp/plan``, controller's pixels): the smallest distance of a planned point
to the image border (negative: outside), the share of the plan's duration with a point outside, and the run's end.

Scenarios: ``paper:planning-planned``, ``paper:planning-no-repulsion``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import RecordedRun, paper_scenario, record_run

if TYPE_CHECKING:
    from matplotlib.patches import Rectangle

__all__ = ["SUMMARY_SECTION", "plan_margins", "reproduce"]

SEEDS = "[002]"
CLAIM = (
    "Without the repulsive potential of the image borders the planned trajectories take the visual features largely "
    "out of the camera's field of view (Fig. 4c); with it they stay inside."
)
NUMBER = 13
SLUG = "no-repulsion"
TITLE = "Planning without the repulsive potential (Fig. 4c ablation)"
FULL, ABLATION = "planning-planned", "planning-no-repulsion"


def plan_margins(run: RecordedRun) -> np.ndarray:
    """(k,) smallest distance (px) of any planned point to the image border at each sample of the run's plan."""
    if run.plan is None:
        raise ValueError(f"{run.label}: the recording has no /vsp/plan (law {run.scenario.law!r})")
    uv = np.asarray(run.plan["uv"], dtype=float)
    cam = run.scenario.camera.intrinsics
    return np.array([cam.border_margin(u) for u in uv])


def _status(run: RecordedRun) -> str:
    s = run.summary
    return f"{s.status} after {s.iterations} iterations"


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Run the full planner and the ablation in ``mode`` (``quick`` changes nothing: three runs)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{FULL}", f"paper:{ABLATION}"])
    full = record_run(paper_scenario(FULL, mode), label="with repulsion")
    abl = record_run(paper_scenario(ABLATION, mode), label="without repulsion")
    runs = {"full": full, "ablation": abl}
    if mode == "ideal":
        runs["ablation_continue"] = record_run(
            paper_scenario(ABLATION, "ideal", out_of_view="continue"),
            label="without repulsion, points measured out of the image",
        )
    res.data["runs"] = runs
    m_full, m_abl = plan_margins(full), plan_margins(abl)
    outside = float(np.mean(m_abl < 0.0))
    margin = full.scenario.planning.margin_px
    res.add(
        "full_plan_margin",
        "with repulsion: smallest planned distance to the image border",
        float(m_full.min()),
        "px",
        f">= margin ({margin:g} px)",
    )
    res.add(
        "ablation_plan_margin",
        "without repulsion: smallest planned distance to the border (negative: outside)",
        float(m_abl.min()),
        "px",
        "largely out of the field of view",
    )
    res.add(
        "ablation_outside_share",
        "without repulsion: share of the plan with a point outside the image",
        100.0 * outside,
        "%",
    )
    res.add(
        "full_repulsive_steps",
        "with repulsion: planner steps where the repulsive force acted",
        int(full.plan["repulsive_steps"]) if full.plan else -1,
    )
    res.add(
        "ablation_repulsive_steps",
        "without repulsion: planner steps where the repulsive force acted",
        int(abl.plan["repulsive_steps"]) if abl.plan else -1,
        paper="0",
    )
    res.add("full_status", "with repulsion: how the run ends", _status(full), paper="converges")
    res.add("ablation_status", "without repulsion: how the run ends", _status(abl))
    res.add(
        "full_min_margin",
        "with repulsion: smallest measured distance to the border",
        float(full.summary.min_border_margin_px or np.nan),
        "px",
    )
    res.check(
        f"with repulsion every planned point stays at least margin_px = {margin:g} px inside the image",
        float(m_full.min()) >= margin,
        f"{m_full.min():.3g} px",
    )
    res.check(
        "without repulsion the plan takes points out of the image (beyond 20 px)",
        float(m_abl.min()) < -20.0,
        f"{m_abl.min():.3g} px",
    )
    res.check(
        "the switch removes the repulsion and nothing else: no repulsive step, same start and goal",
        abl.plan is not None
        and full.plan is not None
        and int(abl.plan["repulsive_steps"]) == 0
        and bool(np.allclose(np.asarray(abl.plan["uv"])[[0, -1]], np.asarray(full.plan["uv"])[[0, -1]], atol=1e-6)),
        "",
    )
    res.check(
        "with repulsion the run converges; without it the pipeline loses the target",
        full.summary.status == "converged" and abl.summary.status == "target_lost",
        f"{full.summary.status} / {abl.summary.status}",
    )
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(
        res,
        "without the repulsive potential the features get largely out of the field of view (Fig. 4c)",
        f"plan without repulsion: {m_abl.min():.3g} px from the border ({100 * outside:.2g} % of the plan with "
        f"a point outside), run {abl.summary.status}; with it: {m_full.min():.3g} px, {full.summary.status}",
        f"{n_ok}/{len(res.checks)} checks",
        "reproduced" if res.holds else ("partly" if n_ok else "not reproduced"),
    )
    if "ablation_continue" in runs:
        c = runs["ablation_continue"]
        res.add(
            "ablation_continue_status",
            "without repulsion, points measured out of the image: how the run ends",
            _status(c),
        )
        res.add(
            "ablation_continue_min_margin",
            "... smallest measured distance to the border",
            float(c.summary.min_border_margin_px or np.nan),
            "px",
        )
        res.notes.append(
            f"Without the repulsive term the plan is the straight path in Y = (c*tc / d*, theta-u): the points leave "
            f"the image by up to {-m_abl.min():.3g} px ({100 * outside:.2g} % of the plan's duration with a point "
            f"outside), and the run, which stops when a tag leaves the image, loses the target after "
            f"{abl.summary.iterations} iterations. If the points could still be measured outside the image the same "
            f"plan would be tracked to the goal ({_status(c)}): the repulsive potential is what keeps the features in "
            "view, not what makes the servo converge."
        )
    if figures is not None:
        suffix = "" if mode == "ideal" else "-" + mode
        res.figures.append(_figure(full, abl, figures / f"claim{NUMBER}-{SLUG}{suffix}.png"))
    return res


def _figure(full: RecordedRun, abl: RecordedRun, path: Path) -> Path:
    from vsp.reproduce import figures as F

    fig = F.new_figure(12.0, 4.8)
    cam = full.scenario.camera
    for j, (run, title) in enumerate(((full, "planned with repulsion"), (abl, "planned without repulsion (Fig. 4c)"))):
        ax = fig.add_subplot(1, 2, j + 1)
        assert run.plan is not None
        uv = np.asarray(run.plan["uv"], dtype=float)
        ax.add_patch(_rect(cam.width, cam.height))
        for i in range(uv.shape[1]):
            ax.plot(uv[:, i, 0], uv[:, i, 1], "-", color=f"C{i}", lw=1.4)
            ax.plot(uv[0, i, 0], uv[0, i, 1], "o", color=f"C{i}", ms=4)
            ax.plot(uv[-1, i, 0], uv[-1, i, 1], "s", color=f"C{i}", ms=4, mfc="none")
        ax.set_xlim(min(-20.0, float(uv[..., 0].min()) - 20), max(cam.width + 20.0, float(uv[..., 0].max()) + 20))
        ax.set_ylim(max(cam.height + 20.0, float(uv[..., 1].max()) + 20), min(-20.0, float(uv[..., 1].min()) - 20))
        ax.set_aspect("equal")
        ax.set_title(f"{title}: {run.summary.status}", fontsize=10)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    return F.save(fig, path)


def _rect(width: int, height: int) -> Rectangle:
    from matplotlib.patches import Rectangle

    return Rectangle((0.0, 0.0), width, height, fill=False, color="k", lw=1.0)
