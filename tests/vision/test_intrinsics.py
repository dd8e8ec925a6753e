"""hecal.vision.intrinsics: every format loads, scaling follows the pixel-centre convention, bad files
are one-line errors naming the file, and calibration recovers a known camera and says when not
to trust it."""

from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pytest
import yaml
from _data import DATA
from scipy.spatial.transform import Rotation

from hecal.errors import BadInputError, BadInputFileError
from hecal.vision.intrinsics import (
    CameraIntrinsics,
    calibrate_intrinsics,
    depthai_socket,
    detect_format,
    load_intrinsics,
    save_intrinsics,
    trimmed_dist,
)

ROSI = DATA / "rosi-charuco-eye-to-hand"
#: SOURCE.md of the ROS-Industrial ChArUco set: the pinhole camera, no distortion, 1600x1200 PNGs.
ROSI_FX, ROSI_FY, ROSI_CX, ROSI_CY = 1352.02747, 1356.14287, 789.67065, 627.2995

K_1080 = np.array([[1400.0, 0.0, 951.3], [0.0, 1396.0, 547.8], [0.0, 0.0, 1.0]])
D_5 = np.array([-0.12, 0.09, 0.0008, -0.0005, -0.02])
D_8 = np.array([0.31, -0.02, 0.0004, -0.0002, 0.001, 0.65, 0.03, 0.004])


