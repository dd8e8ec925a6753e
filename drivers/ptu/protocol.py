"""The pan-tilt unit's ASCII command set (FLIR / Directed Perception PTU-D46 class), both ends of it.

One module for the driver (:mod:`hecal.drivers.ptu.arm`, which sends commands and parses answers)
and the fake unit (:mod:`hecal.fakes.ptu`, which parses commands and sends answers), so the grammar
cannot drift apart. Pure text: no pyserial.

* **Commands** are letters and an optional signed whole number, ended by a delimiter (space, CR
  or LF), case-insensitive: ``PP1000 ``, ``PR ``. ``P``/``T`` name the pan and tilt axis;
  ``PP``/``TP`` query or set a position (steps), ``PR``/``TR`` the resolution (seconds of arc per
  step), ``PS``/``TS`` the speed (steps/s), ``PU``/``TU`` the upper speed, ``PN``/``PX``/``TN``/``TX``
  the position limits (E-series user limits: ``PNU``/``PXU``/``TNU``/``TXU``).
* **Answers** are one line ended by CR LF: ``*`` or ``* <value>`` when the unit is done (verbose
  feedback adds words: ``* Current Pan position is 500``), ``! <text>`` when it refuses
  (``! Maximum allowable Pan position is 3090``). With echo on, the command comes back first
  (``PP * Current Pan position is 500``).
* **Limit hits**: ``!P`` / ``!T`` (no space), sent unasked when an axis hits its limit stop and
  loses its position.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

#: Radians per second of arc (the unit's resolutions are in seconds of arc per step).
ARCSEC_RAD = math.pi / (180.0 * 3600.0)
#: Axis name -> the letter that starts its commands.
AXES = {"pan": "P", "tilt": "T"}
#: What the driver sends after a command; the unit accepts any of :data:`DELIMITER`.
COMMAND_END = b" "
DELIMITER = re.compile(rb"[ \r\n]")
#: What ends every answer line.
ANSWER_END = b"\r\n"
#: The longest answer line (bytes) a unit sends; more without a newline is line noise.
MAX_LINE_BYTES = 512
DONE, REFUSED = "*", "!"

#: One command, upper case: ``(letters, number or None)``.
COMMAND = re.compile(r"^([A-Z@]+)([-+]?\d+)?$")
#: A position command ``PP<steps>`` / ``TP<steps>``, upper case: ``(axis letter, steps)``.
POSITION_COMMAND = re.compile(r"^([PT])P([-+]?\d+)$")
#: A limit-hit report ``!P`` / ``!T`` (a refusal is ``! text``, with a space).
LIMIT_HIT = re.compile(rb"!([PTpt])(?![A-Za-z])")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")
#: The power-on reset's output: ``!T`` / ``!P`` as each axis finds its stops, ``*`` when it is done,
#: with no line end between (a limit-hit report ``!P`` ends its line).
RESET_OUTPUT = re.compile(rb"\A\s*(?:![PT])+(?:(\*)|!?\Z)")  # a mark may be half read


@dataclass(frozen=True)
class Answer:
    """One parsed answer line: ``done`` (``*``) or refused (``!``), and the text after the mark."""

    done: bool
    text: str


def encode_command(text: str) -> bytes:
    """The bytes that send command ``text`` (``"PP1000"``): ASCII and :data:`COMMAND_END`."""
    return str(text).strip().encode("ascii") + COMMAND_END


def parse_answer(command: str, line: bytes) -> Answer | None:
    """The answer to ``command`` in ``line`` (without its line end), the echo of the command
    dropped; None if it is no answer at all (line noise: not printable ASCII, or neither ``*`` nor ``!``)."""
    text = line.decode("ascii", errors="replace").strip()
    if any(not (32 <= ord(c) < 127) for c in text):
        return None
    if text.upper().startswith(command.upper()):  # echo still on
        text = text[len(command):].strip()
    if text.startswith(DONE):
        return Answer(True, text[1:].strip())
    if text.startswith(REFUSED):
        return Answer(False, text[1:].strip())
    return None


def first_number(text: str) -> float | None:
    """The first number in an answer's text (``"Current Pan position is -500"`` -> -500.0), or None."""
    match = _NUMBER.search(text)
    return None if match is None else float(match.group())


def limit_hit_axis(data: bytes) -> str | None:
    """``"pan"`` / ``"tilt"`` if ``data`` holds a limit-hit report, else None."""
    match = LIMIT_HIT.search(data)
    if match is None:
        return None
    return "pan" if match.group(1).upper() == b"P" else "tilt"


def reset_output(data: bytes) -> str | None:
    """``"homing"`` while ``data`` is the power-on reset's output so far, ``"done"`` once its ``*``
    came, None when it is not reset output (an answer, a limit-hit report, noise)."""
    match = RESET_OUTPUT.match(data)
    if match is None:
        return None
    return "homing" if match.group(1) is None else "done"


# ---------------------------------------------------------------------------------------- the unit's side
def done(value: str | None = None) -> str:
    """The answer of a command carried out: ``*``, or ``* <value>`` for a query."""
    return DONE if value is None else f"{DONE} {value}"


def refusal(text: str) -> str:
    """The answer of a command refused: ``! <text>``."""
    return f"{REFUSED} {text}"


def encode_answer(answer: str) -> bytes:
    """The bytes of one answer line."""
    return answer.encode("ascii") + ANSWER_END


def limit_hit(axis: str) -> bytes:
    """The unasked report of ``axis`` (``"pan"``/``"tilt"``) hitting its limit stop."""
    return REFUSED.encode() + AXES[axis].encode() + ANSWER_END
