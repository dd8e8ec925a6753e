"""What a real UR controller does that the plain fake does not: input registers another RTDE client
holds, PolyScope X. Through the real ur_rtde client against the fake controller (its own process)."""

import time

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
        start = time.monotonic()
        line = probe_controller(ur.host, 1.0).problem()
        assert line.startswith(f"ur://{ur.host}: PolyScope X 10.7.0.1047 is not supported")
        assert "PolyScope 5.10+" in line and "hecal solve" in line and "firewall" not in line
        with pytest.raises(DriverInitError, match="PolyScope X 10.7.0.1047 is not supported"):
            open_arm(ur.uri)
        assert time.monotonic() - start < 5
