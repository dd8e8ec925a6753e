"""Tests of hecal.fakes.render: rendered targets are detected by plain OpenCV where cv2.projectPoints
says their features are.

Expectations come from OpenCV (projectPoints, the detectors, solvePnP) and from geometry computed
here independently of the renderer (projected outlines, their areas and centroids), never from
earlier runs of the renderer. Camera: 1280x800, fx = fy = 900 px (~70 degree field of view), target
centred 0.4 m away, tilted up to 30 degrees; "distorted" is k1 = -0.25, k2 = 0.08, p1 = 1e-3,
p2 = -5e-4, k3 = 0 (strong barrel: the image corners move ~14 % towards the centre).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hecal.errors import BadInputError
from hecal.fakes import render
from hecal.fakes.render import distort_normalized, project_points, ray_grid, render_view, texture_pixels_per_m
from hecal.fakes.synthetic import random_views
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec
from hecal.vision.targets import TargetSpec

SIZE = (1280, 800)
K = np.array([[900.0, 0.0, 639.5], [0.0, 900.0, 399.5], [0.0, 0.0, 1.0]])
PINHOLE = np.zeros(5)
DISTORTED = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
LENSES = {"pinhole": PINHOLE, "distorted": DISTORTED}

CHARUCO = TargetSpec(type="charuco", columns=7, rows=5, square_size_m=0.04, marker_size_m=0.03, margin_m=0.01)
CHESSBOARD = TargetSpec(type="chessboard", columns=9, rows=6, square_size_m=0.03, margin_m=0.02)
CIRCLES = TargetSpec(type="circles", columns=7, rows=5, square_size_m=0.04, circle_diameter_m=0.02, margin_m=0.02)
ASYMMETRIC = TargetSpec(type="asymmetric-circles", columns=4, rows=11, square_size_m=0.04,
                        circle_diameter_m=0.015, margin_m=0.02)
APRILGRID = TargetSpec(type="apriltag-grid", columns=5, rows=4, marker_size_m=0.04, marker_separation_m=0.01,
                       margin_m=0.01)


def centred_views(target: TargetSpec, n: int = 3, rng: int = 3, distance_m: float = 0.4) -> list[np.ndarray]:
    """``target2cam`` of ``random_views`` (tilt <= 30 deg, any roll) looking at the target's centre."""
    centre = make_transform(np.eye(3), -target.object_points.mean(axis=0))
    views = random_views(n, rng=rng, distance_m=(distance_m, distance_m), max_tilt_rad=np.radians(30))
    return [invert(cam2target) @ centre for cam2target in views]


def pose_errors(target2cam, object_points, image_points, dist) -> tuple[float, float]:
    """solvePnP's rotation (deg) and translation (mm) error against the true ``target2cam``."""
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points.reshape(-1, 1, 2), K, dist)
    assert ok
    rotation, _ = cv2.Rodrigues(rvec)
    cos = (np.trace(rotation.T @ target2cam[:3, :3]) - 1) / 2
    translation_mm = np.linalg.norm(tvec.ravel() - target2cam[:3, 3]) * 1e3
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1)))), float(translation_mm)


def best_grid_order(found: np.ndarray, truth: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """A symmetric pattern is found up to its symmetry: of the grid's flips, the one closest to ``truth``."""
    grid = found.reshape(rows, cols, 2)
    candidates = [c.reshape(-1, 2) for c in (grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1])]
    return min(candidates, key=lambda c: np.median(np.linalg.norm(c - truth, axis=1)))


def outline_centroids(target: TargetSpec, target2cam, dist, samples: int = 720) -> np.ndarray:
    """Image area centroids ``(K, 2)`` of the printed circles: each outline projected with
    cv2.projectPoints (perspective and distortion) as a dense polygon. A blob detector finds these,
    not the projections of the circle centres (the perspective bias of circle targets)."""
    angle = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    radius = target.circle_diameter_m / 2
    out = []
    for centre in target.object_points:
        ring = centre + radius * np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
        p = project_points(ring, target2cam, K, dist)
        q = np.roll(p, -1, axis=0)
        cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
        area = cross.sum() / 2
        out.append(((p + q) * cross[:, None]).sum(axis=0) / (6 * area))
    return np.array(out)


