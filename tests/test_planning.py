"""The image-space path planner (Mezouar & Chaumette 2000, seed 002): Jacobians against finite differences, the
potentials, the planned trajectories' guarantees (start, end, margin), the planar target's independence of d^* and
its (approximate) insensitivity to intrinsic errors, determinism and clear failures."""

from __future__ import annotations

import numpy as np
import pytest

from vsp.camera import CameraIntrinsics
from vsp.features.homography import HomographyDecomposition
from vsp.features.thetau import thetau_interaction_matrix
from vsp.geometry import exp_se3, inverse, pose_from_tu, rotation_from_thetau, thetau_from_rotation, transform_points
from vsp.planning import (
    ImageBorderPotential,
    KnownTargetScene,
    PlanarTargetScene,
    PlannerSettings,
    PlanningError,
    plan_image_trajectories,
    plan_path,
    resample_in_time,
)
from vsp.planning.planner import min_jerk, planning_force
from vsp.planning.potential import attractive_force
from vsp.planning.scene import (
    configuration_from_pose,
    configuration_jacobian,
    pose_from_configuration,
    thetau_jacobian_inverse,
)
from vsp.target import TagSpec, TargetModel

TAG = TargetModel("tag36h11", (TagSpec(0, 0.16, (0.0, 0.0, 0.0)),))
CD_M_O = pose_from_tu([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])
# 15 cm and 150 deg (mostly about the optical axis) away: the straight path in Y (PBVS's) leaves the image.
LARGE_C_M_O = pose_from_tu([0.15, 0.1, 0.6], np.radians([20.0, -20.0, 150.0]))
SMALL_C_M_O = pose_from_tu([0.08, -0.05, 0.55], np.radians([12.0, -10.0, 20.0]))


def _uv(cam: CameraIntrinsics, cMo: np.ndarray) -> np.ndarray:
    return cam.project(transform_points(cMo, TAG.points))


def _planar_plan(cam: CameraIntrinsics, uv_star, uv0, d_star: float, settings: PlannerSettings | None = None,
                 duration=5.0):
    settings = settings if settings is not None else PlannerSettings()
    dec = HomographyDecomposition.from_pixels(uv_star, uv0, cam)
    scene, Y_i = PlanarTargetScene.from_homography(dec.R, dec.t_over_d, dec.n_star, cam.to_normalized(uv_star), d_star)
    return plan_image_trajectories(scene, Y_i, cam, settings, duration, 1.0 / 30.0)


def _straight_path_margin(scene, Y_i, cam: CameraIntrinsics) -> float:
    """Smallest border margin along Y = lambda Y_i (the attractive force alone, PBVS's geometric path)."""
    worst = np.inf
    for lam in np.linspace(0.0, 1.0, 201):
        xy, Z = scene.image(lam * Y_i)
        worst = min(worst, cam.border_margin(cam.to_pixels(xy)) if np.all(Z > 0) else -np.inf)
    return worst


# -- Jacobians ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [0.3, 1.5, 2.9])
def test_thetau_jacobian_matches_finite_differences_of_theta_u_under_a_body_rotation(theta):
    """d(theta-u of c*Rc)/dt = L_w w for c*Rc(t) = c*Rc exp([w]x t): the sign of the [u]x term of seed 002's L_w."""
    rng = np.random.default_rng(int(theta * 10))
    tu = rng.normal(size=3)
    tu *= theta / np.linalg.norm(tu)
    w = rng.normal(size=3)
    R = rotation_from_thetau(tu)
    h = 1e-6
    plus, minus = R @ rotation_from_thetau(h * w), R @ rotation_from_thetau(-h * w)
    fd = thetau_from_rotation(plus) - thetau_from_rotation(minus)
    np.testing.assert_allclose(thetau_interaction_matrix(tu) @ w, fd / (2 * h), atol=1e-7)


