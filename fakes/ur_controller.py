"""A fake Universal Robots controller that the real ``ur_rtde`` client connects to.

It runs in its own process on a loopback address (``127.0.0.x``; the client's ports are fixed) and
serves, like a UR e-Series controller (PolyScope 5.11):

* **RTDE** on 30004 (UR's RTDE guide, protocol version 2): protocol and controller version, output
  recipes (any of the controller's variable names; unknown ones answer ``NOT_FOUND``), input recipes
  (numbered from 1 per connection; a register another connection writes answers ``IN_USE``), start
  and pause, data packages at the requested frequency (up to :data:`MAX_STREAM_HZ`, an e-Series'
  rate), and the client's data packages written into the input registers.
* **Script** on 30003: a program received there is "run". The ``ur_rtde`` control script is not
  interpreted line by line: :class:`ControlScript` does what that script does with the RTDE
  registers (``input_int_register_0`` = command, ``input_double_register_0..`` = arguments,
  ``output_int_register_0`` = 1 ready / 2 done, results in ``output_double_register_0..5`` and
  ``output_int_register_1``, async progress in ``output_int_register_2``) for the commands hecal and
  ``ur_rtde``'s own start-up use: moveJ, moveJ_IK, moveL, moveL_FK, stopL, stopJ, setTcp,
  getTCPOffset, getInverseKinematics (and its has-solution query), getForwardKinematics,
  isPoseWithinSafetyLimits, isJointsWithinSafetyLimits, isSteady, triggerProtectiveStop, teachMode and
  endTeachMode (freedrive: only then does the simulator port's ``hand`` move the arm), stop script.
  An unknown command is logged and acknowledged, so the client never waits on it.
* **Dashboard** on 29999: the text protocol (PolyscopeVersion, is in remote control, robotmode,
  safetystatus, safetymode, programState, running, stop, play, unlock protective stop, close safety
  popup, power on, brake release, get robot model, get serial number, quit).
* **Simulator** on :data:`SIM_PORT` (not part of a real controller): JSON lines for tests and the
  simulated camera: ``{"op": "truth"}`` gives the true flange pose, ``{"op": "fault", "name": ...}``
  injects a fault now, ``{"op": "state"}`` the controller's state, ``{"op": "targets"}`` every motion
  command received so far (:attr:`hecal.fakes.ur_robot.SimulatedUR.targets`: where each one sends
  the flange), ``{"op": "world"}`` the world the fake was started with (None: none), ``{"op": "hand",
  "flange2base": 4x4}`` a person pushing the flange there in teach mode (refused otherwise; not a
  commanded move: ``state``'s ``moves_started`` does not count it, ``hand_moves`` does).

A world file (``--world W.yaml``, :mod:`hecal.cell.world`) sets where the arm starts: its flange at
the world's ``robot.start_gripper2base``, reached by the fake's own UR5e inverse kinematics (the
solution nearest :data:`hecal.fakes.ur_robot.HOME_Q`); without a start in it, or without a world
file, where the camera of the world's setup (the default world's: eye-in-hand) sees the board
head-on (:meth:`hecal.cell.world.World.start_pose`), so a located run or a plan relative to the
target starts there. The world's ``robot.accuracy_m`` / ``accuracy_rad`` (the RMS error of the
reported flange pose) set the true arm's geometry error (:func:`hecal.cell.ur_kinematics.dh_errors_for`),
and its ``encoder_noise_rad`` the joint read noise, as the simulated cell takes them; without a
world the fake is the default UR5e (about 0.2 mm and 0.4 mrad per DH parameter). A start it cannot
reach ends the fake at startup with one line (``error: ...``, exit 2). A camera following the fake
(``sim://?follow=HOST&world=W.yaml``) must take the same world, so that both observe one truth.

Faults (``--fault NAME@K`` strikes halfway through move ``K``, counted from 0; ``--fault NAME``
at once): ``protective-stop``, ``emergency-stop``, ``program-stopped`` (someone pressed stop),
``disconnect`` (every socket closed, new connections refused), ``freeze`` (sockets stay open, nothing
more is sent or answered: a pulled cable). After a disconnect or a freeze the arm carries on with its
move, as a real one does, unless the client set the RTDE watchdog (``setWatchdog``): then the program
stops when the command register goes unwritten for a period. ``--silent`` accepts connections and
never answers; ``--no-remote`` reports local control; ``--pendant-program pick.urp`` reports a
pendant program running; ``--held-registers lower`` (``upper``, ``all``) has another RTDE client
(an EtherNet/IP or PROFINET adapter, a URCap) hold those input registers, so an input recipe naming
one is answered ``IN_USE``; ``--polyscope-x`` is a PolyScope X (10.x) controller, which reports
version 10 over RTDE and has no dashboard server. Like an e-Series, ``actual_TCP_speed`` carries a few
1e-4 m/s of noise and each stop overshoots and rings down (:class:`hecal.fakes.ur_robot.SimulatedUR`);
``--quiet-sensors`` turns both off. The arm itself is :class:`hecal.fakes.ur_robot.SimulatedUR`.

Start it with :class:`FakeURController` (a context manager that spawns
``python -m hecal.fakes.ur_controller``) or from a shell::

    python -m hecal.fakes.ur_controller --host 127.0.0.2 --time-scale 4 --world cell.yaml
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import random
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hecal.cell.ur_kinematics import dh_errors_for
from hecal.drivers.ur.protocol import (
    DASHBOARD_GREETING,
    DASHBOARD_POLYSCOPE_VERSION,
    DASHBOARD_PORT,
    DASHBOARD_PROGRAM_STATE,
    DASHBOARD_REMOTE_CONTROL,
    DASHBOARD_ROBOT_MODE,
    DASHBOARD_SAFETY_MODE,
    DASHBOARD_SAFETY_STATUS,
    DASHBOARD_STOP,
    REGISTER_RANGES,
    ROBOT_MODE_ANSWER,
    ROBOT_MODE_IDLE,
    ROBOT_MODE_NAMES,
    ROBOT_MODE_POWER_OFF,
    ROBOT_MODE_RUNNING,
    RTDE_CONTROL_PACKAGE_PAUSE,
    RTDE_CONTROL_PACKAGE_SETUP_INPUTS,
    RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS,
    RTDE_CONTROL_PACKAGE_START,
    RTDE_DATA_PACKAGE,
    RTDE_GET_URCONTROL_VERSION,
    RTDE_PORT,
    RTDE_REQUEST_PROTOCOL_VERSION,
    RTDE_TEXT_MESSAGE,
    SAFETY_MODE_ANSWER,
    SAFETY_MODE_NAMES,
    SAFETY_NORMAL,
    SAFETY_STATUS_ANSWER,
    SCRIPT_PORT,
    TYPE_FORMATS,
    receive_rtde_frame,
    rtde_frame,
)
from hecal.errors import BadInputError, DriverInitError, DriverOperationError
from hecal.fakes.faults import AT_ONCE, parse_fault
from hecal.fakes.ur_robot import SimulatedUR
from hecal.geometry.se3 import pose_vector_from_transform

log = logging.getLogger("hecal.fakes.ur_controller")

#: The fake's own port for tests: truth, fault injection, state (JSON lines).
SIM_PORT = 30299
#: The highest data-package rate (Hz): an e-Series controller's; a CB3 streams at most 125 Hz.
MAX_STREAM_HZ = 500.0
CONTROLLER_VERSION = (5, 11, 1, 108318)
#: What a PolyScope X controller (``--polyscope-x``) gives as its version; it has no dashboard server.
POLYSCOPE_X_VERSION = (10, 7, 0, 1047)
POLYSCOPE_VERSION = "URSoftware 5.11.1.108318 (Dec 06 2021)"
FAULT_NAMES = ("protective-stop", "emergency-stop", "program-stopped", "disconnect", "freeze")
REGISTERS = 48


def _input_types() -> dict:
    types = {f"input_int_register_{k}": "INT32" for k in range(REGISTERS)}
    types |= {f"input_double_register_{k}": "DOUBLE" for k in range(REGISTERS)}
    types |= {f"input_bit_register_{k}": "BOOL" for k in range(64, 128)}
    types |= {name: "UINT8" for name in (
        "standard_digital_output_mask", "standard_digital_output", "configurable_digital_output_mask",
        "configurable_digital_output", "tool_digital_output_mask", "tool_digital_output",
        "standard_analog_output_mask", "standard_analog_output_type")}
    types |= {"speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE", "standard_analog_output_0": "DOUBLE",
              "standard_analog_output_1": "DOUBLE", "input_bit_registers0_to_31": "UINT32",
              "input_bit_registers32_to_63": "UINT32", "external_force_torque": "VECTOR6D",
              "ft_rtde_input_enable": "BOOL"}
    return types


INPUT_TYPES = _input_types()
#: The owner of the inputs another RTDE client holds (``--held-registers``): no connection of ours.
OTHER_CLIENT = 0


def held_inputs(register_range: str) -> list[str]:
    """The input registers a fieldbus adapter or a URCap holds when it takes range ``register_range``
    (``lower``: 0-23, ``upper``: 24-47; ``all`` both)."""
    ranges = (REGISTER_RANGES.values() if register_range == "all" else (REGISTER_RANGES[register_range],))
    return [f"input_{kind}_register_{offset + k}" for offset in ranges for kind in ("int", "double")
            for k in range(REGISTERS // 2)]


@dataclass
class Registers:
    """The controller's general-purpose RTDE registers and the other inputs clients write."""

    in_int: list = field(default_factory=lambda: [0] * REGISTERS)
    in_double: list = field(default_factory=lambda: [0.0] * REGISTERS)
    out_int: list = field(default_factory=lambda: [0] * REGISTERS)
    out_double: list = field(default_factory=lambda: [0.0] * REGISTERS)
    other_inputs: dict = field(default_factory=dict)

    def write_input(self, name: str, value) -> None:
        match = re.fullmatch(r"input_(int|double)_register_(\d+)", name)
        if match:
            (self.in_int if match.group(1) == "int" else self.in_double)[int(match.group(2))] = value
        else:
            self.other_inputs[name] = value