# ------------------------------------------------------------------------------ lens model / ray grid
def test_undistorted_rays_round_trip_through_project_points_over_the_whole_image():
    strong = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])
    grid = ray_grid(K, strong, SIZE, 2)
    assert grid.valid is None and grid.max_roundtrip_px < 1e-3
    rays = grid.xy.reshape(-1, 2)[::7].astype(float)  # every 7th ray: all rows and columns
    index = np.arange(len(grid.xy.reshape(-1, 2)))[::7]
    row, col = np.divmod(index, grid.xy.shape[1])
    pixels = np.stack([(col + 0.5) / 2 - 0.5, (row + 0.5) / 2 - 0.5], axis=1)
    points = np.concatenate([rays, np.ones((len(rays), 1))], axis=1)
    projected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, strong)
    error = np.linalg.norm(projected.reshape(-1, 2) - pixels, axis=1)
    assert error.max() < 1e-3
    # The corner pixel really is strongly distorted: its ray is far from the pinhole ray.
    corner_pinhole = (np.array([-0.25, -0.25]) - K[:2, 2]) / 900.0
    assert np.linalg.norm(grid.xy[0, 0] - corner_pinhole) > 0.1


def test_distortion_model_matches_opencv_for_every_coefficient():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.6, 0.6, size=(500, 2))
    dist = np.array([-0.2, 0.05, 1e-3, -2e-3, 0.01, 0.02, -0.01, 0.003, 1e-3, -1e-3, 2e-3, -2e-3])
    points = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), np.eye(3), dist)
    assert np.abs(distort_normalized(xy, dist) - expected.reshape(-1, 2)).max() < 1e-12


def test_tilted_sensor_model_round_trips():
    dist = np.array([-0.2, 0.05, 1e-3, -2e-3, 0.0, 0, 0, 0, 0, 0, 0, 0, 0.01, -0.02])
    small_k = np.array([[300.0, 0, 159.5], [0, 300.0, 99.5], [0, 0, 1]])
    grid = ray_grid(small_k, dist, (320, 200), 1)
    assert grid.valid is None and grid.max_roundtrip_px < 1e-3
    points = np.concatenate([grid.xy.reshape(-1, 2), np.ones((320 * 200, 1))], axis=1)
    projected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), small_k, dist)
    col, row = np.meshgrid(np.arange(320), np.arange(200))
    assert np.abs(projected.reshape(-1, 2) - np.stack([col.ravel(), row.ravel()], axis=1)).max() < 1e-3


def test_pixels_beyond_the_fold_of_the_lens_model_see_the_background():
    # r_d = r (1 - 0.5 r^2) never exceeds 0.544: pixels further than 0.544 f from the centre have no ray.
    fold = np.array([-0.5, 0.0, 0.0, 0.0, 0.0])
    wide_k = np.array([[250.0, 0, 319.5], [0, 250.0, 199.5], [0, 0, 1]])
    grid = ray_grid(wide_k, fold, (640, 400), 1)
    assert grid.valid is not None and grid.max_roundtrip_px < 1e-3
    col, row = np.meshgrid(np.arange(640), np.arange(400))
    radius = np.hypot(col - 319.5, row - 199.5) / 250.0
    assert not grid.valid[radius > 0.56].any() and grid.valid[radius < 0.53].all()
    big = TargetSpec(type="chessboard", columns=12, rows=12, square_size_m=0.05, margin_m=0.05)
    view = make_transform(np.eye(3), -big.object_points.mean(axis=0) + [0, 0, 0.2])
    image = render_view(big, view, wide_k, fold, (640, 400), supersample=1, background=77)
    assert (image[radius > 0.56] == 77).all()
    assert (image[radius < 0.4] != 77).mean() > 0.9  # the target fills the middle


