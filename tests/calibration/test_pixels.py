"""The pixel refinement: its analytic sparse Jacobian, and the bounded features per frame."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from scipy.optimize._numdiff import approx_derivative

from hecal.acquisition.session import Session
from hecal.calibration.pipeline import calibrate
from hecal.calibration.pixels import refine_result_on_pixels, spread_features
from hecal.calibration.solvers import reprojection
from hecal.fakes.cell import SimulatedCell, reset_cells
from hecal.fakes.render import project_points
from hecal.fakes.synthetic import random_stations
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, transform_distance
from hecal.jobs import handeye
from hecal.jobs.handeye import run_handeye
from hecal.vision.detect import Detection
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.targets import TargetSpec

K = np.array([[900.0, 0, 640], [0, 900.0, 400], [0, 0, 1]])
DIST = np.array([-0.2, 0.05, 1e-3, -5e-4, 0.01])
BOARD = TargetSpec(type="chessboard", columns=6, rows=5, square_size_m=0.03)
#: The issue's board: 28 x 17 inner corners of 20 mm.
LARGE = TargetSpec(type="chessboard", columns=29, rows=18, square_size_m=0.02)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_analytic_pixel_jacobian_matches_finite_differences(setup):
    sim = random_stations(4, setup=setup, noise=NoiseModel(1e-3, 1e-3, 0, 0), rng=3)
    points = [BOARD.object_points] * 4
    features = reprojection._Features(points, [np.zeros((len(p), 2)) for p in points])
    params = np.random.default_rng(0).normal(scale=0.05, size=12 + 24)

    def unpack(p):
        return (reprojection._oplus(sim.truth, p[:6]), reprojection._oplus(sim.fixed, p[6:12]),
                reprojection._oplus(sim.gripper2base, p[12:].reshape(4, 6)))

    def pixels(p):
        x, y, g = unpack(p)
        return reprojection._project(reprojection._chain(features, g, x, y, setup)[2], K, DIST).ravel()

    numeric = approx_derivative(pixels, params, method="3-point")
    x, y, g = unpack(params)
    _, d_pixel_d_p = reprojection._project(reprojection._chain(features, g, x, y, setup)[2], K, DIST, jacobian=True)
    blocks = reprojection._pixel_jacobian(features, g, x, y, setup, params, d_pixel_d_p, True)
    analytic = np.zeros_like(numeric)
    for i, frame in enumerate(features.frame):
        analytic[2 * i:2 * i + 2, :12] = blocks[i, :, :12]
        analytic[2 * i:2 * i + 2, 12 + 6 * frame:18 + 6 * frame] = blocks[i, :, 12:]
    # 3-point differences of pixels of ~1e3 px/rad: agreement to 1e-5 px per unit is exact
    np.testing.assert_allclose(analytic, numeric, atol=1e-4)


def test_spread_features_keeps_the_board_corners_and_fills_it_evenly():
    points = LARGE.object_points
    kept = spread_features(points, 100)
    assert len(kept) == 100 and len(set(kept.tolist())) == 100
    extremes = {int(np.argmin(points[:, 0] + points[:, 1])), int(np.argmax(points[:, 0] + points[:, 1])),
                int(np.argmin(points[:, 0] - points[:, 1])), int(np.argmax(points[:, 0] - points[:, 1]))}
    assert extremes <= set(kept.tolist())
    # every feature of the board lies within 1.5 squares of a kept one
    gaps = np.linalg.norm(points[:, None, :2] - points[kept][None, :, :2], axis=2).min(axis=1)
    assert gaps.max() < 1.5 * LARGE.square_size_m
    np.testing.assert_array_equal(spread_features(points[:50], 100), np.arange(50))


def _detections(sim, target, size, noise_px, rng):
    out = []
    for target2cam in sim.target2cam_true:
        pixels = project_points(target.object_points, target2cam, K, DIST)
        pixels = pixels + rng.normal(scale=noise_px, size=pixels.shape)
        out.append(Detection(np.arange(target.feature_count), pixels, target.object_points, size))
    return out


def test_bounded_features_per_frame_give_the_answer_of_all_features(monkeypatch):
    sim = random_stations(12, noise=NoiseModel(5e-4, 2e-4, 1e-9, 1e-9), rng=7)
    rng = np.random.default_rng(1)
    detections = _detections(sim, LARGE, (1280, 800), 0.2, rng)
    camera = CameraIntrinsics(K, DIST, (1280, 800))
    c = np.stack([reprojection.predicted_target2cam(sim.gripper2base_true[[i]], sim.truth, sim.fixed,
                                                    sim.setup)[0] for i in range(12)])
    poses_result = calibrate(sim.gripper2base, c, reject_outliers=False)
    sizes = []
    solve = reprojection.refine_on_pixels

    def counting(gripper2base, object_points, *args, **kwargs):
        sizes.append([len(o) for o in object_points])
        return solve(gripper2base, object_points, *args, **kwargs)

    monkeypatch.setattr("hecal.calibration.pixels.refine_on_pixels", counting)
    bounded, _ = refine_result_on_pixels(poses_result, sim.gripper2base, detections, camera, c, max_features=60)
    full, _ = refine_result_on_pixels(poses_result, sim.gripper2base, detections, camera, c, max_features=10_000)
    assert sizes == [[60] * 12, [LARGE.feature_count] * 12]
    # the robot's error dominates: the bounded answer is the full one within the full one's sigma,
    # and as close to the truth
    rotation, translation = transform_distance(bounded.transform, full.transform)
    std = np.sqrt(np.diag(full.covariance))
    assert rotation < np.linalg.norm(std[:3]) and translation < np.linalg.norm(std[3:])
    for answer in (bounded, full):
        rotation, translation = transform_distance(answer.transform, sim.truth)
        assert rotation < 3e-4 and translation < 1e-4


def test_the_sparse_solver_for_large_problems_reaches_the_dense_ones_answer(monkeypatch):
    sim = random_stations(8, setup="eye-to-hand", noise=NoiseModel(5e-4, 2e-4, 1e-9, 1e-9), rng=2)
    detections = _detections(sim, BOARD, (1280, 800), 0.2, np.random.default_rng(3))
    start = calibrate(sim.gripper2base, sim.target2cam_true, setup="eye-to-hand", reject_outliers=False)
    args = (sim.gripper2base, [d.object_points for d in detections], [d.image_points for d in detections], K, DIST,
            "eye-to-hand", start.transform, start.fixed)
    dense = reprojection.refine_on_pixels(*args)
    monkeypatch.setattr(reprojection, "DENSE_JACOBIAN_ENTRIES", 0)
    sparse = reprojection.refine_on_pixels(*args)
    rotation, translation = transform_distance(sparse.transform, dense.transform)
    assert rotation < 2e-5 and translation < 2e-5  # a tenth of the robot noise: LSMR steps are inexact
    assert np.mean(dense.rms_px_after) < 0.8 * np.mean(dense.rms_px_before)  # down to the 0.2 px noise


def test_the_pixel_noise_is_the_detectors_not_the_robots():
    """The frames' own PnP residual gives the pixel noise; the residual predicted from the flange
    poses holds the robot's error too (here 1 mrad / 0.5 mm, ~8x the pixels' 0.1 px)."""
    sim = random_stations(10, noise=NoiseModel(1e-3, 5e-4, 1e-9, 1e-9), rng=4)
    rng = np.random.default_rng(2)
    detections = _detections(sim, BOARD, (1280, 800), 0.1, rng)
    pnp = []
    for d in detections:
        _, rvec, tvec = cv2.solvePnP(d.object_points, d.image_points, K, DIST)
        pnp.append(make_transform(matrix_from_rotvec(rvec.ravel()), tvec.ravel()))
    objects, images = [d.object_points for d in detections], [d.image_points for d in detections]
    _, sigma = reprojection.frame_pixel_noise(objects, images, np.stack(pnp), K, DIST)
    assert 0.085 < sigma < 0.115
    predicted = reprojection.predicted_target2cam(sim.gripper2base, sim.truth, sim.fixed, sim.setup)
    from_robot = np.sqrt(np.mean(reprojection.frame_rms(objects, images, predicted, K, DIST) ** 2) / 2)
    assert from_robot > 4 * sigma


def test_each_frame_is_weighted_by_its_own_pixel_noise(monkeypatch):
    """A steep or far view's corners are several times noisier than a near, head-on one's: each
    frame's own PnP residual gives its noise, and a frame of enormous noise counts for nothing."""
    sim = random_stations(10, noise=NoiseModel(2e-4, 1e-4, 1e-9, 1e-9), rng=5)
    rng = np.random.default_rng(4)
    levels = np.where(np.arange(10) % 2 == 0, 0.05, 0.4)
    detections = [_detections(sim, BOARD, (1280, 800), level, rng)[k] for k, level in enumerate(levels)]
    pnp = []
    for d in detections:
        _, rvec, tvec = cv2.solvePnP(d.object_points, d.image_points, K, DIST)
        pnp.append(make_transform(matrix_from_rotvec(rvec.ravel()), tvec.ravel()))
    objects, images = [d.object_points for d in detections], [d.image_points for d in detections]
    own, pooled = reprojection.frame_pixel_noise(objects, images, np.stack(pnp), K, DIST)
    assert own.shape == (10,) and np.all(np.abs(own / levels - 1) < 0.4), own  # 54 dof a frame: ~10 % each
    assert own.min() < pooled < own.max()

    start = calibrate(sim.gripper2base, np.stack(pnp), reject_outliers=False)
    args = (K, DIST, "eye-in-hand", start.transform, start.fixed)
    ignored = np.full(10, 0.1)
    ignored[3] = 1e6
    weighted = reprojection.refine_on_pixels(sim.gripper2base, objects, images, *args, pixel_sigma=ignored)
    keep = [k for k in range(10) if k != 3]
    without = reprojection.refine_on_pixels(sim.gripper2base[keep], [objects[k] for k in keep],
                                            [images[k] for k in keep], *args, pixel_sigma=0.1)
    rotation, translation = transform_distance(weighted.transform, without.transform)
    assert rotation < 1e-7 and translation < 1e-8

    seen = []
    solve = reprojection.refine_on_pixels

    def recording(*a, pixel_sigma=None, **kwargs):
        seen.append(np.asarray(pixel_sigma))
        return solve(*a, pixel_sigma=pixel_sigma, **kwargs)

    monkeypatch.setattr("hecal.calibration.pixels.refine_on_pixels", recording)
    camera = CameraIntrinsics(K, DIST, (1280, 800))
    refine_result_on_pixels(start, sim.gripper2base, detections, camera, np.stack(pnp))
    assert seen[0].shape == (10,) and seen[0][1::2].min() > 3 * seen[0][::2].max()


