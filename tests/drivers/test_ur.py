"""The ur:// driver through the real ur_rtde client against the fake UR controller (its own process)."""

import signal
import time

import numpy as np
import pytest

from hecal.acquisition.devices import open_arm
from hecal.drivers.ur import probe_controller
from hecal.errors import BadInputError, DriverInitError, DriverOperationError
from hecal.fakes.ur_controller import FakeURController, parse_faults
from hecal.geometry.se3 import transform_distance, transform_from_pose_vector

# Stations in reach of a UR5e: the flange over the table, tool z pointing down and tilted.
STATIONS = [transform_from_pose_vector(p) for p in (
    [0.35, -0.20, 0.30, 2.9, 0.4, 0.1],
    [0.45, 0.05, 0.25, 2.6, -0.6, 0.3],
    [0.30, 0.20, 0.35, 3.0, 0.2, -0.5],
)]
FAST = "?speed=0.25&accel=0.5&settle_delay=0.02"


@pytest.fixture(scope="module")
def controller():
    with FakeURController(time_scale=8) as ur:
        yield ur


def test_the_arm_moves_to_checked_stations_and_reports_the_flange_pose(controller):
    with open_arm(controller.uri + FAST) as arm:
        assert arm.check_plan(STATIONS) == []
        for station in STATIONS:
            settled = arm.move_to(station)
            rot, trans = transform_distance(settled, station)
            assert trans < 2e-5 and rot < 5e-5  # what the controller reports: encoder noise only
            truth = np.asarray(controller.sim("truth")["flange2base"])
            rot_true, trans_true = transform_distance(truth, station)
            assert 1e-5 < trans_true < 3e-3  # the true flange misses by the arm's (simulated) accuracy
    state = controller.sim("state")
    assert state["program_running"] is False  # closing stops the control script
    assert state["unknown_commands"] == []


def test_the_capped_speed_and_acceleration_reach_the_controller(controller):
    with open_arm(controller.uri + "?speed=0.2&accel=0.4&settle_delay=0.02") as arm:
        arm.move_to(STATIONS[0])
    last = controller.sim("state")["last_move"]
    assert (last["command"], last["speed"], last["acceleration"], last["async"]) == (3, 0.2, 0.4, True)  # moveL


def test_a_running_pendant_program_is_not_replaced_without_asking():
    with FakeURController(pendant_program="pick_and_place.urp") as ur:
        with pytest.raises(DriverInitError, match="pendant program is running .*pick_and_place.urp.*stop it"):
            open_arm(ur.uri)


def test_unreachable_and_unsafe_stations_are_refused_before_any_motion(controller):
    before = controller.sim("state")["moves_started"]
    near_base = transform_from_pose_vector([0.05, 0.03, 0.25, 3.1, 0.0, 0.0])  # inside the shoulder's cylinder
    too_far = transform_from_pose_vector([1.2, 0.0, 0.3, 3.1, 0.0, 0.0])
    below_table = transform_from_pose_vector([0.4, 0.0, -0.05, 3.1, 0.0, 0.0])
    with open_arm(controller.uri + FAST) as arm:
        problems = arm.check_plan([STATIONS[0], near_base, too_far, below_table])
        assert [p.split(":")[0] for p in problems] == ["station 1", "station 2", "station 3"]
        assert all("safety limits" in p or "reach" in p for p in problems)
        with pytest.raises(DriverOperationError, match="not reachable"):
            arm.move_to(too_far)
    assert controller.sim("state")["moves_started"] == before


def test_a_tcp_offset_is_set_on_the_controller_and_stations_stay_flange_poses(controller):
    with open_arm(controller.uri + FAST + "&tcp=0,0,0.12,0,0,0.5") as arm:
        assert np.allclose(controller.sim("state")["tcp_offset"], [0, 0, 0.12, 0, 0, 0.5])
        settled = arm.move_to(STATIONS[1])
        assert transform_distance(settled, STATIONS[1])[1] < 2e-5
    with open_arm(controller.uri + FAST + "&tcp=keep") as arm:  # the TCP the controller has now
        assert np.allclose(arm.tcp2flange[:3, 3], [0, 0, 0.12])
        assert transform_distance(arm.read_pose(), STATIONS[1])[1] < 2e-5


