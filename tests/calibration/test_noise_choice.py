"""The default's noise model: measured from the pixels where it can be, else chosen by held-out prediction."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _data import DATA, rosi_robot_poses
from typer.testing import CliRunner

import hecal
from hecal.calibration.noise_choice import PoseNoise, held_out_discrepancies, split_name
from hecal.calibration.posefiles import load_pose_pairs
from hecal.calibration.solvers.ml import loop_discrepancy, refine_ml
from hecal.calibration.solvers.tsai import solve_tsai
from hecal.cli import app
from hecal.fakes.synthetic import perturb, random_stations
from hecal.geometry.motions import robot_side
from hecal.geometry.noise import NoiseModel

MOVEIT = DATA / "moveit-eye-to-hand" / "pose_samples.json"
ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}
#: Truths whose rotation split is known: the robot's share of the rotation noise is ~0 or ~1.
ROBOT_TRANSLATION = NoiseModel(2e-5, 3e-4, 3e-3, 2e-5)  # the robot errs in translation, the camera in rotation
CAMERA = NoiseModel(2e-5, 2e-5, 3e-3, 3e-4)
ROBOT_ROTATION = NoiseModel(3e-3, 2e-5, 2e-5, 2e-5)


def robot_rotation_share(noise: NoiseModel) -> float:
    return noise.robot_rotation_rad**2 / (noise.robot_rotation_rad**2 + noise.camera_rotation_rad**2)


def test_the_held_out_step_matches_solving_again_without_the_station():
    setup = "eye-in-hand"
    s = random_stations(12, setup, noise=NoiseModel(1e-3, 5e-4, 1e-3, 2e-4), rng=3)
    x0, _ = solve_tsai(robot_side(s.gripper2base, setup), s.target2cam)
    solution = refine_ml(s.gripper2base, s.target2cam, setup, x0, split=(0.5, 0.5))
    stepped, _ = held_out_discrepancies(s.gripper2base, s.target2cam, setup, solution)
    for k in range(12):
        train = [i for i in range(12) if i != k]
        # the same weights, solved on the other stations: what the one step approximates
        refit = refine_ml(s.gripper2base[train], s.target2cam[train], setup, solution.transform, sigma=solution.noise)
        exact = loop_discrepancy(s.gripper2base[k:k + 1], s.target2cam[k:k + 1], refit.transform, refit.fixed,
                                 setup)[0]
        assert np.linalg.norm(stepped[k] - exact) < 0.02 * np.linalg.norm(exact), k
    in_sample = loop_discrepancy(s.gripper2base, s.target2cam, solution.transform, solution.fixed, setup)
    assert np.mean(np.linalg.norm(stepped, axis=1)) > 1.05 * np.mean(np.linalg.norm(in_sample, axis=1))


@pytest.mark.parametrize("truth", [ROBOT_TRANSLATION, CAMERA], ids=["robot-translation", "camera"])
def test_the_choice_puts_the_rotation_noise_on_the_camera_when_the_camera_has_it(truth):
    for seed in range(6):
        s = random_stations(12, "eye-in-hand", noise=truth, rng=seed)
        result = hecal.calibrate(s.gripper2base, s.target2cam)
        scores = result.noise_choice.scores
        assert scores[split_name(0.01)] < scores[split_name(0.99)], seed  # held-out prediction ranks the splits
        assert robot_rotation_share(result.noise) < 0.1, (seed, result.noise_choice.chosen)


def test_the_choice_puts_the_rotation_noise_on_the_robot_when_the_robot_has_it():
    for seed in range(6):
        s = random_stations(12, "eye-in-hand", noise=ROBOT_ROTATION, rng=seed)
        result = hecal.calibrate(s.gripper2base, s.target2cam)
        scores = result.noise_choice.scores
        assert scores[split_name(0.99)] < scores[split_name(0.01)], seed
        assert robot_rotation_share(result.noise) >= 0.5, (seed, result.noise_choice.chosen)


def test_the_result_says_which_model_was_chosen_and_why():
    s = random_stations(12, "eye-in-hand", noise=ROBOT_ROTATION, rng=1)
    data = hecal.calibrate(s.gripper2base, s.target2cam).to_dict()
    choice = data["noise_choice"]
    names = [c["name"] for c in choice["candidates"]]
    assert names[0] == "estimated split" and choice["chosen"] in names and len(names) == 6
    best = min(choice["candidates"], key=lambda c: c["score"])
    assert choice["chosen"] in (best["name"], "estimated split")
    assert "leave-one-out" in choice["by"] and "mrad" in choice["by"] and "held-out" in choice["reason"]
    assert choice["camera_noise_measured"] is False
    # a given noise model is used as given: nothing chosen, no statement about the split
    given = hecal.calibrate(s.gripper2base, s.target2cam, sigma=ROBOT_ROTATION).to_dict()
    assert "noise_choice" not in given and "split" not in given["noise"]
    # too few stations to choose by leave-one-out: the likelihood's own split, and said so
    few = hecal.calibrate(s.gripper2base[:6], s.target2cam[:6]).to_dict()
    assert "noise_choice" not in few and "the likelihood's guess" in few["noise"]["split"]


def test_pose_pairs_say_the_split_cannot_be_identified(tmp_path):
    pairs = load_pose_pairs(MOVEIT)
    data = hecal.calibrate(pairs.gripper2base, pairs.target2cam, setup="eye-to-hand").to_dict()
    assert data["noise"]["split_identified"] is False and data["noise"]["camera_measured"] is False
    assert "cannot be identified" in data["noise"]["split"]
    runner = CliRunner()
    text = runner.invoke(app, ["solve", str(MOVEIT), "--setup", "eye-to-hand"], env=ENV)
    assert text.exit_code == 0, text.output
    flat = " ".join(text.stdout.split())
    assert "noise split: the robot/camera noise split cannot be identified from pose pairs alone" in flat
    assert "noise model: estimated split, by leave-one-out prediction" in flat
    out = runner.invoke(app, ["solve", str(MOVEIT), "--setup", "eye-to-hand", "--json"], env=ENV)
    assert json.loads(out.stdout)["noise"]["split"] == data["noise"]["split"]


def _heteroscedastic_camera(n=30, seed=0):
    """Stations whose camera noise differs 6x between stations, with each station's covariance known."""
    rng = np.random.default_rng(seed)
    s = random_stations(n, "eye-in-hand", noise=NoiseModel(1e-3, 5e-4, 1e-9, 1e-9), rng=seed)
    scale = np.where(np.arange(n) % 2 == 0, 1.0, 6.0)
    c = np.stack([perturb(s.target2cam[i:i + 1], 3e-4 * k, 1e-4 * k, rng)[0] for i, k in enumerate(scale)])
    covariance = np.zeros((n, 6, 6))
    covariance[:, :3, :3] = np.eye(3) * ((3e-4 * scale) ** 2 / 3)[:, None, None]
    covariance[:, 3:, 3:] = np.eye(3) * ((1e-4 * scale) ** 2 / 3)[:, None, None]
    # 24 features at 0.3 px RMS: J^T J / K = rms^2 / (2K - 6) covariance^-1 (PoseNoise.from_poses)
    return s, c, PoseNoise(covariance, 0.3**2 / 42 * np.linalg.inv(covariance), np.full(n, 0.3))