def load_error(path, **kwargs) -> str:
    """The message of the BadInputFileError loading ``path`` raises: one line, naming the file."""
    with pytest.raises(BadInputFileError) as info:
        load_intrinsics(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    return message


def write_storage(path, entries, matrix_rows=None):
    """An OpenCV FileStorage file with ``entries`` in order (arrays become !!opencv-matrix)."""
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        if isinstance(value, np.ndarray):
            storage.write(key, np.ascontiguousarray(value, dtype=np.float64))
        else:
            storage.write(key, value)
    storage.release()
    return path


def opencv_sample_entries(k=K_1080, d=D_5, size=(1920, 1080)):
    """The keys OpenCV's samples/cpp/calibration.cpp saveCameraParams writes, in its order."""
    return {
        "calibration_time": "Mon Jun  2 10:00:00 2025",
        "nframes": 20,
        "image_width": size[0],
        "image_height": size[1],
        "board_width": 9,
        "board_height": 6,
        "square_size": 0.03,
        "flags": 0,
        "camera_matrix": np.asarray(k, dtype=float),
        "distortion_coefficients": np.asarray(d, dtype=float).reshape(-1, 1),
        "avg_reprojection_error": 0.2734,
        "per_view_reprojection_errors": np.array([[0.25], [0.29], [0.27]]),
    }


def ros_camera_info(k=K_1080, d=D_5, size=(1920, 1080), model="plumb_bob"):
    """A camera_info YAML dict as camera_calibration_parsers' writeCalibrationYml lays it out."""
    k = np.asarray(k, dtype=float)
    p = np.hstack([k, np.zeros((3, 1))])
    return {
        "image_width": size[0],
        "image_height": size[1],
        "camera_name": "narrow_stereo",
        "camera_matrix": {"rows": 3, "cols": 3, "data": k.ravel().tolist()},
        "distortion_model": model,
        "distortion_coefficients": {"rows": 1, "cols": len(d), "data": list(map(float, d))},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": p.ravel().tolist()},
    }


def depthai_camera(k, d14, size, to_socket=-1, camera_type=0):
    return {
        "cameraType": camera_type,
        "distortionCoeff": list(map(float, d14)),
        "extrinsics": {
            "rotationMatrix": np.eye(3).tolist() if to_socket >= 0 else [],
            "specTranslation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "toCameraSocket": to_socket,
            "translation": {"x": -7.5 if to_socket >= 0 else 0.0, "y": 0.0, "z": 0.0},
        },
        "height": size[1],
        "intrinsicMatrix": np.asarray(k, dtype=float).tolist(),
        "lensPosition": 0,
        "specHfovDeg": 68.8,
        "width": size[0],
    }


def depthai_calibration():
    """An eepromToJsonFile layout: CAM_A 1920x1080 rational, CAM_B/CAM_C 1280x800 plumb-bob."""
    mono = np.array([[858.99, 0.0, 646.78], [0.0, 859.72, 411.69], [0.0, 0.0, 1.0]])
    return {
        "batchName": "",
        "batchTime": 1700000000,
        "boardConf": "IR-C00M00-00",
        "boardCustom": "",
        "boardName": "DM9098",
        "boardOptions": 0,
        "boardRev": "R3M2E3",
        "cameraData": [
            [0, depthai_camera(K_1080, [*D_8, 0, 0, 0, 0, 0, 0], (1920, 1080))],
            [1, depthai_camera(mono, [-4.8, 14.9, -0.0005, -0.0001, -15.1, *[0] * 9], (1280, 800), 2)],
            [2, depthai_camera(mono, [0.01, -0.02, 0.0001, 0.0002, *[0] * 10], (1280, 800), 0)],
        ],
        "deviceName": "",
        "hardwareConf": "F1-FV00-BC001",
        "housingExtrinsics": {"rotationMatrix": [], "toCameraSocket": -1,
                              "translation": {"x": 0.0, "y": 0.0, "z": 0.0}},
        "imuExtrinsics": {"rotationMatrix": [], "toCameraSocket": -1,
                          "translation": {"x": 0.0, "y": 0.0, "z": 0.0}},
        "miscellaneousData": [],
        "productName": "OAK-D-PRO-AF",
        "stereoEnableDistortionCorrection": False,
        "stereoRectificationData": {"leftCameraSocket": 1, "rightCameraSocket": 2,
                                    "rectifiedRotationLeft": np.eye(3).tolist(),
                                    "rectifiedRotationRight": np.eye(3).tolist()},
        "stereoUseSpecTranslation": False,
        "verticalCameraSocket": -1,
        "version": 7,
    }


def write_json(path, data):
    path.write_text(json.dumps(data, indent=4))
    return path


# ------------------------------------------------------------------------------ the dataclass


def test_camera_intrinsics_fields_and_model_names():
    base = dict(camera_matrix=K_1080, image_size=(1920, 1080))
    names = {0: "pinhole", 4: "plumb-bob", 5: "plumb-bob", 8: "rational", 12: "thin-prism", 14: "tilted"}
    for k, name in names.items():
        intrinsics = CameraIntrinsics(dist_coeffs=np.full(k, 0.01), **base)
        assert intrinsics.model == name
        assert intrinsics.dist_coeffs.shape == (k,)
    intrinsics = CameraIntrinsics(dist_coeffs=D_5, **base)
    assert (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy) == (1400.0, 1396.0, 951.3, 547.8)
    assert (intrinsics.width, intrinsics.height) == (1920, 1080)
    flat = CameraIntrinsics(camera_matrix=K_1080.ravel().tolist(), dist_coeffs=None, image_size=(1920, 1080))
    np.testing.assert_array_equal(flat.camera_matrix, K_1080)
    assert flat.model == "pinhole"


@pytest.mark.parametrize(
    "change, says",
    [
        (dict(dist_coeffs=[0.1, 0.2, 0.3]), "3 distortion coefficients"),
        (dict(dist_coeffs=[0.1, math.nan, 0, 0, 0]), "NaN"),
        (dict(camera_matrix=np.diag([-1400.0, 1400.0, 1.0])), "must be positive"),
        (dict(camera_matrix=np.eye(4)), "shape (4, 4)"),
        (dict(camera_matrix=K_1080.T), "is it transposed"),
        (dict(camera_matrix=[[1400, 0, 2000], [0, 1400, 500], [0, 0, 1]]), "outside the 1920x1080 image"),
        (dict(image_size=(1920, 0)), "positive whole numbers"),
        (dict(image_size=(1920.5, 1080)), "positive whole numbers"),
        (dict(std={"focal": 1.0}), "unknown parameter 'focal'"),
        (dict(std={"fx": -1.0}), "finite number >= 0"),
        (dict(rms_px=math.inf), "rms_px"),
    ],
)
def test_camera_intrinsics_validation(change, says):
    args = dict(camera_matrix=K_1080, dist_coeffs=D_5, image_size=(1920, 1080)) | change
    with pytest.raises(BadInputError) as info:
        CameraIntrinsics(**args)
    assert says in str(info.value)
    assert "\n" not in str(info.value)


def test_trimmed_dist_keeps_the_shortest_model_that_holds_the_coefficients():
    assert trimmed_dist(np.zeros(14)).shape == (0,)
    np.testing.assert_array_equal(trimmed_dist([0.1, 0.2, 0, 0, 0, 0, 0, 0]), [0.1, 0.2, 0, 0, 0])
    np.testing.assert_array_equal(trimmed_dist([*D_8, 0, 0, 0, 0, 0, 0]), D_8)
    assert len(trimmed_dist([*D_8, 0.001, 0, 0, 0, 0, 0])) == 12
    assert len(trimmed_dist([*D_8, 0, 0, 0, 0, 0, 1e-4])) == 14


# ------------------------------------------------------------------------------------ scaling


def test_scaling_1080p_to_720p_is_exact():
    k = np.array([[1400.0, 0.0, 959.5], [0.0, 1398.0, 539.5], [0.0, 0.0, 1.0]])
    intrinsics = CameraIntrinsics(k, D_5, (1920, 1080), rms_px=0.3, std={"fx": 0.6, "cy": 0.9, "k1": 0.002},
                                  source="cam.yaml")
    scaling = intrinsics.scaling_to(1280, 720)
    assert scaling.mode == "resize"
    assert scaling.sx == scaling.sy == 1280 / 1920
    scaled = intrinsics.scaled_to(1280, 720)
    assert scaled.image_size == (1280, 720)
    # the image centre (959.5, 539.5) stays the centre (639.5, 359.5), exactly
    assert (scaled.cx, scaled.cy) == (639.5, 359.5)
    assert scaled.fx == 1400.0 * 2 / 3
    assert scaled.fy == 1398.0 * 2 / 3
    np.testing.assert_array_equal(scaled.dist_coeffs, D_5)
    assert scaled.std == pytest.approx({"fx": 0.4, "cy": 0.6, "k1": 0.002}, rel=1e-15)
    assert scaled.rms_px == pytest.approx(0.2, rel=1e-15)
    assert "resized 1920x1080 -> 1280x720 px" in scaled.source and "same aspect ratio" in scaled.source
    assert scaled.source.startswith("cam.yaml")
    # and back again
    back = scaled.scaled_to(1920, 1080)
    np.testing.assert_allclose(back.camera_matrix, k, rtol=0, atol=1e-12)
    assert intrinsics.scaled_to(1920, 1080) is intrinsics


def test_scaling_follows_the_pixel_centre_convention_through_the_lens():
    """A point seen at (u, v) in the full image is at ((u + 0.5) s - 0.5 - cut) in the scaled one."""
    full = CameraIntrinsics(K_1080, D_5, (1920, 1080))
    points = np.array([[0.1, -0.05, 0.6], [-0.2, 0.1, 0.7], [0.0, 0.0, 1.0]])

    def project(intrinsics):
        uv, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), intrinsics.camera_matrix, intrinsics.dist_coeffs)
        return uv.reshape(-1, 2)

    for size in ((1280, 720), (640, 360), (1440, 1080)):
        scaled, scaling = full.scaled_to(*size), full.scaling_to(*size)
        expected = (project(full) + 0.5) * [scaling.sx, scaling.sy] - 0.5 - [scaling.cut_x, scaling.cut_y]
        np.testing.assert_allclose(project(scaled), expected, rtol=0, atol=1e-9)


