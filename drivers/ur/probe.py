"""Checking a Universal Robots controller before ``ur_rtde`` touches it: :func:`probe_controller`.

``ur_rtde``'s constructors hold the GIL while they wait for a controller, so a controller that is
off, firewalled or busy would freeze the whole process. The probe asks first, with plain sockets and
a timeout on every step: are the dashboard, script and RTDE ports open, what do the dashboard's
robot mode, safety status, remote control and program state say, and does the RTDE handshake the
constructors make (protocol version, controller version, an output recipe, start, a first data
package) go through. :meth:`ControllerStatus.problem` turns the answers into one line that says
what to do, or None. ``hecal devices --ur HOST`` shows the same answers
(:meth:`hecal.drivers.ur.URArm.discover`).
"""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass, field

from hecal.drivers.ur.protocol import (
    DASHBOARD_POLYSCOPE_VERSION,
    DASHBOARD_PORT,
    DASHBOARD_PROGRAM_STATE,
    DASHBOARD_REMOTE_CONTROL,
    DASHBOARD_ROBOT_MODE,
    DASHBOARD_ROBOT_MODEL,
    DASHBOARD_SAFETY_STATUS,
    IN_USE,
    PORT_NAMES,
    REGISTER_RANGES,
    ROBOT_MODE_ANSWER,
    RTDE_CONTROL_PACKAGE_SETUP_INPUTS,
    RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS,
    RTDE_CONTROL_PACKAGE_START,
    RTDE_DATA_PACKAGE,
    RTDE_GET_URCONTROL_VERSION,
    RTDE_PORT,
    RTDE_PROTOCOL_VERSION,
    RTDE_REQUEST_PROTOCOL_VERSION,
    SAFETY_STATUS_ANSWER,
    SCRIPT_PORT,
    control_input_registers,
    dashboard_connection,
    dashboard_request,
    receive_rtde_frame,
    register_span,
    rtde_request,
)
from hecal.errors import BadInputError, one_line

#: The oldest controllers with every call the driver makes (``get_inverse_kin_has_solution``):
#: PolyScope 5.10 (e-Series) and 3.15 (CB3).
MIN_VERSION = {5: (5, 10), 3: (3, 15)}
#: What drives an arm hecal cannot: said by every refusal of an unsupported controller.
WHAT_WORKS = ("hecal drives e-Series arms with PolyScope 5.10+ and CB3 arms with 3.15+; on this arm, record the "
              "images and flange poses yourself and run "
              "hecal solve --images DIR --poses POSES.csv --target TARGET.yaml")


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
    robot_model: str = ""  # the dashboard's "get robot model" (UR3, UR5, UR10, UR16, ...)
    registers: str = "lower"  # the register range the control script would use (REGISTER_RANGES)
    held_registers: list = field(default_factory=list)  # of that range, the inputs another client holds
    upper_range_free: bool | None = None  # when the lower range is held: whether the upper one is free

    @property
    def arm_model(self) -> str | None:
        """The arm as a key of :data:`hecal.cell.ur_kinematics.ARM_MODELS` (an e-Series: PolyScope 5),
        or None when it is not one hecal has the kinematics of."""
        from hecal.cell.ur_kinematics import ARM_MODELS

        if not self.controller_version or self.controller_version[0] != 5:
            return None
        name = self.robot_model.strip().lower() + "e"
        return name if name in ARM_MODELS else None

    def problem(self) -> str | None:
        """Why hecal cannot drive this controller now (one line saying what to do), or None."""
        where = f"ur://{self.host}"
        if self.controller_version and self.controller_version[0] not in MIN_VERSION:
            version = ".".join(str(v) for v in self.controller_version)
            name = "PolyScope X" if self.controller_version[0] >= 10 else "PolyScope"
            return (f"{where}: {name} {version} is not supported (ur_rtde's control script needs PolyScope 5 or 3): "
                    f"{WHAT_WORKS}")
        for port, state in self.ports.items():
            if state != "open":
                return (f"{where}: the {PORT_NAMES[port]} port {port} {state}: check that the controller is on and "
                        f"reachable (ping {self.host}) and that no firewall blocks it")
        if self.rtde != "ok":
            return f"{where}: RTDE {self.rtde}: restart the controller, or close other RTDE clients"
        if self.held_registers:
            held = register_span(self.held_registers)
            if self.registers == "lower" and self.upper_range_free:
                fix = f"use ur://{self.host}?registers=upper (the registers from 24 on, which are free)"
            else:
                fix = ("disable that adapter or URCap on the pendant (Installation > Fieldbus, or the URCap's "
                       "settings), then retry")
            return (f"{where}: the input registers {held} are held by another RTDE client (an EtherNet/IP or PROFINET "
                    f"adapter, or a URCap): {fix}")
        if self.controller_version:
            major = self.controller_version[0]
            oldest = MIN_VERSION[major]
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

    def summary(self) -> str:
        """The dashboard's answers in a few words: PolyScope version, robot mode, safety, remote control."""
        parts = (self.polyscope, self.robot_mode and f"robot {self.robot_mode}",
                 self.safety and f"safety {self.safety}",
                 self.remote_control and f"remote control {self.remote_control}")
        return ", ".join(part for part in parts if part)


