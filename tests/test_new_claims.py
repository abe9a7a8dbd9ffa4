"""The claims of the seed papers not covered before issue 21 (``vsp.reproduce`` claims 11 and up, ideal features).

Each claim is reproduced once per module with its quick settings; the tests assert the measured property with
margins, so a change of behaviour of a law shows up here and in docs/reproductions.md.
"""

from __future__ import annotations

import math

import pytest

from vsp.reproduce import reproduce_claim
from vsp.reproduce.below180 import predicted_retreat_m
from vsp.reproduce.issue21 import verdicts_of
from vsp.reproduce.result import ClaimResult

_CACHE: dict[int, ClaimResult] = {}


def claim(n: int) -> ClaimResult:
    """Claim ``n`` reproduced once (ideal features, quick settings, in this process)."""
    if n not in _CACHE:
        _CACHE[n] = reproduce_claim(n, "ideal", figures=None, quick=True, workers=1)
    return _CACHE[n]


def test_retreat_formula_is_z_star_over_cos_half_angle() -> None:
    assert predicted_retreat_m(0.5, 0.0) == pytest.approx(0.5)
    assert predicted_retreat_m(0.5, 120.0) == pytest.approx(1.0)
    assert predicted_retreat_m(0.5, 180.0) == math.inf


def test_below_180_ibvs_retreats_and_comes_back_as_derived() -> None:
    r = claim(11)
    assert r.value("shipped_status") == "converged"
    assert 3.0 < float(r.value("shipped_max_distance")) < 10.0
    # the sampled loop at 300 Hz follows the continuous-time Z*/cos(alpha/2) and lambda tan(alpha/2)
    assert float(r.value("retreat_fine_170")) == pytest.approx(1.0, abs=0.02)
    assert float(r.value("peak_wz_fine_170")) == pytest.approx(1.0, abs=0.03)
    assert r.holds, [c for c in r.checks if not c.holds]
    assert verdicts_of(r) == ["reproduced"]


def test_the_local_minimum_residual_lies_in_ker_LT_and_no_screw_reduces_it() -> None:
    r = claim(12)
    assert r.value("kernel_dim") == 2
    assert float(r.value("range_fraction")) < 1e-6
    assert float(r.value("error_px")) > 0.3
    assert float(r.value("min_change_0.001")) >= 0.0
    assert float(r.value("control_min_change")) < 0.0
    assert r.holds, [c for c in r.checks if not c.holds]
    assert verdicts_of(r) == ["reproduced"]


def test_planning_without_repulsion_follows_a_straight_path_in_Y_and_leaves_the_image() -> None:
    import numpy as np

    from vsp.reproduce.runs import paper_scenario, trace_run

    s = paper_scenario("planning-no-repulsion", "ideal")
    assert s.planning.repulsive is False and paper_scenario("planning-planned").planning.repulsive is True
    plan = trace_run(s.replace(max_iterations=2)).loop.law.plan  # type: ignore[attr-defined]
    Y = plan.Y / np.linalg.norm(plan.Y[0])
    along = Y @ Y[0]
    assert np.allclose(Y, np.outer(along, Y[0]), atol=1e-9)  # the attractive force alone: a straight path in Y
    r = claim(13)
    assert float(r.value("ablation_plan_margin")) < -20.0
    assert float(r.value("full_plan_margin")) >= s.planning.margin_px
    assert int(r.value("ablation_repulsive_steps")) == 0
    assert str(r.value("ablation_status")).startswith("target_lost")
    assert r.holds, [c for c in r.checks if not c.holds]
    assert verdicts_of(r) == ["reproduced"]


def test_homography_decomposition_under_wrong_intrinsics_has_no_defect_but_changes_the_angle() -> None:
    r = claim(14)
    for key in ("coarse", "bad", "coarse, t = 0"):
        assert float(r.value(f"{key}_eq7")) < 1e-9  # H^ = dA H dA^-1 (seed 003, eq. 7)
        assert float(r.value(f"{key}_decomposition")) < 1e-9  # R^ + t^ n^T = H^
        assert float(r.value(f"{key}_M_angle")) == pytest.approx(float(r.value("true_angle")), abs=1e-6)
    a = r.data["analyses"]
    assert a["exact"].estimated_angles[0] == pytest.approx(a["exact"].true_angle, abs=1e-6)
    assert a["bad"].estimated_angles[0] - a["bad"].true_angle > 5.0  # the decomposition's angle moves (eq. 9 fails)
    assert a["bad, t = 0"].eigen_angle == pytest.approx(a["bad"].true_angle, abs=1e-6)
    assert verdicts_of(r) == ["contradicts", "contradicts"]


def test_eigenvalues_of_the_2_1_2_d_closed_loop_under_calibration_errors() -> None:
    import numpy as np

    from vsp.reproduce.local_stability import closed_loop_jacobian, linearity_defect
    from vsp.reproduce.runs import paper_scenario

    def eig(name: str) -> tuple[np.ndarray, float]:
        s = paper_scenario(f"hybrid-calibration-{name}", "ideal")
        A = closed_loop_jacobian(s)
        return np.sort(np.linalg.eigvals(-A / s.gain).real), linearity_defect(s, A, count=5)

    exact, exact_defect = eig("exact")
    assert np.allclose(exact, 1.0, atol=1e-6) and exact_defect < 1e-3
    rough, _ = eig("rough-depth")  # d^* = 2 d*: the translational eigenvalues are d^*/d*
    assert np.allclose(rough, [1, 1, 1, 2, 2, 2], atol=1e-6)
    bad, bad_defect = eig("bad")
    assert 0.0 < bad.min() < 0.9 and bad.max() > 1.1  # Theorem 1's condition holds, the spread is real
    assert bad_defect > 0.01  # not differentiable at the goal under calibration errors (homography normalization)