def test_scaling_4_3_sensor_to_16_9_is_a_centre_crop():
    k = np.array([[2986.0, 0.0, 2020.4], [0.0, 2984.0, 1532.8], [0.0, 0.0, 1.0]])
    full = CameraIntrinsics(k, D_5, (4056, 3040), source="imx378")
    scaling = full.scaling_to(1920, 1080)
    s = 1920 / 4056
    assert scaling.mode == "crop"
    assert scaling.sx == scaling.sy == s
    assert scaling.cut_x == 0.0
    assert scaling.cut_y == pytest.approx((3040 * s - 1080) / 2)  # 179.5 rows top and bottom
    scaled = full.scaled_to(1920, 1080)
    assert scaled.fx == pytest.approx(2986.0 * s, rel=1e-15)
    assert scaled.fy == pytest.approx(2984.0 * s, rel=1e-15)
    assert scaled.cx == pytest.approx((2020.4 + 0.5) * s - 0.5, abs=1e-12)
    assert scaled.cy == pytest.approx((1532.8 + 0.5) * s - 0.5 - (3040 * s - 1080) / 2, abs=1e-12)
    # depthai's getCameraIntrinsics (no half-pixel terms) differs by 0.5 (s - 1) px
    depthai_cy = 1532.8 * s - (3040 * s - 1080) / 2
    assert scaled.cy - depthai_cy == pytest.approx(0.5 * (s - 1), abs=1e-12)
    assert "centre-cropped to 1920x1080 px" in scaled.source and "rows cut off top and bottom" in scaled.source
    # 16:10 mono: 1280x720 (16:9) cuts rows, 960x720 (4:3) cuts columns
    mono = CameraIntrinsics([[860.0, 0, 640.0], [0, 860.0, 400.0], [0, 0, 1]], [], (1280, 800))
    assert mono.scaling_to(1280, 720).cut_y == 40.0
    columns = mono.scaling_to(960, 720)
    assert columns.mode == "crop" and columns.cut_x == pytest.approx((1280 * 0.9 - 960) / 2)
    # 4056x3040 -> 1352x1013 is the same aspect to rounding: a resize with sx != sy
    third = full.scaling_to(1352, 1013)
    assert third.mode == "resize" and third.sx == 1 / 3 and third.sy == 1013 / 3040


@pytest.mark.parametrize(
    "size, says",
    [
        ((1080, 1920), "not the same sensor mode"),  # portrait from landscape
        ((1920, 400), "not the same sensor mode"),  # cuts 61 % of the rows
        ((2560, 1080), "upscaled"),  # another aspect at a higher resolution: never calibrated
        ((0, 720), "positive whole numbers"),
    ],
)
def test_scaling_refuses_what_cannot_be_the_same_sensor_mode(size, says):
    intrinsics = CameraIntrinsics(K_1080, D_5, (1920, 1080))
    with pytest.raises(BadInputError) as info:
        intrinsics.scaled_to(*size)
    assert says in str(info.value)


def test_same_aspect_upscale_is_a_resize():
    small = CameraIntrinsics([[700.0, 0, 319.5], [0, 700.0, 179.5], [0, 0, 1]], [], (640, 360))
    big = small.scaled_to(1920, 1080)
    assert big.fx == 2100.0 and (big.cx, big.cy) == (959.5, 539.5)


# ------------------------------------------------------------------------------------ OpenCV


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_opencv_calibration_sample_file(tmp_path, suffix):
    path = write_storage(tmp_path / f"out_camera_data{suffix}", opencv_sample_entries())
    assert detect_format(path) == "opencv"
    intrinsics = load_intrinsics(path)
    np.testing.assert_array_equal(intrinsics.camera_matrix, K_1080)
    np.testing.assert_array_equal(intrinsics.dist_coeffs, D_5)
    assert intrinsics.image_size == (1920, 1080)
    assert intrinsics.rms_px == 0.2734
    np.testing.assert_array_equal(intrinsics.per_view_rms_px, [0.25, 0.29, 0.27])
    assert intrinsics.source == str(path)
    assert intrinsics.model == "plumb-bob"


def test_opencv_interactive_calibration_layout(tmp_path):
    """opencv_interactive-calibration: cameraResolution, cameraMatrix, dist_coeffs and their std."""
    path = write_storage(tmp_path / "cameraParameters.xml", {
        "calibrationDate": "Mon Jun  2 10:00:00 2025",
        "framesCount": 23,
        "cameraResolution": (1920, 1080),
        "cameraMatrix": K_1080,
        "cameraMatrix_std_dev": np.array([[0.71], [0.69], [0.95], [0.81]]),
        "dist_coeffs": D_5.reshape(1, 5),
        "dist_coeffs_std_dev": np.array([[0.0014], [0.0054], [0.00014], [0.00018], [0.0066]]),
        "avg_reprojection_error": 0.27,
    })
    intrinsics = load_intrinsics(path)
    np.testing.assert_array_equal(intrinsics.camera_matrix, K_1080)
    assert intrinsics.image_size == (1920, 1080)
    assert intrinsics.std == {"fx": 0.71, "fy": 0.69, "cx": 0.95, "cy": 0.81, "k1": 0.0014, "k2": 0.0054,
                              "p1": 0.00014, "p2": 0.00018, "k3": 0.0066}


