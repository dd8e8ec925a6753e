"""Detection and pose on real images (ROS-Industrial ChArUco set) and on exact synthetic points."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _data import DATA

from hecal.errors import BadInputError, BadInputFileError, TargetNotFoundError
from hecal.fakes.synthetic import random_views
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, rotvec_from_matrix, transform_distance
from hecal.vision.detect import Detection, TargetDetector, as_grey, read_frame
from hecal.vision.intrinsics import load_intrinsics
from hecal.vision.pose import QualityThresholds, check_quality, estimate_pose
from hecal.vision.targets import TargetSpec

ROSI = DATA / "rosi-charuco-eye-to-hand"
ROSI_TARGET = TargetSpec(type="charuco", columns=5, rows=7, square_size_m=0.036195, marker_size_m=0.018256,
                         dictionary="DICT_6X6_250")
#: SOURCE.md's table: image -> (markers, corners, PnP RMS px) from plain OpenCV 5.1.
ROSI_TABLE = {
    0: (17, 24, 0.91), 1: (16, 20, 0.72), 3: (17, 24, 0.50), 4: (15, 20, 0.40), 5: (15, 19, 0.55),
    6: (16, 20, 1.03), 7: (14, 16, 1.03), 8: (17, 24, 0.77), 9: (13, 13, 0.47), 10: (17, 24, 0.96),
    11: (17, 24, 0.51), 13: (17, 24, 0.83), 14: (15, 20, 0.66),
}


@pytest.fixture(scope="module")
def rosi_detections():
    detector = TargetDetector(ROSI_TARGET)
    return {n: detector.detect(read_frame(ROSI / "images" / f"{n}.png")) for n in ROSI_TABLE}


@pytest.fixture(scope="module")
def rosi_camera():
    return load_intrinsics(ROSI / "cal_data.yaml")


def test_every_rosi_image_detects_as_well_as_source_md_says(rosi_detections, rosi_camera):
    """PnP residuals of 0.4-1.0 px on these frames are mostly the lens model's, not the corners'
    (the refinement's window changes them by +-0.02 px, image by image, either way; the hand-eye
    leave-one-out prediction of benchmarks/real_data.py moves by 0.01 px): each image within 0.02 px
    of plain OpenCV's, and their mean within 0.005 px."""
    residuals = []
    for n, (markers, corners, rms) in ROSI_TABLE.items():
        d = rosi_detections[n]
        assert d.markers >= markers, n
        assert len(d) >= corners, n
        pose = estimate_pose(d, rosi_camera.camera_matrix, rosi_camera.dist_coeffs)
        assert pose.rms_px <= rms + 0.02, (n, pose.rms_px)
        residuals.append(pose.rms_px - rms)
        assert check_quality(pose) is None, n
        # the range SOURCE.md reports, 0.31 - 0.85 m
        assert 0.3 < np.linalg.norm(pose.target2cam[:3, 3]) < 0.9
    assert np.mean(residuals) <= 0.005, np.mean(residuals)


def test_detection_ids_and_object_points_agree(rosi_detections):
    for d in rosi_detections.values():
        assert np.all(np.diff(d.ids) > 0)
        np.testing.assert_array_equal(d.object_points, ROSI_TARGET.object_points[d.ids])
        assert d.image_size == (1600, 1200)
        assert 0.0 < d.coverage < 0.2


def _synthetic(target, cam2target, k, dist, noise_px=0.0, rng=0):
    target2cam = invert(cam2target)
    obj = target.object_points
    proj, _ = cv2.projectPoints(obj, rotvec_from_matrix(target2cam[:3, :3]), target2cam[:3, 3], k, dist)
    img = proj.reshape(-1, 2) + np.random.default_rng(rng).normal(scale=noise_px, size=(len(obj), 2))
    return Detection(np.arange(len(obj)), img, obj, (1280, 800)), target2cam


K = np.array([[900.0, 0, 640], [0, 900.0, 400], [0, 0, 1]])
DIST = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
BOARD = TargetSpec(type="charuco", columns=9, rows=6, square_size_m=0.03, marker_size_m=0.022, origin="center")


@pytest.mark.parametrize("dist", [np.zeros(5), DIST], ids=["pinhole", "distorted"])
def test_pose_of_exact_points_is_exact(dist):
    for view in random_views(10, rng=3, distance_m=(0.3, 0.6)):
        det, truth = _synthetic(BOARD, view, K, dist)
        pose = estimate_pose(det, K, dist)
        rot, trans = transform_distance(pose.target2cam, truth)
        # OpenCV's projection with distortion is good to about 1e-6 px, so 0.1 urad / 0.1 um here
        assert rot < 1e-7 and trans < 1e-7
        assert pose.rms_px < 1e-5  # OpenCV projects with distortion to about 1e-6 px


