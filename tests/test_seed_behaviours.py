"""The behaviours the seed papers describe, reproduced in ideal-feature mode with a target of 4 coplanar points
(the corners of one 16 cm tag, 0.5 m in front of the desired camera).

Chaumette 1998 (seed 001, Section 2.1) and Chaumette & Malis 2000 (seed 000, Section 2.1): for a pure rotation of
180 deg about the optical axis, IBVS on points with L(s(t), Z(t)) backs the camera away along the optical axis (all
points go to the principal point at once) without turning it; with L(s*, Z*) it drives the camera towards the
target; lines (rho, theta) and 2 1/2 D perform the pure rotation. The exact 180 deg start is used (no offset): for
the points it is an equilibrium of the rotation (the error lies in the span of the v_z column), which is the seeds'
point; lines and 2 1/2 D turn anyway since their error in theta is +-pi, not 0.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_laws import displaced

from vsp.features.points import project_points
from vsp.geometry import inverse, pose_error
from vsp.pipeline import ServoLoop, run_scenario
from vsp.scenario import CameraSection, ErrorsSection, PoseSection, PoseSpec, Scenario


@pytest.fixture
def half_turn(default_scenario: Scenario) -> Scenario:
    """The camera turned by 180 deg about its optical axis from the desired pose; nothing else differs."""
    return default_scenario.replace(
        features="ideal",
        out_of_view="continue",
        max_iterations=600,
        pose=PoseSection(initial=PoseSpec(t=(0.0, 0.0, 0.5), tu_deg=(0.0, 0.0, 180.0)), desired=PoseSpec()),
    )


def trace(s: Scenario, frames: int) -> dict[str, np.ndarray]:
    """Run up to ``frames`` frames; per frame: target distance, rotation angle to the goal, mean image radius of
    the points (normalized), camera position in the world (initial camera) frame."""
    loop = ServoLoop(s)
    dist, angle, radius, position, outcome = [], [], [], [], "continue"
    for _ in range(frames):
        frame = loop.source.grab()
        cMo = frame.cMo_true
        xy, _ = project_points(cMo, loop.target.points)
        dist.append(np.linalg.norm(cMo[:3, 3]))
        angle.append(pose_error(cMo, loop.cdMo_true)[1])
        radius.append(np.mean(np.linalg.norm(xy, axis=1)))
        position.append(inverse(cMo)[:3, 3])
        step = loop.process(frame)
        if step.done:
            outcome = step.outcome
            break
        loop.robot.send_velocity(step.velocity, s.dt)
    return {"dist": np.array(dist), "angle": np.array(angle), "radius": np.array(radius),
            "position": np.array(position), "outcome": np.array(outcome)}


def test_ibvs_with_current_interaction_backs_away_under_a_half_turn(half_turn):
    """Points converge towards the principal point while the camera retreats, and it never turns."""
    tr = trace(half_turn.replace(law="ibvs", interaction="current"), 40)
    assert np.all(np.diff(tr["dist"]) > 0)  # always moving away
    assert tr["dist"][-1] > 4 * tr["dist"][0]
    assert np.all(np.diff(tr["radius"]) < 0) and tr["radius"][-1] < 0.2 * tr["radius"][0]  # towards (0, 0)
    assert np.allclose(tr["angle"], 180.0, atol=1e-6)  # no rotation about the optical axis
    assert np.allclose(tr["position"][:, :2], 0.0, atol=1e-9)  # a pure translation along the optical axis


def test_ibvs_with_current_interaction_runs_into_the_singularity_at_infinity(half_turn):
    """Seed 001, eq. (5): far away L has rank 2; the run ends when the target is beyond the bound or L singular."""
    summary = run_scenario(half_turn.replace(law="ibvs", interaction="current"))
    assert summary.status in ("diverged", "singular")
    assert summary.condition_number_max > 100 * summary.condition_number_min


def test_ibvs_with_desired_interaction_moves_towards_the_target_under_a_half_turn(half_turn):
    tr = trace(half_turn.replace(law="ibvs", interaction="desired"), 10)
    assert np.all(np.diff(tr["dist"]) < 0)  # always approaching
    assert tr["dist"][-1] < 0.5 * tr["dist"][0]
    assert np.allclose(tr["angle"], 180.0, atol=1e-6)
    assert np.allclose(tr["position"][:, :2], 0.0, atol=1e-9)


def test_ibvs_with_desired_interaction_ends_near_the_target_plane(half_turn):
    summary = run_scenario(half_turn.replace(law="ibvs", interaction="desired"))
    assert summary.status != "converged"
    assert summary.min_target_distance_m < 0.1  # from 0.5 m: the camera nearly hits the target


def test_ibvs_with_the_mean_interaction_matrix_is_singular_under_a_half_turn(half_turn):
    """Not in the seeds, found here: with s = -s*, the v_z and w_z columns of L and L* cancel in (L + L*)/2."""
    summary = run_scenario(half_turn.replace(law="ibvs", interaction="mean"))
    assert summary.status == "singular" and summary.iterations == 1
    assert summary.camera_path_length_m == 0.0


@pytest.mark.parametrize(
    "law, depth", [("ibvs-lines", "pose"), ("ibvs-lines", "homography"), ("hybrid", "homography"),
                   ("hybrid", "pose"), ("hybrid-t", "homography"), ("pbvs", "pose")]
)
def test_lines_and_2_1_2_d_undo_a_half_turn_by_a_pure_rotation(half_turn, law, depth):
    """Seed 001, Fig. 3 (lines) and seed 000, Section 3 (2 1/2 D with the reference point at the image centre)."""
    s = half_turn.replace(law=law, depth=depth, reference_point="centroid")
    summary = run_scenario(s)
    assert summary.status == "converged"
    assert summary.camera_path_length_m < 1e-9  # the optical centre never moves
    assert summary.final_rotation_error_deg < 0.02  # 0.02 px tolerance at ~100 px from the centre: ~0.012 deg


def test_2_1_2_d_with_a_corner_as_reference_point_translates_during_the_half_turn(half_turn):
    """The reference point goes on a straight line through the image centre to the opposite corner, which the camera
    can only produce by translating: the pure rotation needs a reference point on the optical axis."""
    summary = run_scenario(half_turn.replace(law="hybrid", depth="homography", reference_point=0))
    assert summary.status == "converged"
    assert summary.camera_path_length_m > 0.05


def test_lines_keep_rho_at_its_desired_value_during_the_half_turn(half_turn):
    """Seed 001, Fig. 3: the rho errors stay zero while the theta errors go from -+180 deg to 0."""
    loop = ServoLoop(half_turn.replace(law="ibvs-lines"))
    errors = []
    for _ in range(200):
        step = loop.process(loop.source.grab())
        errors.append(step.command.error.reshape(-1, 2))
        loop.robot.send_velocity(step.velocity, half_turn.dt)
    e = np.array(errors)
    assert np.max(np.abs(e[:, :, 0])) < 1e-12
    assert np.allclose(np.abs(e[0, :, 1]), np.pi)
    assert np.all(np.diff(np.abs(e[:, 0, 1])) < 0)


# -- calibration errors -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("factors", [(1.2, 1.2, 1.2, 1.2), (0.8, 0.8, 0.8, 0.8), (1.2, 1.2, 0.8, 0.8),
                                     (0.8, 0.8, 1.2, 1.2)])
@pytest.mark.parametrize("law, depth", [("pbvs", "pose"), ("hybrid", "homography"), ("hybrid-t", "homography")])
def test_pbvs_and_2_1_2_d_converge_with_20_percent_intrinsics_errors(default_scenario, factors, law, depth):
    """The controller's px, py, u0, v0 are the true ones times ``factors`` (focal length and principal point each
    off by 20%, i.e. up to 120 px of focal and 64 px of principal point); seed 003 analyses this robustness."""
    s = default_scenario.replace(features="ideal", law=law, depth=depth, max_iterations=1500,
                                 errors=ErrorsSection(intrinsics_factor=factors))
    summary = run_scenario(s)
    assert summary.status == "converged"
    assert summary.final_translation_error_m < 2e-4
    assert summary.final_rotation_error_deg < 0.02


@pytest.mark.parametrize("factors", [(1.2, 0.8, 1.2, 0.8), (0.8, 1.2, 0.8, 1.2)])
def test_2_1_2_d_also_converges_with_opposite_errors_on_px_and_py(default_scenario, factors):
    """A 50% aspect-ratio error: 2 1/2 D still converges within 600 frames (it takes ~460; 325 without errors), while
    PBVS and IBVS are still 0.2-0.8 px off after 1500 (a slow mode, see docs/laws.md)."""
    s = default_scenario.replace(features="ideal", law="hybrid", depth="homography", max_iterations=600,
                                 out_of_view="continue", errors=ErrorsSection(intrinsics_factor=factors))
    summary = run_scenario(s)
    assert summary.status == "converged"


# -- the second form of 2 1/2 D ------------------------------------------------------------------------------------


def chord_deviation(positions: np.ndarray) -> float:
    """Largest distance of the camera positions from the segment first -> last, over the segment's length."""
    a, b = positions[0], positions[-1]
    u = (b - a) / np.linalg.norm(b - a)
    rel = positions - a
    off = rel - np.outer(rel @ u, u)
    return float(np.max(np.linalg.norm(off, axis=1)) / np.linalg.norm(b - a))