def test_opencv_k_d_keys_and_plain_sequences(tmp_path):
    path = tmp_path / "kd.yaml"
    path.write_text(
        "%YAML:1.0\n---\nimage_size: [1920, 1080]\n"
        f"K: {K_1080.ravel().tolist()}\nD: {D_5.tolist()}\n"
    )
    intrinsics = load_intrinsics(path)
    np.testing.assert_array_equal(intrinsics.camera_matrix, K_1080)
    np.testing.assert_array_equal(intrinsics.dist_coeffs, D_5)
    nested = tmp_path / "nested.yml"
    nested.write_text(f"image_width: 1920\nimage_height: 1080\ncameraMatrix: {K_1080.tolist()}\ndistCoeffs: []\n")
    assert detect_format(nested) == "opencv"
    plain = load_intrinsics(nested)
    np.testing.assert_array_equal(plain.camera_matrix, K_1080)
    assert plain.model == "pinhole"


def test_opencv_file_without_image_size_needs_native_size(tmp_path):
    """OpenCV 4's text for a calibration saved with only camera_matrix and distortion_coefficients."""
    path = tmp_path / "calib.yml"
    path.write_text(
        "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 6.2398834031973831e+02, 0., 3.1778710076290895e+02, 0.,\n"
        "       6.2256203137041337e+02, 2.4232631505380624e+02, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
        "   data: [ 1.6937855053015685e-01, -2.5426237142534358e-01,\n"
        "       -7.3673501139877818e-03, 4.7851360233426175e-03,\n       2.1140655641981909e-01 ]\n"
    )
    assert "add image_width and image_height (px, the resolution it was calibrated at) to the file" \
        in load_error(path)
    intrinsics = load_intrinsics(path, native_size=(640, 480))
    assert intrinsics.fx == pytest.approx(623.98834031973831, rel=1e-15)
    assert intrinsics.dist_coeffs[4] == pytest.approx(0.21140655641981909, rel=1e-15)
    half = load_intrinsics(path, native_size=(640, 480), size=(320, 240))
    assert half.fx == pytest.approx(623.98834031973831 / 2) and half.image_size == (320, 240)
    sized = write_storage(tmp_path / "sized.yaml", opencv_sample_entries())
    assert "the file says 1920x1080 px but native_size is 640x480 px" in load_error(sized, native_size=(640, 480))


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_save_and_load_round_trip(tmp_path, suffix):
    original = CameraIntrinsics(
        K_1080 + [[0, 0.25, 0], [0, 0, 0], [0, 0, 0]], np.r_[D_8, 1e-4, -2e-4, 3e-5, -4e-6, 0.001, -0.002],
        (1920, 1080), rms_px=0.2731234567891234, std={"fx": 0.7123, "cx": 0.95, "k1": 0.0014, "tau_y": 1e-5},
        per_view_rms_px=[0.25, 0.2912345678901234], warnings=["only 2 views: take at least 10"],
    )
    path = save_intrinsics(tmp_path / f"cam{suffix}", original)
    text = path.read_text()
    assert "camera_matrix" in text and "distortion_coefficients" in text and "rms_reprojection_error_px" in text
    assert "fx_px" in text and "tilted" in text
    loaded = load_intrinsics(path)
    np.testing.assert_array_equal(loaded.camera_matrix, original.camera_matrix)
    np.testing.assert_array_equal(loaded.dist_coeffs, original.dist_coeffs)
    assert loaded.image_size == original.image_size
    assert loaded.rms_px == original.rms_px
    assert loaded.std == original.std
    np.testing.assert_array_equal(loaded.per_view_rms_px, original.per_view_rms_px)
    assert loaded.warnings == original.warnings
    assert loaded.model == "tilted"
    pinhole = CameraIntrinsics(K_1080, [], (1920, 1080))
    again = load_intrinsics(save_intrinsics(tmp_path / f"pinhole{suffix}", pinhole))
    assert again.model == "pinhole" and again.rms_px is None and again.std is None


def test_save_refuses_bad_paths(tmp_path):
    intrinsics = CameraIntrinsics(K_1080, D_5, (1920, 1080))
    with pytest.raises(BadInputError, match="must end .yaml, .yml or .xml"):
        save_intrinsics(tmp_path / "cam.json", intrinsics)
    with pytest.raises(BadInputFileError, match="does not exist"):
        save_intrinsics(tmp_path / "missing" / "cam.yaml", intrinsics)


# ------------------------------------------------------------------------------------ ROS


def test_ros_camera_info_plumb_bob(tmp_path):
    path = tmp_path / "camera_info.yaml"
    path.write_text(yaml.safe_dump(ros_camera_info(), sort_keys=False))
    assert detect_format(path) == "ros"
    intrinsics = load_intrinsics(path)
    np.testing.assert_array_equal(intrinsics.camera_matrix, K_1080)
    np.testing.assert_array_equal(intrinsics.dist_coeffs, D_5)
    assert intrinsics.image_size == (1920, 1080) and intrinsics.model == "plumb-bob"
    small = load_intrinsics(path, size=(960, 540))
    assert small.fx == 700.0 and small.cx == pytest.approx((951.3 + 0.5) / 2 - 0.5)


