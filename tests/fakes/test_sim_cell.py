"""Tests of hecal.fakes.cell: the simulated cell, arm, pan-tilt unit and camera share one truth.

Expectations come from the world's own numbers (speeds, noise sigmas, settle constants) and from
OpenCV (the detector and projectPoints of the true target2cam), never from earlier runs.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
import yaml

from hecal.acquisition.devices import open_arm, open_camera
from hecal.cell import world as cell_world
from hecal.errors import BadInputError, BadInputFileError, DriverOperationError
from hecal.fakes import cell as sim
from hecal.fakes.render import project_points
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, rotvec_from_matrix, transform_distance
from hecal.vision.detect import TargetDetector

QUIET = {"robot": {"accuracy_m": 0.0, "accuracy_rad": 0.0, "repeatability_m": 0.0, "repeatability_rad": 0.0,
                   "encoder_noise_m": 0.0, "encoder_noise_rad": 0.0}}


pytestmark = pytest.mark.usefixtures("fresh_cells")  # tests/conftest.py: every test on new simulated cells


def write_world(tmp_path, overrides: dict, name: str = "world.yaml") -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"schema_version": 1, **overrides}), encoding="utf-8")
    return str(path)


def merged(*parts: dict) -> dict:
    out: dict = {}
    for part in parts:
        for key, value in part.items():
            out[key] = {**out.get(key, {}), **value} if isinstance(value, dict) else value
    return out


def view(tilt_axis_angle_rad: float, tilt_rad: float, roll_rad: float, distance_m: float) -> np.ndarray:
    """``cam2target``: the camera ``distance_m`` from the target centre, tilted about an in-plane axis."""
    axis = np.array([math.cos(tilt_axis_angle_rad), math.sin(tilt_axis_angle_rad), 0.0])
    roll = make_transform(matrix_from_rotvec([0.0, 0.0, roll_rad]), np.zeros(3))
    return make_transform(matrix_from_rotvec(axis * tilt_rad), np.zeros(3)) @ make_transform(
        np.eye(3), [0.0, 0.0, -distance_m]) @ roll


def random_stations(cell, n: int, rng) -> list[np.ndarray]:
    """Reachable stations of ``cell`` whose camera looks at the target (tilt <= 35 deg, 0.35..0.5 m)."""
    stations = []
    while len(stations) < n:
        g = cell.gripper2base_for_view(view(rng.uniform(0, 2 * np.pi), rng.uniform(0, 0.6), rng.uniform(-1, 1),
                                            rng.uniform(0.35, 0.5)))
        if cell.world.robot.reach.problem(g) is None:
            stations.append(g)
    return stations


# ------------------------------------------------------------------------------------------ world
def test_default_world_loads():
    world = cell_world.load_world()
    assert world.setup == "eye-in-hand"
    assert world.target.type == "charuco" and (world.target.columns, world.target.rows) == (8, 6)
    assert world.target.square_size_m == pytest.approx(0.03)
    intr = world.intrinsics()
    assert intr.image_size == (1280, 800) and 0 < abs(intr.dist_coeffs[0]) < 0.2
    for name in ("cam2gripper", "target2base", "cam2base", "target2gripper"):
        m = getattr(world, name)
        assert m.shape == (4, 4) and np.allclose(m[:3, :3].T @ m[:3, :3], np.eye(3))
    r = world.robot
    assert r.repeatability_m == pytest.approx(3e-5) and r.accuracy_m == pytest.approx(5e-4)
    assert r.encoder_noise_m < r.repeatability_m < r.accuracy_m
    # The target fills a good part of the image at 0.35..0.5 m: its width is 40..65 % of the image.
    width_px = world.target.pattern_size_m[0] * intr.fx / np.array([0.5, 0.35])
    assert np.all(width_px > 0.3 * 1280) and np.all(width_px < 0.65 * 1280)
    assert yaml.safe_load(yaml.safe_dump(world.to_dict()))["schema_version"] == 1


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("kind", ["arm", "ptu"])
def test_home_is_reachable_and_sees_the_target(setup, kind):
    arm = open_arm(f"sim://?setup={setup}&kind={kind}")
    camera = open_camera(f"sim://?setup={setup}&kind={kind}")
    assert arm.cell is camera.cell and arm.check_station(arm.cell.home) is None
    detection = TargetDetector(arm.cell.target).detect(camera.grab().image)
    assert len(detection) >= 30  # of the board's 35 inner corners


def test_a_partial_world_keeps_the_default_for_the_rest(tmp_path):
    world = cell_world.load_world(write_world(tmp_path, {"robot": {"repeatability_m": 1e-4}, "setup": "eye-to-hand"}))
    default = cell_world.load_world()
    assert world.robot.repeatability_m == 1e-4 and world.setup == "eye-to-hand"
    assert world.robot.accuracy_m == default.robot.accuracy_m
    assert np.array_equal(world.cam2base, default.cam2base)


def test_poses_as_4x4_matrices(tmp_path):
    pose = make_transform(matrix_from_rotvec([0.1, 0.2, 0.3]), [0.01, 0.02, 0.03])
    world = cell_world.load_world(write_world(tmp_path, {"eye_in_hand": {"cam2gripper": pose.tolist()}}))
    assert np.allclose(world.cam2gripper, pose)


SCALED = (make_transform(1.05 * np.eye(3), [0.0, 0.0, 0.05])).tolist()
BAD_WORLDS = [
    ({"schema_version": 2}, "schema_version 2 was written by a newer hecal: upgrade"),
    ({"schema_version": None}, "schema_version is missing"),
    ({"schema_version": "one"}, "schema_version = 'one'"),
    ({"camera": {"fxx": 900}}, "unknown key 'camera.fxx'"),
    ({"cameras": {}}, "unknown key 'cameras'"),
    ({"robot": {"reach_max_mm": 850}}, "(lengths are metres"),
    ({"robot": {"accuracy_m": float("nan")}}, "robot.accuracy_m = nan: nan must be a finite number"),
    ({"robot": {"repeatability_m": -1e-5}}, "robot.repeatability_m = -1e-05: -1e-05 must be >= 0"),
    ({"robot": {"reach_min_m": 0.9}}, "robot.reach_min_m = 0.9 must be below reach_max_m"),
    ({"robot": {"workspace_min_m": [0, 0]}}, "robot.workspace_min_m = [0, 0]: has 2 values, expected 3"),
    ({"camera": {"fx": -905}}, "camera.fx = -905: -905 must be > 0"),
    ({"camera": {"width": True}}, "camera.width = True: True is not a number"),
    ({"camera": {"width": 1280.5}}, "camera.width = 1280.5: 1280.5 must be a whole number"),
    ({"camera": {"cx": 5000}}, "camera: principal point"),
    ({"camera": {"dist": [0.1, 0.0, 0.0]}}, "camera.dist = [0.1, 0.0, 0.0]: has 3 values"),
    ({"camera": {"vignetting": 2}}, "camera.vignetting = 2: 2 must be <= 1"),
    ({"eye_in_hand": {"cam2gripper": SCALED}}, "eye_in_hand.cam2gripper = [[1.05,"),
    ({"eye_in_hand": {"cam2gripper": [0, 0, 0.1, 0, 0, 90]}}, "longer than 2 pi: rx, ry, rz are radians"),
    ({"eye_to_hand": {"cam2base": [0, 0, 0.1]}}, "eye_to_hand.cam2base = [0, 0, 0.1]: has 3 values, expected 6"),
    ({"eye_to_hand": "none"}, "eye_to_hand must be a mapping"),
    ({"pan_tilt": {"tilt_limits_rad": [1.0, -1.0]}}, "pan_tilt.tilt_limits_rad = [1.0, -1.0]: [1, -1] must be"),
    ({"setup": "eye_in_hand"}, "setup = 'eye_in_hand': 'eye_in_hand' must be eye-in-hand or eye-to-hand"),
    ({"target": {"type": "charuco", "square_size_m": 0.02, "marker_size_m": 0.03}}, "target: marker_size_m"),
    ({"target": {"square_size": 30}}, "target: unknown field(s) square_size"),
]


@pytest.mark.parametrize("overrides, says", BAD_WORLDS)
def test_bad_worlds_are_one_line_errors_naming_file_and_key(tmp_path, overrides, says):
    path = tmp_path / "cell.yaml"
    data = {"schema_version": 1, **overrides}
    if data["schema_version"] is None:
        del data["schema_version"]
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(BadInputFileError) as info:
        cell_world.load_world(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert says in message
    if "orthonormal" in says or "[[1.05," in says:
        assert "not orthonormal" in message


def test_unreadable_world_files(tmp_path):
    with pytest.raises(BadInputFileError, match="world file not found"):
        cell_world.load_world(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("schema_version: 1\ncamera: [1, 2\n", encoding="utf-8")
    with pytest.raises(BadInputFileError, match=r"bad.yaml, line \d+: not valid YAML"):
        cell_world.load_world(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n", encoding="utf-8")
    with pytest.raises(BadInputFileError, match="must be a mapping of sections"):
        cell_world.load_world(tmp_path / "list.yaml")


# ------------------------------------------------------------------------------------------ motion
def test_a_move_takes_distance_over_speed_in_simulated_time_only():
    arm = open_arm("sim://?speed=0.1")
    cell = arm.cell
    start = cell.home
    station = start.copy()
    station[:3, 3] += [0.12, -0.16, 0.0]  # 0.2 m, no rotation
    t0 = cell.clock.now()
    wall = time.perf_counter()
    settled = arm.move_to(station)
    wall = time.perf_counter() - wall
    assert cell.move_end_s - t0 == pytest.approx(0.2 / 0.1, rel=1e-9)
    assert cell.clock.now() - t0 > 2.0 + arm.settle_delay_s  # the move, settling, then the delay
    assert wall < 2.0  # measured 0.02 s; less than the simulated time just asserted: nothing waited for real
    assert transform_distance(settled, station)[1] < 3e-3
    # Rotation interpolated on the geodesic: halfway through a pure rotation the flange is turned half.
    turned = station @ make_transform(matrix_from_rotvec([0.0, 0.0, 0.4]), np.zeros(3))
    t0 = cell.clock.now()
    duration = cell.start_move(turned, 0.1, 0.5)
    assert duration == pytest.approx(0.4 / 0.5)
    cell.clock.sleep(duration / 2)
    assert cell.is_moving()
    halfway = cell.true_gripper2base()
    assert np.allclose(rotvec_from_matrix(station[:3, :3].T @ halfway[:3, :3]), [0, 0, 0.2], atol=1e-9)
    assert np.allclose(halfway[:3, 3], station[:3, 3])
    cell.clock.sleep(duration)
    assert not cell.is_moving() and cell.clock.now() - t0 == pytest.approx(1.5 * duration)


def test_settle_ringing_then_settled_within_the_tolerance(tmp_path):
    world = write_world(tmp_path, merged(QUIET, {"settle": {"lag_time_constant_s": 0.0}}))
    arm = open_arm(f"sim://?world={world}")
    cell, settle = arm.cell, arm.cell.world.settle
    station = cell.home.copy()
    station[:3, 3] += [0.0, 0.1, 0.0]
    arm._move(station, arm.speed_m_s, arm.accel_m_s2)
    cell.clock.sleep(cell.move_end_s - cell.clock.now() + 1e-12)
    assert not arm._is_moving()
    quarter = 1 / (4 * settle.ring_frequency_hz)
    cell.clock.sleep(quarter)  # the first peak of the ringing
    offset = transform_distance(arm.read_pose(), station)[1]
    expected = settle.ring_amplitude_m * math.exp(-quarter / settle.ring_decay_s)
    assert offset == pytest.approx(expected, rel=1e-6)
    assert offset > 2 * arm.settle_tolerance_m
    # The base class waits the ringing out: settled within its tolerance of the true final pose.
    settled = arm.wait_settled()
    rot, trans = transform_distance(settled, station)
    assert trans < arm.settle_tolerance_m and rot < arm.settle_tolerance_rad
    assert transform_distance(cell.true_gripper2base(), station)[1] < arm.settle_tolerance_m


def test_settle_lag_of_the_reported_pose(tmp_path):
    world = write_world(tmp_path, merged(QUIET, {"settle": {"ring_amplitude_m": 0.0, "ring_amplitude_rad": 0.0}}))
    arm = open_arm(f"sim://?world={world}")
    cell, tau = arm.cell, arm.cell.world.settle.lag_time_constant_s
    station = cell.home.copy()
    station[:3, 3] += [0.1, 0.0, 0.0]
    duration = cell.start_move(station, 0.1, 0.5)
    cell.clock.sleep(duration)
    assert not cell.is_moving()
    lag = transform_distance(arm.read_pose(), station)[1]
    assert lag == pytest.approx(0.1 * tau / duration * (1 - math.exp(-duration / tau)), rel=1e-6)
    assert np.allclose(cell.true_gripper2base(), station)  # the flange itself is there
    cell.clock.sleep(tau)
    assert transform_distance(arm.read_pose(), station)[1] == pytest.approx(lag / math.e, rel=1e-6)


def test_settled_pose_in_the_default_world_is_the_truth_plus_the_modelled_errors():
    arm = open_arm("sim://?seed=5")
    cell, robot = arm.cell, arm.cell.world.robot
    for station in random_stations(cell, 5, np.random.default_rng(1)):
        settled = arm.move_to(station)
        v, omega = cell.systematic_error(station)
        expected = make_transform(station[:3, :3] @ matrix_from_rotvec(omega), station[:3, 3] + v)
        rot, trans = transform_distance(settled, expected)
        # What is left: this move's repeatability, a read's encoder noise, the settle tolerance.
        assert trans < arm.settle_tolerance_m + 4 * (robot.repeatability_m + robot.encoder_noise_m)
        assert rot < arm.settle_tolerance_rad + 4 * (robot.repeatability_rad + robot.encoder_noise_rad)
        assert transform_distance(cell.true_gripper2base(), station)[1] < 1e-5


def test_a_move_solves_the_arms_inverse_kinematics_twice_not_at_every_read(monkeypatch):
    arm = open_arm("sim://?seed=5")
    cell = arm.cell
    error = cell._accuracy.error
    solved = []
    encoder_joints = error.encoder_joints
    monkeypatch.setattr(error, "encoder_joints", lambda *a: solved.append(1) or encoder_joints(*a))
    stations = random_stations(cell, 3, np.random.default_rng(2))
    reads = 0
    for station in stations:
        cell.start_move(station, 0.25, 0.5)
        while cell.is_moving() or cell.clock.now() < cell.move_end_s + 0.5:
            cell.reported_gripper2base()
            reads += 1
            cell.clock.sleep(0.01)
        # at rest the error is the exact one at the station
        settled = cell.reported_gripper2base(noise=False)
        v, omega = cell.systematic_error(station)
        repeat = cell._segment.error_after
        expected = make_transform(station[:3, :3] @ matrix_from_rotvec(omega + repeat[3:]),
                                  station[:3, 3] + v + repeat[:3])
        assert transform_distance(settled, expected)[1] < 1e-6
    assert reads > 100 and len(solved) <= 2 * len(stations) + 1, (reads, len(solved))


def rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def test_reported_pose_errors_match_accuracy_and_repeatability():
    cell = sim.SimulatedCell(seed=11)
    robot = cell.world.robot

    def visit(pose):
        cell.start_move(pose, 0.25, 0.5)
        cell.clock.sleep(cell.move_end_s - cell.clock.now() + 2.0)
        return cell.reported_gripper2base(), cell.true_gripper2base()

    # Over many poses: the systematic error dominates, RMS magnitude sqrt(acc^2 + rep^2 + enc^2).
    trans, rot = [], []
    for station in random_stations(cell, 200, np.random.default_rng(2)):
        reported, true = visit(station)
        r, t = transform_distance(reported, true)
        rot.append(r)
        trans.append(t)
    expected_m = math.hypot(robot.accuracy_m, robot.repeatability_m, robot.encoder_noise_m)
    expected_rad = math.hypot(robot.accuracy_rad, robot.repeatability_rad, robot.encoder_noise_rad)
    assert rms(trans) == pytest.approx(expected_m, rel=0.25)
    assert rms(rot) == pytest.approx(expected_rad, rel=0.25)

    # The same pose again and again: the same systematic error, and a spread of the repeatability.
    station, elsewhere = random_stations(cell, 2, np.random.default_rng(3))
    offsets = []
    for _ in range(60):
        visit(elsewhere)
        reported, true = visit(station)
        offsets.append(np.concatenate([reported[:3, 3] - true[:3, 3],
                                       rotvec_from_matrix(true[:3, :3].T @ reported[:3, :3])]))
    offsets = np.array(offsets)
    spread = offsets - offsets.mean(axis=0)
    assert rms(np.linalg.norm(spread[:, :3], axis=1)) == pytest.approx(
        math.hypot(robot.repeatability_m, robot.encoder_noise_m), rel=0.3)
    assert rms(np.linalg.norm(spread[:, 3:], axis=1)) == pytest.approx(
        math.hypot(robot.repeatability_rad, robot.encoder_noise_rad), rel=0.3)
    v, omega = cell.systematic_error(station)
    assert np.linalg.norm(offsets[:, :3].mean(axis=0) - v) < 3 * robot.repeatability_m / math.sqrt(60)
    assert np.linalg.norm(offsets[:, 3:].mean(axis=0) - omega) < 3 * robot.repeatability_rad / math.sqrt(60)


def test_same_seed_same_cell_history():
    def history(seed):
        sim.reset_cells()
        arm = open_arm(f"sim://?seed={seed}")
        return np.stack([arm.move_to(s) for s in random_stations(arm.cell, 3, np.random.default_rng(4))])

    assert np.array_equal(history(7), history(7))
    assert not np.allclose(history(7), history(8), atol=1e-7, rtol=0)


# ------------------------------------------------------------------------------------------ faults
def plan(cell, n: int = 6) -> list[np.ndarray]:
    return random_stations(cell, n, np.random.default_rng(5))


def test_protective_stop_fires_at_its_station_and_stops_the_arm():
    arm = open_arm("sim://?fault=protective-stop@3")
    cell = arm.cell
    stations = plan(cell)
    assert arm.check_plan(stations) == []
    for k in range(3):
        arm.move_to(stations[k])
    t0 = cell.clock.now()
    with pytest.raises(DriverOperationError) as info:
        arm.move_to(stations[3])
    assert str(info.value) == "protective stop at station 3: clear it on the pendant, then resume"
    assert not cell.is_moving()
    # It stopped halfway along the move from station 2 to station 3 (FAULT_AT_FRACTION).
    a, b = stations[2], stations[3]
    omega = rotvec_from_matrix(a[:3, :3].T @ b[:3, :3])
    duration = max(np.linalg.norm(b[:3, 3] - a[:3, 3]) / arm.speed_m_s, np.linalg.norm(omega) / 0.5)
    assert cell.move_end_s - t0 == pytest.approx(sim.FAULT_AT_FRACTION * duration)
    stopped = cell.true_gripper2base(cell.move_end_s)
    assert np.allclose(stopped[:3, 3], (a[:3, 3] + b[:3, 3]) / 2, atol=1e-9)
    assert np.allclose(stopped[:3, :3], a[:3, :3] @ matrix_from_rotvec(omega / 2), atol=1e-9)
    cell.clock.sleep(5.0)
    assert np.allclose(cell.true_gripper2base(), stopped, atol=1e-6)  # still there
    with pytest.raises(DriverOperationError, match="protective stop of station 3 is still active"):
        arm.move_to(stations[4])
    assert arm.read_pose().shape == (4, 4)  # the controller still reports
    arm.clear_fault()
    assert transform_distance(arm.move_to(stations[3]), stations[3])[1] < 3e-3


def test_disconnect_fires_at_its_station(caplog):
    arm = open_arm("sim://?fault=disconnect@1")
    stations = plan(arm.cell)
    arm.move_to(stations[0])
    with pytest.raises(DriverOperationError) as info:
        arm.move_to(stations[1])
    message = str(info.value)
    assert message.startswith("connection to the controller lost at station 1: ") and message.endswith("then resume")
    assert "\n" not in message and not arm.cell.is_moving()
    assert "stopping the arm failed" in caplog.text  # the stop could not be sent; the base class logged it
    with pytest.raises(DriverOperationError, match="connection to the controller lost"):
        arm.read_pose()


def test_unreachable_stations_are_reported_before_any_motion():
    arm = open_arm("sim://?fault=unreachable@2")
    cell, robot = arm.cell, arm.cell.world.robot
    stations = plan(cell, 5)
    far = cell.home.copy()
    far[:3, 3] = [0.9, 0.1, 0.3]
    near = cell.home.copy()
    near[:3, 3] = [0.05, 0.05, 0.15]
    low = cell.home.copy()
    low[:3, 3] = [0.5, 0.0, robot.floor_z_m - 0.01]
    up = make_transform(matrix_from_rotvec([0.0, 0.3, 0.0]), [0.4, 0.0, 0.4])  # tool z 73 deg above horizontal
    stations += [far, near, low, up]
    before = (cell.clock.now(), cell.moves)
    problems = arm.check_plan(stations)
    assert (cell.clock.now(), cell.moves) == before
    assert problems == [
        "station 2: station 2 is unreachable (injected fault unreachable@2)",
        "station 5: the flange would be 0.954 m from the base origin, beyond the reach of 0.850 m",
        "station 6: the flange would be 0.166 m from the base origin, inside the minimum reach 0.200 m "
        "(too close to the base)",
        f"station 7: the flange would be at z = 0.040 m, below the floor at z = {robot.floor_z_m:.3f} m",
        "station 8: the tool z axis would point 73 deg above the horizontal, more than the wrist allows (60 deg)",
    ]
    low_ceiling = cell_world.RobotModel(**{**vars(robot), "workspace_max_m": (0.85, 0.85, 0.3)})
    assert low_ceiling.reach.problem(cell.home).endswith(
        "outside the workspace box [-0.85, -0.85, -0.1] .. [0.85, 0.85, 0.3] m")
    # move_to refuses before moving; the injected station is the arm's third move.
    with pytest.raises(DriverOperationError, match="station not reachable: the flange would be 0.954 m"):
        arm.move_to(far)
    assert cell.moves == 0
    arm.move_to(stations[0])
    arm.move_to(stations[1])
    with pytest.raises(DriverOperationError, match=r"unreachable \(injected fault unreachable@2\)"):
        arm.move_to(stations[2])
    assert cell.moves == 2


# ------------------------------------------------------------------------------------------ camera
@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_frames_show_the_target_where_the_true_pose_projects_it(setup):
    arm = open_arm(f"sim://?setup={setup}&seed=2")
    camera = open_camera(f"sim://?setup={setup}&seed=2")
    cell, intr = arm.cell, camera.intrinsics()
    detector = TargetDetector(cell.target)
    views = [view(0.3, 0.5, 0.6, 0.42), view(2.4, 0.35, -0.7, 0.38), view(4.2, 0.55, 0.1, 0.48)]
    medians = []
    for cam2target in views:
        station = cell.gripper2base_for_view(cam2target)
        arm.move_to(station)
        frame = camera.grab(after_s=cell.clock.now())
        assert frame.timestamp_s >= cell.clock.now() - 1 / cell.world.camera.frame_rate_hz
        detection = detector.detect(frame.image)
        assert len(detection) >= 30
        truth = project_points(detection.object_points, cell.true_target2cam(frame.timestamp_s),
                               intr.camera_matrix, intr.dist_coeffs)
        medians.append(float(np.median(np.linalg.norm(detection.image_points - truth, axis=1))))
        # At rest the flange is where it was sent (the ringing has died down).
        assert transform_distance(cell.true_target2cam(frame.timestamp_s), invert(cam2target))[1] < 1e-4
    assert max(medians) < 0.3, medians


def test_frames_are_deterministic_per_seed_and_index():
    def frames(seed):
        sim.reset_cells()
        camera = open_camera(f"sim://?seed={seed}")
        first = camera.grab()
        camera.clock.sleep(0.1)
        return first, camera.grab()

    (a0, a1), (b0, b1) = frames(4), frames(4)
    assert np.array_equal(a0.image, b0.image) and np.array_equal(a1.image, b1.image)
    assert a0.timestamp_s == 0.0 and a1.timestamp_s == pytest.approx(3 / 30)
    assert not np.array_equal(a0.image, a1.image)  # fresh noise each frame


def test_a_camera_behind_the_target_sees_the_background():
    cell = sim.SimulatedCell()
    flipped = cell.gripper2base_for_view(make_transform(matrix_from_rotvec([np.pi, 0, 0]), [0, 0, 0.4]))
    cell._segment = sim._Segment(flipped, flipped, 0.0, 0.0, np.zeros(6), np.zeros(6), np.zeros(6))
    image = cell.render(0)
    background = cell.world.camera.background * cell.world.camera.exposure
    assert abs(float(image.mean()) - background) < 1.0


# ------------------------------------------------------------------------------------------ URIs
def test_arm_and_camera_opened_apart_share_one_cell():
    arm, camera = open_arm("sim://?seed=3"), open_camera("sim://?seed=3")
    assert isinstance(arm, sim.SimulatedArm) and isinstance(camera, sim.SimulatedCamera)
    assert arm.cell is camera.cell and arm.clock is camera.clock
    assert open_arm("sim://?seed=4").cell is not arm.cell
    assert open_camera("sim://?seed=3&setup=eye-in-hand").cell is arm.cell  # the world's default setup
    station = random_stations(arm.cell, 1, np.random.default_rng(6))[0]
    arm.move_to(station)
    cam2gripper, target2base = arm.cell.truth()
    assert np.allclose(camera.cell.true_target2cam(), invert(station @ cam2gripper) @ target2base, atol=1e-6)
    sim.reset_cells()
    assert open_arm("sim://?seed=3").cell is not arm.cell


@pytest.mark.parametrize("uri, says", [
    ("sim://?bogus=1", "unknown option(s) bogus for sim://"),
    ("sim://?seed=x", "option seed='x' is not a valid int"),
    ("sim://somehost", "sim:// takes no host or path"),
    ("sim://?fault=explode@2", "fault 'explode@2' is not NAME@STATION"),
    ("sim://?fault=protective-stop", "is not NAME@STATION"),
    ("sim://?kind=scara", "kind='scara' is unknown"),
    ("sim://?setup=sideways", "setup 'sideways' is unknown"),
    ("sim://?speed=2", "speed 2 is above the cap"),
])
def test_bad_uris_are_errors(uri, says):
    with pytest.raises(BadInputError) as info:
        open_arm(uri)
    assert says in str(info.value)


def test_camera_unknown_option():
    with pytest.raises(BadInputError, match="unknown option"):
        open_camera("sim://?fault=disconnect@1")


def test_world_option_and_settle_delay(tmp_path):
    world = write_world(tmp_path, {"robot": {"speed_m_s": 0.05}})
    arm = open_arm(f"sim://?world={world}&settle_delay=0.5")
    assert arm.speed_m_s == 0.05 and arm.settle_delay_s == 0.5
    assert arm.cell.world.source == world
    assert open_camera(f"sim://?world={world}").cell is arm.cell


# ------------------------------------------------------------------------------------------ pan-tilt
def test_pan_tilt_unit_moves_on_its_manifold():
    ptu = open_arm("sim://?kind=ptu")
    camera = open_camera("sim://?kind=ptu")
    assert isinstance(ptu, sim.SimulatedPanTilt) and ptu.cell is camera.cell
    cell, model = ptu.cell, ptu.cell.world.pan_tilt
    pose = ptu.pan_tilt_pose(0.3, 0.2)
    assert np.allclose(pose, sim.pan_tilt_pose(0.3, 0.2))
    assert np.allclose(ptu.joints_of(pose), [0.3, 0.2])
    # Pan about the base z axis, tilt about the panned y axis: positive tilt looks down.
    assert np.allclose(pose[:3, 2], [math.cos(0.3) * math.cos(0.2), math.sin(0.3) * math.cos(0.2), -math.sin(0.2)])
    assert ptu.check_station(pose) is None
    off = pose.copy()
    off[:3, 3] += [0.0, 0.0, 0.01]
    assert ptu.check_station(off).startswith("not a pose of the pan-tilt unit")
    twisted = pose @ make_transform(matrix_from_rotvec([0.0, 0.0, 0.05]), np.zeros(3))
    assert re.search(r"is 0\.\d\d mm and 4\d\.\d\d mrad away", ptu.check_station(twisted))
    assert "tilt 80.2 deg is outside its joint limits" in ptu.check_station(ptu.pan_tilt_pose(0.0, 1.4))
    assert ptu.check_plan([pose, off]) == [f"station 1: {ptu.check_station(off)}"]

    start = ptu.joints_of(cell.true_gripper2base())
    t0 = cell.clock.now()
    settled = ptu.move_to(pose)
    assert cell.move_end_s - t0 == pytest.approx(np.abs(np.array([0.3, 0.2]) - start).max() / model.speed_rad_s)
    assert np.allclose(cell.true_gripper2base(), pose, atol=1e-6)
    reported = ptu.joints_of(settled)  # on the manifold; off by the zero offsets and the noise
    assert np.abs(reported - [0.3, 0.2]).max() < 4 * model.accuracy_rad + 4 * model.repeatability_rad
    with pytest.raises(DriverOperationError, match="not a pose of the pan-tilt unit"):
        ptu.move_to(off)


def test_pan_tilt_camera_sees_the_target_where_projected():
    ptu = open_arm("sim://?kind=ptu&seed=1")
    camera = open_camera("sim://?kind=ptu&seed=1")
    cell = ptu.cell
    detector = TargetDetector(cell.target)
    home = ptu.joints_of(cell.home)
    for dpan, dtilt in ((0.1, -0.05), (-0.12, 0.08)):
        ptu.move_to(ptu.pan_tilt_pose(home[0] + dpan, home[1] + dtilt))
        frame = camera.grab(after_s=cell.clock.now())
        detection = detector.detect(frame.image)
        intr = camera.intrinsics()
        truth = project_points(detection.object_points, cell.true_target2cam(frame.timestamp_s),
                               intr.camera_matrix, intr.dist_coeffs)
        assert np.median(np.linalg.norm(detection.image_points - truth, axis=1)) < 0.3


def test_pan_tilt_speed_is_capped():
    with pytest.raises(BadInputError, match="joint speed 3 rad/s is above the cap"):
        open_arm("sim://?kind=ptu&speed=3")
