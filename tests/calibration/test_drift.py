"""The revisit test on synthetic stations (no rendering): nothing moved passes, a camera or a board
change is named with its size, a change no single part explains is the arm's, and which stations can
tell the camera from the board."""

import math

import numpy as np
import pytest

from hecal.calibration.drift import ARM_REPEATABILITY, choose_stations, drift_test, revisit_noise, separation
from hecal.calibration.solvers.ml import parameter_jacobian
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec

X = make_transform(matrix_from_rotvec([0.02, -0.01, 1.57]), [0.05, -0.02, 0.045])
Y = make_transform(matrix_from_rotvec([3.1, 0.0, 0.0]), [0.5, 0.1, 0.0])
NOISE = NoiseModel(5e-5, 3e-5, 0.0, 0.0)
CAMERA_COV = np.diag([1e-4**2] * 3 + [2e-5**2] * 3)


def _stations(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Views of the board from about 0.4 m, tilted up to 0.7 rad and turned up to 1.5 rad about the line
    of sight: flange poses and camera poses."""
    g, c = [], []
    for _ in range(n):
        tilt = matrix_from_rotvec(np.append(rng.uniform(-0.7, 0.7, 2), rng.uniform(-1.5, 1.5)))
        cam2target = make_transform(tilt, tilt @ [0.0, 0.0, -0.4] + rng.uniform(-0.05, 0.05, 3))
        cam2base = Y @ cam2target
        g.append(cam2base @ invert(X))
        c.append(invert(cam2target))
    return np.array(g), np.array(c)


def _visit(g, rng, x=X, y=Y, arm=None):
    """The camera poses seen at flange poses ``g`` with the cell's ``x`` and ``y`` (and the arm's
    own per-station error ``arm``), with the camera's noise."""
    seen = invert(x)[None] @ invert(g if arm is None else g @ arm) @ y
    noise = [make_transform(matrix_from_rotvec(rng.normal(scale=1e-4, size=3)), rng.normal(scale=2e-5, size=3))
             for _ in g]
    return seen @ np.array(noise)


def _bump(part: str, mm: float, mrad: float):
    axis = np.array([0.6, -0.48, 0.64])
    delta = make_transform(matrix_from_rotvec(axis * mrad * 1e-3), axis * mm * 1e-3)
    return (X @ delta, Y) if part == "camera" else (X, Y @ delta)


def _test(rng, g, x=X, y=Y, arm=None):
    c0 = _visit(g, rng)
    c1 = _visit(g, rng, x, y, arm)
    cov = np.repeat(CAMERA_COV[None], len(g), axis=0)
    return drift_test(X, Y, "eye-in-hand", g, c0, cov, g, c1, cov, NOISE)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_nothing_moved_passes(rng):
    g, _ = _stations(4, rng)
    test = _test(rng, g)
    assert test.verdict == "PASS" and test.moved is None and test.what_moved() is None
    assert test.dof == 24 and test.statistic < 3 * test.dof  # the camera's noise is within its model
    assert test.line().startswith("PASS: 4 stations revisited")


@pytest.mark.parametrize(("part", "name"), [("camera", "camera"), ("board", "board")])
def test_a_moved_part_is_named_with_its_size(rng, part, name):
    g, c = _stations(12, rng)
    order, _ = choose_stations(g, c, X, Y, "eye-in-hand", NOISE, np.repeat(CAMERA_COV[None], 12, axis=0), 4)
    g = g[order]
    x, y = _bump(part, 1.0, 2.0)
    test = _test(rng, g, x, y)
    assert test.verdict == "FAIL" and test.moved == name
    fit = test.fits[name]
    assert fit.translation_mm == pytest.approx(1.0, abs=0.1) and fit.rotation_mrad == pytest.approx(2.0, abs=0.2)
    assert f"by {fit.translation_mm:.2f} mm" in test.line()


def test_a_change_no_single_part_explains_is_the_arm(rng):
    g, _ = _stations(6, rng)
    arm = np.array([make_transform(matrix_from_rotvec(rng.normal(scale=2e-3, size=3)), rng.normal(scale=1e-3, size=3))
                    for _ in g])  # every station off in its own way: a joint or a link changed
    test = _test(rng, g, arm=arm)
    assert test.verdict == "FAIL" and test.moved == "arm"
    assert "the arm itself changed" in test.what_moved()


def test_two_stations_cannot_tell_the_camera_from_the_board_and_four_chosen_can(rng):
    g, c = _stations(12, rng)
    jacobian = parameter_jacobian(g[:2], c[:2], X, Y, "eye-in-hand")
    assert math.isinf(separation(jacobian, np.repeat(2 * CAMERA_COV[None], 2, axis=0)))
    cov = np.repeat(CAMERA_COV[None], 12, axis=0)
    order, separable_from = choose_stations(g, c, X, Y, "eye-in-hand", NOISE, cov, 4)
    assert len(set(order)) == 4 and separable_from < 1.0
    # the chosen ones separate better than the first four
    first = parameter_jacobian(g[:4], c[:4], X, Y, "eye-in-hand")
    assert separable_from <= separation(first, np.repeat(2 * CAMERA_COV[None], 4, axis=0)) * 1.25


def test_an_arms_revisit_noise_is_capped_at_its_repeatability():
    noise, source = revisit_noise(NoiseModel(1e-3, 5e-4, 1e-4, 1e-5))
    assert (noise.robot_rotation_rad, noise.robot_translation_m) == ARM_REPEATABILITY and "capped" in source
    kept, source = revisit_noise(NoiseModel(1e-3, 5e-4, 1e-4, 1e-5), arm=False)  # a pan-tilt unit's is its own
    assert kept.robot_rotation_rad == 1e-3 and source == "the stored robot noise"
