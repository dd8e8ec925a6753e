"""What a Universal Robots controller says on the wire, as hecal speaks it: the ports, RTDE framing
and message types, the dashboard server's line protocol, and the state codes both carry.

One module for both ends: the ``ur://`` driver's probe (:mod:`hecal.drivers.ur.probe`) and its
dashboard stop are clients of it, the fake controller (:mod:`hecal.fakes.ur_controller`,
:mod:`hecal.fakes.ur_robot`) serves it, so the two cannot drift apart. Sources: UR's RTDE guide
(protocol version 2) and the dashboard server's command reference (e-Series, PolyScope 5).
Plain sockets and :mod:`struct`: no SDK.

RTDE framing: every message is ``uint16 size`` (header included), ``uint8 type``, then the payload,
big-endian. Dashboard framing: a greeting line on connect, then one answer line per command line,
each ended by ``\\n``.
"""

from __future__ import annotations

import socket
import struct

# ---------------------------------------------------------------------------------------- ports
DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004
#: Port -> its name in messages.
PORT_NAMES = {DASHBOARD_PORT: "dashboard", SCRIPT_PORT: "script", RTDE_PORT: "RTDE"}

# ---------------------------------------------------------------------------------------- RTDE
#: The RTDE protocol version hecal (and ur_rtde) asks for.
RTDE_PROTOCOL_VERSION = 2
# RTDE message types (the ASCII letter of each).
RTDE_REQUEST_PROTOCOL_VERSION = 86  # 'V'
RTDE_GET_URCONTROL_VERSION = 118  # 'v'
RTDE_TEXT_MESSAGE = 77  # 'M'
RTDE_DATA_PACKAGE = 85  # 'U'
RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS = 79  # 'O'
RTDE_CONTROL_PACKAGE_SETUP_INPUTS = 73  # 'I'
RTDE_CONTROL_PACKAGE_START = 83  # 'S'
RTDE_CONTROL_PACKAGE_PAUSE = 80  # 'P'

#: RTDE type name -> :mod:`struct` format of one value (packed big-endian).
TYPE_FORMATS = {
    "BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
    "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I",
}

#: The input registers ``ur_rtde``'s control script reads (``RTDEControlInterface``'s input recipes,
#: ur_rtde 1.6): integer registers 0-7 and double registers 0-17 from the range's first register.
CONTROL_INT_REGISTERS, CONTROL_DOUBLE_REGISTERS = 8, 18
#: The first general-purpose register of each range: ``lower`` (0-23, which fieldbus adapters such as
#: EtherNet/IP and PROFINET use) and ``upper`` (24-47, left to external RTDE clients; PolyScope 5.3+,
#: ur_rtde's ``FLAG_UPPER_RANGE_REGISTERS`` / ``use_upper_range_registers``).
REGISTER_RANGES = {"lower": 0, "upper": 24}
#: What the controller answers, in place of a type, for an input another client already writes.
IN_USE = "IN_USE"


def control_input_registers(register_range: str = "lower") -> list[str]:
    """The RTDE input variable names the control script of ``register_range`` reads."""
    offset = REGISTER_RANGES[register_range]
    return ([f"input_int_register_{offset + k}" for k in range(CONTROL_INT_REGISTERS)]
            + [f"input_double_register_{offset + k}" for k in range(CONTROL_DOUBLE_REGISTERS)])


def register_span(names) -> str:
    """``input_int_register_0..7, input_double_register_0..17``: register names, runs joined."""
    runs: dict[str, list[int]] = {}
    for name in names:
        stem, _, index = name.rpartition("_")
        runs.setdefault(stem, []).append(int(index))
    parts = []
    for stem, indices in runs.items():
        indices = sorted(indices)
        start = previous = indices[0]
        for index in indices[1:] + [None]:
            if index is not None and index == previous + 1:
                previous = index
                continue
            parts.append(f"{stem}_{start}" if start == previous else f"{stem}_{start}..{previous}")
            if index is not None:
                start = previous = index
    return ", ".join(parts)