def test_measured_camera_noise_leaves_only_the_robot_to_estimate():
    s, c, pose_noise = _heteroscedastic_camera()
    result = hecal.calibrate(s.gripper2base, c, pose_noise=pose_noise)
    data = result.to_dict()
    assert data["noise_choice"]["by"] == "leave-one-out prediction, reprojection px"
    assert data["noise_choice"]["chosen"] == "camera measured, robot estimated"  # it predicts best here
    assert data["noise"]["camera_measured"] is True and data["noise"]["split_identified"] is True
    assert "split" not in data["noise"]
    # the camera part is the RMS of the measured covariances; the robot part (1 mrad, 0.5 mm) is estimated
    expected = np.sqrt(np.mean((3e-4 * np.where(np.arange(30) % 2 == 0, 1.0, 6.0)) ** 2))
    assert result.noise.camera_rotation_rad == pytest.approx(expected, rel=1e-9)
    assert 0.8e-3 < result.noise.robot_rotation_rad < 1.2e-3
    assert 0.4e-3 < result.noise.robot_translation_m < 0.6e-3
    # without the covariances the same stations get the pose-pair statement instead
    assert "cannot be identified" in hecal.calibrate(s.gripper2base, c).to_dict()["noise"]["split"]
    with pytest.raises(hecal.BadInputError, match="pose_noise holds 6 stations"):
        hecal.calibrate(s.gripper2base, c, pose_noise=pose_noise.subset(range(6)))


