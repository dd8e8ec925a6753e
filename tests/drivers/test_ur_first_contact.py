"""What a real UR controller does that the plain fake does not: input registers another RTDE client
holds, PolyScope X, settling against sensor noise. Through the real ur_rtde client against the fake
controller (its own process)."""

import time

import numpy as np
import pytest

from hecal.acquisition.devices import open_arm
from hecal.drivers.ur import URArm, probe_controller
from hecal.errors import BadInputError, DriverInitError
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import transform_distance, transform_from_pose_vector

STATION = transform_from_pose_vector([0.35, -0.20, 0.30, 2.9, 0.4, 0.1])
FAST = "speed=0.25&accel=0.5&settle_delay=0.02"


def test_registers_held_by_a_fieldbus_adapter_are_named_with_what_to_do():
    with FakeURController(held_registers="lower") as ur:
        status = probe_controller(ur.host, 1.0)
        assert status.held_registers[:2] == ["input_int_register_0", "input_int_register_1"]
        assert status.upper_range_free is True
        line = status.problem()
        assert "input_int_register_0..7, input_double_register_0..17 are held by another RTDE client" in line
        assert f"use ur://{ur.host}?registers=upper" in line and "\n" not in line
        (row,) = URArm.discover(locations=[ur.host], timeout_s=1.0)
        assert row.status == "not ready" and row.description == line  # hecal devices --ur HOST says the same
        with pytest.raises(DriverInitError, match="input_int_register_0..7, .* held by another RTDE client") as exc:
            open_arm(ur.uri)
        assert "registers=upper" in str(exc.value)


def test_the_upper_register_range_drives_the_arm_when_the_lower_one_is_held():
    with FakeURController(held_registers="lower", time_scale=8) as ur:
        with open_arm(f"{ur.uri}?registers=upper&{FAST}") as arm:  # the URI the message above gives
            settled = arm.move_to(STATION)
            assert transform_distance(settled, STATION)[1] < 2e-5
        log = ur.sim("state")["log"]
        assert any("RTDE watchdog on input_int_register_24" in line for line in log)  # the script's upper range


def test_when_both_ranges_are_held_the_message_says_to_free_them():
    with FakeURController(held_registers="all") as ur:
        with pytest.raises(DriverInitError, match="held by another RTDE client .*disable that adapter or URCap"):
            open_arm(ur.uri + "?registers=upper")


def test_a_register_range_that_does_not_exist_is_refused_before_connecting():
    with pytest.raises(BadInputError, match="registers='middle': use lower .* or upper"):
        open_arm("ur://127.0.0.1?registers=middle")


def test_polyscope_x_is_refused_by_name_with_what_works():
    with FakeURController(polyscope_x=True) as ur:
        line = probe_controller(ur.host, 1.0).problem()
        assert line.startswith(f"ur://{ur.host}: PolyScope X 10.7.0.1047 is not supported")
        assert "PolyScope 5.10+" in line and "hecal solve" in line and "firewall" not in line
        with pytest.raises(DriverInitError, match="PolyScope X 10.7.0.1047 is not supported"):
            open_arm(ur.uri)


STATIONS = [transform_from_pose_vector(p) for p in (
    [0.35, -0.20, 0.30, 2.9, 0.4, 0.1],
    [0.45, 0.05, 0.25, 2.6, -0.6, 0.3],
)]


def test_settling_against_real_sensor_noise_neither_times_out_nor_settles_early():
    """The fake reports actual_TCP_speed with an e-Series' noise (a few 1e-4 m/s, above the old fixed
    1e-4 m/s) and each stop overshoots; the thresholds come from the noise measured at open."""
    with FakeURController(time_scale=4) as ur, open_arm(f"{ur.uri}?{FAST}") as arm:
        assert 1e-4 < arm.noise["speed_m_s"] < 2e-3 and arm.noise["translation_m"] < 2e-5
        assert arm.speed_threshold_m_s == pytest.approx(4 * arm.noise["speed_m_s"])
        arm.timeout_s = 5.0  # a settle that never ends fails here, not after 60 s
        for station in STATIONS:
            settled = arm.move_to(station)
            at_return = np.asarray(ur.sim("truth")["flange2base"])
            time.sleep(0.3)  # the overshoot has long rung down by now
            at_rest = np.asarray(ur.sim("truth")["flange2base"])
            assert transform_distance(at_return, at_rest)[1] < arm.settle_tolerance_m  # it had stopped already
            assert transform_distance(settled, station)[1] < 3e-5
        targets = ur.sim("targets")["targets"]
        assert len(targets) == 2 and all(t["duration_s"] > 0 for t in targets)


def test_the_fake_overshoots_each_stop_and_rings_down():
    from hecal.fakes.ur_robot import SimulatedUR

    robot = SimulatedUR(time_scale=4)
    start = robot.q()
    before = robot.now()
    end = before + robot.start_joint_move(start + 0.3, 1.0, 2.0)  # when the planned motion ends
    past = np.array([np.abs(robot.q(t) - (start + 0.3)).max() for t in end + np.linspace(0.0, 0.3, 3001)])
    assert 1e-4 < past.max() <= 4e-4  # past the target by a fraction of a mrad per joint
    assert past[-1] < 1e-6  # then at rest on it
    time.sleep(max(0.0, end + 0.3 - robot.now()))
    speeds = np.array([robot.tcp_speed()[:3] for _ in range(200)])  # at rest
    assert 2e-4 < speeds.std() < 4e-4  # the noise of actual_TCP_speed
