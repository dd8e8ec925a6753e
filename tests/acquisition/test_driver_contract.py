"""One contract for every arm and every camera driver, like python-can's back-to-back bus tests.

Each backend is opened by URI as a user would: the pure simulations (``sim://``), and the real drivers
against fakes that speak the device's protocol (``ur://`` through ur_rtde to the fake UR controller,
``ptu://`` through pyserial to a fake unit on a pty, ``oak://`` through depthai's host-only replay,
``uvc://`` through OpenCV on a video file). On hardware the same tests run against the real device
when ``HECAL_TEST_UR=HOST``, ``HECAL_TEST_PTU=PORT`` or ``HECAL_TEST_OAK=1`` is set: the arm moves
only a few centimetres / degrees from where it stands (the stations are relative to its pose).
"""

from __future__ import annotations

import math
import os

import cv2
import depthai as dai
import numpy as np
import pytest

from hecal.acquisition.devices import Arm, Camera, open_arm, open_camera
from hecal.errors import BadInputError
from hecal.fakes.cell import reset_cells
from hecal.fakes.ptu import FakePTU
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, transform_distance
from hecal.vision.intrinsics import CameraIntrinsics, save_intrinsics

ARMS = ["sim", "sim-ptu", "ur-fake", "ptu-fake"] + (["ur-hardware"] if os.environ.get("HECAL_TEST_UR") else []) + (
    ["ptu-hardware"] if os.environ.get("HECAL_TEST_PTU") else [])
CAMERAS = ["sim", "oak-replay", "uvc-file"] + (["oak-hardware"] if os.environ.get("HECAL_TEST_OAK") else [])
#: How far the settled pose may be from the station: the worst device's repeatability and reading
#: (the simulated arm's accuracy error is 0.5 mm).
SETTLE_TOLERANCE_M, SETTLE_TOLERANCE_RAD = 1.5e-3, 3e-3


@pytest.fixture(scope="module")
def ur_controller():
    with FakeURController(time_scale=8) as ur:
        yield ur


@pytest.fixture(params=ARMS)
def arm_uri(request):
    kind = request.param
    if kind == "sim":
        reset_cells()
        yield "sim://?settle_delay=0.02"
    elif kind == "sim-ptu":
        reset_cells()
        yield "sim://?kind=ptu&settle_delay=0.02"
    elif kind == "ur-fake":
        yield request.getfixturevalue("ur_controller").uri + "?speed_m_s=0.25&accel_m_s2=0.5&settle_delay_s=0.02"
    elif kind == "ptu-fake":
        with FakePTU() as ptu:
            yield ptu.uri
    elif kind == "ur-hardware":
        yield f"ur://{os.environ['HECAL_TEST_UR']}?speed_m_s=0.05"
    else:
        yield f"ptu://{os.environ['HECAL_TEST_PTU']}"


def nearby_stations(arm: Arm) -> list[np.ndarray]:
    """Three stations a few cm / degrees from where the arm stands (safe on hardware)."""
    here = arm.read_pose()
    if hasattr(arm, "pan_tilt_pose"):
        pan, tilt = arm.joints_of(here)
        return [arm.pan_tilt_pose(pan + dp, tilt + dt) for dp, dt in ((0.05, 0.0), (-0.04, 0.03), (0.0, -0.03))]
    steps = [([0.02, 0.0, 0.0], [0.05, 0.0, 0.0]), ([0.0, -0.02, 0.01], [0.0, -0.05, 0.03]),
             ([-0.01, 0.01, -0.01], [0.0, 0.04, -0.05])]
    return [here @ make_transform(matrix_from_rotvec(w), t) for t, w in steps]


def test_an_arm_reads_a_valid_flange_pose(arm_uri):
    with open_arm(arm_uri) as arm:
        pose = arm.read_pose()
        assert pose.shape == (4, 4)
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6)
        assert np.allclose(pose[3], [0, 0, 0, 1])
        assert np.linalg.norm(pose[:3, 3]) < 3.0  # metres, not millimetres


def test_an_arm_reads_its_joints_with_its_pose(arm_uri):
    """Six joints for a UR arm, pan and tilt for a pan-tilt unit, in radians (a driver that cannot read
    them returns None; every backend here can)."""
    with open_arm(arm_uri) as arm:
        arm.read_pose()
        joints = arm.read_joints()
        assert joints is not None and joints.shape == ((2,) if arm.pan_tilt is not None else (6,))
        assert np.all(np.abs(joints) <= 2 * np.pi + 1e-9)


def test_an_arm_checks_the_whole_plan_and_moves_to_each_station(arm_uri):
    with open_arm(arm_uri) as arm:
        stations = nearby_stations(arm)
        assert arm.check_plan(stations) == []
        for station in stations:
            settled = arm.move_to(station)
            rotation, translation = transform_distance(settled, station)
            assert translation < SETTLE_TOLERANCE_M and rotation < SETTLE_TOLERANCE_RAD
            again = arm.read_pose()
            assert transform_distance(again, settled)[1] < 1e-4  # it stays where it settled


