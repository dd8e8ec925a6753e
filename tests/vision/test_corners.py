"""Corner refinement on the target plane (hecal.vision.corners), against the renderer's truth."""

from __future__ import annotations

import math

import cv2
import numpy as np

from hecal.fakes.render import project_points, render_view
from hecal.geometry.se3 import invert
from hecal.planning.optimiser import arm_views
from hecal.vision.corners import local_homographies, refine_on_target_plane
from hecal.vision.detect import TargetDetector
from hecal.vision.targets import TargetSpec

TARGET = TargetSpec(type="charuco", columns=8, rows=6, square_size_m=0.03, marker_size_m=0.022,
                    dictionary="DICT_5X5_100", origin="center", margin_m=0.01)
CAMERA = np.array([[905.0, 0, 641.3], [0, 904.2, 397.8], [0, 0, 1]])
DIST = np.array([-0.09, 0.06, 0.0003, -0.0002, -0.01])
SIZE = (1280, 800)


def _views(tilt_deg: float, count: int = 8):
    """``target2cam`` of views 0.42 m away tilted about the board's x axis, rolled and aimed apart."""
    rng = np.random.default_rng(5)
    for _ in range(count):
        params = np.array([math.radians(tilt_deg), 0, 0, rng.uniform(-np.pi, np.pi), *rng.uniform(-0.3, 0.3, 2)])
        yield invert(arm_views(params, 0.42))


def _board_errors(points, ids, target2cam) -> tuple[np.ndarray, np.ndarray]:
    """``(K, 2)`` each corner's error mapped onto the board (m, through the local projection Jacobian),
    and ``(K, 2)`` its position on the board (m)."""
    obj = TARGET.object_points[ids]
    truth = project_points(obj, target2cam, CAMERA, DIST)
    step = 1e-5
    jac = np.stack([(project_points(obj + [step, 0, 0], target2cam, CAMERA, DIST) - truth) / step,
                    (project_points(obj + [0, step, 0], target2cam, CAMERA, DIST) - truth) / step], axis=2)
    return np.linalg.solve(jac, (points - truth)[:, :, None])[:, :, 0], obj[:, :2]


def _stretch_and_rms(corners_of, noise_sigma: float) -> tuple[float, float]:
    """The corners' stretch along the tilt (their board-y error per m of board y, a slope fitted over
    six views at 55 degrees) and their RMS error on the board (m), for ``corners_of(frame) -> (points, ids)``."""
    errors, positions = [], []
    for k, target2cam in enumerate(_views(55.0, 6)):
        frame = render_view(TARGET, target2cam, CAMERA, DIST, SIZE, supersample=2, blur_sigma_px=0.7,
                            noise_sigma=noise_sigma, exposure=0.9, background=95, rng=k)
        points, ids = corners_of(frame)
        e, p = _board_errors(points, ids, target2cam)
        errors.append(e)
        positions.append(p)
    errors, positions = np.vstack(errors), np.vstack(positions)
    design = np.column_stack([np.ones(len(positions)), positions[:, 1]])
    stretch = np.linalg.lstsq(design, errors[:, 1], rcond=None)[0][1]
    return float(stretch), float(np.sqrt(np.mean(errors**2)))


def test_steep_views_give_corners_without_a_stretch_and_closer_than_opencvs():
    detector = TargetDetector(TARGET)

    def hecal(frame):
        d = detector.detect(frame)
        return d.image_points, d.ids

    plain = cv2.aruco.CharucoDetector(TARGET.board)

    def opencv(frame):
        corners, ids, _, _ = plain.detectBoard(frame)
        return corners.reshape(-1, 2).astype(float), ids.ravel()

    # Noiseless: cornerSubPix in the image window after the markers' refinement stretched the
    # corners by 1.6e-4 along the tilt (a tilt bias of the pose); on the target plane 2.6e-5.
    stretch, _ = _stretch_and_rms(hecal, 0.0)
    assert abs(stretch) < 6e-5
    # With read noise: 31 um on the board against plain detectBoard's 35 (its markers unrefined).
    _, rms = _stretch_and_rms(hecal, 1.5)
    _, rms_cv = _stretch_and_rms(opencv, 1.5)
    assert rms < 0.92 * rms_cv


def test_local_homographies_recover_an_exact_projective_map():
    true = np.array([[2100.0, 150.0, 600.0], [-80.0, 1500.0, 380.0], [0.4, -0.9, 1.0]])
    obj = TARGET.object_points[:, :2]
    proj = np.column_stack([obj, np.ones(len(obj))]) @ true.T
    image = proj[:, :2] / proj[:, 2:]
    homographies, ok, nearest = local_homographies(obj, image, TARGET.square_size_m)
    assert np.all(nearest > 10) and np.all(np.isfinite(nearest))
    assert ok.all()
    offsets = np.array([[0.004, -0.003, 1.0], [-0.011, 0.007, 1.0]])
    for k in (0, 17, len(obj) - 1):
        got = offsets @ homographies[k].T
        want = np.column_stack([obj[k] + offsets[:, :2], np.ones(2)]) @ true.T
        np.testing.assert_allclose(got[:, :2] / got[:, 2:], want[:, :2] / want[:, 2:], atol=1e-7)


def test_corners_that_fix_no_homography_or_leave_the_frame_keep_their_start():
    frame = render_view(TARGET, next(_views(30.0, 1)), CAMERA, DIST, SIZE)
    d = TargetDetector(TARGET).detect(frame)
    row = np.abs(d.object_points[:, 1] - d.object_points[0, 1]) < 1e-9  # one board row: no homography
    np.testing.assert_array_equal(
        refine_on_target_plane(frame, d.image_points[row], d.object_points[row, :2], 0.03, 0.004),
        d.image_points[row])
    np.testing.assert_array_equal(
        refine_on_target_plane(frame, d.image_points[:3], d.object_points[:3, :2], 0.03, 0.004), d.image_points[:3])
    # the frame cut 2 px left of the leftmost corner: its patch is partly outside, the others move
    edge = int(np.argmin(d.image_points[:, 0]))
    crop_from = int(d.image_points[edge, 0]) - 2
    cropped = np.ascontiguousarray(frame[:, crop_from:])
    points = d.image_points - [crop_from, 0]
    out = refine_on_target_plane(cropped, points, d.object_points[:, :2], 0.03, 0.004)
    assert np.array_equal(out[edge], points[edge])
    assert np.count_nonzero(np.any(out != points, axis=1)) > len(points) // 2


def test_refinement_from_a_rough_start_finds_the_rendered_corners():
    target2cam = next(_views(40.0, 1))
    frame = render_view(TARGET, target2cam, CAMERA, DIST, SIZE, blur_sigma_px=0.7)
    d = TargetDetector(TARGET).detect(frame)
    truth = project_points(d.object_points, target2cam, CAMERA, DIST)
    start = truth + np.random.default_rng(1).normal(0, 0.3, truth.shape)
    out = refine_on_target_plane(frame, start, d.object_points[:, :2], 0.03, 0.004)
    assert np.sqrt(np.mean(np.sum((out - truth) ** 2, axis=1))) < 0.05
