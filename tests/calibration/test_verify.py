"""Verification (hecal.calibration.verify, hecal.calibration.uncertainty, hecal verify): hold-out, table against N,
k-fold and
leave-one-out, outlier stations, predicted against measured error, uncertainty; on dry-runs with known
noise, on Tsai & Lenz's simulation with exactly known noise, and on the shared real data sets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _data import DATA, ROSI, ROSI_TARGET, rosi_robot_poses
from typer.testing import CliRunner

from hecal.calibration.noise_choice import candidates
from hecal.calibration.options import BOOTSTRAP_RESAMPLES
from hecal.calibration.pipeline import calibrate
from hecal.calibration.posefiles import PosePairs, load_pose_pairs, write_pose_csv
from hecal.calibration.uncertainty import result_uncertainty
from hecal.calibration.verify import (
    kfold_splits,
    sizes_against_n,
    spread_subsets,
    table_against_n,
    verify,
    verify_holdout,
    verify_pose_pairs,
)
from hecal.cell import world as cell_world
from hecal.cli import app
from hecal.cli.verify import run_verify
from hecal.errors import BadInputError
from hecal.fakes import cell as sim
from hecal.fakes.synthetic import tsai_lenz_ring
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import invert
from hecal.jobs.handeye import run_handeye
from hecal.jobs.images import measure_frames
from hecal.vision.intrinsics import load_intrinsics
from hecal.vision.pose import QualityThresholds
from hecal.vision.targets import load_target

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}
MOVEIT = DATA / "moveit-eye-to-hand" / "pose_samples.json"


def _rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    """A 12-station eye-in-hand dry-run: hecal handeye's own verification is in result.json."""
    sim.reset_cells()
    run = run_handeye(tmp_path_factory.mktemp("dry") / "s", stations=12, dry_run=True, seed=1)
    sim.reset_cells()
    return run


# ---------------------------------------------------------------- dry-run: known noise


def test_dry_run_verification_agrees_with_the_simulated_noise(dry_run):
    result = dry_run.result
    v = result["verification"]
    robot = cell_world.load_world().robot
    # The simulated arm's absolute accuracy (hecal/cell/world.yaml) is 0.5 mrad and 0.5 mm RMS magnitude per pose;
    # repeatability and the camera's pixel noise (about 0.1 px on the 1280x800 frames) are 10x smaller. A
    # camera pose predicted from a held-out robot pose therefore misses by about that accuracy: measured on
    # seeds 1-3, leave-one-out RMS 0.50-0.55 mrad and 0.56-0.70 mm (the robot's rotation error also acts
    # through the ~0.4 m camera-target lever). Band: 0.6x-1.6x the accuracy in rotation, 0.6x-2.2x in
    # translation, and within 0.67x-1.5x of the error predicted from the noise the solve estimated.
    loo = v["leave_one_out"]
    assert loo["kind"] == "leave-one-out" and len(loo["stations"]) == len(result["stations_used"])
    accuracy_mrad, accuracy_mm = robot.accuracy_rad * 1e3, robot.accuracy_m * 1e3
    assert 0.6 * accuracy_mrad < loo["rms_rotation_mrad"] < 1.6 * accuracy_mrad
    assert 0.6 * accuracy_mm < loo["rms_translation_mm"] < 2.2 * accuracy_mm
    assert 0.67 < loo["rms_rotation_mrad"] / loo["predicted_rms_rotation_mrad"] < 1.5
    assert 0.67 < loo["rms_translation_mm"] / loo["predicted_rms_translation_mm"] < 1.5
    # 0.5 mm at 0.3-0.5 m with fx = 905 px is about 1 px: the held-out corners land 0.5-2.5 px off
    assert 0.5 < v["rms_reprojection_px"] < 2.5 and len(v["reprojection_rms_px"]) == len(v["stations_predicted"])
    assert 0.5 < loo["rms_reprojection_px"] < 2.5
    # the keys hecal handeye had before stay, with the predicted error beside the measured one
    for key in ("method", "stations_solved_on", "stations_predicted", "rms_rotation_mrad", "rms_translation_mm",
                "max_rotation_mrad", "max_translation_mm"):
        assert key in v
    assert 0.5 < v["rms_rotation_mrad"] / v["predicted_rms_rotation_mrad"] < 2.0
    assert [row["n_train"] for row in v["against_n"]] == sizes_against_n(len(result["stations_used"])) == [4, 6]
    assert v["k_fold"]["folds"] == 5
    assert not any("far worse than the noise model" in w for w in result["warnings"])