def test_pose_covariance_matches_the_scatter():
    """0.3 px noise: the reported 1-sigma agrees with the pose scatter over 200 trials (chi-square)."""
    view = random_views(1, rng=7, max_tilt_rad=np.radians(30), distance_m=(0.45, 0.45))[0]
    chi2 = []
    for seed in range(200):
        det, truth = _synthetic(BOARD, view, K, DIST, noise_px=0.3, rng=seed)
        pose = estimate_pose(det, K, DIST)
        err_rot = rotvec_from_matrix(truth[:3, :3].T @ pose.target2cam[:3, :3])
        err = np.concatenate([err_rot, pose.target2cam[:3, 3] - truth[:3, 3]])
        chi2.append(err @ np.linalg.solve(pose.covariance, err))
    # mean of a chi-square with 6 dof is 6; 200 trials put the sample mean within about +-1
    assert 4.8 < np.mean(chi2) < 7.4


def test_head_on_small_far_target_is_flagged_ambiguous():
    small = TargetSpec(type="charuco", columns=4, rows=4, square_size_m=0.01, marker_size_m=0.007, origin="center")
    head_on = make_transform(matrix_from_rotvec([0.02, 0.0, 0.0]), [0.0, 0.0, -1.5])
    det, _ = _synthetic(small, head_on, K, np.zeros(5), noise_px=0.3, rng=1)
    pose = estimate_pose(det, K, np.zeros(5))
    assert pose.ambiguity < 2.0
    assert pose.alternative is not None
    assert "ambiguous" in check_quality(pose, QualityThresholds())
    tilted = make_transform(matrix_from_rotvec([0.6, 0.2, 0.0]), [0.0, 0.0, -0.4])
    det, _ = _synthetic(BOARD, tilted, K, np.zeros(5), noise_px=0.3, rng=1)
    assert estimate_pose(det, K, np.zeros(5)).ambiguity > 5.0


def test_quality_thresholds_name_the_reason():
    det, _ = _synthetic(BOARD, random_views(1, rng=2)[0], K, np.zeros(5), noise_px=3.0)
    pose = estimate_pose(det, K, np.zeros(5))
    assert "reprojection RMS" in check_quality(pose, QualityThresholds(max_rms_px=1.0))
    assert "features" in check_quality(pose, QualityThresholds(min_points=100))
    assert "covers" in check_quality(pose, QualityThresholds(max_rms_px=10.0, min_coverage=0.99))


def test_blank_frame_is_target_not_found():
    with pytest.raises(TargetNotFoundError, match="0 feature"):
        TargetDetector(BOARD).detect(np.full((480, 640), 200, np.uint8))


def test_bad_frames_and_cameras_are_clear_errors(tmp_path):
    with pytest.raises(BadInputError, match="dtype"):
        as_grey(np.zeros((10, 10), np.float32))
    with pytest.raises(BadInputError, match="shape"):
        as_grey(np.zeros((10, 10, 2), np.uint8))
    garbage = tmp_path / "x.png"
    garbage.write_bytes(b"not an image")
    with pytest.raises(BadInputFileError, match="not a readable image"):
        read_frame(garbage)
    det, _ = _synthetic(BOARD, random_views(1, rng=2)[0], K, np.zeros(5))
    with pytest.raises(BadInputError, match="3x3"):
        estimate_pose(det, np.eye(2), None)
    with pytest.raises(BadInputError, match="coefficients"):
        estimate_pose(det, K, np.zeros(3))


def test_degenerate_views_are_errors_or_rejections_never_crashes():
    """Nearly collinear features (a board seen edge-on, or only one row of it in view)."""
    row = BOARD.object_points[:8]  # the first row of corners: collinear
    for lift in (0.0, 1e-9, 1e-4):
        obj = row.copy()
        obj[3, 1] += lift
        view = make_transform(matrix_from_rotvec([0.3, 0.1, 0.0]), [0.0, 0.0, 0.45])
        proj, _ = cv2.projectPoints(obj, rotvec_from_matrix(view[:3, :3]), view[:3, 3], K, np.zeros(5))
        det = Detection(np.arange(8), proj.reshape(-1, 2), obj, (1280, 800))
        try:
            pose = estimate_pose(det, K, np.zeros(5))
        except BadInputError as exc:
            assert "solvePnP" in str(exc) or "points" in str(exc)
            continue
        reason = check_quality(pose, QualityThresholds())
        assert reason is not None, lift
