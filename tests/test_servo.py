"""The default scenario servoes the camera to the desired pose through the full rendered pipeline."""

from __future__ import annotations

import numpy as np

from vsp.geometry import pose_error
from vsp.pipeline import run_scenario


def test_default_scenario_starts_far_and_converges_to_the_desired_pose(default_scenario, tmp_path):
    s = default_scenario
    t0, r0 = pose_error(s.pose.initial.cMo, s.pose.desired.cMo)
    assert t0 >= 0.10 and r0 >= 20.0  # the "at least 10 cm and 20 deg away"
    assert s.features == "rendered"
    summary = run_scenario(s, tmp_path / "run.mcap")
    assert summary.status == "converged"
    assert summary.final_translation_error_m < 1e-3
    assert summary.final_rotation_error_deg < 0.1
    assert summary.final_error_px < s.tolerance_px
    assert summary.min_border_margin_px > 0
    assert summary.iterations < s.max_iterations


def test_ideal_features_converge_to_the_same_pose_to_a_tenth_of_a_millimetre(default_scenario):
    summary = run_scenario(default_scenario.replace(features="ideal"))
    assert summary.status == "converged"
    assert summary.final_translation_error_m < 1e-4
    assert summary.final_rotation_error_deg < 0.01


def test_losing_the_target_stops_the_robot_and_ends_with_target_lost(default_scenario):
    """Frames go blank after frame 5: that frame's command is zero and the run ends "target_lost"."""
    from dataclasses import replace

    from vsp.pipeline import ServoLoop

    loop = ServoLoop(default_scenario)
    grab = loop.source.grab

    def blank_after_five():
        frame = grab()
        if frame.index >= 5:
            frame = replace(frame, image=np.full_like(frame.image, 90))
        return frame

    loop.source.grab = blank_after_five  # type: ignore[method-assign]
    sent = []
    send = loop.robot.send_velocity
    loop.robot.send_velocity = lambda v, dt: (sent.append(np.array(v)), send(v, dt))  # type: ignore[method-assign]
    summary = loop.run()
    assert summary.status == "target_lost"
    assert summary.iterations == 6
    assert len(sent) == 5 and np.linalg.norm(sent[-1]) > 0  # servoing until the loss, nothing sent after it


def test_a_point_behind_the_camera_is_reported_apart_and_the_margin_stays_that_of_the_frames_in_front():
    """IBVS with L(s*) on seed 002's displacement, points still measured outside the image: the camera turns until
    a corner passes behind it. The summary keeps the smallest margin of the frames with every point in front (a
    number, not null) and says separately that a point went behind the camera."""
    import json
    import math

    from vsp.layout import schemas
    from vsp.reproduce.runs import paper_scenario

    summary = run_scenario(paper_scenario("planning-ibvs-desired", "ideal", out_of_view="continue"))
    assert summary.status == "target_lost"
    assert summary.point_behind_camera is True
    assert math.isfinite(summary.min_border_margin_px) and summary.min_border_margin_px < 0.0
    payload = json.loads(summary.to_json())
    assert payload["min_border_margin_px"] == summary.min_border_margin_px
    import jsonschema

    jsonschema.validate(payload, schemas.SUMMARY)
    # a run that keeps every point in front says so
    calm = run_scenario(paper_scenario("rotation180-hybrid", "ideal"))
    assert calm.point_behind_camera is False and calm.min_border_margin_px > 0.0
