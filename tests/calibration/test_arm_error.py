"""The arm's kinematic error solved with X and Y (hecal.calibration.arm_error)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hecal.calibration import uncertainty
from hecal.calibration.arm_error import estimate_arm_error
from hecal.calibration.noise_choice import PoseNoise, noise_summary
from hecal.calibration.pipeline import calibrate
from hecal.cell.ur_kinematics import ARM_MODELS
from hecal.errors import BadInputError
from hecal.fakes import cell as sim
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, transform_distance

UR5E = ARM_MODELS["ur5e"]


def _stations(n: int, seed: int = 1):
    """Stations of the simulated cell's arm error: encoder joints, reported flange poses, camera poses
    (0.2 mrad / 0.05 mm camera noise) and the true X."""
    cell = sim.SimulatedCell(seed=seed)
    rng = np.random.default_rng(0)
    joints = cell._view_joints(UR5E, cell.encoder_joints_near(), rng)[1:n + 1]
    reported = np.stack([UR5E.flange(q) for q in joints])
    camera = []
    for q in joints:
        c = cell.target2cam_at(cell.arm_error.true_flange(q))
        camera.append(make_transform(c[:3, :3] @ matrix_from_rotvec(rng.normal(0, 1.2e-4, 3)),
                                     c[:3, 3] + rng.normal(0, 3e-5, 3)))
    return joints, reported, np.stack(camera), cell


def test_the_joint_solve_beats_the_plain_one_and_finds_the_offsets_it_can_see():
    errors = []  # (plain rot, plain trans, joint rot, joint trans) per seed
    for seed in (1, 2, 3):
        joints, reported, camera, cell = _stations(24, seed)
        plain = calibrate(reported, camera)
        solved = calibrate(reported, camera, joints_rad=joints, arm_kinematics=UR5E, arm_error="joint-offsets")
        x_true = cell.truth()[0]
        errors.append([*transform_distance(plain.transform, x_true), *transform_distance(solved.transform, x_true)])
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    # measured over seeds 1-3: plain 0.46 mrad / 0.138 mm, joint solve 0.147 mrad / 0.082 mm; the
    # translation left is mostly the last link's d6 error, which no hand-eye solve can tell from X
    assert rms[2] < rms[0] / 2 and rms[3] < rms[1] / 1.4, rms
    fit = solved.arm_error  # seed 3's
    report = {p.name: p for p in fit.parameters}
    # joint 1's zero turns the base (Y absorbs it), joint 6's turns the flange (X absorbs it)
    assert not report["joint1_offset"].identifiable and not report["joint6_offset"].identifiable
    assert report["joint1_offset"].correlated_with.startswith("Y")
    assert report["joint5_offset"].identifiable
    assert fit.joint_offsets_rad[4] == pytest.approx(cell.arm_error.offsets[4], abs=3 * report["joint5_offset"].std)
    assert fit.residual_after[1] < fit.residual_before[1]
    assert "arm_error" in solved.to_dict()
    # joints 2, 3, 4 are parallel: d2 and d3 are not solved, their share of the sum is d4's
    assert not report["d2"].identifiable and report["d2"].correlated_with.startswith("d4")
    assert report["d4"].identifiable


def test_missing_joints_or_too_few_stations_are_one_line_errors():
    joints, reported, camera, _ = _stations(8)
    with pytest.raises(BadInputError, match="needs the joints of every station"):
        estimate_arm_error(camera, [None] * 8, UR5E, "eye-in-hand", np.eye(4), np.eye(4))
    with pytest.raises(BadInputError, match="at least 6"):
        estimate_arm_error(camera[:4], joints[:4], UR5E, "eye-in-hand", np.eye(4), np.eye(4))


def test_few_stations_leave_one_out_and_more_keep_four_folds():
    from hecal.calibration.arm_error import FOLDS, LEAVE_ONE_OUT_BELOW, folds_for

    assert [folds_for(n) for n in (8, 9)] == [8, 9] and LEAVE_ONE_OUT_BELOW == 10
    assert folds_for(10) == folds_for(30) == FOLDS == 4


def test_auto_says_whether_it_used_the_arm_error():
    joints, reported, camera, _ = _stations(16)
    result = calibrate(reported, camera, joints_rad=joints, arm_kinematics=UR5E, arm_error="auto")
    note = result.arm_error.notes[0]
    assert note.startswith("arm error used" if result.arm_error.used else "arm error not used")
    assert "held-out prediction (4-fold)" in note and note not in result.warnings  # a choice, not a warning
    held = result.arm_error.held_out  # every station predicted once by the folds the choice solved
    assert sorted(sum(held.folds, [])) == list(range(16)) and held.discrepancy.shape == (16, 6)


def test_auto_leaves_a_set_too_small_to_cross_validate_alone():
    joints, reported, camera, _ = _stations(7)
    result = calibrate(reported, camera, joints_rad=joints, arm_kinematics=UR5E, arm_error="auto")
    plain = calibrate(reported, camera)
    assert result.arm_error is None and np.array_equal(result.transform, plain.transform)


def _noisy_views(joints, cell, rng):
    """Camera poses whose noise differs from view to view as a PnP pose's does: a depth error
    (along the camera's z) five times the lateral one, and every third view four times as noisy;
    and the ``(N, 6, 6)`` covariances they were drawn from (rotation then translation)."""
    camera, covariance = [], []
    for k, q in enumerate(joints):
        scale = 4.0 if k % 3 == 0 else 1.0
        sigma = scale * np.array([6e-5, 6e-5, 6e-5, 1e-5, 1e-5, 5e-5])
        noise = rng.normal(0, sigma)
        c = cell.target2cam_at(cell.arm_error.true_flange(q))
        camera.append(make_transform(c[:3, :3] @ matrix_from_rotvec(noise[:3]), c[:3, 3] + noise[3:]))
        covariance.append(np.diag(sigma**2))
    return np.stack(camera), np.stack(covariance)


def test_measured_camera_covariances_weight_the_joint_solve_and_its_noise_is_what_is_left(monkeypatch):
    errors = []  # (isotropic rot, trans, weighted rot, trans) per seed
    for seed in (1, 2, 3):
        joints, reported, _, cell = _stations(24, seed)
        camera, covariance = _noisy_views(joints, cell, np.random.default_rng(seed))
        pose_noise = PoseNoise(covariance, np.linalg.inv(covariance), np.full(len(camera), 0.05))
        kwargs = {"joints_rad": joints, "arm_kinematics": UR5E, "arm_error": "joint-offsets"}
        isotropic = calibrate(reported, camera, **kwargs)
        weighted = calibrate(reported, camera, pose_noise=pose_noise, **kwargs)
        identifiable = cell.arm_error.last_link_error() @ cell.truth()[0]
        errors.append([*transform_distance(isotropic.transform, identifiable),
                       *transform_distance(weighted.transform, identifiable)])
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    # measured over seeds 1-3: isotropic 0.297 mrad / 0.176 mm, weighted 0.096 mrad / 0.171 mm (these
    # random stations leave the translation to the arm's correlated lengths, not to the camera)
    assert rms[2] < 0.5 * rms[0] and rms[3] < 1.05 * rms[1], rms
    # the result carries the noise left after the correction (the stations' flanges are exact
    # here), not the 0.5 mm the uncorrected kinematic error put in the plain solve's
    assert weighted.camera_noise_measured and weighted.noise_split is None
    data = weighted.to_dict()
    lines = noise_summary(data["noise"], data.get("noise_choice"))
    assert "camera measured, robot estimated" in lines[0] and "after the arm error's correction" in lines[0]
    assert all("before the arm error's correction" in line for line in lines[1:2])
    from hecal.calibration.arm_error import LEAST_ROBOT_NOISE

    # exact flanges here: the noise left is the least an arm is given (the low end of a UR's repeatability)
    assert weighted.noise.robot_translation_m == pytest.approx(LEAST_ROBOT_NOISE[1])
    assert isotropic.noise.robot_translation_m > 3 * weighted.noise.robot_translation_m
    fit = weighted.arm_error
    assert fit.noise is weighted.noise and np.array_equal(fit.covariance[:6, :6], weighted.covariance)
    assert np.all(np.linalg.eigvalsh(weighted.covariance) > 0)
    # the parameters' share of X's covariance: positive semi-definite, and most of it here (the random
    # stations leave a2, a3 and d4 correlated with X's translation)
    share = fit.parameter_covariance[:6, :6]
    assert np.linalg.eigvalsh(share).min() > -1e-6 * np.trace(share)
    assert 0.5 * np.trace(weighted.covariance[3:, 3:]) < np.trace(share[3:, 3:]) < np.trace(weighted.covariance[3:, 3:])
    # the bootstrap check resamples the corrected flanges the noise model describes: on the reported
    # ones the kinematic error spreads the resamples past what that model allows
    resampled = []
    bootstrap = uncertainty.bootstrap_covariance
    monkeypatch.setattr(uncertainty, "bootstrap_covariance",
                        lambda g, *args: resampled.append(g) or bootstrap(g, *args))
    assert not uncertainty.result_uncertainty(weighted, reported, camera, bootstrap=40).warnings
    np.testing.assert_array_equal(resampled[0], fit.gripper2base)
    uncertainty.result_uncertainty(dataclasses.replace(weighted, arm_error=None), reported, camera, bootstrap=4)
    np.testing.assert_array_equal(resampled[1], reported)
    with pytest.raises(BadInputError, match="camera_covariance must be 24 finite"):
        estimate_arm_error(camera, joints, UR5E, "eye-in-hand", np.eye(4), np.eye(4),
                           camera_covariance=covariance[:3])


def test_the_effective_parameter_count_is_what_the_loops_pay_for_and_less_where_the_prior_holds():
    from types import SimpleNamespace

    from hecal.calibration.arm_error import _effective_parameters

    rng = np.random.default_rng(4)
    data = rng.normal(size=(36, 25))  # six stations' loops, X, Y and 13 kinematic parameters
    weak, strong = np.eye(25)[12:] * 1e-6, np.eye(25)[12:] * 1e3  # a prior row per kinematic parameter
    assert _effective_parameters(SimpleNamespace(jac=np.vstack([data, weak])), 36) == pytest.approx(25, abs=1e-3)
    held = _effective_parameters(SimpleNamespace(jac=np.vstack([data, strong])), 36)
    assert held == pytest.approx(12, abs=0.01)  # a prior that holds every parameter leaves X and Y's 12
    middle = _effective_parameters(SimpleNamespace(jac=np.vstack([data, np.eye(25)[12:] * 3.0])), 36)
    assert 12.5 < middle < 24.5


def test_a_held_out_station_is_predicted_with_at_least_the_least_robot_noise_an_arm_has():
    from hecal.calibration.arm_error import LEAST_ROBOT_NOISE, predicted_covariance
    from hecal.geometry.noise import NoiseModel

    joints, reported, _, cell = _stations(9, seed=2)
    camera, covariance = _noisy_views(joints, cell, np.random.default_rng(2))
    x0, y0 = cell.truth()
    fit = estimate_arm_error(camera[:8], joints[:8], UR5E, "eye-in-hand", x0, y0, camera_covariance=covariance[:8])

    def at(robot_rotation_rad, robot_translation_m):
        noise = NoiseModel(robot_rotation_rad, robot_translation_m, fit.noise.camera_rotation_rad,
                           fit.noise.camera_translation_m)
        return predicted_covariance(dataclasses.replace(fit, noise=noise), camera[8:], joints[8:], UR5E,
                                    "eye-in-hand", covariance[8:])[0]

    # a fold that puts none of its scatter on the robot predicts as if the arm repeated to half a UR's spec
    np.testing.assert_allclose(at(0.0, 0.0), at(*LEAST_ROBOT_NOISE), rtol=1e-12)
    larger = at(10 * LEAST_ROBOT_NOISE[0], 10 * LEAST_ROBOT_NOISE[1]) - at(0.0, 0.0)
    assert np.linalg.eigvalsh(larger).min() > -1e-18 and np.trace(larger[3:, 3:]) > 0


def test_a_consistent_eight_station_cell_whose_folds_split_the_noise_badly_passes(tmp_path):
    from hecal.jobs.handeye import run_handeye

    # seed 52: one fold of 7 estimates no robot noise at all; its held-out station was 7x off its prediction
    sim.reset_cells()
    run = run_handeye(tmp_path / "s", robot="sim://?setup=eye-in-hand&seed=52", stations=8, dry_run=True, seed=52)
    sim.reset_cells()
    consistency = run.result["verification"]["consistency"]
    assert run.result["verdict"]["word"] == "PASS", run.result["verdict"]["line"]
    assert consistency["ratio"] < 4.0, consistency
    assert not any("held out, its camera pose is" in w for w in run.result.get("warnings", []))  # no station named