class Controller:
    """The controller's state shared by its servers: the arm, the registers, the faults."""

    def __init__(self, host: str, *, seed: int = 0, time_scale: float = 1.0, faults=(), silent: bool = False,
                 remote_control: bool = True, pendant_program: str | None = None, world_path=None,
                 held_registers: str | None = None, polyscope_x: bool = False, quiet_sensors: bool = False):
        self.host = host
        self.polyscope_x = polyscope_x
        self.version = POLYSCOPE_X_VERSION if polyscope_x else CONTROLLER_VERSION
        self.world_path = None if world_path is None else str(Path(world_path).expanduser().resolve())
        self.world = None
        from hecal.cell.world import load_world

        if world_path is None:
            arm = {"start_gripper2base": load_world().start_pose()}
        else:
            self.world = load_world(self.world_path)
            robot = self.world.robot
            accuracy_m, accuracy_rad = dh_errors_for(robot.accuracy_m, robot.accuracy_rad)
            arm = {"start_gripper2base": self.world.start_pose(), "accuracy_m": accuracy_m,
                   "accuracy_rad": accuracy_rad, "encoder_noise_rad": robot.encoder_noise_rad}
        if quiet_sensors:  # the fake before it had an e-Series' speed noise and overshoot
            arm |= {"speed_noise_m_s": 0.0, "overshoot": 0.0}
        try:
            self.robot = SimulatedUR(seed=seed, time_scale=time_scale, **arm)
        except BadInputError as exc:
            raise BadInputError(f"{world_path}: {exc}") from None
        self.robot.remote_control = remote_control
        self.registers = Registers()
        self.lock = self.robot.lock
        self.silent = silent
        self.pendant_program = pendant_program
        self.frozen = False
        self.disconnected = False
        self.faults = dict(faults)  # move index -> fault name
        self.script = ControlScript(self)
        self.connections: set[socket.socket] = set()
        self.listeners: list[socket.socket] = []
        self.input_written: dict[str, float] = {}  # input name -> when a client last wrote it (monotonic s)
        self.claimed_inputs: dict[str, int] = {}  # input name -> id of the connection that writes it
        if held_registers:  # an EtherNet/IP or PROFINET adapter, or a URCap, writes these
            self.claimed_inputs |= {name: OTHER_CLIENT for name in held_inputs(held_registers)}
        self.robot.on_move_started = self._schedule_fault
        self.log_lines: list[str] = []

    # ------------------------------------------------------------------ faults
    def _schedule_fault(self, index: int, duration: float) -> None:
        name = self.faults.pop(index, None)
        if name is not None:
            timer = threading.Timer(max(duration, 0.05) / 2, self.inject, args=(name,))
            timer.daemon = True
            timer.start()

    def inject(self, name: str) -> None:
        """Make fault ``name`` happen now."""
        self.note(f"fault injected: {name}")
        if name == "protective-stop":
            self.robot.protective_stop()
        elif name == "emergency-stop":
            self.robot.emergency_stop()
        elif name == "program-stopped":
            with self.lock:
                self.robot.halt()
                self.robot.program_running = False
        elif name == "disconnect":
            self.disconnected = True  # the arm carries on with its move: only the RTDE watchdog stops it
            with self.lock:
                sockets = list(self.connections) + self.listeners
            for sock in sockets:
                _close(sock)
        elif name == "freeze":
            self.frozen = True
        else:
            raise ValueError(f"unknown fault {name!r}")

    def note(self, text: str) -> None:
        self.log_lines.append(text)
        log.info(text)

    # ------------------------------------------------------------------ RTDE outputs
    def output_getter(self, name: str):
        """``(type, getter)`` of RTDE output variable ``name``: ``getter()`` is its value now (call it
        under the lock); type ``NOT_FOUND`` and no getter when the controller has no such variable."""
        robot, regs = self.robot, self.registers
        match = _REGISTER.fullmatch(name)
        if match:
            direction, kind, index = match.group(1), match.group(2), int(match.group(3))
            if kind == "bit":
                return "BOOL", lambda: False
            bank = {("output", "int"): regs.out_int, ("output", "double"): regs.out_double,
                    ("input", "int"): regs.in_int, ("input", "double"): regs.in_double}[direction, kind]
            return ("INT32" if kind == "int" else "DOUBLE"), lambda: bank[index]
        if name in OUTPUTS:
            kind, getter = OUTPUTS[name]
            return kind, lambda: getter(robot)
        if name in INPUT_TYPES:
            return INPUT_TYPES[name], lambda: regs.other_inputs.get(name, 0)
        return "NOT_FOUND", None


