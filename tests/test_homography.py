"""Homography estimation (normalised DLT, RANSAC) and decomposition H = R + (t/d*) n*^T (issue 3), Malis' ratios
r = d/d* = det(H) and rho = Z/d* = r / (n^T p), and the errors raised on degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

import vsp
from vsp._core import run_homographies
from vsp.camera import CameraIntrinsics
from vsp.features.homography import HomographyDecomposition
from vsp.geometry import inverse, pose_from_tu, rotation_angle_deg, transform_points

CAM = CameraIntrinsics(640, 480, 800.0, 780.0, 322.0, 236.0)  # px != py, off-centre: catches A / A^-1 mix-ups


class Scene:
    """A planar target seen from the desired camera c* and the current camera c."""

    def __init__(self, rng: np.random.Generator, n_points: int = 20, extent: float = 0.2):
        while True:
            self.cdMo = pose_from_tu(
                (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.2)), rng.normal(size=3) * 0.25
            )
            self.cMo = pose_from_tu(
                (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.2)), rng.normal(size=3) * 0.25
            )
            self.P = np.column_stack([rng.uniform(-extent, extent, (n_points, 2)), np.zeros(n_points)])
            self.X_star = transform_points(self.cdMo, self.P)
            self.X = transform_points(self.cMo, self.P)
            self.p_star, self.p = CAM.project(self.X_star), CAM.project(self.X)
            if min(CAM.border_margin(self.p_star), CAM.border_margin(self.p)) > 0:
                break
        cMcd = self.cMo @ inverse(self.cdMo)
        self.R, self.t = cMcd[:3, :3], cMcd[:3, 3]
        # Plane z = 0 of o: normal o_z, seen from c* with n*^T X* = d* > 0.
        n_star = self.cdMo[:3, 2]
        self.d_star = float(n_star @ self.cdMo[:3, 3])
        if self.d_star < 0:
            n_star, self.d_star = -n_star, -self.d_star
        self.n_star = n_star
        n = self.cMo[:3, 2]
        self.d = float(abs(n @ self.cMo[:3, 3]))  # distance of the current camera to the plane
        self.x_star = self.X_star[:, :2] / self.X_star[:, 2:]
        self.x = self.X[:, :2] / self.X[:, 2:]


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


# -- exact data -------------------------------------------------------------------------------------------------


def test_decomposition_recovers_the_motion_and_plane_exactly_for_random_poses():
    rng = np.random.default_rng(0)
    for _ in range(100):
        s = Scene(rng, n_points=int(rng.integers(4, 30)))
        d = HomographyDecomposition.from_pixels(s.p_star, s.p, CAM, reference_normal=s.n_star)
        assert rotation_angle_deg(d.R.T @ s.R) < 1e-6
        assert np.abs(d.t_over_d - s.t / s.d_star).max() < 1e-6
        assert np.abs(d.n_star - s.n_star).max() < 1e-6
        # the physical solutions (every point in front of both cameras) come first, the true one among them
        assert d.solutions[0].violations == 0
        physical = [sol for sol in d.solutions if sol.violations == 0]
        assert 1 <= len(physical) <= 2
        assert all(sol.violations > 0 for sol in d.solutions[len(physical) :])


def test_without_a_reference_normal_the_true_solution_is_one_of_the_physical_ones():
    rng = np.random.default_rng(1)
    for _ in range(50):
        s = Scene(rng)
        d = HomographyDecomposition.from_pixels(s.p_star, s.p, CAM)
        errors = [rotation_angle_deg(sol.R.T @ s.R) for sol in d.solutions if sol.violations == 0]
        assert min(errors) < 1e-6
        # default reference: the optical axis of c*; the selected normal is the physical one closest to it
        physical = [sol for sol in d.solutions if sol.violations == 0]
        assert d.n_star[2] == pytest.approx(max(sol.n_star[2] for sol in physical))


def test_dlt_reproduces_the_pixel_homography_of_exact_correspondences():
    rng = np.random.default_rng(2)
    for _ in range(30):
        s = Scene(rng, n_points=int(rng.integers(4, 40)))
        G, inliers = vsp.estimate_homography(s.p_star, s.p)
        assert inliers.all()
        errors = vsp._core.homography_transfer_errors(G, s.p_star, s.p)
        assert errors.max() < 1e-8
        assert np.linalg.norm(G) == pytest.approx(1.0) and G[2, 2] >= 0


def test_malis_ratios_r_is_det_h_and_rho_is_depth_over_d_star():
    """r = d/d* = det(H) for H scaled to a unit middle singular value; rho = Z/d* = r / (n^T x), n = R n*."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        s = Scene(rng)
        d = HomographyDecomposition.from_pixels(s.p_star, s.p, CAM, reference_normal=s.n_star)
        assert np.linalg.svd(d.H, compute_uv=False)[1] == pytest.approx(1.0)
        assert d.r == pytest.approx(s.d / s.d_star, rel=1e-9)
        assert d.r == pytest.approx(1.0 + (s.R @ s.n_star) @ s.t / s.d_star, rel=1e-9)
        assert np.allclose(d.rho(s.x), s.X[:, 2] / s.d_star, rtol=1e-9)
        assert d.rho(s.x[0]) == pytest.approx(s.X[0, 2] / s.d_star, rel=1e-9)
        # the other direction, p* ~ H' p, gives the inverse ratio: the convention is the direction, not the scale
        back = HomographyDecomposition.from_pixels(s.p, s.p_star, CAM)
        assert back.r == pytest.approx(s.d_star / s.d, rel=1e-9)


