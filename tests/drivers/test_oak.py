"""The OAK driver without a device: depthai's host-only pipeline (ReplayVideo) and CalibrationHandler JSON.

Every test runs the real depthai: the replay feeds the same frame, timestamp and intrinsics code a
device does; the device search runs against the real (empty) USB/network scan.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import depthai as dai
import numpy as np
import pytest

from hecal.acquisition.devices import Clock, open_camera
from hecal.drivers.oak import OakCamera, calibration_intrinsics
from hecal.errors import BadInputError, BadInputFileError, DriverInitError, DriverOperationError
from hecal.vision.intrinsics import load_intrinsics

FPS = 30.0
SIZE = (320, 240)  # (width, height) of the recorded video, px
N_FRAMES = 30
K = [[400.5, 0.0, 161.25], [0.0, 401.0, 119.75], [0.0, 0.0, 1.0]]  # px, at SIZE
DIST = [0.1, -0.05, 0.001, 0.002, 0.01]


def level(index: int) -> int:
    """The grey level (0..255) of recorded frame ``index``."""
    return 12 + 8 * index


def index_of(image: np.ndarray) -> int:
    return int(round((float(np.median(image)) - 12) / 8))  # MJPG shifts grey by ~2


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 1 s MJPG video whose frame k is uniformly grey ``level(k)``, and a one-camera calibration JSON."""
    folder = tmp_path_factory.mktemp("oak")
    video = folder / "cam_a.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), FPS, SIZE)
    for k in range(N_FRAMES):
        writer.write(np.full((SIZE[1], SIZE[0], 3), level(k), np.uint8))
    writer.release()
    calib = dai.CalibrationHandler()
    calib.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, K, *SIZE)
    calib.setDistortionCoefficients(dai.CameraBoardSocket.CAM_A, DIST + [0.0] * 9)
    calib.setLensPosition(dai.CameraBoardSocket.CAM_A, 135)
    calibration = folder / "calib.json"
    assert calib.eepromToJsonFile(calibration)
    return video, calibration


def replay_uri(recording, extra: str = "") -> str:
    video, calibration = recording
    return f"oak://?replay={video}&calibration={calibration}{extra}"


def test_replay_frames_are_bgr_at_the_recorded_size_with_increasing_timestamps(recording):
    with open_camera(replay_uri(recording)) as camera:
        assert isinstance(camera, OakCamera)
        frames = [camera.grab()]
        for _ in range(5):
            frames.append(camera.grab(after_s=frames[-1].timestamp_s + 1e-6))
    for frame in frames:
        assert frame.image.shape == (SIZE[1], SIZE[0], 3) and frame.image.dtype == np.uint8
    stamps = np.array([f.timestamp_s for f in frames])
    steps = np.diff(stamps)
    assert np.all(steps > 0)
    assert np.all(steps < 2.0), steps  # each grab is the next frame or so (33 ms), not a stall (the 5 s timeout)
    indices = [index_of(f.image) for f in frames]
    assert all(0 <= i < N_FRAMES for i in indices)
    # the replay plays in order: it loops every second, so the grabs wrap once, plus once per second they spanned
    loops = 1 + int((stamps[-1] - stamps[0]) * FPS / N_FRAMES)
    assert sum(b <= a for a, b in zip(indices, indices[1:])) <= loops, indices


def test_grab_after_returns_a_frame_exposed_after_the_moment_not_a_queued_one(recording):
    with open_camera(replay_uri(recording, "&fps=10")) as camera:
        camera.grab()
        time.sleep(1.0)  # ten frames arrive meanwhile; a queue deeper than one would hold up to 0.8 s of them
        settled_at = camera.clock.now()
        frame = camera.grab(after_s=settled_at)
        waited = camera.clock.now() - settled_at
        assert frame.timestamp_s >= settled_at
        assert waited < 2.0  # the next frame (100 ms), not the 5 s timeout
        # without after_s: the newest frame (from the end of the sleep), never one queued long ago (a queue
        # holding a backlog of the ten frames the sleep saw would give one from its first half)
        slept_from = camera.clock.now()
        time.sleep(1.0)
        newest = camera.grab()
        assert newest.timestamp_s > slept_from + 0.5, newest.timestamp_s - slept_from


class ShiftedClock(Clock):
    """A driver clock 1000 s ahead of time.monotonic()."""

    def now(self):
        return time.monotonic() + 1000.0


def test_timestamps_are_mapped_onto_the_driver_clock(recording):
    video, calibration = recording
    with OakCamera(replay=str(video), calibration=str(calibration), clock=ShiftedClock()) as camera:
        frame = camera.grab()
        assert abs(camera.clock.now() - frame.timestamp_s) < 2.0  # a frame or so (33 ms), not the 1000 s offset
        after = camera.clock.now()
        assert camera.grab(after_s=after).timestamp_s >= after