#: An RTDE general-purpose register variable: direction, kind, index.
_REGISTER = re.compile(r"(output|input)_(int|double|bit)_register_(\d+)")


def _zeros(n):
    return lambda robot: [0.0] * n


#: RTDE output variable -> (type, value of a SimulatedUR).
OUTPUTS = {
    "timestamp": ("DOUBLE", lambda r: r.elapsed()),
    "target_q": ("VECTOR6D", lambda r: list(r.q())),
    "target_qd": ("VECTOR6D", lambda r: list(r.qd())),
    "target_qdd": ("VECTOR6D", _zeros(6)),
    "target_current": ("VECTOR6D", _zeros(6)),
    "target_moment": ("VECTOR6D", _zeros(6)),
    "actual_q": ("VECTOR6D", lambda r: list(r.measured_q())),
    "actual_qd": ("VECTOR6D", lambda r: list(r.qd())),
    "actual_current": ("VECTOR6D", _zeros(6)),
    "joint_control_output": ("VECTOR6D", _zeros(6)),
    "actual_TCP_pose": ("VECTOR6D", lambda r: list(r.reported_tcp_pose())),
    "actual_TCP_speed": ("VECTOR6D", lambda r: r.tcp_speed()),
    "actual_TCP_force": ("VECTOR6D", _zeros(6)),
    "target_TCP_pose": ("VECTOR6D", lambda r: list(r.target_tcp_pose())),
    "target_TCP_speed": ("VECTOR6D", _zeros(6)),
    "actual_digital_input_bits": ("UINT64", lambda r: 0),
    "joint_temperatures": ("VECTOR6D", lambda r: [31.0] * 6),
    "actual_execution_time": ("DOUBLE", lambda r: 0.2),
    "robot_mode": ("INT32", lambda r: r.robot_mode),
    "joint_mode": ("VECTOR6INT32", lambda r: [253 if r.robot_mode == ROBOT_MODE_RUNNING else 236] * 6),
    "safety_mode": ("INT32", lambda r: r.safety_mode),
    "safety_status": ("INT32", lambda r: r.safety_mode),
    "actual_tool_accelerometer": ("VECTOR3D", lambda r: [0.0, 0.0, 9.81]),
    "speed_scaling": ("DOUBLE", lambda r: 1.0),
    "target_speed_fraction": ("DOUBLE", lambda r: 1.0),
    "actual_momentum": ("DOUBLE", lambda r: 0.0),
    "actual_main_voltage": ("DOUBLE", lambda r: 48.0),
    "actual_robot_voltage": ("DOUBLE", lambda r: 48.0),
    "actual_robot_current": ("DOUBLE", lambda r: 0.6),
    "actual_joint_voltage": ("VECTOR6D", lambda r: [47.5] * 6),
    "actual_digital_output_bits": ("UINT64", lambda r: 0),
    "runtime_state": ("UINT32", lambda r: r.runtime_state()),
    "elbow_position": ("VECTOR3D", _zeros(3)),
    "elbow_velocity": ("VECTOR3D", _zeros(3)),
    "robot_status_bits": ("UINT32", lambda r: r.robot_status_bits()),
    "safety_status_bits": ("UINT32", lambda r: r.safety_status_bits()),
    "analog_io_types": ("UINT32", lambda r: 0),
    "standard_analog_input0": ("DOUBLE", lambda r: 0.0),
    "standard_analog_input1": ("DOUBLE", lambda r: 0.0),
    "standard_analog_output0": ("DOUBLE", lambda r: 0.0),
    "standard_analog_output1": ("DOUBLE", lambda r: 0.0),
    "io_current": ("DOUBLE", lambda r: 0.05),
    "euromap67_input_bits": ("UINT32", lambda r: 0),
    "euromap67_output_bits": ("UINT32", lambda r: 0),
    "euromap67_24V_voltage": ("DOUBLE", lambda r: 0.0),
    "euromap67_24V_current": ("DOUBLE", lambda r: 0.0),
    "tool_mode": ("UINT32", lambda r: 253),
    "tool_analog_input_types": ("UINT32", lambda r: 0),
    "tool_analog_input0": ("DOUBLE", lambda r: 0.0),
    "tool_analog_input1": ("DOUBLE", lambda r: 0.0),
    "tool_output_voltage": ("INT32", lambda r: 0),
    "tool_output_current": ("DOUBLE", lambda r: 0.0),
    "tool_temperature": ("DOUBLE", lambda r: 33.0),
    "tcp_force_scalar": ("DOUBLE", lambda r: 0.0),
    "output_bit_registers0_to_31": ("UINT32", lambda r: 0),
    "output_bit_registers32_to_63": ("UINT32", lambda r: 0),
    "input_bit_registers0_to_31": ("UINT32", lambda r: 0),
    "input_bit_registers32_to_63": ("UINT32", lambda r: 0),
    "payload": ("DOUBLE", lambda r: 0.0),
    "payload_cog": ("VECTOR3D", _zeros(3)),
    "payload_inertia": ("VECTOR6D", _zeros(6)),
    "script_control_line": ("UINT32", lambda r: 0),
    "ft_raw_wrench": ("VECTOR6D", _zeros(6)),
    "joint_position_deviation_ratio": ("DOUBLE", lambda r: 0.0),
    "collision_detection_ratio": ("DOUBLE", lambda r: 0.0),
    "time_scale_source": ("UINT32", lambda r: 0),
    "actual_current_window": ("VECTOR6D", _zeros(6)),
    "actual_current_as_torque": ("VECTOR6D", _zeros(6)),
    "tool_output_mode": ("UINT8", lambda r: 0),
    "tool_digital_output0_mode": ("UINT8", lambda r: 0),
    "tool_digital_output1_mode": ("UINT8", lambda r: 0),
}


