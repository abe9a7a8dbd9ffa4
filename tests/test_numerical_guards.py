"""Numerical guards: every degenerate case has a defined, tested behaviour.

- theta = pi (and just below it) in theta-u extraction, its interaction matrix, the SE(3) log and the recorded
  quaternion: accurate, finite;
- near-singular interaction matrices: the law stops (status "singular", zero velocity) exactly when the condition
  number exceeds ``safety.max_condition_number``;
- Z <= 0: every law refuses (zero velocity), the ideal tracker and the renderer lose what is behind the camera;
- homography decomposition without a physical solution: reported natively (violations), refused by the partial
  pose (DegenerateGeometry), a "singular" stop for the laws on it;
- whatever a law or a tracker returns, the loop never sends nan, inf or an exception to the robot.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import vsp._core as core
from vsp.control.base import Command, ServoSettings, damped_pinv, servo_command
from vsp.features.observation import Observation
from vsp.features.partial_pose import DegenerateGeometry, partial_pose_from_homography
from vsp.features.points import point_interaction_matrix
from vsp.features.thetau import sinc, thetau_interaction_matrix
from vsp.geometry import exp_se3, log_se3, pose_from_tu, rotation_from_thetau, skew, thetau_from_rotation
from vsp.layout.foxglove import quaternion, rotation_from_quaternion
from vsp.pipeline.loop import ServoLoop
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.frame import Frame
from vsp.source.synthetic import SyntheticCamera
from vsp.tracker.detections import Detections
from vsp.tracker.ideal import IdealTracker

AXES = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, 0, 0), (0, -1, 0), (1, 1, 0), (1, -1, 1), (0.3, -0.2, 0.9),
        (1e-9, 0, 1), (-0.6, 0.8, 1e-7)]
#: pi - theta: exactly pi, in the near-pi branch (< 1e-4), at the branch boundary, and in the regular branch.
BELOW_PI = [0.0, 1e-15, 1e-12, 1e-9, 1e-6, 9.99e-5, 1e-4, 1.0001e-4, 1e-3, 0.1]


def unit(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a / np.linalg.norm(a)


@pytest.fixture(scope="module")
def default() -> Scenario:
    return load_scenario(resolve("default"))


# -- theta = pi ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("below_pi", BELOW_PI)
def test_thetau_extraction_at_and_near_pi_gives_back_the_rotation(axis, below_pi):
    u, theta = unit(axis), math.pi - below_pi
    R = rotation_from_thetau(theta * u)
    tu = thetau_from_rotation(R)
    assert np.all(np.isfinite(tu)) and np.linalg.norm(tu) <= math.pi + 1e-12
    assert abs(np.linalg.norm(tu) - theta) < 1e-7
    np.testing.assert_allclose(rotation_from_thetau(tu), R, atol=1e-10)
    if below_pi > 1e-9:  # the axis is defined: the same one, not its opposite
        np.testing.assert_allclose(unit(tu), u, atol=1e-6)
    elif below_pi == 0.0:  # exactly pi: u and -u are the same rotation; the one with its largest component positive
        assert unit(tu)[np.argmax(np.abs(tu))] > 0 and abs(abs(unit(tu) @ u) - 1.0) < 1e-9


def test_thetau_extraction_of_a_slightly_non_orthonormal_half_turn_is_finite():
    rng = np.random.default_rng(0)
    for _ in range(200):
        R = rotation_from_thetau(math.pi * unit(rng.normal(size=3))) + 1e-9 * rng.normal(size=(3, 3))
        tu = thetau_from_rotation(R)
        assert np.all(np.isfinite(tu)) and abs(np.linalg.norm(tu) - math.pi) < 1e-6


@pytest.mark.parametrize("below_pi", [0.0, 1e-9, 1e-4, 0.1])
def test_thetau_interaction_matrix_at_pi_is_finite_invertible_and_keeps_its_identities(below_pi):
    """det L_w = 1 / sinc^2(theta/2) (seed 000, eq. (9)) and L_w theta u = theta u (eq. (10)) hold up to pi."""
    for axis in AXES[:6]:
        tu = (math.pi - below_pi) * unit(axis)
        L = thetau_interaction_matrix(tu)
        assert np.all(np.isfinite(L))
        theta = np.linalg.norm(tu)
        assert np.linalg.det(L) == pytest.approx(1.0 / sinc(theta / 2) ** 2, rel=1e-9)
        np.testing.assert_allclose(L @ tu, tu, atol=1e-12)
        assert np.linalg.cond(L) < 10.0  # well conditioned: the rotation task has no singularity at pi


@pytest.mark.parametrize("below_pi", [0.0, 1e-12, 1e-6, 1e-3])
def test_se3_log_and_exp_round_trip_at_half_turns(below_pi):
    for axis in AXES:
        M = pose_from_tu([0.1, -0.2, 0.3], (math.pi - below_pi) * unit(axis))
        screw = log_se3(M)
        assert np.all(np.isfinite(screw))
        np.testing.assert_allclose(exp_se3(screw, 1.0), M, atol=1e-9)


@pytest.mark.parametrize("below_pi", [0.0, 1e-12, 1e-6])
def test_recorded_quaternions_of_half_turns_decode_to_the_rotation(below_pi):
    for axis in AXES:
        R = rotation_from_thetau((math.pi - below_pi) * unit(axis))
        q = quaternion(R)
        assert all(math.isfinite(c) for c in q) and q[3] >= 0.0
        np.testing.assert_allclose(rotation_from_quaternion(*q), R, atol=1e-12)


# -- near-singular interaction matrices ----------------------------------------------------------------------------


def test_an_exactly_singular_matrix_has_infinite_condition_and_stops_the_law():
    L = point_interaction_matrix(np.zeros((4, 2)), np.full(4, 0.5))  # four points on top of each other: rank 2
    _, cond = damped_pinv(L)
    assert cond > 1e15
    cmd = servo_command(L, np.ones(8), ServoSettings.constant(0.5, 1e6))
    assert cmd.status == "singular" and np.array_equal(cmd.velocity, np.zeros(6))
    _, cond = damped_pinv(np.zeros((8, 6)))
    assert cond == math.inf


def test_the_law_stops_exactly_when_the_condition_number_passes_the_bound():
    """Four points of a square of half-side s at Z = 0.5 m: as s shrinks, L's condition number grows without bound;
    the command is "ok" (finite, non-zero) while cond <= bound and a zero-velocity "singular" stop beyond."""
    bound = 1e5
    settings = ServoSettings.constant(0.5, bound)
    seen = set()
    for s in np.geomspace(0.2, 1e-8, 60):
        xy = s * np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
        L = point_interaction_matrix(xy, np.full(4, 0.5))
        cond = np.linalg.cond(L)
        cmd = servo_command(L, 0.01 * np.ones(8), settings)
        assert np.all(np.isfinite(cmd.velocity))
        if cond <= bound * (1 - 1e-9):
            assert cmd.status == "ok" and np.linalg.norm(cmd.velocity) > 0
        elif cond > bound * (1 + 1e-9):
            assert cmd.status == "singular" and np.array_equal(cmd.velocity, np.zeros(6))
        seen.add(cmd.status)
    assert seen == {"ok", "singular"}


def test_a_run_whose_matrix_is_too_ill_conditioned_ends_singular_without_moving(default):
    s = default.replace(features="ideal", safety={"max_condition_number": 1.5, "max_target_distance_m": 10.0,
                                                  "max_linear_velocity": 0.0, "max_angular_velocity": 0.0})
    summary = ServoLoop(s).run()
    assert summary.status == "singular" and summary.iterations == 1
    assert "ill-conditioned" in summary.reason and summary.camera_path_length_m == 0.0


# -- Z <= 0 ----------------------------------------------------------------------------------------------------------

#: Every law with a depth source, and whether its features need the depth Z of the points (IBVS points: L(Z);
#: 2 1/2 D: log Z and rho; the others need a pose or a plane, not Z).
LAW_DEPTHS = [("ibvs", "true", True), ("ibvs", "pose", False), ("ibvs-lines", "true", False),
              ("pbvs", "true", False), ("hybrid", "true", True), ("hybrid", "homography", False),
              ("hybrid-t", "true", True), ("planned", "pose", False)]


def _law_loop(default: Scenario, law: str, depth: str) -> ServoLoop:
    return ServoLoop(default.replace(law=law, depth=depth, features="ideal"))


@pytest.mark.parametrize("law, depth, needs_z", LAW_DEPTHS)
@pytest.mark.parametrize("z", [0.0, -1e-12, -0.5])
def test_a_point_at_or_behind_the_camera_plane_never_gives_a_motion_on_that_depth(default, law, depth, needs_z, z):
    """The measured image is the goal's shifted by 5 px, but the true pose puts the target's corners at depth
    <= 0 (all of them, or some: the target crossing the camera plane). Laws whose features need Z refuse with zero
    velocity; no law raises or returns nan (whatever they conclude from such inconsistent data)."""
    loop = _law_loop(default, law, depth)
    flat = pose_from_tu([0.0, 0.0, z], [0.0, 0.0, 0.0])
    tilted = pose_from_tu([0.0, 0.0, z], np.radians([0.0, 60.0, 0.0]))  # corners at z -/+ 6.9 cm
    for cMo in (flat, tilted):
        Zs = (loop.target.points @ cMo[:3, :3].T + cMo[:3, 3])[:, 2]
        assert np.any(Zs <= 0.0)
        obs = Observation(np.arange(4), loop.goal.uv_star + 5.0, loop.intrinsics, loop.target, cMo_true=cMo)
        with np.errstate(divide="ignore", invalid="ignore"):
            cmd = loop._compute(obs, 0.1)
        assert np.all(np.isfinite(cmd.velocity)) and np.all(np.isfinite(cmd.error))
        if needs_z:
            assert cmd.status == "singular" and np.array_equal(cmd.velocity, np.zeros(6)), cmd.extras


def test_the_interaction_matrix_at_z_zero_is_infinite_and_the_laws_never_build_it():
    with np.errstate(divide="ignore", invalid="ignore"):
        L = point_interaction_matrix([[0.1, 0.2]], [0.0])
    assert not np.all(np.isfinite(L))  # which is why the laws check Z > 0 first (previous test)


def test_the_ideal_tracker_and_the_renderer_lose_what_is_behind_the_camera(default):
    cam = default.camera.intrinsics
    target = default.target.model
    for cMo in (pose_from_tu([0.0, 0.0, -0.5], [0.0, 0.0, 0.0]), pose_from_tu([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
                pose_from_tu([0.0, 0.0, 0.05], np.radians([0.0, 80.0, 0.0]))):
        with np.errstate(divide="ignore", invalid="ignore"):  # corners on the camera plane project to infinity
            d = IdealTracker(cam, target, keep_out_of_view=True).process(Frame(0, 0.0, None, cMo))
        assert len(d.ids) == 0
        image = SyntheticCamera(cam, target, supersample=1).render(cMo)
        assert image.shape == (cam.height, cam.width) and image.min() == image.max()  # nothing drawn


# -- homography decomposition without a physical solution ----------------------------------------------------------


def _view(H: np.ndarray, n: int = 6, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    xs = np.random.default_rng(seed).uniform(-0.3, 0.3, (n, 2))
    q = np.column_stack([xs, np.ones(n)]) @ H.T
    return xs, q[:, :2] / q[:, 2:3]


def test_a_camera_behind_the_plane_gives_no_physical_decomposition():
    """H = R + t n^T with 1 + n^T R^T t < 0: the current camera crossed the plane (it would see the target from
    behind). Native: solutions are returned, det(H) = d/d* < 0 says so; every candidate fails the visibility test
    or the plane side. The partial pose refuses it."""
    R = rotation_from_thetau(np.radians([0.0, 91.0, 0.0]))
    t, n = np.array([0.0, 0.0, 1000.0]), np.array([0.0, 0.0, 1.0])
    H = R + np.outer(t, n)
    xs, x = _view(H, 1)
    Hn, solutions, pure = core.decompose_homography(H, xs, x)
    assert not pure and np.linalg.det(Hn) < 0
    assert all(v > 0 for *_, v in solutions)  # no candidate puts the point in front of both cameras
    cam = load_scenario(resolve("default")).camera.intrinsics
    rng = np.random.default_rng(1)
    uv_star = cam.to_pixels(rng.uniform(-0.3, 0.3, (6, 2)))
    xs6 = cam.to_normalized(uv_star)
    q = np.column_stack([xs6, np.ones(6)]) @ (rotation_from_thetau([0.0, 0.2, 0.0]) @ np.diag([-1.0, 1.0, 1.0])).T
    uv_mirrored = cam.to_pixels(q[:, :2] / q[:, 2:3])  # a mirror image: det H < 0
    with pytest.raises(DegenerateGeometry, match="no physical solution"):
        partial_pose_from_homography(uv_star, uv_mirrored, cam)


def test_points_behind_the_current_camera_leave_every_candidate_unphysical():
    """Half of the points with (H x*)_z < 0 (behind the current camera): every candidate has violations."""
    xs = np.array([[0.1, 0.1], [-0.1, 0.1], [0.1, -0.1], [-0.1, -0.1]])
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [5.0, 0.0, 0.1]])  # (H x*)_z = 5 x + 0.1: < 0 for x < -0.02
    q = np.column_stack([xs, np.ones(4)]) @ H.T
    x = q[:, :2] / q[:, 2:3]
    _, solutions, _ = core.decompose_homography(H, xs, x)
    assert solutions and all(v > 0 for *_, v in solutions)


@pytest.mark.parametrize("law, depth", [("hybrid", "homography"), ("hybrid-t", "homography"),
                                        ("pbvs", "homography"), ("ibvs", "homography")])
def test_laws_on_the_homography_stop_on_a_mirrored_view(default, law, depth):
    loop = _law_loop(default, law, depth)
    uv_star = loop.goal.uv_star
    mirrored = uv_star[[1, 0, 3, 2]]  # the tag seen from behind (left and right swapped)
    obs = Observation(np.arange(4), mirrored, loop.intrinsics, loop.target)
    cmd = loop._compute(obs, 0.1)
    assert cmd.status == "singular" and np.array_equal(cmd.velocity, np.zeros(6))
    assert "no physical solution" in cmd.extras.get("reason", "")


# -- the loop's last line of defence -------------------------------------------------------------------------------


def test_a_law_returning_nan_or_raising_is_a_singular_stop_not_a_motion(default):
    loop = ServoLoop(default.replace(features="ideal"))
    frame = Frame(0, 0.0, None, default.pose.initial.cMo)
    loop.law.compute = lambda obs, t: Command(np.full(6, np.nan), np.zeros(8))  # type: ignore[method-assign]
    step = loop.process(frame)
    assert step.outcome == "singular" and np.array_equal(step.velocity, np.zeros(6))
    assert "non-finite" in step.reason

    def raising(obs, t):  # type: ignore[no-untyped-def]
        raise np.linalg.LinAlgError("SVD did not converge")

    loop.law.compute = raising  # type: ignore[method-assign]
    step = loop.process(frame)
    assert step.outcome == "singular" and np.array_equal(step.velocity, np.zeros(6))
    assert "LinAlgError: SVD did not converge" in step.reason


def test_points_a_tracker_reports_at_nan_are_not_measured(default):
    loop = ServoLoop(default.replace(features="ideal"))
    good = loop.tracker.process(Frame(0, 0.0, None, default.pose.initial.cMo))
    corners = good.corners.copy()
    corners[0, 1] = [np.nan, 3.0]
    corners[0, 2] = [np.inf, 3.0]

    class NanTracker:
        def process(self, frame):  # type: ignore[no-untyped-def]
            return Detections(good.ids, corners, "ideal")

        def reset(self) -> None: ...

    loop.tracker = NanTracker()  # type: ignore[assignment]
    step = loop.process(Frame(0, 0.0, None, default.pose.initial.cMo))
    assert list(step.observation.indices) == [0, 3]  # two corners left: fewer than 4, the target is lost
    assert step.target_lost and np.array_equal(step.velocity, np.zeros(6))


def test_skew_and_rodrigues_stay_finite_for_huge_and_tiny_angles():
    for tu in ([1e-300, 0, 0], [0, 1e-9, 0], [1e6, 0, 0], [3 * math.pi, 0, 0]):
        R = rotation_from_thetau(tu)
        assert np.all(np.isfinite(R))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
    assert np.array_equal(skew([1, 2, 3]) @ [4, 5, 6], np.cross([1, 2, 3], [4, 5, 6]))