def test_ros_camera_info_rational_and_legacy_without_model(tmp_path):
    path = tmp_path / "rational.yaml"
    path.write_text(yaml.safe_dump(ros_camera_info(d=D_8, model="rational_polynomial"), sort_keys=False))
    intrinsics = load_intrinsics(path)
    np.testing.assert_array_equal(intrinsics.dist_coeffs, D_8)
    assert intrinsics.model == "rational"
    # camera_calibration_parsers before distortion_model existed: 5 coefficients, no model key
    legacy = ros_camera_info()
    del legacy["distortion_model"]
    (tmp_path / "legacy.yaml").write_text(yaml.safe_dump(legacy))
    assert load_intrinsics(tmp_path / "legacy.yaml").model == "plumb-bob"


@pytest.mark.parametrize(
    "change, says",
    [
        (dict(distortion_model="equidistant", distortion_coefficients={"rows": 1, "cols": 4, "data": [0.1] * 4}),
         "fisheye model, which hecal does not support"),
        (dict(distortion_model="pinhole_radtan"), "distortion_model 'pinhole_radtan' is unknown"),
        (dict(distortion_model="rational_polynomial"), "rational_polynomial with 5 coefficients"),
        (dict(camera_matrix={"rows": 3, "cols": 3, "data": [1400.0, 0, 951.3, 0, 1396.0, 547.8]}),
         "says 3x3 but has 6 values"),
        (dict(camera_matrix={"rows": 2, "cols": 3, "data": [1400.0, 0, 951.3, 0, 1396.0, 547.8]}),
         "camera_matrix has 6 values, expected 9"),
        (dict(camera_matrix={"rows": 3, "cols": 3, "data": [0.0] * 9}), "not of the form"),
        (dict(camera_matrix={"rows": 3, "cols": 3, "data": [-1400.0, 0, 951.3, 0, 1396.0, 547.8, 0, 0, 1]}),
         "must be positive"),
        (dict(camera_matrix={"rows": 3, "cols": 3, "data": [math.nan, 0, 951.3, 0, 1396.0, 547.8, 0, 0, 1]}),
         "NaN"),
        (dict(image_width=0), "positive whole numbers"),
        (dict(image_width=None), "image_width"),
    ],
)
def test_ros_bad_files(tmp_path, change, says):
    data = ros_camera_info() | change
    if data["image_width"] is None:
        del data["image_width"]
    path = tmp_path / "bad_camera_info.yaml"
    path.write_text(yaml.safe_dump(data))
    assert says in load_error(path)


# ------------------------------------------------------------------------------------ depthai


@pytest.mark.parametrize("camera", ["CAM_A", 0, "rgb", "CameraBoardSocket.CAM_A"])
def test_depthai_camera_by_socket_name_or_number(tmp_path, camera):
    path = write_json(tmp_path / "calib_18443010D1.json", depthai_calibration())
    assert detect_format(path) == "depthai"
    intrinsics = load_intrinsics(path, camera=camera)
    np.testing.assert_allclose(intrinsics.camera_matrix, K_1080)
    np.testing.assert_array_equal(intrinsics.dist_coeffs, D_8)  # 14 stored, trailing zeros trimmed
    assert intrinsics.model == "rational"
    assert intrinsics.image_size == (1920, 1080)
    assert intrinsics.source == f"{path} [CAM_A]"


def test_depthai_sockets_sizes_and_scaling(tmp_path):
    path = write_json(tmp_path / "calib.json", depthai_calibration())
    left = load_intrinsics(path, camera="CAM_B")
    assert left.image_size == (1280, 800) and left.model == "plumb-bob"
    assert left.dist_coeffs[4] == -15.1
    right = load_intrinsics(path, camera=2)
    np.testing.assert_array_equal(right.dist_coeffs, [0.01, -0.02, 0.0001, 0.0002, 0.0])
    hd = load_intrinsics(path, camera="CAM_A", size=(1280, 720))
    assert hd.image_size == (1280, 720)
    assert hd.fx == pytest.approx(1400.0 * 2 / 3, rel=1e-15)
    assert hd.cy == pytest.approx((547.8 + 0.5) * 2 / 3 - 0.5, rel=1e-15)
    assert "resized 1920x1080 -> 1280x720 px" in hd.source
    cropped = load_intrinsics(path, camera="LEFT", size=(1280, 720))
    assert cropped.cy == pytest.approx(411.69 - 40.0) and "centre-cropped" in cropped.source

    class Socket:  # stands in for dai.CameraBoardSocket
        name = "CAM_C"

    assert depthai_socket(Socket()) == 2


