"""SE(3) helpers against their defining properties."""

from __future__ import annotations

import numpy as np
import pytest

from vsp.geometry import exp_se3, inverse, log_se3, pose_from_tu, rotation_from_thetau, thetau_from_rotation


@pytest.mark.parametrize("seed", range(5))
def test_thetau_round_trips_for_angles_up_to_pi(seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    for theta in (0.0, 1e-9, 0.3, 2.0, np.pi - 1e-6, np.pi):
        R = rotation_from_thetau(theta * axis)
        tu = thetau_from_rotation(R)
        assert np.allclose(rotation_from_thetau(tu), R, atol=1e-9)
        assert abs(np.linalg.norm(tu) - theta) < 1e-6


def test_exponential_map_matches_integrating_a_constant_screw():
    v = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.4])
    M = np.eye(4)
    n = 20000
    for _ in range(n):  # first-order steps converge to the exact exponential
        step = np.eye(4)
        step[:3, :3] = rotation_from_thetau(v[3:] / n)
        step[:3, 3] = v[:3] / n
        M = M @ step
    assert np.allclose(exp_se3(v, 1.0), M, atol=1e-4)
    assert np.allclose(log_se3(exp_se3(v, 1.0)), v, atol=1e-12)


def test_inverse_is_the_inverse():
    M = pose_from_tu((0.1, 0.2, 0.3), (0.4, -0.5, 0.6))
    assert np.allclose(inverse(M) @ M, np.eye(4))


def test_exp_se3_of_a_batch_equals_exp_se3_of_each_screw_to_the_last_bit() -> None:
    # The atlas steps N runs with the batch form and a run alone with the float form: they must agree exactly.
    rng = np.random.default_rng(3)
    screws = np.concatenate([rng.normal(0.0, 1.0, (500, 6)), rng.normal(0.0, 1e-9, (20, 6)), np.zeros((1, 6))])
    batch = exp_se3(screws, 0.04)
    assert batch.shape == (len(screws), 4, 4)
    for v, M in zip(screws, batch, strict=True):
        assert np.array_equal(exp_se3(v, 0.04), M)
    assert np.array_equal(exp_se3(screws[:1], 0.04)[0], batch[0])
