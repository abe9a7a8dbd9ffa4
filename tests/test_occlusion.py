"""Target lost: occluders and blank frames from the scenario's [occlusion] section.

The command is zero from the very frame the target is lost, servoing resumes when it is re-acquired, and past
``occlusion.lost_timeout_s`` the run ends with ``target_lost``. A multi-tag target partly hidden is servoed on its
visible tags.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from vsp.pipeline.loop import ServoLoop, StepResult
from vsp.pipeline.run import run_scenario
from vsp.replay import replay
from vsp.scenario import Scenario, ScenarioError, load_scenario, loads_scenario, scenario_from_dict
from vsp.scenarios import resolve

RATE_HZ = 30.0


def scenario(**changes: Any) -> Scenario:
    """The default scenario with top-level keys replaced and sections (dicts) merged."""
    data = load_scenario(resolve("default")).to_dict()
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return scenario_from_dict(data)


#: Four 9 cm tags in a square (12 cm between centres): the desired view shows tag 0 in the top-left quadrant.
FOUR_TAGS = {
    "family": "tag36h11",
    "tags": [{"id": i, "size": 0.09, "center": [x, y, 0.0]}
             for i, (x, y) in enumerate([(-0.06, -0.06), (0.06, -0.06), (0.06, 0.06), (-0.06, 0.06)])],
}
#: Starts 6 cm, 8 deg from the desired pose: the tags move less than their spacing during the runs.
NEAR_POSE = {"initial": {"t": [0.03, -0.02, 0.56], "tu_deg": [4.0, -4.0, 8.0]},
             "desired": {"t": [0.0, 0.0, 0.5], "tu_deg": [0.0, 0.0, 0.0]}}
#: The top-left part of the image where tag 0 is, from that start, during every run below, and no other tag is
#: (tag 1's corners stay right of u = 338 px, tag 3's below v = 219 px; measured on the ideal runs).
TOP_LEFT = [0.0, 0.0, 330.0, 212.0]


def run_recording_steps(s: Scenario) -> tuple[Any, list[StepResult]]:
    """Run ``s`` (batch, no recording) and keep every frame's StepResult."""
    loop = ServoLoop(s)
    steps: list[StepResult] = []
    process = loop.process

    def keep(frame):  # type: ignore[no-untyped-def]
        step = process(frame)
        steps.append(step)
        return step

    loop.process = keep  # type: ignore[method-assign]
    return loop.run(), steps


def in_interval(step: StepResult, start: float, end: float) -> bool:
    return start <= step.frame.t < end


@pytest.mark.parametrize("features", ["ideal", "rendered"])
def test_a_fully_hidden_target_gets_zero_velocity_from_the_first_hidden_frame_and_servoing_resumes(features):
    start, end = 0.5, 1.0
    s = scenario(features=features, max_iterations=75, tolerance_px=0.05,
                 occlusion={"occluders": [{"start_s": start, "end_s": end, "rect": [0.0, 0.0, 640.0, 480.0]}],
                            "lost_timeout_s": 2.0})
    summary, steps = run_recording_steps(s)
    hidden = [st for st in steps if in_interval(st, start, end)]
    assert len(hidden) == round((end - start) * RATE_HZ)
    # Every frame before the occlusion moves the camera, every hidden one sends exactly zero.
    assert all(np.linalg.norm(st.velocity) > 1e-4 for st in steps if st.frame.t < start)
    for st in hidden:
        assert st.target_lost and st.outcome == "continue" and st.command.status == "target_lost"
        assert np.array_equal(st.velocity, np.zeros(6))
        # Zero velocity from the very first hidden frame: the camera has not moved since that frame.
        np.testing.assert_array_equal(st.frame.cMo_true, hidden[0].frame.cMo_true)
        if features == "rendered":  # the tracker (and the recording) saw the occluded frame
            assert np.all(st.frame.image == 128)
    after = [st for st in steps if st.frame.t >= end]
    assert not after[0].target_lost and np.linalg.norm(after[0].velocity) > 1e-4  # re-acquired: servoing resumes
    assert summary.lost_frames == len(hidden)
    # The error keeps decreasing after the pause (resumed from where it stopped).
    assert after[-1].error_px < 0.5 * hidden[0].error_px if np.isfinite(hidden[0].error_px) else True
    assert after[-1].error_px < 0.5 * steps[0].error_px


