"""Figures as people read them: panels that do not overlap, one axis per unit, plain log ticks, one palette per
meaning, atlas cells without a run named, a what-if replay's plot titled with the replayed law."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import vsp
import vsp.reproduce.figures as F
from vsp.atlas import loads_sweep
from vsp.atlas.plots import success_rate_figure
from vsp.cli.trajectories import _replay_title

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"


def _fake_run(n: int = 50) -> SimpleNamespace:
    it = np.arange(n)
    decay = np.exp(-it / 10.0)[:, None]
    velocity = np.hstack([0.02 * decay * [1, -1, 0.5], 1.5 * decay * [0.2, -0.4, 1.0]])  # m/s small, rad/s large
    return SimpleNamespace(rec=SimpleNamespace(frame=it, velocity=velocity))


def _height_of_zero(ax) -> float:
    lo, hi = ax.get_ylim()
    return -lo / (hi - lo)


def test_velocity_panel_puts_m_per_s_and_rad_per_s_on_two_axes_with_one_zero():
    fig = F.new_figure(5, 4)
    ax = fig.add_subplot(1, 1, 1)
    ax2 = F.velocity_panel(ax, _fake_run(), "velocity")
    assert [ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith("_")] == ["vx", "vy", "vz"]
    assert [ln.get_label() for ln in ax2.get_lines() if not ln.get_label().startswith("_")] == ["wx", "wy", "wz"]
    assert "m/s" in ax.get_ylabel() and "rad/s" in ax2.get_ylabel()
    assert _height_of_zero(ax) == pytest.approx(_height_of_zero(ax2))
    lo, hi = ax.get_ylim()
    assert hi - lo < 0.1  # the m/s axis is scaled to the m/s curves, not to the rad/s ones


def test_rounding_noise_is_drawn_as_zero_not_zoomed_into():
    run = _fake_run()
    run.rec.velocity[:, :3] = 1e-16 * np.random.default_rng(0).standard_normal((50, 3))
    fig = F.new_figure(5, 4)
    ax = fig.add_subplot(1, 1, 1)
    F.velocity_panel(ax, run)
    lo, hi = ax.get_ylim()
    assert hi - lo >= F.ZERO_AXIS_SPAN


def test_log_axes_read_as_plain_numbers():
    fig = F.new_figure(5, 4)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0.2, 6.0], [0.2, 6.0])
    ax.set_yscale("log")
    F.plain_log_ticks(ax)
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert labels and all("10^" not in t and "times" not in t and "$" not in t for t in labels)
    assert {"0.5", "1", "2", "5"} <= set(labels)


def test_points_and_laws_have_palettes_of_their_own():
    assert not set(F.POINT_COLORS) & set(F.LAW_COLORS)
    assert not set(F.AXIS_COLORS) & (set(F.POINT_COLORS) | set(F.LAW_COLORS))
    assert F.point_color(9) == F.point_color(1) and F.law_color(0) != F.point_color(0)


def _panel_boxes(fig) -> list:
    """The tight box (labels included) of each panel: an axes with its twins."""
    renderer = fig.canvas.get_renderer()
    groups: dict[tuple, object] = {}
    for ax in fig.axes:
        key = tuple(np.round(ax.get_position().bounds, 4))
        box = ax.get_tightbbox(renderer)
        groups[key] = box if key not in groups else type(box).union([groups[key], box])
    return list(groups.values())


def test_claim1_figure_panels_and_their_labels_do_not_overlap(tmp_path, monkeypatch):
    from vsp.reproduce import reproduce_claim

    figures = []
    real_save = F.save
    monkeypatch.setattr(F, "save", lambda fig, path: (figures.append(fig), real_save(fig, path))[1])
    reproduce_claim(1, "ideal", tmp_path, quick=True, workers=1)
    assert figures
    fig = figures[0]
    fig.canvas.draw()
    boxes = _panel_boxes(fig)
    assert len(boxes) == 8
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            overlap_x = min(a.x1, b.x1) - max(a.x0, b.x0)
            overlap_y = min(a.y1, b.y1) - max(a.y0, b.y0)
            assert overlap_x <= 0 or overlap_y <= 0, (a, b)


SWEEP = """
name = "cells"
scenario = "default"
[poses]
count = 3
distance_m = [0.4, 0.7]
rotation_deg = [0.0, 90.0]
[[laws]]
label = "cur"
law = "ibvs"
[[errors]]
label = "none"
"""


def test_atlas_cells_without_a_run_are_hatched_and_named_not_white():
    sweep = loads_sweep(SWEEP)
    rows = [{"law": "cur", "errors": "none", "outcome": "converged", "rotation_deg": 10.0, "distance_m": 0.45}]
    fig = success_rate_figure(sweep, rows)
    legend_texts = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert any("no valid start" in t for t in legend_texts)
    ax = fig.axes[0]
    assert ax.get_facecolor()[:3] != (1.0, 1.0, 1.0)
    assert any(getattr(p, "get_hatch", lambda: None)() for p in ax.patches)
    assert ax.title.get_fontsize() >= 10 and ax.xaxis.label.get_fontsize() >= 9


def test_a_what_if_replay_plot_is_titled_with_the_replayed_law(tmp_path):
    out = tmp_path / "pbvs.mcap"
    vsp.replay(RECORDINGS / "ibvs.mcap", law="pbvs", out=out)
    title = _replay_title(vsp.analysis.load_recording(out, source="replay"))
    assert "what-if replay of ibvs.mcap" in title and "law pbvs" in title and "law ibvs" not in title
