"""The driver interfaces' shared policy and the URI registry."""

from __future__ import annotations

import importlib
import re

import numpy as np
import pytest

from hecal.acquisition import devices
from hecal.acquisition.devices import Arm, Camera, Clock, Frame, open_arm, open_camera, parse_uri
from hecal.cell.limits import Limits
from hecal.errors import BadInputError, DriverNotAvailableError, DriverOperationError, DriverTimeoutError
from hecal.geometry.se3 import make_transform, matrix_from_rotvec


class FakeClock(Clock):
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t

    def sleep(self, seconds):
        self.t += max(seconds, 0.0)


class ScriptedArm(Arm):
    """Reports a pose that rings for ``ring_reads`` reads after a move, then holds still."""

    def __init__(self, ring_reads=4, garbage=False, never_settles=False, **kw):
        super().__init__(clock=FakeClock(), settle_delay_s=0.1, **kw)
        self.target = np.eye(4)
        self.reads_since_move = 0
        self.ring_reads, self.garbage, self.never_settles = ring_reads, garbage, never_settles
        self.stopped = 0
        self.moves = []

    def _move(self, gripper2base, speed_m_s, accel_m_s2):
        self.moves.append((gripper2base, speed_m_s, accel_m_s2))
        self.target = gripper2base
        self.reads_since_move = 0

    def _read_pose(self):
        if self.garbage:
            return np.full((4, 4), np.nan)
        self.reads_since_move += 1
        wobble = 1e-3 if (self.never_settles or self.reads_since_move <= self.ring_reads) else 0.0
        sign = (-1) ** self.reads_since_move
        return self.target @ make_transform(np.eye(3), [sign * wobble, 0, 0])

    def _stop(self):
        self.stopped += 1

    def _check_station(self, gripper2base):
        return "outside the workspace" if gripper2base[2, 3] < 0 else None


STATION = make_transform(matrix_from_rotvec([0.1, 0.2, 0.3]), [0.4, 0.1, 0.3])


def test_move_waits_until_the_pose_settles():
    arm = ScriptedArm(ring_reads=5)
    pose = arm.move_to(STATION)
    np.testing.assert_allclose(pose, STATION, atol=1e-12)
    assert arm.reads_since_move > 5 + arm.settle_reads - 1
    assert arm.clock.now() >= 0.1  # the settle delay was waited
    assert arm.moves[0][1] == arm.speed_m_s


def test_a_pose_that_never_settles_times_out_and_stops_the_arm():
    arm = ScriptedArm(never_settles=True, timeout_s=2.0)
    with pytest.raises(DriverTimeoutError, match="did not settle"):
        arm.move_to(STATION)
    assert arm.stopped == 1


def test_garbage_from_the_controller_is_an_operation_error_and_stops():
    arm = ScriptedArm(garbage=True)
    with pytest.raises(DriverOperationError, match="garbage"):
        arm.move_to(STATION)
    assert arm.stopped == 1


def test_unreachable_station_is_refused_before_moving_and_the_plan_check_names_it():
    arm = ScriptedArm()
    below = STATION.copy()
    below[2, 3] = -0.1
    with pytest.raises(DriverOperationError, match="station not reachable: outside the workspace"):
        arm.move_to(below)
    assert arm.moves == []
    assert arm.check_plan([STATION, below, STATION]) == ["station 1: outside the workspace"]


def test_speed_and_acceleration_are_capped():
    with pytest.raises(BadInputError, match="above the cap"):
        ScriptedArm(speed_m_s=0.5)
    with pytest.raises(BadInputError, match="above the cap"):
        ScriptedArm(accel_m_s2=2.0, limits=Limits(max_accel_m_s2=1.0))
    with pytest.raises(BadInputError, match="positive"):
        ScriptedArm(speed_m_s=float("nan"))


def test_errors_inside_the_with_block_stop_the_arm():
    arm = ScriptedArm()
    with pytest.raises(KeyboardInterrupt):
        with arm:
            raise KeyboardInterrupt
    assert arm.stopped == 1 and arm._closed