def test_ray_grid_is_cached_and_shared_by_frames(monkeypatch):
    calls = []
    original = render._build_ray_grid
    monkeypatch.setattr(render, "_build_ray_grid", lambda *a: calls.append(a) or original(*a))
    small_k = np.array([[400.0, 0, 199.5], [0, 400.0, 149.5], [0, 0, 1]])
    for target2cam in centred_views(CHARUCO, 3, distance_m=0.6):
        render_view(CHARUCO, target2cam, small_k, DISTORTED, (400, 300))
    assert len(calls) == 1
    assert ray_grid(small_k, DISTORTED, (400, 300)) is ray_grid(small_k.copy(), list(DISTORTED), (400, 300))


@pytest.mark.parametrize("supersample", [1, 2])
def test_texel_is_at_most_half_an_output_pixel_at_the_closest_point(supersample):
    for lens in LENSES.values():
        grid = ray_grid(K, lens, SIZE, supersample)
        for target2cam in centred_views(CHARUCO, 3):
            ppm = texture_pixels_per_m(CHARUCO, target2cam, grid)
            corners = render._target_corners(CHARUCO)
            closest = corners[np.argmin(corners @ target2cam[2, :3] + target2cam[2, 3])]
            step = np.array([closest, closest + [1 / ppm, 0, 0], closest + [0, 1 / ppm, 0]])
            pix = project_points(step, target2cam, K, lens)
            assert np.linalg.norm(pix[1:] - pix[0], axis=1).max() <= 1 / max(supersample, 2)
            assert np.isclose(CHARUCO.square_size_m * ppm, round(CHARUCO.square_size_m * ppm))  # exact edges


# ------------------------------------------------------------------------------ geometry, detector-free
@pytest.mark.parametrize("supersample", [1, 2, 3])
def test_ink_area_equals_projected_area_of_the_black_squares(supersample):
    """Box-filtered coverage: the image's total darkness is the projected area of the black squares
    (outlines projected with cv2.projectPoints, curved by the distortion)."""
    s = CHESSBOARD.square_size_m
    t = np.linspace(0, 1, 200, endpoint=False)[:, None]
    for lens in LENSES.values():
        for target2cam in centred_views(CHESSBOARD, 2, rng=5):
            image = render_view(CHESSBOARD, target2cam, K, lens, SIZE, background=255, supersample=supersample)
            ink = ((255.0 - image) / 255.0).sum()
            area = 0.0
            for j in range(CHESSBOARD.rows):
                for i in range(CHESSBOARD.columns):
                    if (i + j) % 2:
                        continue
                    x0, y0 = (i - 1) * s, (j - 1) * s
                    outline = np.concatenate([[x0, y0] + t * [s, 0], [x0 + s, y0] + t * [0, s],
                                              [x0 + s, y0 + s] - t * [s, 0], [x0, y0 + s] - t * [0, s]])
                    p = project_points(np.c_[outline, np.zeros(len(outline))], target2cam, K, lens)
                    area += 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
            assert abs(ink / area - 1) < 5e-4  # measured: < 1e-4 (a mean edge offset ~0.001 px)


def test_distortion_is_rendered_not_a_homography():
    target2cam = centred_views(CHARUCO, 1)[0]
    image = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(CHARUCO.board).detectBoard(image)
    points = CHARUCO.object_points[ids.ravel()]
    corners = corners.reshape(-1, 2)
    distorted = np.linalg.norm(corners - project_points(points, target2cam, K, DISTORTED), axis=1)
    pinhole = np.linalg.norm(corners - project_points(points, target2cam, K, PINHOLE), axis=1)
    assert np.median(distorted) < 0.1 and pinhole.max() > 5.0


def test_fast_and_general_texel_maps_agree():
    grid = ray_grid(K, DISTORTED, SIZE, 2)
    target2cam = centred_views(CHARUCO, 1)[0]
    ppm = texture_pixels_per_m(CHARUCO, target2cam, grid)
    texture, corner_xy = render._texture(CHARUCO, ppm)
    h = render._texel_homography(target2cam, corner_xy, ppm)
    roi = (slice(100, 700), slice(200, 1800))
    fast = render._remap_map(h, grid, texture.shape, roi)
    forced = render.RayGrid(grid.xy, np.ones(grid.xy.shape[:2], bool), 0, 0, 0, grid.bounds, grid.cos4,
                            grid.image_size, 2)
    general = render._remap_map(h, forced, texture.shape, roi)
    inside = ((general[..., 0] > 0) & (general[..., 0] < texture.shape[1])
              & (general[..., 1] > 0) & (general[..., 1] < texture.shape[0]))
    assert inside.mean() > 0.3
    assert np.abs(fast - general)[inside].max() < 2e-2  # texels: float32 rounding only