def test_an_arm_refuses_an_unreachable_station_with_one_line_before_moving(arm_uri):
    with open_arm(arm_uri) as arm:
        here = arm.read_pose()
        if hasattr(arm, "pan_tilt_pose"):
            pan, tilt = arm.joints_of(here)
            far = arm.pan_tilt_pose(pan, tilt + math.radians(170))  # past any tilt limit
        else:
            far = make_transform(here[:3, :3], here[:3, 3] + [4.0, 0.0, 0.0])  # 4 m away
        problems = arm.check_plan([here, far])
        assert len(problems) == 1 and problems[0].startswith("station 1: ")
        assert "\n" not in problems[0]
        with pytest.raises(Exception, match="^station not reachable: ") as refused:  # DriverOperationError
            arm.move_to(far)
        assert "\n" not in str(refused.value)
        assert transform_distance(arm.read_pose(), here)[1] < 1e-3  # nothing moved


def test_an_arm_stops_and_closes_without_raising_twice(arm_uri, caplog):
    arm = open_arm(arm_uri)
    here = arm.read_pose()
    arm.stop()
    arm.stop()
    assert transform_distance(arm.read_pose(), here)[1] < 1e-4  # a stop at rest moves nothing
    arm.close()
    arm.close()
    # stop() never raises: a failed stop is only an error in the log ("stopping the arm failed"), like a failed close
    problems = [f"{r.name}: {r.getMessage()}" for r in caplog.records if r.levelno >= 30]  # logging.WARNING
    assert problems == []


@pytest.mark.parametrize("bad", ["speed=99", "colour=red", "settle_delay=0.1&settle_delay_s=0.1"])
def test_an_arm_refuses_bad_options_with_one_line(arm_uri, bad):
    joiner = "&" if "?" in arm_uri else "?"
    with pytest.raises(BadInputError) as caught:
        open_arm(arm_uri + joiner + bad)
    assert "\n" not in str(caught.value)


# ============================================================================================ cameras
@pytest.fixture(scope="module")
def media(tmp_path_factory):
    """A short MJPG video, its intrinsics as an OpenCV file and as a depthai calibration JSON."""
    folder = tmp_path_factory.mktemp("media")
    size = (320, 240)
    video = folder / "frames.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    for k in range(30):
        image = np.full((size[1], size[0], 3), 40 + 5 * k, np.uint8)
        cv2.circle(image, (160, 120), 40, (255, 255, 255), -1)
        writer.write(image)
    writer.release()
    matrix = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    intrinsics = folder / "camera.yaml"
    save_intrinsics(intrinsics, CameraIntrinsics(matrix, np.zeros(5), size))
    calibration = dai.CalibrationHandler()
    calibration.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, matrix.tolist(), *size)
    calibration.setDistortionCoefficients(dai.CameraBoardSocket.CAM_A, [0.0] * 14)
    calibration_file = folder / "calibration.json"
    assert calibration.eepromToJsonFile(calibration_file)
    return video, intrinsics, calibration_file


@pytest.fixture(params=CAMERAS)
def camera_uri(request, media):
    video, intrinsics, calibration = media
    kind = request.param
    if kind == "sim":
        reset_cells()
        return "sim://"
    if kind == "oak-replay":
        return f"oak://?replay={video}&calibration={calibration}"
    if kind == "uvc-file":
        return f"uvc://{video}?intrinsics={intrinsics}"
    return "oak://"


def test_a_camera_gives_intrinsics_matching_its_frames(camera_uri):
    with open_camera(camera_uri) as camera:
        intrinsics = camera.intrinsics()
        assert isinstance(intrinsics, CameraIntrinsics)
        frame = camera.grab()
        assert frame.image.dtype == np.uint8 and frame.image.ndim in (2, 3)
        assert (frame.image.shape[1], frame.image.shape[0]) == tuple(intrinsics.image_size)
        assert intrinsics.camera_matrix[0, 0] > 0 and np.isfinite(intrinsics.camera_matrix).all()


def test_a_camera_gives_a_frame_exposed_after_the_moment_asked(camera_uri):
    with open_camera(camera_uri) as camera:
        first = camera.grab()
        moment = camera.clock.now()
        later = camera.grab(after_s=moment)
        assert later.timestamp_s >= moment
        assert later.timestamp_s >= first.timestamp_s


def test_a_camera_closes_twice_and_refuses_bad_options(camera_uri):
    camera: Camera = open_camera(camera_uri)
    camera.close()
    camera.close()
    joiner = "&" if "?" in camera_uri else "?"
    with pytest.raises(BadInputError, match="unknown option"):
        open_camera(camera_uri + joiner + "colour=red")