def test_verify_of_a_session_reports_the_uncertainty_result_json_holds(dry_run):
    """One source for the 1 sigma: ``hecal verify DIR`` verifies the answer ``hecal solve DIR`` gives
    (the arm error, the pixels), not a pose solve of its own."""
    report = run_verify(dry_run.session_dir, bootstrap=0, leave_one_out=False)
    std = dry_run.result["std_rotation_rad"], dry_run.result["std_translation_m"]
    np.testing.assert_allclose(report.uncertainty.std_rotation_mrad, np.array(std[0]) * 1e3, rtol=1e-9)
    np.testing.assert_allclose(report.uncertainty.std_translation_mm, np.array(std[1]) * 1e3, rtol=1e-9)
    assert report.uncertainty.source == dry_run.result["uncertainty"]["source"] == "ml+pixels covariance"


def test_dry_run_uncertainty_has_one_sigma_per_axis_and_a_bootstrap(dry_run):
    u = dry_run.result["uncertainty"]
    assert u["frames"] == "cam2gripper" and u["translation_axes"] == "gripper"
    assert u["source"] == "ml+pixels covariance"
    np.testing.assert_allclose(u["std_rotation_mrad"], np.array(dry_run.result["std_rotation_rad"]) * 1e3)
    np.testing.assert_allclose(u["std_translation_mm"], np.array(dry_run.result["std_translation_m"]) * 1e3)
    boot, pose = u["bootstrap"], u["pose_ml"]
    assert boot["resamples"] == BOOTSTRAP_RESAMPLES and boot["discarded"] == 0
    # the bootstrap repeats the pose-based ml solve: its spread and that solve's covariance agree
    # (measured 0.9x-1.2x per axis on seeds 1-3)
    for b, p in ((boot["std_rotation_mrad"], pose["std_rotation_mrad"]),
                 (boot["std_translation_mm"], pose["std_translation_mm"])):
        assert 0.5 < np.linalg.norm(b) / np.linalg.norm(p) < 2.0


def test_cli_verify_on_the_session_folder_prints_every_part(dry_run):
    out = CliRunner().invoke(app, ["verify", str(dry_run.session_dir), "--bootstrap", "20"], env=ENV)
    assert out.exit_code == 0, out.output
    for text in ("hold-out: solved on", "reprojection RMS", "against N", "k-fold (5 folds)", "leave-one-out (",
                 "outlier stations:", "bootstrap over stations (20 resamples, seed 0)", "ml+pixels covariance"):
        assert text in out.output, text
    assert "Traceback" not in out.output


def test_cli_verify_refuses_inverted_target_poses_unless_forced(tmp_path):
    pairs = load_pose_pairs(MOVEIT)
    path = write_pose_csv(tmp_path / "inverted.csv", pairs.gripper2base[:20], invert(pairs.target2cam[:20]))
    quick = ["--setup", "eye-to-hand", "--bootstrap", "0", "--folds", "0", "--no-leave-one-out"]
    out = CliRunner().invoke(app, ["verify", str(path), *quick], env=ENV)
    assert out.exit_code == 2 and out.stdout == "", out.output
    line = out.output.strip()
    assert line.startswith("error: ") and "\n" not in line
    assert "one side is inverted: cam2target given as target2cam" in line and "pass --force to verify anyway" in line
    forced = CliRunner().invoke(app, ["verify", str(path), *quick, "--json", "--force"], env=ENV)
    assert forced.exit_code == 0, forced.output
    assert "do not fit together" in json.loads(forced.stdout)["warnings"][0]


# ---------------------------------------------------------------- exactly known noise


