"""The one error tree of hecal.

Every error a user can cause or meet on a cell is a :class:`HecalError`. The CLI prints
``str(error)`` as one line and exits with the error's ``exit_code`` (1 in general, 2 bad input,
3 motions that cannot determine the answer, 4 the user declined; Ctrl-C exits 130); it never
shows a traceback for these.
Each message says what went wrong *and* what to do about it.
"""

from __future__ import annotations


def one_line(value) -> str:
    """``value`` (an exception or any text) on one line, runs of whitespace collapsed; an exception
    with no text gives its type's name, so a message never ends in an empty ``()``."""
    text = " ".join(str(value).split())
    if not text and isinstance(value, BaseException):
        return type(value).__name__
    return text


class HecalError(Exception):
    """Base of every error hecal raises on purpose."""

    exit_code = 1


class BadInputError(HecalError, ValueError):
    """Malformed or implausible input: a file, a pose, an argument."""

    exit_code = 2


class BadInputFileError(BadInputError):
    """A file that cannot be read or does not have the expected contents."""


class InconsistentPosesError(BadInputError):
    """Poses that no camera or robot noise explains together: a convention or units error (an
    inverted side, the other setup, millimetres). Bad input, not bad motions: more stations
    would not help, fixing the file or the flag does."""


class DegenerateMotionError(HecalError):
    """The robot motions cannot determine the hand-eye transform (Chen 1991, Sec. 5)."""

    exit_code = 3

    def __init__(self, message: str, analysis=None):
        super().__init__(message)
        self.analysis = analysis


class SolverError(HecalError):
    """A solver failed numerically on an otherwise valid station set."""


class TargetNotFoundError(HecalError):
    """The calibration target was not detected in a frame."""


class DriverNotAvailableError(HecalError):
    """A driver's SDK is not installed, or the URI names no known driver."""


class DriverInitError(HecalError):
    """A driver could not connect to or set up its device."""


class DriverOperationError(HecalError):
    """A device failed during an operation (protective stop, disconnect, bad reply)."""


class DriverTimeoutError(DriverOperationError, TimeoutError):
    """A device did not answer in time."""


class StationUnreachableError(DriverOperationError):
    """A station the arm refuses before moving (reach, safety limits, no joint solution): the arm
    did not move, so the run can skip the station and carry on."""


class SessionLockedError(HecalError):
    """Another hecal process is writing the session folder."""


class UserDeclinedError(HecalError):
    """The user answered no (or nothing) to a question that guards a motion: nothing moved."""

    exit_code = 4