def test_a_pure_rotation_is_reported_with_zero_translation():
    rng = np.random.default_rng(4)
    cdMo = pose_from_tu((0.0, 0.0, 1.0), (0.1, -0.1, 0.2))
    cMcd = pose_from_tu((0.0, 0.0, 0.0), (0.05, 0.1, -0.2))
    P = np.column_stack([rng.uniform(-0.2, 0.2, (10, 2)), np.zeros(10)])
    p_star = CAM.project(transform_points(cdMo, P))
    p = CAM.project(transform_points(cMcd @ cdMo, P))
    d = HomographyDecomposition.from_pixels(p_star, p, CAM, reference_normal=(0.0, 0.0, 2.0))
    assert d.pure_rotation
    assert rotation_angle_deg(d.R.T @ cMcd[:3, :3]) < 1e-6
    assert np.abs(d.t_over_d).max() == 0.0
    assert np.allclose(d.n_star, (0, 0, 1)) and d.r == pytest.approx(1.0)


# -- noise and outliers -----------------------------------------------------------------------------------------


def test_decomposition_under_half_a_pixel_of_noise_stays_within_stated_bounds():
    """20 points over a 0.4 m square at 0.6-1.2 m, 0.5 px Gaussian noise in both images, 200 random poses.

    Measured (300 poses): R error median 0.8 deg, 95 % 2.2 deg, max 4 deg; |t/d* error| median 0.016, max 0.07;
    n* error median 0.7 deg, 95 % 3.2 deg (n* is poorly observable when t/d* is small); r error max 0.05.
    """
    rng = np.random.default_rng(5)
    e = []
    for _ in range(200):
        s = Scene(rng)
        d = HomographyDecomposition.from_pixels(
            s.p_star + rng.normal(0, 0.5, s.p_star.shape), s.p + rng.normal(0, 0.5, s.p.shape), CAM,
            reference_normal=s.n_star,
        )
        e.append(
            [
                rotation_angle_deg(d.R.T @ s.R),
                np.linalg.norm(d.t_over_d - s.t / s.d_star),
                angle_deg(d.n_star, s.n_star),
                abs(d.r - s.d / s.d_star),
            ]
        )
    e = np.asarray(e)
    med, p95, worst = np.median(e, axis=0), np.percentile(e, 95, axis=0), e.max(axis=0)
    assert med[0] < 1.5 and p95[0] < 3.5 and worst[0] < 8.0
    assert med[1] < 0.03 and worst[1] < 0.15
    assert med[2] < 1.5 and p95[2] < 5.0
    assert worst[3] < 0.1