# ============================================================================================ script
# Command numbers of the ur_rtde control script (its process_cmd).
CMD_MOVEJ, CMD_MOVEJ_IK, CMD_MOVEL, CMD_MOVEL_FK = 1, 2, 3, 4
CMD_TEACH_MODE, CMD_END_TEACH_MODE = 18, 19
CMD_SET_TCP, CMD_GET_IK_ARGS, CMD_PROTECTIVE_STOP = 29, 30, 31
CMD_STOPL, CMD_STOPJ, CMD_SET_WATCHDOG = 33, 34, 35
CMD_POSE_WITHIN_LIMITS, CMD_JOINTS_WITHIN_LIMITS = 36, 37
CMD_GET_TCP_OFFSET, CMD_GET_FK_DEFAULT, CMD_GET_FK_ARGS = 40, 43, 44
CMD_GET_IK_DEFAULT, CMD_IS_STEADY = 46, 47
CMD_IK_HAS_SOLUTION = 61
CMD_STOP_SCRIPT = 255
#: The motion commands by number, as :attr:`SimulatedUR.targets` names them.
MOVE_NAMES = {CMD_MOVEJ: "moveJ", CMD_MOVEJ_IK: "moveJ_IK", CMD_MOVEL: "moveL", CMD_MOVEL_FK: "moveL_FK"}
READY, DONE = 1, 2


class ScriptError(Exception):
    """A runtime error of the control script: the controller stops the program."""


