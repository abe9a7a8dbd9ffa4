"""Every interaction matrix equals the finite differences of the simulator's own projection under camera motion.

The camera moves as the simulated robot moves it (``cMo <- exp(v dt)^-1 cMo``); each column of the numerical
matrix is the central difference (s(+h e_k) - s(-h e_k)) / 2h of the feature after a motion with unit velocity along
one axis of the screw for h seconds. With h = 1e-6 the truncation error is O(h^2) ~ 1e-12 and the rounding error
O(eps / h) ~ 1e-10, so a relative error (Frobenius norm) below 1e-5 leaves four orders of magnitude of margin for
the formulas, and any sign or factor mistake in a block gives a relative error of order 1.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import pytest

from vsp.camera import CameraIntrinsics
from vsp.control.base import Goal, ServoSettings
from vsp.control.hybrid import Hybrid
from vsp.control.hybrid_t import HybridT
from vsp.control.pbvs import PBVS
from vsp.features.extended_point import extended_point_interaction_matrix
from vsp.features.lines import line_interaction_matrix, line_parameters, plane_in_camera, target_edges
from vsp.features.observation import BatchObservation, Observation
from vsp.features.partial_pose import partial_pose_from_homography, partial_pose_from_poses
from vsp.features.points import point_interaction_matrix, project_points
from vsp.features.thetau import sinc, thetau_interaction_matrix
from vsp.features.translation import translation_interaction_matrix
from vsp.geometry import inverse, pose_from_tu, skew, thetau_from_rotation
from vsp.robot.simulated import SimulatedRobot
from vsp.target import TagSpec, TargetModel

H = 1e-6
TOL = 1e-5

CAM = CameraIntrinsics(640, 480, 600.0, 600.0, 320.0, 240.0)
TARGET = TargetModel("tag36h11", (TagSpec(0, 0.12, (0.0, 0.0, 0.0)), TagSpec(1, 0.06, (0.15, 0.05, 0.0))))
DESIRED = pose_from_tu([0.02, -0.01, 0.5], np.radians([4.0, -3.0, 10.0]))

# Current poses: small and large displacements, a strongly tilted plane, and a rotation close to pi.
POSES = {
    "near": pose_from_tu([0.03, -0.02, 0.55], np.radians([8.0, -6.0, 15.0])),
    "tilted": pose_from_tu([-0.05, 0.04, 0.7], np.radians([35.0, 25.0, -40.0])),
    "turned": pose_from_tu([0.0, 0.01, 0.45], np.radians([5.0, -4.0, 170.0])),
}


def finite_differences(feature: Callable[[np.ndarray], np.ndarray], cMo: np.ndarray) -> np.ndarray:
    """Numerical interaction matrix of ``feature(cMo)`` under the simulated robot's motion."""
    cols = []
    for k in range(6):
        values = []
        for sign in (1.0, -1.0):
            robot = SimulatedRobot(cMo)
            v = np.zeros(6)
            v[k] = sign
            robot.send_velocity(v, H)
            values.append(feature(robot.target_pose()))
        cols.append((values[0] - values[1]) / (2 * H))
    return np.array(cols).T


def relative_error(L: np.ndarray, L_fd: np.ndarray) -> float:
    return float(np.linalg.norm(L - L_fd) / np.linalg.norm(L_fd))


def lines_of(cMo: np.ndarray) -> np.ndarray:
    xy, _ = project_points(cMo, TARGET.points)
    E = target_edges(TARGET)
    return line_parameters(xy[E[:, 0]], xy[E[:, 1]])


def cdMc(cMo: np.ndarray) -> np.ndarray:
    return DESIRED @ inverse(cMo)


@pytest.mark.parametrize("pose", POSES)
def test_point_interaction_matrix_matches_finite_differences(pose):
    cMo = POSES[pose]
    xy, Z = project_points(cMo, TARGET.points)
    L_fd = finite_differences(lambda M: project_points(M, TARGET.points)[0].reshape(-1), cMo)
    assert relative_error(point_interaction_matrix(xy, Z), L_fd) < TOL


@pytest.mark.parametrize("pose", POSES)
def test_line_interaction_matrix_matches_finite_differences(pose):
    cMo = POSES[pose]
    L_fd = finite_differences(lambda M: lines_of(M).reshape(-1), cMo)
    L = line_interaction_matrix(lines_of(cMo), plane_in_camera(cMo))
    assert relative_error(L, L_fd) < TOL