def test_depthai_bad_files(tmp_path):
    data = depthai_calibration()
    path = write_json(tmp_path / "calib.json", data)
    message = load_error(path)
    assert "holds 3 calibrated cameras: pick one with camera=" in message
    assert "CAM_A (1920x1080 px), CAM_B (1280x800 px), CAM_C (1280x800 px)" in message
    assert "no CAM_D camera in cameraData" in load_error(path, camera="CAM_D")
    with pytest.raises(BadInputError, match="not a depthai board socket"):
        load_intrinsics(path, camera="CAM_Z")

    fisheye = depthai_calibration()
    fisheye["cameraData"][1][1]["cameraType"] = 1
    assert "a fisheye camera, which hecal does not support" in load_error(
        write_json(tmp_path / "fisheye.json", fisheye), camera="CAM_B")

    uncalibrated = depthai_calibration()
    uncalibrated["cameraData"][0][1]["intrinsicMatrix"] = np.zeros((3, 3)).tolist()
    uncal = write_json(tmp_path / "uncal.json", uncalibrated)
    assert "CAM_A has no intrinsics" in load_error(uncal, camera="CAM_A")

    old = depthai_calibration() | {"version": 3}
    assert "version 3 holds no intrinsics" in load_error(write_json(tmp_path / "old.json", old), camera=0)

    nan = depthai_calibration()
    nan["cameraData"][0][1]["intrinsicMatrix"][0][0] = math.nan
    assert "NaN" in load_error(write_json(tmp_path / "nan.json", nan), camera=0)

    wrong = depthai_calibration()
    wrong["cameraData"][0][1]["intrinsicMatrix"] = [[1400.0, 0.0, 951.3], [0.0, 1396.0, 547.8]]
    assert "3x3 list of rows" in load_error(write_json(tmp_path / "wrong.json", wrong), camera=0)

    no_width = depthai_calibration()
    del no_width["cameraData"][0][1]["width"]
    assert "no width" in load_error(write_json(tmp_path / "nowidth.json", no_width), camera=0)

    assert "no cameraData" in load_error(write_json(tmp_path / "other.json", {"cameras": []}))
    broken = tmp_path / "broken.json"
    broken.write_text('{"cameraData": [[0, {"width": 1920,]]}')
    assert "not valid JSON" in load_error(broken)

    with pytest.raises(BadInputError, match="drop camera"):
        load_intrinsics(write_storage(tmp_path / "cv.yaml", opencv_sample_entries()), camera="CAM_A")


# ------------------------------------------------------------------------ industrial_calibration


def test_industrial_calibration_real_dataset():
    path = ROSI / "cal_data.yaml"
    assert detect_format(path) == "industrial-calibration"
    intrinsics = load_intrinsics(path)
    assert (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy) == (ROSI_FX, ROSI_FY, ROSI_CX, ROSI_CY)
    assert intrinsics.image_size == (1600, 1200)  # from images/0.png, the first image listed
    assert intrinsics.model == "pinhole" and intrinsics.dist_coeffs.shape == (0,)
    subset = load_intrinsics(ROSI / "cal_data_subset.yaml", size=(800, 600))
    assert subset.fx == ROSI_FX / 2 and subset.cx == (ROSI_CX + 0.5) / 2 - 0.5


def test_industrial_calibration_without_images_needs_native_size(tmp_path):
    copy = shutil.copy(ROSI / "cal_data.yaml", tmp_path / "cal_data.yaml")
    assert "put one where the list says (relative to the file), or save the intrinsics as an OpenCV file with " \
        "image_width and image_height" in load_error(copy)
    assert load_intrinsics(copy, native_size=(1600, 1200)).cy == ROSI_CY
    data = yaml.safe_load((ROSI / "cal_data.yaml").read_text())
    del data["intrinsics"]["cy"]
    (tmp_path / "no_cy.yaml").write_text(yaml.safe_dump(data))
    assert "intrinsics has no cy" in load_error(tmp_path / "no_cy.yaml", native_size=(1600, 1200))
    data["intrinsics"]["cy"] = -627.3
    (tmp_path / "neg.yaml").write_text(yaml.safe_dump(data))
    assert "principal point" in load_error(tmp_path / "neg.yaml", native_size=(1600, 1200))


# ------------------------------------------------------------------------------------ bad files


def test_bad_files_of_every_kind(tmp_path):
    assert "no such file" in load_error(tmp_path / "nothere.yaml")
    assert "is a directory" in load_error(tmp_path)
    empty = tmp_path / "empty.yaml"
    empty.write_text("  \n")
    assert "is empty" in load_error(empty)
    binary = tmp_path / "garbage.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    assert "not a UTF-8 text file" in load_error(binary)
    garbage = tmp_path / "garbage.yml"
    garbage.write_text("camera_matrix: [1, 2\n  - ]: {\n")
    assert "not valid YAML" in load_error(garbage)
    broken_cv = tmp_path / "broken.yaml"
    broken_cv.write_text("%YAML:1.0\n---\ncamera_matrix: [\n")
    assert "not a readable OpenCV FileStorage file" in load_error(broken_cv)
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("just a sentence\n")
    assert "expected a mapping of intrinsics" in load_error(scalar)
    unrelated = tmp_path / "unrelated.yaml"
    unrelated.write_text("gripper2base: [1, 2, 3]\n")
    assert "no camera intrinsics found" in load_error(unrelated)
    with pytest.raises(BadInputError, match="format 'matlab' is unknown"):
        load_intrinsics(unrelated, format="matlab")


@pytest.mark.parametrize(
    "change, says",
    [
        (dict(camera_matrix=None), "no camera_matrix"),
        (dict(distortion_coefficients=None), "no distortion_coefficients"),
        (dict(image_height=None), "only one of image_width and image_height"),
        (dict(camera_matrix=np.full((3, 3), math.nan)), "NaN"),
        (dict(camera_matrix=np.diag([-1400.0, 1396.0, 1.0])), "must be positive"),
        (dict(camera_matrix=np.eye(4)), "has 16 values (4x4)"),
        (dict(camera_matrix=np.hstack([K_1080, np.zeros((3, 1))])), "has 12 values (3x4)"),
        (dict(distortion_coefficients=np.zeros((1, 6))), "6 distortion coefficients"),
        (dict(distortion_coefficients="plumb_bob"), "is not a list or matrix of numbers"),
        (dict(image_width=-1920), "positive whole numbers"),
    ],
)
def test_opencv_bad_files(tmp_path, change, says):
    entries = opencv_sample_entries() | change
    entries = {key: value for key, value in entries.items() if value is not None}
    path = write_storage(tmp_path / "bad.yaml", entries)
    assert says in load_error(path)