def test_intrinsics_are_the_calibration_written(recording):
    video, calibration = recording
    with open_camera(replay_uri(recording)) as camera:
        intrinsics = camera.intrinsics()
    assert intrinsics.image_size == SIZE
    np.testing.assert_allclose(intrinsics.camera_matrix, K, rtol=1e-6)  # stored as float32
    np.testing.assert_allclose(intrinsics.dist_coeffs, DIST, rtol=1e-6)  # 14 stored, trimmed to 5
    assert intrinsics.model == "plumb-bob"
    assert "CAM_A" in intrinsics.source


def test_streamed_size_scales_the_intrinsics_like_the_file_loader(recording):
    video, calibration = recording
    with open_camera(replay_uri(recording, "&width=160&height=120&fps=15")) as camera:
        frame = camera.grab()
        intrinsics = camera.intrinsics()
    assert frame.image.shape == (120, 160, 3)
    loaded = load_intrinsics(calibration, camera="CAM_A", size=(160, 120))
    np.testing.assert_allclose(intrinsics.camera_matrix, loaded.camera_matrix, rtol=0, atol=1e-9)
    assert intrinsics.fx == pytest.approx(K[0][0] / 2, rel=1e-6)
    assert intrinsics.cx == pytest.approx((K[0][2] + 0.5) / 2 - 0.5, rel=1e-6)
    # depthai's own scaling leaves out the half-pixel terms: 0.5 * (s - 1) = -0.25 px here
    theirs = np.array(dai.CalibrationHandler(calibration).getCameraIntrinsics(dai.CameraBoardSocket.CAM_A, 160, 120))
    assert theirs[0, 2] - intrinsics.cx == pytest.approx(0.25, abs=1e-4)
    np.testing.assert_allclose(theirs[[0, 1], [0, 1]], [intrinsics.fx, intrinsics.fy], rtol=1e-9)


def test_calibration_problems_are_one_line_errors(recording, tmp_path):
    video, calibration = recording
    with pytest.raises(DriverInitError, match=r"no calibration for CAM_B \(calibrated: CAM_A \(320x240 px\)\)"):
        open_camera(replay_uri(recording, "&socket=CAM_B"))
    fisheye = dai.CalibrationHandler(calibration)
    fisheye.setCameraType(dai.CameraBoardSocket.CAM_A, dai.CameraModel.Fisheye)
    with pytest.raises(DriverInitError, match="Fisheye camera model, which hecal does not support"):
        calibration_intrinsics(fisheye, dai.CameraBoardSocket.CAM_A, SIZE, "test")
    with pytest.raises(BadInputError, match="replay= needs calibration=PATH"):
        open_camera(f"oak://?replay={video}")
    with pytest.raises(BadInputFileError, match="no such file"):
        open_camera(f"oak://?replay={video}&calibration={tmp_path / 'missing.json'}")
    utf16 = tmp_path / "utf16.json"
    utf16.write_bytes(Path(calibration).read_text(encoding="utf-8").encode("utf-16"))
    with pytest.raises(BadInputFileError, match="is not a UTF-8 text file"):
        open_camera(f"oak://?replay={video}&calibration={utf16}")
    with pytest.raises(BadInputFileError, match="no such video file"):
        open_camera(f"oak://?replay={tmp_path / 'missing.avi'}&calibration={calibration}")
    with pytest.raises(BadInputError, match="would stretch it"):
        open_camera(replay_uri(recording, "&width_px=320&height_px=180"))


@pytest.mark.parametrize("options, message", [
    ("exposure_us=10000", "give exposure_us and iso together"),
    ("focus=300", "not a lens position"),
    ("width=640", "give width and height together"),
    ("socket=CAM_Z", "not a depthai board socket"),
    ("fps=-5", "must be a positive number"),
    ("height_px=480", "give width and height together"),
    ("width_px=8&height_px=8", "width_px=8, height_px=8: give a frame size in px"),
    ("search_timeout_s=-1", "search_timeout_s=-1.0 must be a number of seconds"),
    ("width=640&width_px=640", "width and width_px are the same option"),
])
def test_bad_options_are_refused_before_any_search(options, message, monkeypatch):
    searches = []
    monkeypatch.setattr(OakCamera, "_open_device", lambda self, *args: searches.append(args))
    with pytest.raises(BadInputError, match=message):
        open_camera(f"oak://?{options}")
    assert searches == []  # refused before the device search (and its search_timeout wait) began


def test_a_stopped_pipeline_is_an_operation_error(recording):
    camera = open_camera(replay_uri(recording))
    try:
        camera.grab()
        camera.pipeline.stop()
        with pytest.raises(DriverOperationError, match="the OAK (stream|pipeline) stopped"):
            camera.grab(after_s=camera.clock.now() + 0.1)
    finally:
        camera.close()


@pytest.mark.parametrize("uri, what", [
    ("oak://?search_timeout=1", "no OAK device found within 1 s"),
    ("oak://18443010B1D5F41200?search_timeout=1", "no OAK 18443010B1D5F41200 found within 1 s"),
])
def test_no_device_is_a_quick_one_line_error_listing_what_was_found(uri, what):
    started = time.monotonic()
    with pytest.raises(DriverInitError) as info:
        open_camera(uri)
    elapsed = time.monotonic() - started
    message = str(info.value)
    # the search gave up after search_timeout (the message says so; measured 1.7-1.9 s with depthai's own scan
    # of about 1 s), rather than hanging
    assert elapsed < 20.0
    assert message.startswith(what)
    assert "(found: none)" in message and "raise search_timeout" in message
    assert "\n" not in message


