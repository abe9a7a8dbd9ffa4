"""Every key of ``[errors]`` changes what the controller sees, and nothing else.

Each test builds the loop of a scenario twice, once without and once with one error key, and compares the first
frame (before anything moved): the world (true pose, true intrinsics, target, desired pose, the renderer's camera)
must be identical, and exactly the one channel the key names must differ: the controller's intrinsics, its d^* / Z^*,
the measured pixels, or the rendered image.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_laws import displaced

from vsp.pipeline import ServoLoop
from vsp.scenario import ErrorsSection, Scenario


@pytest.fixture
def scene(default_scenario: Scenario) -> Scenario:
    return displaced(default_scenario, 0.10, 30.0, direction=(-0.5, 0.4, 0.75), axis=(0.2, 0.3, 0.9))


def first_step(s: Scenario):
    loop = ServoLoop(s)
    frame = loop.source.grab()
    return loop, frame, loop.process(frame)


def assert_same_world(a: ServoLoop, b: ServoLoop, fa, fb) -> None:
    assert np.array_equal(fa.cMo_true, fb.cMo_true)
    assert np.array_equal(a.robot.target_pose(), b.robot.target_pose())
    assert a.true_intrinsics == b.true_intrinsics
    assert np.array_equal(a.cdMo_true, b.cdMo_true)
    assert np.array_equal(a.target.points, b.target.points)
    if a._camera is not None:
        assert a._camera.intrinsics == b._camera.intrinsics == a.true_intrinsics  # the renderer's camera is true


@pytest.mark.parametrize("features", ["ideal", "rendered"])
def test_intrinsics_factor_changes_only_the_controllers_intrinsics(scene, features):
    factors = (1.2, 0.9, 1.1, 0.8)
    base_loop, base_frame, base = first_step(scene.replace(features=features, law="pbvs"))
    loop, frame, step = first_step(scene.replace(features=features, law="pbvs",
                                                 errors=ErrorsSection(intrinsics_factor=factors)))
    assert_same_world(base_loop, loop, base_frame, frame)
    if features == "rendered":
        assert np.array_equal(base_frame.image, frame.image)
    assert np.array_equal(step.observation.uv, base.observation.uv)  # the same pixels are measured
    assert np.array_equal(loop.goal.uv_star, base_loop.goal.uv_star)  # and taught
    cam = step.observation.intrinsics
    true = loop.true_intrinsics
    assert (cam.px, cam.py, cam.u0, cam.v0) == pytest.approx(
        (true.px * 1.2, true.py * 0.9, true.u0 * 1.1, true.v0 * 0.8)
    )
    uv = step.observation.uv
    assert np.allclose(step.observation.xy, np.column_stack([(uv[:, 0] - cam.u0) / cam.px,
                                                             (uv[:, 1] - cam.v0) / cam.py]))
    assert not np.allclose(step.command.velocity, base.command.velocity)  # the controller acts on what it sees


def test_depth_factor_scales_only_the_controllers_desired_depth_and_distance(scene):
    s = scene.replace(features="ideal", law="hybrid", depth="homography")
    base_loop, base_frame, base = first_step(s)
    loop, frame, step = first_step(s.replace(errors=ErrorsSection(depth_factor=1.5)))
    assert_same_world(base_loop, loop, base_frame, frame)
    assert np.array_equal(step.observation.uv, base.observation.uv)
    assert step.observation.intrinsics == base.observation.intrinsics
    assert np.allclose(loop.goal.Z_star, 1.5 * base_loop.goal.Z_star)
    assert loop.goal.d_star == pytest.approx(1.5 * base_loop.goal.d_star)
    assert base_loop.goal.d_star == pytest.approx(0.5)  # the true d* of the scene
    # 2 1/2 D: the translational velocity is proportional to d^* (seed 003, Section 4), the rotation is not affected.
    assert np.allclose(step.command.velocity[:3], 1.5 * base.command.velocity[:3])
    assert np.allclose(step.command.velocity[3:], base.command.velocity[3:])


def test_depth_factor_changes_ibvs_with_the_desired_depths(scene):
    s = scene.replace(features="ideal", law="ibvs", interaction="desired")
    _, _, base = first_step(s)
    _, _, step = first_step(s.replace(errors=ErrorsSection(depth_factor=2.0)))
    # L(s*, Z*) with Z* doubled: the translational columns halve, so (for the same error) v roughly doubles.
    assert not np.allclose(step.command.velocity, base.command.velocity)
    assert np.array_equal(step.command.error, base.command.error)


def test_pixel_noise_is_gaussian_on_the_measured_features_only(scene):
    sigma = 0.5
    s = scene.replace(features="ideal")
    base_loop = ServoLoop(s)
    loop = ServoLoop(s.replace(errors=ErrorsSection(pixel_noise_std=sigma, seed=7)))
    assert np.array_equal(loop.goal.uv_star, base_loop.goal.uv_star)  # teaching is not noisy
    noise = []
    for _ in range(40):  # the robot does not move: 40 frames of the same pose
        fa, fb = base_loop.source.grab(), loop.source.grab()
        assert np.array_equal(fa.cMo_true, fb.cMo_true)
        noise.append(loop.process(fb).observation.uv - base_loop.process(fa).observation.uv)
    n = np.array(noise).reshape(-1)  # 320 samples
    assert np.std(n) == pytest.approx(sigma, rel=0.15)  # std of a 320-sample std estimate: ~4%
    assert abs(np.mean(n)) < 3 * sigma / np.sqrt(n.size)
    assert np.array_equal(loop.robot.target_pose(), base_loop.robot.target_pose())


def test_pixel_noise_is_reproducible_for_a_seed_and_differs_between_seeds(scene):
    def measured(seed: int) -> np.ndarray:
        return first_step(scene.replace(features="ideal", errors=ErrorsSection(pixel_noise_std=0.5, seed=seed)))[
            2
        ].observation.uv

    assert np.array_equal(measured(3), measured(3))
    assert not np.allclose(measured(3), measured(4))


def test_image_noise_changes_only_the_rendered_frame(scene):
    sigma = 3.0
    s = scene.replace(features="rendered")
    base_loop, base_frame, base = first_step(s)
    loop, frame, step = first_step(s.replace(errors=ErrorsSection(image_noise_std=sigma, seed=5)))
    assert_same_world(base_loop, loop, base_frame, frame)
    assert step.observation.intrinsics == base.observation.intrinsics
    background = base_frame.image == 90  # the renderer's background grey: far from 0 and 255, no clipping
    assert background.sum() > 10000
    diff = frame.image.astype(float) - base_frame.image.astype(float)
    assert np.std(diff[background]) == pytest.approx(sigma, rel=0.05)
    assert abs(np.mean(diff[background])) < 0.1
    # The detector sees it: the corners move, but by a fraction of a pixel.
    shift = np.abs(step.observation.uv - base.observation.uv)
    assert shift.max() > 0 and shift.max() < 1.0
    assert np.array_equal(loop.goal.Z_star, base_loop.goal.Z_star)


def test_blur_changes_only_the_rendered_frame_by_a_gaussian_of_that_sigma(scene):
    s = scene.replace(features="rendered")
    base_loop, base_frame, base = first_step(s)
    loop, frame, step = first_step(s.replace(errors=ErrorsSection(blur_sigma=1.5)))
    assert_same_world(base_loop, loop, base_frame, frame)
    assert np.array_equal(frame.image, cv2.GaussianBlur(base_frame.image, (0, 0), 1.5))
    shift = np.abs(step.observation.uv - base.observation.uv)
    assert shift.max() > 0 and shift.max() < 1.0


def test_the_image_noise_seed_makes_rendered_runs_reproducible(scene):
    s = scene.replace(features="rendered", errors=ErrorsSection(image_noise_std=2.0, seed=11))
    a, b = first_step(s)[1].image, first_step(s)[1].image
    c = first_step(s.replace(errors=ErrorsSection(image_noise_std=2.0, seed=12)))[1].image
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_no_error_key_touches_the_simulated_world_over_a_whole_run(scene):
    """With the law in the loop the camera moves differently, but the world model stays the true one: the run
    still ends at the true desired pose (the controller's errors are in what it sees, not in the plant)."""
    from vsp.pipeline import run_scenario

    s = scene.replace(features="ideal", law="hybrid", depth="homography", max_iterations=1500,
                      errors=ErrorsSection(intrinsics_factor=(1.1, 1.1, 0.9, 0.9), depth_factor=1.3))
    summary = run_scenario(s)
    assert summary.status == "converged"
    assert summary.final_translation_error_m < 2e-4 and summary.final_rotation_error_deg < 0.02