@pytest.mark.parametrize("setup, given", [("eye-in-hand", True), ("eye-to-hand", False)])
def test_measured_verification_error_matches_the_prediction(setup, given):
    """Tsai & Lenz's simulation (their noise, a 30 deg ring of 20): solve on every other station, predict the
    rest. Pooled over 12 trials (120 held-out stations), the measured RMS is within 20 % of the predicted one
    (measured 0.90-1.08x), with the true noise given or estimated from the training stations."""
    measured, predicted = [], []
    for seed in range(12):
        s = tsai_lenz_ring(20, np.radians(30), TSAI_LENZ_NOISE, rng=seed, setup=setup)
        h = verify_holdout(s.gripper2base, s.target2cam, setup, sigma=TSAI_LENZ_NOISE if given else None,
                           train=list(range(0, 20, 2)), test=list(range(1, 20, 2)))
        measured.append(np.stack([h.rotation_mrad, h.translation_mm]))
        predicted.append(np.stack([h.predicted_rotation_mrad, h.predicted_translation_mm]))
        assert h.noise_estimated is not given and not h.warnings
    measured, predicted = np.concatenate(measured, axis=1), np.concatenate(predicted, axis=1)
    for row in range(2):
        assert 0.8 < _rms(measured[row]) / _rms(predicted[row]) < 1.2
    # the prediction is never below the held-out station's own noise (robot and camera rotation, 1.5 mrad each)
    floor_mrad = np.hypot(TSAI_LENZ_NOISE.robot_rotation_rad, TSAI_LENZ_NOISE.camera_rotation_rad) * 1e3
    if given:
        assert np.all(predicted[0] >= floor_mrad * (1 - 1e-6))


def test_table_against_n_falls_with_n_as_in_the_paper():
    s = tsai_lenz_ring(24, np.radians(30), TSAI_LENZ_NOISE, rng=3)
    rows = table_against_n(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE)
    assert [r.n_train for r in rows] == [4, 6, 8, 10, 12]
    assert all(r.n_test == 24 - r.n_train and r.subsets >= 2 and not r.failed for r in rows)
    # the predicted error falls with N towards the held-out stations' own noise (2.1 mrad), the measured with it
    assert rows[0].predicted_rms_rotation_mrad > rows[-1].predicted_rms_rotation_mrad > 2.1
    assert rows[0].rms_rotation_mrad > rows[-1].rms_rotation_mrad
    for r in rows:
        assert 0.7 < r.rms_rotation_mrad / r.predicted_rms_rotation_mrad < 1.4
        assert 0.7 < r.rms_translation_mm / r.predicted_rms_translation_mm < 1.4
        assert r.max_rotation_mrad >= r.rms_rotation_mrad


def test_spread_subsets_and_folds_cover_the_run():
    assert spread_subsets(24, 4, 3) == [[0, 6, 12, 18], [2, 8, 14, 20], [4, 10, 16, 22]]
    assert spread_subsets(8, 4, 3) == [[0, 2, 4, 6], [1, 3, 5, 7]]  # duplicates dropped
    splits = kfold_splits(12, 5)
    assert [test for _, test in splits] == [[0, 5, 10], [1, 6, 11], [2, 7], [3, 8], [4, 9]]
    assert all(sorted(train + test) == list(range(12)) for train, test in splits)


def test_a_measured_error_far_above_the_prediction_warns():
    s = tsai_lenz_ring(16, np.radians(30), TSAI_LENZ_NOISE, rng=4)
    honest = verify_holdout(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE)
    assert honest.warnings == []
    # a noise model 10x too optimistic: the measured error is ~10x what it predicts (Sec. III-A, point 4)
    optimistic = verify_holdout(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE.scaled(0.1))
    assert len(optimistic.warnings) == 1
    assert "far worse than the noise model predicts" in optimistic.warnings[0]
    assert "Sec. III-A" in optimistic.warnings[0]
    assert optimistic.rms_rotation_mrad > 3 * optimistic.predicted_rms_rotation_mrad


def test_an_outlier_station_is_named_and_a_clean_set_has_none():
    names = [f"s{i:02d}" for i in range(16)]
    s = tsai_lenz_ring(16, np.radians(30), TSAI_LENZ_NOISE, rng=7)
    known = {"sigma": TSAI_LENZ_NOISE, "folds": None, "against_n": False, "bootstrap": 0}
    clean = verify(s.gripper2base, s.target2cam, station_names=names, **known)
    assert clean.outliers == {} and clean.warnings == []
    bumped = s.gripper2base.copy()
    bumped[5, :3, 3] += [0.004, -0.003, 0.004]  # a flange pose 6.4 mm off (read before the arm settled)
    report = verify(bumped, s.target2cam, station_names=names, **known)
    assert list(report.outliers) == [5]
    assert report.outliers[5].startswith("station s05: held out") and report.outliers[5] in report.warnings
    assert report.to_dict()["outliers"] == {"s05": report.outliers[5]}
    # hecal verify solves like hecal solve first, whose loop check already leaves it out: it says so
    solved = verify_pose_pairs(PosePairs(bumped, s.target2cam, names, "memory"), **known)
    assert list(solved.rejected) == ["s05"] and "s05" not in solved.station_names