def test_ransac_tolerates_30_percent_outliers_where_the_plain_dlt_does_not():
    rng = np.random.default_rng(6)
    for trial in range(10):
        s = Scene(rng, n_points=40)
        p = s.p + rng.normal(0, 0.3, s.p.shape)
        outlier = np.zeros(len(p), bool)
        outlier[rng.choice(len(p), 12, replace=False)] = True  # 30 %
        p[outlier] = rng.uniform((0, 0), (640, 480), (12, 2))
        G, inliers = vsp.estimate_homography(s.p_star, p, method="ransac", threshold=2.0, seed=trial)
        # every true inlier kept, no gross outlier accepted (an outlier landing within 2 px would be legitimate)
        errors_true = vsp._core.homography_transfer_errors(G, s.p_star, s.p)
        assert errors_true.max() < 1.0
        assert inliers[~outlier].all()
        assert not (inliers & outlier & (vsp._core.homography_transfer_errors(G, s.p_star, p) > 2.0)).any()
        d = HomographyDecomposition.from_pixels(s.p_star, p, CAM, reference_normal=s.n_star, robust=True, seed=trial)
        assert rotation_angle_deg(d.R.T @ s.R) < 3.0
        assert d.inliers is not None and d.inliers.sum() >= 28
        G_dlt, _ = vsp.estimate_homography(s.p_star, p, method="dlt")
        assert vsp._core.homography_transfer_errors(G_dlt, s.p_star, s.p).max() > 10.0


def test_ransac_is_deterministic_for_a_seed_and_refuses_data_without_consensus():
    rng = np.random.default_rng(7)
    s = Scene(rng, n_points=30)
    p = s.p.copy()
    p[:9] += rng.uniform(20, 60, (9, 2))
    a = vsp.estimate_homography(s.p_star, p, method="ransac", seed=3)
    b = vsp.estimate_homography(s.p_star, p, method="ransac", seed=3)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    garbage_star = rng.uniform(0, 640, (12, 2))
    garbage = rng.uniform(0, 640, (12, 2))
    with pytest.raises(RuntimeError, match="consensus"):
        vsp.estimate_homography(garbage_star, garbage, method="ransac", threshold=0.5)


# -- bad input --------------------------------------------------------------------------------------------------

SQUARE = np.array([[100.0, 100.0], [300.0, 110.0], [290.0, 320.0], [90.0, 300.0], [200.0, 200.0]])


@pytest.mark.parametrize("method", ["dlt", "ransac"])
@pytest.mark.parametrize(
    "p_star, p, exc, words",
    [
        (SQUARE[:3], SQUARE[:3], ValueError, "at least 4"),
        (SQUARE, SQUARE[:4], ValueError, "differ in length"),
        (np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4.0]]), SQUARE, ValueError, "collinear"),
        (SQUARE, np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4.0]]) * 50, ValueError, "collinear"),
        (np.repeat(SQUARE[:1], 5, axis=0), SQUARE, ValueError, "coincide"),
        (np.where(np.arange(10).reshape(5, 2) == 3, np.nan, SQUARE), SQUARE, ValueError, "not finite"),
        (SQUARE, np.where(np.arange(10).reshape(5, 2) == 7, np.inf, SQUARE), ValueError, "not finite"),
        (SQUARE[:, :1], SQUARE, ValueError, "shape"),
        (SQUARE.reshape(-1), SQUARE, ValueError, "shape"),
        (SQUARE.astype(complex), SQUARE, TypeError, "real"),
        (SQUARE.astype(str), SQUARE, TypeError, "real"),
        ("points", SQUARE, TypeError, "real"),
    ],
)
def test_estimate_homography_rejects_degenerate_or_malformed_input(p_star, p, exc, words, method):
    with pytest.raises(exc, match=words):
        vsp.estimate_homography(p_star, p, method=method)


def test_four_points_with_three_collinear_do_not_determine_a_homography():
    p_star = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.5, 1.0]]) * 100
    with pytest.raises(ValueError, match="degenerate"):
        vsp.estimate_homography(p_star, SQUARE[:4])