# ---------------------------------------------------------------------------- the live path on depthai's objects
def device_calibration():
    """A 1920x1080 calibration of CAM_A, as an OAK's EEPROM holds one."""
    calib = dai.CalibrationHandler()
    calib.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, [[1500.0, 0, 959.5], [0, 1500.0, 539.5], [0, 0, 1]],
                              1920, 1080)
    calib.setDistortionCoefficients(dai.CameraBoardSocket.CAM_A, DIST + [0.0] * 9)
    return calib


@pytest.mark.parametrize("size", [(960, 540), (640, 480)])  # a resize, a centred crop
def test_a_good_first_frame_keeps_the_scaled_calibration(size):
    from hecal.drivers.oak import first_frame_intrinsics
    from hecal.fakes.oak import sensor_frame

    calib = device_calibration()
    ours = calibration_intrinsics(calib, dai.CameraBoardSocket.CAM_A, size, "EEPROM")
    frame = sensor_frame(calib, dai.CameraBoardSocket.CAM_A, size)
    assert first_frame_intrinsics(frame, ours) is ours


@pytest.mark.parametrize("fault, message", [
    ("invalid", r"OAK: the first frame's ImgTransformation is not valid.*pip install -U depthai"),
    ("size", r"the first frame is 1920x1080 px by its ImgTransformation, not the 960x540 px asked for: .*width_px"),
])
def test_a_bad_first_frame_is_an_error_that_says_how_to_fix_it(fault, message):
    from hecal.drivers.oak import first_frame_intrinsics
    from hecal.fakes.oak import sensor_frame

    calib = device_calibration()
    ours = calibration_intrinsics(calib, dai.CameraBoardSocket.CAM_A, (960, 540), "EEPROM")
    with pytest.raises(DriverInitError, match=message):
        first_frame_intrinsics(sensor_frame(calib, dai.CameraBoardSocket.CAM_A, (960, 540), fault=fault), ours)


def test_a_sensor_mode_cut_off_centre_takes_depthais_intrinsics_with_a_warning():
    from hecal.drivers.oak import first_frame_intrinsics
    from hecal.fakes.oak import sensor_frame

    calib = device_calibration()
    ours = calibration_intrinsics(calib, dai.CameraBoardSocket.CAM_A, (960, 540), "EEPROM")
    frame = sensor_frame(calib, dai.CameraBoardSocket.CAM_A, (960, 540), fault="offset-crop")
    used = first_frame_intrinsics(frame, ours)
    assert np.allclose(used.camera_matrix, frame.getTransformation().getIntrinsicMatrix())
    assert used.cx == pytest.approx(ours.cx - 96, abs=1) and "crops differently" in used.warnings[-1]


def test_the_camera_nodes_initial_control_locks_focus_and_exposure():
    from hecal.drivers.oak import auto_exposure_lock, lock_focus_and_exposure

    command = dai.CameraControl.Command
    control = lock_focus_and_exposure(dai.CameraControl(), 135)
    assert control.getCommand(command.AF_MODE) and control.autoFocusMode == dai.CameraControl.AutoFocusMode.OFF
    assert control.getCommand(command.MOVE_LENS) and control.getLensPosition() == 135
    assert not control.getCommand(command.AE_MANUAL)  # auto-exposure converges, then auto_exposure_lock()
    manual = lock_focus_and_exposure(dai.CameraControl(), 90, exposure_us=8000, iso=400)
    assert manual.getCommand(command.AE_MANUAL)
    assert manual.getExposureTime().total_seconds() == pytest.approx(0.008) and manual.getSensitivity() == 400
    lock = auto_exposure_lock()
    assert lock.getCommand(command.AE_LOCK) and lock.getCommand(command.AWB_LOCK)
    assert lock.aeLockMode and lock.awbLockMode


def test_the_first_grab_of_a_device_stream_runs_the_check(recording):
    """The driver's own grab on a device's first frame (a Camera node's queue, stood in for by
    fakes.oak.SensorQueue on a replay camera's running pipeline) refuses a bad ImgTransformation."""
    from hecal.fakes.oak import SensorQueue, sensor_frame

    calib = dai.CalibrationHandler(str(recording[1]))
    for fault, expected in ((None, None), ("invalid", "ImgTransformation is not valid")):
        with open_camera(replay_uri(recording)) as camera:
            camera._queue = SensorQueue([sensor_frame(calib, dai.CameraBoardSocket.CAM_A, SIZE, fault=fault)])
            camera._check_transform = True  # what a device's stream sets (_open_device)
            if expected is None:
                assert camera.grab().image.shape == (SIZE[1], SIZE[0], 3)
            else:
                with pytest.raises(DriverInitError, match=expected):
                    camera.grab()
