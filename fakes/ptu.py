"""A fake FLIR / Directed Perception pan-tilt unit (PTU-D46 class) speaking its ASCII protocol on a pty.

:class:`FakePTU` opens a pseudo-terminal (``os.openpty``) and serves its master side from a daemon
thread; the slave side (:attr:`FakePTU.port`, e.g. ``/dev/pts/5``) is a serial port like any
other, so the real driver (``hecal.drivers.ptu.PanTiltArm`` through ``serial.serial_for_url``) is
what the tests exercise::

    with FakePTU() as unit:
        arm = open_arm(unit.uri)          # ptu:///dev/pts/5?baud=9600
        ...

The protocol (as the unit's command reference describes it): a command is letters and an optional
signed number, ended by a space or a newline, case-insensitive. The unit answers each with one
line ending in ``\\r\\n``: ``*`` (done), ``* <value>`` (a query; verbose feedback adds words,
``* Current Pan position is 500``), or ``! <error>`` (``! Maximum allowable Pan position is 6180``).
With echo on (the power-up default, like verbose feedback) the command and its delimiter come
back first (``PP * Current Pan position is 500``). Understood: ``PP``/``TP`` (query or set the
position, steps), ``PR``/``TR`` (resolution, seconds of arc per step), ``PS``/``TS`` (query or set
the speed, steps/s), ``PU``/``TU`` (the upper speed limit), ``PN``/``PX``/``TN``/``TX`` (the
position limits), ``A`` (await: answer when both axes have arrived), ``H``/``HP``/``HT`` (halt),
``I``/``S`` (immediate / slaved execution: in slaved mode position commands wait for ``A``),
``CI`` (position control), ``FT``/``FV`` (terse / verbose), ``EE``/``ED`` (echo), ``V``, ``VM``.
Anything else is ``! Illegal Command``.

Each axis moves at constant speed (steps/s) from where it is to its target, so positions change
over wall-clock time (``time_scale`` speeds that up). A serial port opened at a baud rate other
than ``baud`` gets line noise back, as a real one would.

Faults (``fault=``) make the unit misbehave from power-on (``"silence"``) or from move ``K`` on
(``"silence@K"``; a move starts with a pan position command ``PP<steps>``, counted from 0):

* ``garbage``: every answer is line noise (a wrong baud rate, a bad cable);
* ``silence``: no answer at all (a pulled cable, no power);
* ``limit``: move ``K`` is refused with ``! Maximum allowable Pan position is ...`` (the unit's own
  or user limits are tighter than the driver was told); only that move.
* ``stall``: halfway through move ``K`` the pan axis hits its limit stop: it halts and the unit
  reports ``!P`` unasked, as a real one does when it loses its position.

``homing_s=4`` powers the unit on into its reset: for that long (wall-clock seconds) it finds its
axes' limits and prints its reset output, ``!T`` ``!T`` ``!P`` ``!P`` (each axis to one stop and the
other) and ``*`` when done, with no line ends between, and takes no command meanwhile (what it
receives is dropped, as a busy unit drops it).

``user_limits_steps=((pan_lo, pan_hi), (tilt_lo, tilt_hi))`` makes it an E-series unit with user
limits enabled (``PNU``/``PXU``/``TNU``/``TXU``); without it, those commands are illegal (a D46).
"""

from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty

import numpy as np

from hecal.cell.pantilt import default_axes
from hecal.drivers.ptu.protocol import (
    ARCSEC_RAD,
    COMMAND,
    DELIMITER,
    done,
    encode_answer,
    limit_hit,
    refusal,
)
from hecal.errors import BadInputError
from hecal.fakes.faults import parse_fault as _parse_fault

#: Fault names (``fault=NAME`` or ``NAME@K``).
FAULTS = ("garbage", "silence", "limit", "stall")
#: What a unit answers when the serial line runs at the wrong speed (bytes are not characters).
LINE_NOISE = b"\x8f\xfe\x06\xbc\x1a\xe0\x80\xf3\xcb\r\n"

#: The fake units serving in this process, by port: what a simulated camera riding on one reads.
RUNNING: dict = {}
_BAUD_CONSTANTS = {getattr(termios, f"B{b}"): b for b in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)
                   if hasattr(termios, f"B{b}")}


def parse_fault(text: str | None) -> tuple[str, int] | None:
    """``"garbage@3"`` -> ``("garbage", 3)``; ``"silence"`` -> ``("silence", -1)`` (from power-on)."""
    return _parse_fault(text, FAULTS, index="MOVE", index_required=False)


