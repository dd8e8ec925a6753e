"""Driver interfaces and their selection by URI.

Two small abstract classes, like python-can's ``BusABC``: the base class owns the shared policy and
calls a backend hook.

* :class:`Arm` moves the flange to a station and reads its pose. It caps speed and acceleration,
  waits for the pose to settle (stable over ``settle_reads`` reads, then ``settle_delay_s``), times
  out, checks stations before moving, and stops on any error. Hooks: ``_move``, ``_read_pose``,
  ``_stop``, optional ``_check_station``, ``_close``. A pan-tilt unit is an arm with two joints.
* :class:`Camera` gives its intrinsics and the latest frame captured after a given time. Hooks:
  ``_grab``, ``_intrinsics``, ``_close``.

Drivers are chosen by URI through a lazy registry of ``(module, class)`` names
(:data:`ARM_BACKENDS`, :data:`CAMERA_BACKENDS`), so no SDK is imported until its scheme is used:
``sim://``, ``ur://192.168.1.10?speed=0.1``, ``ptu:///dev/ttyUSB0?baud=9600``, ``oak://``,
``oak://<mxid>``, ``uvc://0``. Each backend class declares its options in ``OPTIONS``
(name -> type); an unknown option is an error, and a missing SDK is one line naming the extra.
"""

from __future__ import annotations

import importlib
import logging
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from urllib.parse import parse_qsl, urlsplit

import numpy as np

from hecal.cell.limits import Limits
from hecal.errors import (
    BadInputError,
    DriverNotAvailableError,
    DriverOperationError,
    DriverTimeoutError,
    StationUnreachableError,
)
from hecal.geometry.se3 import check_transform, transform_distance

log = logging.getLogger("hecal.acquisition.devices")

#: scheme -> (module, class) of arm backends.
ARM_BACKENDS = {
    "sim": ("hecal.fakes.cell", "SimulatedArm"),
    "ur": ("hecal.drivers.ur", "URArm"),
    "ptu": ("hecal.drivers.ptu", "PanTiltArm"),
}
#: scheme -> (module, class) of camera backends.
CAMERA_BACKENDS = {
    "sim": ("hecal.fakes.cell", "SimulatedCamera"),
    "oak": ("hecal.drivers.oak", "OakCamera"),
    "uvc": ("hecal.drivers.uvc", "UVCCamera"),
}
#: module -> the pip extra that provides its SDK.
EXTRAS = {"hecal.drivers.ur": "ur", "hecal.drivers.oak": "oak", "hecal.drivers.ptu": "ptu"}


