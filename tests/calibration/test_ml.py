"""The maximum-likelihood refinement: analytic Jacobians, noise estimation, the Cramer-Rao bound."""

import numpy as np
import pytest

from hecal.calibration.solvers.ml import (
    cramer_rao_bound,
    loop_discrepancy,
    noise_jacobians,
    parameter_jacobian,
    refine_ml,
)
from hecal.calibration.solvers.tsai import solve_tsai
from hecal.fakes.synthetic import random_stations, tsai_lenz_ring
from hecal.geometry.noise import TSAI_LENZ_NOISE, NoiseModel
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, transform_distance

STEP = 1e-6


def _oplus(a2b, delta):
    return make_transform(
        a2b[..., :3, :3] @ matrix_from_rotvec(delta[:3]), a2b[..., :3, 3] + delta[3:]
    )


def _central(fn, dim):
    cols = []
    for k in range(dim):
        d = np.zeros(dim)
        d[k] = STEP
        cols.append((fn(d) - fn(-d)) / (2 * STEP))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_analytic_jacobians_match_finite_differences(setup):
    s = random_stations(7, setup=setup, noise=TSAI_LENZ_NOISE, rng=4)
    g, c = s.gripper2base, s.target2cam
    x = _oplus(s.truth, np.array([0.01, -0.02, 0.005, 0.003, 0.001, -0.002]))
    y = _oplus(s.fixed, np.array([-0.01, 0.004, 0.02, 0.002, -0.001, 0.004]))
    j_r, j_c = noise_jacobians(g, c, x, y, setup)
    num_r = _central(lambda d: loop_discrepancy(_oplus(g, d), c, x, y, setup), 6)
    num_c = _central(lambda d: loop_discrepancy(g, _oplus(c, d), x, y, setup), 6)
    np.testing.assert_allclose(j_r, num_r, atol=1e-7)
    np.testing.assert_allclose(j_c, num_c, atol=1e-7)
    j = parameter_jacobian(g, c, x, y, setup)
    num = _central(
        lambda d: np.concatenate(
            [loop_discrepancy(g, c, _oplus(x, d[:6]), _oplus(y, d[6:]), setup)]
        ),
        12,
    )
    np.testing.assert_allclose(j, num, atol=1e-7)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_noise_free_stations_are_recovered_from_a_rough_start(setup):
    s = random_stations(8, setup=setup, rng=11)
    start = _oplus(s.truth, np.array([0.05, 0.03, -0.04, 0.01, -0.02, 0.015]))
    sol = refine_ml(s.gripper2base, s.target2cam, setup, start, TSAI_LENZ_NOISE)
    rot, trans = transform_distance(sol.transform, s.truth)
    assert rot < 1e-9 and trans < 1e-9
    rot, trans = transform_distance(sol.fixed, s.fixed)
    assert rot < 1e-9 and trans < 1e-9


def test_estimated_noise_is_close_to_the_true_noise():
    noise = NoiseModel(2e-3, 4e-4, 1e-3, 4e-4)
    s = random_stations(200, noise=noise, rng=5)
    x0, _ = solve_tsai(s.gripper2base, s.target2cam)
    sol = refine_ml(s.gripper2base, s.target2cam, "eye-in-hand", x0)
    assert sol.noise_estimated
    assert sol.noise.robot_rotation_rad == pytest.approx(2e-3, rel=0.25)
    assert sol.noise.camera_rotation_rad == pytest.approx(1e-3, rel=0.35)
    total_translation = np.hypot(sol.noise.robot_translation_m, sol.noise.camera_translation_m)
    assert total_translation == pytest.approx(np.hypot(4e-4, 4e-4), rel=0.25)
    # chi-square of 6N - 12 dof at the estimated noise
    assert sol.cost == pytest.approx(6 * 200 - 12, rel=0.15)


def test_robot_corrections_point_at_the_injected_robot_error():
    # The camera measures translation 100x better, so the loop error is the robot's.
    noise = NoiseModel(1e-5, 1e-5, 1e-5, 1e-7)
    s = random_stations(12, noise=noise, rng=8)
    g = s.gripper2base.copy()
    g[3, :3, 3] += [0.0, 0.0, 2e-4]  # 0.2 mm along z, twenty sigma
    x0, _ = solve_tsai(s.gripper2base_true, s.target2cam_true)
    sol = refine_ml(g, s.target2cam, "eye-in-hand", x0, noise)
    assert sol.robot_corrections[3, 5] == pytest.approx(2e-4, rel=0.2)
    assert np.abs(np.delete(sol.robot_corrections[:, 5], 3)).max() < 5e-5


def test_monte_carlo_error_agrees_with_the_cramer_rao_bound():
    clean = tsai_lenz_ring(11, np.radians(30))
    crb = cramer_rao_bound(
        clean.gripper2base,
        clean.target2cam,
        clean.truth,
        clean.fixed,
        "eye-in-hand",
        TSAI_LENZ_NOISE,
    )
    bound_rot = np.sqrt(np.trace(crb[:3, :3]))
    bound_trans = np.sqrt(np.trace(crb[3:6, 3:6]))
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(60):
        s = tsai_lenz_ring(11, np.radians(30), TSAI_LENZ_NOISE, rng=rng)
        x0, _ = solve_tsai(s.gripper2base, s.target2cam)
        sol = refine_ml(s.gripper2base, s.target2cam, "eye-in-hand", x0, TSAI_LENZ_NOISE)
        errors.append(transform_distance(sol.transform, s.truth))
    errors = np.array(errors)
    rms_rot, rms_trans = np.sqrt(np.mean(errors**2, axis=0))
    # 60 trials: the RMS is within about +-20 % of its expectation
    assert 0.75 * bound_rot < rms_rot < 1.3 * bound_rot
    assert 0.75 * bound_trans < rms_trans < 1.3 * bound_trans