# ------------------------------------------------------------------------------------ calibration

SIZE = (1920, 1080)
BOARD = np.zeros((9 * 6, 3))
BOARD[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.03  # 9x6 inner corners, 30 mm squares


def synthetic_views(rng, aims, max_tilt_deg=40.0, noise_px=0.2, distance_m=(0.35, 0.8), k=K_1080, d=D_5):
    """Views of BOARD with its centre near each aim (fractions of the image), fully inside the image.

    Each pose tilts the board up to ``max_tilt_deg`` about x and y (a random in-plane turn too) and
    puts its centre at ``distance_m`` along the ray through the aimed pixel.
    """
    centre = BOARD.mean(axis=0)
    objects, images = [], []
    for aim in aims:
        for _ in range(500):
            tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
            board2cam = Rotation.from_euler("xyz", [math.pi + tilt[0], tilt[1], rng.uniform(-0.4, 0.4)])
            pixel = np.array([aim[0] * SIZE[0], aim[1] * SIZE[1], 1.0]) + [rng.normal(0, 20), rng.normal(0, 20), 0]
            t = rng.uniform(*distance_m) * np.linalg.solve(k, pixel) - board2cam.apply(centre)
            uv, _ = cv2.projectPoints(BOARD, board2cam.as_rotvec(), t, k, d)
            uv = uv.reshape(-1, 2) + rng.normal(0, noise_px, (len(BOARD), 2))
            inside = np.all((uv > 0) & (uv < np.array(SIZE) - 1))
            if inside and np.all(board2cam.apply(BOARD)[:, 2] + t[2] > 0.1):
                objects.append(BOARD.astype(np.float32))
                images.append(uv.astype(np.float32))
                break
        else:
            raise AssertionError(f"no view of the board fits the image at {aim}")
    return objects, images


#: 24 aims on a 6x4 grid reaching into the corners.
GOOD_AIMS = [(x, y) for y in (0.16, 0.39, 0.61, 0.84) for x in (0.12, 0.27, 0.42, 0.58, 0.73, 0.88)]


def test_calibration_recovers_a_known_camera_within_its_sigma():
    rng = np.random.default_rng(7)
    objects, images = synthetic_views(rng, GOOD_AIMS)
    result = calibrate_intrinsics(objects, images, SIZE)
    truth = {"fx": K_1080[0, 0], "fy": K_1080[1, 1], "cx": K_1080[0, 2], "cy": K_1080[1, 2]}
    for name, true in truth.items():
        estimate, sigma = getattr(result, name), result.std[name]
        assert abs(estimate - true) < 3 * sigma, (name, estimate, true, sigma)
        assert abs(estimate - true) < 0.005 * true
        assert 0 < sigma < 2.0  # px
    np.testing.assert_allclose(result.dist_coeffs[:2], D_5[:2], atol=0.01)
    assert set(result.std) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}  # 24 views: all free
    # OpenCV's RMS is of the 2-D error length: sqrt(2) x the per-axis noise, less the fitted dof
    dof = (2 * 54 * 24 - 9 - 6 * 24) / (2 * 54 * 24)
    assert result.rms_px == pytest.approx(0.2 * math.sqrt(2 * dof), rel=0.05)
    assert result.per_view_rms_px.shape == (24,)
    assert np.all((result.per_view_rms_px > 0.1) & (result.per_view_rms_px < 0.4))
    assert result.warnings == []
    assert result.diagnostics["views"] == 24 and result.diagnostics["points"] == 24 * 54
    assert result.diagnostics["coverage_fraction"] > 0.7
    assert result.diagnostics["view_spread_deg"] > 40
    assert result.diagnostics["fixed"] == []


def test_few_views_fix_k3_and_tangential_and_warn():
    rng = np.random.default_rng(3)
    aims = [(0.2, 0.25), (0.8, 0.25), (0.5, 0.5), (0.2, 0.75), (0.8, 0.75)]
    objects, images = synthetic_views(rng, aims, d=np.array([-0.12, 0.09, 0.0, 0.0, 0.0]))
    result = calibrate_intrinsics(objects, images, SIZE)
    assert result.dist_coeffs.shape == (5,)
    np.testing.assert_array_equal(result.dist_coeffs[2:], 0.0)  # p1, p2, k3 held at 0
    assert set(result.diagnostics["fixed"]) == {"p1", "p2", "k3"}
    assert set(result.std) == {"fx", "fy", "cx", "cy", "k1", "k2"}
    assert any(w.startswith("only 5 views: take at least 10") for w in result.warnings)
    assert abs(result.fx - K_1080[0, 0]) < 3 * result.std["fx"]
    # explicit flags are used as given: k3 and the tangential terms are estimated
    free = calibrate_intrinsics(objects, images, SIZE, flags=0)
    assert np.all(free.dist_coeffs[2:] != 0.0) and "k3" in free.std
    # 12 views: tangential free, k3 still fixed
    twelve = calibrate_intrinsics(*synthetic_views(rng, GOOD_AIMS[::2]), SIZE)
    assert twelve.diagnostics["fixed"] == ["k3"]
    assert not any("only" in w for w in twelve.warnings)