def test_region_of_interest_changes_nothing(monkeypatch):
    # The board cut by the image border (shifted 0.15 m sideways): tracing every pixel gives the same bytes.
    target2cam = make_transform(np.eye(3), [0.15, 0.05, 0]) @ centred_views(CHARUCO, 1, rng=8)[0]
    clipped = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE)
    assert (clipped[:, -1] != 128).any() or (clipped[-1] != 128).any() or (clipped[0] != 128).any()
    monkeypatch.setattr(render, "_region_of_interest", lambda h, grid, shape: (slice(0, 800), slice(0, 1280)))
    assert np.array_equal(render_view(CHARUCO, target2cam, K, DISTORTED, SIZE), clipped)


def test_rays_that_hit_the_plane_behind_the_camera_see_the_background():
    """A grazing view: the camera 5 cm off the board plane, the horizon in the image. The rays above
    the horizon meet the plane behind the camera, where a homography would draw a mirrored board."""
    cam2target = make_transform(matrix_from_rotvec([np.radians(-80), 0, 0]), [0.14, -0.25, -0.05])
    target2cam = invert(cam2target)
    image = render_view(CHARUCO, target2cam, K, PINHOLE, SIZE, background=77)
    quad = project_points(render._target_corners(CHARUCO), target2cam, K, PINHOLE)
    mask = np.zeros(image.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(quad).astype(np.int32), 1)
    mask = cv2.dilate(mask, np.ones((5, 5), np.uint8))
    assert (image[mask == 0] == 77).all()
    assert (image[mask == 1] != 77).mean() > 0.8
    h = render._texel_homography(target2cam, np.zeros(2), 1.0)
    rays = ray_grid(K, PINHOLE, SIZE, 2).xy.reshape(-1, 2)
    assert (rays @ h[2, :2] + h[2, 2] < 0).mean() > 0.2  # many rays really do point away from the plane


# ------------------------------------------------------------------------------ detection by plain OpenCV
@pytest.mark.parametrize("lens", LENSES)
def test_charuco_corners_and_pose(lens):
    dist = LENSES[lens]
    detector = cv2.aruco.CharucoDetector(CHARUCO.board)
    errors = []
    for target2cam in centred_views(CHARUCO):
        corners, ids, _, _ = detector.detectBoard(render_view(CHARUCO, target2cam, K, dist, SIZE))
        assert ids is not None and len(ids) == CHARUCO.feature_count
        points = CHARUCO.object_points[ids.ravel()]
        errors.append(np.linalg.norm(corners.reshape(-1, 2) - project_points(points, target2cam, K, dist), axis=1))
        rotation_deg, translation_mm = pose_errors(target2cam, points, corners, dist)
        assert rotation_deg < 0.1 and translation_mm < 0.5  # measured: < 0.04 deg, < 0.07 mm
    errors = np.concatenate(errors)
    assert np.median(errors) < 0.1 and errors.max() < 0.3  # measured: median 0.04, max 0.16 px


@pytest.mark.parametrize("lens", LENSES)
def test_chessboard_corners_and_pose(lens):
    dist = LENSES[lens]
    errors = []
    for target2cam in centred_views(CHESSBOARD):
        pattern = (CHESSBOARD.columns - 1, CHESSBOARD.rows - 1)
        ok, corners = cv2.findChessboardCornersSB(render_view(CHESSBOARD, target2cam, K, dist, SIZE), pattern)
        assert ok
        truth = project_points(CHESSBOARD.object_points, target2cam, K, dist)
        corners = best_grid_order(corners.reshape(-1, 2), truth, pattern[1], pattern[0])
        errors.append(np.linalg.norm(corners - truth, axis=1))
        rotation_deg, translation_mm = pose_errors(target2cam, CHESSBOARD.object_points, corners, dist)
        assert rotation_deg < 0.1 and translation_mm < 0.5  # measured: < 0.02 deg, < 0.04 mm
    errors = np.concatenate(errors)
    assert np.median(errors) < 0.1 and errors.max() < 0.3  # measured: median 0.03, max 0.11 px