def test_bootstrap_agrees_with_the_covariance_and_is_seeded():
    s = tsai_lenz_ring(20, np.radians(30), TSAI_LENZ_NOISE, rng=11)
    result = calibrate(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE)
    first = result_uncertainty(result, s.gripper2base, s.target2cam, bootstrap=100, seed=0)
    again = result_uncertainty(result, s.gripper2base, s.target2cam, bootstrap=100, seed=0)
    other = result_uncertainty(result, s.gripper2base, s.target2cam, bootstrap=100, seed=1)
    np.testing.assert_array_equal(first.bootstrap.covariance, again.bootstrap.covariance)
    assert not np.allclose(first.bootstrap.covariance, other.bootstrap.covariance)
    std = np.sqrt(np.diag(result.covariance)) * 1e3
    np.testing.assert_allclose(first.std_rotation_mrad, std[:3])
    # 100 resamples: the bootstrap's 1 sigma is itself uncertain by ~7 %, the covariance's linearisation by less
    assert 0.75 < np.linalg.norm(first.bootstrap.std_rotation_mrad) / np.linalg.norm(std[:3]) < 1.33
    assert 0.75 < np.linalg.norm(first.bootstrap.std_translation_mm) / np.linalg.norm(std[3:]) < 1.33
    assert first.warnings == [] and first.reference_std_rotation_mrad is None


def test_a_bootstrap_resample_solved_with_its_weights_taken_once_is_the_full_solve():
    from hecal.calibration.solvers.ml import refine_ml, solve_fixed_noise
    from hecal.geometry.se3 import transform_distance

    s = tsai_lenz_ring(20, np.radians(30), TSAI_LENZ_NOISE, rng=12)
    result = calibrate(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE)
    draw = np.random.default_rng(3).integers(0, 20, size=20)
    full = refine_ml(s.gripper2base[draw], s.target2cam[draw], "eye-in-hand", result.transform, TSAI_LENZ_NOISE)
    once = solve_fixed_noise(s.gripper2base[draw], s.target2cam[draw], "eye-in-hand", result.transform, TSAI_LENZ_NOISE)
    rot, trans = transform_distance(once, full.transform)
    std = np.sqrt(np.diag(result.covariance))
    assert rot < 0.02 * np.linalg.norm(std[:3]) and trans < 0.02 * np.linalg.norm(std[3:6]), (rot, trans)


# ---------------------------------------------------------------- too few stations


def test_too_few_stations_give_a_message_instead_of_a_number(tmp_path):
    s = tsai_lenz_ring(6, np.radians(30), TSAI_LENZ_NOISE, rng=0)
    with pytest.raises(BadInputError, match=r"4 stations are too few to hold any out: .* at least 5"):
        verify_holdout(s.gripper2base[:4], s.target2cam[:4])
    with pytest.raises(BadInputError, match=r"too few for the table against N: .* at least 8"):
        sizes_against_n(7)
    with pytest.raises(BadInputError, match=r"6 stations are too few for 2-fold cross-validation"):
        kfold_splits(6, 2)
    six = verify(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE, folds=2, bootstrap=0)
    assert six.holdout is not None and six.leave_one_out is not None and six.against_n is None
    data = six.to_dict()
    assert set(data["against_n"]) == {"error"} and "at least 8" in data["against_n"]["error"]
    assert set(data["k_fold"]) == {"error"} and "2-fold" in data["k_fold"]["error"]
    four = verify(s.gripper2base[:4], s.target2cam[:4], sigma=TSAI_LENZ_NOISE, bootstrap=0)
    verification, _ = four.result_entries()  # what result.json gets from hecal handeye
    assert "too few to hold any out" in verification["error"] and "rms_rotation_mrad" not in verification
    with pytest.raises(BadInputError, match="cannot verify: 4 stations are too few"):
        run_verify(PosePairs(s.gripper2base[:4], s.target2cam[:4], list("abcd"), "memory"), bootstrap=0)
    path = write_pose_csv(tmp_path / "four.csv", s.gripper2base[:4], s.target2cam[:4])
    out = CliRunner().invoke(app, ["verify", str(path), "--json", "--bootstrap", "0"], env=ENV)
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert out.exit_code == 2 and len(lines) == 1
    assert lines[0].startswith("error: cannot verify: 4 stations are too few") and "mrad" not in out.stdout