@pytest.mark.parametrize("tu", [[0.0, 0.0, 0.0], [1e-10, 0.0, -2e-10], [0.5, -1.2, 2.0], [0.0, 3.1, 0.0]])
def test_closed_form_inverse_of_the_thetau_jacobian_is_its_inverse(tu):
    np.testing.assert_allclose(thetau_jacobian_inverse(tu) @ thetau_interaction_matrix(tu), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("scale", [1.0, 0.37])
def test_configuration_jacobian_maps_dY_dt_to_the_camera_velocity(scale):
    """T = M dY/dt with M = [[d c*Rc^T, 0], [0, L_w^-1]]: moving the camera by exp(T h) changes Y by M^-1 T h."""
    rng = np.random.default_rng(3)
    cdMc = pose_from_tu(rng.normal(size=3) * 0.3, np.radians([30.0, -60.0, 120.0]))
    T = rng.normal(size=6)
    h = 1e-6
    dY = (
        configuration_from_pose(cdMc @ exp_se3(T, h), scale) - configuration_from_pose(cdMc @ exp_se3(T, -h), scale)
    ) / (2 * h)
    M = configuration_jacobian(configuration_from_pose(cdMc, scale), scale)
    np.testing.assert_allclose(M @ dY, T, atol=1e-7)


def test_configuration_and_pose_are_inverse_maps():
    cdMc = pose_from_tu([0.1, -0.2, 0.3], np.radians([10.0, 40.0, -100.0]))
    np.testing.assert_allclose(pose_from_configuration(configuration_from_pose(cdMc)), cdMc, atol=1e-12)


# -- potentials --------------------------------------------------------------------------------------------------


def test_repulsive_potential_is_zero_far_inside_continuous_at_the_influence_edge_and_infinite_at_the_barrier():
    pot = ImageBorderPotential(640, 480, margin_px=10.0, influence_px=40.0)
    assert pot.value([[320.0, 240.0]]) == 0.0
    np.testing.assert_array_equal(pot.gradient([[320.0, 240.0]]), 0.0)
    # Just inside the influence edge (u = 10 + 40 - 1e-6): value and slope ~ 0, the function is C^1 there.
    assert pot.value([[50.0 - 1e-6, 240.0]]) < 1e-12
    assert abs(pot.gradient([[50.0 - 1e-6, 240.0]])[0, 0]) < 1e-9
    values = [pot.value([[10.0 + d, 240.0]]) for d in (20.0, 5.0, 1.0, 1e-3)]
    assert all(a < b for a, b in zip(values, values[1:], strict=False))  # grows as the point nears the barrier ...
    assert values[-1] > 3.0  # ... without bound (-log(delta / a))
    assert pot.value([[10.0, 240.0]]) == np.inf and pot.value([[-5.0, 240.0]]) == np.inf
    assert pot.gradient([[15.0, 240.0]])[0, 0] < 0.0  # dV/du < 0 near the left border: the force pushes right
    with pytest.raises(ValueError, match="barrier"):
        pot.gradient([[9.0, 240.0]])


def test_repulsive_potential_gradient_matches_finite_differences():
    pot = ImageBorderPotential(640, 480, 10.0, 40.0)
    uv = np.array([[30.0, 460.0], [600.0, 25.0], [320.0, 240.0]])
    h = 1e-5
    fd = np.zeros_like(uv)
    for j in range(3):
        for c in range(2):
            d = np.zeros_like(uv)
            d[j, c] = h
            fd[j, c] = (pot.value(uv + d) - pot.value(uv - d)) / (2 * h)
    np.testing.assert_allclose(pot.gradient(uv), fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("target", ["known", "planar"])
def test_repulsive_force_is_minus_the_gradient_in_Y_of_the_border_potential(vga, target):
    """F_r = -M^T L^T (dV_r/ds)^T (seed 002) equals -dV_r(s(Y))/dY by central differences."""
    if target == "known":
        scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, CD_M_O, TAG.points)
    else:
        cRcd = (LARGE_C_M_O @ inverse(CD_M_O))[:3, :3]
        t_over_d = (LARGE_C_M_O @ inverse(CD_M_O))[:3, 3] / 0.5
        scene, Y_i = PlanarTargetScene.from_homography(
            cRcd, t_over_d, [0.0, 0.0, 1.0], vga.to_normalized(_uv(vga, CD_M_O)), d_star=0.8
        )
    potential = ImageBorderPotential(640, 480, 10.0, 150.0)
    Y = 0.6 * Y_i
    uv = vga.to_pixels(scene.image(Y)[0])
    assert np.any(potential.gradient(uv) != 0)  # some point is within the influence distance here
    F, repulsive = planning_force(scene, Y, uv, vga, potential, alpha=1.0)
    assert repulsive
    F_r = F - attractive_force(Y, 1.0)
    h = 1e-6
    grad = np.zeros(6)
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        grad[i] = (
            potential.value(vga.to_pixels(scene.image(Y + d)[0]))
            - potential.value(vga.to_pixels(scene.image(Y - d)[0]))
        ) / (2 * h)
    np.testing.assert_allclose(F_r, -grad, rtol=1e-5, atol=1e-6 * np.abs(grad).max())


# -- scenes ------------------------------------------------------------------------------------------------------


def test_planar_scene_homography_images_equal_the_projected_model(vga):
    """x_k ~ H_k x* with H_k = c*Rc^T (I - (t_k/d*) n*^T) (seed eq. (11)) is the model seen from Y_k, and
    Z = rho d^* (seed eq. (8)) its depth, when d^* is the true d*."""
    cdMo = pose_from_tu([0.05, -0.02, 0.6], np.radians([15.0, -10.0, 5.0]))  # a tilted plane
    n_star = cdMo[:3, 2]
    d_star = float(n_star @ cdMo[:3, 3])
    known, _ = KnownTargetScene.from_poses(LARGE_C_M_O, cdMo, TAG.points)
    xy_star = known.image(np.zeros(6))[0]
    planar = PlanarTargetScene(xy_star, n_star, d_star)
    for Y in (np.array([0.1, -0.05, 0.08, 0.3, -0.2, 1.2]), np.array([-0.02, 0.04, -0.1, 0.0, 0.5, -2.0])):
        Y_planar = Y.copy()
        Y_planar[:3] /= d_star
        xy_k, Z_k = known.image(Y)
        xy_p, Z_p = planar.image(Y_planar)
        np.testing.assert_allclose(xy_p, xy_k, atol=1e-12)
        np.testing.assert_allclose(Z_p, Z_k, atol=1e-12)


def test_known_scene_start_configuration_reproduces_the_initial_image(vga):
    scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, CD_M_O, TAG.points)
    np.testing.assert_allclose(vga.to_pixels(scene.image(Y_i)[0]), _uv(vga, LARGE_C_M_O), atol=1e-9)
    np.testing.assert_allclose(vga.to_pixels(scene.image(np.zeros(6))[0]), _uv(vga, CD_M_O), atol=1e-9)


