"""The batch engine: runs stepped together give the results of the same runs stepped alone (the same code, N = 1).

Specifications:
- every law of the shipped ``comparison`` sweep, with and without calibration errors: batched == alone (same
  outcome class, same iteration count, final errors within 1e-9 px; a run moved across a threshold is listed);
- so is every law of the registry with the per-run state it keeps (the homography's plane normal for every law that
  takes the homography, the planned law's plans, Broyden's estimated matrix), with noise and calibration errors;
- a run's result does not depend on its batch: batch sizes 1, 3 and 256 give the same rows;
- a batched law's ``compute_batch`` rows equal its live ``compute`` on each run, noise and all;
- the planar pose of N runs equals the truth on exact points and vpPose's estimate on noisy ones (to its precision).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsp._core import estimate_pose
from vsp.atlas.runner import SweepRunner, teach_goal
from vsp.atlas.sweep import load_sweep, loads_sweep
from vsp.control.registry import make_law
from vsp.control.task import BatchedLaw
from vsp.features.observation import BatchObservation, Observation
from vsp.features.planar_pose import planar_poses
from vsp.features.points import project_points
from vsp.scenario import Scenario

FLOAT_TOLERANCE = 1e-9


def _differences(batched: list[dict], alone: list[dict]) -> tuple[list[tuple], float]:
    """Runs whose class or iteration count differ, and the largest difference of the final pixel error."""
    moved, worst = [], 0.0
    for b, a in zip(batched, alone, strict=True):
        assert b["run"] == a["run"]
        if (b["outcome"], b["iterations"]) != (a["outcome"], a["iterations"]):
            moved.append((b["run"], b["law"], b["errors"], a["outcome"], b["outcome"], a["iterations"],
                          b["iterations"]))
        fa, fb = a["final_error_px"], b["final_error_px"]
        if not (math.isnan(fa) and math.isnan(fb)):
            worst = max(worst, abs(fa - fb))
    return moved, worst


def test_batched_comparison_runs_equal_the_same_runs_alone_for_every_law_and_error_model() -> None:
    sweep = load_sweep("comparison")
    runner = SweepRunner(sweep)
    per_pose = len(sweep.laws) * len(sweep.errors)
    indices = list(range(12 * per_pose))  # 12 starts x 8 laws x 2 error models = 192 runs
    batched = runner.run_many(indices)
    alone = [runner.run(i) for i in indices]
    moved, worst = _differences(batched, alone)
    assert moved == [], f"runs moved across a threshold by batched arithmetic: {moved}"
    assert worst <= FLOAT_TOLERANCE
    assert {r["law"] for r in batched} == {law.label for law in sweep.laws}
    assert {r["outcome"] for r in batched} >= {"converged", "target_lost"}  # runs that end in different classes


EVERY_LAW_AND_STATE = """
name = "every-law-and-state"
scenario = "default"
seed = 3
[overrides]
gain = 3.0
max_iterations = 90
tolerance_px = 0.5
[poses]
count = 16
distance_m = [0.4, 0.8]
rotation_deg = [0.0, 90.0]
axis_tilt_deg = [0.0, 40.0]
lateral_m = [0.0, 0.03]
[[laws]]
label = "ibvs-homography"
law = "ibvs"
depth = "homography"
[[laws]]
label = "ibvs-lines-homography"
law = "ibvs-lines"
depth = "homography"
[[laws]]
label = "pbvs-homography"
law = "pbvs"
depth = "homography"
[[laws]]
label = "hybrid-homography-border"
law = "hybrid"
depth = "homography"
reference_point = "nearest_border"
[[laws]]
label = "hybrid-t-homography"
law = "hybrid-t"
depth = "homography"
[[laws]]
label = "planned-planar-forward"
law = "planned"
planning = { target = "planar", duration_s = 1.0, feed_forward = "forward", final_gain = 2.0 }
[[laws]]
label = "planned-known"
law = "planned"
planning = { duration_s = 1.0, final_gain = 2.0 }
[[laws]]
label = "broyden"
law = "ibvs-broyden"
broyden = { alpha = 0.5 }
[[errors]]
label = "calibration-noise"
intrinsics_factor = [1.1, 1.1, 1.05, 0.95]
depth_factor = 1.2
pixel_noise_std = 0.3
"""


def test_every_law_with_per_run_state_gives_the_same_runs_batched_and_alone() -> None:
    sweep = loads_sweep(EVERY_LAW_AND_STATE)
    runner = SweepRunner(sweep)
    indices = list(range(sweep.n_runs))  # 16 starts x 8 laws = 128 runs
    # 16 runs of a law step together: the first to end are kept (frozen) until an eighth of the batch has ended,
    # so the others are stepped on a selection of the law's state, written back
    batched = runner.run_many(indices)
    alone = [runner.run(i) for i in indices]
    moved, worst = _differences(batched, alone)
    assert moved == [], f"runs moved across a threshold by batched arithmetic: {moved}"
    assert worst <= FLOAT_TOLERANCE
    assert {r["law"] for r in batched} == {law.label for law in sweep.laws}
    # the states were used: the runs servoed (a run that never moved would agree trivially)
    assert all(r["camera_path_length_m"] > 0.0 for r in batched)
    assert sum(r["outcome"] == "converged" for r in batched) >= 0.8 * len(batched)


def test_a_runs_result_does_not_depend_on_its_batch() -> None:
    sweep = loads_sweep(
        """