class ControlScript:
    """What the ``ur_rtde`` control script does with the registers while the program runs."""

    def __init__(self, controller: Controller):
        self.controller = controller
        self.thread: threading.Thread | None = None
        self.int_offset = 0
        self.float_offset = 0
        self.unknown_commands: list[int] = []

    def start(self, text: str) -> None:
        # ur_rtde fills the offset in after the line's comment ("reg_offset_int = # ...\n24 ..."):
        # URScript skips the comment, and the assignment takes the number on the next line
        offsets = re.findall(r"reg_offset_(int|float)\s*=\s*(?:#[^\n]*\n)?\s*(\d+)", text)
        for kind, value in offsets:
            setattr(self, f"{kind}_offset", int(value))
        robot = self.controller.robot
        with robot.lock:
            if robot.safety_mode != SAFETY_NORMAL or robot.robot_mode != ROBOT_MODE_RUNNING:
                self.controller.note("program not started: the robot is stopped or not powered")
                return
            robot.program_running = True
            self._write_int(0, READY)
        if self.thread is None or not self.thread.is_alive():
            self.thread = threading.Thread(target=self._run, name="control-script", daemon=True)
            self.thread.start()

    # registers, with the script's offset
    def _in_int(self, k):
        return self.controller.registers.in_int[k + self.int_offset]

    def _in_double(self, k):
        return self.controller.registers.in_double[k + self.float_offset]

    def _doubles(self, start, n):
        return np.array([self._in_double(start + k) for k in range(n)], dtype=float)

    def _write_int(self, k, value):
        self.controller.registers.out_int[k + self.int_offset] = int(value)

    def _write_doubles(self, start, values):
        for k, value in enumerate(values):
            self.controller.registers.out_double[start + k + self.float_offset] = float(value)

    def _run(self) -> None:
        robot = self.controller.robot
        phase = READY
        while True:
            with robot.lock:
                running = robot.program_running
            if not running or self.controller.disconnected:
                return
            if self.controller.frozen:
                time.sleep(0.01)
                continue
            cmd = self._in_int(0)
            if phase == READY and cmd != 0:
                try:
                    keep_running = self._execute(cmd)
                except ScriptError as exc:
                    self.controller.note(f"control script error: {exc}: program stopped")
                    robot.halt()
                    with robot.lock:
                        robot.program_running = False
                    return
                if not keep_running:
                    with robot.lock:
                        robot.halt()
                        robot.program_running = False
                    return
                self._write_int(0, DONE)
                phase = DONE
            elif phase == DONE and cmd == 0:
                self._write_int(0, READY)
                phase = READY
            self._update_async_progress()
            time.sleep(0.002)

    # async progress register (output_int_register_2): op id bits 24-30, write count 16-23, running bit 15
    _op_id = 0
    _writes = 0

    def _write_progress(self, running: bool, started: bool = False) -> None:
        self._writes = (self._writes + 1) % 128
        if started:
            self._op_id = (self._op_id + 1) % 128
        self._write_int(2, self._writes * 65536 + self._op_id * 16777216 + (32768 if running else 0))

    def _update_async_progress(self) -> None:
        robot = self.controller.robot
        with robot.lock:
            if robot.async_running and robot.trajectory_done():  # the command is done; the overshoot rings on
                robot.async_running = False
                self._write_progress(False)

    def _move(self, q_target, joint_speed, joint_accel, tool_distance=0.0, tool_speed=0.0, tool_accel=0.0,
              asynchronous=False) -> float:
        """Start the motion to ``q_target`` (and wait for it unless ``asynchronous``); return its duration (s)."""
        robot = self.controller.robot
        try:
            duration = robot.start_joint_move(q_target, joint_speed, joint_accel, tool_distance, tool_speed,
                                              tool_accel)
        except ValueError as exc:
            raise ScriptError(str(exc)) from None
        if asynchronous:
            with robot.lock:
                robot.async_running = True
                self._write_progress(True, started=True)
            return duration
        while not robot.trajectory_done() and robot.program_running and not self.controller.disconnected:
            time.sleep(0.002)
        return duration

    def _start_watchdog(self, min_frequency_hz: float) -> None:
        """``rtde_set_watchdog(input_int_register_N, f, "stop")``: the program stops when no client
        writes the command register for ``1 / f`` s (a dead link, a hung client)."""
        register = f"input_int_register_{self.int_offset}"
        period = 1.0 / min_frequency_hz if min_frequency_hz > 0 else None
        self.controller.note(f"RTDE watchdog on {register}: {min_frequency_hz:g} Hz")
        controller, robot = self.controller, self.controller.robot

        def watch():
            while period is not None:
                time.sleep(min(period / 4, 0.05))
                with robot.lock:
                    if not robot.program_running:
                        return
                    last = controller.input_written.get(register, time.monotonic())
                    if time.monotonic() - last > period:
                        robot.halt()
                        robot.program_running = False
                        controller.note(f"RTDE watchdog expired ({register} not written for {period:g} s): "
                                        "program stopped")
                        return

        with robot.lock:
            controller.input_written[register] = time.monotonic()
        threading.Thread(target=watch, name="rtde-watchdog", daemon=True).start()

    def _ik(self, pose, qnear=None) -> np.ndarray:
        q = self.controller.robot.inverse(pose, qnear)
        if q is None:
            raise ScriptError(f"get_inverse_kin(p{np.round(pose, 4).tolist()}): no solution")
        return q

    def _execute(self, cmd: int) -> bool:
        robot = self.controller.robot
        asynchronous = bool(self._in_int(1))
        if cmd in (CMD_MOVEJ, CMD_MOVEJ_IK, CMD_MOVEL, CMD_MOVEL_FK):
            values = self._doubles(0, 6)
            speed, accel = self._in_double(6), self._in_double(7)
            with robot.lock:
                robot.last_move = {"command": cmd, "speed": speed, "acceleration": accel, "async": asynchronous}
            entry = robot.record_target(MOVE_NAMES[cmd], values, joints=cmd in (CMD_MOVEJ, CMD_MOVEL_FK), speed=speed,
                                        acceleration=accel, asynchronous=asynchronous)
            if cmd in (CMD_MOVEJ_IK, CMD_MOVEL):
                q = self._ik(values)
            else:
                q = values
            with robot.lock:
                entry["q"] = [float(v) for v in q]
            if cmd in (CMD_MOVEJ, CMD_MOVEJ_IK):
                duration = self._move(q, speed, accel, asynchronous=asynchronous)
            else:
                target = robot.forward(q)
                distance = float(np.linalg.norm(target[:3] - robot.reported_tcp_pose(robot.q())[:3]))
                duration = self._move(q, 1.05, 1.4, distance, speed, accel, asynchronous=asynchronous)
            with robot.lock:
                entry["duration_s"] = duration
        elif cmd in (CMD_STOPL, CMD_STOPJ):
            robot.halt()
            self._write_progress(False)
        elif cmd in (CMD_TEACH_MODE, CMD_END_TEACH_MODE):
            with robot.lock:
                robot.teach_mode = cmd == CMD_TEACH_MODE
            self.controller.note("teach mode " + ("on: the arm may be moved by hand" if robot.teach_mode else "off"))
        elif cmd == CMD_SET_WATCHDOG:
            self._start_watchdog(self._in_double(0))
        elif cmd == CMD_SET_TCP:
            with robot.lock:
                robot.tcp_offset = self._doubles(0, 6)
        elif cmd == CMD_GET_TCP_OFFSET:
            self._write_doubles(0, robot.tcp_offset)
        elif cmd == CMD_GET_IK_ARGS:
            self._write_doubles(0, self._ik(self._doubles(0, 6), self._doubles(6, 6)))
        elif cmd == CMD_GET_IK_DEFAULT:
            self._write_doubles(0, self._ik(self._doubles(0, 6)))
        elif cmd == CMD_IK_HAS_SOLUTION:
            self._write_int(1, robot.inverse(self._doubles(0, 6), self._doubles(6, 6)) is not None)
        elif cmd == CMD_GET_FK_ARGS:
            self._write_doubles(0, robot.forward(self._doubles(0, 6), self._doubles(6, 6)))
        elif cmd == CMD_GET_FK_DEFAULT:
            self._write_doubles(0, robot.forward(robot.q()))
        elif cmd == CMD_POSE_WITHIN_LIMITS:
            self._write_int(1, robot.pose_within_limits(self._doubles(0, 6)))
        elif cmd == CMD_JOINTS_WITHIN_LIMITS:
            self._write_int(1, robot.joints_within_limits(self._doubles(0, 6)))
        elif cmd == CMD_IS_STEADY:
            self._write_int(1, not robot.is_moving())
        elif cmd == CMD_PROTECTIVE_STOP:
            self.controller.inject("protective-stop")
            return False
        elif cmd == CMD_STOP_SCRIPT:
            self.controller.note("stop script received")
            return False
        else:
            self.unknown_commands.append(cmd)
            self.controller.note(f"control script: command {cmd} is not simulated: acknowledged, nothing done")
        return True