def test_on_the_charuco_images_the_default_predicts_held_out_frames_better_than_opencv():

    from hecal.calibration.verify import cross_validate
    from hecal.jobs.images import measure_frames
    from hecal.vision.intrinsics import load_intrinsics
    from hecal.vision.pose import QualityThresholds
    from hecal.vision.targets import load_target

    rosi = DATA / "rosi-charuco-eye-to-hand"
    names, poses = rosi_robot_poses()
    target = load_target({"type": "charuco", "columns": 5, "rows": 7, "square_size_m": 0.036195,
                          "marker_size_m": 0.018256, "dictionary": "DICT_6X6_250"})
    frames, camera = measure_frames(rosi / "images", names, target, load_intrinsics(rosi / "cal_data.yaml"),
                                    QualityThresholds())
    g, c = np.stack(poses), np.stack([f.pose.target2cam for f in frames])
    detections = [f.detection for f in frames]
    result = hecal.calibrate(g, c, setup="eye-to-hand", pose_noise=PoseNoise.from_poses([f.pose for f in frames]))
    choice = result.to_dict()["noise_choice"]
    assert choice["by"] == "leave-one-out prediction, reprojection px" and choice["camera_noise_measured"] is True
    # measured (benchmarks/real_data.py): the PnP covariances predict held-out frames at 7.19 px, a split with the
    # rotation noise on the camera side at 6.61 px; the result says the split is chosen, not measured
    assert choice["chosen"] == split_name(0.01)
    assert "chosen, not measured" in result.noise_split
    # leave-one-out, every fold choosing again: 6.62 px against OpenCV's best (Daniilidis) 6.97 px, 7.08 px before
    # the choice
    default = cross_validate(g, c, "eye-to-hand", "ml", detections=detections, camera=camera)
    daniilidis = cross_validate(g, c, "eye-to-hand", "daniilidis", detections=detections, camera=camera)
    assert default.rms_reprojection_px < daniilidis.rms_reprojection_px


def test_a_named_noise_model_is_solved_under_without_a_choice_and_the_checks_use_the_answers():
    from hecal.calibration.verify import verify

    s = random_stations(12, "eye-in-hand", noise=ROBOT_ROTATION, rng=1)
    chosen = hecal.calibrate(s.gripper2base, s.target2cam)
    named = hecal.calibrate(s.gripper2base, s.target2cam, noise_model=split_name(0.99))
    assert named.noise_choice is None and robot_rotation_share(named.noise) > 0.9
    other = hecal.calibrate(s.gripper2base, s.target2cam, noise_model=split_name(0.01))
    assert robot_rotation_share(other.noise) < 0.1
    # a name that is no candidate of these data (the measured camera on pose pairs) is chosen as without one
    fallback = hecal.calibrate(s.gripper2base, s.target2cam, noise_model="camera measured, robot estimated")
    assert fallback.noise_choice.chosen == chosen.noise_choice.chosen
    report = verify(s.gripper2base, s.target2cam, result=chosen, bootstrap=0, against_n=False)
    assert report.noise_model == chosen.noise_choice.chosen == report.to_dict()["noise_model"]
