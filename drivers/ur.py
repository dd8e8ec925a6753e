"""Universal Robots arms over ``ur_rtde``: ``ur://HOST?speed=0.1&accel=0.3&tcp=flange``.

Frames and units: a station is the flange pose ``gripper2base`` (4x4, m) in the robot base frame,
whatever TCP is active; the controller speaks UR pose vectors ``[x, y, z, rx, ry, rz]`` (m, rad) of
the active TCP, converted here with the TCP offset ``tcp2flange``.

Connecting never freezes: ``ur_rtde``'s constructors hold the GIL while they wait for the
controller, so :func:`probe_controller` first checks every port with a timeout, asks the dashboard
server for the robot, safety and remote-control state, and checks that RTDE answers a protocol
request; only then are ``RTDEReceiveInterface`` and ``RTDEControlInterface`` built. Their methods
release the GIL, so each call runs in a worker thread with a deadline (:attr:`URArm.call_timeout_s`):
a controller that stops answering is an error, not a hang.

Before the first motion every station is checked on the controller with
``isPoseWithinSafetyLimits`` and ``getInverseKinematicsHasSolution`` / ``getInverseKinematics``
(seeded with the previous station's joints). Moves are ``moveL`` (or ``moveJ`` to those joints with
``move=joint``), asynchronous, so Ctrl-C or any error reaches :meth:`URArm._stop` (``stopL``, and the
dashboard's ``stop`` if the control script does not answer) while the arm moves. While waiting, every
read checks that data still arrives (the getters keep returning stale values after a drop, so the
RTDE timestamp must advance), and for protective stop, emergency stop, a stopped program and a
powered-off arm; each becomes one line that says what to do.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from hecal.devices import Arm, DriverURI
from hecal.errors import BadInputError, DriverInitError, DriverOperationError, DriverTimeoutError
from hecal.se3 import invert, pose_vector_from_transform, transform_from_pose_vector

log = logging.getLogger("hecal.drivers.ur")

DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004
PORT_NAMES = {DASHBOARD_PORT: "dashboard", SCRIPT_PORT: "script", RTDE_PORT: "RTDE"}
#: RTDE data older than this (s of wall time without a new timestamp) means the connection is lost.
STALE_AFTER_S = 0.5
# RTDE safety status bits and robot modes (UR's RTDE guide).
_PROTECTIVE_BIT, _ROBOT_ESTOP_BIT, _SYSTEM_ESTOP_BIT, _SAFEGUARD_BIT = 2, 6, 5, 4
_ROBOT_MODE_RUNNING = 7


@dataclass
class ControllerStatus:
    """What :func:`probe_controller` learnt about a UR controller (dashboard answers verbatim)."""

    host: str
    ports: dict  # port -> "open" | reason
    polyscope: str = ""
    robot_mode: str = ""
    safety: str = ""
    remote_control: str = ""
    program: str = ""
    rtde: str = ""

    def problem(self) -> str | None:
        """Why hecal cannot drive this controller now (one line saying what to do), or None."""
        for port, state in self.ports.items():
            if state != "open":
                return (f"ur://{self.host}: the {PORT_NAMES[port]} port {port} {state}: check that the controller is "
                        f"on and reachable (ping {self.host}) and that no firewall blocks it")
        if self.rtde != "ok":
            return f"ur://{self.host}: RTDE {self.rtde}: restart the controller, or close other RTDE clients"
        if "EMERGENCY" in self.safety.upper():
            return f"ur://{self.host}: emergency stop ({self.safety}): release it, then power on and release the brakes"
        if "PROTECTIVE" in self.safety.upper():
            return f"ur://{self.host}: protective stop ({self.safety}): find the cause, then clear it on the pendant"
        if self.safety and "NORMAL" not in self.safety.upper() and "REDUCED" not in self.safety.upper():
            return f"ur://{self.host}: the robot is not in normal safety mode ({self.safety}): clear it on the pendant"
        if self.robot_mode and "RUNNING" not in self.robot_mode.upper():
            return (f"ur://{self.host}: the arm is not running ({self.robot_mode}): power it on and release the brakes "
                    "on the pendant")
        if self.remote_control.strip().lower() == "false":
            return (f"ur://{self.host}: the robot is in local control: switch it to remote control on the pendant "
                    "(the icon at the top right)")
        return None

    def as_row(self) -> dict:
        return {"host": self.host, "ports": ", ".join(f"{p} {s}" for p, s in self.ports.items()),
                "robot": self.robot_mode, "safety": self.safety, "remote": self.remote_control,
                "polyscope": self.polyscope, "problem": self.problem() or "ready"}


def _dashboard(sock_file, sock, command: str) -> str:
    sock.sendall(command.encode() + b"\n")
    line = sock_file.readline()
    if not line:
        raise ConnectionError("closed")
    return line.decode("utf-8", "replace").strip()


def probe_controller(host: str, timeout_s: float = 2.0) -> ControllerStatus:
    """Check a UR controller without ``ur_rtde``: ports, dashboard state, RTDE answering, each with a timeout."""
    status = ControllerStatus(host, {})
    for port in (DASHBOARD_PORT, RTDE_PORT, SCRIPT_PORT):
        try:
            socket.create_connection((host, port), timeout=timeout_s).close()
            status.ports[port] = "open"
        except TimeoutError:
            status.ports[port] = f"did not answer within {timeout_s:g} s"
        except OSError as exc:
            status.ports[port] = f"refused the connection ({exc.strerror or exc})"
    if any(state != "open" for state in status.ports.values()):
        return status
    try:
        with socket.create_connection((host, DASHBOARD_PORT), timeout=timeout_s) as sock:
            reader = sock.makefile("rb")
            if not reader.readline():
                raise ConnectionError("closed")
            status.polyscope = _dashboard(reader, sock, "PolyscopeVersion")
            status.robot_mode = _dashboard(reader, sock, "robotmode").removeprefix("Robotmode: ")
            status.safety = _dashboard(reader, sock, "safetystatus").removeprefix("Safetystatus: ")
            status.remote_control = _dashboard(reader, sock, "is in remote control")
            status.program = _dashboard(reader, sock, "programState")
    except TimeoutError:
        status.ports[DASHBOARD_PORT] = f"accepted but did not answer within {timeout_s:g} s"
        return status
    except OSError as exc:
        status.ports[DASHBOARD_PORT] = f"dropped the connection ({exc})"
        return status
    status.rtde = _probe_rtde(host, timeout_s)
    return status


def _probe_rtde(host: str, timeout_s: float) -> str:
    """Ask the RTDE server for protocol version 2 (UR's RTDE guide): "ok" or what went wrong."""
    try:
        with socket.create_connection((host, RTDE_PORT), timeout=timeout_s) as sock:
            sock.sendall(struct.pack(">HBH", 5, 86, 2))
            header = b""
            while len(header) < 4:
                chunk = sock.recv(4 - len(header))
                if not chunk:
                    return "closed the connection"
                header += chunk
            size, kind, accepted = struct.unpack(">HBB", header)
            if kind != 86:
                return f"answered message type {kind}, not the protocol version"
            return "ok" if accepted else "refused protocol version 2 (a controller older than 3.4?)"
    except TimeoutError:
        return f"accepted but did not answer within {timeout_s:g} s"
    except OSError as exc:
        return f"failed ({exc})"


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
    """A Universal Robots arm (CB3 3.4+ or e-Series) over ``ur_rtde``.

    URI options (:attr:`OPTIONS`): ``speed`` (m/s, TCP speed of moveL; capped), ``accel`` (m/s^2),
    ``tcp`` (``flange``: set the TCP to the flange, the default; ``keep``: keep the pendant's TCP;
    or ``x,y,z,rx,ry,rz`` in m and rad), ``move`` (``linear`` for moveL, ``joint`` for moveJ to the
    checked joints), ``joint_speed`` (rad/s, for moveJ; capped by the angular limit),
    ``timeout`` (s, for the probe and each controller call), ``frequency`` (Hz of RTDE data),
    ``settle_delay`` (s).
    """

    OPTIONS = {"speed": float, "accel": float, "tcp": str, "move": str, "joint_speed": float, "timeout": float,
               "frequency": float, "settle_delay": float}

    def __init__(self, host: str, *, tcp: str = "flange", move: str = "linear", joint_speed: float = 0.5,
                 timeout: float = 2.0, frequency: float = 125.0, **arm_options):
        super().__init__(**arm_options)
        if move not in ("linear", "joint"):
            raise BadInputError(f"move={move!r}: use linear (moveL) or joint (moveJ)")
        if not (0 < joint_speed <= self.limits.max_angular_speed_rad_s + 1e-12):
            cap = self.limits.max_angular_speed_rad_s
            raise BadInputError(f"joint_speed {joint_speed:g} rad/s must be in (0, {cap:g}] (the angular cap)")
        if not (0 < timeout <= 60):
            raise BadInputError(f"timeout {timeout:g} s must be in (0, 60]")
        self.host = host
        self.move_kind, self.joint_speed = move, float(joint_speed)
        self.call_timeout_s = max(5.0, timeout)
        self.station = 0
        self._tcp_request = _parse_tcp(tcp)
        self._joints: dict[bytes, list] = {}  # checked station -> joints, for moveJ
        self._last_stamp: tuple[float, float] | None = None  # (RTDE timestamp, wall time it changed)
        self.status = probe_controller(host, timeout)
        problem = self.status.problem()
        if problem:
            raise DriverInitError(problem)
        try:
            import rtde_control
            import rtde_receive
        except ImportError:
            raise DriverInitError("the ur:// driver needs ur_rtde: pip install 'hecal[ur]'") from None
        try:
            self.receive = rtde_receive.RTDEReceiveInterface(host, frequency)
            self.control = rtde_control.RTDEControlInterface(host, frequency)
            self.tcp2flange = self._setup_tcp()
        except RuntimeError as exc:
            self._close()
            raise DriverInitError(f"ur://{host}: ur_rtde could not connect: {exc}") from None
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
        """``function(*args)`` in a worker thread; an error or no answer within the deadline raises."""
        result: list = []
        failure: list = []

        def run():
            try:
                result.append(function(*args))
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                failure.append(exc)

        worker = threading.Thread(target=run, name=f"ur-{what}", daemon=True)
        worker.start()
        worker.join(self.call_timeout_s if timeout_s is None else timeout_s)
        if worker.is_alive():
            raise DriverTimeoutError(
                f"ur://{self.host}: the controller did not answer {what} within {self.call_timeout_s:g} s: check the "
                "network and the pendant, then resume with --resume DIR"
            )
        if failure:
            raise DriverOperationError(f"ur://{self.host}: {what} failed: {failure[0]}") from None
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
            offset = self._call("getTCPOffset", self.control.getTCPOffset)
        else:
            offset = np.zeros(6) if isinstance(self._tcp_request, str) else self._tcp_request
            self._command("setTcp", self.control.setTcp, [float(v) for v in offset])
        return transform_from_pose_vector(np.asarray(offset, dtype=float))

    # ------------------------------------------------------------------ faults
    def _check_faults(self) -> None:
        """Raise one line for a lost connection, a stop or a stopped program; else return."""
        index = self.station_index if self.station_index is not None else self.station - 1
        station = f" at station {index}" if self.station else ""
        resume = "then resume with --resume DIR"
        receive = self.receive
        if not receive.isConnected() or not self.control.isConnected():
            raise DriverOperationError(
                f"connection to the UR controller ur://{self.host} lost{station}: check the network cable and the "
                f"controller, {resume}"
            )
        stamp, now = receive.getTimestamp(), time.monotonic()
        if self._last_stamp is None or stamp != self._last_stamp[0]:
            self._last_stamp = (stamp, now)
        elif now - self._last_stamp[1] > STALE_AFTER_S:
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
            raise DriverOperationError(
                f"protective stop{station}: find the cause, clear it on the pendant, {resume}"
            )
        if bits & (1 << _SAFEGUARD_BIT):
            raise DriverOperationError(f"safeguard stop{station} (a safety input opened): close it, {resume}")
        if receive.getRobotMode() != _ROBOT_MODE_RUNNING:
            raise DriverOperationError(
                f"the arm is no longer running{station} (robot mode {receive.getRobotMode()}): power it on and release "
                f"the brakes, {resume}"
            )
        if not self.control.isProgramRunning():
            raise DriverOperationError(
                f"the control program on the robot stopped{station} (stop pressed on the pendant, or a script error: "
                f"see the pendant's log), {resume}"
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
            joints = self._joints.get(np.round(gripper2base, 9).tobytes())
            if joints is None:
                raise DriverOperationError("moveJ to a station that was not checked first: check the plan first")
            self._command("moveJ", self.control.moveJ, joints, self.joint_speed, self.joint_speed * 2, True)
        else:
            self._command("moveL", self.control.moveL, self._tcp_pose(gripper2base), speed_m_s, accel_m_s2, True)
        self._moving_since = time.monotonic()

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
        try:
            self._call("stopL", self.control.stopL, 2.0, timeout_s=1.0)
            return
        except Exception as exc:  # noqa: BLE001 - fall back to the dashboard's stop
            log.error("stopL failed (%s): stopping the program through the dashboard", exc)
        with socket.create_connection((self.host, DASHBOARD_PORT), timeout=1.0) as sock:
            reader = sock.makefile("rb")
            reader.readline()
            _dashboard(reader, sock, "stop")

    def _close(self) -> None:
        for name in ("control", "receive"):
            interface = getattr(self, name, None)
            if interface is None:
                continue
            try:
                if name == "control":
                    self._call("stopScript", interface.stopScript, timeout_s=2.0)
                self._call("disconnect", interface.disconnect, timeout_s=3.0)
            except Exception as exc:  # noqa: BLE001 - closing must not mask the original error
                log.warning("closing %s: %s", name, exc)

    _last_joints: list = []
    _checking_plan = False
    _moving_since = 0.0