@pytest.mark.parametrize("options, message", [
    ("?speed=3", "above the cap"),
    ("?accel=-1", "positive"),
    ("?tcp=0,0,120,0,0,0", "not millimetres"),
    ("?tcp=tool0", "six numbers"),
    ("?move=circular", "linear"),
    ("?frequency=0", "must be in"),
    ("?watchdog=0.01", "must be 0"),
    ("?joint_speed=1.5", "speed cap"),
    ("?colour=red", "unknown option"),
    # the options' names with their units; the old names above still work
    ("?speed_m_s=3", "above the cap"),
    ("?frequency_hz=0", r"frequency_hz=0 must be in \[10, 500\] Hz"),
    ("?watchdog_hz=0.01", r"watchdog_hz=0.01 must be 0 \(off\) or in \[0.2, 50\] Hz"),
    ("?timeout_s=0", r"timeout_s=0 must be in \(0, 60\] s"),
    ("?timeout=61", r"timeout_s=61 must be in \(0, 60\] s"),
    ("?joint_speed_rad_s=1.5", "joint_speed_rad_s=1.5 must be in .* rad/s .*speed cap"),
    ("?watchdog=1&watchdog_hz=2", r"watchdog and watchdog_hz are the same option \(watchdog_hz, watchdog is its old"),
])
def test_bad_options_are_one_line_errors_before_connecting(options, message):
    with pytest.raises(BadInputError, match=message):
        open_arm("ur://127.0.0.1" + options)


def test_no_controller_at_the_address_is_a_clear_error_within_the_timeout():
    for timeout in ("timeout=0.5", "timeout_s=0.5"):
        start = time.monotonic()
        with pytest.raises(DriverInitError, match="refused the connection.*ping"):
            open_arm(f"ur://127.0.0.1?{timeout}")  # nothing listens on 127.0.0.1's UR ports
        assert time.monotonic() - start < 5


def test_a_controller_that_accepts_and_never_answers_does_not_freeze_the_driver():
    with FakeURController(silent=True) as ur:
        start = time.monotonic()
        with pytest.raises(DriverInitError, match="did not answer within 0.5 s"):
            open_arm(ur.uri + "?timeout=0.5")
        assert time.monotonic() - start < 6  # the 0.5 s deadline once (measured 0.50 s), not a frozen driver


def test_local_control_is_refused_with_what_to_do():
    with FakeURController(remote_control=False) as ur:
        status = probe_controller(ur.host, 1.0)
        assert status.remote_control == "false"
        with pytest.raises(DriverInitError, match="local control: switch it to remote control"):
            open_arm(ur.uri)


@pytest.mark.parametrize("fault, message", [
    ("protective-stop", "protective stop at station 1: .*clear it on the pendant"),
    ("emergency-stop", "emergency stop at station 1: release"),
    ("program-stopped", "control program on the robot stopped at station 1"),
])
def test_a_stop_during_a_move_is_one_line_and_keeps_the_stations_before(fault, message):
    with FakeURController(time_scale=4, faults=[f"{fault}@1"]) as ur:
        arm = open_arm(ur.uri + FAST)
        try:
            first = arm.move_to(STATIONS[0])
            start = time.monotonic()
            with pytest.raises(DriverOperationError, match=message) as caught:
                arm.move_to(STATIONS[1])
            assert time.monotonic() - start < 15
            assert "\n" not in str(caught.value)
            assert transform_distance(first, STATIONS[0])[1] < 2e-5
            truth = np.asarray(ur.sim("truth")["flange2base"])
            assert transform_distance(truth, STATIONS[1])[1] > 0.01  # stopped on the way
            assert ur.sim("truth")["moving"] is False
        finally:
            arm.close()


SLOW = "?speed=0.1&accel=0.5&settle_delay=0.02&watchdog=4"