class Clock:
    """Wall-clock time; simulated drivers substitute one whose ``sleep`` advances simulated time."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(max(seconds, 0.0))


class Arm(ABC):
    """A robot arm that moves its flange to stations (``gripper2base``, 4x4, metres).

    Args:
        speed_m_s, accel_m_s2: the speed and acceleration used for moves (capped by ``limits``).
        settle_reads: consecutive pose reads that must agree within ``settle_tolerance_m`` /
            ``settle_tolerance_rad`` before a pose counts as settled; then ``settle_delay_s``.
        timeout_s: longest wait for a move to finish and settle.
    """

    #: URI options this backend accepts: name -> type.
    OPTIONS: dict = {}
    #: The plan index of the station being visited (set by acquisition), for drivers' messages.
    station_index: int | None = None

    def __init__(self, *, speed_m_s: float = 0.1, accel_m_s2: float = 0.3, limits: Limits = Limits(),
                 settle_reads: int = 3, settle_tolerance_m: float = 5e-5, settle_tolerance_rad: float = 1e-4,
                 settle_delay_s: float = 0.2, settle_poll_s: float = 0.05, timeout_s: float = 60.0,
                 clock: Clock | None = None):
        limits.check(speed_m_s, accel_m_s2)
        self.limits = limits
        self.speed_m_s, self.accel_m_s2 = float(speed_m_s), float(accel_m_s2)
        self.settle_reads, self.settle_delay_s, self.settle_poll_s = settle_reads, settle_delay_s, settle_poll_s
        self.settle_tolerance_m, self.settle_tolerance_rad = settle_tolerance_m, settle_tolerance_rad
        self.timeout_s = timeout_s
        self.clock = clock or Clock()
        self._closed = False

    # -------------------------------------------------------------- policy
    def check_station(self, gripper2base) -> str | None:
        """Why the flange cannot go to ``gripper2base`` (reach, limits, workspace), or None."""
        return self._check_station(check_transform(gripper2base, "station"))

    def check_plan(self, stations) -> list[str]:
        """One line per station that cannot be reached; empty when the whole plan is valid."""
        problems = []
        for k, station in enumerate(stations):
            reason = self.check_station(station)
            if reason:
                problems.append(f"station {k}: {reason}")
        return problems

    def move_to(self, gripper2base) -> np.ndarray:
        """Move the flange to ``gripper2base``, wait until settled, and return the settled pose.

        Any error stops the arm first, then propagates.
        """
        target = check_transform(gripper2base, "station")
        reason = self._check_station(target)
        if reason:
            raise StationUnreachableError(f"station not reachable: {reason}")
        try:
            self._move(target, self.speed_m_s, self.accel_m_s2)
            return self.wait_settled()
        except BaseException:
            self.stop()
            raise

    def wait_settled(self) -> np.ndarray:
        """Read the pose until ``settle_reads`` reads agree, then wait ``settle_delay_s``; return it."""
        start = self.clock.now()
        recent = []
        while True:
            pose = self.read_pose()
            recent = (recent + [pose])[-self.settle_reads:]
            if len(recent) == self.settle_reads and not self._is_moving():
                rot, trans = transform_distance(np.stack(recent), recent[-1][None])
                if rot.max() <= self.settle_tolerance_rad and trans.max() <= self.settle_tolerance_m:
                    self.clock.sleep(self.settle_delay_s)
                    return self.read_pose()
            if self.clock.now() - start > self.timeout_s:
                raise DriverTimeoutError(
                    f"the arm did not settle within {self.timeout_s:g} s: check for oscillation or a stuck move"
                )
            self.clock.sleep(self.settle_poll_s)

    def read_pose(self) -> np.ndarray:
        """The flange pose ``gripper2base`` (4x4, m) as the controller reports it now."""
        pose = self._read_pose()
        try:
            return check_transform(pose, "flange pose reported by the arm")
        except BadInputError as exc:
            raise DriverOperationError(f"{exc}: the controller reported garbage") from None

    def stop(self) -> None:
        """Stop any motion now (never raises: it is called on the way out of errors)."""
        try:
            self._stop()
        except Exception as exc:  # noqa: BLE001 - stopping must not mask the original error
            log.error("stopping the arm failed: %s", exc)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.stop()
        self.close()

    # -------------------------------------------------------------- hooks
    @abstractmethod
    def _move(self, gripper2base: np.ndarray, speed_m_s: float, accel_m_s2: float) -> None:
        """Start (or perform) the move; returning before the arm arrives is fine."""

    @abstractmethod
    def _read_pose(self) -> np.ndarray:
        """The current flange pose, 4x4."""

    @abstractmethod
    def _stop(self) -> None:
        """Stop motion."""

    def _is_moving(self) -> bool:
        return False

    def _check_station(self, gripper2base: np.ndarray) -> str | None:
        return None

    def _close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        return None


@dataclass
class Frame:
    """One camera frame: ``image`` ``(H, W)`` grey or ``(H, W, 3)`` BGR uint8, ``timestamp_s``
    on the driver's clock (device time where the device gives it)."""

    image: np.ndarray
    timestamp_s: float