# RTDE ``robot_mode`` values.
ROBOT_MODE_POWER_OFF, ROBOT_MODE_IDLE, ROBOT_MODE_RUNNING = 3, 5, 7
# RTDE ``safety_mode`` values.
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
# RTDE ``runtime_state`` values.
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
# Bits of RTDE ``safety_status_bits``.
SAFETY_BIT_NORMAL, SAFETY_BIT_PROTECTIVE_STOP, SAFETY_BIT_SAFEGUARD_STOP = 0, 2, 4
SAFETY_BIT_SYSTEM_EMERGENCY_STOP, SAFETY_BIT_ROBOT_EMERGENCY_STOP, SAFETY_BIT_EMERGENCY_STOP = 5, 6, 7
# Bits of RTDE ``robot_status_bits``.
ROBOT_BIT_POWER_ON, ROBOT_BIT_PROGRAM_RUNNING = 0, 1


def rtde_frame(kind: int, payload: bytes = b"") -> bytes:
    """One RTDE message: ``uint16 size`` (header included), ``uint8 type``, payload (big-endian)."""
    return struct.pack(">HB", len(payload) + 3, kind) + payload


def receive_rtde_frame(sock) -> tuple[int, bytes]:
    """The next RTDE message on ``sock``: ``(type, payload)``."""
    size, kind = struct.unpack(">HB", receive_exactly(sock, 3))
    return kind, receive_exactly(sock, size - 3) if size > 3 else b""


def rtde_request(sock, kind: int, payload: bytes = b"") -> bytes:
    """Send one RTDE request and return the payload of its answer (text messages in between are
    skipped); ValueError if the controller answers another type."""
    sock.sendall(rtde_frame(kind, payload))
    while True:
        answer, body = receive_rtde_frame(sock)
        if answer == kind:
            return body
        if answer != RTDE_TEXT_MESSAGE:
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


# ---------------------------------------------------------------------------------------- dashboard
#: The line the dashboard server sends when a client connects.
DASHBOARD_GREETING = b"Connected: Universal Robots Dashboard Server\n"
# Commands (the server matches them case-insensitively) and the prefixes of their answers.
DASHBOARD_POLYSCOPE_VERSION = "PolyscopeVersion"
DASHBOARD_ROBOT_MODE, ROBOT_MODE_ANSWER = "robotmode", "Robotmode: "
DASHBOARD_SAFETY_STATUS, SAFETY_STATUS_ANSWER = "safetystatus", "Safetystatus: "
DASHBOARD_SAFETY_MODE, SAFETY_MODE_ANSWER = "safetymode", "Safetymode: "
DASHBOARD_REMOTE_CONTROL = "is in remote control"
DASHBOARD_PROGRAM_STATE = "programState"
DASHBOARD_ROBOT_MODEL = "get robot model"
DASHBOARD_STOP = "stop"
#: RTDE ``robot_mode`` and ``safety_mode`` values -> their names in dashboard answers.
ROBOT_MODE_NAMES = {ROBOT_MODE_POWER_OFF: "POWER_OFF", ROBOT_MODE_IDLE: "IDLE", ROBOT_MODE_RUNNING: "RUNNING"}
SAFETY_MODE_NAMES = {SAFETY_NORMAL: "NORMAL", SAFETY_PROTECTIVE_STOP: "PROTECTIVE_STOP",
                     SAFETY_ROBOT_EMERGENCY_STOP: "ROBOT_EMERGENCY_STOP"}


def dashboard_connection(host: str, timeout_s: float):
    """``(socket, reader)`` of the dashboard server at ``host``, its greeting read."""
    sock = socket.create_connection((host, DASHBOARD_PORT), timeout=timeout_s)
    reader = sock.makefile("rb")
    if not reader.readline():
        sock.close()
        raise ConnectionError("closed")
    return sock, reader


def dashboard_request(reader, sock, command: str) -> str:
    """Send one dashboard command line and return its answer line (stripped)."""
    sock.sendall(command.encode() + b"\n")
    line = reader.readline()
    if not line:
        raise ConnectionError("closed")
    return line.decode("utf-8", "replace").strip()