# -- planned trajectories ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("target", ["known", "planar"])
def test_plan_keeps_every_point_beyond_the_margin_where_the_straight_path_leaves_the_image(vga, target):
    """On the large displacement, Y = lambda Y_i (attraction only) takes points out of the image; the planned
    trajectories start at the initial image, end at the desired one and never come closer than margin_px."""
    settings = PlannerSettings(margin_px=10.0)
    uv_star, uv0 = _uv(vga, CD_M_O), _uv(vga, LARGE_C_M_O)
    if target == "known":
        scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, CD_M_O, TAG.points)
        plan = plan_image_trajectories(scene, Y_i, vga, settings, 5.0, 1 / 30)
    else:
        dec = HomographyDecomposition.from_pixels(uv_star, uv0, vga)
        scene, Y_i = PlanarTargetScene.from_homography(dec.R, dec.t_over_d, dec.n_star, vga.to_normalized(uv_star), 0.5)
        plan = plan_image_trajectories(scene, Y_i, vga, settings, 5.0, 1 / 30)
    assert _straight_path_margin(scene, Y_i, vga) < 0.0
    np.testing.assert_allclose(plan.uv[0], uv0, atol=1e-6)
    np.testing.assert_allclose(plan.uv[-1], uv_star, atol=1e-6)
    assert plan.path.repulsive_steps > 0
    assert plan.path.min_margin_px >= settings.margin_px
    assert plan.min_margin_px >= settings.margin_px  # also between the steps, at the camera rate


def test_plan_without_border_trouble_is_the_straight_line_in_Y(vga):
    """Far from the borders only the attraction acts: every step goes along -Y, so Y_k stays on the segment."""
    scene, Y_i = KnownTargetScene.from_poses(SMALL_C_M_O, CD_M_O, TAG.points)
    path = plan_path(scene, Y_i, vga, PlannerSettings(influence_px=5.0))
    assert path.repulsive_steps == 0
    unit = Y_i / np.linalg.norm(Y_i)
    off_line = path.Y - np.outer(path.Y @ unit, unit)
    assert np.abs(off_line).max() < 1e-12
    assert np.all(np.diff(np.linalg.norm(path.Y, axis=1)) < 0)


def test_resampled_plan_is_at_the_camera_rate_and_starts_and_stops_at_rest(vga):
    scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, CD_M_O, TAG.points)
    path = plan_path(scene, Y_i, vga, PlannerSettings())
    plan = resample_in_time(path, scene, vga, 4.0, 0.04)
    np.testing.assert_allclose(np.diff(plan.t), 0.04)
    assert plan.t[-1] >= 4.0 and len(plan.t) == 101
    speed = np.abs(np.diff(plan.uv, axis=0)).max(axis=(1, 2))
    assert speed[0] < 0.05 * speed.max() and speed[-1] < 0.05 * speed.max()  # min-jerk: zero velocity at both ends
    np.testing.assert_allclose(plan.Y[-1], 0.0)
    assert min_jerk(0.5) == pytest.approx(0.5) and min_jerk(1.0) == 1.0
    xy_mid, _ = plan.at(1.02)  # interpolation between samples 25 and 26
    np.testing.assert_allclose(xy_mid, 0.5 * (plan.xy[25] + plan.xy[26]), atol=1e-12)