class Camera(ABC):
    """A camera that gives its intrinsics and the latest frame after a given time."""

    OPTIONS: dict = {}

    def __init__(self, *, timeout_s: float = 5.0, clock: Clock | None = None):
        self.timeout_s = timeout_s
        self.clock = clock or Clock()
        self._closed = False

    def intrinsics(self):
        """:class:`hecal.vision.intrinsics.CameraIntrinsics` at the streamed resolution."""
        return self._intrinsics()

    def grab(self, after_s: float | None = None) -> Frame:
        """The latest frame captured at or after ``after_s`` (driver clock), not a stale queued one."""
        start = self.clock.now()
        while True:
            frame = self._grab()
            if frame is not None and (after_s is None or frame.timestamp_s >= after_s):
                return frame
            if self.clock.now() - start > self.timeout_s:
                raise DriverTimeoutError(
                    f"no camera frame after t = {after_s} within {self.timeout_s:g} s: is the camera streaming?"
                )
            self.clock.sleep(0.005)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()

    @abstractmethod
    def _grab(self) -> Frame | None:
        """The newest frame, or None if none is ready yet."""

    @abstractmethod
    def _intrinsics(self):
        """The camera's intrinsics."""

    def _close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        return None


# ---------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class DriverURI:
    """A parsed driver URI: ``scheme://location?option=value&...``."""

    scheme: str
    location: str
    options: dict
    text: str


def parse_uri(text: str) -> DriverURI:
    """Split ``scheme://location?options``; ``location`` keeps host or path as written."""
    if not isinstance(text, str) or "://" not in text:
        raise BadInputError(f"driver URI {text!r} needs a scheme, like sim://, ur://HOST, oak://, ptu:///dev/ttyUSB0")
    parts = urlsplit(text)
    location = parts.netloc + parts.path
    try:
        options = dict(parse_qsl(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query)))
    except ValueError:
        raise BadInputError(f"driver URI {text!r}: options must be key=value pairs joined by &") from None
    return DriverURI(parts.scheme.lower(), location, options, text)


def _typed_options(uri: DriverURI, cls) -> dict:
    allowed = getattr(cls, "OPTIONS", {})
    unknown = sorted(set(uri.options) - set(allowed))
    if unknown:
        known = ", ".join(sorted(allowed)) or "none"
        raise BadInputError(f"{uri.text}: unknown option(s) {', '.join(unknown)} for {uri.scheme}:// (known: {known})")
    out = {}
    for name, value in uri.options.items():
        kind = allowed[name]
        try:
            if kind is bool:
                if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError
                out[name] = value.lower() in ("1", "true", "yes")
            else:
                out[name] = kind(value)
        except ValueError:
            raise BadInputError(f"{uri.text}: option {name}={value!r} is not a valid {kind.__name__}") from None
    return out


def _backend_class(uri: DriverURI, backends: dict, kind: str):
    if uri.scheme not in backends:
        raise DriverNotAvailableError(
            f"no {kind} driver for {uri.scheme}:// (known: {', '.join(s + '://' for s in sorted(backends))})"
        )
    module_name, class_name = backends[uri.scheme]
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        if exc.name == module_name:
            raise DriverNotAvailableError(
                f"the {uri.scheme}:// {kind} driver is not part of this hecal yet: use sim:// (dry-run), or solve "
                "recorded stations with hecal solve"
            ) from None
        extra = EXTRAS.get(module_name)
        hint = f": pip install 'hecal[{extra}]'" if extra else ""
        raise DriverNotAvailableError(f"the {uri.scheme}:// {kind} driver needs {exc.name or exc}{hint}") from None
    return getattr(module, class_name)


def open_arm(uri: str, **overrides) -> Arm:
    """The arm for ``uri`` (``sim://``, ``ur://HOST?speed=0.1``, ``ptu:///dev/ttyUSB0``)."""
    parsed = parse_uri(uri)
    cls = _backend_class(parsed, ARM_BACKENDS, "arm")
    return cls.from_uri(parsed, **_typed_options(parsed, cls), **overrides)


def open_camera(uri: str, **overrides) -> Camera:
    """The camera for ``uri`` (``sim://``, ``oak://``, ``oak://MXID?socket=CAM_A``, ``uvc://0``)."""
    parsed = parse_uri(uri)
    cls = _backend_class(parsed, CAMERA_BACKENDS, "camera")
    return cls.from_uri(parsed, **_typed_options(parsed, cls), **overrides)
