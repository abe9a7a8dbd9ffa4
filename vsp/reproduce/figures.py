"""Figure panels for the reproductions (matplotlib on its Agg canvas; no pyplot global state).

Panels take a matplotlib ``Axes`` and the data of a run: the image plane as the seeds draw it (start: hollow circle,
end: filled square, desired: red cross, image border), time series against the iteration, camera paths in the
target frame (3-D), and a figure writer. Kept apart from the measuring code, which never imports matplotlib.

One palette, one meaning: feature points (and lines) are coloured by :func:`point_color`, laws and runs by
:func:`law_color`, the x/y/z components of a velocity or an error in red/green/blue (:data:`AXIS_COLORS`, the
translation solid, the rotation dashed). Quantities of different units get an axis each (:func:`two_axis_series`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from mpl_toolkits.mplot3d.axes3d import Axes3D  # type: ignore[import-untyped]
from numpy.typing import NDArray

from vsp.geometry import inverse
from vsp.reproduce.runs import RecordedRun

Array = NDArray[np.float64]

DPI = 100

#: Feature points and lines (Dark2): point i is ``POINT_COLORS[i % 8]`` in every panel of every figure.
POINT_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#666666")
#: Laws and runs (Okabe-Ito, black first).
LAW_COLORS = ("#000000", "#0072b2", "#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00", "#f0e442")
#: x, y, z components (of v and w, of t and theta-u).
AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


def point_color(i: int) -> str:
    """The colour of feature point (or line) ``i``."""
    return POINT_COLORS[i % len(POINT_COLORS)]


def law_color(j: int) -> str:
    """The colour of the ``j``-th law (or run) of a panel."""
    return LAW_COLORS[j % len(LAW_COLORS)]


def plain_log_ticks(ax: Axes, which: str = "y") -> None:
    """Log-axis tick labels as plain numbers (``0.5``, ``2``, ``10``), not ``5x10^-1`` or ``10^0``."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis = ax.yaxis if which == "y" else ax.xaxis
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def new_figure(width_in: float, height_in: float) -> Figure:
    """An empty figure on an Agg canvas."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG (the directory is created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)
    return path


def image_plane(
    ax: Axes,
    run: RecordedRun,
    title: str = "",
    highlight: int | None = None,
    planned: Array | None = None,
    straight: bool = False,
    legend: bool = False,
    zoom: bool = False,
) -> None:
    """The image-plane trajectories of ``run``'s points.

    Parameters
    ----------
    highlight:
        Index of a point drawn thicker (the 2 1/2 D reference point).
    planned:
        (n, N, 2) planned pixels to draw dashed (law ``planned``).
    straight:
        Also draw the straight segment from each point's start to its end (dotted).
    zoom:
        Frame the points only (else the whole image, border included).
    """
    rec = run.rec
    cam = run.scenario.camera
    ax.add_patch(Rectangle((-0.5, -0.5), cam.width, cam.height, fill=False, ec="black", lw=1.2))
    for i in range(rec.n_points):
        uv = rec.uv[:, i]
        ok = np.isfinite(uv[:, 0])
        color = point_color(i)
        if planned is not None:
            pl = planned[:, i]
            okp = np.isfinite(pl[:, 0])
            ax.plot(pl[okp, 0], pl[okp, 1], "--", color=color, lw=0.9, alpha=0.7)
        if not np.any(ok):
            continue
        path = uv[ok]
        lw = 2.4 if highlight == i else 1.1
        ax.plot(path[:, 0], path[:, 1], "-", color=color, lw=lw)
        if straight:
            ax.plot([path[0, 0], path[-1, 0]], [path[0, 1], path[-1, 1]], ":", color="0.4", lw=0.8)
        ax.plot(*path[0], "o", mfc="none", mec=color, ms=6, mew=1.3)
        ax.plot(*path[-1], "s", color=color, ms=4)
    star = rec.uv_star[0] if rec.n_frames else np.zeros((0, 2))
    ax.plot(star[:, 0], star[:, 1], "x", color="red", ms=8, mew=2)
    ax.plot([cam.u0], [cam.v0], "+", color="0.5", ms=8)
    data = [] if zoom else [np.array([[-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5]])]
    data.append(star)
    pts = rec.uv.reshape(-1, 2)
    data.append(pts[np.isfinite(pts[:, 0])])
    if planned is not None:
        pl = planned.reshape(-1, 2)
        data.append(pl[np.isfinite(pl[:, 0])])
    allp = np.vstack(data)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = (0.08 if zoom else 0.04) * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(hi[1] + pad, lo[1] - pad)  # y down, as in the image
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title(title or run.label, fontsize=10)
    if legend:
        handles = [
            Line2D([], [], ls="none", marker="o", mfc="none", mec="0.3", label="start"),
            Line2D([], [], ls="none", marker="s", color="0.3", label="end"),
            Line2D([], [], ls="none", marker="x", color="red", mew=2, label="desired"),
            Line2D([], [], ls="none", marker="+", color="0.5", label="principal point"),
        ]
        if planned is not None:
            handles.append(Line2D([], [], ls="--", color="0.3", label="planned"))
        ax.legend(handles=handles, fontsize=7, loc="best", framealpha=0.8)


def series(
    ax: Axes,
    x: NDArray[np.floating] | NDArray[np.integer],
    ys: Array,
    labels: Sequence[str] | None = None,
    title: str = "",
    ylabel: str = "",
    xlabel: str = "iteration",
    logy: bool = False,
    styles: Sequence[str] | None = None,
    colors: Sequence[str] | None = None,
) -> None:
    """Curves ``ys`` (n, k) against ``x`` (n,), labelled in a small legend (``colors``: one per curve; default
    the law palette)."""
    ys = np.asarray(ys, dtype=float).reshape(len(x), -1)
    for j in range(ys.shape[1]):
        style = styles[j] if styles is not None else "-"
        color = colors[j] if colors is not None else law_color(j)
        ax.plot(x, ys[:, j], style, lw=1.1, color=color, label=labels[j] if labels else None)
    if logy:
        ax.set_yscale("log")
    else:
        ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if labels:
        ax.legend(fontsize=7, ncol=min(len(labels), 4), loc="best", framealpha=0.8)


#: Curves whose values all stay below this (SI units) are rounding noise around 0: their axis spans
#: +-ZERO_AXIS_SPAN instead of zooming into the noise.
NUMERICAL_ZERO = 1e-9
ZERO_AXIS_SPAN = 1e-3


def _span(values: Array) -> tuple[float, float]:
    """The range of the finite ``values`` with 0 in it (+-ZERO_AXIS_SPAN for rounding noise around 0)."""
    finite = values[np.isfinite(values)]
    if not finite.size or float(np.abs(finite).max()) < NUMERICAL_ZERO:
        return -ZERO_AXIS_SPAN, ZERO_AXIS_SPAN
    return min(float(finite.min()), 0.0), max(float(finite.max()), 0.0)


def _common_zero(*axes_values: tuple[Axes, Array]) -> None:
    """Limits for each axes that hold its values and put 0 at the same height on all of them (the zero line of a
    twin-axis panel is then one line)."""
    spans = [_span(v) for _, v in axes_values]
    f = max(-lo / (hi - lo) for lo, hi in spans)  # where 0 sits, from the bottom: the lowest of them
    f = min(max(f, 0.05), 0.95)
    for (a, _), (lo, hi) in zip(axes_values, spans, strict=True):
        r = 1.06 * max(-lo / f, hi / (1.0 - f))
        a.set_ylim(-f * r, (1.0 - f) * r)


def two_axis_series(
    ax: Axes,
    x: NDArray[np.floating] | NDArray[np.integer],
    left: Array,
    right: Array,
    labels: tuple[Sequence[str], Sequence[str]],
    units: tuple[str, str],
    title: str = "",
    xlabel: str = "iteration",
) -> Axes:
    """Two groups of x/y/z curves of different units against ``x``: ``left`` (n, 3) solid on the left axis,
    ``right`` (n, 3) dashed on a right axis of its own, both axes with their zero at the same height; one legend.
    Returns the right axes."""
    left = np.asarray(left, dtype=float).reshape(len(x), -1)
    right = np.asarray(right, dtype=float).reshape(len(x), -1)
    ax2 = ax.twinx()
    lines = []
    for j in range(left.shape[1]):
        lines += ax.plot(x, left[:, j], "-", lw=1.2, color=AXIS_COLORS[j % 3], label=labels[0][j])
    for j in range(right.shape[1]):
        lines += ax2.plot(x, right[:, j], "--", lw=1.2, color=AXIS_COLORS[j % 3], label=labels[1][j])
    _common_zero((ax, left), (ax2, right))
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel(units[0])
    ax2.set_ylabel(units[1])
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(handles=lines, fontsize=7, ncol=2, loc="best", framealpha=0.8)
    return ax2


def velocity_panel(ax: Axes, run: RecordedRun, title: str = "") -> Axes:
    """Translational (m/s, solid, left axis) and rotational (rad/s, dashed, right axis) velocity of ``run``
    against the iteration; returns the right axes."""
    v = run.rec.velocity
    return two_axis_series(ax, run.rec.frame, v[:, :3], v[:, 3:], (("vx", "vy", "vz"), ("wx", "wy", "wz")),
                           ("v (m/s): solid", "w (rad/s): dashed"), title or "velocity")


def camera_in_target(cMo: Array) -> Array:
    """(n, 3) camera centres in the target frame for (n, 4, 4) poses cMo."""
    cMo = np.asarray(cMo, dtype=float).reshape(-1, 4, 4)
    R = cMo[:, :3, :3]
    t = cMo[:, :3, 3]
    return -np.einsum("nji,nj->ni", R, t)


def camera_paths_3d(
    ax: Axes3D,
    paths: Iterable[tuple[str, Array]],
    target_points: Array,
    desired_cMo: Array,
    title: str = "camera path (target frame)",
    colors: Sequence[str] | None = None,
    linewidth: float = 1.4,
    legend: bool = True,
) -> None:
    """Camera-centre paths (each (n, 3), target frame) in a 3-D axes, with the target and the desired camera.

    ``ax`` must be a 3-D axes (``fig.add_subplot(..., projection="3d")``).
    """
    P = np.asarray(target_points, dtype=float)
    loop = np.vstack([P[:4], P[:1]])
    ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], "-", color="black", lw=1.5)
    cd = inverse(desired_cMo)[:3, 3]
    ax.scatter([cd[0]], [cd[1]], [cd[2]], marker="*", s=80, color="red", label="desired camera")
    pts = [P, cd[None]]
    for j, (label, path) in enumerate(paths):
        path = np.asarray(path, dtype=float)
        path = path[np.all(np.isfinite(path), axis=1)]
        if not len(path):
            continue
        color = colors[j] if colors is not None else law_color(j)
        ax.plot(path[:, 0], path[:, 1], path[:, 2], "-", color=color, lw=linewidth, label=label or None)
        ax.scatter([path[0, 0]], [path[0, 1]], [path[0, 2]], marker="o", s=20, color=color)
        pts.append(path)
    allp = np.vstack(pts)
    mid = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.5 * float((allp.max(axis=0) - allp.min(axis=0)).max()) or 0.1
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title, fontsize=10)
    if legend:
        ax.legend(fontsize=7, loc="upper left")


def run_camera_path(run: RecordedRun) -> Array:
    """(n, 3) camera centres of a recorded run in the target frame."""
    return camera_in_target(run.rec.cMo_true)
