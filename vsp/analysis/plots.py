"""The figures of a servo run (as the seed papers draw them), from a :class:`~vsp.analysis.recording.Recording`.

One figure, four panels:

- the image plane: every point's path (start: hollow circle, end: filled square), the desired positions (red
  crosses), the planned path s*(t) when there is one (dashed), the image border; y axis pointing down as in the
  image;
- the feature error s - s* (pixels) against the iteration;
- the translational velocity (vx, vy, vz; m/s) and the rotational velocity (wx, wy, wz; rad/s) against the iteration.

Curves are labelled where they start (no legend to hunt through). Rendering uses matplotlib's Agg canvas
directly, so importing this module never touches pyplot's global state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from vsp.analysis.recording import Recording

#: Size of the saved figure: FIGSIZE_IN inches at DPI dots per inch (1200 x 760 pixels).
FIGSIZE_IN = (12.0, 7.6)
DPI = 100

_VEL_COLORS = ("tab:red", "tab:green", "tab:blue")
_MAX_LABELLED_CURVES = 8


def _spread(values: list[float], min_gap: float) -> list[float]:
    """Positions close to ``values`` (same order), at least ``min_gap`` apart."""
    if not values:
        return []
    order = np.argsort(values)
    out = np.asarray(values, dtype=float)[order]
    for i in range(1, len(out)):
        out[i] = max(out[i], out[i - 1] + min_gap)
    shift = (np.mean(np.asarray(values)[order]) - np.mean(out))  # keep the group centred where the curves are
    out = out + shift
    result = np.empty_like(out)
    result[order] = out
    return result.tolist()


def _label_starts(ax: Axes, x0: float, ys: list[float], labels: list[str], colors: list[Any]) -> None:
    """Write each curve's label left of its first point, spread so labels do not overlap."""
    finite = [(y, lab, c) for y, lab, c in zip(ys, labels, colors, strict=False) if np.isfinite(y)]
    if not finite:
        return
    lo, hi = ax.get_ylim()
    gap = abs(hi - lo) * 0.065
    placed = _spread([y for y, _, _ in finite], gap)
    for (y, lab, c), yp in zip(finite, placed, strict=False):
        ax.annotate(
            lab,
            xy=(x0, y),
            xytext=(x0, yp),
            textcoords="data",
            ha="right",
            va="center",
            color=c,
            fontsize=8,
            xycoords="data",
            annotation_clip=False,
        )


