"""Universal Robots arms over ``ur_rtde``: ``ur://HOST?speed=0.1&accel=0.3&tcp=flange``.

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
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from hecal.acquisition.devices import Arm, DriverURI
from hecal.errors import BadInputError, DriverInitError, DriverOperationError, DriverTimeoutError
from hecal.geometry.se3 import invert, pose_vector_from_transform, transform_from_pose_vector

log = logging.getLogger("hecal.drivers.ur")

DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004
PORT_NAMES = {DASHBOARD_PORT: "dashboard", SCRIPT_PORT: "script", RTDE_PORT: "RTDE"}
#: The oldest controllers with every call the driver makes (``get_inverse_kin_has_solution``):
#: PolyScope 5.10 (e-Series) and 3.15 (CB3).
MIN_VERSION = {5: (5, 10), 3: (3, 15)}
#: A bound on the distance from the base axis to the tool (m), to turn the tool-speed cap into a
#: joint-speed cap for moveJ (a UR5e's reach is 0.85 m, a UR10e's 1.3 m: use ``joint_speed``).
TOOL_RADIUS_M = 1.0
#: Stops decelerate at these: joint moves (rad/s^2), linear moves (m/s^2).
STOP_JOINT_DECELERATION, STOP_TOOL_DECELERATION = 2.0, 4.0
# RTDE message types and safety status bits, robot modes (UR's RTDE guide).
_RTDE_PROTOCOL, _RTDE_VERSION, _RTDE_OUTPUTS, _RTDE_START, _RTDE_DATA, _RTDE_TEXT = 86, 118, 79, 83, 85, 77
_PROTECTIVE_BIT, _SAFEGUARD_BIT, _SYSTEM_ESTOP_BIT, _ROBOT_ESTOP_BIT = 2, 4, 5, 6
_ROBOT_MODE_RUNNING = 7


def _one_line(text) -> str:
    return " ".join(str(text).split())


@dataclass
class ControllerStatus:
    """What :func:`probe_controller` learnt about a UR controller (dashboard answers verbatim)."""

    host: str
    ports: dict = field(default_factory=dict)  # port -> "open" | what went wrong
    polyscope: str = ""
    robot_mode: str = ""
    safety: str = ""
    remote_control: str = ""
    program: str = ""
    rtde: str = ""
    controller_version: tuple = ()

    def problem(self) -> str | None:
        """Why hecal cannot drive this controller now (one line saying what to do), or None."""
        where = f"ur://{self.host}"
        for port, state in self.ports.items():
            if state != "open":
                return (f"{where}: the {PORT_NAMES[port]} port {port} {state}: check that the controller is on and "
                        f"reachable (ping {self.host}) and that no firewall blocks it")
        if self.rtde != "ok":
            return f"{where}: RTDE {self.rtde}: restart the controller, or close other RTDE clients"
        if self.controller_version:
            major = self.controller_version[0]
            oldest = MIN_VERSION.get(major, MIN_VERSION[5])
            if tuple(self.controller_version[:2]) < oldest:
                version = ".".join(str(v) for v in self.controller_version)
                return (f"{where}: PolyScope {version} lacks calls hecal needs: update the controller to "
                        f"{oldest[0]}.{oldest[1]} or newer")
        safety = self.safety.upper()
        if "EMERGENCY" in safety:
            return f"{where}: emergency stop ({self.safety}): release it, then power on and release the brakes"
        if "PROTECTIVE" in safety:
            return f"{where}: protective stop ({self.safety}): find the cause, then clear it on the pendant"
        if self.safety and "NORMAL" not in safety and "REDUCED" not in safety:
            return f"{where}: the robot is not in normal safety mode ({self.safety}): clear it on the pendant"
        if self.robot_mode and "RUNNING" not in self.robot_mode.upper():
            return (f"{where}: the arm is not running ({self.robot_mode}): power it on and release the brakes on the "
                    "pendant")
        if self.remote_control.strip().lower() == "false":
            return (f"{where}: the robot is in local control: switch it to remote control on the pendant (the icon at "
                    "the top right)")
        if self.program.upper().startswith("PLAYING") and ".urp" in self.program:
            return (f"{where}: a pendant program is running ({self.program}): stop it on the pendant, then retry "
                    "(hecal replaces the running program with its own)")
        return None


def _dashboard_connection(host: str, timeout_s: float):
    """``(socket, reader)`` of the dashboard server at ``host``, its greeting read."""
    sock = socket.create_connection((host, DASHBOARD_PORT), timeout=timeout_s)
    reader = sock.makefile("rb")
    if not reader.readline():
        sock.close()
        raise ConnectionError("closed")
    return sock, reader


def _dashboard(reader, sock, command: str) -> str:
    sock.sendall(command.encode() + b"\n")
    line = reader.readline()
    if not line:
        raise ConnectionError("closed")
    return line.decode("utf-8", "replace").strip()


def _port_state(host: str, port: int, timeout_s: float) -> str:
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
        return "open"
    except TimeoutError:
        return f"did not answer within {timeout_s:g} s"
    except ConnectionRefusedError:
        return "refused the connection"
    except OSError as exc:
        return f"cannot be reached ({_one_line(exc.strerror or exc)})"


def probe_controller(host: str, timeout_s: float = 2.0) -> ControllerStatus:
    """Check a UR controller without ``ur_rtde``: ports, dashboard state, the RTDE handshake, each
    step with a timeout of ``timeout_s`` (s)."""
    if not (0 < timeout_s <= 60):
        raise BadInputError(f"timeout {timeout_s:g} s must be in (0, 60]")
    status = ControllerStatus(host)
    for port in (DASHBOARD_PORT, RTDE_PORT, SCRIPT_PORT):
        status.ports[port] = _port_state(host, port, timeout_s)
    if any(state != "open" for state in status.ports.values()):
        return status
    try:
        sock, reader = _dashboard_connection(host, timeout_s)
        with sock:
            status.polyscope = _dashboard(reader, sock, "PolyscopeVersion")
            status.robot_mode = _dashboard(reader, sock, "robotmode").removeprefix("Robotmode: ")
            status.safety = _dashboard(reader, sock, "safetystatus").removeprefix("Safetystatus: ")
            status.remote_control = _dashboard(reader, sock, "is in remote control")
            status.program = _dashboard(reader, sock, "programState")
    except TimeoutError:
        status.ports[DASHBOARD_PORT] = f"accepted but did not answer within {timeout_s:g} s"
        return status
    except OSError as exc:
        status.ports[DASHBOARD_PORT] = f"dropped the connection ({_one_line(exc)})"
        return status
    status.rtde, status.controller_version = _probe_rtde(host, timeout_s)
    return status


def rtde_frame(kind: int, payload: bytes = b"") -> bytes:
    """One RTDE message: ``uint16 size`` (header included), ``uint8 type``, payload (big-endian)."""
    return struct.pack(">HB", len(payload) + 3, kind) + payload


def receive_rtde_frame(sock) -> tuple[int, bytes]:
    """The next RTDE message on ``sock``: ``(type, payload)``."""
    size, kind = struct.unpack(">HB", receive_exactly(sock, 3))
    return kind, receive_exactly(sock, size - 3) if size > 3 else b""


def _rtde_request(sock, kind: int, payload: bytes = b"") -> bytes:
    sock.sendall(rtde_frame(kind, payload))
    while True:
        answer, body = receive_rtde_frame(sock)
        if answer == kind:
            return body
        if answer != _RTDE_TEXT:  # text messages may come in between
            raise ValueError(f"answered message type {answer} to a request of type {kind}")


def receive_exactly(sock, n: int) -> bytes:
    """``n`` bytes from ``sock`` (its timeout applies to each read); ConnectionError if it closes first."""
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("closed the connection")
        data += chunk
    return data


def _probe_rtde(host: str, timeout_s: float) -> tuple[str, tuple]:
    """The RTDE handshake ``ur_rtde``'s constructors make (UR's RTDE guide, protocol version 2):
    ``("ok", controller version)`` or what went wrong."""
    version: tuple = ()
    try:
        with socket.create_connection((host, RTDE_PORT), timeout=timeout_s) as sock:
            if not _rtde_request(sock, _RTDE_PROTOCOL, struct.pack(">H", 2))[:1] == b"\x01":
                return "refused protocol version 2 (a controller older than 3.4?)", version
            version = struct.unpack(">IIII", _rtde_request(sock, _RTDE_VERSION)[:16])
            types = _rtde_request(sock, _RTDE_OUTPUTS, struct.pack(">d", 10.0) + b"timestamp")[1:]
            if types != b"DOUBLE":
                return f"does not offer the timestamp output ({types!r})", version
            if not _rtde_request(sock, _RTDE_START)[:1] == b"\x01":
                return "refused to start the data stream", version
            while receive_rtde_frame(sock)[0] != _RTDE_DATA:
                pass
            return "ok", version
    except TimeoutError:
        return f"accepted but did not answer the handshake within {timeout_s:g} s", version
    except (OSError, ValueError, struct.error) as exc:
        return f"failed during the handshake ({_one_line(exc)})", version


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


class URArm(Arm):
    """A Universal Robots arm (e-Series with PolyScope 5.10+, CB3 with 3.15+) over ``ur_rtde``.

    URI options (:attr:`OPTIONS`): ``speed`` (m/s, TCP speed of moveL; capped), ``accel`` (m/s^2),
    ``tcp`` (``flange``: set the TCP to the flange, the default; ``keep``: keep the pendant's TCP;
    or ``x,y,z,rx,ry,rz`` in m and rad), ``move`` (``linear`` for moveL, ``joint`` for moveJ to the
    checked joints), ``joint_speed`` (rad/s for moveJ; capped so that a tool :data:`TOOL_RADIUS_M`
    from the base axis stays under the speed cap), ``timeout`` (s, for the probe and each controller
    call), ``frequency`` (Hz of RTDE data, 10..500), ``watchdog`` (Hz: the controller stops the
    program when hecal is silent for ``1 / watchdog`` s; 0 turns it off), ``settle_delay`` (s).
    """

    OPTIONS = {"speed": float, "accel": float, "tcp": str, "move": str, "joint_speed": float, "timeout": float,
               "frequency": float, "watchdog": float, "settle_delay": float}

    def __init__(self, host: str, *, tcp: str = "flange", move: str = "linear", joint_speed: float = 0.2,
                 timeout: float = 2.0, frequency: float = 125.0, watchdog: float = 1.0, **arm_options):
        super().__init__(**arm_options)
        if move not in ("linear", "joint"):
            raise BadInputError(f"move={move!r}: use linear (moveL) or joint (moveJ)")
        joint_cap = min(self.limits.max_angular_speed_rad_s, self.limits.max_speed_m_s / TOOL_RADIUS_M)
        if not (0 < joint_speed <= joint_cap + 1e-12):
            raise BadInputError(f"joint_speed {joint_speed:g} rad/s must be in (0, {joint_cap:g}] (the speed cap at "
                                f"{TOOL_RADIUS_M:g} m from the base axis)")
        if not (0 < timeout <= 60):
            raise BadInputError(f"timeout {timeout:g} s must be in (0, 60]")
        if not (10 <= frequency <= 500):
            raise BadInputError(f"frequency {frequency:g} Hz must be in [10, 500] (125 for a CB3, up to 500 e-Series)")
        if not (watchdog == 0 or 0.2 <= watchdog <= 50):
            raise BadInputError(f"watchdog {watchdog:g} Hz must be 0 (off) or in [0.2, 50]")
        self.host = host
        self.move_kind, self.joint_speed = move, float(joint_speed)
        self.joint_accel = min(2 * self.joint_speed, self.limits.max_accel_m_s2 / TOOL_RADIUS_M)
        self.call_timeout_s = max(5.0, timeout)
        self.stale_after_s = max(1.0, 20.0 / frequency)  # no new RTDE timestamp for this long: the link is lost
        self.station = 0
        self._tcp_request = _parse_tcp(tcp)
        self._joints: dict[bytes, list] = {}  # checked station -> joints, for moveJ
        self._last_joints: list = []
        self._checking_plan = False
        self._last_stamp: tuple[float, float] | None = None  # (RTDE timestamp, wall time it changed)
        self._call_lock = threading.Lock()
        self._broken: str | None = None  # why the interface must not be used again
        self._kicking = threading.Event()
        self.control = self.receive = None
        try:
            import rtde_control
            import rtde_receive
        except ImportError:
            raise DriverInitError("the ur:// driver needs ur_rtde: pip install 'hecal[ur]'") from None
        self.status = probe_controller(host, timeout)
        problem = self.status.problem()
        if problem:
            raise DriverInitError(problem)
        try:
            self.receive = rtde_receive.RTDEReceiveInterface(host, frequency)
            self.control = rtde_control.RTDEControlInterface(host, frequency)
            self.tcp2flange = self._setup_tcp()
            if watchdog:
                self._start_watchdog(watchdog)
        except RuntimeError as exc:
            self._close()
            raise DriverInitError(f"ur://{host}: ur_rtde could not connect: {_one_line(exc)}") from None
        except BaseException:
            self._close()
            raise

    @classmethod
    def from_uri(cls, uri: DriverURI, *, speed: float | None = None, accel: float | None = None,
                 settle_delay: float | None = None, **options):
        host = uri.location.strip("/")
        if not host or "/" in host:
            raise BadInputError(f"{uri.text}: give the controller's address, like ur://192.168.1.10")
        if speed is not None:
            options["speed_m_s"] = speed
        if accel is not None:
            options["accel_m_s2"] = accel
        if settle_delay is not None:
            options["settle_delay_s"] = settle_delay
        return cls(host, **options)

    # ------------------------------------------------------------------ controller calls
    def _call(self, what: str, function, *args, timeout_s: float | None = None):
        """``function(*args)`` in a worker thread, one call at a time; no answer within the deadline
        raises and leaves the interface unused from then on (the call may still be stuck in it)."""
        deadline_s = self.call_timeout_s if timeout_s is None else timeout_s
        if self._broken:
            raise DriverOperationError(self._broken)
        if not self._call_lock.acquire(timeout=deadline_s):
            raise DriverTimeoutError(f"ur://{self.host}: {what} waited {deadline_s:g} s for the previous call: "
                                     "check the network and the pendant, then resume with --resume DIR")
        result: list = []
        failure: list = []

        def run():
            try:
                result.append(function(*args))
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                failure.append(exc)
            finally:
                self._call_lock.release()

        worker = threading.Thread(target=run, name=f"ur-{what}", daemon=True)
        try:
            worker.start()
        except BaseException:
            self._call_lock.release()
            raise
        worker.join(deadline_s)
        if worker.is_alive():
            self._broken = (f"ur://{self.host}: the controller did not answer {what} within {deadline_s:g} s: check "
                            "the network and the pendant, then resume with --resume DIR")
            raise DriverTimeoutError(self._broken)
        if failure:
            raise DriverOperationError(f"ur://{self.host}: {what} failed: {_one_line(failure[0])}") from None
        return result[0]

    def _command(self, what: str, function, *args):
        """A command the control script must acknowledge: False means it refused, so say why."""
        ok = self._call(what, function, *args)
        if ok is False:
            self._check_faults()
            raise DriverOperationError(
                f"ur://{self.host}: the controller refused {what}: check the pendant's log, then resume with "
                "--resume DIR"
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

    # ------------------------------------------------------------------ faults
    def _station_label(self) -> str:
        index = self.station_index if self.station_index is not None else self.station - 1
        return f" at station {index}" if self.station else ""

    def _check_faults(self) -> None:
        """Raise one line for a lost connection, a stop or a stopped program; else return."""
        station, resume = self._station_label(), "then resume with --resume DIR"
        receive = self.receive
        if self._broken:
            raise DriverOperationError(self._broken)
        if not receive.isConnected() or not self.control.isConnected():
            raise DriverOperationError(
                f"connection to the UR controller ur://{self.host} lost{station}: check the network cable and the "
                f"controller, {resume}"
            )
        stamp, now = receive.getTimestamp(), time.monotonic()
        if self._last_stamp is None or stamp != self._last_stamp[0]:
            self._last_stamp = (stamp, now)
        elif now - self._last_stamp[1] > self.stale_after_s:
            raise DriverOperationError(
                f"no data from the UR controller ur://{self.host} for {now - self._last_stamp[1]:.1f} s{station} (the "
                f"connection is lost or the controller hangs): check the network cable and the controller, {resume}"
            )
        bits = receive.getSafetyStatusBits()
        if bits & ((1 << _ROBOT_ESTOP_BIT) | (1 << _SYSTEM_ESTOP_BIT)):
            raise DriverOperationError(
                f"emergency stop{station}: release the emergency stop, power on and release the brakes, {resume}"
            )
        if bits & (1 << _PROTECTIVE_BIT):
            raise DriverOperationError(f"protective stop{station}: find the cause, clear it on the pendant, {resume}")
        if bits & (1 << _SAFEGUARD_BIT):
            raise DriverOperationError(f"safeguard stop{station} (a safety input opened): close it, {resume}")
        if receive.getRobotMode() != _ROBOT_MODE_RUNNING:
            raise DriverOperationError(
                f"the arm is no longer running{station} (robot mode {receive.getRobotMode()}): power it on and release "
                f"the brakes, {resume}"
            )
        if not self.control.isProgramRunning():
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
            self._command("moveJ", self.control.moveJ, joints, self.joint_speed, self.joint_accel, True)
        else:
            self._command("moveL", self.control.moveL, self._tcp_pose(gripper2base), speed_m_s, accel_m_s2, True)

    def _read_pose(self) -> np.ndarray:
        self._check_faults()
        tcp2base = transform_from_pose_vector(np.asarray(self.receive.getActualTCPPose(), dtype=float))
        return tcp2base @ invert(self.tcp2flange)

    def _is_moving(self) -> bool:
        self._check_faults()
        if self.control.getAsyncOperationProgress() >= 0:
            return True
        return float(np.linalg.norm(self.receive.getActualTCPSpeed()[:3])) > 1e-4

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
        sock, reader = _dashboard_connection(self.host, 1.0)
        with sock:
            _dashboard(reader, sock, "stop")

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