def test_a_systematic_arm_error_does_not_turn_the_refined_x_away_from_the_pose_answer(tmp_path, monkeypatch):
    """A dry-run of 48 stations with the simulated arm's kinematic error, solved without the arm
    error: the robot's error is 10x the pixels'. Weighted by that error as if it were pixel noise,
    the refinement turned X 1.6 mrad from the identifiable truth and 1.5 mrad from the pose answer
    (0.12 mrad from the truth then). Measured since: the pose answer 0.06 mrad from the truth (the
    corners refined on the target plane), the refined X 0.12 from it: the robot's unmodelled error
    still moves X, by a tenth of what it did.

    Only the folder's solve without the arm error is asserted on, so the dry-run's own solve (with
    the default arm error, the dearest part of 48 stations) is left out."""
    reset_cells()
    with monkeypatch.context() as patch:
        patch.setattr(handeye, "solve_session", lambda session, method=None: SimpleNamespace(result={}))
        run_handeye(tmp_path / "s", stations=48, dry_run=True, seed=3)
    assert not (tmp_path / "s" / "result.json").exists()  # the acquisition only
    cell = SimulatedCell(seed=3)
    identifiable = cell.arm_error.last_link_error() @ cell.truth()[0]
    with Session.open(tmp_path / "s", readonly=True) as session:
        answer = handeye.session_answer(session, arm_error="none")
    used = answer.used
    refined, _ = refine_result_on_pixels(answer.poses_result, answer.flange[used], [answer.detections[i] for i in used],
                                         answer.camera, answer.pairs.target2cam[used])
    refined = refined.transform
    poses = answer.poses_result.transform
    pose_rotation = transform_distance(poses, identifiable)[0]
    assert pose_rotation < 3e-4
    assert transform_distance(refined, poses)[0] < 3e-4
    assert transform_distance(refined, identifiable)[0] < 3e-4
    # and the refinement, which predicts these held-out frames no better (0.507 px against 0.506 px), is not kept
    assert answer.result.pixel_choice is not None and not answer.result.pixel_choice.used
    assert np.array_equal(answer.result.transform, poses)