def test_2_1_2_d_from_the_homography_strays_more_under_noise_than_ibvs() -> None:
    r = claim(16)
    assert float(r.value("hybrid-homography_1_trajectory")) > 2.0 * float(r.value("ibvs_1_trajectory"))
    assert float(r.value("hybrid-homography_1_trajectory")) > float(r.value("hybrid-pose_1_trajectory"))
    assert r.checks[0].holds  # every run ends normally, the noise-free ones at the goal


def test_ibvs_on_three_points_converges_to_a_wrong_pose_with_the_same_image() -> None:
    r = claim(17)
    assert r.value("poses_found") == 4
    assert float(r.value("servo_image_error")) < 1e-5
    assert float(r.value("fourth_corner_px")) > 5.0  # the fourth corner shows the pose is wrong
    assert r.holds, [c for c in r.checks if not c.holds]
    assert verdicts_of(r) == ["reproduced"]


def test_the_robot_executes_the_commanded_screw_rotated_and_scaled() -> None:
    import numpy as np

    from vsp.robot.actuation import ActuatedRobot, actuation_matrix
    from vsp.robot.simulated import SimulatedRobot

    assert actuation_matrix((0.0, 0.0, 0.0), 1.0) is None
    M = actuation_matrix((0.0, 0.0, 90.0), 0.5)
    assert M is not None
    v = np.array([0.1, 0.0, 0.0, 0.0, 0.2, 0.0])
    assert np.allclose(M @ v, [0.0, 0.05, 0.0, -0.1, 0.0, 0.0])
    cMo = np.eye(4)
    cMo[2, 3] = 0.5
    plain, actuated = SimulatedRobot(cMo), ActuatedRobot(SimulatedRobot(cMo), M)
    plain.send_velocity(M @ v, 0.1)
    actuated.send_velocity(v, 0.1)
    assert np.allclose(actuated.target_pose(), plain.target_pose())
    assert np.allclose(actuated.wMc, plain.wMc) and actuated.path_length_m == plain.path_length_m
    with pytest.raises(ValueError, match="robot_scale"):
        actuation_matrix((0.0, 0.0, 0.0), 0.0)


def test_robot_errors_distort_what_the_robot_executes_not_what_the_law_commands() -> None:
    import dataclasses

    import numpy as np

    from vsp.reproduce.runs import paper_scenario, trace_run
    from vsp.robot.actuation import actuation_matrix

    s = paper_scenario("hybrid-robot-errors", "ideal").replace(max_iterations=1)
    clean = s.replace(errors=dataclasses.replace(s.errors, robot_rotation_deg=(0.0, 0.0, 0.0), robot_scale=1.0))
    executed, commanded = trace_run(s).velocity[0], trace_run(clean).velocity[0]  # the same first frame
    M = actuation_matrix(s.errors.robot_rotation_deg, s.errors.robot_scale)
    assert M is not None and np.allclose(executed, M @ commanded) and not np.allclose(executed, commanded)


def test_2_1_2_d_under_robot_errors_is_locally_stable_iff_the_hand_eye_error_is_below_90_deg() -> None:
    from vsp.atlas.runner import run_ideal, teach_goal
    from vsp.reproduce.runs import paper_scenario

    r = claim(18)
    assert r.holds, [c for c in r.checks if not c.holds]
    s = paper_scenario("hybrid-robot-errors", "ideal")
    assert run_ideal(s, teach_goal(s), s.pose.initial.cMo).outcome == "converged"  # the atlas runner models it too


def test_broyden_update_with_alpha_1_satisfies_the_secant_condition() -> None:
    import numpy as np

    from vsp.features.observation import Observation
    from vsp.features.points import project_points
    from vsp.geometry import exp_se3, inverse
    from vsp.pipeline.loop import ServoLoop
    from vsp.reproduce.runs import paper_scenario

    s = paper_scenario("broyden-ibvs", "ideal").replace(broyden={"alpha": 1.0, "min_motion": 1e-6})
    loop = ServoLoop(s)
    law, goal, cam = loop.law, loop.goal, s.camera.intrinsics
    idx = np.arange(4, dtype=np.int64)

    def obs(cMo: np.ndarray) -> Observation:
        return Observation(idx, cam.to_pixels(project_points(cMo, goal.target.points)[0]), goal.intrinsics,
                           goal.target, cMo_true=cMo)

    c0 = s.pose.initial.cMo
    o0 = obs(c0)
    v = law.compute(o0, 0.0).velocity
    c1 = inverse(exp_se3(v, s.dt)) @ c0
    o1 = obs(c1)
    law.compute(o1, s.dt)
    ds = (o1.xy - o0.xy).reshape(-1)
    assert law.updates == 1  # type: ignore[attr-defined]
    assert np.allclose(law.L @ (v * s.dt), ds, atol=1e-12)  # type: ignore[attr-defined]


def test_online_estimated_interaction_matrix_converges_without_noise_and_stalls_with_it() -> None:
    r = claim(19)
    assert r.holds, [c for c in r.checks if not c.holds]
    assert float(r.value("criterion_agreement")) >= 95.0


def test_a_run_with_robot_errors_replays_identically(tmp_path) -> None:
    from vsp.pipeline.run import run_scenario
    from vsp.replay import replay
    from vsp.reproduce.runs import paper_scenario

    s = paper_scenario("hybrid-robot-errors", "ideal").replace(max_iterations=40)
    run_scenario(s, out=tmp_path / "r.mcap")
    r = replay(tmp_path / "r.mcap")
    assert r.identical and r.features_identical  # the re-simulated world executes the distorted screws too