def test_blank_frames_lose_the_target_and_the_run_resumes_after_them():
    s = scenario(max_iterations=60, tolerance_px=0.05,
                 occlusion={"blank": [{"start_s": 0.2, "end_s": 0.4}], "lost_timeout_s": 0.5, "grey": 30})
    summary, steps = run_recording_steps(s)
    blank = [st for st in steps if in_interval(st, 0.2, 0.4)]
    assert len(blank) == 6 and all(st.target_lost and np.all(st.frame.image == 30) for st in blank)
    assert all(np.array_equal(st.velocity, np.zeros(6)) for st in blank)
    assert summary.lost_frames == 6 and summary.status == "max_iterations"
    assert all(not st.target_lost for st in steps if not in_interval(st, 0.2, 0.4))


@pytest.mark.parametrize("timeout_s, frames_lost", [(0.0, 1), (1.0, 31)])
def test_past_the_timeout_the_run_ends_with_target_lost(timeout_s, frames_lost):
    """Blank from 0.5 s on: the run ends at the first frame at least ``lost_timeout_s`` after the loss began
    (0: at the first lost frame, the behaviour without [occlusion])."""
    s = scenario(features="ideal", max_iterations=300,
                 occlusion={"blank": [{"start_s": 0.5, "end_s": 100.0}], "lost_timeout_s": timeout_s})
    summary, steps = run_recording_steps(s)
    assert summary.status == "target_lost"
    assert summary.lost_frames == frames_lost and summary.iterations == 15 + frames_lost
    assert steps[-1].frame.t == pytest.approx(0.5 + timeout_s)
    assert ("for 1 s" in summary.reason) == (timeout_s > 0)
    assert all(np.array_equal(st.velocity, np.zeros(6)) for st in steps[15:])


def test_a_target_reacquired_before_the_timeout_restarts_the_timeout():
    """Two losses of 0.6 s each, 0.3 s apart, with a 1 s timeout: each is shorter than the timeout, the run goes on."""
    s = scenario(features="ideal", max_iterations=120,
                 occlusion={"blank": [{"start_s": 0.3, "end_s": 0.9}, {"start_s": 1.2, "end_s": 1.8}],
                            "lost_timeout_s": 1.0})
    summary, steps = run_recording_steps(s)
    assert summary.status in ("converged", "max_iterations") and summary.lost_frames == 36


LAWS = [("ibvs", "pose"), ("ibvs", "desired"), ("ibvs-lines", "pose"), ("pbvs", "pose"), ("pbvs", "homography"),
        ("hybrid", "homography"), ("hybrid-t", "homography"), ("planned", "pose")]


@pytest.mark.parametrize("law, depth", LAWS)
def test_a_partly_hidden_multi_tag_target_is_servoed_on_its_visible_tags(law, depth):
    """Tag 0 hidden from 0.3 s to 1.3 s: every law goes on with the 12 visible corners (non-zero velocity, the error
    of the visible points decreasing), and converges on all four tags once it reappears."""
    start, end = 0.3, 1.3
    s = scenario(law=law, depth=depth, features="ideal", target=FOUR_TAGS, pose=NEAR_POSE, max_iterations=600,
                 tolerance_px=0.05,
                 occlusion={"occluders": [{"start_s": start, "end_s": end, "rect": TOP_LEFT}]})
    summary, steps = run_recording_steps(s)
    hidden = [st for st in steps if in_interval(st, start, end)]
    assert len(hidden) == 30
    for st in hidden:
        assert list(st.observation.indices) == list(range(4, 16)), "tag 0 hidden, tags 1-3 measured"
        assert not st.target_lost and st.outcome == "continue" and np.linalg.norm(st.velocity) > 0
    if law != "planned":  # the planned law tracks a trajectory whose error need not fall monotonically
        assert hidden[-1].error_px < hidden[0].error_px
    assert summary.status == "converged" and summary.lost_frames == 0


