"""The ptu:// driver (hecal.drivers.ptu) against the fake unit (hecal.fakes.ptu) over a real pty."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest

from hecal.acquisition.devices import open_arm
from hecal.cell import world as cell_world
from hecal.cell.pantilt import PanTiltKinematics, axes_from_dict, default_axes, load_axes
from hecal.drivers.ptu import PanTiltArm
from hecal.drivers.ptu.protocol import limit_hit
from hecal.errors import BadInputError, BadInputFileError, DriverInitError, DriverOperationError, DriverTimeoutError
from hecal.fakes import cell as sim
from hecal.fakes.ptu import FakePTU
from hecal.geometry.se3 import make_transform, matrix_from_rotvec

FAST = "timeout=0.3&settle_delay=0.01&speed=0.5"


def fast_arm(unit: FakePTU, extra: str = "") -> PanTiltArm:
    return open_arm(f"{unit.uri}&{FAST}{extra}", settle_poll_s=0.01)


@pytest.fixture
def unit():
    with FakePTU(time_scale=20.0) as fake:
        yield fake


def one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text
    return text


# ------------------------------------------------------------------------------------------ kinematics
def test_kinematics_live_in_the_core_and_the_simulation_uses_them():
    assert PanTiltKinematics is PanTiltKinematics
    world = cell_world.load_world().pan_tilt
    axes = default_axes()
    assert axes.tilt_axis_offset_m == tuple(world.tilt_axis_offset_m)
    assert axes.pan_limits_rad == tuple(world.pan_limits_rad) and (axes.pan_direction, axes.tilt_direction) == (1, -1)
    core, simulated = PanTiltKinematics(axes), sim.SimulatedPanTilt(sim.SimulatedCell(kind="ptu"))
    pose = core.gripper2base(0.3, 0.2)
    assert np.allclose(pose, simulated.pan_tilt_pose(0.3, 0.2))
    twisted = pose @ make_transform(matrix_from_rotvec([0.0, 0.0, 0.05]), np.zeros(3))
    for station in (pose, twisted, core.gripper2base(0.0, 1.4)):
        assert core.station_problem(station) == simulated.check_station(station)
    assert core.station_problem(twisted).startswith("not a pose of the pan-tilt unit")


def test_model_files(tmp_path):
    path = tmp_path / "ptu.yaml"
    path.write_text("flange_offset_m: [0.0, 0.0, 0.06]\npan_direction: -1\n", encoding="utf-8")
    axes = load_axes(path)
    assert axes.flange_offset_m == (0.0, 0.0, 0.06) and axes.pan_direction == -1
    assert axes.tilt_axis_offset_m == default_axes().tilt_axis_offset_m  # missing keys keep the default
    world = axes_from_dict(cell_world.default_world_dict(), "world.yaml")  # a whole world file: its pan_tilt section
    assert world.tilt_limits_rad == default_axes().tilt_limits_rad
    for text, match in (("flange_offset_mm: [0, 0, 60]\n", "unknown key.*metres"),
                        ("tilt_direction: 2\n", "tilt_direction = 2 must be 1 or -1"),
                        ("pan_limits_rad: [1.0, -1.0]\n", "min < max"),
                        ("pan_limits_rad: [-170, 170]\n", "limits are radians")):
        path.write_text(text, encoding="utf-8")
        with pytest.raises(BadInputFileError, match=match):
            load_axes(path)
    with pytest.raises(BadInputFileError, match="cannot read"):
        load_axes(tmp_path / "missing.yaml")


# ------------------------------------------------------------------------------------------ opening
def test_open_sets_the_unit_up_and_reads_its_geometry(unit):
    with fast_arm(unit) as arm:
        assert isinstance(arm, PanTiltArm)
        assert unit.log[:3] == ["FT", "ED", "I"]
        assert not unit.echo and not unit.verbose  # terse, no echo
        assert arm.resolution_rad["pan"] == pytest.approx(92.5714 * math.pi / 648000)
        assert arm.resolution_rad["tilt"] == pytest.approx(46.2857 * math.pi / 648000)
        assert arm.limits_steps == {"pan": (-6180, 6180), "tilt": (-3650, 2410)}
        # speed=0.5 rad/s in steps/s on each axis, set on the unit
        assert arm.speed_steps_s == {"pan": 1114, "tilt": 2228}
        assert unit.axes["P"].speed == 1114 and unit.axes["T"].speed == 2228
        # joint limits: the model's narrowed to the unit's; tilt is counted positive up by the unit
        pan_lo, pan_hi = arm.kinematics.model.pan_limits_rad
        tilt_lo, tilt_hi = arm.kinematics.model.tilt_limits_rad
        assert pan_hi == pytest.approx(6180 * arm.resolution_rad["pan"]) and pan_lo == -pan_hi
        assert tilt_lo == -0.5 and tilt_hi == pytest.approx(3650 * arm.resolution_rad["tilt"])


def test_a_slaved_unit_is_switched_to_immediate_execution():
    with FakePTU(time_scale=20.0, slaved=True) as unit, fast_arm(unit) as arm:
        assert not unit.slaved
        arm.move_to(arm.pan_tilt_pose(0.05, 0.05))
        assert unit.position_steps() == (arm.steps("pan", 0.05), arm.steps("tilt", 0.05))


def test_a_silent_unit_fails_to_open_quickly():
    with FakePTU(fault="silence") as unit:
        start = time.monotonic()
        with pytest.raises(DriverInitError) as exc:
            open_arm(f"{unit.uri}&timeout=0.2")
        assert time.monotonic() - start < 3.0  # the 0.2 s deadline once (measured 0.23 s), not a hang
    text = one_line(exc)
    assert f"no answer from a pan-tilt unit on {unit.port} within 0.2 s" in text
    for what in ("cable", "power", "baud rate (baud=9600)", "port"):
        assert what in text


def test_a_wrong_baud_rate_is_garbage_at_open():
    with FakePTU(baud=9600) as unit:
        start = time.monotonic()
        with pytest.raises(DriverInitError) as exc:
            open_arm(f"ptu://{unit.port}?baud=38400&timeout=0.2")
        assert time.monotonic() - start < 3.0  # at the first answer (measured 1 ms), not a hang
        assert unit.log == []  # the unit understood nothing
    text = one_line(exc)
    assert "does not answer like a pan-tilt unit" in text and "check the baud rate (baud=38400" in text


def test_loop_url_is_not_a_pan_tilt_unit():
    start = time.monotonic()
    with pytest.raises(DriverInitError) as exc:
        open_arm("ptu://loop://?timeout=0.2")
    assert time.monotonic() - start < 3.0  # the 0.2 s deadline once (measured 0.21 s), not a hang
    assert "loop:// does not answer like a pan-tilt unit (FT -> b'FT ')" in one_line(exc)


def test_spy_url_logs_the_traffic(unit, capsys):
    with open_arm(f"ptu://spy://{unit.port}?{FAST}") as arm:
        assert np.allclose(arm.joints(), [0.0, 0.0])
    err = capsys.readouterr().err
    assert "TX" in err and "FT" in err and "PR" in err


@pytest.mark.parametrize("uri, error, match", [
    ("ptu:///dev/ttyUSB0?foo=1", BadInputError, r"unknown option\(s\) foo for ptu:// \(known: baud, model, "),
    ("ptu:///dev/ttyUSB0?baud=fast", BadInputError, "option baud='fast' is not a valid int"),
    ("ptu://", BadInputError, "give the serial port, like ptu:///dev/ttyUSB0"),
    ("ptu://dev/ttyUSB0", BadInputError, r"write ptu:///dev/ttyUSB0 \(three slashes\)"),
    ("ptu:///dev/ttyUSB0?speed=2", BadInputError, "joint speed 2 rad/s is above the cap 0.5 rad/s"),
    ("ptu:///dev/ttyUSB0?timeout=0", BadInputError, "timeout 0.0 s must be a positive number"),
    ("ptu:///dev/ttyUSB0?foo=1", BadInputError, r"\(known: baud, model, settle_delay_s, speed_rad_s, timeout_s\)$"),
    ("ptu:///dev/ttyUSB0?speed_rad_s=2", BadInputError, "speed_rad_s=2: the joint speed 2 rad/s is above the cap"),
    ("ptu:///dev/ttyUSB0?timeout_s=0", BadInputError, "timeout_s=0.0: the reply timeout 0.0 s must be a positive"),
    ("ptu:///dev/ttyUSB0?speed=0.1&speed_rad_s=0.2", BadInputError, "speed and speed_rad_s are the same option"),
    ("ptu://bogus://x", BadInputError, "protocol 'bogus' not known.*loop://"),
    ("ptu:///dev/hecal-no-such-port", DriverInitError, "cannot open the pan-tilt unit's port /dev/hecal-no-such-port"),
])
def test_bad_uris(uri, error, match):
    with pytest.raises(error, match=match) as exc:
        open_arm(uri)
    one_line(exc)


def test_speed_above_the_units_upper_speed_is_refused_and_the_port_closed():
    with FakePTU(upper_speed_steps_s=(500, 8000)) as unit:
        with pytest.raises(BadInputError, match=r"1114 steps/s on the pan axis, above the unit's upper speed 500"):
            open_arm(f"{unit.uri}&speed=0.5")
        with fast_arm(unit, "&speed=0.2") as arm:  # the port was released: it opens again
            assert arm.speed_steps_s["pan"] == 446


# ------------------------------------------------------------------------------------------ moving
def test_move_reads_back_the_pose_of_the_kinematics(unit):
    with fast_arm(unit) as arm:
        station = arm.pan_tilt_pose(0.15, 0.1)
        settled = arm.move_to(station)
        steps = unit.position_steps()
        assert steps == (arm.steps("pan", 0.15), arm.steps("tilt", 0.1)) == (334, -446)  # tilt counts up
        expected = PanTiltKinematics(default_axes()).gripper2base(steps[0] * arm.resolution_rad["pan"],
                                                                    -steps[1] * arm.resolution_rad["tilt"])
        assert np.allclose(settled, expected, atol=1e-12)
        assert np.abs(arm.joints_of(settled) - [0.15, 0.1]).max() <= 0.5 * arm.resolution_rad["pan"]
        assert np.allclose(arm.read_pose(), settled) and not arm._is_moving()


def test_moves_take_the_time_the_speed_says():
    with FakePTU() as unit, open_arm(f"{unit.uri}&speed=0.5&settle_delay=0") as arm:
        start = time.monotonic()
        arm.move_to(arm.pan_tilt_pose(0.2, 0.0))
        elapsed = time.monotonic() - start
        # 0.2 rad at 0.5 rad/s, then three settled reads (measured 0.52 s); the bound: 10x that, not a hang
        assert 0.4 <= elapsed < 6.0
        start = time.monotonic()  # before the command: the unit starts moving when it reads it
        arm.command(f"PP{arm.steps('pan', 0.0)}")
        joints = arm.await_completion()
        assert 0.35 <= time.monotonic() - start < 5.0 and np.allclose(joints, [0.0, 0.0])  # measured 0.41 s
        assert not unit.is_moving()


def test_await_times_out_with_a_clear_error_and_halts_the_unit():
    with FakePTU() as unit, open_arm(f"{unit.uri}&speed=0.5") as arm:
        arm.command("PP3000")  # 2.7 s away: halted after the 0.1 s timeout, it is well short of it
        with pytest.raises(DriverTimeoutError, match=r"did not arrive within 0.1 s .*obstruction") as exc:
            arm.await_completion(timeout_s=0.1)
        one_line(exc)
        time.sleep(0.1)
        assert not unit.is_moving() and unit.position_steps()[0] < 3000  # halted on the way


def test_ctrl_c_while_awaiting_halts_the_unit():
    with FakePTU() as unit, open_arm(f"{unit.uri}&speed=0.3") as arm:
        arm.command("PP3000")
        previous = signal.signal(signal.SIGALRM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
        try:
            signal.setitimer(signal.ITIMER_REAL, 0.2)
            with pytest.raises(KeyboardInterrupt):
                arm.await_completion()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        stopped_at = unit.position_steps()[0]
        time.sleep(0.2)
        assert not unit.is_moving() and unit.position_steps()[0] == stopped_at < 3000


def test_ctrl_c_during_a_move_halts_the_unit():
    with FakePTU() as unit, open_arm(f"{unit.uri}&speed=0.3") as arm:
        previous = signal.signal(signal.SIGALRM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
        try:
            signal.setitimer(signal.ITIMER_REAL, 0.2)
            with pytest.raises(KeyboardInterrupt):
                arm.move_to(arm.pan_tilt_pose(1.0, 0.0))
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        time.sleep(0.1)
        assert not unit.is_moving() and 0 < unit.position_steps()[0] < arm.steps("pan", 1.0)


def test_an_axis_that_hits_its_limit_stop_is_reported_not_waited_for():
    with FakePTU(fault="stall@0") as unit, open_arm(f"{unit.uri}&speed=0.3&settle_delay=0") as arm:
        start = time.monotonic()
        with pytest.raises(DriverOperationError, match="hit its pan limit stop and lost its position: .*reset") as exc:
            arm.move_to(arm.pan_tilt_pose(0.6, 0.0))
        one_line(exc)
        assert time.monotonic() - start < 15  # the stall, halfway (measured 1.0 s), not the 60 s settle timeout


class _ReportArrivesAfterTheLook:
    """The unit's serial port, where a limit-hit report arrives just after the driver looked for
    waiting bytes and found none (the race a loaded machine or a busy USB adapter opens)."""

    def __init__(self, port, unit):
        self._port, self._unit, self._armed = port, unit, True

    @property
    def in_waiting(self):
        waiting = self._port.in_waiting
        if self._armed and waiting == 0:
            self._armed = False
            self._unit._write(limit_hit("pan"))
            deadline = time.monotonic() + 2.0
            while self._port.in_waiting == 0 and time.monotonic() < deadline:
                time.sleep(0.001)
        return waiting

    def __getattr__(self, name):
        return getattr(self._port, name)


def test_a_limit_hit_report_that_arrives_as_a_command_starts_is_raised_not_dropped(unit):
    with fast_arm(unit) as arm:
        arm._serial = _ReportArrivesAfterTheLook(arm._serial, unit)
        with pytest.raises(DriverOperationError, match="hit its pan limit stop and lost its position") as exc:
            arm.command("PP")
        one_line(exc)


def test_user_limits_of_an_e_series_unit_narrow_the_checked_limits():
    with FakePTU(user_limits_steps=((-1000, 1000), (-500, 500))) as unit, open_arm(unit.uri) as arm:
        assert arm.limits_steps == {"pan": (-1000, 1000), "tilt": (-500, 500)}
        problems = arm.check_plan([arm.pan_tilt_pose(0.0, 0.0), arm.pan_tilt_pose(arm.angle("pan", 1500), 0.0)])
        assert len(problems) == 1 and "outside its joint limits [-25.7, 25.7] deg" in problems[0]  # 1000 steps


def test_stations_outside_the_limits_or_off_the_manifold_are_refused_before_moving(unit):
    with fast_arm(unit) as arm:
        home = unit.log.count("PP") + unit.log.count("TP")
        beyond_model = arm.pan_tilt_pose(0.0, -0.6)  # the model stops tilt at -0.5 rad
        beyond_unit = arm.pan_tilt_pose(0.0, 0.9)  # the model allows 1.2 rad, the unit only 0.82
        off = arm.pan_tilt_pose(0.1, 0.1)
        off[:3, 3] += [0.0, 0.0, 0.01]
        assert arm.check_station(beyond_model) == "tilt -34.4 deg is outside its joint limits [-28.6, 46.9] deg"
        assert arm.check_station(beyond_unit) == "tilt 51.6 deg is outside its joint limits [-28.6, 46.9] deg"
        assert arm.check_station(off).startswith("not a pose of the pan-tilt unit")
        assert arm.check_plan([arm.pan_tilt_pose(0.1, 0.1), off]) == [f"station 1: {arm.check_station(off)}"]
        for station in (beyond_model, beyond_unit, off):
            with pytest.raises(DriverOperationError, match="station not reachable") as exc:
                arm.move_to(station)
            one_line(exc)
        assert unit.moves == 0 and unit.log.count("PP") + unit.log.count("TP") == home


def test_a_limit_error_from_the_unit_is_one_line_with_its_text():
    with FakePTU(time_scale=20.0, fault="limit@1") as unit, fast_arm(unit) as arm:
        arm.move_to(arm.pan_tilt_pose(0.1, 0.0))
        with pytest.raises(DriverOperationError) as exc:
            arm.move_to(arm.pan_tilt_pose(0.2, 0.0))
        text = one_line(exc)
        assert "'! Maximum allowable Pan position is 6180'" in text and "re-plan within them" in text
        assert unit.log[-3] == "H"  # stopped first
        assert unit.position_steps() == (arm.steps("pan", 0.1), 0)


@pytest.mark.parametrize("fault, error, match", [
    ("garbage@1", DriverOperationError, r"answered 'PP\d+' with garbage \(b'\\x8f.*check the baud rate \(baud=96"),
    ("silence@1", DriverTimeoutError, r"no answer from the pan-tilt unit on .* to 'PP\d+' within 0.3 s: check the"),
])
def test_garbage_or_silence_mid_run_is_a_clear_error_never_a_hang(fault, error, match):
    with FakePTU(time_scale=20.0, fault=fault) as unit, fast_arm(unit) as arm:
        arm.move_to(arm.pan_tilt_pose(0.1, 0.0))
        start = time.monotonic()
        with pytest.raises(error, match=match) as exc:
            arm.move_to(arm.pan_tilt_pose(0.2, 0.0))
        assert time.monotonic() - start < 7.0  # the answer's deadline, then the halt's (measured 0.61 s), not a hang
        one_line(exc)
        with pytest.raises(error):
            arm.read_pose()


def test_stop_halts_the_unit_where_it_is():
    with FakePTU() as unit, open_arm(f"{unit.uri}&speed=0.5") as arm:
        far = arm.pan_tilt_pose(1.0, 0.0)
        assert arm.check_station(far) is None
        arm._move(far, arm.speed_m_s, arm.accel_m_s2)  # start the move without waiting for it
        time.sleep(0.1)
        assert arm._is_moving() and unit.is_moving()
        moving_at = unit.position_steps()[0]
        arm.stop()
        assert not unit.is_moving() and not arm._is_moving()
        pan = unit.position_steps()[0]
        assert 0 < moving_at <= pan < arm.steps("pan", 1.0)  # where it was when stopped, short of the station
        time.sleep(0.05)
        assert unit.position_steps()[0] == pan and "H" in unit.log


def test_a_model_file_sets_the_step_directions(unit, tmp_path):
    path = tmp_path / "mirrored.yaml"
    path.write_text("pan_direction: -1\ntilt_direction: 1\n", encoding="utf-8")
    with fast_arm(unit, f"&model={path}") as arm:
        arm.move_to(arm.pan_tilt_pose(0.1, 0.1))
        assert unit.position_steps() == (-223, 446)
        assert np.allclose(arm.joints(), [-223 * -arm.resolution_rad["pan"], 446 * arm.resolution_rad["tilt"]])
        # tilt counts down now: the unit's TX (2410 steps, 31 deg) binds the model's 1.2 rad
        assert arm.kinematics.model.tilt_limits_rad[1] == pytest.approx(2410 * arm.resolution_rad["tilt"])


def test_a_closed_driver_says_so(unit):
    arm = fast_arm(unit)
    arm.close()
    with pytest.raises(DriverOperationError, match="is closed: open it again"):
        arm.read_pose()
    arm.close()  # twice is fine


def test_answers_parse_with_echo_and_verbose_feedback_and_refusals_carry_the_units_text(unit):
    with fast_arm(unit) as arm:
        arm.command("FV")
        arm.command("EE")  # a unit that went back to its power-on modes: "PP * Current Pan position is 0"
        assert unit.echo and unit.verbose
        arm.move_to(arm.pan_tilt_pose(0.1, 0.0))
        assert arm.command("PP") == "Current Pan position is 223" and arm.joints()[0] == pytest.approx(0.1, abs=3e-4)
        with pytest.raises(DriverOperationError) as exc:
            arm.command("XYZ")
        assert one_line(exc) == ("the pan-tilt unit refused 'XYZ': '! Illegal Command': check the command, the unit's "
                                 "limits (PN/PX/TN/TX) and its mode")


def test_the_joints_are_the_units_own_pan_and_tilt_positions(unit):
    with fast_arm(unit) as arm:
        pan, tilt = arm.joints_of(arm.read_pose())
        target = arm.pan_tilt_pose(pan + 0.05, tilt - 0.04)
        arm.move_to(target)
        joints = arm.read_joints()
        assert joints.shape == (2,)
        np.testing.assert_allclose(joints, arm.joints(), atol=0)  # the PP / TP positions, in rad
        np.testing.assert_allclose(joints, [pan + 0.05, tilt - 0.04], atol=2 * max(arm.resolution_rad.values()))


def test_a_unit_still_homing_after_power_up_is_waited_for_with_a_line_saying_so(caplog):
    """Its reset output (!T!T!P!P*) is neither a lost position nor a silent unit: open waits for it."""
    with FakePTU(homing_s=1.5, time_scale=20.0) as unit:
        with caplog.at_level("WARNING", logger="hecal.drivers.ptu"), open_arm(unit.uri) as arm:
            assert unit.log[:4] == ["FT", "FT", "ED", "I"]  # the first FT went unanswered in the reset, then again
            assert np.allclose(arm.joints(), 0.0)
        lines = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
        assert len(lines) == 1 and "still homing after power-up" in lines[0] and "up to 30 s" in lines[0]


def test_a_reset_that_never_finishes_is_one_line_after_the_wait(monkeypatch):
    from hecal.drivers.ptu import arm as ptu_arm

    monkeypatch.setattr(ptu_arm, "HOMING_TIMEOUT_S", 0.3)
    with FakePTU(homing_s=5.0) as unit:  # its first mark within the reply timeout, its end after the wait
        with pytest.raises(DriverInitError, match="did not finish its power-up reset within 0.3 s .*power-cycle"):
            open_arm(unit.uri)


def test_reset_output_is_told_from_a_limit_hit_report():
    from hecal.drivers.ptu.protocol import reset_output

    assert reset_output(b"!T!T") == "homing" and reset_output(b" !T!T!P") == "homing"
    assert reset_output(b"!T!") == "homing"  # the next mark half read
    assert reset_output(b"!T!T!P!P*") == "done" and reset_output(b"!T!T!P!P*\r\n* ") == "done"
    assert reset_output(b"!P\r\n") is None  # a limit-hit report ends its line
    assert reset_output(b"* ") is None and reset_output(b"! Illegal Command") is None