def _port_state(host: str, port: int, timeout_s: float) -> str:
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
        return "open"
    except TimeoutError:
        return f"did not answer within {timeout_s:g} s"
    except ConnectionRefusedError:
        return "refused the connection"
    except OSError as exc:
        return f"cannot be reached ({one_line(exc.strerror or exc)})"


def probe_controller(host: str, timeout_s: float = 2.0, registers: str = "lower") -> ControllerStatus:
    """Check a UR controller without ``ur_rtde``: ports, dashboard state, the RTDE handshake and
    whether the control script's input registers of range ``registers`` (``lower``/``upper``) are
    free, each step with a timeout of ``timeout_s`` (s)."""
    if not (0 < timeout_s <= 60):
        raise BadInputError(f"timeout {timeout_s:g} s must be in (0, 60]")
    if registers not in REGISTER_RANGES:
        raise BadInputError(f"registers={registers!r}: use lower or upper")
    status = ControllerStatus(host, registers=registers)
    for port in (DASHBOARD_PORT, RTDE_PORT, SCRIPT_PORT):
        status.ports[port] = _port_state(host, port, timeout_s)
    if any(state != "open" for state in status.ports.values()):
        if status.ports[RTDE_PORT] == "open":  # which controller it is says more than a closed port (PolyScope X)
            status.controller_version = _rtde_version(host, timeout_s)
        return status
    try:
        sock, reader = dashboard_connection(host, timeout_s)
        with sock:
            status.polyscope = dashboard_request(reader, sock, DASHBOARD_POLYSCOPE_VERSION)
            status.robot_mode = dashboard_request(reader, sock, DASHBOARD_ROBOT_MODE).removeprefix(ROBOT_MODE_ANSWER)
            status.safety = dashboard_request(reader, sock, DASHBOARD_SAFETY_STATUS).removeprefix(SAFETY_STATUS_ANSWER)
            status.remote_control = dashboard_request(reader, sock, DASHBOARD_REMOTE_CONTROL)
            status.program = dashboard_request(reader, sock, DASHBOARD_PROGRAM_STATE)
            status.robot_model = dashboard_request(reader, sock, DASHBOARD_ROBOT_MODEL)
    except TimeoutError:
        status.ports[DASHBOARD_PORT] = f"accepted but did not answer within {timeout_s:g} s"
        return status
    except OSError as exc:
        status.ports[DASHBOARD_PORT] = f"dropped the connection ({one_line(exc)})"
        return status
    status.rtde, status.controller_version = _probe_rtde(host, timeout_s, status)
    return status


def _rtde_hello(sock) -> tuple:
    """Ask for protocol version 2, then the controller version: ``(major, minor, bugfix, build)``,
    or ``()`` when the controller refuses version 2."""
    accepted = rtde_request(sock, RTDE_REQUEST_PROTOCOL_VERSION, struct.pack(">H", RTDE_PROTOCOL_VERSION))
    if not accepted[:1] == b"\x01":
        return ()
    return struct.unpack(">IIII", rtde_request(sock, RTDE_GET_URCONTROL_VERSION)[:16])


def _rtde_version(host: str, timeout_s: float) -> tuple:
    """The controller version RTDE gives, or ``()``."""
    try:
        with socket.create_connection((host, RTDE_PORT), timeout=timeout_s) as sock:
            return _rtde_hello(sock)
    except (OSError, ValueError, struct.error):
        return ()


def _held_inputs(sock, names: list[str]) -> list[str]:
    """Of the RTDE inputs ``names``, those the controller answers ``IN_USE`` for (another client
    writes them). A recipe that is accepted claims its inputs only until this connection closes."""
    answer = rtde_request(sock, RTDE_CONTROL_PACKAGE_SETUP_INPUTS, ",".join(names).encode("ascii"))
    types = answer[1:].decode("ascii", "replace").split(",")
    return [name for name, kind in zip(names, types) if kind == IN_USE]


def _probe_rtde(host: str, timeout_s: float, status: ControllerStatus) -> tuple[str, tuple]:
    """The RTDE handshake ``ur_rtde``'s constructors make (UR's RTDE guide, protocol version 2):
    ``("ok", controller version)`` or what went wrong. Sets ``status.held_registers`` (and
    ``upper_range_free`` when the lower range is held) from an input recipe of the control
    script's registers, as ``RTDEControlInterface`` sets up."""
    version: tuple = ()
    try:
        with socket.create_connection((host, RTDE_PORT), timeout=timeout_s) as sock:
            version = _rtde_hello(sock)
            if not version:
                return "refused protocol version 2 (a controller older than 3.4?)", version
            types = rtde_request(sock, RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS, struct.pack(">d", 10.0) + b"timestamp")[1:]
            if types != b"DOUBLE":
                return f"does not offer the timestamp output ({types!r})", version
            status.held_registers = _held_inputs(sock, control_input_registers(status.registers))
            if status.held_registers and status.registers == "lower":
                status.upper_range_free = not _held_inputs(sock, control_input_registers("upper"))
            if not rtde_request(sock, RTDE_CONTROL_PACKAGE_START)[:1] == b"\x01":
                return "refused to start the data stream", version
            while receive_rtde_frame(sock)[0] != RTDE_DATA_PACKAGE:
                pass
            return "ok", version
    except TimeoutError:
        return f"accepted but did not answer the handshake within {timeout_s:g} s", version
    except (OSError, ValueError, struct.error) as exc:
        return f"failed during the handshake ({one_line(exc)})", version