def test_a_partly_hidden_target_is_servoed_through_the_rendered_pipeline():
    s = scenario(target=FOUR_TAGS, pose=NEAR_POSE, max_iterations=60, tolerance_px=0.1,
                 occlusion={"occluders": [{"start_s": 0.2, "end_s": 1.2, "rect": TOP_LEFT}]})
    summary, steps = run_recording_steps(s)
    hidden = [st for st in steps if in_interval(st, 0.2, 1.2)]
    assert len(hidden) == 30
    assert all(sorted(st.detections.ids.tolist()) == [1, 2, 3] for st in hidden)
    assert all(np.linalg.norm(st.velocity) > 0 and not st.target_lost for st in hidden)
    assert hidden[-1].error_px < 0.5 * hidden[0].error_px
    after = [st for st in steps if st.frame.t >= 1.2]
    assert sorted(after[0].detections.ids.tolist()) == [0, 1, 2, 3]


def test_out_of_view_stop_is_about_leaving_the_image_not_about_occluders():
    """Ideal features with out_of_view = "stop": a hidden tag does not stop the run (it is not out of view)."""
    s = scenario(features="ideal", out_of_view="stop", target=FOUR_TAGS, pose=NEAR_POSE, max_iterations=120,
                 occlusion={"occluders": [{"start_s": 0.0, "end_s": 2.0, "rect": TOP_LEFT}]})
    summary, steps = run_recording_steps(s)
    assert summary.lost_frames == 0 and summary.status in ("converged", "max_iterations")


def test_an_occluded_recording_replays_bit_for_bit(tmp_path):
    s = scenario(max_iterations=40, occlusion={"occluders": [{"start_s": 0.3, "end_s": 0.6, "rect": TOP_LEFT}],
                                               "blank": [{"start_s": 0.8, "end_s": 0.9}], "lost_timeout_s": 1.0})
    out = tmp_path / "occluded.mcap"
    summary = run_scenario(s, out)
    assert summary.lost_frames == 9 + 3  # the one 16 cm tag meets the occluder: lost under it and when blank
    result = replay(out)
    assert result.identical and result.frames_replayed == 40


@pytest.mark.parametrize(
    "section, message",
    [
        ('occluders = [{ start_s = 1.0, end_s = 0.5, rect = [0, 0, 10, 10] }]',
         "occlusion.occluders[0].end_s: must be > start_s"),
        ('occluders = [{ start_s = 0.0, end_s = 1.0, rect = [0, 0, 0, 10] }]',
         "occlusion.occluders[0].rect: width and height must be > 0"),
        ('occluders = [{ start_s = 0.0, end_s = 1.0, rect = [0, 0, 10] }]', "occlusion.occluders[0].rect: must have 4"),
        ('occluders = [{ start_s = -1.0, end_s = 1.0, rect = [0, 0, 1, 1] }]',
         "occlusion.occluders[0].start_s: must be >= 0"),
        ('blank = [{ start_s = 2.0, end_s = 2.0 }]', "occlusion.blank[0].end_s: must be > start_s"),
        ('blank = [{ start_s = 0.0 }]', "occlusion.blank[0].end_s: missing key"),
        ("lost_timeout_s = -1", "occlusion.lost_timeout_s: must be >= 0"),
        ("lost_timeout_s = nan", "occlusion.lost_timeout_s: must be finite"),
        ("grey = 256", "occlusion.grey: must be <= 255"),
        ("hide = true", "occlusion.hide: unknown key"),
    ],
)
def test_bad_occlusion_sections_are_refused_naming_the_key(section, message):
    text = resolve("default").read_text() + "\n[occlusion]\n" + section + "\n"
    with pytest.raises(ScenarioError, match="^occ.toml: ") as info:
        loads_scenario(text, source="occ.toml")
    assert message in str(info.value)
