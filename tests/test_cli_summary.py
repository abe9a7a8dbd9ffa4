"""What ``vsp run`` prints for people: units that fit the size, the real-time numbers of a paced run, no line of
unknowns for sources without ground truth; the poses CSV names its units."""

from __future__ import annotations

import math
from pathlib import Path

from vsp.cli import main
from vsp.cli.run import format_summary
from vsp.pipeline.loop import RunSummary

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"


def _summary(**changes) -> RunSummary:
    base = dict(
        status="converged", iterations=250, final_error_px=0.01, final_translation_error_m=2e-4,
        final_rotation_error_deg=0.01, min_border_margin_px=60.0, camera_path_length_m=0.2,
        max_target_distance_m=0.56, min_target_distance_m=0.5, loop_rate_hz=150.0, recording="r.mcap", law="ibvs",
        scenario="default",
    )
    base.update(changes)
    return RunSummary(**base)


def test_a_source_without_ground_truth_prints_no_line_of_unknowns():
    nan = math.nan
    text = format_summary(_summary(status="end_of_stream", final_translation_error_m=nan,
                                   final_rotation_error_deg=nan, min_border_margin_px=math.inf,
                                   camera_path_length_m=nan, max_target_distance_m=-math.inf,
                                   min_target_distance_m=math.inf, source="ImageFolderSource"))
    assert "n/a" not in text
    assert "final image error" in text and "recording" in text
    assert "pose error" not in text and "target distance" not in text


def test_pose_errors_and_lengths_are_in_mm_below_a_metre_and_in_m_above():
    small = format_summary(_summary(final_translation_error_m=2e-4, camera_path_length_m=0.2))
    assert "final pose error      0.200 mm" in small and "camera path length    200.000 mm" in small
    large = format_summary(_summary(final_translation_error_m=2.5, camera_path_length_m=12.25))
    assert "final pose error      2.500 m," in large and "camera path length    12.250 m" in large


def test_a_paced_run_shows_its_drops_and_latency_percentiles():
    text = format_summary(_summary(realtime=True, target_rate_hz=30.0, achieved_rate_hz=29.7, frames_captured=303,
                                   dropped_frames=3, latency_ms={"p50": 12.34, "p99": 25.0, "max": 31.0}))
    assert "29.7 Hz achieved of 30.0 Hz; 3 of 303 frames dropped" in text
    assert "p50 12.3 ms, p99 25.0 ms, max 31.0 ms" in text
    batch = format_summary(_summary())
    assert "dropped" not in batch and "loop rate             150.0 Hz" in batch


def test_the_poses_csv_header_says_theta_u_is_in_radians(tmp_path, capsys):
    poses = tmp_path / "poses.csv"
    assert main(["trajectories", str(RECORDINGS / "ibvs.mcap"), "--poses", str(poses)]) == 0
    header = poses.read_text().splitlines()[0].split(",")
    tu = [c for c in header if "_tu" in c]
    assert len(tu) == 6 and all(c.endswith("_rad") for c in tu)