# ============================================================================================ servers
def _close(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    try:
        sock.close()
    except OSError:
        pass


class Server:
    """One listening port; each connection is handled in its own thread by ``handler(sock, conn_id)``."""

    def __init__(self, controller: Controller, port: int, handler):
        self.controller = controller
        self.handler = handler
        self.listener = socket.create_server((controller.host, port), reuse_port=False)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        controller.listeners.append(self.listener)
        self._ids = iter(range(1, 1 << 30))
        threading.Thread(target=self._accept, name=f"port-{port}", daemon=True).start()

    def _accept(self) -> None:
        while not self.controller.disconnected:
            try:
                sock, _ = self.listener.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self.controller.lock:
                self.controller.connections.add(sock)
            if self.controller.silent:
                continue  # accepted, never answered
            threading.Thread(target=self._serve, args=(sock, next(self._ids)), daemon=True).start()

    def _serve(self, sock, conn_id) -> None:
        try:
            self.handler(sock, conn_id)
        except (ConnectionError, OSError, struct.error):
            pass
        finally:
            with self.controller.lock:
                self.controller.connections.discard(sock)
                for name, owner in list(self.controller.claimed_inputs.items()):
                    if owner == conn_id:
                        del self.controller.claimed_inputs[name]
            _close(sock)


def _send_rtde(sock, kind: int, payload: bytes, lock: threading.Lock) -> None:
    with lock:
        sock.sendall(rtde_frame(kind, payload))


def rtde_handler(controller: Controller):
    """Serve one RTDE client: setup requests, then the data stream (UR's RTDE guide, version 2)."""

    def handle(sock, conn_id):
        send_lock = threading.Lock()
        inputs: dict[int, list[str]] = {}
        output: dict = {"getters": [], "format": ">B", "hz": 125.0}
        streaming = threading.Event()
        closed = threading.Event()

        def stream():
            next_at = time.monotonic()
            while not closed.is_set():
                if not streaming.is_set() or controller.frozen:
                    time.sleep(0.005)
                    next_at = time.monotonic()
                    continue
                values = []
                with controller.lock:
                    for getter in output["getters"]:
                        value = getter()
                        values.extend(value if isinstance(value, list) else [value])
                try:
                    _send_rtde(sock, RTDE_DATA_PACKAGE, struct.pack(output["format"], 1, *values), send_lock)
                except OSError:
                    return
                next_at += 1.0 / min(output["hz"], MAX_STREAM_HZ)
                time.sleep(max(0.0, next_at - time.monotonic()))

        threading.Thread(target=stream, name=f"rtde-stream-{conn_id}", daemon=True).start()
        try:
            while True:
                kind, payload = receive_rtde_frame(sock)
                if controller.frozen:
                    continue
                if kind == RTDE_REQUEST_PROTOCOL_VERSION:
                    (version,) = struct.unpack(">H", payload[:2])
                    _send_rtde(sock, kind, struct.pack(">B", version in (1, 2)), send_lock)
                elif kind == RTDE_GET_URCONTROL_VERSION:
                    _send_rtde(sock, kind, struct.pack(">IIII", *controller.version), send_lock)
                elif kind == RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS:
                    (hz,) = struct.unpack(">d", payload[:8])
                    names = [n for n in payload[8:].decode("ascii").split(",") if n]
                    types, getters = zip(*(controller.output_getter(n) for n in names)) if names else ((), ())
                    if "NOT_FOUND" not in types:
                        output.update(getters=list(getters), hz=hz if hz > 0 else 125.0,
                                      format=">B" + "".join(TYPE_FORMATS[t] for t in types))
                    _send_rtde(sock, kind, struct.pack(">B", 1) + ",".join(types).encode(), send_lock)
                elif kind == RTDE_CONTROL_PACKAGE_SETUP_INPUTS:
                    names = [n for n in payload.decode("ascii").split(",") if n]
                    types = []
                    with controller.lock:
                        for name in names:
                            owner = controller.claimed_inputs.get(name)
                            if name not in INPUT_TYPES:
                                types.append("NOT_FOUND")
                            elif owner not in (None, conn_id):
                                types.append("IN_USE")
                            else:
                                types.append(INPUT_TYPES[name])
                        ok = all(t not in ("NOT_FOUND", "IN_USE") for t in types)
                        if ok:
                            for name in names:
                                controller.claimed_inputs[name] = conn_id
                    recipe = len(inputs) + 1 if ok else 0
                    if ok:
                        inputs[recipe] = (names, ">" + "".join(TYPE_FORMATS[INPUT_TYPES[n]] for n in names))
                    _send_rtde(sock, kind, struct.pack(">B", recipe) + ",".join(types).encode(), send_lock)
                elif kind == RTDE_CONTROL_PACKAGE_START:
                    streaming.set()
                    _send_rtde(sock, kind, struct.pack(">B", 1), send_lock)
                elif kind == RTDE_CONTROL_PACKAGE_PAUSE:
                    streaming.clear()
                    _send_rtde(sock, kind, struct.pack(">B", 1), send_lock)
                elif kind == RTDE_DATA_PACKAGE:
                    recipe = payload[0]
                    names, fmt = inputs.get(recipe, (None, None))
                    if names is None:
                        controller.note(f"RTDE data package for unknown input recipe {recipe}: ignored")
                        continue
                    values = struct.unpack(fmt, payload[1:1 + struct.calcsize(fmt)])
                    now = time.monotonic()
                    with controller.lock:
                        for name, value in zip(names, values):
                            controller.registers.write_input(name, value)
                            controller.input_written[name] = now
                elif kind == RTDE_TEXT_MESSAGE:
                    controller.note(f"RTDE text message from client: {payload[1:]!r}")
        finally:
            closed.set()

    return handle


def script_handler(controller: Controller):
    """Receive programs on the script port; a program is run when the client pauses sending."""

    def handle(sock, conn_id):
        buffer = b""
        sock.settimeout(0.1)
        while True:
            try:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                buffer += chunk
                continue
            except TimeoutError:
                pass
            if buffer and not controller.frozen:
                _run_program(controller, buffer.decode("utf-8", "replace"))
                buffer = b""
        if buffer:
            _run_program(controller, buffer.decode("utf-8", "replace"))

    return handle


def _run_program(controller: Controller, text: str) -> None:
    if "rtde_control" in text or "# HEADER_BEGIN" in text:
        controller.note(f"control script received ({len(text)} bytes): running")
        controller.script.start(text)
    else:
        controller.note(f"script received and ignored: {text.strip()[:80]!r}")


def dashboard_handler(controller: Controller):
    """The dashboard server's text protocol, one reply line per command line."""

    def reply(command: str) -> str:
        robot = controller.robot
        lowered = command.strip().lower()
        with robot.lock:
            if lowered == DASHBOARD_POLYSCOPE_VERSION.lower():
                return POLYSCOPE_VERSION
            if lowered == DASHBOARD_REMOTE_CONTROL:
                return "true" if robot.remote_control else "false"
            if lowered == DASHBOARD_ROBOT_MODE:
                name = ROBOT_MODE_NAMES.get(robot.robot_mode, ROBOT_MODE_NAMES[ROBOT_MODE_POWER_OFF])
                return ROBOT_MODE_ANSWER + name
            if lowered in (DASHBOARD_SAFETY_STATUS, DASHBOARD_SAFETY_MODE):
                prefix = SAFETY_STATUS_ANSWER if lowered == DASHBOARD_SAFETY_STATUS else SAFETY_MODE_ANSWER
                return prefix + SAFETY_MODE_NAMES[robot.safety_mode]
            if lowered == DASHBOARD_PROGRAM_STATE.lower():
                if controller.pendant_program:
                    return f"PLAYING {controller.pendant_program}"
                return "PLAYING <unnamed>" if robot.program_running else "STOPPED <unnamed>"
            if lowered == "running":
                return f"Program running: {'true' if robot.program_running else 'false'}"
            if lowered == DASHBOARD_STOP:
                robot.halt()
                robot.program_running = False
                return "Stopped"
            if lowered == "play":
                return "Failed to execute: play"
            if lowered == "pause":
                return "Pausing program"
            if lowered == "unlock protective stop":
                return "Protective stop releasing" if robot.unlock_protective_stop() else (
                    "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective "
                    "stop before unlocking")
            if lowered == "close safety popup":
                return "closing safety popup"
            if lowered == "power on":
                robot.robot_mode = max(robot.robot_mode, ROBOT_MODE_IDLE)
                return "Powering on"
            if lowered == "brake release":
                robot.robot_mode = ROBOT_MODE_RUNNING
                return "Brake releasing"
            if lowered == "get robot model":
                return "UR5"
            if lowered == "get serial number":
                return "20235500001"
            if lowered == "quit":
                return "Disconnected"
        return f"could not understand: '{command.strip()}'"

    def handle(sock, conn_id):
        sock.sendall(DASHBOARD_GREETING)
        buffer = b""
        while True:
            chunk = sock.recv(4096)
            if not chunk:
                return
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                if controller.frozen:
                    continue
                answer = reply(line.decode("utf-8", "replace"))
                sock.sendall(answer.encode() + b"\n")
                if answer == "Disconnected":
                    return

    return handle


def sim_handler(controller: Controller):
    """The fake's own JSON-lines port: truth for a simulated camera, fault injection, state."""

    def answer(request: dict) -> dict:
        op = request.get("op")
        robot = controller.robot
        if op == "truth":
            return {"flange2base": robot.true_flange().tolist(), "moving": robot.is_moving(), "t": robot.elapsed()}
        if op == "hand":  # a person pushes the flange to flange2base (4x4, m; nominal kinematics) in teach mode
            flange2base = np.asarray(request.get("flange2base"), dtype=float)
            q = robot.inverse(pose_vector_from_transform(flange2base @ robot.tcp2flange()))
            if q is None:
                return {"error": "the arm cannot be pushed there: no joint solution"}
            try:
                return {"ok": True, "duration_s": robot.hand_move(q)}
            except ValueError as exc:
                return {"error": str(exc)}
        if op == "fault":
            controller.inject(str(request.get("name")))
            return {"ok": True}
        if op == "state":
            with robot.lock:
                return {"safety_mode": robot.safety_mode, "robot_mode": robot.robot_mode,
                        "program_running": robot.program_running, "moves_started": robot.moves_started,
                        "last_move": robot.last_move, "targets_received": len(robot.targets),
                        "tcp_offset": list(robot.tcp_offset), "q": list(robot.q()),
                        "teach_mode": robot.teach_mode, "hand_moves": robot.hand_moves,
                        "unknown_commands": controller.script.unknown_commands, "log": controller.log_lines[-50:]}
        if op == "targets":
            with robot.lock:
                return {"targets": [dict(entry) for entry in robot.targets]}
        if op == "world":
            return {"source": controller.world_path,
                    "world": None if controller.world is None else controller.world.to_dict()}
        if op == "set":
            with robot.lock:
                if "remote_control" in request:
                    robot.remote_control = bool(request["remote_control"])
                if "time_scale" in request:
                    robot.time_scale = float(request["time_scale"])
            return {"ok": True}
        return {"error": f"unknown op {op!r}"}

    def handle(sock, conn_id):
        reader = sock.makefile("rb")
        for line in reader:
            try:
                response = answer(json.loads(line))
            except (ValueError, TypeError) as exc:
                response = {"error": str(exc)}
            sock.sendall(json.dumps(response, default=_plain).encode() + b"\n")

    return handle


def _plain(value):
    """JSON for what the standard encoder refuses (numpy values in a world's data)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def serve(controller: Controller) -> None:
    """Open the four ports of ``controller.host`` (PolyScope X: no dashboard); servers run in daemon threads."""
    if not controller.polyscope_x:
        Server(controller, DASHBOARD_PORT, dashboard_handler(controller))
    Server(controller, SCRIPT_PORT, script_handler(controller))
    Server(controller, RTDE_PORT, rtde_handler(controller))
    Server(_SimPortView(controller), SIM_PORT, sim_handler(controller))


class _SimPortView:
    """The sim port's view of the controller: never silent, never disconnected by a fault."""

    def __init__(self, controller: Controller):
        self.host = controller.host
        self.silent = False
        self.disconnected = False
        self.listeners: list = []
        self.connections: set = set()
        self.lock = controller.lock
        self.claimed_inputs: dict = {}


def parse_faults(texts) -> tuple[dict, list]:
    """``["protective-stop@3", "freeze"]`` -> ``({3: "protective-stop"}, ["freeze"])``; a bad one is a
    :class:`~hecal.errors.BadInputError` (a ValueError)."""
    scheduled, immediate = {}, []
    for text in texts or []:
        name, move = parse_fault(text, FAULT_NAMES, index="MOVE", index_required=False)
        if move == AT_ONCE:
            immediate.append(name)
        else:
            scheduled[move] = name
    return scheduled, immediate


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hecal.fakes.ur_controller", description=__doc__.split("\n")[0])
    parser.add_argument("--host", default="127.0.0.2", help="loopback address to listen on (127.0.0.x)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-scale", type=float, default=1.0, help="motion runs this many times faster")
    parser.add_argument("--fault", action="append", default=[], help="NAME@MOVE or NAME (now); repeatable")
    parser.add_argument("--silent", action="store_true", help="accept connections, never answer")
    parser.add_argument("--no-remote", action="store_true", help="the pendant is in local control")
    parser.add_argument("--parent-pipe", action="store_true", help="exit when standard input closes")
    parser.add_argument("--pendant-program", help="a program the pendant runs, e.g. pick.urp")
    parser.add_argument("--world", help="world file (YAML): the arm starts at its robot.start_gripper2base, "
                        "else where the camera of its setup sees the board")
    parser.add_argument("--held-registers", choices=("lower", "upper", "all"),
                        help="another RTDE client (a fieldbus adapter, a URCap) holds these input registers")
    parser.add_argument("--polyscope-x", action="store_true", help="a PolyScope X (10.x) controller: no dashboard")
    parser.add_argument("--quiet-sensors", action="store_true",
                        help="no noise on actual_TCP_speed and no overshoot at stops (unlike an e-Series)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="fake-ur %(message)s", stream=sys.stderr)
    try:
        scheduled, immediate = parse_faults(args.fault)
        controller = Controller(args.host, seed=args.seed, time_scale=args.time_scale, faults=scheduled,
                                silent=args.silent, remote_control=not args.no_remote,
                                pendant_program=args.pendant_program, world_path=args.world,
                                held_registers=args.held_registers, polyscope_x=args.polyscope_x,
                                quiet_sensors=args.quiet_sensors)
    except BadInputError as exc:
        print(f"error: {exc}", flush=True)
        return 2
    try:
        serve(controller)
    except OSError as exc:
        print(f"error cannot listen on {args.host}: {exc}", flush=True)
        return 2
    for name in immediate:
        controller.inject(name)
    print(f"ready {args.host}", flush=True)
    try:
        if args.parent_pipe:
            sys.stdin.read()  # returns when the parent exits, however it dies
            return 0
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 0


class FakeURController:
    """Run the fake controller in its own process on a free loopback address.

    ``with FakeURController(time_scale=4, faults=["protective-stop@2"]) as ur: open_arm(ur.uri)``.
    :meth:`sim` talks to its simulator port (truth, fault injection, state, ``sim("targets")``).
    ``world=PATH`` starts the arm at that world's start (:meth:`hecal.cell.world.World.start_pose`); a start the fake
    cannot reach is a :class:`~hecal.errors.BadInputError` from :meth:`start` (one line).
    """

    def __init__(self, *, host: str | None = None, seed: int = 0, time_scale: float = 1.0, faults=(),
                 silent: bool = False, remote_control: bool = True, pendant_program: str | None = None,
                 world=None, held_registers: str | None = None, polyscope_x: bool = False,
                 quiet_sensors: bool = False, start_timeout_s: float = 20.0):
        parse_faults(faults)
        self.requested_host = host
        self.world = None if world is None else str(Path(world).expanduser().resolve())
        self.options = ["--seed", str(seed), "--time-scale", str(time_scale)]
        self.options += ["--world", self.world] if self.world else []
        self.options += [arg for fault in faults for arg in ("--fault", fault)]
        self.options += ["--silent"] if silent else []
        self.options += [] if remote_control else ["--no-remote"]
        self.options += ["--pendant-program", pendant_program] if pendant_program else []
        self.options += ["--held-registers", held_registers] if held_registers else []
        self.options += ["--polyscope-x"] if polyscope_x else []
        self.options += ["--quiet-sensors"] if quiet_sensors else []
        self.start_timeout_s = start_timeout_s
        self.process: subprocess.Popen | None = None
        self.host: str | None = None

    @property
    def uri(self) -> str:
        return f"ur://{self.host}"

    def start(self) -> FakeURController:
        hosts = [self.requested_host] if self.requested_host else _candidate_hosts()
        for host in hosts:
            process = subprocess.Popen(
                [sys.executable, "-m", "hecal.fakes.ur_controller", "--host", host, "--parent-pipe", *self.options],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                env=dict(os.environ),
            )
            line = _read_line(process, self.start_timeout_s)
            if line.startswith("ready"):
                self.process, self.host = process, host
                return self
            process.kill()
            process.wait()
            for pipe in (process.stdin, process.stdout):
                pipe.close()
            if line.startswith("error: "):  # the fake refused its options (a start it cannot reach)
                raise BadInputError(line.removeprefix("error: "))
        raise RuntimeError(f"the fake UR controller did not start on {hosts[:3]}...: {line!r}")

    def stop(self) -> None:
        if self.process is not None:
            self.process.kill()
            self.process.wait()
            for pipe in (self.process.stdin, self.process.stdout):
                pipe.close()
            self.process = None

    def sim(self, op: str, **fields) -> dict:
        """One request to the simulator port, e.g. ``sim("fault", name="protective-stop")``,
        ``sim("targets")["targets"]`` (every motion command received, in order)."""
        with socket.create_connection((self.host, SIM_PORT), timeout=5) as sock:
            sock.sendall(json.dumps({"op": op, **fields}).encode() + b"\n")
            return json.loads(sock.makefile("rb").readline())

    def __enter__(self) -> FakeURController:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class TruthLink:
    """The true flange pose of the fake controller at ``host``, read from its simulator port (one
    connection, kept open): what :class:`hecal.fakes.follow.FollowingCamera` renders from."""

    def __init__(self, host: str, timeout_s: float = 5.0):
        self.host = host
        try:
            self._sock = socket.create_connection((host, SIM_PORT), timeout=timeout_s)
        except OSError as exc:
            raise DriverInitError(f"sim://?follow={host}: no fake UR controller there ({exc})") from None
        self._reader = self._sock.makefile("rb")

    def __call__(self) -> np.ndarray:
        """``flange2base`` (4, 4), m."""
        try:
            self._sock.sendall(b'{"op": "truth"}\n')
            truth = json.loads(self._reader.readline())
        except (OSError, ValueError) as exc:
            raise DriverOperationError(f"sim://?follow={self.host}: the fake controller is gone ({exc})") from None
        return np.asarray(truth["flange2base"], dtype=float)

    def world(self) -> tuple[str | None, dict | None]:
        """``(path, data)`` of the world the fake controller was started with, ``(None, None)`` for none."""
        try:
            self._sock.sendall(b'{"op": "world"}\n')
            answer = json.loads(self._reader.readline())
        except (OSError, ValueError) as exc:
            raise DriverOperationError(f"sim://?follow={self.host}: the fake controller is gone ({exc})") from None
        return answer.get("source"), answer.get("world")

    def close(self) -> None:
        _close(self._sock)


def _candidate_hosts() -> list[str]:
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    return [f"127.0.{rng.randrange(1, 255)}.{rng.randrange(2, 255)}" for _ in range(8)]


def _read_line(process: subprocess.Popen, timeout_s: float) -> str:
    result: list[str] = []
    reader = threading.Thread(target=lambda: result.append(process.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout_s)
    return result[0].strip() if result else "no answer"


if __name__ == "__main__":
    sys.exit(main())
