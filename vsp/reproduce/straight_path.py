"""Claim 7 (seed 000, Section 3, eq. (13)-(14)): the second 2 1/2 D form (t, x, y, theta-u_z).

Its translation part is c*tc itself, driven to zero exponentially: the camera centre moves on a straight line in
Cartesian space. Pan and tilt come from the image coordinates of a reference point; choosing the target point
nearest the image border keeps the target in view (at the price of a velocity jump at each change of point).

Measured: the largest distance of the camera centre from the straight segment between its start and its end (and
the same run at 4x the camera rate: the remaining deviation is the sampling's, the law holds the camera on the
line between samples only to first order in dt); the smallest border distance with the nearest-border point, with
the centroid, and for PBVS (also a straight line, with no image control) from the same start; and over seeded random
starts (0.3-0.8 m, 60-150 deg), how often each keeps every point in view (ideal features, ``out_of_view =
"continue"``, so every run goes to its end).

Scenarios: ``paper:hybrid-t-nearest-border``, ``paper:hybrid-t-centroid``, ``paper:hybrid-t-pbvs``.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import RecordedRun, line_deviation, paper_scenario, record_run

SEEDS = "[000]"
CLAIM = (
    "The second 2 1/2 D form (t, x, y, theta-u_z): the camera path is a straight line in Cartesian space "
    "(report the deviation), and with the reference point nearest the image border the target stays in "
    "view. "
)
NUMBER = 7
SLUG = "hybrid-t"
TITLE = "2 1/2 D second form: straight camera path, target kept in view"
VARIANTS = ("nearest-border", "centroid", "pbvs")
START_SEED = 3


def camera_deviation_mm(run: RecordedRun) -> tuple[float, float]:
    """(largest distance of the camera centre from the straight segment start -> end in mm, path length in m)."""
    assert run.wMc is not None
    c = run.wMc[:, :3, 3]
    return 1e3 * line_deviation(c), float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))


def nearest_border_corners(run: RecordedRun) -> np.ndarray:
    """(n,) the corner nearest the image border at every frame (the law's ``nearest_border`` choice, from the
    measured corners; -1 where a corner is missing)."""
    cam = run.scenario.camera
    uv = run.rec.uv
    margins = np.stack([uv[..., 0], cam.width - 1 - uv[..., 0], uv[..., 1], cam.height - 1 - uv[..., 1]]).min(axis=0)
    ok = np.all(np.isfinite(margins), axis=1)
    out = np.full(run.rec.n_frames, -1, dtype=np.int64)
    out[ok] = np.argmin(margins[ok], axis=1)
    return out


def _random_start_run(job: tuple[str, int, int]) -> float:
    """Smallest border margin (px) of one variant from random start ``index`` (module level, for process pools)."""
    from vsp.atlas.runner import run_ideal, teach_goal
    from vsp.atlas.sampling import sample_pose
    from vsp.atlas.sweep import PosesSection, with_initial_pose

    variant, index, count = job
    scenario = paper_scenario(f"hybrid-t-{variant}", "ideal", out_of_view="continue")
    spec = PosesSection(sampling="random", count=count, distance_m=(0.3, 0.8), rotation_deg=(60.0, 150.0),
                        axis_tilt_deg=(20.0, 90.0), lateral_m=(0.0, 0.1))
    pose = sample_pose(spec, index, START_SEED, scenario.pose.desired.cMo, scenario.target.model.points,
                       scenario.camera.intrinsics)
    if not pose.valid:
        return float("nan")
    end = run_ideal(with_initial_pose(scenario, pose.spec, 0), teach_goal(scenario), pose.cMo)
    return end.min_border_margin_px if end.outcome == "converged" else -float("inf")


def random_starts(count: int, workers: int | None = None) -> dict[str, np.ndarray]:
    """Smallest border margin of every variant from ``count`` seeded random starts (-inf: did not converge)."""
    jobs = [(v, i, count) for v in VARIANTS for i in range(count)]
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers <= 1:
        margins = [_random_start_run(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            margins = list(pool.map(_random_start_run, jobs, chunksize=max(1, len(jobs) // (4 * workers))))
    out = {v: np.array(margins[k * count:(k + 1) * count]) for k, v in enumerate(VARIANTS)}
    return out


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False,
              workers: int | None = None) -> ClaimResult:
    """The three scenarios, the 4x-rate rerun, and (ideal, not quick) the random-start comparison."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:hybrid-t-{v}" for v in VARIANTS])
    runs = {v: record_run(paper_scenario(f"hybrid-t-{v}", mode), label=v) for v in VARIANTS}
    res.data["runs"] = runs
    for v in VARIANTS:
        s = runs[v].summary
        dev, length = camera_deviation_mm(runs[v])
        res.add(f"{v}_status", f"{v}: how the run ends", f"{s.status} ({s.reason})" if s.reason else s.status)
        res.add(f"{v}_deviation", f"{v}: camera centre, largest distance from the straight segment", dev, "mm",
                "straight line")
        res.add(f"{v}_path_length", f"{v}: camera path length", length, "m")
        res.add(f"{v}_min_margin", f"{v}: smallest distance of a corner to the image border", s.min_border_margin_px,
                "px", "target in view" if v == "nearest-border" else "")
    nb = runs["nearest-border"]
    dev, length = camera_deviation_mm(nb)
    corners = nearest_border_corners(nb)
    switches = np.flatnonzero(np.diff(corners) != 0)
    res.add("reference_switches", "nearest-border: changes of reference point", int(len(switches)), "",
            "a velocity jump at each change")
    if len(switches):
        res.add("reference_switch_span", "nearest-border: iterations between the first and the last change",
                int(switches[-1] - switches[0] + 1))
    fast_s = paper_scenario("hybrid-t-nearest-border", mode, max_iterations=4 * nb.scenario.max_iterations,
                            camera={**nb.scenario.to_dict()["camera"], "rate_hz": 4 * nb.scenario.camera.rate_hz})
    fast = record_run(fast_s, label="nearest-border, 4x rate")
    dev_fast, _ = camera_deviation_mm(fast)
    res.add("deviation_4x_rate", "nearest-border at 4x the camera rate: largest distance from the segment",
            dev_fast, "mm")
    res.check("hybrid-t (nearest border) converges on a straight camera path (deviation < 1% of the path length)",
              nb.summary.status == "converged" and dev < 0.01 * 1e3 * length,
              f"{dev:.3g} mm over {length:.3g} m ({100 * dev / (1e3 * length):.2g}%)")
    res.check("the deviation is the sampling's: it shrinks at 4x the camera rate", dev_fast < 0.5 * dev,
              f"{dev:.3g} mm -> {dev_fast:.3g} mm")
    res.check("with the reference point nearest the border every corner stays in view",
              nb.summary.status == "converged" and nb.summary.min_border_margin_px >= 0.0,
              f"{nb.summary.min_border_margin_px:.1f} px")
    if mode == "ideal" and not quick:
        count = 40
        margins = random_starts(count, workers)
        res.data["random_starts"] = margins
        valid = ~np.isnan(margins["nearest-border"])  # NaN: no draw of that start showed the whole target
        for v in VARIANTS:
            m = margins[v][valid]
            res.add(f"random_{v}", f"{v}: random starts converged with every corner in view", f"{int(np.sum(m >= 0))}/"
                    f"{len(m)}")
        nb_m = margins["nearest-border"][valid]
        res.check("from every random start the nearest-border point keeps the target in view",
                  bool(np.all(nb_m >= 0.0)), f"{int(np.sum(nb_m >= 0))}/{len(nb_m)}")
    if mode == "ideal":
        res.notes.append(
            f"The camera centre leaves the straight segment by {dev:.3g} mm over {length:.3g} m; at 4x the "
            "camera rate by "
            f"{dev_fast:.3g} mm: the law holds c*tc on its line in continuous time, the sampled loop (constant twist "
            "over each period, a screw motion while the camera turns) only to first order in the period.")
        if len(switches):
            res.notes.append(
                f"The nearest-border reference point changes {len(switches)} times over "
                f"{int(switches[-1] - switches[0] + 1)} "
                "iterations, mostly back and forth between two corners at about the same distance from the "
                "border: each "
                "change is the velocity jump seed 000 mentions, here a chatter visible in the rotational velocity. The "
                "target stays in view all the same.")
    res.verdict_from_checks("second 2 1/2 D form: the camera moves on a straight line", "hybrid-t (nearest border)",
                            "the deviation is the sampling's")
    res.verdict_from_checks("with the reference point nearest the border the target stays in view",
                            "with the reference point nearest", "from every random start")
    if figures is not None:
        from vsp.reproduce import plots

        name = f"claim7-{SLUG}{'' if mode == 'ideal' else '-' + mode}.png"
        res.figures.append(plots.straight_path(runs, figures / name, nearest_border_corners=nearest_border_corners))
    return res