@pytest.mark.parametrize("lens", LENSES)
@pytest.mark.parametrize("target", [CIRCLES, ASYMMETRIC], ids=["symmetric", "asymmetric"])
def test_circle_grid_centres_and_pose(target, lens):
    dist = LENSES[lens]
    flag = cv2.CALIB_CB_SYMMETRIC_GRID if target.type == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    to_centroid, to_centre = [], []
    for target2cam in centred_views(target):
        ok, found = cv2.findCirclesGrid(render_view(target, target2cam, K, dist, SIZE),
                                        (target.columns, target.rows), flags=flag)
        assert ok
        centroids = outline_centroids(target, target2cam, dist)
        found = best_grid_order(found.reshape(-1, 2), centroids, target.rows, target.columns)
        to_centroid.append(np.linalg.norm(found - centroids, axis=1))
        to_centre.append(np.linalg.norm(found - project_points(target.object_points, target2cam, K, dist), axis=1))
        rotation_deg, translation_mm = pose_errors(target2cam, target.object_points, found, dist)
        assert rotation_deg < 0.1 and translation_mm < 0.5  # measured: < 0.02 deg, < 0.23 mm
    to_centroid, to_centre = np.concatenate(to_centroid), np.concatenate(to_centre)
    # Blobs sit on the projected outlines' centroids (measured: median 0.015, max 0.04 px); the
    # projected circle centres are off by the perspective bias of circles (up to ~0.4 px here).
    assert np.median(to_centroid) < 0.05 and to_centroid.max() < 0.1
    assert np.median(to_centre) < 0.25 and to_centre.max() > 2 * to_centroid.max()


@pytest.mark.parametrize("lens", LENSES)
def test_apriltag_grid_corners_and_pose(lens):
    dist = LENSES[lens]
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(APRILGRID.aruco_dictionary, parameters)
    corner_errors, centre_errors = [], []
    for target2cam in centred_views(APRILGRID):
        corners, ids, _ = detector.detectMarkers(render_view(APRILGRID, target2cam, K, dist, SIZE))
        assert ids is not None and len(ids) == APRILGRID.columns * APRILGRID.rows
        index = (ids.reshape(-1, 1) * 4 + np.arange(4)).ravel()
        found = np.concatenate(corners).reshape(-1, 2)
        truth = project_points(APRILGRID.object_points[index], target2cam, K, dist)
        corner_errors.append(np.linalg.norm(found - truth, axis=1))
        centre_errors.append(np.linalg.norm(found.reshape(-1, 4, 2).mean(1) - truth.reshape(-1, 4, 2).mean(1), axis=1))
        rotation_deg, translation_mm = pose_errors(target2cam, APRILGRID.object_points[index], found, dist)
        assert rotation_deg < 0.1 and translation_mm < 0.5  # measured: < 0.03 deg, < 0.14 mm
    corner_errors, centre_errors = np.concatenate(corner_errors), np.concatenate(centre_errors)
    # cornerSubPix pulls a marker's convex corners ~0.13 px inwards whatever the supersampling (the
    # detector's bias; measured: median 0.19, max 0.43 px); the marker centres, where that cancels,
    # are on the mark (measured: median 0.03 pinhole, 0.04 distorted).
    assert np.median(corner_errors) < 0.25 and corner_errors.max() < 0.5
    assert np.median(centre_errors) < 0.08 and np.median(centre_errors) < np.median(corner_errors) / 3