# ---------------------------------------------------------------- shared real data


def test_moveit_data_verifies_reproducibly(tmp_path):
    out = CliRunner().invoke(app, ["verify", str(MOVEIT), "--setup", "eye-to-hand", "--json", "--bootstrap", "30",
                                   "-o", str(tmp_path / "v.json")], env=ENV)
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    again = run_verify(MOVEIT, setup="eye-to-hand", bootstrap=30).to_dict()
    assert json.dumps(again, sort_keys=True) == json.dumps(data, sort_keys=True)  # the same numbers twice
    assert json.loads((tmp_path / "v.json").read_text()) == data
    h = data["holdout"]
    assert len(h["stations_solved_on"]) == 34 and len(h["stations_predicted"]) == 16
    # measured: hold-out RMS 1.68 mrad / 4.81 mm against 1.59 / 4.86 predicted; leave-one-out 1.62 / 4.80
    # against 1.62 / 4.79 (SOURCE.md: the implied target-in-gripper spreads by 4.3 mm on average)
    assert 1.2 < h["rms_rotation_mrad"] < 2.2 and 3.5 < h["rms_translation_mm"] < 6.5
    loo = data["leave_one_out"]
    assert len(loo["stations"]) == 50
    assert 0.85 < loo["rms_rotation_mrad"] / loo["predicted_rms_rotation_mrad"] < 1.18
    assert 0.85 < loo["rms_translation_mm"] / loo["predicted_rms_translation_mm"] < 1.18
    assert [row["n_train"] for row in data["against_n"]] == list(range(4, 26, 2))
    assert data["against_n"][0]["rms_rotation_mrad"] > data["against_n"][-1]["rms_rotation_mrad"]
    assert data["outliers"] == {} and data["rejected"] == {} and data["warnings"] == []
    boot = data["uncertainty"]["bootstrap"]
    assert boot["resamples"] == 30 and boot["seed"] == 0
    # another seed changes the bootstrap only
    pairs = load_pose_pairs(MOVEIT)
    reseeded = verify_pose_pairs(pairs, "eye-to-hand", folds=None, leave_one_out=False, against_n=False,
                                 bootstrap=30, seed=1).to_dict()
    assert reseeded["holdout"] == h
    assert reseeded["uncertainty"]["bootstrap"]["std_rotation_mrad"] != boot["std_rotation_mrad"]


def test_rosi_images_give_held_out_reprojection_errors():
    names, poses = rosi_robot_poses()
    frames, camera = measure_frames(ROSI / "images", names, load_target(ROSI_TARGET),
                                    load_intrinsics(ROSI / "cal_data.yaml"), QualityThresholds())
    assert all(f.usable for f in frames)
    pairs = PosePairs(np.stack(poses), np.stack([f.pose.target2cam for f in frames]), names, str(ROSI))
    detections = [f.detection for f in frames]
    report = verify_pose_pairs(pairs, "eye-to-hand", detections=detections, camera=camera, folds=None,
                               bootstrap=0)
    h = report.holdout
    assert len(h.test) == 4 and len(h.reprojection_rms_px) == 4
    # no ground truth here: the pixels are the check. Measured: 7.5 px RMS at the 4 held-out frames and
    # 7.1 px over leave-one-out, against under 1.7 px after refining each frame's robot pose on its own
    # pixels (test_images): the robot's pose error at a new station is what a vision task will feel.
    assert 3.0 < h.rms_reprojection_px < 15.0
    assert 3.0 < report.leave_one_out.rms_reprojection_px < 15.0
    assert report.uncertainty.source == "ml+pixels covariance"
    assert set(report.outliers) <= set(range(13)) and len(report.outliers) <= 2
    # every check solves under the answer's noise model; alone, the hold-out solved under it agrees
    assert report.noise_model in dict(candidates(True))
    again = verify_holdout(pairs.gripper2base, pairs.target2cam, "eye-to-hand", detections=detections, camera=camera,
                           noise_model=report.noise_model)
    np.testing.assert_array_equal(again.reprojection_rms_px, h.reprojection_rms_px)
    np.testing.assert_array_equal(again.rotation_mrad, h.rotation_mrad)