def test_points_whose_scales_underflow_the_normalised_system_get_an_error_not_a_zero_homography():
    # found by tests/test_fuzz_native.py: 1e-6 against 1e150 made the DLT return the zero matrix
    p_star = np.zeros((11, 2))
    p_star[[4, 6, 9]] = [[1e-6, 0.0], [0.0, 1e-6], [1e-6, 1e-6]]
    p = np.zeros((11, 2))
    p[[4, 6, 10]] = [[0.0, 1e150], [1e150, 0.0], [0.0, 1e150]]
    with pytest.raises(RuntimeError, match="no homography"):
        vsp.estimate_homography(p_star, p, method="dlt")


def test_other_bad_arguments_get_a_message():
    with pytest.raises(ValueError, match="method"):
        vsp.estimate_homography(SQUARE, SQUARE, method="lmeds")
    for kwargs, words in [(dict(threshold=0.0), "threshold"), (dict(confidence=1.0), "confidence"),
                          (dict(max_iterations=0), "max_iterations")]:
        with pytest.raises(ValueError, match=words):
            vsp.estimate_homography(SQUARE, SQUARE, method="ransac", **kwargs)
    x = CAM.to_normalized(SQUARE)
    with pytest.raises(ValueError, match="singular"):
        vsp.decompose_homography(np.diag([1.0, 1.0, 0.0]), x, x)
    with pytest.raises(ValueError, match="not finite"):
        vsp.decompose_homography(np.full((3, 3), np.nan), x, x)
    with pytest.raises(ValueError, match="shape"):
        vsp.decompose_homography(np.eye(2), x, x)
    with pytest.raises(ValueError, match="reference_normal"):
        vsp.decompose_homography(np.eye(3), x, x, reference_normal=np.zeros(3))
    with pytest.raises(ValueError, match="reference_normal"):
        vsp.decompose_homography(np.eye(3), x, x, reference_normal=[1.0, 2.0])
    with pytest.raises(ValueError, match="at least 1"):
        vsp.decompose_homography(np.eye(3), x[:0], x[:0])
    with pytest.raises(ValueError, match="differ in length"):
        vsp.decompose_homography(np.eye(3), x, x[:2])
    d = HomographyDecomposition.from_homography(np.eye(3), x, x)
    with pytest.raises(ValueError, match="finite"):
        d.rho([np.nan, 0.0])


def test_the_homographies_of_a_batch_of_runs_equal_each_runs_own_decomposition_and_a_failing_run_stops_alone():
    """``run_homographies`` (one native call for N runs, as the batched laws use it) gives each run what
    ``HomographyDecomposition.from_pixels`` gives it alone, with or without its reference normal; a run whose points
    determine no homography is reported with the reason and does not disturb the others."""
    rng = np.random.default_rng(21)
    s = Scene(rng, n_points=6)
    runs, normals = [], []
    while len(runs) < 12:
        cMo = pose_from_tu((rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.2)),
                           rng.normal(size=3) * 0.25)
        p = CAM.project(transform_points(cMo, s.P)) + rng.normal(0.0, 0.3, (len(s.P), 2))
        if CAM.border_margin(p) > 0:
            runs.append(p)
            normals.append(s.n_star + rng.normal(0.0, 0.1, 3) if len(runs) % 2 else np.full(3, np.nan))
    p = np.array(runs)
    p[7] = p[7, 0]  # every point of run 7 at one pixel: no homography
    ok, errors, H, R, t, n_star, violations, pure = run_homographies(
        s.p_star, p, CAM.px, CAM.py, CAM.u0, CAM.v0, np.array(normals))
    assert not ok[7] and errors[7] != "" and np.array_equal(R[7], np.eye(3))
    for j in range(len(p)):
        if j == 7:
            continue
        reference = None if np.isnan(normals[j][0]) else normals[j]
        alone = HomographyDecomposition.from_pixels(s.p_star, p[j], CAM, reference_normal=reference)
        assert ok[j] and errors[j] == ""
        assert np.abs(H[j] - alone.H).max() < 1e-9  # the same arithmetic but for A^-1 G A (solve vs inverse)
        assert np.abs(R[j] - alone.R).max() < 1e-9 and np.abs(t[j] - alone.t_over_d).max() < 1e-9
        assert np.abs(n_star[j] - alone.n_star).max() < 1e-9
        assert violations[j] == alone.solutions[0].violations and pure[j] == alone.pure_rotation