def at_rate(s: Scenario, rate_hz: float) -> Scenario:
    c = s.camera
    return s.replace(camera=CameraSection(c.width, c.height, c.px, c.py, c.u0, c.v0, rate_hz))


@pytest.fixture
def moderate_ideal(default_scenario: Scenario) -> Scenario:
    return displaced(default_scenario, 0.10, 30.0, direction=(-0.5, 0.4, 0.75), axis=(0.2, 0.3, 0.9)).replace(
        features="ideal", max_iterations=3000
    )


def test_2_1_2_d_second_form_moves_the_camera_on_a_straight_line(moderate_ideal):
    """d(c*tc)/dt = -lambda c*tc: straight in continuous time. The simulated robot holds v for one frame in a frame
    that turns with w, so each step bends by ~|w| dt / 2: the deviation from the chord must shrink with the frame
    period (here 1.3e-3 of the path at 30 Hz, 4 times less at 120 Hz), while IBVS's path is curved (> 5%)."""
    s = moderate_ideal.replace(law="hybrid-t", depth="homography")
    at_30 = trace(s, 3000)
    at_120 = trace(at_rate(s, 120.0), 3000)
    assert str(at_30["outcome"]) == str(at_120["outcome"]) == "converged"
    dev_30, dev_120 = chord_deviation(at_30["position"]), chord_deviation(at_120["position"])
    assert dev_30 < 2e-3
    assert 0.2 < dev_120 / dev_30 < 0.3  # first order in dt
    assert chord_deviation(trace(moderate_ideal.replace(law="ibvs"), 3000)["position"]) > 0.05