class LateCamera(Camera):
    def __init__(self, stamps):
        super().__init__(clock=FakeClock(), timeout_s=1.0)
        self.stamps = list(stamps)

    def _grab(self):
        if not self.stamps:
            return None
        return Frame(np.zeros((2, 2), np.uint8), self.stamps.pop(0))

    def _intrinsics(self):
        return None


def test_camera_returns_the_first_frame_after_the_given_time_not_a_stale_one():
    cam = LateCamera([0.1, 0.2, 0.5, 0.6])
    assert cam.grab(after_s=0.45).timestamp_s == 0.5


def test_camera_that_delivers_nothing_times_out():
    with pytest.raises(DriverTimeoutError, match="is the camera streaming"):
        LateCamera([]).grab(after_s=0.0)


def test_uri_parsing_and_registry_errors(monkeypatch):
    uri = parse_uri("ur://192.168.1.10?speed=0.1")
    assert (uri.scheme, uri.location, uri.options) == ("ur", "192.168.1.10", {"speed": "0.1"})
    assert parse_uri("ptu:///dev/ttyUSB0?baud=9600").location == "/dev/ttyUSB0"
    with pytest.raises(BadInputError, match="needs a scheme"):
        parse_uri("192.168.1.10")
    with pytest.raises(DriverNotAvailableError, match="no arm driver for foo://"):
        open_arm("foo://x")
    with pytest.raises(BadInputError, match="unknown option"):
        open_arm("sim://?spead=1")
    with pytest.raises(BadInputError, match="not a valid int"):
        open_camera("sim://?seed=abc")
    # a driver module this hecal does not have
    monkeypatch.setitem(devices.CAMERA_BACKENDS, "gige", ("hecal.drivers.gige", "GigECamera"))
    with pytest.raises(DriverNotAvailableError, match="not part of this hecal yet"):
        open_camera("gige://0")

    # a backend whose SDK is missing: one line naming the extra to install
    real_import = importlib.import_module

    def without_sdk(name, *args, **kwargs):
        if name == "hecal.drivers.ur":
            raise ModuleNotFoundError("No module named 'rtde_control'", name="rtde_control")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(importlib, "import_module", without_sdk)
    needs = f"needs rtde_control: {devices.install_command('ur')}"
    with pytest.raises(DriverNotAvailableError, match=re.escape(needs)):
        open_arm("ur://127.0.0.1")


def test_the_backend_contract_has_defaults_a_simple_backend_can_use():
    assert issubclass(Arm, devices.Backend) and issubclass(Camera, devices.Backend)
    assert ScriptedArm.discover() == [] and LateCamera.discover(locations=["x"], timeout_s=1.0) == []
    with pytest.raises(BadInputError, match="sim:// takes no host or path"):
        Arm.from_uri.__func__(ScriptedArm, parse_uri("sim://somewhere"))
    arm = Arm.from_uri.__func__(ScriptedArm, parse_uri("sim://"), ring_reads=0)
    assert isinstance(arm, ScriptedArm) and arm.ring_reads == 0
    note = devices.DiscoveredDevice("ptu", "-", "plug it in", devices.NONE_FOUND, kind="serial")
    assert (devices.DiscoveredDevice("oak", "oak://X").kind, note.kind) == ("oak", "serial")


class AliasedArm(ScriptedArm):
    OPTIONS = {"speed_m_s": float, "timeout_s": float}
    OPTION_ALIASES = {"speed": "speed_m_s", "timeout": "timeout_s"}


def test_renamed_options_keep_their_old_names_as_aliases():
    typed = devices._typed_options
    assert typed(parse_uri("x://?speed=0.2&timeout_s=3"), AliasedArm) == {"speed_m_s": 0.2, "timeout_s": 3.0}
    with pytest.raises(BadInputError, match=r"speed and speed_m_s are the same option \(speed_m_s, speed is its old"):
        typed(parse_uri("x://?speed=0.2&speed_m_s=0.1"), AliasedArm)
    with pytest.raises(BadInputError, match=r"option timeout_s='soon' is not a valid float \(timeout= is its old name"):
        typed(parse_uri("x://?timeout=soon"), AliasedArm)
    with pytest.raises(BadInputError, match=r"unknown option\(s\) sped for x:// \(known: speed_m_s, timeout_s\)$"):
        typed(parse_uri("x://?sped=1"), AliasedArm)
