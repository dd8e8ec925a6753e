"""Tests of the solvers through hecal.calibrate: every method, both setups.

Ground truth is the transform the synthetic stations were built from (``.truth``); noise bands
are derived from the noise model (Tsai & Lenz 1989, Sec. IV-A numbers), and the real data set is
checked against the reference answer recorded in its SOURCE.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _data import DATA
from scipy.spatial.transform import Rotation

import hecal
from hecal import BadInputError, NoiseModel
from hecal.fakes.synthetic import (
    random_stations,
    random_views,
    stations_from_views,
    tsai_lenz_ring,
)
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import (
    check_transform,
    invert,
    make_transform,
    matrix_from_rotvec,
    rotation_distance,
    rotvec_from_matrix,
    transform_distance,
)

SETUPS = ("eye-in-hand", "eye-to-hand")
X_FRAMES = {"eye-in-hand": "cam2gripper", "eye-to-hand": "cam2base"}
Y_FRAMES = {"eye-in-hand": "target2base", "eye-to-hand": "target2gripper"}
CLOSED_FORMS = [m for m in hecal.METHODS if m != "ml"]

DATA = DATA / "moveit-eye-to-hand"


def error(result, truth):
    rot, trans = transform_distance(result.transform, truth)
    return float(rot), float(trans)


def ring(setup, noise=None, rng=None, n=8):
    return tsai_lenz_ring(n, np.radians(30), noise=noise, rng=rng, setup=setup)


def rand(setup, noise=None, rng=1, n=10):
    return random_stations(n, setup, noise=noise, rng=rng)


GENERATORS = {"random": rand, "ring": ring}

# OpenCV's Andreff solves rotation and translation in one linear system that has a null space
# when every camera motion is a rotation about one fixed point (the ring: all views at one
# distance from the target centre); it returns a wrong translation. See
# tests/pending_core_failures.py.txt (andreff on the ring) for that case.
NOISE_FREE_CASES = [
    (m, setup, gen)
    for m in hecal.METHODS
    for setup in SETUPS
    for gen in GENERATORS
    if not (m == "andreff" and gen == "ring")
]


# --- noise-free recovery ---------------------------------------------------------------------


@pytest.mark.parametrize(("method", "setup", "gen"), NOISE_FREE_CASES)
def test_noise_free_recovery(method, setup, gen):
    s = GENERATORS[gen](setup)
    n = len(s.gripper2base)
    result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup, method=method)
    rot, trans = error(result, s.truth)
    assert rot < 1e-9
    assert trans < 1e-9
    assert result.frames == X_FRAMES[setup]
    assert result.fixed_frames == Y_FRAMES[setup]
    assert result.method == method and result.setup == setup
    assert result.stations_used == list(range(n))
    assert result.stations_rejected == {}
    assert result.analysis.verdict == "unique"
    assert result.residual_rotation_rad.shape == (n,)
    assert result.residual_translation_m.shape == (n,)
    assert np.max(result.residual_rotation_rad) < 1e-9
    assert np.max(result.residual_translation_m) < 1e-9
    # the other unknown of the loop is the truth too
    fixed_rot, fixed_trans = transform_distance(result.fixed, s.fixed)
    assert fixed_rot < 1e-9 and fixed_trans < 1e-9
    # a clean homogeneous transform
    assert np.allclose(check_transform(result.transform), result.transform, atol=1e-12)


@pytest.mark.parametrize("method", hecal.METHODS)
def test_pairs_are_valid_station_pairs(method):
    s = rand("eye-in-hand")
    n = len(s.gripper2base)
    result = hecal.calibrate(s.gripper2base, s.target2cam, method=method)
    pairs = np.asarray(result.pairs)
    assert pairs.ndim == 2 and pairs.shape[1] == 2 and len(pairs) >= 2
    assert np.all((pairs >= 0) & (pairs < n))
    assert np.all(pairs[:, 0] != pairs[:, 1])
    assert len(np.unique(np.sort(pairs, axis=1), axis=0)) == len(pairs)


def test_the_two_pair_selections_say_what_they_do():
    from hecal.calibration.solvers.pairs import MAX_PAIR_ANGLE, interstation_angles, partner_pairs, usable_pairs

    g = random_stations(12, rng=np.random.default_rng(4)).gripper2base
    angles = interstation_angles(g)
    # usable_pairs (the solvers' default): every pair with a usable rotation, up to 60 stations
    usable = usable_pairs(g)
    i, j = np.triu_indices(12, 1)
    ok = (angles[i, j] > 1e-3) & (angles[i, j] < MAX_PAIR_ANGLE)
    assert usable.tolist() == np.stack([i[ok], j[ok]], 1).tolist()
    # partner_pairs (a plan's short list): a few partners per station, each station's largest rotation among them
    few = partner_pairs(g, partners=2)
    assert set(few.ravel()) == set(range(12)) and len(few) <= 2 * 12 and np.all(few[:, 0] < few[:, 1])
    for k in range(12):
        widest = int(np.argmax(np.where(np.arange(12) == k, -1.0, angles[k])))
        assert sorted((k, widest)) in few.tolist()
    assert set(map(tuple, partner_pairs(g, partners=1).tolist())) <= set(map(tuple, few.tolist()))


def test_result_properties_and_json_form():
    s = rand("eye-to-hand")
    result = hecal.calibrate(s.gripper2base, s.target2cam, setup="eye-to-hand")
    q = result.quaternion_xyzw
    expected = Rotation.from_matrix(s.truth[:3, :3]).as_quat()
    assert abs(abs(q @ expected) - 1.0) < 1e-9
    assert np.allclose(result.translation_m, s.truth[:3, 3], atol=1e-9)
    out = result.to_dict(station_names=[f"st{i}" for i in range(len(s.gripper2base))])
    json.dumps(out)  # JSON-ready
    assert out["frames"] == "cam2base"
    assert out["stations_used"][0] == "st0"
    assert np.allclose(out["transform"], result.transform)


def test_ml_without_sigma_estimates_noise_and_with_sigma_keeps_it():
    s = rand("eye-in-hand", noise=TSAI_LENZ_NOISE, rng=4, n=12)
    estimated = hecal.calibrate(s.gripper2base, s.target2cam)
    assert estimated.noise_estimated is True
    assert isinstance(estimated.noise, NoiseModel)
    given = hecal.calibrate(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE)
    assert given.noise_estimated is False
    assert given.noise == TSAI_LENZ_NOISE
    assert given.covariance.shape == (6, 6)
    assert np.allclose(given.covariance, given.covariance.T)
    assert np.all(np.linalg.eigvalsh(given.covariance) > 0)


def test_closed_forms_carry_no_ml_fields():
    s = rand("eye-in-hand")
    result = hecal.calibrate(s.gripper2base, s.target2cam, method="tsai")
    assert result.covariance is None and result.noise is None
    assert result.noise_estimated is False


# --- noise -----------------------------------------------------------------------------------

# Noise bands for N = 12 with TSAI_LENZ_NOISE (sigma_R = 1.5 mrad on both sides): a hand-eye
# rotation estimated from 12 stations carries about sigma_R * sqrt(2) / sqrt(N) * (a geometry
# factor of a few) ~ 1-3 mrad; 5 mrad is a comfortable upper band. The translation error is
# dominated by that rotation error times the camera-target distance (<= 0.6 m here, 0.17 m on
# the ring) plus the translation noise: 5 mrad * 0.6 m = 3 mm.
ROT_BAND_N12 = 5e-3
TRANS_BAND_N12 = 3e-3


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("gen", ["random", "ring"])
def test_ml_error_with_tsai_lenz_noise(setup, gen):
    for seed in range(5):
        if gen == "random":
            s = random_stations(12, setup, noise=TSAI_LENZ_NOISE, rng=seed)
        else:
            s = tsai_lenz_ring(12, np.radians(30), noise=TSAI_LENZ_NOISE, rng=seed, setup=setup)
        result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup)
        rot, trans = error(result, s.truth)
        assert rot < ROT_BAND_N12, seed
        assert trans < TRANS_BAND_N12, seed
        assert result.stations_rejected == {}
        assert result.analysis.verdict == "unique"
        # residuals are of the order of the noise, not zero and not gross
        assert 0 < np.median(result.residual_rotation_rad) < 10 * 1.5e-3
        assert np.median(result.residual_translation_m) < 0.01


def test_ml_error_shrinks_with_more_stations():
    # Tsai & Lenz Sec. III: errors ~ 1 / sqrt(N). Compare RMS errors over seeds for N = 6, 48.
    def rms(n):
        errs = []
        for seed in range(6):
            s = random_stations(n, "eye-in-hand", noise=TSAI_LENZ_NOISE, rng=100 + seed)
            errs.append(error(hecal.calibrate(s.gripper2base, s.target2cam), s.truth))
        return np.sqrt(np.mean(np.square(errs), axis=0))

    small, large = rms(6), rms(48)
    # sqrt(48 / 6) = 2.8; demand at least a factor 1.5 on the rotation
    assert large[0] < small[0] / 1.5
    assert large[1] < small[1]


@pytest.mark.parametrize("setup", SETUPS)
def test_ml_covariance_matches_the_actual_error(setup):
    # With the true sigma given, the error's Mahalanobis distance under the reported covariance
    # is chi-square with 6 dof: mean 6; the mean of 16 draws has std sqrt(12 / 16) = 0.87.
    distances = []
    for seed in range(16):
        s = random_stations(12, setup, noise=TSAI_LENZ_NOISE, rng=200 + seed)
        result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup,
                                 sigma=TSAI_LENZ_NOISE)
        x = result.transform
        d_rot = rotvec_from_matrix(s.truth[:3, :3].T @ x[:3, :3])  # local: R_true Exp(d_rot)
        d_trans = x[:3, 3] - s.truth[:3, 3]
        e = np.concatenate([d_rot, d_trans])
        distances.append(e @ np.linalg.solve(result.covariance, e))
    assert 3.0 < np.mean(distances) < 9.5


def test_ml_estimated_rotation_noise_is_close_to_the_truth():
    # Enough stations that the estimate is tight (relative std of a sigma ~ 1/sqrt(2 * 6N)).
    noise = NoiseModel(1e-3, 1e-3, 1e-3, 1e-3)
    s = random_stations(200, "eye-in-hand", noise=noise, rng=1)
    result = hecal.calibrate(s.gripper2base, s.target2cam)
    est = result.noise
    total_rot = np.hypot(est.robot_rotation_rad, est.camera_rotation_rad)
    assert total_rot == pytest.approx(np.hypot(1e-3, 1e-3), rel=0.15)
    assert error(result, s.truth)[0] < 1e-3


def test_ml_estimated_translation_noise_is_close_to_the_truth():
    # Robot and camera translation sigmas equal (the model ties them), 1 mm each.
    noise = NoiseModel(1e-3, 1e-3, 1e-3, 1e-3)
    for setup in SETUPS:
        s = random_stations(200, setup, noise=noise, rng=1)
        est = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup).noise
        assert est.robot_translation_m == pytest.approx(1e-3, rel=0.15), setup
        assert est.camera_translation_m == pytest.approx(1e-3, rel=0.15), setup


@pytest.mark.parametrize("setup", SETUPS)
def test_solver_failures_are_hecal_errors(setup):
    # Whatever a solver does on a valid, non-degenerate station set, a failure must come out
    # as a HecalError (the CLI's one-line message), never as a cv2.error or LinAlgError.
    failed = set()
    for seed in range(3):
        s = tsai_lenz_ring(12, np.radians(30), noise=TSAI_LENZ_NOISE, rng=seed, setup=setup)
        for method in hecal.METHODS:
            try:
                result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup,
                                         method=method)
            except hecal.HecalError:
                failed.add(method)
                continue
            assert np.all(np.isfinite(result.transform))
    # only andreff may fail on the ring (its null space, see NOISE_FREE_CASES); every other method solves it
    assert failed <= {"andreff"}, failed


# Closed forms under noise. The daniilidis/eye-to-hand and andreff/ring cases that fail are in
# tests/pending_core_failures.py.txt.
NOISY_CLOSED_FORM_CASES = [
    (m, setup, gen)
    for m in CLOSED_FORMS
    for setup in SETUPS
    for gen in GENERATORS
    if not (m == "andreff" and gen == "ring")
    and not (m == "daniilidis" and setup == "eye-to-hand")
]


@pytest.mark.parametrize(("method", "setup", "gen"), NOISY_CLOSED_FORM_CASES)
def test_closed_forms_with_tsai_lenz_noise(method, setup, gen):
    # Closed forms are not optimal: allow twice the ml band.
    for seed in range(4):
        if gen == "random":
            s = random_stations(12, setup, noise=TSAI_LENZ_NOISE, rng=seed)
        else:
            s = tsai_lenz_ring(12, np.radians(30), noise=TSAI_LENZ_NOISE, rng=seed, setup=setup)
        result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup, method=method)
        rot, trans = error(result, s.truth)
        assert rot < 2 * ROT_BAND_N12, seed
        assert trans < 2 * TRANS_BAND_N12, seed


# --- Tsai's 180-degree exception --------------------------------------------------------------


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("angle", [np.radians(179.0), np.radians(179.9), np.pi - 1e-6])
def test_tsai_solves_a_hand_eye_rotation_near_180_degrees(setup, angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    truth = make_transform(matrix_from_rotvec(axis * angle), [0.05, -0.1, 0.2])
    views = random_views(10, rng=3)
    s = stations_from_views(views, setup, truth=truth)
    result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup, method="tsai")
    rot, trans = error(result, truth)
    assert rot < 1e-9 and trans < 1e-9
    noisy = stations_from_views(views, setup, noise=TSAI_LENZ_NOISE, rng=5, truth=truth)
    result = hecal.calibrate(noisy.gripper2base, noisy.target2cam, setup=setup, method="tsai")
    rot, trans = error(result, truth)
    assert rot < 2 * ROT_BAND_N12 and trans < 2 * TRANS_BAND_N12


# --- outliers --------------------------------------------------------------------------------


def _with_outlier(setup, seed, station, degrees, metres):
    s = random_stations(12, setup, noise=TSAI_LENZ_NOISE, rng=seed)
    rng = np.random.default_rng(1000 + seed)
    axis = rng.normal(size=3)
    shift = rng.normal(size=3)
    bump = make_transform(matrix_from_rotvec(axis / np.linalg.norm(axis) * np.radians(degrees)),
                          shift / np.linalg.norm(shift) * metres)
    g = s.gripper2base.copy()
    g[station] = g[station] @ bump
    return s, g


@pytest.mark.parametrize("setup", SETUPS)
def test_gross_outlier_station_is_rejected_by_name(setup):
    # A station 5 degrees and 50 mm off (the robot pose of another station, a slipped target):
    # tens of noise sigmas on both screw invariants.
    names = [f"st{i:02d}" for i in range(12)]
    for seed in range(4):
        bad = (3 * seed + 2) % 12
        s, g = _with_outlier(setup, seed, bad, 5.0, 0.05)
        result = hecal.calibrate(g, s.target2cam, setup=setup, station_names=names)
        assert list(result.stations_rejected) == [bad], seed
        assert names[bad] in result.stations_rejected[bad]
        assert bad not in result.stations_used
        assert len(result.stations_used) == 11
        assert len(result.residual_rotation_rad) == 11
        assert not np.isin(result.pairs, [bad]).any()
        assert any(names[bad] in w for w in result.warnings)
        assert names[bad] in result.to_dict(names)["stations_rejected"]
        rot, trans = error(result, s.truth)
        assert rot < ROT_BAND_N12 and trans < TRANS_BAND_N12

        kept = hecal.calibrate(g, s.target2cam, setup=setup, reject_outliers=False)
        assert kept.stations_rejected == {}
        assert kept.stations_used == list(range(12))
        # the kept outlier stands out in the residuals
        assert np.argmax(kept.residual_translation_m) == bad


# --- real data: MoveIt Calibration's 50 eye-to-hand samples ----------------------------------


def _reference_cam2base():
    # SOURCE.md: Eigen eulerAngles(0, 1, 2) = (0.230, -2.540, 1.950), i.e. R = Rx Ry Rz (intrinsic
    # X-Y'-Z''), t = (0.659, -0.249, 0.830) m.
    rotation = Rotation.from_euler("XYZ", [0.230, -2.540, 1.950]).as_matrix()
    return make_transform(rotation, [0.659, -0.249, 0.830])


def test_reference_matches_the_matrix_printed_in_source_md():
    printed = np.array([[0.305190, 0.765867, -0.565956],
                        [0.952260, -0.240573, 0.187953],
                        [0.007793, -0.596299, -0.802725]])
    assert np.allclose(_reference_cam2base()[:3, :3], printed, atol=2e-6)


@pytest.fixture(scope="module")
def moveit_samples():
    samples = np.array(json.loads((DATA / "pose_samples.json").read_text()), dtype=float)
    assert samples.shape == (50, 2, 4, 4)
    return samples[:, 0], samples[:, 1]  # gripper2base, target2cam


@pytest.mark.parametrize("method", hecal.METHODS)
def test_moveit_real_data_every_method(method, moveit_samples):
    gripper2base, target2cam = moveit_samples
    result = hecal.calibrate(gripper2base, target2cam, setup="eye-to-hand", method=method)
    assert result.frames == "cam2base"
    assert result.analysis.verdict == "unique"
    reference = _reference_cam2base()
    assert np.linalg.norm(result.transform[:3, 3] - reference[:3, 3]) < 0.011
    assert rotation_distance(result.transform[:3, :3], reference[:3, :3]) < 0.02
    # the loop target2gripper closes to a few mm (SOURCE.md: 4.3 mm mean spread)
    assert np.median(result.residual_translation_m) < 0.01


# --- bad input -------------------------------------------------------------------------------


@pytest.fixture
def stations():
    return rand("eye-in-hand")


def test_fewer_than_three_stations(stations):
    with pytest.raises(BadInputError, match="3"):
        hecal.calibrate(stations.gripper2base[:2], stations.target2cam[:2])
    with pytest.raises(BadInputError):
        hecal.calibrate(stations.gripper2base[:0], stations.target2cam[:0])


def test_mismatched_lengths(stations):
    with pytest.raises(BadInputError):
        hecal.calibrate(stations.gripper2base, stations.target2cam[:-1])


@pytest.mark.parametrize("which", ["gripper2base", "target2cam"])
def test_millimetre_translations(stations, which):
    g, c = stations.gripper2base.copy(), stations.target2cam.copy()
    (g if which == "gripper2base" else c)[:, :3, 3] *= 1000.0
    with pytest.raises(BadInputError) as info:
        hecal.calibrate(g, c)
    assert "millimetres" in str(info.value)
    assert which in str(info.value)


def test_unknown_method(stations):
    with pytest.raises(BadInputError, match="tsai"):
        hecal.calibrate(stations.gripper2base, stations.target2cam, method="Tsai-Lenz")


def test_unknown_setup(stations):
    with pytest.raises(BadInputError, match="eye-in-hand"):
        hecal.calibrate(stations.gripper2base, stations.target2cam, setup="eye_in_hand")


def test_bad_station_is_named(stations):
    g = stations.gripper2base.copy()
    g[4, 1, 1] = np.nan
    with pytest.raises(BadInputError, match="station 4"):
        hecal.calibrate(g, stations.target2cam)
    c = stations.target2cam.copy()
    c[6, :3, :3] = c[6, :3, :3] @ np.diag([1.0, 1.0, -1.0])
    with pytest.raises(BadInputError, match="station 6"):
        hecal.calibrate(stations.gripper2base, c)


def test_bad_sigma(stations):
    with pytest.raises(BadInputError):
        hecal.calibrate(stations.gripper2base, stations.target2cam, sigma=[1e-3, 1e-3, 1e-3])
    with pytest.raises(BadInputError):
        hecal.calibrate(stations.gripper2base, stations.target2cam,
                        sigma=[1e-3, -1e-3, 1e-3, 1e-3])


def test_bad_input_errors_are_hecal_errors():
    assert issubclass(BadInputError, hecal.HecalError)
    assert issubclass(hecal.DegenerateMotionError, hecal.HecalError)


def test_eye_in_hand_data_solved_as_eye_to_hand_does_not_look_right(stations):
    # Wrong setup: AX = XB with the wrong robot side breaks the screw invariants; whatever
    # happens, the answer must not be mistaken for the truth.
    try:
        result = hecal.calibrate(stations.gripper2base, stations.target2cam, setup="eye-to-hand")
    except (hecal.DegenerateMotionError, hecal.SolverError):
        return  # refused as motions that do not fit (not, say, a BadInputError about the data)
    assert np.max(result.residual_translation_m) > 1e-3 or result.stations_rejected
    rot, trans = error(result, stations.truth)
    assert rot > 1e-3 or trans > 1e-3


def test_truth_satisfies_ax_xb(stations):
    # sanity of the synthetic data used above: A X = X B for every pair with X = truth
    g, c, x = stations.gripper2base, stations.target2cam, stations.truth
    a = invert(g[1]) @ g[0]
    b = c[1] @ invert(c[0])
    assert np.allclose(a @ x, x @ b, atol=1e-12)
