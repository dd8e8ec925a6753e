"""The serial pan-tilt unit driver: ``ptu:///dev/ttyUSB0?baud=9600`` (FLIR / Directed Perception PTU-D46 class).

The location of the URI goes to :func:`serial.serial_for_url` as it is, so a device path
(``ptu:///dev/ttyUSB0``, ``ptu:///dev/pts/5``, ``ptu://COM3``) and pyserial's URLs
(``ptu://loop://``, ``ptu://spy:///dev/ttyUSB0``, ``ptu://socket://host:4000``) all work.

The unit speaks the common pan-tilt ASCII command set: a command is letters and an optional signed
number, ended by a space (``PP1000 ``); the unit answers one line, ``*`` or ``* <value>`` when it
is done, ``! <error>`` when it refuses (``! Maximum allowable Pan position is 3090``). On open the
driver turns feedback terse (``FT``), echo off (``ED``), execution immediate (``I``), position
control on (``CI``), reads both axes' resolutions (``PR``/``TR``, seconds of arc per step), position
limits (``PN``/``PX``/``TN``/``TX``, steps) and upper speeds (``PU``/``TU``), and sets the speed
(``PS``/``TS``, steps/s). Moves are ``PP<steps>`` then ``TP<steps>``; positions are read with
``PP``/``TP``; ``H`` halts; ``A`` (:meth:`PanTiltArm.await_completion`) waits for arrival.

Every read has a deadline (``timeout_s``): a silent unit is a :class:`~hecal.errors.DriverTimeoutError`,
an answer that is not ``*``/``!`` a :class:`~hecal.errors.DriverOperationError` naming the baud rate
and the cable, and a ``!`` answer a :class:`~hecal.errors.DriverOperationError` carrying the unit's
own text; during open each is a :class:`~hecal.errors.DriverInitError` saying what to check.

Frames and units: stations are flange poses ``gripper2base`` ``(4, 4)`` in metres (DESIGN.md),
joint angles radians, unit positions integer steps. A joint angle is ``direction * steps *
resolution`` (:class:`hecal.cell.pantilt.PanTiltAxes`), and the flange pose is
:class:`hecal.cell.pantilt.PanTiltKinematics`'s ``gripper2base(pan, tilt)``, the same model the simulated
unit (``sim://?kind=ptu``) uses.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np
import serial

from hecal.acquisition.devices import NONE_FOUND, PRESENT, Arm, DiscoveredDevice, DriverURI
from hecal.cell.pantilt import PanTiltAxes, PanTiltKinematics, default_axes, load_axes
from hecal.drivers.ptu.protocol import (
    ARCSEC_RAD,
    AXES,
    MAX_LINE_BYTES,
    POSITION_COMMAND,
    encode_command,
    first_number,
    limit_hit_axis,
    parse_answer,
    reset_output,
)
from hecal.errors import BadInputError, DriverInitError, DriverOperationError, DriverTimeoutError
from hecal.geometry.se3 import check_transform

log = logging.getLogger("hecal.drivers.ptu")

#: Joint speed (rad/s) when the URI gives none.
DEFAULT_SPEED_RAD_S = 0.3
#: Longest wait (s) for one answer when the URI gives no ``timeout_s``.
DEFAULT_REPLY_TIMEOUT_S = 1.0
#: Longest wait (s) for a late answer to drain after a timeout or line noise, before the next command.
RESYNC_S = 0.2
#: pyserial's read granularity (s): reads are polled in slices of this until the deadline.
_READ_SLICE_S = 0.02

#: Longest wait (s) for a unit still in its power-on reset (homing its axes) to finish.
HOMING_TIMEOUT_S = 30.0

#: How close (steps) an axis must be to its target to count as arrived, and the polling period (s).
ARRIVED_STEPS = 1
AWAIT_POLL_S = 0.05


class _Silent(DriverTimeoutError):
    """No (complete) answer before the deadline."""


class _Garbage(DriverOperationError):
    def __init__(self, message: str, shown: str):
        super().__init__(message)
        self.shown = shown


class _Refused(DriverOperationError):
    def __init__(self, message: str, unit_text: str):
        super().__init__(message)
        self.unit_text = unit_text


def _shown(data: bytes | str, limit: int = 40) -> str:
    text = repr(data if isinstance(data, str) else bytes(data))
    return text if len(text) <= limit else text[: limit - 3] + "..."


class PanTiltArm(Arm):
    """A FLIR / Directed Perception pan-tilt unit on a serial port (``ptu://PORT``): an arm with two joints.

    URI options (:attr:`OPTIONS`): ``baud`` (default 9600, the unit's factory setting),
    ``timeout_s`` (the longest wait for one answer, default 1), ``speed_rad_s`` (joint speed,
    default :data:`DEFAULT_SPEED_RAD_S`, at most ``limits.max_angular_speed_rad_s`` and the unit's
    upper speed), ``model`` (a YAML pan-tilt model, :func:`hecal.cell.pantilt.load_axes`; default the
    shipped default world's unit, :func:`hecal.cell.pantilt.default_axes`), ``settle_delay_s``. The
    old names ``timeout``, ``speed`` and ``settle_delay`` still work (:attr:`OPTION_ALIASES`).

    Stations must lie on the unit's 2-DOF manifold (make them with :meth:`pan_tilt_pose`) and within
    the joint limits: the model's, narrowed to the unit's own ``PN``/``PX``/``TN``/``TX``
    (:attr:`kinematics` holds the narrowed ones). They are checked before anything moves.

    Args:
        port: what :func:`serial.serial_for_url` opens (``/dev/ttyUSB0``, ``loop://``, ...).
        baud: baud rate. reply_timeout_s: longest wait for one answer (s).
        speed_rad_s: joint speed (rad/s), the same on both axes.
        axes: the unit's geometry and step directions (default :func:`hecal.cell.pantilt.default_axes`).
        arm_options: :class:`hecal.acquisition.devices.Arm`'s (``limits``, ``settle_delay_s``, ``timeout_s``, ...).

    Attributes:
        resolution_rad: ``{"pan": r, "tilt": r}`` radians per step, from ``PR``/``TR``.
        limits_steps: ``{"pan": (min, max), "tilt": (min, max)}`` the unit's position limits (steps).
        upper_speed_steps_s: ``{"pan": n, "tilt": n}`` the unit's upper speeds (``PU``/``TU``, steps/s;
            None where the unit does not say).
        speed_steps_s: ``{"pan": n, "tilt": n}`` the speeds set on the unit (steps/s).
        kinematics: :class:`hecal.cell.pantilt.PanTiltKinematics` with the joint limits the model and the
            unit both allow.
    """

    OPTIONS = {"baud": int, "timeout_s": float, "speed_rad_s": float, "model": str, "settle_delay_s": float}
    OPTION_ALIASES = {"timeout": "timeout_s", "speed": "speed_rad_s", "settle_delay": "settle_delay_s"}

    def __init__(self, port: str, *, baud: int = 9600, reply_timeout_s: float = DEFAULT_REPLY_TIMEOUT_S,
                 speed_rad_s: float | None = None, axes: PanTiltAxes | None = None, **arm_options):
        super().__init__(**arm_options)
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
            raise BadInputError(f"baud {baud!r} must be a positive whole number, like 9600")
        if not isinstance(reply_timeout_s, (int, float)) or not math.isfinite(reply_timeout_s) or reply_timeout_s <= 0:
            raise BadInputError(f"timeout_s={reply_timeout_s!r}: the reply timeout {reply_timeout_s!r} s must be a "
                                "positive number of seconds, like 1")
        speed = float(DEFAULT_SPEED_RAD_S if speed_rad_s is None else speed_rad_s)
        cap = self.limits.max_angular_speed_rad_s
        if not math.isfinite(speed) or speed <= 0:
            raise BadInputError(f"speed_rad_s={speed!r}: the joint speed must be a positive number of rad/s")
        if speed > cap + 1e-12:
            raise BadInputError(
                f"speed_rad_s={speed:g}: the joint speed {speed:g} rad/s is above the cap {cap:g} rad/s: lower it or "
                "raise the cap knowingly"
            )
        self.port, self.baud, self.reply_timeout_s = str(port), baud, float(reply_timeout_s)
        self.joint_speed_rad_s = speed
        self.axes = axes if axes is not None else default_axes()
        self._direction = {"pan": self.axes.pan_direction, "tilt": self.axes.tilt_direction}
        self._lock = threading.RLock()
        self._serial = None
        self._target_steps: dict | None = None
        self._resync = False  # after a timeout or noise: let a late answer arrive and drop it first
        self.resolution_rad: dict = {}
        self.limits_steps: dict = {}
        self.upper_speed_steps_s: dict = {}
        self.speed_steps_s: dict = {}
        self._open()

    @classmethod
    def from_uri(cls, uri: DriverURI, *, baud: int = 9600, timeout_s: float | None = None,
                 model: str | None = None, **overrides) -> PanTiltArm:
        """``ptu:///dev/ttyUSB0?baud=9600&timeout_s=1&speed_rad_s=0.3&model=ptu.yaml&settle_delay_s=0.2``: the
        URI's ``timeout_s`` is the wait for each answer (``reply_timeout_s``), ``model`` a file of axes."""
        location = uri.location
        if location in ("", "/"):
            raise BadInputError(f"{uri.text}: give the serial port, like ptu:///dev/ttyUSB0, ptu://COM3 or ptu://loop://")
        if location.startswith("dev/"):
            raise BadInputError(
                f"{uri.text}: the port {location!r} is relative: write ptu:///{location} (three slashes)"
            )
        axes = load_axes(model) if model else None
        return cls(location, baud=baud, reply_timeout_s=DEFAULT_REPLY_TIMEOUT_S if timeout_s is None else timeout_s,
                   axes=axes, **overrides)

    @classmethod
    def discover(cls, *, locations=(), timeout_s: float = 2.0) -> list[DiscoveredDevice]:
        """The serial ports pyserial sees, each a candidate ``ptu://PORT?baud=9600`` of kind
        ``serial``: nothing is sent to them, so whether a unit answers there is not checked."""
        from serial.tools import list_ports

        found = [DiscoveredDevice("ptu", f"ptu://{port.device}?baud=9600", port.description or "", PRESENT,
                                  kind="serial")
                 for port in sorted(list_ports.comports(), key=lambda p: p.device)]
        return found or [DiscoveredDevice("ptu", "-", "plug in the pan-tilt unit's USB-serial adapter", NONE_FOUND,
                                          kind="serial")]

    def __repr__(self) -> str:
        state = "closed" if self._serial is None else "open"
        return f"PanTiltArm({self.port!r}, baud={self.baud}, {state})"

    # ------------------------------------------------------------------ opening
    def _open(self) -> None:
        try:
            self._serial = serial.serial_for_url(self.port, baudrate=self.baud, timeout=_READ_SLICE_S,
                                                 write_timeout=self.reply_timeout_s)
        except ValueError as exc:
            raise BadInputError(
                f"ptu://{self.port}: {exc}: give a device path (/dev/ttyUSB0, COM3) or a pyserial URL (loop://, "
                "spy://PORT, socket://HOST:PORT)"
            ) from None
        except (serial.SerialException, OSError) as exc:
            raise DriverInitError(
                f"cannot open the pan-tilt unit's port {self.port} ({exc}): check the port name, that the cable is "
                "plugged in and that you may use it (the dialout group)"
            ) from None
        try:
            self._setup()
        except BaseException:
            self._close()
            raise

    def _setup(self) -> None:
        step = "setup"
        try:
            self._serial.write(b" ")  # end any half-sent command
            step = "FT"
            self._first_contact()
            for command in ("ED", "I"):
                step = command
                self.command(command)
            step = "CI"
            try:
                self.command("CI")
            except _Refused as exc:  # units without the command are in position control anyway
                log.info("the pan-tilt unit does not know CI (%s): assuming position control", exc.unit_text)
            for name, axis in AXES.items():
                step = f"{axis}R"
                resolution = self._number(f"{axis}R") * ARCSEC_RAD
                if not resolution > 0:
                    raise _Garbage(f"resolution {resolution!r}", f"{axis}R")
                self.resolution_rad[name] = resolution
                step = f"{axis}N"
                lo, hi = int(self._number(f"{axis}N")), int(self._number(f"{axis}X"))
                if not lo < hi:
                    raise _Garbage(f"limits {lo}..{hi}", f"{axis}N/{axis}X = {lo}/{hi}")
                step = f"{axis}NU"
                try:  # E-series user limits, when enabled, are what the unit will accept
                    user_lo, user_hi = int(self._number(f"{axis}NU")), int(self._number(f"{axis}XU"))
                    if user_lo < user_hi:
                        lo, hi = max(lo, user_lo), min(hi, user_hi)
                except _Refused:
                    pass  # a D46 without user limits
                self.limits_steps[name] = (lo, hi)
                step = f"{axis}U"
                try:
                    self.upper_speed_steps_s[name] = int(self._number(f"{axis}U"))
                except _Refused:
                    self.upper_speed_steps_s[name] = None
            self._narrow_limits()
            step = "PS/TS"
            self._set_speed()
            step = "PP/TP"
            self._target_steps = self._positions()
        except _Silent:
            raise DriverInitError(
                f"no answer from a pan-tilt unit on {self.port} within {self.reply_timeout_s:g} s (to {step}): check "
                f"the cable, the power, the baud rate (baud={self.baud}) and the port"
            ) from None
        except _Garbage as exc:
            raise DriverInitError(
                f"{self.port} does not answer like a pan-tilt unit ({step} -> {exc.shown}): check the baud rate "
                f"(baud={self.baud}; the unit's factory setting is 9600), the cable and that the port is the unit's"
            ) from None
        except _Refused as exc:
            raise DriverInitError(
                f"the pan-tilt unit on {self.port} refused {step} during setup ('! {exc.unit_text}'): power-cycle it "
                "and check its firmware supports the PTU-D46 command set"
            ) from None
        except DriverOperationError as exc:
            raise DriverInitError(f"setting up the pan-tilt unit on {self.port} failed: {exc}") from None
        except (serial.SerialException, OSError) as exc:
            raise DriverInitError(
                f"the port {self.port} failed during setup ({exc}): check the cable and that nothing else uses the port"
            ) from None

    def _first_contact(self) -> None:
        """Send ``FT``, the first command. A unit still in its power-on reset prints ``!T``/``!P``
        as it finds each axis' stops, ``*`` when it is done (no line ends between), and takes no
        command meanwhile: then wait for the reset to end (up to :data:`HOMING_TIMEOUT_S`, with a
        line saying so) and send ``FT`` again. Otherwise the answer is read as :meth:`command` reads it."""
        deadline = time.monotonic() + self.reply_timeout_s
        buffer = bytearray()
        with self._lock:
            self._serial.write(encode_command("FT"))
            while time.monotonic() < deadline and b"\n" not in buffer and reset_output(bytes(buffer)) is None:
                buffer += self._serial.read(max(1, min(self._serial.in_waiting, MAX_LINE_BYTES)))
        if reset_output(bytes(buffer)) is not None:
            self._await_reset(buffer)
            self._resync = True  # the unit dropped FT; whatever else comes late is stale
            self.command("FT")
            return
        line, newline, _ = bytes(buffer).lstrip().partition(b"\n")
        if not newline:
            self._resync = True
            if buffer.strip():
                raise self._garbage("FT", bytes(buffer).lstrip(), "an unfinished line")
            raise _Silent(f"no answer from the pan-tilt unit on {self.port} to 'FT' within {self.reply_timeout_s:g} s")
        self._parse("FT", line)

    def _await_reset(self, output: bytearray) -> None:
        """Read the power-on reset's output until its final ``*``. Marks that end a line are a
        limit-hit report (the unit lost its position), not a reset."""
        def more():
            output.extend(self._serial.read(max(1, min(self._serial.in_waiting, MAX_LINE_BYTES))))

        deadline = time.monotonic() + HOMING_TIMEOUT_S
        warned = False
        with self._lock:
            more()  # one more read slice: a limit-hit report's line end comes right after its mark
            while (state := reset_output(bytes(output))) != "done":
                if state is None:
                    self._raise_limit_hit(bytes(output))
                    raise self._garbage("FT", bytes(output).lstrip(), "neither a reset nor an answer")
                if not warned:
                    log.warning("the pan-tilt unit on %s is still homing after power-up (its reset: %s so far): "
                                "waiting up to %g s for it to finish", self.port, _shown(bytes(output).strip()),
                                HOMING_TIMEOUT_S)
                    warned = True
                if time.monotonic() > deadline:
                    raise DriverInitError(
                        f"the pan-tilt unit on {self.port} did not finish its power-up reset within "
                        f"{HOMING_TIMEOUT_S:g} s ({_shown(bytes(output).strip())}): check that nothing blocks its "
                        "axes, power-cycle it, then open it again")
                more()
        log.info("the pan-tilt unit on %s finished its reset", self.port)

    def _narrow_limits(self) -> None:
        limits = {}
        for name, model_limits in (("pan", self.axes.pan_limits_rad), ("tilt", self.axes.tilt_limits_rad)):
            unit = sorted(self.angle(name, s) for s in self.limits_steps[name])
            lo, hi = max(unit[0], model_limits[0]), min(unit[1], model_limits[1])
            if not lo < hi:
                raise DriverInitError(
                    f"the pan-tilt model's {name} limits [{math.degrees(model_limits[0]):.1f}, "
                    f"{math.degrees(model_limits[1]):.1f}] deg do not overlap the unit's [{math.degrees(unit[0]):.1f}, "
                    f"{math.degrees(unit[1]):.1f}] deg: check {name}_direction and {name}_limits_rad in the model"
                )
            limits[name] = (lo, hi)
        self.kinematics = PanTiltKinematics(self.axes.with_limits(limits["pan"], limits["tilt"]))
        self.pan_tilt = self.kinematics

    def _set_speed(self) -> None:
        for name, axis in AXES.items():
            steps = max(1, round(self.joint_speed_rad_s / self.resolution_rad[name]))
            upper = self.upper_speed_steps_s.get(name)
            if upper is not None and steps > upper:
                raise BadInputError(
                    f"speed {self.joint_speed_rad_s:g} rad/s is {steps} steps/s on the {name} axis, above the unit's "
                    f"upper speed {upper} steps/s ({upper * self.resolution_rad[name]:.3g} rad/s): lower speed_rad_s="
                )
            try:
                self.command(f"{axis}S{steps}")
            except _Refused as exc:
                raise DriverInitError(
                    f"the pan-tilt unit refused the {name} speed {steps} steps/s ('! {exc.unit_text}'): give a "
                    "speed_rad_s= within its base and upper speeds"
                ) from None
            self.speed_steps_s[name] = steps

    # ------------------------------------------------------------------ the protocol
    def command(self, text: str, timeout_s: float | None = None) -> str:
        """Send one command (``"PP"``, ``"PP1000"``, ...; the delimiter is added) and return the
        unit's answer after the ``*`` (``""`` for a plain ``*``).

        Raises:
            DriverTimeoutError: no answer within ``timeout_s`` (default ``reply_timeout_s``).
            DriverOperationError: a ``!`` answer (with the unit's text), an answer that is not
                ``*``/``!`` (line noise), or a failing port.
        """
        text = str(text).strip()
        timeout_s = self.reply_timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            if self._serial is None:
                raise DriverOperationError(f"the pan-tilt unit on {self.port} is closed: open it again")
            try:
                if self._resync:
                    self._drain(min(RESYNC_S, timeout_s))
                # what waits unread is a late answer to an earlier command (stale: dropped by reading
                # it) or a limit-hit report, which is raised: dropping the buffer unread lost a report
                # that arrived between a look at it and the drop
                self._raise_limit_hit(self._serial.read(self._serial.in_waiting) if self._serial.in_waiting else b"")
                self._serial.write(encode_command(text))
                log.debug("%s TX %r", self.port, text)
                try:
                    line = self._read_line(text, deadline, timeout_s)
                except (_Silent, _Garbage):
                    self._resync = True
                    raise
                self._resync = False
            except serial.SerialException as exc:
                raise DriverOperationError(
                    f"the port {self.port} failed while sending {text!r} ({exc}): check the cable (a USB adapter "
                    "vanishes when unplugged) and reopen the driver"
                ) from None
        log.debug("%s RX %r", self.port, line)
        answer = self._parse(text, line)
        position = POSITION_COMMAND.match(text.upper())
        if position:  # a position the unit accepted is the axis' new target (await_completion waits for it)
            axis = "pan" if position.group(1) == "P" else "tilt"
            self._target_steps = {**(self._target_steps or {}), axis: int(position.group(2))}
        return answer

    def _raise_limit_hit(self, data: bytes) -> None:
        """The unit reports ``!P`` / ``!T`` unasked when an axis hits its limit stop: it has lost its
        position, and nothing it reports can be trusted until it is reset."""
        axis = limit_hit_axis(data)
        if axis is not None:
            raise DriverOperationError(
                f"the pan-tilt unit on {self.port} hit its {axis} limit stop and lost its position: clear the "
                "obstruction, reset the unit (R, or power-cycle it), then resume"
            )

    def _drain(self, seconds: float) -> None:
        """Read and drop what arrives until the line is quiet for one read slice (at most ``seconds``);
        a limit-hit report among it is raised, not dropped."""
        deadline = time.monotonic() + seconds
        dropped = bytearray()
        while time.monotonic() < deadline and (chunk := self._serial.read(max(1, self._serial.in_waiting))):
            dropped += chunk
            self._raise_limit_hit(bytes(dropped[-64:]))  # the tail: a report split across two reads is whole

    def _read_line(self, command: str, deadline: float, timeout_s: float) -> bytes:
        buffer = bytearray()
        while True:
            waiting = self._serial.in_waiting
            chunk = self._serial.read(max(1, min(waiting, MAX_LINE_BYTES)))
            if chunk:
                buffer += chunk
                while b"\n" in buffer:
                    line, _, rest = bytes(buffer).partition(b"\n")
                    buffer = bytearray(rest)
                    if line.strip():
                        return line
                if len(buffer) > MAX_LINE_BYTES:
                    raise self._garbage(command, bytes(buffer), "an endless line")
            if time.monotonic() >= deadline:
                if buffer.strip():
                    raise self._garbage(command, bytes(buffer), "an unfinished line")
                raise _Silent(
                    f"no answer from the pan-tilt unit on {self.port} to {command!r} within {timeout_s:g} s: check "
                    "the cable and the power, then resume"
                )

    def _garbage(self, command: str, data: bytes, what: str = "garbage") -> _Garbage:
        shown = _shown(data)
        return _Garbage(
            f"the pan-tilt unit answered {command!r} with {what} ({shown}): check the baud rate (baud={self.baud}), "
            f"the cable, and that nothing else uses {self.port}",
            shown,
        )

    def _parse(self, command: str, line: bytes) -> str:
        self._raise_limit_hit(line)
        answer = parse_answer(command, line)  # the echo, while it is still on (before ED), is dropped
        if answer is None:
            raise self._garbage(command, line)
        if not answer.done:
            raise _Refused(
                f"the pan-tilt unit refused {command!r}: '! {answer.text}': check the command, the unit's limits "
                "(PN/PX/TN/TX) and its mode", answer.text)
        return answer.text

    def _number(self, command: str) -> float:
        answer = self.command(command)
        number = first_number(answer)
        if number is None:
            raise self._garbage(command, answer.encode("ascii"), "no number")
        return number

    # ------------------------------------------------------------------ joints and steps
    def angle(self, axis: str, steps: float) -> float:
        """The joint angle (rad) of ``axis`` (``"pan"``/``"tilt"``) at ``steps``."""
        return self._direction[axis] * float(steps) * self.resolution_rad[axis]

    def steps(self, axis: str, angle_rad: float) -> int:
        """The nearest position (steps) of ``axis`` to the joint angle ``angle_rad``."""
        return int(round(self._direction[axis] * float(angle_rad) / self.resolution_rad[axis]))

    def _positions(self) -> dict:
        try:
            return {name: int(round(self._number(f"{axis}P"))) for name, axis in AXES.items()}
        except _Refused as exc:
            raise DriverOperationError(
                f"the pan-tilt unit refused a position query ('! {exc.unit_text}'): power-cycle it and reopen"
            ) from None

    def joints(self) -> np.ndarray:
        """The joint angles ``(pan, tilt)`` ``(2,)`` (rad) the unit reports now."""
        steps = self._positions()
        return np.array([self.angle("pan", steps["pan"]), self.angle("tilt", steps["tilt"])])

    def pan_tilt_pose(self, pan_rad: float, tilt_rad: float) -> np.ndarray:
        """The station ``gripper2base`` ``(4, 4)`` (m) of joint angles ``(pan, tilt)`` (rad)."""
        return self.kinematics.gripper2base(pan_rad, tilt_rad)

    def joints_of(self, gripper2base) -> np.ndarray:
        """Joint angles ``(2,)`` (rad) of a station ``(4, 4)`` on the manifold (see :meth:`check_station`)."""
        return self.kinematics.joints(check_transform(gripper2base, "station"))[0]

    def await_completion(self, timeout_s: float | None = None) -> np.ndarray:
        """Wait until both axes have arrived at their targets; return the joints ``(2,)`` (rad).

        Polls the positions rather than sending ``A``: a unit executing ``A`` takes no other
        command, so a halt sent meanwhile would wait behind it. ``timeout_s`` defaults to the time
        the remaining travel takes at the set speeds, doubled, plus ``reply_timeout_s``. Any error
        or Ctrl-C while waiting halts the unit first.
        """
        steps, target = self._positions(), self._target_steps or {}
        if timeout_s is None:
            remaining = max(abs(target.get(n, steps[n]) - steps[n]) / self.speed_steps_s[n] for n in AXES)
            timeout_s = 2.0 * remaining + self.reply_timeout_s
        deadline = time.monotonic() + timeout_s
        try:
            while any(abs(target.get(n, steps[n]) - steps[n]) > ARRIVED_STEPS for n in AXES):
                if time.monotonic() > deadline:
                    raise DriverTimeoutError(
                        f"the pan-tilt unit on {self.port} did not arrive within {timeout_s:g} s (at {steps}, going "
                        f"to {target}): check for an obstruction, a stalled axis or a speed set too low"
                    )
                time.sleep(AWAIT_POLL_S)
                steps = self._positions()
        except BaseException:
            self.stop()
            raise
        return np.array([self.angle("pan", steps["pan"]), self.angle("tilt", steps["tilt"])])

    # ------------------------------------------------------------------ hooks
    def _check_station(self, gripper2base: np.ndarray) -> str | None:
        reason = self.kinematics.station_problem(gripper2base)
        if reason:
            return reason
        joints = self.kinematics.joints(gripper2base)[0]
        for name, value in zip(AXES, joints):
            steps, (lo, hi) = self.steps(name, value), self.limits_steps[name]
            if not lo <= steps <= hi:
                return f"{name} {math.degrees(value):.1f} deg is {steps} steps, outside the unit's limits {lo}..{hi}"
        return None

    def _move(self, gripper2base: np.ndarray, speed_m_s: float, accel_m_s2: float) -> None:
        pan, tilt = self.kinematics.joints(gripper2base)[0]
        target = {"pan": self.steps("pan", pan), "tilt": self.steps("tilt", tilt)}
        for name, axis in AXES.items():
            try:
                self.command(f"{axis}P{target[name]}")
            except _Refused as exc:
                raise DriverOperationError(
                    f"the pan-tilt unit refused the move to pan {math.degrees(pan):.2f} deg, tilt "
                    f"{math.degrees(tilt):.2f} deg ({axis}P{target[name]}: '! {exc.unit_text}'): its limits are "
                    "tighter than it reported at open (user limits?): check PN/PX/TN/TX and re-plan within them"
                ) from None
            self._target_steps = {**(self._target_steps or {}), name: target[name]}

    def _read_pose(self) -> np.ndarray:
        pan, tilt = self.joints()
        return self.kinematics.gripper2base(pan, tilt)

    def _read_joints(self) -> np.ndarray:
        return self.joints()

    def _is_moving(self) -> bool:
        if self._target_steps is None:
            return False
        steps = self._positions()
        return any(abs(steps[name] - self._target_steps[name]) > ARRIVED_STEPS for name in AXES)

    def _stop(self) -> None:
        self.command("H")
        self._target_steps = self._positions()

    def _close(self) -> None:
        with self._lock:
            if self._serial is not None:
                try:
                    self._serial.close()
                finally:
                    self._serial = None
