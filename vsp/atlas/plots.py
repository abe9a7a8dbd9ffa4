"""Figures of an atlas (matplotlib, Agg): success-rate maps, outcome-class bars, path-length distributions."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter

from vsp.atlas.outcome import CONVERGED, INVALID_START, OUTCOMES
from vsp.atlas.results import MIN_STRAIGHT_LINE_M
from vsp.atlas.sweep import Sweep

#: How a success-rate cell without any run is drawn (and named in the legend).
_NO_RUN_FACE, _NO_RUN_EDGE, _NO_RUN_HATCH = "0.88", "0.6", "///"

_OUTCOME_COLOURS = {
    "converged": "#2a9d3f",
    "target_lost": "#e9a23b",
    "local_minimum": "#8e44ad",
    "singular": "#d62728",
    "diverged": "#1f3b73",
    "max_iterations": "#7f7f7f",
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _edges(sweep: Sweep, values: Sequence[float], name: str, n_random: int) -> np.ndarray:
    """Bin edges: one bin per grid value (grid sampling), else ``n_random`` equal bins over the sampled range."""
    p = sweep.poses
    lo, hi = getattr(p, name)
    steps = p.rotation_steps if name == "rotation_deg" else p.distance_steps
    if p.sampling == "grid" and steps > 1:
        centres = np.linspace(lo, hi, steps)
        half = (centres[1] - centres[0]) / 2.0
        return np.concatenate([centres - half, [centres[-1] + half]])
    if hi <= lo:
        return np.array([lo - 0.5 * max(abs(lo), 1e-3) * 0.1, hi + 0.5 * max(abs(hi), 1e-3) * 0.1])
    return np.linspace(lo, hi, n_random + 1)


def success_rate_maps(sweep: Sweep, rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Success rate over (rotation angle, distance): one panel per law, one row of panels per error model."""
    plt = _pyplot()
    fig = success_rate_figure(sweep, rows)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def success_rate_figure(sweep: Sweep, rows: Sequence[dict[str, Any]]) -> Any:
    """The figure of :func:`success_rate_maps` (a cell without a valid start hatched, named in the legend)."""
    plt = _pyplot()
    rows = [r for r in rows if r["outcome"] != INVALID_START]
    r_edges = _edges(sweep, [r["rotation_deg"] for r in rows], "rotation_deg", 12)
    d_edges = _edges(sweep, [r["distance_m"] for r in rows], "distance_m", 6)
    n_l, n_e = len(sweep.laws), len(sweep.errors)
    fig, axes = plt.subplots(n_e, n_l, figsize=(2.9 * n_l + 1.4, 2.7 * n_e + 1.1), squeeze=False, sharex=True,
                             sharey=True, constrained_layout=True)
    image = None
    for ei, err in enumerate(sweep.errors):
        for li, law in enumerate(sweep.laws):
            ax = axes[ei][li]
            g = [r for r in rows if r["law"] == law.label and r["errors"] == err.label]
            rot = np.array([r["rotation_deg"] for r in g], dtype=float)
            dist = np.array([r["distance_m"] for r in g], dtype=float)
            ok = np.array([r["outcome"] == CONVERGED for r in g], dtype=float)
            total, _, _ = np.histogram2d(dist, rot, bins=[d_edges, r_edges])
            good, _, _ = np.histogram2d(dist, rot, bins=[d_edges, r_edges], weights=ok)
            with np.errstate(invalid="ignore", divide="ignore"):
                rate = np.where(total > 0, good / total, np.nan)
            # A cell without a run (no sampled start there was valid) shows the hatched background, not white.
            ax.set_facecolor(_NO_RUN_FACE)
            ax.add_patch(Rectangle((r_edges[0], d_edges[0]), r_edges[-1] - r_edges[0], d_edges[-1] - d_edges[0],
                                   fill=False, hatch=_NO_RUN_HATCH, edgecolor=_NO_RUN_EDGE, lw=0, zorder=0))
            image = ax.pcolormesh(r_edges, d_edges, rate, vmin=0.0, vmax=1.0, cmap="viridis", shading="flat",
                                  zorder=1)
            if ei == 0:
                ax.set_title(law.label, fontsize=11)
            if li == 0:
                ax.set_ylabel(f"{err.label}\ndistance (m)", fontsize=10)
            if ei == n_e - 1:
                ax.set_xlabel("rotation (deg)", fontsize=10)
            ax.tick_params(labelsize=9)
    if image is not None:
        bar = fig.colorbar(image, ax=axes, shrink=0.8)
        bar.set_label("success rate (converged / valid starts)", fontsize=10)
        bar.ax.tick_params(labelsize=9)
    no_run = Patch(facecolor=_NO_RUN_FACE, edgecolor=_NO_RUN_EDGE, hatch=_NO_RUN_HATCH,
                   label="no valid start in the cell (no run)")
    fig.legend(handles=[no_run], loc="outside lower center", fontsize=10, frameon=False)
    fig.suptitle(f"{sweep.name}: converged fraction", fontsize=12)
    return fig