@pytest.mark.parametrize("fault, message", [
    ("disconnect", "lost at station 0|no data from the UR controller .* at station 0"),
    ("freeze", "no data from the UR controller .* for .* s at station 0|did not answer"),
])
def test_a_lost_link_is_one_line_and_the_watchdog_stops_the_arm(fault, message):
    with FakeURController(time_scale=8, faults=[f"{fault}@1"]) as ur:
        with open_arm(ur.uri + FAST) as fast:
            fast.move_to(STATIONS[0])
        ur.sim("set", time_scale=1.0)  # the faulted move in real time, slower than the watchdog
        arm = open_arm(ur.uri + SLOW)
        try:
            start = time.monotonic()
            with pytest.raises(DriverOperationError, match=message) as caught:
                arm.move_to(STATIONS[1])
            # measured 2.5 s (disconnect) and 4.6 s (freeze: 1 s without data, then the stops' deadlines): 10x
            # that, not a hang (and not the 60 s settle timeout, whose error the match rules out)
            assert time.monotonic() - start < 50
            assert "\n" not in str(caught.value)
            time.sleep(0.5)
            state, truth = ur.sim("state"), ur.sim("truth")
            assert truth["moving"] is False and state["program_running"] is False
            assert any("watchdog expired" in line for line in state["log"])
            assert transform_distance(np.asarray(truth["flange2base"]), STATIONS[1])[1] > 0.03  # well short of it
        finally:
            arm.close()


def test_without_the_watchdog_a_lost_link_leaves_the_arm_moving_as_a_real_one_would():
    with FakeURController(time_scale=8, faults=["disconnect@1"]) as ur:
        with open_arm(ur.uri + FAST) as fast:
            fast.move_to(STATIONS[0])
        ur.sim("set", time_scale=1.0)
        arm = open_arm(ur.uri + SLOW.replace("watchdog=4", "watchdog=0"))
        try:
            with pytest.raises(DriverOperationError, match="lost|no data"):
                arm.move_to(STATIONS[1])
            assert ur.sim("truth")["moving"] is True  # nobody can stop it now: the reason for the watchdog
        finally:
            arm.close()