def _image_plane(ax: Axes, rec: Recording) -> None:
    width = height = None
    if rec.scenario is not None:
        cam = rec.scenario.get("camera", {})
        width, height = cam.get("width"), cam.get("height")
    colors = [f"C{i % 10}" for i in range(rec.n_points)]
    for i in range(rec.n_points):
        uv = rec.uv[:, i]
        ok = np.isfinite(uv[:, 0])
        if not np.any(ok):
            continue
        path = uv[ok]
        ax.plot(path[:, 0], path[:, 1], "-", color=colors[i], lw=1.2)
        ax.plot(*path[0], "o", mfc="none", mec=colors[i], ms=7, mew=1.5)
        ax.plot(*path[-1], "s", color=colors[i], ms=5)
        ax.annotate(f"p{i}", path[0], xytext=(5, 5), textcoords="offset points", color=colors[i], fontsize=8)
        if rec.uv_plan is not None:
            plan = rec.uv_plan[:, i]
            okp = np.isfinite(plan[:, 0])
            ax.plot(plan[okp, 0], plan[okp, 1], "--", color=colors[i], lw=0.9, alpha=0.8)
    star = rec.uv_star[np.isfinite(rec.uv_star[:, 0, 0])] if rec.n_frames else np.zeros((0, rec.n_points, 2))
    if len(star):
        s = star[-1]
        ax.plot(s[:, 0], s[:, 1], "x", color="red", ms=9, mew=2)
    pts = [rec.uv[np.isfinite(rec.uv)].reshape(-1)]
    if width and height:
        ax.add_patch(Rectangle((-0.5, -0.5), width, height, fill=False, ec="black", lw=1.5))
        lo = np.array([-0.5, -0.5])
        hi = np.array([width - 0.5, height - 0.5])
    else:
        lo, hi = np.array([np.inf, np.inf]), np.array([-np.inf, -np.inf])
    data = rec.uv.reshape(-1, 2)
    data = data[np.isfinite(data[:, 0])]
    if len(star):
        data = np.vstack([data, star[-1]])
    if len(data):
        lo = np.minimum(lo, data.min(axis=0))
        hi = np.maximum(hi, data.max(axis=0))
    if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
        pad = 0.04 * (hi - lo).max()
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(hi[1] + pad, lo[1] - pad)  # y down, as in the image
    else:
        ax.invert_yaxis()
    del pts
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title("image plane")
    handles: list[Any] = [
        Line2D([], [], ls="none", marker="o", mfc="none", mec="0.3", label="start"),
        Line2D([], [], ls="none", marker="s", color="0.3", label="end"),
        Line2D([], [], ls="none", marker="x", color="red", mew=2, label="desired"),
    ]
    if width and height:
        handles.append(Rectangle((0, 0), 1, 1, fill=False, ec="black", label="image border"))
    if rec.uv_plan is not None:
        handles.append(Line2D([], [], ls="--", color="0.3", label="planned s*(t)"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=len(handles), fontsize=8,
              frameon=False, handlelength=1.5)


def _feature_error(ax: Axes, rec: Recording) -> None:
    it = rec.frame
    err = rec.feature_error_px
    if 2 * rec.n_points <= _MAX_LABELLED_CURVES:
        labels, colors, starts = [], [], []
        for i in range(rec.n_points):
            for c, (comp, ls) in enumerate((("u", "-"), ("v", "--"))):
                y = err[:, i, c]
                ax.plot(it, y, ls, color=f"C{i % 10}", lw=1.1)
                labels.append(f"{comp}{i}")
                colors.append(f"C{i % 10}")
                first = np.flatnonzero(np.isfinite(y))
                starts.append(float(y[first[0]]) if len(first) else np.nan)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title("feature error s - s* (px) of point i: ui solid, vi dashed")
        if len(it):
            _label_starts(ax, float(it[0]) - 0.01 * max(float(it[-1] - it[0]), 1.0), starts, labels, colors)
    else:
        norm = np.linalg.norm(err, axis=2)
        ax.plot(it, norm, color="0.75", lw=0.7)
        ax.plot(it, np.nanmax(norm, axis=1), color="black", lw=1.5)
        ax.set_title("feature error |s - s*| (px) per point (grey) and max (black)")
    ax.set_ylabel("px")
    ax.grid(True, alpha=0.3)


def _velocity(ax: Axes, rec: Recording, j0: int, names: tuple[str, str, str], unit: str) -> None:
    it = rec.frame
    starts = []
    for j, (_name, color) in enumerate(zip(names, _VEL_COLORS, strict=False)):
        y = rec.velocity[:, j0 + j]
        ax.plot(it, y, color=color, lw=1.2)
        first = np.flatnonzero(np.isfinite(y))
        starts.append(float(y[first[0]]) if len(first) else np.nan)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel(unit)
    ax.grid(True, alpha=0.3)
    if len(it):
        _label_starts(ax, float(it[0]) - 0.01 * max(float(it[-1] - it[0]), 1.0), starts, list(names),
                      list(_VEL_COLORS))


def make_figure(rec: Recording, title: str | None = None) -> Figure:
    """The four-panel figure of ``rec`` (not saved; see :func:`save_plot`)."""
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(3, 2, width_ratios=(1.15, 1.0), left=0.06, right=0.98, top=0.91, bottom=0.08,
                          wspace=0.18, hspace=0.32)
    ax_img = fig.add_subplot(gs[:, 0])
    ax_err = fig.add_subplot(gs[0, 1])
    ax_v = fig.add_subplot(gs[1, 1], sharex=ax_err)
    ax_w = fig.add_subplot(gs[2, 1], sharex=ax_err)
    _image_plane(ax_img, rec)
    _feature_error(ax_err, rec)
    _velocity(ax_v, rec, 0, ("vx", "vy", "vz"), "m/s")
    ax_v.set_title("translational velocity v (m/s), camera frame")
    _velocity(ax_w, rec, 3, ("wx", "wy", "wz"), "rad/s")
    ax_w.set_title("rotational velocity w (rad/s), camera frame")
    ax_w.set_xlabel("iteration")
    if len(rec.frame):
        span = max(float(rec.frame[-1] - rec.frame[0]), 1.0)
        ax_err.set_xlim(float(rec.frame[0]) - 0.06 * span, float(rec.frame[-1]) + 0.01 * span)
    if title is None:
        sc = rec.scenario or {}
        status = (rec.header.summary or {}).get("status", "no summary")
        title = f"{sc.get('name', rec.path.stem)}: law {sc.get('law', '?')}, {rec.n_frames} frames, {status}"
        if rec.report.lost:
            title += " (recording incomplete)"
    fig.suptitle(title, fontsize=12)
    return fig


def save_plot(rec: Recording, path: str | Path, title: str | None = None) -> tuple[int, int]:
    """Save the figure of ``rec`` as PNG; returns its (width, height) in pixels."""
    fig = make_figure(rec, title)
    fig.savefig(path, format="png", dpi=DPI)
    w, h = fig.canvas.get_width_height()
    return int(w), int(h)