# ------------------------------------------------------------------------------ photometry
def test_same_seed_same_bytes_other_seed_other_noise():
    target2cam = centred_views(CHARUCO, 1)[0]
    kwargs = dict(noise_sigma=3.0, shot_noise=True, blur_sigma_px=0.7, vignetting=0.5)
    a = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, rng=11, **kwargs)
    b = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, rng=11, **kwargs)
    c = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, rng=12, **kwargs)
    d = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, rng=np.random.default_rng(11), **kwargs)
    assert a.dtype == np.uint8 and a.shape == (800, 1280)
    assert a.tobytes() == b.tobytes() == d.tobytes()
    assert (a != c).mean() > 0.5 and abs(a.astype(float).mean() - c.astype(float).mean()) < 0.5
    clean = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE)
    assert clean.tobytes() == render_view(CHARUCO, target2cam, K, DISTORTED, SIZE).tobytes()


def test_noise_degrades_charuco_gracefully():
    detector = cv2.aruco.CharucoDetector(CHARUCO.board)
    views = centred_views(CHARUCO, 3)
    median, rms, worst, found = {}, {}, {}, {}
    for sigma in (0.0, 10.0, 25.0):
        errors, count = [], 0
        for k, target2cam in enumerate(views):
            image = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, noise_sigma=sigma, rng=k)
            corners, ids, _, _ = detector.detectBoard(image)
            if ids is None:
                continue
            count += len(ids)
            truth = project_points(CHARUCO.object_points[ids.ravel()], target2cam, K, DISTORTED)
            errors.append(np.linalg.norm(corners.reshape(-1, 2) - truth, axis=1))
        errors = np.concatenate(errors)
        median[sigma], rms[sigma], worst[sigma] = np.median(errors), np.sqrt(np.mean(errors ** 2)), errors.max()
        found[sigma] = count
    # Measured (median / RMS px): 0.044 / 0.057 clean, 0.050 / 0.065 at 10, 0.073 / 0.096 at 25 grey levels.
    assert found[0.0] == found[10.0] == found[25.0] == 3 * CHARUCO.feature_count
    assert median[0.0] < median[10.0] < median[25.0] and median[25.0] > 1.3 * median[0.0]
    assert rms[10.0] < 0.1 and rms[25.0] < 0.2 and worst[25.0] < 0.5


def test_blur_keeps_corners_unbiased_until_markers_are_lost():
    detector = cv2.aruco.CharucoDetector(CHARUCO.board)
    target2cam = centred_views(CHARUCO, 1)[0]
    counts, medians = [], []
    for sigma in (0.0, 1.0, 2.0, 5.0):
        corners, ids, _, _ = detector.detectBoard(
            render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, blur_sigma_px=sigma))
        counts.append(0 if ids is None else len(ids))
        if ids is not None and len(ids):
            truth = project_points(CHARUCO.object_points[ids.ravel()], target2cam, K, DISTORTED)
            medians.append(np.median(np.linalg.norm(corners.reshape(-1, 2) - truth, axis=1)))
    # A symmetric blur moves no corner (measured: median 0.04, 0.01, 0.01 px); at 5 px it hides markers.
    assert counts[:3] == [CHARUCO.feature_count] * 3 and max(medians[:3]) < 0.1
    assert counts[3] < CHARUCO.feature_count


def test_read_and_shot_noise_have_their_stated_sizes():
    far = make_transform(np.eye(3), [5.0, 5.0, 0.5])  # the target out of view: all background
    read = render_view(CHARUCO, far, K, PINHOLE, SIZE, background=128, noise_sigma=3.0, rng=0)
    assert abs(read.std() - 3.0) < 0.05 and abs(read.mean() - 128) < 0.05
    bright = render_view(CHARUCO, far, K, PINHOLE, SIZE, background=200, shot_noise=True, full_well_e=1000, rng=0)
    dim = render_view(CHARUCO, far, K, PINHOLE, SIZE, background=50, shot_noise=True, full_well_e=1000, rng=0)
    # Poisson: variance = level * 255 / full_well (grey levels^2), plus 1/12 of rounding.
    assert abs(bright.std() - np.sqrt(200 * 0.255 + 1 / 12)) < 0.1
    assert abs(dim.std() - np.sqrt(50 * 0.255 + 1 / 12)) < 0.1