def test_the_pixel_refinement_is_kept_only_where_its_held_out_frames_are_predicted_better(tmp_path):
    # poses alone (no joints, so no arm-error fit): the refinement is cross-validated before it is kept
    reset_cells()
    folder = tmp_path / "s"
    run = run_handeye(folder, robot="sim://?seed=3&joints=none", stations=8, dry_run=True, seed=3)
    choice = run.result["pixel_refinement"]
    assert choice["folds"] == 4 and choice["held_out_px_with"] > 0 and choice["held_out_px_without"] > 0
    assert choice["used"] == (choice["held_out_px_with"] < choice["held_out_px_without"])
    assert run.result["method"] == ("ml+pixels" if choice["used"] else "ml")
    assert choice["line"].startswith(f"pixel refinement {'used' if choice['used'] else 'not used'}: held-out")
    with Session.open(folder, readonly=True) as session:
        answer = handeye.session_answer(session)
    kept = answer.result.transform
    refined, _ = refine_result_on_pixels(answer.poses_result, answer.flange[answer.used],
                                         [answer.detections[i] for i in answer.used], answer.camera,
                                         answer.pairs.target2cam[answer.used])
    # the answer is the refined solve or the pose solve it started from, as the choice says
    assert np.allclose(kept, refined.transform if choice["used"] else answer.poses_result.transform, atol=1e-12)
    assert not np.allclose(refined.transform, answer.poses_result.transform, atol=1e-9)
