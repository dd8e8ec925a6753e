"""The UVC driver against video files (the same cv2.VideoCapture path a device takes) and a missing device."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from hecal.acquisition.devices import open_camera
from hecal.drivers.uvc import UVCCamera
from hecal.errors import BadInputError, BadInputFileError, DriverInitError, DriverOperationError, DriverTimeoutError
from hecal.vision.intrinsics import CameraIntrinsics, save_intrinsics

FPS = 30.0
SIZE = (320, 240)  # (width, height), px
N_FRAMES = 30


def index_of(image: np.ndarray) -> int:
    """Frame k of the recordings is uniformly grey 12 + 8 k (MJPG shifts it by ~2)."""
    return int(round((float(np.median(image)) - 12) / 8))


def write_video(path, size=SIZE, n=N_FRAMES):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, size)
    for k in range(n):
        writer.write(np.full((size[1], size[0], 3), 12 + 8 * k, np.uint8))
    writer.release()
    return path


def write_intrinsics(path, size=SIZE):
    w, h = size
    intrinsics = CameraIntrinsics([[1.2 * w, 0, w / 2 - 0.5], [0, 1.2 * w, h / 2 - 0.5], [0, 0, 1]],
                                  [-0.1, 0.02, 0.0, 0.0, 0.0], size)
    return save_intrinsics(path, intrinsics), intrinsics


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("uvc")
    video = write_video(folder / "recording.avi")
    calibration, intrinsics = write_intrinsics(folder / "cam.yaml")
    return video, calibration, intrinsics


def test_a_video_file_gives_newest_frames_with_increasing_timestamps(files):
    video, calibration, written = files
    with open_camera(f"uvc://{video}?intrinsics={calibration}") as camera:
        assert isinstance(camera, UVCCamera) and camera.is_file
        frames = [camera.grab()]
        for _ in range(5):
            frames.append(camera.grab(after_s=frames[-1].timestamp_s + 1e-6))
        intrinsics = camera.intrinsics()
    for frame in frames:
        assert frame.image.shape == (SIZE[1], SIZE[0], 3) and frame.image.dtype == np.uint8
    stamps = np.array([f.timestamp_s for f in frames])
    steps = np.diff(stamps)
    assert np.all(steps > 0) and np.all(steps < 2.0), steps  # the next frame (33 ms) or so, not the 5 s timeout
    indices = [index_of(f.image) for f in frames]
    loops = 1 + int((stamps[-1] - stamps[0]) * FPS / N_FRAMES)  # it loops once a second: wraps once per second
    assert sum(b <= a for a, b in zip(indices, indices[1:])) <= loops, indices  # in order
    np.testing.assert_array_equal(intrinsics.camera_matrix, written.camera_matrix)
    np.testing.assert_array_equal(intrinsics.dist_coeffs, written.dist_coeffs)
    assert intrinsics.image_size == SIZE


def test_grab_after_waits_for_a_frame_read_after_the_moment(files):
    video, calibration, _ = files
    with UVCCamera(str(video), intrinsics=calibration, fps=20.0) as camera:
        camera.grab()
        time.sleep(0.5)
        settled_at = camera.clock.now()
        frame = camera.grab(after_s=settled_at)
        waited = camera.clock.now() - settled_at
        assert frame.timestamp_s >= settled_at
        assert waited < 2.0  # the next frame (50 ms), not the 5 s timeout
        slept_from = camera.clock.now()
        time.sleep(0.5)
        newest = camera.grab()  # the newest frame (from the end of the sleep), never one from its start
        assert newest.timestamp_s > slept_from + 0.25, newest.timestamp_s - slept_from


def test_a_video_that_ends_stops_delivering(tmp_path, files):
    _, calibration, _ = files
    short = write_video(tmp_path / "short.avi", n=5)
    with UVCCamera(str(short), intrinsics=calibration, loop=False) as camera:
        camera.grab()
        with pytest.raises(DriverTimeoutError, match="the video ended: give loop=true"):
            camera.grab(after_s=camera.clock.now() + 1.0)


def test_missing_intrinsics_say_to_calibrate(files):
    video, _, _ = files
    with pytest.raises(BadInputError, match=r"needs intrinsics=PATH: a UVC camera has no factory calibration: "
                                            r"calibrate it") as info:
        open_camera(f"uvc://{video}")
    assert "\n" not in str(info.value)
    with pytest.raises(BadInputFileError, match="no such file"):
        open_camera(f"uvc://{video}?intrinsics={video.parent / 'nope.yaml'}")


def test_frames_of_another_size_than_the_intrinsics(tmp_path, files):
    video, _, _ = files
    other_aspect, _ = write_intrinsics(tmp_path / "wide.yaml", (640, 360))
    with pytest.raises(BadInputError, match=r"sends 320x240 px frames but the intrinsics are for 640x360 px "
                                            r"\(another aspect ratio"):
        open_camera(f"uvc://{video}?intrinsics={other_aspect}")
    double, big = write_intrinsics(tmp_path / "big.yaml", (640, 480))
    with pytest.raises(BadInputError, match="give rescale=true if this mode is a plain resize"):
        open_camera(f"uvc://{video}?intrinsics={double}")
    with open_camera(f"uvc://{video}?intrinsics={double}&rescale=true") as camera:
        scaled = camera.intrinsics()
    assert scaled.image_size == SIZE
    assert scaled.fx == pytest.approx(big.fx / 2)
    assert scaled.cx == pytest.approx((big.cx + 0.5) / 2 - 0.5)


def test_a_file_cannot_be_resized(files):
    video, calibration, _ = files
    for size in ("width=640&height=480", "width_px=640&height_px=480"):  # the old names and the new
        with pytest.raises(DriverInitError, match="sends 320x240 px, not the 640x480 px asked for: a video file "
                                                  "cannot be resized: drop width_px and height_px"):
            open_camera(f"uvc://{video}?intrinsics={calibration}&{size}")


def test_an_unopenable_device_or_file_is_a_quick_one_line_error(tmp_path, files):
    _, calibration, _ = files
    started = time.monotonic()
    with pytest.raises(DriverInitError, match=r"uvc://97 cannot be opened: check the index") as info:
        open_camera(f"uvc://97?intrinsics={calibration}")
    assert time.monotonic() - started < 5.0 and "\n" not in str(info.value)
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video" * 10)
    with pytest.raises(DriverInitError, match="cannot be opened: is it a video"):
        open_camera(f"uvc://{junk}?intrinsics={calibration}")
    with pytest.raises(BadInputFileError, match="no such video file"):
        open_camera(f"uvc://{tmp_path / 'missing.avi'}?intrinsics={calibration}")
    with pytest.raises(BadInputError, match="give a device index"):
        open_camera(f"uvc://?intrinsics={calibration}")


def test_a_closed_camera_says_so(files):
    video, calibration, _ = files
    camera = open_camera(f"uvc://{video}?intrinsics={calibration}")
    camera.close()
    with pytest.raises(DriverOperationError, match="is closed: open it again"):
        camera.grab()


def open_fake_device(monkeypatch, files, **modes):
    """uvc://0 on a fake device (the recording, with a device's focus and exposure controls)."""
    from hecal.fakes.uvc import FakeUVCDevice

    video, calibration, _ = files
    factory = FakeUVCDevice.factory(video, **modes)
    monkeypatch.setattr(UVCCamera, "capture_factory", factory)
    return open_camera(f"uvc://0?intrinsics={calibration}"), factory


