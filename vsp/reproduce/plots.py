"""The figure of each reproduced claim (one PNG per claim and mode), from the runs its reproduction made.

Built from the panels of :mod:`vsp.reproduce.figures`; nothing here measures or decides anything.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from vsp.reproduce import figures as F
from vsp.reproduce.runs import RecordedRun


def rotation180(
    runs: Mapping[str, RecordedRun],
    unbounded: RecordedRun,
    path: Path,
    *,
    line_errors: Callable[[RecordedRun], tuple[np.ndarray, np.ndarray]],
) -> Path:
    """Claim 1: image planes of the four laws (top) and what each does over time (bottom); ``line_errors``: the
    claim's (rho, theta) errors of a run."""

    fig = F.new_figure(18.0, 8.5)
    names = list(runs)
    titles = {
        "rotation180-ibvs-current": "IBVS, L(s(t), Z(t))",
        "rotation180-ibvs-desired": "IBVS, L(s*, Z*)",
        "rotation180-lines": "IBVS on 4 lines (rho, theta)",
        "rotation180-hybrid": "2 1/2 D (x, y, log Z, theta-u)",
    }
    for j, name in enumerate(names):
        run = runs[name]
        ax = fig.add_subplot(2, 4, j + 1)
        F.image_plane(ax, run, f"{titles.get(name, name)}: {run.summary.status}", legend=(j == 0))
    cur = runs["rotation180-ibvs-current"]
    ax = fig.add_subplot(2, 4, 5)
    d = cur.target_distance_after
    du = unbounded.target_distance_after
    ax.plot(np.arange(len(du)), du, "--", color="0.5", lw=1.0, label="safety distance lifted")
    ax.plot(np.arange(len(d)), d, "-", color=F.law_color(1), lw=1.6, label="as run")
    ax.axhline(cur.scenario.safety.max_target_distance_m, color="red", lw=0.8, ls=":", label="safety distance")
    ax.set_yscale("log")
    F.plain_log_ticks(ax)
    ax.set_title("L(s(t)): target distance (m)", fontsize=10)
    ax.set_xlabel("iteration")
    ax.set_ylabel("m")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    des = runs["rotation180-ibvs-desired"]
    ax = fig.add_subplot(2, 4, 6)
    d = des.target_distance_after
    ax.plot(np.arange(len(d)), d, "-", color=F.law_color(1), lw=1.6)
    ax.set_title("L(s*): target distance (m)", fontsize=10)
    ax.set_xlabel("iteration")
    ax.set_ylabel("m")
    ax.grid(True, alpha=0.3)
    lines = runs["rotation180-lines"]
    rho, theta = line_errors(lines)
    ax = fig.add_subplot(2, 4, 7)
    it = lines.rec.frame
    for k in range(theta.shape[1]):
        ax.plot(it, theta[:, k], "-", color=F.point_color(k), lw=1.2, label=f"line {k}")
    ax.set_ylabel("theta error (deg)")
    ax.set_xlabel("iteration")
    ax2 = ax.twinx()
    for k in range(rho.shape[1]):
        ax2.plot(it, rho[:, k], ":", color=F.point_color(k), lw=1.2)
    lim = max(1.0, float(np.nanmax(np.abs(rho))) * 1.2)
    ax2.set_ylim(-lim, lim)
    ax2.set_ylabel("rho - rho* (px, dotted)")
    ax.set_ylabel("theta - theta* (deg, solid)")
    ax.set_title("lines: theta errors (solid), rho errors (dotted)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    F.velocity_panel(fig.add_subplot(2, 4, 8), runs["rotation180-hybrid"], "2 1/2 D: velocity")
    mode = cur.scenario.features
    fig.suptitle(f"Claim 1: 180 deg rotation about the optical axis ({mode} features)", fontsize=13)
    # Room between the panels for the right-hand axes of the twin-axis panels (their labels must not reach the
    # next panel).
    fig.subplots_adjust(left=0.04, right=0.96, top=0.91, bottom=0.07, wspace=0.62, hspace=0.3)
    return F.save(fig, path)


def local_minimum(runs: Mapping[str, RecordedRun], equilibrium: Any, path: Path) -> Path:
    """Claim 2: for L(s(t)) and L(s*) from the same start, the image plane, the feature error and the velocity;
    the two camera paths in 3-D with the desired camera and the equilibrium found by the search."""
    fig = F.new_figure(19.0, 9.0)
    gs = fig.add_gridspec(2, 4, width_ratios=(1.0, 1.0, 1.0, 1.5))
    names = list(runs)
    titles = {"local-minimum-ibvs-current": "L(s(t), Z(t))", "local-minimum-ibvs-desired": "L(s*, Z*)"}
    for r, name in enumerate(names):
        run = runs[name]
        label = titles.get(name, name)
        F.image_plane(fig.add_subplot(gs[r, 0]), run, f"{label}: image plane (zoomed)", legend=(r == 0), zoom=True)
        err = run.rec.feature_error_px.reshape(run.rec.n_frames, -1)
        labels = [f"{c}{i}" for i in range(run.rec.n_points) for c in ("u", "v")]
        colors = [F.point_color(i) for i in range(run.rec.n_points) for _ in ("u", "v")]
        styles = ["-", "--"] * run.rec.n_points
        F.series(fig.add_subplot(gs[r, 1]), run.rec.frame, err, labels, f"{label}: s - s* (px; u solid, v dashed)",
                 "px", colors=colors, styles=styles)
        F.velocity_panel(fig.add_subplot(gs[r, 2]), run, f"{label}: velocity")
    ax = fig.add_subplot(gs[:, 3], projection="3d")
    paths = [(titles.get(n, n), F.run_camera_path(runs[n])) for n in names]
    first = runs[names[0]]
    F.camera_paths_3d(ax, paths, first.scenario.target.model.points, first.scenario.pose.desired.cMo)
    if equilibrium is not None:
        c = F.camera_in_target(equilibrium.cMo)[0]
        ax.scatter([c[0]], [c[1]], [c[2]], marker="X", s=70, color="black", label="local minimum (search)")
        ax.legend(fontsize=7, loc="upper left")
    mode = first.scenario.features
    fig.suptitle(f"Claim 2: a local minimum of IBVS with L(s(t)), and L(s*) from the same start ({mode} features)",
                 fontsize=13)
    fig.subplots_adjust(left=0.04, right=0.98, top=0.91, bottom=0.07, wspace=0.42, hspace=0.32)
    return F.save(fig, path)


def pbvs_noise(scenario: Any, paths: Mapping[str, Mapping[float, np.ndarray]], statics: Mapping[float, Any],
               levels: Sequence[float], unit: str, path: Path, *,
               scatter_from: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Path:
    """Claim 3: camera paths (target frame, side views) of every seeded PBVS run per noise level, and the scatter
    of paths and of the static pose estimate against the noise level (``scatter_from``: the claim's measure)."""

    n = len(levels)
    fig = F.new_figure(4.2 * n + 5.0, 8.0)
    gs = fig.add_gridspec(2, n + 1)
    cd = np.linalg.inv(scenario.pose.desired.cMo)[:3, 3]
    for j, level in enumerate(levels):
        for r, (a, b, names) in enumerate(((0, 2, ("x (m)", "z (m)")), (1, 2, ("y (m)", "z (m)")))):
            ax = fig.add_subplot(gs[r, j])
            for p in paths["pbvs"][level]:  # the seeded runs: one colour, each a thin line
                ax.plot(p[:, a], p[:, b], "-", lw=0.9, color=F.law_color(1), alpha=0.5)
            ref = paths["pbvs"][levels[0]][0]
            ax.plot(ref[:, a], ref[:, b], "--", color="black", lw=1.0)
            ax.plot([cd[a]], [cd[b]], "*", color="red", ms=10)
            ax.set_xlabel(names[0])
            ax.set_ylabel(names[1])
            ax.grid(True, alpha=0.3)
            ax.set_title(f"PBVS, noise {level:g} {unit}: camera paths", fontsize=9)
    ax = fig.add_subplot(gs[0, n])
    xs = list(levels[1:])
    for j, (law, style) in enumerate((("pbvs", "o-"), ("ibvs", "s--"))):
        ref = paths[law][levels[0]][0]
        ys = [1e3 * float(scatter_from(ref, paths[law][lv]).max()) for lv in xs]
        ax.plot(xs, ys, style, color=F.law_color(j + 1), label=f"{law.upper()} camera-path scatter (max RMS)")
    ax.set_xlabel(f"noise ({unit})")
    ax.set_ylabel("mm")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("trajectory scatter", fontsize=10)
    ax = fig.add_subplot(gs[1, n])
    ax.plot(xs, [statics[lv].translation_rms_mm for lv in xs], "o-", color="black", label="translation RMS (mm)")
    ax.plot(xs, [statics[lv].rotation_rms_deg for lv in xs], "s-", color="0.45", label="rotation RMS (deg)")
    ax.plot(xs, [statics[lv].rotation_max_deg for lv in xs], "^:", color="0.45", label="rotation max (deg)")
    ax.set_yscale("log")
    F.plain_log_ticks(ax)
    ax.set_xlabel(f"noise ({unit})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("pose estimate at the start (repeated draws)", fontsize=10)
    fig.suptitle(f"Claim 3: PBVS on a planar target under image noise ({scenario.features} features; dashed: "
                 "noise-free path, star: desired camera)", fontsize=12)
    fig.subplots_adjust(left=0.04, right=0.98, top=0.9, bottom=0.08, wspace=0.35, hspace=0.35)
    return F.save(fig, path)


def calibration(runs: Mapping[str, RecordedRun], reference_path: Any, path: Path) -> Path:
    """Claim 4: per calibration case, the image plane (the reference point's path thick black, its straight
    segment dotted) and the task error (x - x*, y - y*, log Z/Z*, theta-u)."""
    names = list(runs)
    fig = F.new_figure(4.6 * len(names), 8.5)
    for j, name in enumerate(names):
        run = runs[name]
        ax = fig.add_subplot(2, len(names), j + 1)
        F.image_plane(ax, run, f"{run.label}: {run.summary.status}", legend=(j == 0))
        ref = reference_path(run)
        ax.plot(ref[:, 0], ref[:, 1], "-", color="black", lw=2.2)
        ax.plot([ref[0, 0], ref[-1, 0]], [ref[0, 1], ref[-1, 1]], ":", color="white", lw=1.0)
        e = np.asarray(run.task_error, dtype=float).reshape(run.rec.n_frames, -1)
        F.two_axis_series(fig.add_subplot(2, len(names), len(names) + j + 1), run.rec.frame, e[:, :3], e[:, 3:],
                          (("x - x*", "y - y*", "log Z/Z*"), ("theta ux", "theta uy", "theta uz")),
                          ("x, y (normalized), log Z/Z*: solid", "theta-u (rad): dashed"),
                          f"{run.label}: task error e")
    mode = runs[names[0]].scenario.features
    fig.suptitle(f"Claim 4: 2 1/2 D (homography; black: the reference point's image path) under calibration errors "
                 f"({mode} features)", fontsize=12)
    fig.subplots_adjust(left=0.05, right=0.95, top=0.9, bottom=0.07, wspace=0.6, hspace=0.3)
    return F.save(fig, path)


#: The estimated over the true depth of the reference plane, as seed 003 writes it.
_D_RATIO = r"$\hat{d}^* / d^*$"


def stability(
    res: Any,
    path: Path,
    *,
    d_star_ratio_interval: Callable[[float], tuple[float, float]],
    paper: tuple[float, float, tuple[float, float]],
) -> Path:
    """Claim 5: the d^*/d* bounds against tau (as seed 003's Fig. 2), with the paper's example; the sweep's
    convergence rate against nu with the intervals shaded. ``d_star_ratio_interval``: the claim's bounds at a tau;
    ``paper``: the paper's example (tau, d in cm, the interval in cm)."""
    PAPER_TAU, PAPER_D_CM, PAPER_INTERVAL_CM = paper

    fig = F.new_figure(15.0, 5.8)
    ax = fig.add_subplot(1, 2, 1)
    taus = np.linspace(0.0, 1.0, 201)
    bounds = np.array([d_star_ratio_interval(t) for t in taus])
    ax.plot(taus, bounds[:, 1], "-", color="black", label=rf"upper bound of {_D_RATIO}")
    ax.plot(taus, bounds[:, 0], "--", color="black", label=rf"lower bound of {_D_RATIO}")
    ax.fill_between(taus, bounds[:, 0], bounds[:, 1], color="tab:green", alpha=0.12, label="stable (sufficient)")
    ax.plot([PAPER_TAU, PAPER_TAU], [x / PAPER_D_CM for x in PAPER_INTERVAL_CM], "k^", ms=7,
            label="seed 003's example (12, 211 cm at 50 cm)")
    ax.set_yscale("log")
    F.plain_log_ticks(ax)
    ax.set_xlabel(r"$\tau$ = tan(vision half-angle)")
    ax.set_ylabel(_D_RATIO)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("stability bounds for the estimated depth", fontsize=10)
    ax = fig.add_subplot(1, 2, 2)
    table = res.data.get("table", [])
    if table:
        r = np.array([t[0] for t in table])
        conv = np.array([t[1] / max(t[3], 1) for t in table])
        view = np.array([t[2] / max(t[3], 1) for t in table])
        n = max(t[3] for t in table)
        ax.plot(r, 100 * conv, "o-", label="converged (within 2,000 iterations)")
        ax.plot(r, 100 * view, "s--", label="converged, every corner in view all along")
        ax.set_title(rf"sweep: 2 1/2 D from {n} seeded starts per $\hat{{d}}^*/d^*$ (ideal)", fontsize=10)
    lo, hi = d_star_ratio_interval(PAPER_TAU)
    ax.axvspan(lo, hi, color="C2", alpha=0.12, label=rf"reconstructed interval, $\tau$ = {PAPER_TAU}")
    for k, x in enumerate(PAPER_INTERVAL_CM):
        ax.axvline(x / PAPER_D_CM, color="k", ls=":", lw=1.0, label="printed 0.24 - 4.22" if k == 0 else None)
    tau_cam = float(res.value("camera_tau"))
    lo_c, hi_c = d_star_ratio_interval(tau_cam)
    ax.axvspan(lo_c, hi_c, color="tab:blue", alpha=0.12, label=rf"interval, this camera ($\tau$ = {tau_cam:.3g})")
    ax.set_xscale("log")
    F.plain_log_ticks(ax, "x")
    ax.set_xlabel(_D_RATIO)
    ax.set_ylabel("% of runs")
    ax.set_ylim(-5, 105)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower center")
    fig.suptitle(r"Claim 5: $\hat{d}^*$ interval of global asymptotic stability (seed 003, eq. 37-38)", fontsize=12)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.88, bottom=0.1, wspace=0.22)
    return F.save(fig, path)


def path_planning(runs: Mapping[str, RecordedRun], reruns: Mapping[str, RecordedRun], path: Path, *,
                  plan_pixels: Callable[[RecordedRun], np.ndarray]) -> Path:
    """Claim 6: image planes of IBVS, PBVS (out-of-view continued when available) and the planned laws (plans
    dashed, ``plan_pixels`` of a run), the planned law's velocities, the camera paths in 3-D."""

    fig = F.new_figure(20.0, 10.0)
    gs = fig.add_gridspec(2, 4, width_ratios=(1.0, 1.0, 1.0, 1.25))
    shown = [("ibvs-current", 0, 0), ("ibvs-desired", 0, 1), ("pbvs", 0, 2), ("planned-known", 1, 0),
             ("planned", 1, 1), ("planned-errors", 1, 2)]
    for name, r, c in shown:
        run = reruns.get(name, runs[name])
        planned = None
        if run.plan is not None:
            plan = plan_pixels(run)
            planned = plan
        title = f"{name}: {runs[name].summary.status}"
        if name in reruns:
            title += f" (continued: {reruns[name].summary.status})"
        F.image_plane(fig.add_subplot(gs[r, c]), run, title, planned=planned, legend=(r == 0 and c == 0))
    ax = fig.add_subplot(gs[:, 3], projection="3d")
    paths = [(name, F.run_camera_path(reruns.get(name, runs[name]))) for name, _, _ in shown]
    first = runs["planned"]
    F.camera_paths_3d(ax, paths, first.scenario.target.model.points, first.scenario.pose.desired.cMo)
    mode = first.scenario.features
    fig.suptitle(f"Claim 6: seed 002's displacement, classical laws vs planned image trajectories ({mode} features; "
                 "dashed: the plans)", fontsize=12)
    fig.subplots_adjust(left=0.04, right=0.98, top=0.92, bottom=0.06, wspace=0.28, hspace=0.28)
    return F.save(fig, path)


def straight_path(runs: Mapping[str, RecordedRun], path: Path, *,
                  nearest_border_corners: Callable[[RecordedRun], np.ndarray]) -> Path:
    """Claim 7: image planes of hybrid-t (nearest border, centroid) and PBVS from the same start, their camera
    paths in 3-D, and the nearest-border run's velocity (jumps where the reference point changes, the corner
    ``nearest_border_corners`` of the run)."""
    fig = F.new_figure(19.0, 9.5)
    gs = fig.add_gridspec(2, 4, width_ratios=(1.0, 1.0, 1.0, 1.2))
    titles = {"nearest-border": "hybrid-t, point nearest the border", "centroid": "hybrid-t, centroid",
              "pbvs": "PBVS"}
    for j, (name, run) in enumerate(runs.items()):
        F.image_plane(fig.add_subplot(gs[0, j]), run, f"{titles.get(name, name)}: {run.summary.status}",
                      legend=(j == 0))
    nb = runs["nearest-border"]
    F.velocity_panel(fig.add_subplot(gs[1, 0:2]), nb, "hybrid-t, nearest border: velocity")
    ax = fig.add_subplot(gs[1, 2])
    ax.step(nb.rec.frame, nearest_border_corners(nb), where="post", lw=0.8)
    ax.set_yticks(range(nb.rec.n_points))
    ax.set_xlabel("iteration")
    ax.set_ylabel("corner")
    ax.set_title("reference point (nearest the border)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax3 = fig.add_subplot(gs[:, 3], projection="3d")
    paths = [(titles.get(n, n), F.camera_in_target(r.cMo)) for n, r in runs.items()]
    F.camera_paths_3d(ax3, paths, nb.scenario.target.model.points, nb.scenario.pose.desired.cMo)
    fig.suptitle(f"Claim 7: 2 1/2 D second form (t, x, y, theta-u_z) ({nb.scenario.features} features)", fontsize=12)
    fig.subplots_adjust(left=0.04, right=0.98, top=0.92, bottom=0.07, wspace=0.42, hspace=0.3)
    return F.save(fig, path)
