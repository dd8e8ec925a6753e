"""hecal's detection and pose (TargetDetector.detect + estimate_pose) on rendered views of every target type.

The frames come from :func:`hecal.fakes.render.render_view`, exact through OpenCV's lens model, so
the truth is the ``target2cam`` a frame was rendered with and, for each feature, ``project_points``
of its object point. Nothing here is compared with earlier runs of hecal.

Camera: 1280 x 800, fx = fy = 900 px, centre (639.5, 399.5); "distorted" is k1 = -0.25, k2 = 0.08,
p1 = 1e-3, p2 = -5e-4 (strong barrel). Views look at the pattern's centre from 0.35-0.5 m, tilted
10-35 deg, at rolls beyond 90 deg for the targets that look different turned.

Where the bounds come from. For N features spread over a pattern of L x W px with independent
errors sigma px, the in-plane rotation error is ~ sigma / sqrt(sum r^2) = sigma / sqrt(N (L^2 + W^2) / 12)
and the out-of-plane one a few times that (~ 2 Z / L_m); translation ~ Z x those. The 7x5 ChArUco
at 0.4 m spans ~470 x 340 px with N = 24: sigma = 0.1 px gives 0.12 mrad in-plane, ~0.5 mrad
(0.03 deg) out of plane, ~0.1 mm; the bounds below (0.1 deg, 0.5 mm) are 3x and more above
that, and every feature error bound is far (>= 40x) below the feature spacing, so a feature given
the wrong id fails it.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hecal.errors import BadInputError, TargetNotFoundError
from hecal.fakes.render import project_points, render_view
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, transform_distance
from hecal.vision.detect import TargetDetector
from hecal.vision.pose import check_quality, estimate_pose
from hecal.vision.targets import TargetSpec

SIZE = (1280, 800)
K = np.array([[900.0, 0.0, 639.5], [0.0, 900.0, 399.5], [0.0, 0.0, 1.0]])
PINHOLE = np.zeros(5)
DISTORTED = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
LENSES = {"pinhole": PINHOLE, "distorted": DISTORTED}

TARGETS = {
    # 210 x 150 mm pattern, 22 mm markers: 40-57 px markers at 0.35-0.5 m.
    "charuco": TargetSpec(type="charuco", columns=7, rows=5, square_size_m=0.03, marker_size_m=0.022),
    # 9 x 6 squares (one count odd, one even): looks different turned 180 deg.
    "chessboard": TargetSpec(type="chessboard", columns=9, rows=6, square_size_m=0.025, margin_m=0.015),
    "circles": TargetSpec(type="circles", columns=7, rows=5, square_size_m=0.03, circle_diameter_m=0.015,
                          margin_m=0.015),
    # OpenCV's 4 x 11 layout (an odd number of rows: it looks different turned).
    "asymmetric-circles": TargetSpec(type="asymmetric-circles", columns=4, rows=11, square_size_m=0.03,
                                     circle_diameter_m=0.012, margin_m=0.015),
    "aruco-grid": TargetSpec(type="aruco-grid", columns=5, rows=4, marker_size_m=0.032, marker_separation_m=0.008,
                             dictionary="DICT_5X5_100"),
    "apriltag-grid": TargetSpec(type="apriltag-grid", columns=5, rows=4, marker_size_m=0.032,
                                marker_separation_m=0.008),
}
#: (tilt deg, roll deg, azimuth of the tilt axis deg, distance m).
VIEWS = [(12, 20, 30, 0.35), (35, 135, 200, 0.5), (25, -110, 290, 0.42)]
#: A symmetric circle grid is numbered as printed for rolls within 90 deg (hecal.vision.detect's docstring).
UPRIGHT_VIEWS = [(12, 20, 30, 0.35), (35, -55, 200, 0.5), (25, 65, 290, 0.42)]


def view(target: TargetSpec, tilt_deg, roll_deg, azimuth_deg, distance_m, shift_m=(0.0, 0.0)) -> np.ndarray:
    """``target2cam``: the camera ``distance_m`` from the pattern's centre, rolled about its axis by
    ``roll_deg`` (the target's x axis then points ``-roll_deg`` in the image), tilted by ``tilt_deg``
    about an in-plane axis at ``azimuth_deg``; then the target moved by ``shift_m`` in the camera's x, y."""
    centre = make_transform(np.eye(3), -target.object_points.mean(axis=0))
    roll = make_transform(matrix_from_rotvec([0.0, 0.0, np.radians(roll_deg)]), np.zeros(3))
    axis = np.array([np.cos(np.radians(azimuth_deg)), np.sin(np.radians(azimuth_deg)), 0.0])
    tilt = make_transform(matrix_from_rotvec(axis * np.radians(tilt_deg)), np.zeros(3))
    cam2target = tilt @ make_transform(np.eye(3), [0.0, 0.0, -distance_m]) @ roll
    return make_transform(np.eye(3), [*shift_m, 0.0]) @ invert(cam2target) @ centre


def feature_errors(detection, target2cam, dist) -> np.ndarray:
    """Per-feature distance (px) of each detected point from ``project_points`` of the object point
    of its id."""
    truth = project_points(detection.object_points, target2cam, K, dist)
    return np.linalg.norm(detection.image_points - truth, axis=1)


def pose_errors(pose, target2cam) -> tuple[float, float]:
    """Rotation (deg) and translation (mm) error of an estimated pose."""
    rotation, translation = transform_distance(pose.target2cam, target2cam)
    return float(np.degrees(rotation)), float(translation) * 1e3


def check_detection(detection, target: TargetSpec):
    """Ids are unique, sorted, of the target, and carry the target's object points."""
    assert np.all(np.diff(detection.ids) > 0)
    assert detection.ids.min() >= 0 and detection.ids.max() < target.feature_count
    np.testing.assert_array_equal(detection.object_points, target.object_points[detection.ids])
    assert detection.image_size == SIZE


def circle_bias_px(target: TargetSpec, target2cam, tilt_deg: float) -> float:
    """The perspective bias (px) of a circle's image centroid, bounded for the closest circle.

    A circle of radius r seen at depth Z on a plane tilted by theta images to an ellipse whose
    centre is off the projected circle centre by ~ f r^2 sin(theta) cos(theta) / Z^2 (second order
    in r / Z; zero when the plane faces the camera). findCirclesGrid finds the centroids.
    """
    depth = (target.object_points @ target2cam[:3, :3].T + target2cam[:3, 3])[:, 2].min()
    r, theta = target.circle_diameter_m / 2, np.radians(tilt_deg)
    return float(K[0, 0] * r * r * np.sin(theta) * np.cos(theta) / depth**2)


def view_through_pixel(target, tilt_deg, roll_deg, azimuth_deg, distance_m, pixel, dist) -> np.ndarray:
    """:func:`view` with the pattern's centre moved onto the ray of image pixel ``pixel`` (u, v)."""
    ray = cv2.undistortPoints(np.array([[pixel]], float), K, dist).ravel()
    return view(target, tilt_deg, roll_deg, azimuth_deg, distance_m, shift_m=tuple(ray * distance_m))


# ------------------------------------------------------------------------------ every target type
#: Per target: (median px, max px) of the features against project_points, (deg, mm) of the pose.
#: Measured (max over both lenses, 3 views) in the comments.
BOUNDS = {
    # cornerSubPix on antialiased saddles: median 0.04, max 0.08 px; 0.023 deg, 0.07 mm.
    "charuco": ((0.1, 0.3), (0.1, 0.5)),
    # findChessboardCornersSB with CALIB_CB_ACCURACY: median 0.015, max 0.05 px; 0.010 deg, 0.02 mm.
    "chessboard": ((0.1, 0.3), (0.1, 0.5)),
    # Circle centroids carry the perspective bias (circle_bias_px, up to 0.14 px here): the feature
    # bound is per view, 0.05 + 1.5 x that bias (measured: median 0.10, max 0.16 px). The bias is
    # smooth over the pattern, so the pose takes little of it: 0.013 deg, 0.12 mm.
    "circles": ((None, None), (0.1, 0.5)),
    "asymmetric-circles": ((None, None), (0.1, 0.5)),
    # Marker corners: cornerSubPix is biased on a convex (L) corner, by an amount that depends on
    # the edges' angle to the pixel grid: ~0.05 px inwards at 0 and 45 deg, up to ~0.35 px (mostly
    # along an edge) at 20-30 deg, the same on a square drawn by 16x-supersampled cv2.fillPoly, so
    # it is the refinement's, not the renderer's (median 0.27, max 0.55 px here). The four corners'
    # biases turn round the marker and cancel in its centre (checked below: median 0.03, max
    # 0.08 px), and so mostly in the pose: 0.052 deg, 0.18 mm.
    "aruco-grid": ((0.35, 0.7), (0.1, 0.5)),
    "apriltag-grid": ((0.35, 0.7), (0.1, 0.5)),
}


@pytest.mark.parametrize("lens", LENSES)
@pytest.mark.parametrize("name", TARGETS)
def test_every_target_type_gives_its_true_pose_and_correctly_numbered_features(name, lens):
    target, dist = TARGETS[name], LENSES[lens]
    (median_px, max_px), (max_deg, max_mm) = BOUNDS[name]
    detector = TargetDetector(target)
    views = UPRIGHT_VIEWS if name == "circles" else VIEWS
    for tilt, roll, azimuth, distance in views:
        target2cam = view(target, tilt, roll, azimuth, distance)
        detection = detector.detect(render_view(target, target2cam, K, dist, SIZE))
        check_detection(detection, target)
        assert len(detection) == target.feature_count, (name, roll)
        errors = feature_errors(detection, target2cam, dist)
        if target.type in ("circles", "asymmetric-circles"):
            bias = circle_bias_px(target, target2cam, tilt)
            assert errors.max() < 0.05 + 1.5 * bias, (roll, errors.max(), bias)
            assert np.median(errors) > 0.5 * bias  # the bias is real: this is why the bound is looser
        else:
            assert np.median(errors) < median_px and errors.max() < max_px, (roll, np.median(errors), errors.max())
        if target.type in ("aruco-grid", "apriltag-grid"):
            truth = project_points(detection.object_points, target2cam, K, dist).reshape(-1, 4, 2)
            centres = np.linalg.norm(detection.image_points.reshape(-1, 4, 2).mean(axis=1) - truth.mean(axis=1), axis=1)
            assert np.median(centres) < 0.06 and centres.max() < 0.15  # the corner bias cancels here
        pose = estimate_pose(detection, K, dist)
        rotation_deg, translation_mm = pose_errors(pose, target2cam)
        assert rotation_deg < max_deg and translation_mm < max_mm, (roll, rotation_deg, translation_mm)
        assert check_quality(pose) is None
        # The reprojection RMS is the features' error less what a pose absorbs: the circles' smooth
        # bias almost all (measured 0.02 px), the grids' corner bias not (measured 0.34 px).
        assert pose.rms_px < (max_px or 0.1), pose.rms_px


def test_symmetric_patterns_are_numbered_as_printed_within_90_degrees_of_roll():
    """A circle grid and an 8x6 chessboard look the same turned 180 deg: upright (roll within 90
    deg) they give the pose of the print; turned past 90 deg, that pose turned 180 deg about the
    normal through the pattern's centre (what OpenCV's numbering gave upright before)."""
    even = TargetSpec(type="chessboard", columns=8, rows=6, square_size_m=0.025, margin_m=0.015)
    for target, rolls in ((TARGETS["circles"], (0, -60, 150, -130)), (even, (-60, 150))):
        detector = TargetDetector(target)
        centre = target.object_points.mean(axis=0)
        turn = (make_transform(np.eye(3), centre) @ make_transform(matrix_from_rotvec([0, 0, np.pi]), np.zeros(3))
                @ make_transform(np.eye(3), -centre))
        for roll in rolls:
            expected = np.eye(4) if abs(roll) < 90 else turn
            target2cam = view(target, 25, roll, 290, 0.42)
            pose = estimate_pose(detector.detect(render_view(target, target2cam, K, DISTORTED, SIZE)), K, DISTORTED)
            rotation_deg, translation_mm = pose_errors(pose, target2cam @ expected)
            assert rotation_deg < 0.1 and translation_mm < 0.5, (target.type, roll, rotation_deg, translation_mm)


def test_circle_grids_found_without_clustering_are_not_numbered_mirrored(monkeypatch):
    """findCirclesGrid without CALIB_CB_CLUSTERING (hecal's fallback) numbers about half the views of
    a symmetric grid mirrored (16 of 30 random views), a numbering no pose can fit; hecal turns it
    back. Here the clustering search is made to fail, so every frame takes the fallback."""
    real = cv2.findCirclesGrid

    def without_clustering(image, size, flags=0, **kwargs):
        return (False, None) if flags & cv2.CALIB_CB_CLUSTERING else real(image, size, flags=flags, **kwargs)

    monkeypatch.setattr(cv2, "findCirclesGrid", without_clustering)
    target = TARGETS["circles"]
    detector = TargetDetector(target)
    centre = target.object_points.mean(axis=0)
    turn = (make_transform(np.eye(3), centre) @ make_transform(matrix_from_rotvec([0, 0, np.pi]), np.zeros(3))
            @ make_transform(np.eye(3), -centre))
    mirrored = 0
    for roll in (-170, -120, -75, -30, 15, 60, 105, 160):
        target2cam = view(target, 25, roll, 290 + roll, 0.42)
        frame = render_view(target, target2cam, K, DISTORTED, SIZE)
        _, centres = real(frame, (target.columns, target.rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID)
        mirrored += detector._mirrored(centres.reshape(-1, 2))
        pose = estimate_pose(detector.detect(frame), K, DISTORTED)
        expected = target2cam if abs(roll) < 90 else target2cam @ turn
        rotation_deg, translation_mm = pose_errors(pose, expected)
        assert rotation_deg < 0.1 and translation_mm < 0.5, (roll, rotation_deg, translation_mm)
    assert mirrored >= 2  # the fallback really did number some of these mirrored


# ------------------------------------------------------------------------------ noise and blur
CONDITIONS = {"clean": {}, "noise 5": {"noise_sigma": 5.0}, "noise 15": {"noise_sigma": 15.0},
              "blur 1": {"blur_sigma_px": 1.0}, "blur 2": {"blur_sigma_px": 2.0}}


@pytest.mark.parametrize("name", TARGETS)
def test_noise_and_blur_degrade_gracefully(name):
    """Read noise of 5 and 15 grey levels (the paper is 255, the ink 0) and a Gaussian lens blur of 1
    and 2 px, on two views (distorted lens; one for the chessboard, whose exhaustive search takes
    0.4 s a frame): every feature is still found and numbered right, the errors grow with the
    noise and stay bounded.

    Measured (feature error median / max px; reprojection RMS px), clean -> noise 15 -> blur 2:
    charuco 0.042/0.07, 0.039 -> 0.066/0.18, 0.070 -> 0.013/0.07, 0.018 (saddles stay put under a
    symmetric blur, and the blur smooths the antialiasing's error away); chessboard 0.020/0.04,
    0.018 -> 0.043/0.11, 0.044 -> 0.025/0.04, 0.020; circles 0.104/0.14, 0.014 -> 0.106/0.14,
    0.018 -> 0.105/0.13, 0.007 (the perspective bias dominates the errors, the pose absorbs it);
    asymmetric 0.067/0.10, 0.017 -> 0.066/0.11, 0.021 -> 0.069/0.09, 0.008; marker grids
    0.28/0.48, 0.28 -> 0.30/0.62, 0.30 -> 0.46/0.61, 0.45: blur grows the L-corner bias, which
    still cancels in the pose. Worst pose: 0.077 deg (charuco, noise 15), 0.40 mm (grids, blur 2).
    """
    target = TARGETS[name]
    detector = TargetDetector(target)
    views = [UPRIGHT_VIEWS[0], UPRIGHT_VIEWS[2]] if name == "circles" else [VIEWS[0], VIEWS[2]]
    views = views[1:] if name == "chessboard" else views
    (median_px, max_px), (max_deg, max_mm) = BOUNDS[name]
    if median_px is None:  # circles: the clean bias, up to 0.14 px here, plus room for the noise
        median_px, max_px = 0.2, 0.25
    residual = {}
    for condition, options in CONDITIONS.items():
        errors, rms_px = [], []
        for k, v in enumerate(views):
            target2cam = view(target, *v)
            frame = render_view(target, target2cam, K, DISTORTED, SIZE, rng=k, **options)
            detection = detector.detect(frame)
            check_detection(detection, target)
            assert len(detection) == target.feature_count, condition
            errors.append(feature_errors(detection, target2cam, DISTORTED))
            pose = estimate_pose(detection, K, DISTORTED)
            rotation_deg, translation_mm = pose_errors(pose, target2cam)
            assert rotation_deg < max_deg and translation_mm < max_mm, (condition, rotation_deg, translation_mm)
            assert check_quality(pose) is None, condition
            rms_px.append(pose.rms_px)
        errors = np.concatenate(errors)
        residual[condition] = float(np.mean(rms_px))
        # Noise of 15 grey levels adds ~0.02-0.03 px to a corner's error; blur 2 up to doubles a
        # marker corner's bias: at most 1.5x the clean bounds (2x median for the grids under blur 2).
        grow = 2.0 if condition == "blur 2" and target.type in ("aruco-grid", "apriltag-grid") else 1.5
        assert np.median(errors) < median_px * grow and errors.max() < max_px * 1.5, (condition, errors.max())
    # The noise shows in the reprojection RMS (for the circles it is hidden in the errors against
    # project_points by the bias), by a few hundredths of a pixel (measured: +0.004 to +0.031 px).
    assert residual["clean"] < residual["noise 5"] < residual["noise 15"] < residual["clean"] + 0.05, residual


def test_a_dark_chessboard_frame_is_still_found_and_numbered_right():
    """White paper at 15 grey levels (exposure 0.06): findChessboardCornersSB finds the board only
    with CALIB_CB_NORMALIZE_IMAGE, which hecal keeps as the fallback (measured: median 0.04, max
    0.11 px)."""
    target = TARGETS["chessboard"]
    target2cam = view(target, *VIEWS[2])
    frame = render_view(target, target2cam, K, DISTORTED, SIZE, exposure=0.06, noise_sigma=1.0, rng=0)
    assert not cv2.findChessboardCornersSB(frame, (8, 5), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)[0]
    detection = TargetDetector(target).detect(frame)
    check_detection(detection, target)
    assert len(detection) == target.feature_count
    errors = feature_errors(detection, target2cam, DISTORTED)
    assert np.median(errors) < 0.1 and errors.max() < 0.3
    assert pose_errors(estimate_pose(detection, K, DISTORTED), target2cam)[0] < 0.1


def test_blur_that_erases_marker_bits_loses_markers_but_what_is_found_is_right():
    """At 0.5 m and 35 deg the 22 mm markers' cells are ~4 px: a 2 px blur erases some (plain OpenCV
    loses 6 of 17 markers too). The board is still found, with fewer corners, each the right one."""
    target = TARGETS["charuco"]
    target2cam = view(target, *VIEWS[1])
    frame = render_view(target, target2cam, K, DISTORTED, SIZE, blur_sigma_px=2.0)
    detection = TargetDetector(target).detect(frame)
    check_detection(detection, target)
    assert 6 <= len(detection) < target.feature_count
    assert feature_errors(detection, target2cam, DISTORTED).max() < 0.3


# ------------------------------------------------------------------------------ ambiguity
SMALL = TargetSpec(type="charuco", columns=4, rows=4, square_size_m=0.025, marker_size_m=0.019,
                   dictionary="DICT_4X4_50")


def test_head_on_small_far_charuco_is_flagged_ambiguous_and_a_tilted_one_is_not():
    """A 100 mm board 1.3 m away (~70 px), 4 deg from head-on: with the corners the detector gave
    before session 6, IPPE's flipped solution fitted the pixels about as well (ratio 1.02-1.08) and
    was often the one chosen (3-10 deg off), and was flagged. With the corners refined on the target
    plane, LM takes the flip to the first solution (one minimum, 0.3-0.8 deg off): the pose is then
    not ambiguous, and its covariance says how loosely the tilt is held (0.6-1.7 deg). Either way a
    loose tilt is never passed off as a firm one. The same board 0.8 m away tilted 35 deg: the flip
    fits 8-19x worse. (The flag itself: test_detect_pose's head-on test, on noisy points.)"""
    detector = TargetDetector(SMALL)
    for seed in range(4):
        for tilt, distance, ambiguous in ((4, 1.3, True), (35, 0.8, False)):
            target2cam = view(SMALL, tilt, 30 + 40 * seed, 50 * seed, distance)
            frame = render_view(SMALL, target2cam, K, DISTORTED, SIZE, noise_sigma=2.0, rng=seed)
            pose = estimate_pose(detector.detect(frame), K, DISTORTED)
            reason = check_quality(pose)
            if ambiguous and pose.alternative is None:  # one minimum: its covariance owns up to the tilt
                assert np.isinf(pose.ambiguity)
                tilt_sigma_deg = np.degrees(pose.std_rotation_rad[:2])
                assert tilt_sigma_deg.min() > 0.5, (seed, tilt_sigma_deg)
                assert pose_errors(pose, target2cam)[0] < 2 * np.linalg.norm(tilt_sigma_deg)
            elif ambiguous:
                assert pose.ambiguity < 2.0, (seed, pose.ambiguity)
                assert reason is not None and "ambiguous" in reason
            else:
                assert pose.ambiguity > 5.0, (seed, pose.ambiguity)
                assert reason is None
                assert pose_errors(pose, target2cam)[0] < 0.5
                assert np.degrees(pose.std_rotation_rad[:2]).max() < 0.2


# ------------------------------------------------------------------------------ partial views
@pytest.mark.parametrize("lens", LENSES)
@pytest.mark.parametrize("name", ["charuco", "apriltag-grid"])
def test_half_out_of_the_image_still_detects_fewer_correctly_numbered_features(name, lens):
    """The pattern's centre 60 px inside the image's right, top, left and bottom edge: 17-21 of the
    24 ChArUco corners (52-65 of the 80 marker corners) are in the frame, and hecal finds 10-14
    (40-56) of them, each with the right id; markers cut by the border are lost with their corners."""
    target, dist = TARGETS[name], LENSES[lens]
    (median_px, max_px), _ = BOUNDS[name]
    detector = TargetDetector(target)
    for v, pixel in (((20, 30, 60, 0.42), (1220.0, 400.0)), ((20, 160, 60, 0.42), (640.0, 60.0)),
                     ((20, -70, 60, 0.42), (60.0, 500.0)), ((25, 100, 240, 0.4), (700.0, 740.0))):
        target2cam = view_through_pixel(target, *v, pixel, dist)
        projected = project_points(target.object_points, target2cam, K, dist)
        in_frame = np.flatnonzero(np.all((projected >= 0) & (projected <= np.array(SIZE) - 1), axis=1))
        assert len(in_frame) < 0.9 * target.feature_count  # the view really is cut
        detection = detector.detect(render_view(target, target2cam, K, dist, SIZE))
        check_detection(detection, target)
        assert set(detection.ids) <= set(in_frame), pixel
        assert 6 <= len(detection) and 0.4 * len(in_frame) <= len(detection) <= 0.75 * target.feature_count
        errors = feature_errors(detection, target2cam, dist)
        assert np.median(errors) < median_px and errors.max() < max_px, (pixel, errors.max())
        pose = estimate_pose(detection, K, dist)
        # Half the span (the errors ~2x) and, for the grids, a corner bias that cancels less across
        # half a board: 4x the full-view bounds (measured: <= 0.19 deg, 0.75 mm).
        rotation_deg, translation_mm = pose_errors(pose, target2cam)
        assert rotation_deg < 0.4 and translation_mm < 2.0, (pixel, rotation_deg, translation_mm)
        assert check_quality(pose) is None


# ------------------------------------------------------------------------------ large frames
K_HD = np.array([[1350.0, 0.0, 959.5], [0.0, 1350.0, 539.5], [0.0, 0.0, 1.0]])
SIZE_HD = (1920, 1080)


def test_1920_frames_find_what_plain_opencv_finds_and_as_accurately():
    """1920 x 1080 frames (f = 1350 px) are searched on a half-size copy (one threshold window first,
    three when a marker is missing, the full frame when markers are small). A whole board at
    0.45 m, one cut by the image border, and one 1.1 m away (27 px markers, under the 5 % perimeter
    hecal once required of the full-frame search, which then found nothing): hecal finds at least
    plain CharucoDetector's corners, as accurately (measured medians: 0.037/0.036, 0.041/0.038,
    0.034/0.040 px; the two refine the same corners with cornerSubPix, whose 0.1 px stopping step
    lets different starting points end a few thousandths of a pixel apart)."""
    target = TARGETS["charuco"]
    detector, plain = TargetDetector(target), cv2.aruco.CharucoDetector(target.board)
    whole = view(target, 25, 40, 120, 0.45)
    cut = make_transform(np.eye(3), [0.33, 0.0, 0.0]) @ whole
    far = view(target, 20, -150, 250, 1.1)
    for target2cam in (whole, cut, far):
        frame = render_view(target, target2cam, K_HD, DISTORTED, SIZE_HD)
        detection = detector.detect(frame)
        corners, ids, _, _ = plain.detectBoard(frame)
        assert len(detection) >= len(ids) >= 6
        truth = project_points(detection.object_points, target2cam, K_HD, DISTORTED)
        ours = np.linalg.norm(detection.image_points - truth, axis=1)
        theirs = np.linalg.norm(corners.reshape(-1, 2) - project_points(target.object_points[ids.ravel()], target2cam,
                                                                          K_HD, DISTORTED), axis=1)
        assert np.median(ours) <= np.median(theirs) + 0.01 and ours.max() < 0.2, (np.median(ours), np.median(theirs))
        # The out-of-plane rotation error grows with the distance, the depth error with its square.
        depth = float(np.linalg.norm(target2cam[:3, 3])) / 0.4
        rotation_deg, translation_mm = pose_errors(estimate_pose(detection, K_HD, DISTORTED), target2cam)
        assert rotation_deg < 0.1 * depth and translation_mm < 0.5 * depth**2, (depth, rotation_deg, translation_mm)


# ------------------------------------------------------------------------------ nothing to find
@pytest.mark.parametrize("name", TARGETS)
def test_no_target_is_target_not_found_saying_what_to_check(name):
    target = TARGETS[name]
    detector = TargetDetector(target)
    rng = np.random.default_rng(0)
    blank = np.clip(128 + rng.normal(scale=3.0, size=(SIZE[1], SIZE[0])), 0, 255).astype(np.uint8)
    other = TARGETS["circles" if target.is_aruco else "apriltag-grid"]
    wrong = render_view(other, view(other, *VIEWS[0]), K, DISTORTED, SIZE)
    for frame in (blank, wrong):
        with pytest.raises(TargetNotFoundError) as error:
            detector.detect(frame)
        message = str(error.value)
        assert target.describe() in message
        assert "check that the target is in view, in focus and well lit, and that the spec matches it" in message
        assert "\n" not in message


@pytest.mark.parametrize("lens", LENSES)
@pytest.mark.parametrize("name", ["chessboard", "charuco"])
def test_fast_corners_are_as_true_as_the_bounds_of_accurate_ones(name, lens, monkeypatch):
    """``corners="fast"``: the chessboard's coarse find is the classic finder (the sector-based one
    is not called), then ``cornerSubPix`` at full size; the ChArUco markers are not refined."""
    target, dist = TARGETS[name], LENSES[lens]
    (median_px, max_px), (max_deg, max_mm) = BOUNDS[name]
    detector = TargetDetector(target, corners="fast")
    if name == "chessboard":
        monkeypatch.setattr(cv2, "findChessboardCornersSB", lambda *a, **k: pytest.fail("accurate path used"))
    for tilt, roll, azimuth, distance in VIEWS:
        target2cam = view(target, tilt, roll, azimuth, distance)
        detection = detector.detect(render_view(target, target2cam, K, dist, SIZE))
        check_detection(detection, target)
        assert len(detection) == target.feature_count
        errors = feature_errors(detection, target2cam, dist)
        assert np.median(errors) < median_px and errors.max() < max_px, (roll, np.median(errors), errors.max())
        rotation_deg, translation_mm = pose_errors(estimate_pose(detection, K, dist), target2cam)
        assert rotation_deg < max_deg and translation_mm < max_mm


def test_fast_chessboard_falls_back_to_the_accurate_finder(monkeypatch):
    target = TARGETS["chessboard"]
    target2cam = view(target, *VIEWS[0])
    frame = render_view(target, target2cam, K, DISTORTED, SIZE)
    monkeypatch.setattr(cv2, "findChessboardCorners", lambda *a, **k: (False, None))
    detection = TargetDetector(target, corners="fast").detect(frame)
    assert len(detection) == target.feature_count
    assert np.median(feature_errors(detection, target2cam, DISTORTED)) < 0.1


def test_an_unknown_corner_mode_is_one_line():
    with pytest.raises(BadInputError, match="give one of fast, accurate"):
        TargetDetector(TARGETS["chessboard"], corners="quick")