def test_a_device_has_autofocus_and_auto_exposure_turned_off_and_read_back(monkeypatch, files):
    camera, factory = open_fake_device(monkeypatch, files)
    with camera:
        assert not camera.is_file and camera.controls == {"autofocus": "off", "auto-exposure": "off"}
        assert camera.warnings == []
        device = factory.last
        assert (cv2.CAP_PROP_AUTOFOCUS, 0.0) in device.sets and (cv2.CAP_PROP_AUTO_EXPOSURE, 1.0) in device.sets
        assert device.get(cv2.CAP_PROP_AUTOFOCUS) == 0 and device.get(cv2.CAP_PROP_AUTO_EXPOSURE) == 1
        assert camera.grab().image.shape == (SIZE[1], SIZE[0], 3)


@pytest.mark.parametrize("modes, control, why", [
    ({"autofocus": "ignored"}, "autofocus", "it still reads 1 after being set off"),
    ({"auto_exposure": "absent"}, "auto-exposure", "the camera offers no such control"),
])
def test_a_control_that_cannot_be_locked_is_a_warning_about_the_intrinsics(monkeypatch, files, modes, control, why):
    camera, _ = open_fake_device(monkeypatch, files, **modes)
    with camera:
        assert camera.controls[control] == why
        (warning,) = camera.warnings
        assert f"{control} could not be turned off ({why})" in warning
        assert "intrinsics cannot be trusted across stations" in warning and "v4l2-ctl -d /dev/video0" in warning
        assert "\n" not in warning