def test_planning_is_deterministic(vga):
    uv_star, uv0 = _uv(vga, CD_M_O), _uv(vga, LARGE_C_M_O)
    a = _planar_plan(vga, uv_star, uv0, 0.5)
    b = _planar_plan(vga, uv_star, uv0, 0.5)
    assert np.array_equal(a.uv, b.uv) and np.array_equal(a.path.Y, b.path.Y)


# -- seed claims for the planar target ---------------------------------------------------------------------------


def test_planar_plan_does_not_depend_on_d_star(vga):
    """d^* enters L(s, d^*) and M(d^*) but cancels in their product (seed 002, "Influence of d*")."""
    uv_star, uv0 = _uv(vga, CD_M_O), _uv(vga, LARGE_C_M_O)
    reference = _planar_plan(vga, uv_star, uv0, 0.5)
    assert reference.path.repulsive_steps > 0  # the repulsion, where d^* enters, is at work
    for d_star in (0.137, 0.61, 3.3):
        plan = _planar_plan(vga, uv_star, uv0, d_star)
        np.testing.assert_allclose(plan.uv, reference.uv, atol=1e-6)
        np.testing.assert_allclose(plan.depth, reference.depth * d_star / 0.5, rtol=1e-9)  # only Z* scales


@pytest.mark.parametrize("initial", ["large", "small"])
@pytest.mark.parametrize("factor", [1.2, 0.8])
def test_planar_plan_with_20pc_intrinsic_errors_stays_within_a_tenth_of_the_path_length(vga, initial, factor):
    """Seed hypothesis H1 (errors on A propagate along the path as the initial one) would make the planned pixel
    trajectories identical whatever the calibration. It holds only approximately: with px, py, u0, v0 all off by
    20% and d^* off by 20%, the planned pixels differ at most by 10% of the longest planned image path (measured:
    6-8% on the 150 deg displacement, ~3% on the small one); the start and the end are exact."""
    cMo = LARGE_C_M_O if initial == "large" else SMALL_C_M_O
    uv_star, uv0 = _uv(vga, CD_M_O), _uv(vga, cMo)
    exact = _planar_plan(vga, uv_star, uv0, 0.5)
    wrong = _planar_plan(vga.scaled([factor] * 4), uv_star, uv0, 0.5 * 1.2)
    longest = max(np.linalg.norm(np.diff(exact.uv[:, j], axis=0), axis=1).sum() for j in range(4))
    difference = np.abs(wrong.uv - exact.uv).max()
    assert difference <= 0.10 * longest, f"{difference:.1f} px for a {longest:.0f} px path"
    np.testing.assert_allclose(wrong.uv[0], uv0, atol=1e-6)
    np.testing.assert_allclose(wrong.uv[-1], uv_star, atol=1e-6)


# -- failures ----------------------------------------------------------------------------------------------------


def test_initial_image_inside_the_margin_is_a_clear_planning_error(vga):
    scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, CD_M_O, TAG.points)
    margin = vga.border_margin(_uv(vga, LARGE_C_M_O)) + 1.0
    with pytest.raises(PlanningError, match="initial image.*margin_px"):
        plan_path(scene, Y_i, vga, PlannerSettings(margin_px=margin))


def test_desired_image_inside_the_margin_is_a_clear_planning_error(vga):
    cdMo = pose_from_tu([0.0, 0.0, 0.2], [0.0, 0.0, 0.0])  # the tag fills the image
    scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, cdMo, TAG.points)
    with pytest.raises(PlanningError, match="desired image"):
        plan_path(scene, Y_i, vga, PlannerSettings(margin_px=20.0))


def test_too_few_steps_is_a_clear_planning_error(vga):
    scene, Y_i = KnownTargetScene.from_poses(LARGE_C_M_O, CD_M_O, TAG.points)
    with pytest.raises(PlanningError, match="max_steps = 20"):
        plan_path(scene, Y_i, vga, PlannerSettings(max_steps=20))


@pytest.mark.parametrize(
    "kwargs, message",
    [({"alpha": 0.0}, "alpha"), ({"step": -1.0}, "step"), ({"margin_px": float("nan")}, "margin_px"),
     ({"max_steps": 0}, "max_steps")],
)
def test_bad_planner_settings_are_rejected_with_the_setting_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PlannerSettings(**kwargs)


def test_planar_scene_rejects_a_normal_that_does_not_face_the_camera(vga):
    with pytest.raises(ValueError, match="n\\* does not face"):
        PlanarTargetScene(vga.to_normalized(_uv(vga, CD_M_O)), [0.0, 0.0, -1.0], 0.5)
