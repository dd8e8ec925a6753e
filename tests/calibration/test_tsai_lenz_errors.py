"""Tsai & Lenz's own predicted errors of X (their Sec. III-A, eqs. 25-31) and where hecal shows them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hecal.calibration.pipeline import calibrate
from hecal.calibration.posefiles import write_pose_csv
from hecal.calibration.tsai_lenz_errors import (
    predict_tsai_lenz,
    rotation_error_redundant,
    rotation_error_three_stations,
    star_cycle,
)
from hecal.calibration.verify import verify_holdout
from hecal.cli import app
from hecal.errors import BadInputError
from hecal.fakes.synthetic import tsai_lenz_ring
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import (
    invert,
    make_transform,
    matrix_from_rotvec,
    modified_rodrigues_from_matrix,
    rotation_angle,
    transform_distance,
)

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}
TILT = np.radians(30)


def _monte_carlo(n_stations: int, trials: int, seed: int) -> tuple[float, float]:
    """RMS rotation (rad) and translation (m) error of Tsai's solver on the paper's ring with its noise."""
    rng = np.random.default_rng(seed)
    errors = []
    for _ in range(trials):
        s = tsai_lenz_ring(n_stations, TILT, TSAI_LENZ_NOISE, rng)
        result = calibrate(s.gripper2base, s.target2cam, method="tsai", reject_outliers=False)
        errors.append(transform_distance(result.transform, s.truth))
    errors = np.asarray(errors)
    return float(np.sqrt(np.mean(errors[:, 0] ** 2))), float(np.sqrt(np.mean(errors[:, 1] ** 2)))


@pytest.mark.parametrize("n_stations", [3, 9])
def test_the_formulas_predict_the_monte_carlo_error_on_the_papers_setup(n_stations):
    """Sec. IV-A's setup (|T_c| = 6.65 in, its noise, a 30 deg ring, odd N as the paper uses), 120 trials of
    Tsai's solver. Measured: eq. 29 is 1.45x (N = 3) and 1.21x (N = 9) the Monte Carlo rotation error; eq. 31
    is a bound ("<=" in the paper) and comes out 3.2x and 2.9x. Stated factors: rotation 1.0x-1.8x,
    translation 1.5x-4.5x (never below the error it bounds)."""
    rotation, translation = _monte_carlo(n_stations, 120, seed=n_stations)
    clean = tsai_lenz_ring(n_stations, TILT)
    prediction = predict_tsai_lenz(clean.gripper2base, clean.target2cam, "eye-in-hand", TSAI_LENZ_NOISE)
    assert 1.0 < prediction.rotation_rad / rotation < 1.8
    assert 1.5 < prediction.translation_m / translation < 4.5
    if n_stations == 3:  # the three-station form, eq. 28a, on motions 0 -> 1 and 1 -> 2 (measured 1.37x)
        g = clean.gripper2base
        motions = [invert(g[1]) @ g[0], invert(g[2]) @ g[1]]
        theta = rotation_angle(np.stack([m[:3, :3] for m in motions]))
        axes = modified_rodrigues_from_matrix(np.stack([m[:3, :3] for m in motions]))
        axis_angle = np.arccos(axes[0] @ axes[1] / np.prod(np.linalg.norm(axes, axis=1)))
        sigma = np.sqrt(2) * TSAI_LENZ_NOISE.robot_rotation_rad  # eq. 25a; the camera's is the same here
        assert 1.0 < rotation_error_three_stations(sigma, sigma, *theta, axis_angle) / rotation < 1.8


def test_the_prediction_falls_as_one_over_sqrt_n():
    """Sec. III-A after eq. 29 and Sec. IV-B (eq. 32 scaled by sqrt(10/3) at N = 10): 1 / sqrt(N)."""
    small, large = (tsai_lenz_ring(n, TILT) for n in (5, 15))
    a = predict_tsai_lenz(small.gripper2base, small.target2cam, "eye-in-hand", TSAI_LENZ_NOISE)
    b = predict_tsai_lenz(large.gripper2base, large.target2cam, "eye-in-hand", TSAI_LENZ_NOISE)
    assert a.rotation_rad / b.rotation_rad == pytest.approx(np.sqrt(3), rel=0.15)
    assert a.translation_m / b.translation_m == pytest.approx(np.sqrt(3), rel=0.15)


def test_the_prediction_is_linear_in_the_noise_and_zero_without_it():
    s = tsai_lenz_ring(7, TILT)
    one = predict_tsai_lenz(s.gripper2base, s.target2cam, "eye-in-hand", TSAI_LENZ_NOISE)
    two = predict_tsai_lenz(s.gripper2base, s.target2cam, "eye-in-hand", TSAI_LENZ_NOISE.scaled(2.0))
    zero = predict_tsai_lenz(s.gripper2base, s.target2cam, "eye-in-hand", TSAI_LENZ_NOISE.scaled(0.0))
    assert two.rotation_rad == pytest.approx(2 * one.rotation_rad)
    assert two.translation_m == pytest.approx(2 * one.translation_m)
    assert zero.rotation_rad == 0.0 and zero.translation_m == 0.0
    # eye-to-hand takes the robot side inv(gripper2base): the same geometry gives the same figures
    e2h = tsai_lenz_ring(7, TILT, setup="eye-to-hand")
    other = predict_tsai_lenz(e2h.gripper2base, e2h.target2cam, "eye-to-hand", TSAI_LENZ_NOISE)
    assert other.rotation_rad == pytest.approx(one.rotation_rad, rel=1e-6)


def test_eq_29_by_hand_and_eq_28a_on_the_papers_three_stations():
    sigma, p = 2e-3, 0.5
    # two perpendicular motions of |P| = p: singular values p, p, 0, so the sum is 1/(2p^2) + 2/p^2
    assert rotation_error_redundant(sigma, sigma, [[p, 0, 0], [0, p, 0]]) == pytest.approx(
        np.sqrt(2 * sigma**2 * 2.5 / p**2))
    assert rotation_error_redundant(sigma, sigma, [[p, 0, 0], [2 * p, 0, 0]]) == np.inf  # one axis direction
    # eq. 28a halves when both angles double, and grows as 1 / sin of the angle between the axes
    base = rotation_error_three_stations(sigma, sigma, 0.4, 0.4, np.pi / 3)
    assert rotation_error_three_stations(sigma, sigma, 0.8, 0.8, np.pi / 3) == pytest.approx(base / 2)
    assert rotation_error_three_stations(sigma, sigma, 0.4, 0.4, np.pi / 2) == pytest.approx(
        base * np.sin(np.pi / 3))


def test_star_cycle_is_the_star_on_an_odd_ring_and_too_few_stations_are_refused():
    ring = tsai_lenz_ring(5, TILT)
    order = star_cycle(ring.gripper2base)
    # each step crosses the ring: station k to k + 2 (or k + 3), never a neighbour
    steps = np.abs(np.diff(np.append(order, order[0]))) % 5
    assert sorted(order) == list(range(5)) and set(steps) <= {2, 3}
    with pytest.raises(BadInputError, match="at least 3 stations"):
        predict_tsai_lenz(ring.gripper2base[:2], ring.target2cam[:2], "eye-in-hand", TSAI_LENZ_NOISE)


def test_holdout_gives_both_predictions_as_ratios_to_the_measured_error():
    s = tsai_lenz_ring(15, TILT, TSAI_LENZ_NOISE, rng=4)
    h = verify_holdout(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE)
    out = h.to_dict()
    tl = out["tsai_lenz"]
    expected = predict_tsai_lenz(s.gripper2base[h.train], s.target2cam[h.train], "eye-in-hand", TSAI_LENZ_NOISE)
    assert tl["rotation_mrad"] == pytest.approx(expected.rotation_rad * 1e3)
    assert tl["ratio_to_measured"]["rotation"] == pytest.approx(tl["rotation_mrad"] / h.rms_rotation_mrad)
    assert tl["ratio_to_measured"]["translation"] == pytest.approx(tl["translation_mm"] / h.rms_translation_mm)
    ours = out["predicted_ratio_to_measured"]
    assert ours["rotation"] == pytest.approx(h.predicted_rms_rotation_mrad / h.rms_rotation_mrad)
    assert tl["stations"] == len(h.train) and "eq. 29" in tl["equations"]


def test_cli_verify_shows_both_predictions_in_text_and_json(tmp_path):
    s = tsai_lenz_ring(11, TILT, TSAI_LENZ_NOISE, rng=2)
    path = write_pose_csv(tmp_path / "poses.csv", s.gripper2base, s.target2cam)
    options = ["--folds", "0", "--no-leave-one-out", "--bootstrap", "0"]
    text = CliRunner().invoke(app, ["verify", str(path), *options], env=ENV)
    assert text.exit_code == 0, text.output
    assert "predicted / measured: hecal (first order" in text.output
    assert "Tsai & Lenz eqs. 29, 31 (the error of X alone)" in text.output
    data = json.loads(CliRunner().invoke(app, ["verify", str(path), "--json", *options], env=ENV).output)
    holdout = data["holdout"]
    assert holdout["tsai_lenz"]["ratio_to_measured"]["rotation"] > 0
    assert holdout["predicted_ratio_to_measured"]["translation"] > 0


def test_motions_about_one_axis_leave_the_formulas_unbounded_and_say_so_as_null():
    """Parallel axes (Chen's translation-free case) or no rotation: eqs. 28a, 29 and 31 divide by zero."""
    g = np.stack([make_transform(matrix_from_rotvec([0.0, 0.0, a]), [0.1 * a, 0.0, 0.0]) for a in (0, 0.3, 0.6, 1)])
    with np.errstate(all="raise"):  # no division warnings on the way
        prediction = predict_tsai_lenz(g, g.copy(), "eye-in-hand", TSAI_LENZ_NOISE)
        assert rotation_error_three_stations(1e-3, 1e-3, 0.4, 0.0, np.pi / 3) == np.inf
    assert prediction.rotation_rad == np.inf and prediction.translation_m == np.inf
    out = prediction.to_dict()
    assert out["rotation_mrad"] is None and out["translation_mm"] is None
    json.dumps(out, allow_nan=False)
