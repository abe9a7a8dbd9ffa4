"""The command line, called in-process."""

from __future__ import annotations

import json

from vsp.cli import main

SUMMARY_KEYS = {
    "status", "iterations", "final_error_px", "final_translation_error_m", "final_rotation_error_deg",
    "min_border_margin_px", "camera_path_length_m", "max_target_distance_m", "min_target_distance_m",
    "loop_rate_hz", "recording",
}


def test_run_json_prints_exactly_one_json_object_with_the_summary(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    code = main(["run", "default", "--out", str(out), "--json"])
    printed = capsys.readouterr().out
    summary = json.loads(printed)  # the whole of stdout is one JSON document
    assert code == 0
    assert SUMMARY_KEYS <= set(summary)
    assert summary["status"] == "converged" and summary["recording"] == str(out)
    assert out.stat().st_size > 0


def test_help_explains_every_subcommand_and_option(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "run" in text
    assert main(["run", "--help"]) == 0
    text = capsys.readouterr().out
    for option in ("--out", "--json", "scenario"):
        assert option in text


def test_a_bad_scenario_gives_one_line_and_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nlaw = "ibvs"\n')
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "missing key" in err[0]
    assert main(["run", str(tmp_path / "none.toml")]) == 2


def test_run_on_a_video_file_computes_and_records_a_command_per_frame(tmp_path, capsys):
    """--video: the frames come from a file (here rendered views written as MJPG); no robot moves."""
    import cv2

    from vsp.scenario import load_scenario
    from vsp.scenarios import resolve
    from vsp.source.synthetic import SyntheticCamera

    s = load_scenario(resolve("default"))
    camera = SyntheticCamera(s.camera.intrinsics, s.target.model)
    video = tmp_path / "views.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480), isColor=False)
    assert writer.isOpened()
    for _ in range(12):
        writer.write(camera.render(s.pose.initial.cMo))
    writer.release()
    out = tmp_path / "video.mcap"
    code = main(["run", "default", "--video", str(video), "--out", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and summary["status"] == "end_of_stream"  # not "converged": nothing moved the camera
    assert summary["frames"] == 12
    assert main(["check", str(out)]) == 0


def test_run_rejects_a_missing_video_and_a_non_positive_duration(tmp_path, capsys):
    assert main(["run", "default", "--video", str(tmp_path / "none.avi")]) == 2
    assert "no such video file" in capsys.readouterr().err
    assert main(["run", "default", "--max-duration", "0"]) == 2
    assert "--max-duration" in capsys.readouterr().err