def test_2_1_2_d_second_form_keeps_the_target_in_view_with_the_point_nearest_the_border(default_scenario):
    """A start 39 cm and 82 deg away, found by a random search (docs/laws.md): with the centroid as reference point
    (and with PBVS, also a straight line in Cartesian space) the target leaves the image; with the point nearest
    the border it stays inside."""
    s = displaced(default_scenario.replace(features="ideal", out_of_view="continue", max_iterations=800), 0.388,
                  82.237, direction=(-0.524, 0.772, 1.083), axis=(1.431, 0.123, 1.487))
    nearest = run_scenario(s.replace(law="hybrid-t", depth="homography", reference_point="nearest_border"))
    centroid = run_scenario(s.replace(law="hybrid-t", depth="homography", reference_point="centroid"))
    pbvs = run_scenario(s.replace(law="pbvs"))
    assert nearest.status == "converged" and nearest.min_border_margin_px > 5.0
    assert centroid.min_border_margin_px < 0.0
    assert pbvs.min_border_margin_px < 0.0


def test_2_1_2_d_moves_its_reference_point_on_a_straight_line_in_the_image(moderate_ideal):
    """Seed 000, Section 3: the reference point's error decreases exponentially, hence a straight image path (up to
    the same first-order discretisation effect as above); the other corners' paths are curved."""

    def image_paths(s: Scenario) -> np.ndarray:
        loop = ServoLoop(s)
        path = []
        while True:
            step = loop.process(loop.source.grab())
            path.append(step.observation.xy.copy())
            if step.done:
                break
            loop.robot.send_velocity(step.velocity, s.dt)
        assert step.outcome == "converged"
        return np.array(path)

    s = moderate_ideal.replace(law="hybrid", depth="homography", reference_point=2)
    flat = lambda p: np.column_stack([p, np.zeros(len(p))])  # noqa: E731
    at_30, at_120 = image_paths(s), image_paths(at_rate(s, 120.0))
    dev_30, dev_120 = chord_deviation(flat(at_30[:, 2])), chord_deviation(flat(at_120[:, 2]))
    assert dev_30 < 2e-3 and 0.2 < dev_120 / dev_30 < 0.3
    for k in (0, 1, 3):  # the other corners' paths are curved in continuous time: no shrinking with dt
        assert chord_deviation(flat(at_120[:, k])) > 0.8 * chord_deviation(flat(at_30[:, k])) > 2 * dev_30