name = "batch-independence"
scenario = "default"
seed = 11
[overrides]
gain = 1.0
max_iterations = 120
tolerance_px = 0.1
[poses]
count = 9
distance_m = [0.4, 0.9]
rotation_deg = [0.0, 120.0]
axis_tilt_deg = [0.0, 40.0]
[[laws]]
label = "cur"
law = "ibvs"
interaction = "current"
[[laws]]
label = "des"
law = "ibvs"
interaction = "desired"
[[laws]]
label = "pbvs"
law = "pbvs"
[[laws]]
label = "lines"
law = "ibvs-lines"
[[errors]]
label = "noisy"
pixel_noise_std = 0.5
"""
    )
    runner = SweepRunner(sweep)
    indices = list(range(sweep.n_runs))
    rows = {b: runner.run_many(indices, batch_size=b) for b in (1, 3, 256)}
    assert rows[1] == rows[3] == rows[256]
    assert rows[1] == [runner.run(i) for i in indices]


@pytest.mark.parametrize("law_name", ["ibvs", "ibvs-lines"])
@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
@pytest.mark.parametrize("depth", ["pose", "true", "desired"])
def test_compute_batch_rows_equal_the_live_compute_of_each_run(
    default_scenario: Scenario, law_name: str, interaction: str, depth: str
) -> None:
    scenario = default_scenario.replace(features="ideal", law=law_name, interaction=interaction, depth=depth)
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    rng = np.random.default_rng(5)
    points = goal.target.points
    base = scenario.pose.initial.cMo
    poses = np.repeat(base[None], 6, axis=0)
    poses[:, :3, 3] += rng.normal(0.0, 0.03, (6, 3))
    poses[5, :3, 3] = (0.0, 0.0, -0.5)  # the target behind the camera: the true depth is <= 0
    xy, _ = project_points(poses, points)
    uv = scenario.camera.intrinsics.to_pixels(xy) + rng.normal(0.0, 0.3, xy.shape)
    indices = np.arange(len(points), dtype=np.int64)
    batch = law.compute_batch(BatchObservation(indices, uv, goal.intrinsics, goal.target, cMo_true=poses), 0.0)
    for j in range(len(poses)):
        one = law.compute(Observation(indices, uv[j], goal.intrinsics, goal.target, cMo_true=poses[j]), 0.0)
        assert np.array_equal(one.velocity, batch.velocity[j])
        assert one.status == batch.status[j]
        assert np.array_equal(one.error, batch.error[j])
        assert one.condition_number == batch.condition_number[j] or (
            math.isnan(one.condition_number) and math.isnan(batch.condition_number[j])
        )
    if law_name == "ibvs" and interaction != "desired" and depth == "true":
        assert batch.status[5] == "singular"
        assert batch.reason[5] == "depth <= 0"


@pytest.mark.parametrize("law_name", ["hybrid", "hybrid-t"])
@pytest.mark.parametrize("reference_point", ["centroid", "nearest_border", 1])
@pytest.mark.parametrize("depth", ["pose", "true"])
def test_2_1_2_d_compute_batch_rows_equal_the_live_compute_of_each_run(
    default_scenario: Scenario, law_name: str, reference_point: str | int, depth: str
) -> None:
    scenario = default_scenario.replace(features="ideal", law=law_name, depth=depth, reference_point=reference_point)
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    rng = np.random.default_rng(13)
    points = goal.target.points
    poses = np.repeat(scenario.pose.initial.cMo[None], 6, axis=0)
    poses[:, :3, 3] += rng.normal(0.0, 0.03, (6, 3))
    xy, _ = project_points(poses, points)
    uv = scenario.camera.intrinsics.to_pixels(xy) + rng.normal(0.0, 0.3, xy.shape)
    uv[5] = uv[5, 0]  # every corner at one pixel: no pose estimate for run 5
    indices = np.arange(len(points), dtype=np.int64)
    batch = law.compute_batch(BatchObservation(indices, uv, goal.intrinsics, goal.target, cMo_true=poses), 0.0)
    for j in range(len(poses)):
        one = law.compute(Observation(indices, uv[j], goal.intrinsics, goal.target, cMo_true=poses[j]), 0.0)
        assert np.array_equal(one.velocity, batch.velocity[j]) and one.status == batch.status[j]
        assert np.array_equal(one.error, batch.error[j])
    assert all(batch.ok[:5]) and all(np.any(batch.velocity[:5] != 0.0, axis=1))
    if depth == "pose":
        assert batch.status[5] == "singular" and "pose" in batch.reason[5] and np.all(batch.velocity[5] == 0.0)


def test_lines_batch_stops_only_the_run_whose_edge_collapses_to_a_point(default_scenario: Scenario) -> None:
    scenario = default_scenario.replace(features="ideal", law="ibvs-lines", depth="true")
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    points = goal.target.points
    poses = np.repeat(scenario.pose.initial.cMo[None], 3, axis=0)
    xy, _ = project_points(poses, points)
    uv = scenario.camera.intrinsics.to_pixels(xy)
    uv[1, 1] = uv[1, 0]  # run 1: corners 0 and 1 coincide, the edge between them has no line
    indices = np.arange(len(points), dtype=np.int64)
    batch = law.compute_batch(BatchObservation(indices, uv, goal.intrinsics, goal.target, cMo_true=poses), 0.0)
    assert list(batch.status) == ["ok", "singular", "ok"]
    assert "two distinct" in batch.reason[1] and np.all(batch.velocity[1] == 0.0)
    assert np.array_equal(batch.velocity[0], batch.velocity[2])


@pytest.mark.parametrize("depth", ["pose", "true"])
def test_pbvs_compute_batch_rows_equal_the_live_compute_of_each_run(default_scenario: Scenario, depth: str) -> None:
    scenario = default_scenario.replace(features="ideal", law="pbvs", depth=depth)
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    assert isinstance(law, BatchedLaw)
    rng = np.random.default_rng(8)
    points = goal.target.points
    poses = np.repeat(scenario.pose.initial.cMo[None], 6, axis=0)
    poses[:, :3, 3] += rng.normal(0.0, 0.03, (6, 3))
    xy, _ = project_points(poses, points)
    uv = scenario.camera.intrinsics.to_pixels(xy) + rng.normal(0.0, 0.3, xy.shape)
    uv[5] = uv[5, 0]  # every corner at one pixel: no pose (the run is stopped, the others are not)
    indices = np.arange(len(points), dtype=np.int64)
    batch = law.compute_batch(BatchObservation(indices, uv, goal.intrinsics, goal.target, cMo_true=poses), 0.0)
    for j in range(len(poses)):
        one = law.compute(Observation(indices, uv[j], goal.intrinsics, goal.target, cMo_true=poses[j]), 0.0)
        assert np.array_equal(one.velocity, batch.velocity[j]) and one.status == batch.status[j]
        assert np.array_equal(one.error, batch.error[j])
    assert all(batch.ok[:5])
    if depth == "pose":
        assert batch.status[5] == "singular" and "pose" in batch.reason[5]
        assert np.all(batch.velocity[5] == 0.0)


def test_planar_pose_of_a_batch_is_exact_on_exact_points_and_agrees_with_vppose_on_noisy_ones(
    default_scenario: Scenario,
) -> None:
    sweep = load_sweep("comparison")
    runner = SweepRunner(sweep)
    poses = np.array([runner.pose(i).cMo for i in range(40) if runner.pose(i).valid])
    points = runner.target.points
    xy, Z = project_points(poses, points)
    est, failed = planar_poses(points, xy)
    assert (failed == "").all()
    np.testing.assert_allclose(est, poses, atol=1e-9)
    cam = default_scenario.camera.intrinsics
    uv = cam.to_pixels(xy) + np.random.default_rng(2).normal(0.0, 0.2, xy.shape)
    est, failed = planar_poses(points, cam.to_normalized(uv))
    assert (failed == "").all()
    for j in range(len(poses)):
        vp, _ = estimate_pose(points, uv[j], cam.px, cam.py, cam.u0, cam.v0)
        Z_est = project_points(est[j], points)[1]
        Z_vp = project_points(vp, points)[1]
        np.testing.assert_allclose(Z_est, Z_vp, rtol=1e-4)
    # Degenerate: every point on one image point.
    _, failed = planar_poses(points, np.zeros((1, len(points), 2)))
    assert failed[0] != ""