def test_line_matrix_does_not_depend_on_how_the_plane_equation_is_scaled():
    cMo = POSES["tilted"]
    plane = plane_in_camera(cMo)
    s = lines_of(cMo)
    assert np.allclose(line_interaction_matrix(s, plane), line_interaction_matrix(s, -3.0 * plane), atol=1e-12)


def test_the_issue_sign_of_l_rho_disagrees_with_finite_differences():
    """The issue writes l_rho = -(A rho cos + B rho sin + C) / D; with that sign the rho rows' translation block is
    negated and the matrix is off by a relative error of order 1 (docs/laws.md)."""
    cMo = POSES["near"]
    L_fd = finite_differences(lambda M: lines_of(M).reshape(-1), cMo)
    L_issue = line_interaction_matrix(lines_of(cMo), plane_in_camera(cMo))
    L_issue[0::2, :3] *= -1.0
    assert relative_error(L_issue, L_fd) > 0.1


@pytest.mark.parametrize("pose", POSES)
def test_thetau_interaction_matrix_matches_finite_differences(pose):
    cMo = POSES[pose]
    L_fd = finite_differences(lambda M: thetau_from_rotation(cdMc(M)[:3, :3]), cMo)
    L = np.hstack([np.zeros((3, 3)), thetau_interaction_matrix(thetau_from_rotation(cdMc(cMo)[:3, :3]))])
    assert relative_error(L, L_fd) < TOL


def test_issue_form_of_L_w_holds_with_the_axis_of_cRcd_and_fails_with_that_of_cdRc():
    """L_w = I - theta/2 [u]x + (1 - sinc theta / sinc^2(theta/2)) [u]x^2 of the papers and the issue is right when u is
    the axis of R = cRc* (the homography's rotation), and transposed (wrong) with the axis of the feature's c*Rc."""
    cMo = POSES["tilted"]
    tu = thetau_from_rotation(cdMc(cMo)[:3, :3])
    theta = float(np.linalg.norm(tu))
    L_fd = finite_differences(lambda M: thetau_from_rotation(cdMc(M)[:3, :3]), cMo)[:, 3:]

    def issue_form(u: np.ndarray) -> np.ndarray:
        U = skew(u)
        return np.eye(3) - theta / 2 * U + (1 - sinc(theta) / sinc(theta / 2) ** 2) * U @ U

    u_cRcd = thetau_from_rotation(inverse(cdMc(cMo))[:3, :3]) / theta
    assert relative_error(issue_form(u_cRcd), L_fd) < TOL
    assert relative_error(issue_form(tu / theta), L_fd) > 0.1


@pytest.mark.parametrize("pose", POSES)
def test_extended_point_interaction_matrix_matches_finite_differences(pose):
    """(x, y, log Z) of every target point."""
    cMo = POSES[pose]

    def extended(M: np.ndarray) -> np.ndarray:
        xy, Z = project_points(M, TARGET.points)
        return np.column_stack([xy, np.log(Z)]).reshape(-1)

    xy, Z = project_points(cMo, TARGET.points)
    L = np.vstack([extended_point_interaction_matrix(x, y, z) for (x, y), z in zip(xy, Z, strict=False)])
    assert relative_error(L, finite_differences(extended, cMo)) < TOL


@pytest.mark.parametrize("pose", POSES)
def test_translation_interaction_matrix_matches_finite_differences(pose):
    """t = c*tc: d t / dt = [c*Rc, 0] (v, w)."""
    cMo = POSES[pose]
    L_fd = finite_differences(lambda M: cdMc(M)[:3, 3], cMo)
    assert relative_error(translation_interaction_matrix(cdMc(cMo)[:3, :3]), L_fd) < TOL


# -- the laws' assembled matrices -------------------------------------------------------------------------------


def _goal() -> Goal:
    xy_star, _ = project_points(DESIRED, TARGET.points)
    return Goal(CAM.to_pixels(xy_star), DESIRED, CAM, TARGET, cdMo_true=DESIRED)


def _observation(cMo: np.ndarray) -> Observation:
    xy, _ = project_points(cMo, TARGET.points)
    return Observation(np.arange(len(TARGET.points)), CAM.to_pixels(xy), CAM, TARGET, cMo_true=cMo)