def test_background_exposure_and_vignetting():
    target2cam = centred_views(CHARUCO, 1, distance_m=0.8)[0]
    col, row = np.meshgrid(np.arange(1280), np.arange(800))
    scene = ((col + row) % 256).astype(np.uint8)
    image = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, background=scene)
    quad = project_points(render._target_corners(CHARUCO), target2cam, K, DISTORTED)
    outside = np.ones(image.shape, bool)
    lo, hi = np.floor(quad.min(axis=0)).astype(int) - 3, np.ceil(quad.max(axis=0)).astype(int) + 3
    outside[lo[1]:hi[1], lo[0]:hi[0]] = False
    assert np.array_equal(image[outside], scene[outside])
    assert (image[~outside] != scene[~outside]).mean() > 0.5
    # Exposure scales radiance: the white margin at gain 0.5 is 127.5 -> 128; black stays 0.
    half = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, background=0, exposure=0.5)
    assert half.max() == 128 and set(np.unique(half)) <= set(range(129))
    # cos^4 falloff on a uniform background: centre untouched, the corner's ray ~40 degrees off axis.
    far = make_transform(np.eye(3), [5.0, 5.0, 0.5])
    vignetted = render_view(CHARUCO, far, K, PINHOLE, SIZE, background=200, vignetting=1.0)
    corner_ray = np.array([-0.25, -0.25]) - K[:2, 2]
    cos4 = (1 / (1 + (np.hypot(*corner_ray) / 900) ** 2)) ** 2
    assert vignetted[400, 640] == 200 and abs(int(vignetted[0, 0]) - 200 * cos4) <= 1
    bgr = render_view(CHARUCO, target2cam, K, DISTORTED, SIZE, as_bgr=True)
    assert bgr.shape == (800, 1280, 3) and np.array_equal(bgr[..., 1], render_view(CHARUCO, target2cam, K,
                                                                                 DISTORTED, SIZE))


def test_project_points_marks_points_behind_the_camera():
    view = make_transform(np.eye(3), [0, 0, 0.4])
    pixels = project_points([[0, 0, 0], [0, 0, -0.5]], view, K, PINHOLE)
    assert np.allclose(pixels[0], K[:2, 2]) and np.isnan(pixels[1]).all()


# ------------------------------------------------------------------------------ bad input
FRONT = make_transform(np.eye(3), [-0.14, -0.1, 0.4])


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(camera_matrix=np.eye(3)[:2]), "shape"),
        (dict(camera_matrix=np.diag([0.0, 900.0, 1.0])), "positive"),
        (dict(camera_matrix=np.array([[900.0, 0, 640], [0, -900.0, 400], [0, 0, 1]])), "positive"),
        (dict(camera_matrix=np.array([[900.0, 2.0, 640], [0, 900.0, 400], [0, 0, 1]])), "skew"),
        (dict(dist_coeffs=np.zeros(6)), "4, 5, 8, 12 or 14"),
        (dict(dist_coeffs=[np.nan, 0, 0, 0]), "NaN"),
        (dict(image_size=(0, 800)), "positive whole"),
        (dict(image_size=(1280.5, 800)), "positive whole"),
        (dict(image_size=(1280,)), "(width, height)"),
        (dict(target2cam=make_transform(matrix_from_rotvec([np.pi, 0, 0]), [0, 0, -0.4])), "behind the camera"),
        (dict(target2cam=make_transform(matrix_from_rotvec([np.pi, 0, 0]), [0, 0, 0.4])), "printed side"),
        (dict(target2cam=np.eye(4) * 2), "target2cam"),
        (dict(noise_sigma=-1.0), "noise_sigma"),
        (dict(vignetting=1.5), "vignetting"),
        (dict(supersample=0), "supersample"),
        (dict(background=np.zeros((10, 10))), "background image"),
        (dict(target="charuco"), "TargetSpec"),
    ],
)
def test_bad_inputs_raise_bad_input_error(change, message):
    args = dict(target=CHARUCO, target2cam=FRONT, camera_matrix=K, dist_coeffs=PINHOLE, image_size=(320, 200))
    options = {k: change.pop(k) for k in list(change) if k not in args}
    args.update(change)
    with pytest.raises(BadInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        render_view(args.pop("target"), *args.values(), **options)
