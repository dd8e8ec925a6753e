"""Universal Robots arms over ``ur_rtde``: ``ur://HOST?speed_m_s=0.1&accel_m_s2=0.3&tcp=flange``.

Frames and units: a station is the flange pose ``gripper2base`` (4x4, m) in the robot base frame,
whatever TCP is active; the controller speaks UR pose vectors ``[x, y, z, rx, ry, rz]`` (m, rad) of
the active TCP, converted here with the TCP offset ``tcp2flange``.

Connecting never freezes: ``ur_rtde``'s constructors hold the GIL while they wait for the
controller, so :func:`probe_controller` first checks every port with a timeout, asks the dashboard
server for the robot, safety, program and remote-control state, and walks the RTDE handshake the
constructors need (protocol and controller version, an output recipe, start, a first data
package); only then are ``RTDEReceiveInterface`` and ``RTDEControlInterface`` built. Their methods
release the GIL, so each control call runs in a worker thread with a deadline, one at a time (the
client is not thread-safe): a controller that stops answering is an error, not a hang, and after
one unanswered call the interface is not used again (only the dashboard's ``stop``).

Before the first motion every station is checked on the controller with
``isPoseWithinSafetyLimits`` and ``getInverseKinematicsHasSolution`` / ``getInverseKinematics``
(seeded with the previous station's joints). Moves are ``moveL`` (or ``moveJ`` to those joints with
``move=joint``), asynchronous, so Ctrl-C or any error reaches :meth:`URArm._stop` (``stopL`` /
``stopJ``, and the dashboard's ``stop`` if the control script does not answer) while the arm moves.
The controller's RTDE watchdog (``setWatchdog``, kicked from a background thread) stops the program,
and so the arm, when this process stops talking to it: a pulled cable, a hung or killed hecal.
While waiting, every read checks that data still arrives (the getters keep returning stale values
after a drop, so the RTDE timestamp must advance), and for protective, emergency and safeguard
stops, a stopped program and a powered-off arm; each becomes one line that says what to do.

The probe also refuses, in one line, input registers another RTDE client holds (the controller's
``IN_USE``; ``registers=upper`` moves to the upper range) and PolyScope X. The settle thresholds
come from the noise of the pose and speed reads, measured at open (:meth:`URArm._measure_noise`).
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np

from hecal.acquisition.devices import NOT_READY, READY, Arm, DiscoveredDevice, DriverURI, install_command
from hecal.drivers.ur.probe import probe_controller
from hecal.drivers.ur.protocol import (
    DASHBOARD_STOP,
    REGISTER_RANGES,
    ROBOT_MODE_RUNNING,
    SAFETY_BIT_PROTECTIVE_STOP,
    SAFETY_BIT_ROBOT_EMERGENCY_STOP,
    SAFETY_BIT_SAFEGUARD_STOP,
    SAFETY_BIT_SYSTEM_EMERGENCY_STOP,
    dashboard_connection,
    dashboard_request,
)
from hecal.errors import BadInputError, DriverInitError, DriverOperationError, DriverTimeoutError, one_line
from hecal.geometry.se3 import invert, pose_vector_from_transform, transform_distance, transform_from_pose_vector

log = logging.getLogger("hecal.drivers.ur")
#: ur_rtde interfaces of arms closed while a call was stuck inside them (never destroyed: see URArm._close).
_ABANDONED_INTERFACES: list = []

#: A bound on the distance from the base axis to the tool (m), to turn the tool-speed cap into a
#: joint-speed cap for moveJ (a UR5e's reach is 0.85 m, a UR10e's 1.3 m: use ``joint_speed_rad_s``).
TOOL_RADIUS_M = 1.0
#: Stops decelerate at these: joint moves (rad/s^2), linear moves (m/s^2).
STOP_JOINT_DECELERATION, STOP_TOOL_DECELERATION = 2.0, 4.0
#: Reads of ``actual_TCP_pose`` and ``actual_TCP_speed`` at rest, at the RTDE rate, that measure their
#: noise when the arm is opened; the settle thresholds are this many times the noise of a read's
#: difference from the first read, within the floors and caps below.
NOISE_READS, SETTLE_NOISE_FACTOR = 25, 4.0
#: (translation m, rotation rad, TCP speed m/s): the settle thresholds are never below SETTLE_FLOOR
#: (a noiseless controller) nor above SETTLE_CAP (the arm moved while the noise was measured).
SETTLE_FLOOR, SETTLE_CAP = (5e-6, 2e-5, 5e-5), (5e-4, 2e-3, 5e-3)


def _parse_tcp(text: str):
    if text in ("flange", "keep"):
        return text
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise BadInputError(f"tcp={text!r}: use flange, keep, or six numbers x,y,z,rx,ry,rz (m, rad)")
    if np.linalg.norm(values[:3]) > 1.0:
        raise BadInputError(f"tcp={text!r}: a TCP offset of more than 1 m: give metres, not millimetres")
    return np.array(values)



def _release_once(lock: threading.Lock):
    """A function that releases ``lock`` the first time it is called and does nothing after."""
    guard = threading.Lock()
    done = []

    def release() -> None:
        with guard:
            if not done:
                done.append(True)
                lock.release()

    return release

class URArm(Arm):
    """A Universal Robots arm (e-Series with PolyScope 5.10+, CB3 with 3.15+) over ``ur_rtde``.

    URI options (:attr:`OPTIONS`): ``speed_m_s`` (TCP speed of moveL; capped), ``accel_m_s2``,
    ``tcp`` (``flange``: set the TCP to the flange, the default; ``keep``: keep the pendant's TCP;
    or ``x,y,z,rx,ry,rz`` in m and rad), ``move`` (``linear`` for moveL, ``joint`` for moveJ to the
    checked joints), ``joint_speed_rad_s`` (for moveJ; capped so that a tool :data:`TOOL_RADIUS_M`
    from the base axis stays under the speed cap), ``timeout_s`` (for the probe and each controller
    call), ``frequency_hz`` (of RTDE data, 10..500), ``watchdog_hz`` (the controller stops the
    program when hecal is silent for ``1 / watchdog_hz`` s; 0 turns it off), ``settle_delay_s``,
    ``registers`` (``lower``, the default, or ``upper``: the general-purpose registers from 24 on,
    for a controller whose lower ones an EtherNet/IP or PROFINET adapter or a URCap holds; ur_rtde's
    ``FLAG_UPPER_RANGE_REGISTERS`` and ``use_upper_range_registers``).
    The old names ``speed``, ``accel``, ``joint_speed``, ``timeout``, ``frequency``, ``watchdog``
    and ``settle_delay`` still work (:attr:`OPTION_ALIASES`).

    Args:
        host: the controller's address.
        tcp, move: as the URI options.
        joint_speed_rad_s: moveJ's joint speed (rad/s).
        reply_timeout_s: the longest wait for each port and dashboard answer of the probe; each
            controller call waits at least 5 s (the URI's ``timeout_s``).
        frequency_hz: the RTDE data rate. watchdog_hz: the RTDE watchdog's rate, 0 for none.
        arm_options: :class:`hecal.acquisition.devices.Arm`'s (``speed_m_s``, ``accel_m_s2``,
            ``settle_delay_s``, ``limits``, ``timeout_s`` (the settle timeout), ...).
    """

    OPTIONS = {"speed_m_s": float, "accel_m_s2": float, "tcp": str, "move": str, "joint_speed_rad_s": float,
               "timeout_s": float, "frequency_hz": float, "watchdog_hz": float, "settle_delay_s": float,
               "registers": str}
    OPTION_ALIASES = {"speed": "speed_m_s", "accel": "accel_m_s2", "joint_speed": "joint_speed_rad_s",
                      "timeout": "timeout_s", "frequency": "frequency_hz", "watchdog": "watchdog_hz",
                      "settle_delay": "settle_delay_s"}

    def __init__(self, host: str, *, tcp: str = "flange", move: str = "linear", joint_speed_rad_s: float = 0.2,
                 reply_timeout_s: float = 2.0, frequency_hz: float = 125.0, watchdog_hz: float = 1.0,
                 registers: str = "lower", **arm_options):
        super().__init__(**arm_options)
        if move not in ("linear", "joint"):
            raise BadInputError(f"move={move!r}: use linear (moveL) or joint (moveJ)")
        joint_cap = min(self.limits.max_angular_speed_rad_s, self.limits.max_speed_m_s / TOOL_RADIUS_M)
        if not (0 < joint_speed_rad_s <= joint_cap + 1e-12):
            raise BadInputError(f"joint_speed_rad_s={joint_speed_rad_s:g} must be in (0, {joint_cap:g}] rad/s (the "
                                f"speed cap at {TOOL_RADIUS_M:g} m from the base axis)")
        if not (0 < reply_timeout_s <= 60):
            raise BadInputError(f"timeout_s={reply_timeout_s:g} must be in (0, 60] s")
        if not (10 <= frequency_hz <= 500):
            raise BadInputError(f"frequency_hz={frequency_hz:g} must be in [10, 500] Hz (125 for a CB3, up to 500 "
                                "e-Series)")
        if not (watchdog_hz == 0 or 0.2 <= watchdog_hz <= 50):
            raise BadInputError(f"watchdog_hz={watchdog_hz:g} must be 0 (off) or in [0.2, 50] Hz")
        if registers not in REGISTER_RANGES:
            raise BadInputError(f"registers={registers!r}: use lower (the default) or upper (the registers from 24 "
                                "on, when a fieldbus adapter or a URCap holds the lower ones)")
        self.host, self.registers = host, registers
        self.move_kind, self.joint_speed_rad_s = move, float(joint_speed_rad_s)
        self.joint_accel_rad_s2 = min(2 * self.joint_speed_rad_s, self.limits.max_accel_m_s2 / TOOL_RADIUS_M)
        self.call_timeout_s = max(5.0, reply_timeout_s)
        self.stale_after_s = max(1.0, 20.0 / frequency_hz)  # no new RTDE timestamp for this long: the link is lost
        self.station = 0
        self._tcp_request = _parse_tcp(tcp)
        self._joints: dict[bytes, list] = {}  # checked station -> joints, for moveJ
        self._last_joints: list = []
        self._checking_plan = False
        self._last_stamp: tuple[float, float] | None = None  # (RTDE timestamp, wall time it changed)
        self._call_lock = threading.Lock()
        self._broken: str | None = None  # why the interface must not be used again
        self._kicking = threading.Event()
        self.speed_threshold_m_s = SETTLE_FLOOR[2]  # set from the measured noise (_measure_noise)
        self.noise: dict[str, float] = {}
        self.control = self.receive = None
        try:
            import rtde_control
            import rtde_receive
        except ImportError:
            raise DriverInitError(f"the ur:// driver needs ur_rtde: {install_command('ur')}") from None
        self.status = probe_controller(host, reply_timeout_s, registers)
        self.arm_model = self.status.arm_model
        problem = self.status.problem()
        if problem:
            raise DriverInitError(problem)
        upper = registers == "upper"
        flags = int(rtde_control.RTDEControlInterface.Flags.FLAG_UPLOAD_SCRIPT)
        if upper:
            flags |= int(rtde_control.RTDEControlInterface.Flags.FLAG_UPPER_RANGE_REGISTERS)
        try:
            self.receive = rtde_receive.RTDEReceiveInterface(host, frequency_hz, [], False, upper)
            self.control = rtde_control.RTDEControlInterface(host, frequency_hz, flags)
            self.tcp2flange = self._setup_tcp()
            self._measure_noise(frequency_hz)
            if watchdog_hz:
                self._start_watchdog(watchdog_hz)
        except RuntimeError as exc:
            self._close()
            # another client may have taken the registers since the probe: ur_rtde then fails the input setup
            problem = probe_controller(host, reply_timeout_s, registers).problem()
            raise DriverInitError(problem or f"ur://{host}: ur_rtde could not connect: {one_line(exc)}") from None
        except BaseException:
            self._close()
            raise

    @classmethod
    def from_uri(cls, uri: DriverURI, *, timeout_s: float | None = None, **options) -> URArm:
        """``ur://HOST?speed_m_s=0.1&accel_m_s2=0.3&tcp=flange&move=linear&timeout_s=2&watchdog_hz=1``: the
        URI's ``timeout_s`` is the probe's and each call's (``reply_timeout_s``); the other options
        are constructor keywords as they are."""
        host = uri.location.strip("/")
        if not host or "/" in host:
            raise BadInputError(f"{uri.text}: give the controller's address, like ur://192.168.1.10")
        if timeout_s is not None:
            options["reply_timeout_s"] = timeout_s
        return cls(host, **options)

    @classmethod
    def discover(cls, *, locations=(), timeout_s: float = 2.0) -> list[DiscoveredDevice]:
        """Each controller at ``locations`` (``hecal devices --ur HOST``) checked by
        :func:`probe_controller` (no ``ur_rtde``, every step within ``timeout_s``): ready, or not
        ready and what to do. A controller on the network is not found by looking: without
        locations, nothing."""
        found = []
        for host in locations:
            status = probe_controller(host, timeout_s)
            problem = status.problem()
            found.append(DiscoveredDevice("ur", f"ur://{host}", problem or status.summary(),
                                          READY if problem is None else NOT_READY))
        return found

    # ------------------------------------------------------------------ controller calls
    def _call(self, what: str, function, *args, timeout_s: float | None = None):
        """``function(*args)`` in a worker thread, one call at a time; no answer within the deadline
        raises and leaves the interface unused from then on (the call may still be stuck in it)."""
        deadline_s = self.call_timeout_s if timeout_s is None else timeout_s
        if self._broken:
            raise DriverOperationError(self._broken)
        if not self._call_lock.acquire(timeout=deadline_s):
            raise DriverTimeoutError(f"ur://{self.host}: {what} waited {deadline_s:g} s for the previous call: "
                                     "check the network and the pendant, then resume")
        result: list = []
        failure: list = []
        entered = threading.Event()
        release = _release_once(self._call_lock)

        def run():
            entered.set()
            try:
                result.append(function(*args))
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                failure.append(exc)
            finally:
                release()

        worker = threading.Thread(target=run, name=f"ur-{what}", daemon=True)
        try:
            worker.start()
        except BaseException as exc:
            # Ctrl-C while start() waits for the new thread: the worker runs and releases the lock
            # itself; it never ran only if the thread could not be made (or Ctrl-C came first).
            if not entered.wait(0.5 if isinstance(exc, KeyboardInterrupt) else 0.0):
                release()
            raise
        worker.join(deadline_s)
        if worker.is_alive():
            self._broken = (f"ur://{self.host}: the controller did not answer {what} within {deadline_s:g} s: check "
                            "the network and the pendant, then resume")
            raise DriverTimeoutError(self._broken)
        if failure:
            raise DriverOperationError(f"ur://{self.host}: {what} failed: {one_line(failure[0])}") from None
        return result[0]

    def _command(self, what: str, function, *args):
        """A command the control script must acknowledge: False means it refused, so say why."""
        ok = self._call(what, function, *args)
        if ok is False:
            self._check_faults()
            raise DriverOperationError(
                f"ur://{self.host}: the controller refused {what}: check the pendant's log, then resume"
            )
        return ok

    def _setup_tcp(self) -> np.ndarray:
        if isinstance(self._tcp_request, str) and self._tcp_request == "keep":
            offset = list(self._call("getTCPOffset", self.control.getTCPOffset))
            if len(offset) != 6 or not all(math.isfinite(v) for v in offset):
                raise DriverInitError(f"ur://{self.host}: the controller gave no TCP offset ({offset}): use tcp=flange "
                                      "or tcp=x,y,z,rx,ry,rz")
        else:
            offset = np.zeros(6) if isinstance(self._tcp_request, str) else self._tcp_request
            self._command("setTcp", self.control.setTcp, [float(v) for v in offset])
        return transform_from_pose_vector(np.asarray(offset, dtype=float))

    def _start_watchdog(self, frequency_hz: float) -> None:
        """The controller stops the program when no command arrives for ``1 / frequency_hz`` s; a
        background thread kicks it four times as often, through the same one-at-a-time calls, so a
        stuck call or a dead link lets it expire."""
        self._command("setWatchdog", self.control.setWatchdog, float(frequency_hz))
        period = 1.0 / (4 * frequency_hz)
        self._kicking.set()

        def kick():
            while self._kicking.is_set() and not self._broken:
                if not self.control.isProgramRunning():
                    return  # stopped already: nothing left for the watchdog to stop
                if self._call_lock.acquire(timeout=period):
                    try:
                        self.control.kickWatchdog()
                    except Exception as exc:  # noqa: BLE001 - a failed kick lets the watchdog stop the arm
                        log.debug("watchdog kick failed: %s", exc)
                    finally:
                        self._call_lock.release()
                time.sleep(period)

        threading.Thread(target=kick, name="ur-watchdog", daemon=True).start()

    def _measure_noise(self, frequency_hz: float) -> None:
        """Set the settle thresholds from the noise of the controller's reads at rest.

        :data:`NOISE_READS` reads of ``actual_TCP_pose`` and ``actual_TCP_speed``, one per RTDE
        period: each pose's distance from the first (translation m, rotation rad) and each linear
        speed (m/s), as RMS. ``settle_tolerance_m`` / ``settle_tolerance_rad`` (how far the settle
        window's reads may be from the last) and ``speed_threshold_m_s`` (below it the arm counts as
        still) are :data:`SETTLE_NOISE_FACTOR` times those, within :data:`SETTLE_FLOOR` and
        :data:`SETTLE_CAP`. :attr:`noise` keeps the measured RMS.
        """
        poses, speeds = [], []
        for _ in range(NOISE_READS):
            poses.append(transform_from_pose_vector(np.asarray(self.receive.getActualTCPPose(), dtype=float)))
            speeds.append(float(np.linalg.norm(self.receive.getActualTCPSpeed()[:3])))
            time.sleep(1.0 / frequency_hz)
        rotation, translation = transform_distance(np.stack(poses), poses[0][None])
        rms = [float(np.sqrt(np.mean(np.square(values)))) for values in (translation[1:], rotation[1:], speeds)]
        self.noise = dict(zip(("translation_m", "rotation_rad", "speed_m_s"), rms))
        thresholds = [min(max(SETTLE_NOISE_FACTOR * value, floor), cap)
                      for value, floor, cap in zip(rms, SETTLE_FLOOR, SETTLE_CAP)]
        self.settle_tolerance_m, self.settle_tolerance_rad, self.speed_threshold_m_s = thresholds
        if any(SETTLE_NOISE_FACTOR * value > cap for value, cap in zip(rms, SETTLE_CAP)):
            log.warning("ur://%s: the pose or speed reads vary more at rest than an e-Series' (%s): the arm moved or "
                        "shook while hecal measured them; the settle thresholds are capped", self.host,
                        ", ".join(f"{k} {v:.3g}" for k, v in self.noise.items()))
        log.info("ur://%s: read noise %s; settled within %.3g mm, %.3g mrad, below %.3g mm/s", self.host, self.noise,
                 thresholds[0] * 1e3, thresholds[1] * 1e3, thresholds[2] * 1e3)

    # ------------------------------------------------------------------ faults
    def _station_label(self) -> str:
        index = self.station_index if self.station_index is not None else self.station - 1
        return f" at station {index}" if self.station else ""

    def _raise_if_disconnected(self, station: str, resume: str) -> None:
        """Raise one line when either RTDE interface has lost its connection."""
        if not self.receive.isConnected() or not self.control.isConnected():
            raise DriverOperationError(
                f"connection to the UR controller ur://{self.host} lost{station}: check the network cable and the "
                f"controller, {resume}"
            )

    def _raise_for_stops(self, station: str, resume: str) -> None:
        """Raise one line for an emergency, protective or safeguard stop in the latest RTDE packet, or an
        arm that is no longer running."""
        receive = self.receive
        bits = receive.getSafetyStatusBits()
        if bits & ((1 << SAFETY_BIT_ROBOT_EMERGENCY_STOP) | (1 << SAFETY_BIT_SYSTEM_EMERGENCY_STOP)):
            raise DriverOperationError(
                f"emergency stop{station}: release the emergency stop, power on and release the brakes, {resume}"
            )
        if bits & (1 << SAFETY_BIT_PROTECTIVE_STOP):
            raise DriverOperationError(f"protective stop{station}: find the cause, clear it on the pendant, {resume}")
        if bits & (1 << SAFETY_BIT_SAFEGUARD_STOP):
            raise DriverOperationError(f"safeguard stop{station} (a safety input opened): close it, {resume}")
        if receive.getRobotMode() != ROBOT_MODE_RUNNING:
            raise DriverOperationError(
                f"the arm is no longer running{station} (robot mode {receive.getRobotMode()}): power it on and release "
                f"the brakes, {resume}"
            )

    def _await_next_packet(self, stamp: float, timeout_s: float = 0.25) -> None:
        """Wait (at most ``timeout_s``) until an RTDE packet newer than ``stamp`` has arrived."""
        deadline = time.monotonic() + timeout_s
        while self.receive.getTimestamp() == stamp and time.monotonic() < deadline:
            time.sleep(0.002)

    def _check_faults(self) -> None:
        """Raise one line for a lost connection, a stop or a stopped program; else return."""
        station, resume = self._station_label(), "then resume"
        receive = self.receive
        if self._broken:
            raise DriverOperationError(self._broken)
        if receive is None or self.control is None:
            raise DriverOperationError(f"ur://{self.host}: the arm was closed: open it again to use it")
        self._raise_if_disconnected(station, resume)
        stamp, now = receive.getTimestamp(), time.monotonic()
        if self._last_stamp is None or stamp != self._last_stamp[0]:
            self._last_stamp = (stamp, now)
        elif now - self._last_stamp[1] > self.stale_after_s:
            raise DriverOperationError(
                f"no data from the UR controller ur://{self.host} for {now - self._last_stamp[1]:.1f} s{station} (the "
                f"connection is lost or the controller hangs): check the network cable and the controller, {resume}"
            )
        self._raise_for_stops(station, resume)
        if not self.control.isProgramRunning():
            # the control interface can tell of the stopped program before the next RTDE packet tells of the
            # stop (or the lost link) that stopped it: that is named from a packet received after the program's state
            self._await_next_packet(stamp)
            self._raise_if_disconnected(station, resume)
            self._raise_for_stops(station, resume)
            raise DriverOperationError(
                f"the control program on the robot stopped{station} (stop pressed on the pendant, the RTDE watchdog, "
                f"or a script error: see the pendant's log), {resume}"
            )

    # ------------------------------------------------------------------ poses
    def _tcp_pose(self, gripper2base: np.ndarray) -> list:
        return [float(v) for v in pose_vector_from_transform(gripper2base @ self.tcp2flange)]

    def _check_station(self, gripper2base: np.ndarray) -> str | None:
        pose = self._tcp_pose(gripper2base)
        if not self._call("isPoseWithinSafetyLimits", self.control.isPoseWithinSafetyLimits, pose):
            self._check_faults()
            return "outside the robot's safety limits (safety planes, joint or tool limits set on the pendant)"
        # within check_plan the arm will come from the previous station; a single check starts from here
        qnear = self._last_joints if self._checking_plan and self._joints else self.receive.getActualQ()
        if not self._call("getInverseKinematicsHasSolution", self.control.getInverseKinematicsHasSolution, pose, qnear):
            self._check_faults()
            return "out of reach: the controller finds no inverse kinematics solution"
        joints = self._call("getInverseKinematics", self.control.getInverseKinematics, pose, qnear)
        if len(joints) != 6:
            self._check_faults()
            return "out of reach: the controller's inverse kinematics failed"
        self._joints[np.round(gripper2base, 9).tobytes()] = list(joints)
        self._last_joints = list(joints)
        return None

    def check_plan(self, stations) -> list[str]:
        """Every station on the controller, each IK seeded with the previous station's joints."""
        self._joints.clear()
        self._checking_plan = True
        try:
            return super().check_plan(stations)
        finally:
            self._checking_plan = False

    def _move(self, gripper2base: np.ndarray, speed_m_s: float, accel_m_s2: float) -> None:
        self._check_faults()
        self.station += 1
        if self.move_kind == "joint":
            joints = self._joints[np.round(gripper2base, 9).tobytes()]  # move_to checked it just now
            self._command("moveJ", self.control.moveJ, joints, self.joint_speed_rad_s, self.joint_accel_rad_s2, True)
        else:
            self._command("moveL", self.control.moveL, self._tcp_pose(gripper2base), speed_m_s, accel_m_s2, True)

    def _read_pose(self) -> np.ndarray:
        self._check_faults()
        tcp2base = transform_from_pose_vector(np.asarray(self.receive.getActualTCPPose(), dtype=float))
        return tcp2base @ invert(self.tcp2flange)

    def _read_joints(self) -> list:
        self._check_faults()
        return list(self.receive.getActualQ())

    can_teach = True

    def _set_teach_mode(self, on: bool) -> None:
        """ur_rtde's ``teachMode`` / ``endTeachMode``: freedrive, the arm moved by hand."""
        self._check_faults()
        if on:
            self._command("teachMode", self.control.teachMode)
        else:
            self._command("endTeachMode", self.control.endTeachMode)

    def _is_moving(self) -> bool:
        self._check_faults()
        if self.control.getAsyncOperationProgress() >= 0:
            return True
        return float(np.linalg.norm(self.receive.getActualTCPSpeed()[:3])) > self.speed_threshold_m_s

    def _stop(self) -> None:
        if self.control is not None and not self._broken:
            try:
                if self.move_kind == "joint":
                    self._call("stopJ", self.control.stopJ, STOP_JOINT_DECELERATION, timeout_s=1.0)
                else:
                    self._call("stopL", self.control.stopL, STOP_TOOL_DECELERATION, timeout_s=1.0)
                return
            except Exception as exc:  # noqa: BLE001 - fall back to the dashboard's stop
                log.error("stopping through the control script failed (%s): stopping the program from the dashboard",
                          exc)
        sock, reader = dashboard_connection(self.host, 1.0)
        with sock:
            dashboard_request(reader, sock, DASHBOARD_STOP)

    def _close(self) -> None:
        self._kicking.clear()
        for name in ("control", "receive"):
            interface = getattr(self, name, None)
            if interface is None or self._broken:
                continue  # a call may still be stuck inside it: leave it to the process's exit
            try:
                if name == "control":
                    self._call("stopScript", interface.stopScript, timeout_s=2.0)
                self._call("disconnect", interface.disconnect, timeout_s=3.0)
            except Exception as exc:  # noqa: BLE001 - closing must not mask the original error
                log.warning("closing %s: %s", name, exc)
        # Release the interfaces now rather than whenever the garbage collector gets to them: their
        # destructors block for about a second, which must not fall inside another arm's watchdog
        # window. Interfaces a call may still be stuck in are kept until the process exits.
        released = [interface for interface in (self.control, self.receive) if interface is not None]
        self.control = self.receive = None
        if self._broken:
            _ABANDONED_INTERFACES.extend(released)
        del released