def test_views_too_alike_warn():
    """Near-fronto-parallel views. OpenCV's sigma of fx can stay small for such sets (its inverse
    drops the degenerate direction: 0.13 px at fx 30 % off, measured): the spread check catches them."""
    rng = np.random.default_rng(5)
    objects, images = synthetic_views(rng, GOOD_AIMS[:12], max_tilt_deg=2.0)
    result = calibrate_intrinsics(objects, images, SIZE)
    assert result.diagnostics["view_spread_deg"] < 10
    assert any("the views are too alike" in w for w in result.warnings)


def test_points_not_covering_the_image_warn():
    rng = np.random.default_rng(11)
    objects, images = synthetic_views(rng, [(0.5, 0.5)] * 12, distance_m=(0.9, 1.0))
    result = calibrate_intrinsics(objects, images, SIZE)
    assert result.diagnostics["coverage_fraction"] < 0.2
    warning = next(w for w in result.warnings if "the target covers" in w)
    assert "top-left, top-right, bottom-left, bottom-right corners" in warning
    assert "k3" in result.diagnostics["fixed"]  # low coverage: k3 held even at 12 views


def test_outlier_view_and_high_rms_warn():
    rng = np.random.default_rng(13)
    objects, images = synthetic_views(rng, GOOD_AIMS[:12])
    images[4] = images[4] + rng.normal(0, 3.0, images[4].shape).astype(np.float32)
    result = calibrate_intrinsics(objects, images, SIZE)
    assert any(w.startswith("view 4 has RMS") for w in result.warnings)
    assert not any(w.startswith("view 3 has RMS") for w in result.warnings)
    assert any("is high" in w for w in result.warnings)


def test_calibration_bad_input():
    rng = np.random.default_rng(17)
    objects, images = synthetic_views(rng, GOOD_AIMS[:4])
    with pytest.raises(BadInputError, match="2 usable views"):
        calibrate_intrinsics(objects[:2], images[:2], SIZE)
    with pytest.raises(BadInputError, match="2 usable views"):
        calibrate_intrinsics(objects[:2] + [o[:3] for o in objects[2:]], images[:2] + [i[:3] for i in images[2:]],
                             SIZE)
    with pytest.raises(BadInputError, match="4 views of object points but 3 of image points"):
        calibrate_intrinsics(objects, images[:3], SIZE)
    with pytest.raises(BadInputError, match="lies outside the 1280x720 image: is image_size right"):
        calibrate_intrinsics(objects, images, (1280, 720))
    nan = [i.copy() for i in images]
    nan[1][0, 0] = np.nan
    with pytest.raises(BadInputError, match="view 1 has NaN"):
        calibrate_intrinsics(objects, nan, SIZE)
    with pytest.raises(BadInputError, match="view 0: 54 object points but 53 image points"):
        calibrate_intrinsics(objects, [images[0][:-1]] + images[1:], SIZE)
    short = calibrate_intrinsics(objects + [objects[0][:2]], images + [images[0][:2]], SIZE)
    assert "view 4 has 2 points (4 needed): left out" in short.warnings
    assert short.diagnostics["views"] == 4


def test_calibration_saves_and_loads_with_its_quality(tmp_path):
    rng = np.random.default_rng(19)
    result = calibrate_intrinsics(*synthetic_views(rng, GOOD_AIMS[:6]), SIZE)
    loaded = load_intrinsics(save_intrinsics(tmp_path / "cam.yaml", result))
    np.testing.assert_array_equal(loaded.camera_matrix, result.camera_matrix)
    np.testing.assert_array_equal(loaded.dist_coeffs, result.dist_coeffs)
    assert loaded.std == result.std and loaded.rms_px == result.rms_px
    np.testing.assert_array_equal(loaded.per_view_rms_px, result.per_view_rms_px)
    assert loaded.warnings == result.warnings and loaded.warnings


def test_calibration_from_the_real_charuco_images_agrees_with_upstream():
    """The 13 hand-eye images of the ROS-Industrial set, calibrated on their own (24 ChArUco corners
    at most per image), land within 4 sigma of upstream's intrinsics; the upstream values carry
    their own unknown error, hence not 3. The set was taken for hand-eye, not for intrinsics: it
    never reaches the image corners, and the warnings say so."""
    board = cv2.aruco.CharucoBoard((5, 7), 0.036195, 0.018256,
                                   cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    detector = cv2.aruco.CharucoDetector(board)
    objects, images = [], []
    for path in sorted((ROSI / "images").glob("*.png")):
        corners, ids, _, _ = detector.detectBoard(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
        obj, img = board.matchImagePoints(corners, ids)
        objects.append(obj.reshape(-1, 3))
        images.append(img.reshape(-1, 2))
    assert len(objects) == 13
    result = calibrate_intrinsics(objects, images, (1600, 1200))
    upstream = load_intrinsics(ROSI / "cal_data.yaml")
    for name in ("fx", "fy", "cx", "cy"):
        difference = getattr(result, name) - getattr(upstream, name)
        assert abs(difference) < 4 * result.std[name], (name, difference, result.std[name])
        assert abs(difference) < 0.02 * upstream.fx
    assert result.rms_px < 1.0
    assert result.diagnostics["fixed"] == ["k3"]  # 13 views: tangential estimated, k3 held
    assert not any(w.startswith("only") for w in result.warnings)
    assert any("never the top-left, top-right, bottom-left, bottom-right corners" in w for w in result.warnings)