def test_ctrl_c_during_a_move_stops_the_arm_before_anything_else(controller):
    with open_arm(controller.uri + "?speed=0.05&settle_delay=0.02") as arm:
        arm.move_to(STATIONS[0])
        moves_before = controller.sim("state")["moves_started"]
        previous = signal.signal(signal.SIGALRM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
        try:
            signal.setitimer(signal.ITIMER_REAL, 0.15)
            with pytest.raises(KeyboardInterrupt):
                arm.move_to(STATIONS[2])
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        truth = controller.sim("truth")
        assert controller.sim("state")["moves_started"] == moves_before + 1  # the move had started
        assert truth["moving"] is False
        assert transform_distance(np.asarray(truth["flange2base"]), STATIONS[2])[1] > 0.05


def test_fault_names_are_checked():
    assert parse_faults(["protective-stop@3", "freeze"]) == ({3: "protective-stop"}, ["freeze"])
    with pytest.raises(ValueError, match="must be one of"):
        parse_faults(["meltdown@2"])


@pytest.mark.parametrize("joint_speed", ["joint_speed=0.25", "joint_speed_rad_s=0.25"])
def test_move_joint_goes_to_the_joints_checked_before_motion(controller, joint_speed):
    with open_arm(controller.uri + FAST + "&move=joint&" + joint_speed) as arm:
        assert arm.joint_speed_rad_s == 0.25
        assert arm.check_plan(STATIONS[:2]) == []
        checked = [list(q) for q in arm._joints.values()]
        for station, joints in zip(STATIONS[:2], checked):
            settled = arm.move_to(station)
            assert transform_distance(settled, station)[1] < 2e-5
            assert np.allclose(controller.sim("state")["q"], joints, atol=1e-3)  # moveJ to those joints


def test_the_driver_knows_an_e_series_arm_model_from_the_dashboard(controller):
    """The dashboard's robot model and PolyScope 5 name the kinematics the planner keeps stations within."""
    with open_arm(controller.uri + FAST) as arm:
        assert arm.arm_model == "ur5e"  # the fake answers "UR5" on PolyScope 5
    status = probe_controller(controller.host)
    assert status.robot_model == "UR5" and status.arm_model == "ur5e"
    status.controller_version = (3, 15, 8, 0)  # a CB3: no e-Series kinematics
    assert status.arm_model is None
    status.controller_version, status.robot_model = (5, 11, 0, 0), "UR7"  # a model hecal has no kinematics of
    assert status.arm_model is None


def test_the_joints_are_read_with_getactualq_and_match_the_reported_flange_pose(controller):
    from hecal.cell.ur_kinematics import ARM_MODELS

    with open_arm(controller.uri + FAST) as arm:
        joints = []
        for station in STATIONS[:2]:
            settled = arm.move_to(station)
            q = arm.read_joints()
            assert q.shape == (6,)
            # actual_q and actual_TCP_pose come from one controller: the nominal UR5e kinematics of the joints
            # is the flange pose it reports, to its encoder noise (two reads, two noise draws)
            rot, trans = transform_distance(ARM_MODELS["ur5e"].flange(q), settled)
            assert trans < 5e-5 and rot < 1e-4
            joints.append(q)
        assert np.abs(joints[1] - joints[0]).max() > 0.05  # read afresh at each station, not a cached value


def test_ctrl_c_while_a_call_thread_starts_releases_the_call_lock_once(controller, monkeypatch):
    """Ctrl-C can land while ``Thread.start`` waits for the new worker: the worker still runs the
    call and releases the one-at-a-time lock; the caller must not release it a second time (that
    raised 'release unlocked lock' in the worker and let two calls overlap)."""
    import threading

    errors = []
    monkeypatch.setattr(threading, "excepthook", lambda args: errors.append(args.exc_value))
    real_start = threading.Thread.start

    def start_then_ctrl_c(thread):
        real_start(thread)
        if thread.name.startswith("ur-getActualTCPPose"):
            raise KeyboardInterrupt

    with open_arm(controller.uri + FAST) as arm:
        monkeypatch.setattr(threading.Thread, "start", start_then_ctrl_c)
        with pytest.raises(KeyboardInterrupt):
            arm._call("getActualTCPPose", arm.receive.getActualTCPPose)
        monkeypatch.setattr(threading.Thread, "start", real_start)
        time.sleep(0.2)
        assert errors == []
        assert arm._call_lock.acquire(timeout=2.0)  # free again: the worker released it, once
        arm._call_lock.release()
        assert len(arm._call("getActualTCPPose", arm.receive.getActualTCPPose)) == 6


class _Receive:
    """An RTDE receive interface whose next packet tells of the protective stop that stopped the program."""

    def __init__(self):
        self.stamp, self.calls = 1.0, 0

    def isConnected(self):
        return True

    def getTimestamp(self):
        self.calls += 1
        if self.calls > 3:  # the next packet arrives while the driver waits for it
            self.stamp = 2.0
        return self.stamp

    def getSafetyStatusBits(self):
        from hecal.drivers.ur.protocol import SAFETY_BIT_PROTECTIVE_STOP

        return (1 << SAFETY_BIT_PROTECTIVE_STOP) if self.stamp > 1.0 else 0

    def getRobotMode(self):
        from hecal.drivers.ur.protocol import ROBOT_MODE_RUNNING

        return ROBOT_MODE_RUNNING


class _Control:
    def isConnected(self):
        return True

    def isProgramRunning(self):
        return False  # the control interface heard of the stopped program first


def test_a_protective_stop_told_after_the_program_stopped_is_named_as_the_stop():
    from hecal.drivers.ur.arm import URArm

    arm = object.__new__(URArm)  # the fault check alone, on the interfaces above
    arm.receive, arm.control, arm.host, arm._broken, arm._last_stamp = _Receive(), _Control(), "fake", None, None
    arm.stale_after_s, arm.station, arm.station_index = 1.0, 2, None
    with pytest.raises(DriverOperationError, match="protective stop at station 1: find the cause, clear it"):
        arm._check_faults()