def outcome_bars(sweep: Sweep, rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Stacked bars of the outcome classes, one bar per law x error model."""
    plt = _pyplot()
    labels, fractions = [], []
    for err in sweep.errors:
        for law in sweep.laws:
            g = [r for r in rows if r["law"] == law.label and r["errors"] == err.label
                 and r["outcome"] != INVALID_START]
            n = max(len(g), 1)
            labels.append(f"{law.label}\n{err.label}" if len(sweep.errors) > 1 else law.label)
            fractions.append([sum(r["outcome"] == o for r in g) / n for o in OUTCOMES])
    f = np.array(fractions).reshape(len(labels), len(OUTCOMES))
    fig, ax = plt.subplots(figsize=(max(5.0, 0.75 * len(labels) + 2.5), 3.8), constrained_layout=True)
    bottom = np.zeros(len(labels))
    x = np.arange(len(labels))
    for j, o in enumerate(OUTCOMES):
        ax.bar(x, f[:, j], bottom=bottom, color=_OUTCOME_COLOURS[o], label=o.replace("_", " "), width=0.75)
        bottom += f[:, j]
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=9, rotation=45 if len(labels) > 6 else 0,
                       ha="right" if len(labels) > 6 else "center")
    ax.set_ylabel("fraction of runs", fontsize=10)
    ax.set_ylim(0, 1)
    ax.tick_params(axis="y", labelsize=9)
    ax.legend(fontsize=9, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.25 if len(labels) > 6 else -0.12))
    ax.set_title(f"{sweep.name}: outcome classes", fontsize=12)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def path_length_distribution(sweep: Sweep, rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Cumulative distribution of camera path length / straight-line distance over converged runs, one curve per
    law, one panel per error model (runs whose straight line is shorter than :data:`MIN_STRAIGHT_LINE_M` left out)."""
    plt = _pyplot()
    n_e = len(sweep.errors)
    fig, axes = plt.subplots(1, n_e, figsize=(4.8 * n_e, 3.6), squeeze=False, sharey=True, constrained_layout=True)
    conv = [
        r for r in rows
        if r["outcome"] == CONVERGED and math.isfinite(r["path_ratio"]) and r["straight_line_m"] >= MIN_STRAIGHT_LINE_M
    ]
    for ei, err in enumerate(sweep.errors):
        ax = axes[0][ei]
        for law in sweep.laws:
            x = np.sort([r["path_ratio"] for r in conv if r["law"] == law.label and r["errors"] == err.label])
            if len(x):
                y = np.arange(1, len(x) + 1) / len(x)
                ax.step(np.maximum(x, 1.0), y, where="post", label=f"{law.label} (median {np.median(x):.2f})",
                        linewidth=1.2)
        ax.set_xscale("log")
        ax.set_xlim(1.0, None)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _pos: f"{v:g}" if f"{v:g}"[0] in "25" else ""))
        ax.set_xlabel("camera path / straight line", fontsize=10)
        ax.set_title(err.label, fontsize=11)
        ax.tick_params(labelsize=9)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # no converged run: no curve to name
            ax.legend(fontsize=9, loc="lower right")
    axes[0][0].set_ylabel("fraction of converged runs", fontsize=10)
    fig.suptitle(f"{sweep.name}: camera path length (cumulative)", fontsize=12)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def all_plots(sweep: Sweep, rows: Sequence[dict[str, Any]], out_dir: str | Path) -> list[Path]:
    """The three figures into ``out_dir`` (``success_rate.png``, ``outcomes.png``, ``path_length.png``)."""
    d = Path(out_dir)
    return [
        success_rate_maps(sweep, rows, d / "success_rate.png"),
        outcome_bars(sweep, rows, d / "outcomes.png"),
        path_length_distribution(sweep, rows, d / "path_length.png"),
    ]