def _law_task(law: Hybrid | PBVS) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
    """(task error e(cMo), the law's interaction matrix L(cMo)) with the true partial pose."""

    def error(cMo: np.ndarray) -> np.ndarray:
        obs = _observation(cMo)
        if isinstance(law, PBVS):
            cdRc, cdtc, _ = law.relative_pose(BatchObservation.of(obs))
            return law.features(cdRc, cdtc)[0]
        batch = BatchObservation.of(obs)
        pp = law.partial_poses(batch)
        return law.task_error(law.references(batch, pp), pp)[0]

    def matrix(cMo: np.ndarray) -> np.ndarray:
        obs = _observation(cMo)
        if isinstance(law, PBVS):
            return law.interaction_matrix(law.relative_pose(BatchObservation.of(obs))[0])[0]
        batch = BatchObservation.of(obs)
        pp = law.partial_poses(batch)
        ref = law.references(batch, pp)
        return law.interaction_matrix(ref, pp, ref.rho * pp.d_star)[0]

    return error, matrix


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("reference_point", ["centroid", 2, 6])
def test_hybrid_matrix_of_seed_000_eq_7_matches_finite_differences(pose, reference_point):
    """2 1/2 D: e = (x - x*, y - y*, log(Z/Z*), theta u), L = [[L_v/Z, L_vw], [0, L_w]]."""
    law = Hybrid(_goal(), ServoSettings.constant(1.0), depth="true", reference_point=reference_point)
    error, matrix = _law_task(law)
    cMo = POSES[pose]
    assert relative_error(matrix(cMo), finite_differences(error, cMo)) < TOL


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("reference_point", ["centroid", 5])
def test_hybrid_t_matrix_of_seed_000_eq_13_matches_finite_differences(pose, reference_point):
    """Second form: e = (c*tc, x - x*, y - y*, theta u_z), L = [[c*Rc, 0], [J_v/Z, J_w]]."""
    law = HybridT(_goal(), ServoSettings.constant(1.0), depth="true", reference_point=reference_point)
    error, matrix = _law_task(law)
    cMo = POSES[pose]
    assert relative_error(matrix(cMo), finite_differences(error, cMo)) < TOL


@pytest.mark.parametrize("pose", POSES)
def test_pbvs_matrix_matches_finite_differences(pose):
    law = PBVS(_goal(), ServoSettings.constant(1.0), depth="true")
    error, matrix = _law_task(law)
    cMo = POSES[pose]
    assert relative_error(matrix(cMo), finite_differences(error, cMo)) < TOL


def test_hybrid_t_top_block_would_be_negated_for_the_translation_still_to_realize():
    """With t = -c*tc ("the translation the camera has to realize") the top block is -c*Rc, not the R of eq. (13)."""
    cMo = POSES["near"]
    L_fd = finite_differences(lambda M: -cdMc(M)[:3, 3], cMo)
    assert relative_error(translation_interaction_matrix(cdMc(cMo)[:3, :3]), L_fd) > 1.0


# -- the partial pose the matrices are evaluated with -----------------------------------------------------------


@pytest.mark.parametrize("pose", POSES)
def test_partial_pose_from_the_homography_equals_the_one_from_the_poses(pose):
    cMo = POSES[pose]
    xy_star, Z_star = project_points(DESIRED, TARGET.points)
    xy, Z = project_points(cMo, TARGET.points)
    from_poses = partial_pose_from_poses(cMo, DESIRED)
    from_h, _ = partial_pose_from_homography(CAM.to_pixels(xy_star), CAM.to_pixels(xy), CAM)
    for name in ("R", "t_over_d", "n_star", "H"):
        assert np.allclose(getattr(from_h, name), getattr(from_poses, name), atol=1e-9), name
    # Malis' ratios (seed 003, eq. (4)-(5)) against the simulator's depths.
    d_star = from_poses.d_star
    assert np.allclose(from_h.rho(xy) * d_star, Z, rtol=1e-9)
    assert np.allclose(from_h.depth_ratio(xy_star), Z / Z_star, rtol=1e-9)
    assert np.allclose(from_h.rho_star(xy_star) * d_star, Z_star, rtol=1e-9)
    assert np.allclose(from_h.transfer(xy_star), xy, atol=1e-12)
    assert np.isclose(from_h.r, np.linalg.det(from_h.H))
