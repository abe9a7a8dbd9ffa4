"""Every control law converges from a moderate displacement, and the shared machinery (gain, saturation, safety
stops, condition-number range, bad input) behaves as specified."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsp.control.base import Goal, ServoSettings
from vsp.control.gain import Gain, saturate_velocity
from vsp.control.ibvs import IBVSPoints
from vsp.control.registry import make_law
from vsp.features.observation import Observation
from vsp.geometry import inverse, pose_error, pose_from_tu, thetau_from_rotation
from vsp.pipeline import ServoLoop, run_scenario
from vsp.scenario import AdaptiveGainSection, PoseSection, PoseSpec, SafetySection, Scenario


def displaced(s: Scenario, distance_m: float, angle_deg: float, direction, axis) -> Scenario:
    """``s`` starting from the camera pose c*Mc = (distance along ``direction``, angle about ``axis``)."""
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    cdMc = pose_from_tu(distance_m * direction, np.radians(angle_deg) * axis)
    cMo = inverse(cdMc) @ s.pose.desired.cMo
    initial = PoseSpec(t=tuple(cMo[:3, 3]), tu_deg=tuple(np.degrees(thetau_from_rotation(cMo[:3, :3]))))
    return s.replace(pose=PoseSection(initial=initial, desired=s.pose.desired))


@pytest.fixture
def moderate(default_scenario: Scenario) -> Scenario:
    """10 cm and 30 deg away from the desired pose (the issue's "moderate displacement"), target fully in view."""
    s = displaced(default_scenario, 0.10, 30.0, direction=(-0.5, 0.4, 0.75), axis=(0.2, 0.3, 0.9))
    t, r = pose_error(s.pose.initial.cMo, s.pose.desired.cMo)
    assert math.isclose(t, 0.10, rel_tol=1e-9) and math.isclose(r, 30.0, rel_tol=1e-9)
    return s.replace(max_iterations=700)


IDEAL_CASES = [
    ("ibvs", "current", "pose", "centroid"),
    ("ibvs", "desired", "pose", "centroid"),
    ("ibvs", "mean", "pose", "centroid"),
    ("ibvs", "current", "homography", "centroid"),
    ("ibvs", "current", "desired", "centroid"),
    ("ibvs", "current", "true", "centroid"),
    ("ibvs-lines", "current", "pose", "centroid"),
    ("ibvs-lines", "desired", "pose", "centroid"),
    ("ibvs-lines", "mean", "pose", "centroid"),
    ("ibvs-lines", "current", "homography", "centroid"),
    ("pbvs", "current", "pose", "centroid"),
    ("pbvs", "current", "homography", "centroid"),
    ("pbvs", "current", "true", "centroid"),
    ("hybrid", "current", "homography", "centroid"),
    ("hybrid", "current", "homography", "nearest_border"),
    ("hybrid", "current", "homography", 1),
    ("hybrid", "current", "pose", "centroid"),
    ("hybrid-t", "current", "homography", "centroid"),
    ("hybrid-t", "current", "homography", "nearest_border"),
    ("hybrid-t", "current", "pose", 3),
]


@pytest.mark.parametrize("law, interaction, depth, reference_point", IDEAL_CASES)
def test_each_law_converges_from_10_cm_and_30_deg_with_ideal_features(moderate, law, interaction, depth,
                                                                      reference_point):
    s = moderate.replace(law=law, interaction=interaction, depth=depth, reference_point=reference_point,
                         features="ideal")
    summary = run_scenario(s)
    assert summary.status == "converged", summary.reason
    assert summary.final_error_px < s.tolerance_px
    assert summary.final_translation_error_m < 1e-4
    assert summary.final_rotation_error_deg < 0.01
    assert summary.min_border_margin_px > 0


@pytest.mark.parametrize(
    "law, depth", [("ibvs", "pose"), ("ibvs-lines", "pose"), ("pbvs", "pose"), ("hybrid", "homography"),
                   ("hybrid-t", "homography")]
)
def test_each_law_converges_from_10_cm_and_30_deg_with_rendered_frames(moderate, law, depth):
    """The full pipeline: rendered frames, AprilTag tracking, the law.

    Converged means the measured corners are within ``tolerance_px`` (0.02 px) of the taught ones. Near the goal the
    tracked corners are accurate to ~0.15 px (measured: ideal projection minus taught corners at the final pose), which
    for a 16 cm tag at 0.5 m leaves 1-2 mm and ~0.1 deg of pose error; hence the 3 mm / 0.3 deg bounds.
    """
    s = moderate.replace(law=law, depth=depth, features="rendered")
    summary = run_scenario(s)
    assert summary.status == "converged", summary.reason
    assert summary.final_translation_error_m < 3e-3
    assert summary.final_rotation_error_deg < 0.3


# -- gain and saturation ------------------------------------------------------------------------------------------


def test_adaptive_gain_goes_from_its_value_at_zero_to_its_value_at_infinity_with_the_given_slope():
    g = Gain(1.0, adaptive=True, at_zero=0.5, at_infinity=2.0, slope_at_zero=10.0)
    assert g(np.zeros(3)) == pytest.approx(0.5)
    assert g(np.array([0.0, -100.0])) == pytest.approx(2.0)
    x = 1e-7
    assert (g(np.array([x])) - g(np.zeros(1))) / x == pytest.approx(10.0, rel=1e-4)
    values = [g(np.array([x])) for x in np.linspace(0, 1, 50)]
    assert np.all(np.diff(values) > 0)  # large far from the goal, small near it (the wording)
    visp_like = Gain(1.0, adaptive=True, at_zero=4.0, at_infinity=0.4, slope_at_zero=30.0)
    assert visp_like(np.zeros(1)) == pytest.approx(4.0) and visp_like(np.array([10.0])) == pytest.approx(0.4)
    assert Gain(0.7)(np.array([5.0])) == 0.7


def test_adaptive_gain_large_far_from_the_goal_converges_in_fewer_frames_than_its_value_at_the_goal(moderate):
    s = moderate.replace(features="ideal", law="hybrid", depth="homography", gain=0.5, max_iterations=2000)
    constant = run_scenario(s)
    schedule = AdaptiveGainSection(enabled=True, at_zero=0.5, at_infinity=3.0, slope_at_zero=5.0)
    loop = ServoLoop(s.replace(adaptive_gain=schedule))
    gains = []
    compute = loop.law.compute
    loop.law.compute = lambda obs, t: (lambda c: (gains.append(c.extras["gain"]), c)[1])(compute(obs, t))  # type: ignore[method-assign]
    adaptive = loop.run()
    assert constant.status == adaptive.status == "converged"
    assert gains[0] > 2.0 and gains[-1] == pytest.approx(0.5, abs=0.01)  # large far from the goal, small near it
    assert adaptive.iterations < constant.iterations


def test_saturation_scales_the_whole_screw_to_the_tighter_bound():
    v = np.array([0.3, 0.0, 0.4, 0.0, 1.0, 0.0])  # |v| = 0.5 m/s, |w| = 1 rad/s
    out, k = saturate_velocity(v, max_linear=0.1, max_angular=0.5)
    assert k == pytest.approx(0.2)
    assert np.allclose(out, 0.2 * v)
    assert np.allclose(saturate_velocity(v, 0.0, 0.0)[0], v)  # 0 = no bound
    assert np.allclose(saturate_velocity(v, 1.0, 2.0)[0], v)


@pytest.mark.parametrize("law", ["ibvs", "pbvs", "hybrid-t"])
def test_saturated_runs_never_exceed_the_velocity_bounds_and_still_converge(moderate, law):
    s = moderate.replace(
        features="ideal", law=law, depth="pose", gain=2.0, max_iterations=3000,
        safety=SafetySection(max_linear_velocity=0.02, max_angular_velocity=0.1),
    )
    loop = ServoLoop(s)
    sent = []
    send = loop.robot.send_velocity
    loop.robot.send_velocity = lambda v, dt: (sent.append(np.array(v)), send(v, dt))  # type: ignore[method-assign]
    summary = loop.run()
    assert summary.status == "converged"
    sent_a = np.array(sent)
    assert np.max(np.linalg.norm(sent_a[:, :3], axis=1)) <= 0.02 + 1e-12
    assert np.max(np.linalg.norm(sent_a[:, 3:], axis=1)) <= 0.1 + 1e-12
    assert np.max(np.linalg.norm(sent_a[:, 3:], axis=1)) > 0.099  # the bound was active


# -- safety ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("law", ["ibvs", "ibvs-lines", "hybrid", "hybrid-t", "pbvs"])
def test_condition_number_above_the_bound_stops_the_robot_as_singular(moderate, law):
    s = moderate.replace(features="ideal", law=law, depth="pose", safety=SafetySection(max_condition_number=1.0001))
    loop = ServoLoop(s)
    summary = loop.run()
    assert summary.status == "singular"
    assert summary.iterations == 1 and summary.camera_path_length_m == 0.0
    assert "ill-conditioned" in summary.reason
    assert summary.condition_number_min == summary.condition_number_max > 1.0001


def test_a_depth_at_or_below_zero_stops_the_law_as_singular(moderate):
    loop = ServoLoop(moderate.replace(features="ideal"))
    g = loop.goal
    bad = Goal(g.uv_star, g.cdMo, g.intrinsics, g.target, Z_star_estimate=np.where(np.arange(4) == 2, -0.5, 0.5))
    law = IBVSPoints(bad, interaction="current", depth="desired")
    frame = loop.source.grab()
    obs = loop.process(frame).observation
    cmd = law.compute(obs, 0.0)
    assert cmd.status == "singular" and "depth" in cmd.extras["reason"]
    assert np.all(cmd.velocity == 0.0)


def test_collinear_points_give_no_homography_and_the_law_stops_as_singular(moderate):
    loop = ServoLoop(moderate.replace(features="ideal"))
    law = make_law(moderate.replace(law="hybrid", depth="homography"), loop.goal)
    uv = np.array([[300.0, 200.0], [320.0, 220.0], [340.0, 240.0], [360.0, 260.0]])
    obs = Observation(np.arange(4), uv, loop.intrinsics, loop.target)
    cmd = law.compute(obs, 0.0)
    assert cmd.status == "singular" and "homography" in cmd.extras["reason"]


def test_the_summary_reports_the_range_of_the_condition_numbers_the_law_saw(moderate):
    loop = ServoLoop(moderate.replace(features="ideal", law="ibvs"))
    seen = []
    compute = loop.law.compute
    loop.law.compute = lambda obs, t: (lambda c: (seen.append(c.condition_number), c)[1])(compute(obs, t))  # type: ignore[method-assign]
    summary = loop.run()
    assert summary.status == "converged"
    assert summary.condition_number_min == pytest.approx(min(seen))
    assert summary.condition_number_max == pytest.approx(max(seen))
    assert summary.condition_number_max > summary.condition_number_min


def test_a_target_farther_than_the_bound_ends_the_run_as_diverged(default_scenario):
    """IBVS on the current features under a 180 deg rotation backs away (seed 001, Section 2.1) until the bound."""
    s = default_scenario.replace(
        features="ideal", out_of_view="continue", law="ibvs", interaction="current",
        pose=PoseSection(initial=PoseSpec(t=(0.0, 0.0, 0.5), tu_deg=(0.0, 0.0, 180.0)), desired=PoseSpec()),
        safety=SafetySection(max_target_distance_m=2.0),
    )
    summary = run_scenario(s)
    assert summary.status == "diverged"
    assert "beyond 2.0 m" in summary.reason


# -- bad input ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("law", ["pbvs", "hybrid", "hybrid-t"])
def test_laws_on_a_partial_pose_reject_the_constant_depth_source(moderate, law):
    loop = ServoLoop(moderate.replace(features="ideal"))
    with pytest.raises(ValueError, match="depth"):
        make_law(moderate.replace(law=law, depth="desired"), loop.goal)


def test_reference_point_must_name_a_corner_of_the_target(moderate):
    from vsp.control.hybrid import Hybrid

    loop = ServoLoop(moderate.replace(features="ideal"))
    with pytest.raises(ValueError, match="reference_point"):
        Hybrid(loop.goal, ServoSettings.constant(1.0), reference_point=4)
    with pytest.raises(ValueError, match="reference_point"):
        Hybrid(loop.goal, ServoSettings.constant(1.0), reference_point="middle")


@pytest.mark.parametrize("law, depth", [("ibvs-lines", "pose"), ("pbvs", "pose"), ("hybrid", "homography"),
                                        ("hybrid-t", "homography")])
def test_vsp_run_runs_each_law_named_in_a_scenario_file(tmp_path, capsys, law, depth):
    import json

    from vsp.cli import main
    from vsp.scenarios import resolve

    text = resolve("default").read_text().replace(
        'law = "ibvs"', f'law = "{law}"\ndepth = "{depth}"\nfeatures = "ideal"'
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "run.mcap"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "converged" and summary["law"] == law
    assert summary["condition_number_min"] <= summary["condition_number_max"]