class _Axis:
    """One axis: position (steps) moving at constant speed (steps/s) towards its target."""

    def __init__(self, name: str, position: int, limits: tuple[int, int], speed: int, upper_speed: int,
                 resolution_arcsec: float):
        self.name, self.limits, self.speed, self.upper_speed = name, limits, speed, upper_speed
        self.resolution_arcsec = resolution_arcsec
        self.start, self.target, self.t0 = float(position), float(position), 0.0

    def position(self, t: float) -> float:
        delta = self.target - self.start
        travelled = min(abs(delta), self.speed * max(t - self.t0, 0.0))
        return self.start + (travelled if delta >= 0 else -travelled)

    def arrival(self, t: float) -> float:
        """When the axis reaches its target (scaled s; ``t`` if it is there)."""
        return t + abs(self.target - self.position(t)) / self.speed if self.speed > 0 else t

    def go(self, target: int, t: float) -> None:
        self.start, self.t0, self.target = self.position(t), t, float(target)

    def halt(self, t: float) -> None:
        """Stop at the whole step the axis is on now."""
        self.start = self.target = float(round(self.position(t)))
        self.t0 = t

    def set_speed(self, speed: int, t: float) -> None:
        self.start, self.t0, self.speed = self.position(t), t, speed


class FakePTU:
    """A fake pan-tilt unit on a pty (see the module docstring).

    Args:
        baud: the unit's baud rate; a port opened at another one gets line noise.
        pan_resolution_arcsec, tilt_resolution_arcsec: seconds of arc per step (``PR``, ``TR``).
        pan_limits_steps, tilt_limits_steps: ``(min, max)`` positions (``PN``/``PX``, ``TN``/``TX``);
            the defaults are about +-159 deg of pan and -47 / +31 deg of tilt (positive tilt up).
        upper_speed_steps_s: ``(pan, tilt)`` fastest speeds the unit accepts (``PU``, ``TU``).
        speed_steps_s: ``(pan, tilt)`` power-on speeds (``PS``, ``TS``).
        position_steps: ``(pan, tilt)`` power-on positions.
        fault: ``garbage``, ``silence`` or ``limit``, optionally ``@K`` (from move ``K``).
        time_scale: simulated seconds per wall-clock second (motion only).
        echo, verbose, slaved: the power-on modes (the driver turns echo off and feedback terse).
        homing_s: how long the power-on reset lasts (wall-clock s; 0: the unit is ready at once).

    Attributes:
        port: the serial port path (the pty's slave side); uri: ``ptu://<port>?baud=<baud>``.
        moves: pan position commands received; log: every command received (upper case).
    """

    def __init__(self, *, baud: int = 9600, pan_resolution_arcsec: float = 92.5714,
                 tilt_resolution_arcsec: float = 46.2857, pan_limits_steps=(-6180, 6180),
                 tilt_limits_steps=(-3650, 2410), upper_speed_steps_s=(4000, 8000), speed_steps_s=(1000, 1000),
                 position_steps=(0, 0), fault: str | None = None, time_scale: float = 1.0, echo: bool = True,
                 verbose: bool = True, slaved: bool = False, user_limits_steps=None, homing_s: float = 0.0):
        if baud not in _BAUD_CONSTANTS.values():
            raise BadInputError(f"baud {baud!r} is not one the unit supports: {sorted(_BAUD_CONSTANTS.values())}")
        self.baud = baud
        self.fault = parse_fault(fault)
        self.time_scale = float(time_scale)
        self.echo, self.verbose, self.slaved = echo, verbose, slaved
        self.axes = {
            "P": _Axis("Pan", position_steps[0], tuple(pan_limits_steps), speed_steps_s[0], upper_speed_steps_s[0],
                       pan_resolution_arcsec),
            "T": _Axis("Tilt", position_steps[1], tuple(tilt_limits_steps), speed_steps_s[1],
                       upper_speed_steps_s[1], tilt_resolution_arcsec),
        }
        self.user_limits = None if user_limits_steps is None else {
            "P": tuple(user_limits_steps[0]), "T": tuple(user_limits_steps[1])}
        self.moves = 0
        self.log: list[str] = []
        self._pending: dict[str, int] = {}  # slaved mode: targets waiting for A
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._t_start = time.monotonic()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.uri = f"ptu://{self.port}?baud={baud}"
        self._homing = threading.Event()
        if homing_s > 0:
            self._homing.set()
            threading.Thread(target=self._reset, args=(float(homing_s),), name=f"FakePTU reset {self.port}",
                             daemon=True).start()
        self._thread = threading.Thread(target=self._serve, name=f"FakePTU {self.port}", daemon=True)
        self._thread.start()
        RUNNING[self.port] = self

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        """Stop serving and close the pty (idempotent)."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        RUNNING.pop(self.port, None)
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> FakePTU:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"FakePTU({self.port}, baud={self.baud}, fault={self.fault}, position={self.position_steps()})"

    # ------------------------------------------------------------------ state, for tests
    def now(self) -> float:
        """Simulated time (s since power-on, scaled by ``time_scale``)."""
        return (time.monotonic() - self._t_start) * self.time_scale

    def position_steps(self) -> tuple[int, int]:
        """``(pan, tilt)`` where the axes are now (steps)."""
        with self._lock:
            t = self.now()
            return round(self.axes["P"].position(t)), round(self.axes["T"].position(t))

    def joints_rad(self, axes=None) -> np.ndarray:
        """``(pan, tilt)`` (rad) where the axes really are, in the kinematics' convention of ``axes``
        (a :class:`hecal.cell.pantilt.PanTiltAxes`; default :func:`hecal.cell.pantilt.default_axes`)."""
        axes = axes or default_axes()
        pan, tilt = self.position_steps()
        return np.array([pan * self.axes["P"].resolution_arcsec * ARCSEC_RAD * axes.pan_direction,
                         tilt * self.axes["T"].resolution_arcsec * ARCSEC_RAD * axes.tilt_direction])

    def target_steps(self) -> tuple[int, int]:
        with self._lock:
            return round(self.axes["P"].target), round(self.axes["T"].target)

    def is_moving(self) -> bool:
        with self._lock:
            t = self.now()
            return any(axis.arrival(t) > t for axis in self.axes.values())

    def set_fault(self, fault: str | None) -> None:
        """Change the injected fault while serving (``None`` clears it)."""
        with self._lock:
            self.fault = parse_fault(fault)

    # ------------------------------------------------------------------ serving
    #: The reset's output: ``(fraction of the reset's time, bytes)``.
    RESET_OUTPUT = ((0.15, b"!T"), (0.35, b"!T"), (0.6, b"!P"), (0.8, b"!P"), (1.0, b"*\r\n"))

    def _reset(self, homing_s: float) -> None:
        """The power-on reset: its output over ``homing_s`` (s), then ready."""
        start = time.monotonic()
        for fraction, output in self.RESET_OUTPUT:
            if self._stopping.wait(max(0.0, start + fraction * homing_s - time.monotonic())):
                return
            self._write(output)
        self._homing.clear()

    def _active(self, name: str) -> bool:
        return self.fault is not None and self.fault[0] == name and self.moves > self.fault[1]

    def _baud_matches(self) -> bool:
        try:
            speed = termios.tcgetattr(self._slave)[4]
        except termios.error:
            return True
        return _BAUD_CONSTANTS.get(speed, self.baud) == self.baud

    def _serve(self) -> None:
        buffer = b""
        while not self._stopping.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.02)
                if not ready:
                    continue
                data = os.read(self._master, 1024)
            except OSError:  # the client hung up for a moment (a pty reports EIO): keep serving
                time.sleep(0.01)
                continue
            if not self._baud_matches():
                self._write(LINE_NOISE[: max(1, min(len(data), len(LINE_NOISE) - 2))] + b"\r\n")
                continue
            buffer += data
            while True:
                match = DELIMITER.search(buffer)
                if match is None:
                    break
                word, delimiter = buffer[: match.start()], buffer[match.start():match.end()]
                buffer = buffer[match.end():]
                if word:
                    self._handle(word, delimiter)
            if len(buffer) > 256:  # no delimiter in sight: the unit drops an overlong command
                buffer = b""

    def _write(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError:
            pass

    def _handle(self, word: bytes, delimiter: bytes) -> None:
        text = word.decode("ascii", errors="replace").upper()
        with self._lock:
            self.log.append(text)
            if self._homing.is_set():
                return
            echo = self.echo
            if text.startswith("PP") and len(text) > 2:
                self.moves += 1
            move = self.moves - 1
            if self._active("silence"):
                return
            if self._active("garbage"):
                self._write(LINE_NOISE)
                return
            if (self.fault is not None and self.fault[0] == "limit" and self.fault[1] in (-1, move)
                    and COMMAND.match(text) and text[:2] in ("PP", "TP") and len(text) > 2):
                axis = self.axes[text[0]]
                reply = refusal(f"Maximum allowable {axis.name} position is {axis.limits[1]}")
            else:
                reply = self._reply(text)
            if (self.fault is not None and self.fault[0] == "stall" and self.fault[1] == move and text.startswith("PP")
                    and len(text) > 2 and reply == done()):
                self._schedule_stall()
        if echo:
            self._write(word + delimiter)
        if reply is None:  # A: answer when the axes have arrived, taking no other command meanwhile
            self._await()
            reply = done()
        self._write(encode_answer(reply))

    def _schedule_stall(self) -> None:
        axis = self.axes["P"]
        t = self.now()
        delay = max(axis.arrival(t) - t, 0.02) / 2 / self.time_scale

        def stall():
            with self._lock:
                axis.halt(self.now())
            self._write(limit_hit("pan"))

        timer = threading.Timer(delay, stall)
        timer.daemon = True
        timer.start()

    def _await(self) -> None:
        while not self._stopping.is_set():
            with self._lock:
                t = self.now()
                remaining = max(axis.arrival(t) for axis in self.axes.values()) - t
            if remaining <= 0:
                return
            time.sleep(min(remaining / self.time_scale, 0.02))

    def _value(self, terse: str, verbose: str) -> str:
        return done(verbose if self.verbose else terse)

    def _reply(self, text: str) -> str | None:
        """The answer to one command (the lock is held); None for ``A`` (answered on arrival)."""
        match = COMMAND.match(text)
        if not match:
            return refusal("Illegal Command")
        name, number = match.group(1), match.group(2)
        t = self.now()
        flags = {"FT": ("verbose", False), "FV": ("verbose", True), "EE": ("echo", True), "ED": ("echo", False),
                 "I": ("slaved", False), "S": ("slaved", True)}
        if name in flags and number is None:
            setattr(self, *flags[name])
            if name == "I":
                self._start_pending(t)
            return done()
        if name == "A" and number is None:
            self._start_pending(t)
            return None
        if name in ("H", "HP", "HT") and number is None:
            for key in ("P", "T") if name == "H" else (name[1],):
                self.axes[key].halt(t)
                self._pending.pop(key, None)
            return done()
        if name == "CI" and number is None:
            return done()
        if name in ("V", "VM") and number is None:
            return self._value("FakePTU v1.0", "Pan-Tilt Controller FakePTU v1.0 (hecal.fakes.ptu), D46-class")
        if len(name) == 3 and name[0] in self.axes and name[1] in "NX" and name[2] == "U" and number is None:
            if self.user_limits is None:
                return refusal("Illegal Command")
            value = self.user_limits[name[0]][0 if name[1] == "N" else 1]
            word = "Minimum" if name[1] == "N" else "Maximum"
            return self._value(str(value), f"{word} user {self.axes[name[0]].name} position is {value}")
        if len(name) != 2 or name[0] not in self.axes:
            return refusal("Illegal Command")
        axis, what = self.axes[name[0]], name[1]
        if what == "P":
            if number is None:
                steps = round(axis.position(t))
                return self._value(str(steps), f"Current {axis.name} position is {steps}")
            target = int(number)
            lo, hi = axis.limits if self.user_limits is None else self.user_limits[name[0]]
            if target > hi:
                return refusal(f"Maximum allowable {axis.name} position is {hi}")
            if target < lo:
                return refusal(f"Minimum allowable {axis.name} position is {lo}")
            if self.slaved:
                self._pending[name[0]] = target
            else:
                axis.go(target, t)
            return done()
        if number is not None and what != "S":
            return refusal("Illegal Command Argument")
        if what == "R":
            res = f"{axis.resolution_arcsec:.4f}"
            return self._value(res, f"{axis.name} resolution is {res} seconds arc per position")
        if what in ("N", "X"):
            value = axis.limits[0 if what == "N" else 1]
            word = "Minimum" if what == "N" else "Maximum"
            return self._value(str(value), f"{word} {axis.name} position is {value}")
        if what == "U":
            return self._value(str(axis.upper_speed), f"Maximum {axis.name} speed is {axis.upper_speed} positions/sec")
        if what == "S":
            if number is None:
                return self._value(str(axis.speed), f"Target {axis.name} speed is {axis.speed} positions/sec")
            speed = int(number)
            if speed > axis.upper_speed:
                return refusal(f"{axis.name} speed cannot exceed {axis.upper_speed} pos/sec")
            if speed <= 0:
                return refusal(f"{axis.name} speed must be at least 1 pos/sec")
            axis.set_speed(speed, t)
            return done()
        return refusal("Illegal Command")

    def _start_pending(self, t: float) -> None:
        for key, target in self._pending.items():
            self.axes[key].go(target, t)
        self._pending.clear()
