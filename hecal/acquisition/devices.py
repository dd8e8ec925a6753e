"""Driver interfaces and their selection by URI.

Two small abstract classes, like python-can's ``BusABC``: the base class owns the shared policy and
calls a backend hook.

* :class:`Arm` moves the flange to a station and reads its pose. It caps speed and acceleration,
  waits for the pose to settle (stable over ``settle_reads`` reads, then ``settle_delay_s``), times
  out, checks stations before moving, and stops on any error. Hooks: ``_move``, ``_read_pose``,
  ``_stop``, optional ``_check_station``, ``_close``. A pan-tilt unit is an arm with two joints.
* :class:`Camera` gives its intrinsics and the latest frame captured after a given time. Hooks:
  ``_grab``, ``_intrinsics``, ``_close``.

Both declare what the registry needs from a backend (:class:`Backend`): its URI options
(``OPTIONS``, and ``OPTION_ALIASES`` for the old names of renamed ones), ``from_uri`` (open the
device a URI names) and ``discover`` (what it can see on this machine, for ``hecal devices``).

Drivers are chosen by URI through a lazy registry of ``(module, class)`` names
(:data:`ARM_BACKENDS`, :data:`CAMERA_BACKENDS`), so no SDK is imported until its scheme is used:
``sim://``, ``ur://192.168.1.10?speed_m_s=0.1``, ``ptu:///dev/ttyUSB0?baud=9600``, ``oak://``,
``oak://<mxid>``, ``uvc://0``. Each backend class declares its options in ``OPTIONS``
(name -> type); an unknown option is an error, and a missing SDK is one line naming the extra.

Other packages add schemes through the ``hecal.drivers`` entry points (:data:`ENTRY_POINT_GROUP`,
like python-can's ``can.interface``): the entry point's name is the scheme, its value the backend
class, ``module:Class``. The name may end in ``.arm`` or ``.camera`` (``toy.camera``), so one
package can give a scheme both an arm and a camera under distinct keys; without it the class says
which it is. They are read the first time a scheme that is not built in is looked up, and a plugin
module is imported only when its scheme is opened (or discovered). A plugin cannot replace a
built-in scheme: its entry point is ignored with a :class:`RuntimeWarning`, and the built-in driver
is used, so an installed package can never silently take over ``ur://``.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
import re
import shlex
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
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

#: scheme -> (module, class) of the arm backends built into hecal.
ARM_BACKENDS = {
    "sim": ("hecal.fakes.cell", "SimulatedArm"),
    "ur": ("hecal.drivers.ur", "URArm"),
    "ptu": ("hecal.drivers.ptu", "PanTiltArm"),
}
#: scheme -> (module, class) of the camera backends built into hecal.
CAMERA_BACKENDS = {
    "sim": ("hecal.fakes.cell", "SimulatedCamera"),
    "oak": ("hecal.drivers.oak", "OakCamera"),
    "uvc": ("hecal.drivers.uvc", "UVCCamera"),
}
#: module -> the pip extra that provides its SDK.
EXTRAS = {"hecal.drivers.ur": "ur", "hecal.drivers.oak": "oak", "hecal.drivers.ptu": "ptu"}


def install_command(extra: str, clone: Path | None | bool = True) -> str:
    """The pip command that adds the ``extra`` (``ur``, ``oak``, ``ptu``) to hecal as this hecal was
    installed: ``pip install -e '.[ur]'`` when it runs from a clone (:func:`source_clone`; the clone's
    path when that is not the current folder), else ``pip install 'hecal[ur]'`` (a wheel's install).
    ``clone``: the clone to name instead of this hecal's (None: a wheel's)."""
    clone = source_clone() if clone is True else clone
    if clone is None:
        return f"pip install 'hecal[{extra}]'"
    where = "." if Path(clone).resolve() == Path.cwd().resolve() else str(clone)
    return f"pip install -e {shlex.quote(f'{where}[{extra}]')}"


def source_clone(package_dir: Path | None = None) -> Path | None:
    """The clone this hecal runs from (an editable install, or a source tree on the path): the folder
    above the ``hecal`` package (``package_dir``, default this one) when it holds hecal's
    ``pyproject.toml``; None when the package sits among installed ones (a wheel, in site-packages)."""
    root = (package_dir or Path(__file__).resolve().parents[1]).parent
    pyproject = root / "pyproject.toml"
    try:
        return root if 'name = "hecal"' in pyproject.read_text(encoding="utf-8") else None
    except OSError:
        return None


#: The entry-point group through which other packages add URI schemes (name: scheme, value: module:Class).
ENTRY_POINT_GROUP = "hecal.drivers"

#: :attr:`DiscoveredDevice.status` values with a meaning of their own (devices may report others).
PRESENT, READY, NOT_READY, NONE_FOUND, NOT_CHECKED = "present", "ready", "not ready", "none found", "not checked"


@dataclass(frozen=True)
class DiscoveredDevice:
    """One device a backend's :meth:`Backend.discover` sees (or a note that it found none).

    Attributes:
        scheme: the backend's URI scheme (``"oak"``).
        uri: the URI that opens it (``"oak://14442C10D13EABCE00"``); what the user must fill in is in
            capitals (``"uvc://0?intrinsics=FILE"``); ``"-"`` for a note that is not a device.
        description: what it is, or (for a note, or a device that is not ready) what to do.
        status: :data:`PRESENT`, :data:`READY`, :data:`NOT_READY` (there, but it cannot be used now),
            the device's own state (``"unbooted"``), or, for a note, :data:`NONE_FOUND` /
            :data:`NOT_CHECKED`.
        kind: what the device is, for listings; defaults to the scheme (``"serial"`` for a port that
            may hold a pan-tilt unit).
    """

    scheme: str
    uri: str
    description: str = ""
    status: str = PRESENT
    kind: str = ""

    def __post_init__(self):
        if not self.kind:
            object.__setattr__(self, "kind", self.scheme)


class Backend:
    """What the registry needs from every backend class; :class:`Arm` and :class:`Camera` declare it.

    Attributes:
        OPTIONS: the URI options the backend accepts: name -> type (``float``, ``int``, ``str``,
            ``bool``). Names carry their unit (``speed_m_s``, ``timeout_s``, ``frequency_hz``,
            ``width_px``); an option not listed here is refused with the list of these.
        OPTION_ALIASES: old option name -> its name in ``OPTIONS``, for options that were renamed:
            a URI written with the old name still opens the same device (giving both is an error).
    """

    OPTIONS: dict = {}
    OPTION_ALIASES: dict = {}
    #: The cell model (a :class:`hecal.cell.world.World`) a simulated device runs, whose truth a
    #: dry-run is checked against and whose target and geometry its defaults come from. None for
    #: real hardware: nothing above the drivers asks whether a device is simulated in any other way.
    world = None
    #: The URI options that say *which* device a URI opens (a simulated cell's seed, a camera's
    #: socket or recording), as against how it is driven (speed, timeouts): with the scheme and
    #: the location they are the device's identity (:func:`same_device`), which a session's
    #: resume must match.
    IDENTITY_OPTIONS: tuple = ()

    @classmethod
    def from_uri(cls, uri: DriverURI, **overrides):
        """Open the device ``uri`` names: what :func:`open_arm` and :func:`open_camera` call.

        The registry has checked ``uri.options`` against :attr:`OPTIONS` (old names replaced as
        :attr:`OPTION_ALIASES` says) and typed them; they arrive as keywords named as in
        ``OPTIONS``, followed by the keywords the caller gave ``open_arm`` / ``open_camera``
        (constructor keywords such as ``clock`` or ``settle_poll_s``).

        A backend that overrides this must:

        * take the device's address from ``uri.location`` (host, port, path or id, as written), and
          refuse a missing or malformed one with a :class:`~hecal.errors.BadInputError` that names
          ``uri.text`` and shows a valid form;
        * turn the options into its constructor's arguments and pass the other keywords on unchanged;
        * return a device that is open and ready (connected, set up, its first answer checked), or
          raise one line: ``BadInputError`` for a value it refuses, before touching the device;
          :class:`~hecal.errors.DriverInitError` when the device cannot be reached or set up, after
          releasing whatever it opened; :class:`~hecal.errors.DriverNotAvailableError` naming the pip
          extra when an SDK is missing;
        * never wait without a deadline.

        The default suits a backend without an address whose options are its constructor's
        keywords: it refuses a location and returns ``cls(**overrides)``.
        """
        if uri.location not in ("", "/"):
            raise BadInputError(f"{uri.text}: {uri.scheme}:// takes no host or path (got {uri.location!r})")
        return cls(**overrides)

    @classmethod
    def discover(cls, *, locations: Sequence[str] = (), timeout_s: float = 2.0) -> list[DiscoveredDevice]:
        """What this backend can see on this machine now, one :class:`DiscoveredDevice` per device,
        each with the URI that opens it. ``hecal devices`` lists what every registered backend finds.

        Args:
            locations: addresses the user named for this scheme (``hecal devices --ur HOST``), for
                devices that cannot be found by looking (a controller on the network). A backend
                that scans may ignore them.
            timeout_s: the longest wait for any one check (s).

        An override must look without touching: enumerate, or probe with ``timeout_s`` on every
        step; never open, move or reconfigure a device. A device that is there but cannot be used
        now is an entry with status :data:`NOT_READY` whose description says what to do. When the
        backend looked and found nothing, it returns one note (``uri="-"``, status
        :data:`NONE_FOUND`, the description saying what to check), so a listing can tell "looked,
        nothing there" from "does not look". It raises only ``BadInputError``, for bad arguments.

        The default returns ``[]``: the backend does not look (the simulated devices).
        """
        return []

    _closed = False

    def close(self) -> None:
        """Release the device (once; later calls do nothing)."""
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self):
        return self

    def _close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        return None


class Clock:
    """Wall-clock time; simulated drivers substitute one whose ``sleep`` advances simulated time."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(max(seconds, 0.0))


class Arm(Backend, ABC):
    """A robot arm that moves its flange to stations (``gripper2base``, 4x4, metres).

    Args:
        speed_m_s, accel_m_s2: the speed and acceleration used for moves (capped by ``limits``).
        settle_reads: consecutive pose reads that must agree within ``settle_tolerance_m`` /
            ``settle_tolerance_rad`` before a pose counts as settled; then ``settle_delay_s``.
        timeout_s: longest wait for a move to finish and settle.
    """

    #: The plan index of the station being visited (set by acquisition), for drivers' messages.
    station_index: int | None = None
    #: The UR model driven (a key of :data:`hecal.cell.ur_kinematics.ARM_MODELS`) when the driver
    #: knows it: a plan made for this cell keeps its stations within that model's joint solutions.
    #: None: the planner does not know the arm, and the arm's own check decides.
    arm_model: str | None = None
    #: A pan-tilt unit's kinematics (:class:`hecal.cell.pantilt.PanTiltKinematics`, joint limits
    #: included) when the arm is one: its stations lie on a two-joint manifold. None for an arm.
    pan_tilt = None
    #: Whether the driver can put the arm in teach mode (freedrive: moved by hand), :meth:`set_teach_mode`.
    can_teach = False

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

    def read_joints(self) -> np.ndarray | None:
        """The joint angles (rad) the controller reports with the latest flange pose: ``(6,)`` for a
        UR arm, ``(pan, tilt)`` ``(2,)`` for a pan-tilt unit; None when the driver cannot read joints."""
        joints = self._read_joints()
        if joints is None:
            return None
        joints = np.asarray(joints, dtype=float).reshape(-1)
        if joints.size == 0 or not np.all(np.isfinite(joints)):
            raise DriverOperationError(f"joint angles reported by the arm are {joints.tolist()}: the controller "
                                       "reported garbage")
        return joints

    def set_teach_mode(self, on: bool) -> None:
        """Let the arm be moved by hand (teach mode, freedrive) or hold it again; hecal commands no
        motion either way. Raises :class:`DriverOperationError` when the driver cannot (:attr:`can_teach`)."""
        if not self.can_teach:
            raise DriverOperationError("this arm's driver has no teach mode: move the arm from its pendant")
        self._set_teach_mode(bool(on))

    def stop(self) -> None:
        """Stop any motion now (never raises: it is called on the way out of errors)."""
        try:
            self._stop()
        except Exception as exc:  # noqa: BLE001 - stopping must not mask the original error
            log.error("stopping the arm failed: %s", exc)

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

    def _read_joints(self):
        """The joint angles (rad) now, or None: this driver cannot read them."""
        return None

    def _set_teach_mode(self, on: bool) -> None:
        """Enter (``on``) or leave teach mode; only drivers with :attr:`can_teach` are asked."""
        raise DriverOperationError("this arm's driver has no teach mode")

    def _check_station(self, gripper2base: np.ndarray) -> str | None:
        return None


@dataclass
class Frame:
    """One camera frame: ``image`` ``(H, W)`` grey or ``(H, W, 3)`` BGR uint8, ``timestamp_s``
    on the driver's clock (device time where the device gives it)."""

    image: np.ndarray
    timestamp_s: float


class Camera(Backend, ABC):
    """A camera that gives its intrinsics and the latest frame after a given time."""

    #: What the camera could not guarantee (a focus or an exposure it cannot lock), one sentence each:
    #: the session records them and the result repeats them.
    warnings: tuple = ()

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

    def __exit__(self, exc_type, exc, tb):
        self.close()

    @abstractmethod
    def _grab(self) -> Frame | None:
        """The newest frame, or None if none is ready yet."""

    @abstractmethod
    def _intrinsics(self):
        """The camera's intrinsics."""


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
    """``uri.options`` checked against ``cls.OPTIONS``, old names replaced, values typed."""
    allowed = getattr(cls, "OPTIONS", {})
    aliases = getattr(cls, "OPTION_ALIASES", {})
    written_as: dict[str, str] = {}
    unknown = []
    for written in uri.options:
        name = written if written in allowed else aliases.get(written, written)
        if name not in allowed:
            unknown.append(written)
        elif name in written_as:
            raise BadInputError(f"{uri.text}: {written_as[name]} and {written} are the same option ({name}, "
                                f"{written if written != name else written_as[name]} is its old name): give it once")
        else:
            written_as[name] = written
    if unknown:
        known = ", ".join(sorted(allowed)) or "none"
        raise BadInputError(
            f"{uri.text}: unknown option(s) {', '.join(sorted(unknown))} for {uri.scheme}:// (known: {known})"
        )
    out = {}
    for name, written in written_as.items():
        kind, value = allowed[name], uri.options[written]
        try:
            if kind is bool:
                if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError
                out[name] = value.lower() in ("1", "true", "yes")
            else:
                out[name] = kind(value)
        except ValueError:
            old = f" ({written}= is its old name)" if written != name else ""
            raise BadInputError(f"{uri.text}: option {name}={value!r} is not a valid {kind.__name__}{old}") from None
    return out


# ---------------------------------------------------------------------------------------- plugins
_KINDS = ("arm", "camera")
_SCHEME = re.compile(r"^[a-z][a-z0-9+-]*$")


@dataclass(frozen=True)
class _Candidate:
    """A backend that may serve a scheme: built in, or a ``hecal.drivers`` entry point."""

    scheme: str
    module: str
    attr: str
    origin: str | None  # who registered it; None: built in
    kind: str | None  # "arm" or "camera"; None: a plugin whose class says


_plugins_read: list[_Candidate] | None = None


def _plugins() -> list[_Candidate]:
    """The backends other installed packages add (read once per process; see :func:`reset_plugins`)."""
    global _plugins_read
    if _plugins_read is not None:
        return _plugins_read
    plugins = []
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(entry, "dist", None)
        origin = f"the package {dist.name}" if dist is not None else "an installed package"
        name, kind = entry.name.strip().lower(), None
        for suffix in _KINDS:
            if name.endswith("." + suffix):
                name, kind = name[: -len(suffix) - 1], suffix
        if not _SCHEME.match(name) or ":" not in entry.value:
            warnings.warn(f"hecal: {origin} has a {ENTRY_POINT_GROUP} entry point {entry.name} = {entry.value}: the "
                          "name must be a URI scheme (optionally SCHEME.arm / SCHEME.camera) and the value "
                          "module:Class: ignored", RuntimeWarning, stacklevel=3)
            continue
        if name in ARM_BACKENDS or name in CAMERA_BACKENDS:
            warnings.warn(f"hecal: {origin} registers {name}:// ({entry.value}) as a {ENTRY_POINT_GROUP} entry point, "
                          f"but {name}:// is built into hecal: ignored, the built-in driver is used (give the "
                          "plugin another scheme)", RuntimeWarning, stacklevel=3)
            continue
        plugins.append(_Candidate(name, entry.module, entry.attr, origin, kind))
    _plugins_read = plugins
    return plugins


def reset_plugins() -> None:
    """Forget the entry points read, so the next lookup reads them again (after a package was
    installed or removed in this process; tests)."""
    global _plugins_read
    _plugins_read = None


# ---------------------------------------------------------------------------------------- lookup
def _candidates(kind: str, scheme: str | None = None) -> list[_Candidate]:
    """The backends that may serve ``kind`` (for ``scheme``, or all): built in, then plugins."""
    builtins = ARM_BACKENDS if kind == "arm" else CAMERA_BACKENDS
    found = [_Candidate(s, module, attr, None, kind) for s, (module, attr) in builtins.items()
             if scheme is None or s == scheme]
    if scheme is None or scheme not in ARM_BACKENDS and scheme not in CAMERA_BACKENDS:
        found += [p for p in _plugins() if p.kind in (None, kind) and (scheme is None or p.scheme == scheme)]
    return found


def _load(candidate: _Candidate, kind: str):
    """The backend class of ``candidate``, or None if it is a plugin class of the other kind."""
    scheme, module_name = candidate.scheme, candidate.module
    by = f" (registered by {candidate.origin})" if candidate.origin else ""
    try:
        module = importlib.import_module(module_name)
        cls = getattr(module, candidate.attr)  # a package may import the class on first use
    except ImportError as exc:
        if exc.name == module_name:
            if candidate.origin is None:
                raise DriverNotAvailableError(
                    f"the {scheme}:// {kind} driver is not part of this hecal yet: use sim:// (dry-run), or solve "
                    "recorded stations with hecal solve"
                ) from None
            raise DriverNotAvailableError(f"the {scheme}:// {kind} driver{by} cannot be imported: there is no module "
                                          f"{module_name}: reinstall that package") from None
        extra = EXTRAS.get(module_name) if candidate.origin is None else None
        hint = f": {install_command(extra)}" if extra else by
        raise DriverNotAvailableError(f"the {scheme}:// {kind} driver needs {exc.name or exc}{hint}") from None
    except AttributeError:
        raise DriverNotAvailableError(f"the {scheme}:// {kind} driver{by}: {module_name} has no {candidate.attr}: "
                                      "reinstall that package") from None
    base = Arm if kind == "arm" else Camera
    if isinstance(cls, type) and issubclass(cls, base):
        return cls
    if candidate.kind is None and isinstance(cls, type) and issubclass(cls, Arm if kind == "camera" else Camera):
        return None  # a plugin's backend of the other kind under this scheme
    raise DriverNotAvailableError(f"the {scheme}:// {kind} driver{by}: {module_name}:{candidate.attr} is not a "
                                  f"subclass of hecal's {base.__name__}: fix or uninstall that package")


def _backend_class(uri: DriverURI, kind: str):
    found = [(c, cls) for c in _candidates(kind, uri.scheme) if (cls := _load(c, kind)) is not None]
    if not found:
        known = sorted({c.scheme for c in _candidates(kind)})
        raise DriverNotAvailableError(
            f"no {kind} driver for {uri.scheme}:// (known: {', '.join(s + '://' for s in known)})"
        )
    if len(found) > 1:
        origins = ", ".join(sorted(c.origin or "hecal" for c, _ in found))
        raise DriverNotAvailableError(f"{uri.scheme}:// has {len(found)} {kind} drivers, from {origins}: uninstall all "
                                      "but one of those packages")
    return found[0][1]


def same_device(first: str, second: str, kind: str) -> bool:
    """Whether two URIs of a ``kind`` (``"arm"`` or ``"camera"``) name the same device: the same
    scheme, the same location (host names and serial numbers compared without case) and the same
    values of the backend's :attr:`Backend.IDENTITY_OPTIONS` (old names replaced, values typed);
    the other options say how it is driven. Nothing is opened; a driver is imported only when the
    schemes agree (a backend that cannot be loaded is compared by scheme and location alone)."""
    a, b = parse_uri(first), parse_uri(second)
    if (a.scheme, a.location.strip("/").lower()) != (b.scheme, b.location.strip("/").lower()):
        return False
    try:
        cls = _backend_class(a, kind)
    except DriverNotAvailableError:
        return True
    options = _typed_options(a, cls), _typed_options(b, cls)
    return all(options[0].get(name) == options[1].get(name) for name in cls.IDENTITY_OPTIONS)


def open_arm(uri: str, **overrides) -> Arm:
    """The arm for ``uri`` (``sim://``, ``ur://HOST?speed_m_s=0.1``, ``ptu:///dev/ttyUSB0``)."""
    parsed = parse_uri(uri)
    cls = _backend_class(parsed, "arm")
    return cls.from_uri(parsed, **_typed_options(parsed, cls), **overrides)


def open_camera(uri: str, **overrides) -> Camera:
    """The camera for ``uri`` (``sim://``, ``oak://``, ``oak://MXID?socket=CAM_A``, ``uvc://0``)."""
    parsed = parse_uri(uri)
    cls = _backend_class(parsed, "camera")
    return cls.from_uri(parsed, **_typed_options(parsed, cls), **overrides)


# ---------------------------------------------------------------------------------------- discovery
def discover_devices(locations: dict | None = None, timeout_s: float = 2.0) -> list[DiscoveredDevice]:
    """What every registered backend (built in, then the plugins') sees on this machine:
    :meth:`Backend.discover` of each, in scheme order, those given ``locations`` last.

    Args:
        locations: scheme -> addresses to check there (``{"ur": ["192.168.1.10"]}``).
        timeout_s: passed to each backend's ``discover``.

    A backend that cannot be loaded (its SDK is missing) is one note with status
    :data:`NOT_CHECKED` saying what to install; so is one whose ``discover`` fails.

    Raises:
        BadInputError: a bad ``timeout_s`` or location (from the backend), or locations for a
            scheme no backend serves.
    """
    locations = {scheme.lower(): list(where) for scheme, where in (locations or {}).items()}
    candidates = [(c, kind) for kind in ("camera", "arm") for c in _candidates(kind)]
    unknown = sorted(set(locations) - {c.scheme for c, _ in candidates})
    if unknown:
        raise BadInputError(f"no driver for {', '.join(s + '://' for s in unknown)}: cannot check "
                            f"{', '.join(w for s in unknown for w in locations[s])}")
    candidates.sort(key=lambda pair: (pair[0].scheme in locations, pair[0].scheme))
    found: list[DiscoveredDevice] = []
    done: set = set()
    for candidate, kind in candidates:
        if (candidate.module, candidate.attr) in done:
            continue
        try:
            cls = _load(candidate, kind)
        except DriverNotAvailableError as exc:
            done.add((candidate.module, candidate.attr))
            found.append(DiscoveredDevice(candidate.scheme, "-", str(exc), NOT_CHECKED))
            continue
        if cls is None:
            continue  # the other kind's pass discovers it
        done.add((candidate.module, candidate.attr))
        try:
            found += cls.discover(locations=locations.get(candidate.scheme, ()), timeout_s=timeout_s)
        except BadInputError:
            raise
        except Exception as exc:  # noqa: BLE001 - one backend's failure must not hide the others' devices
            text = " ".join(str(exc).split()) or type(exc).__name__
            found.append(DiscoveredDevice(candidate.scheme, "-", f"looking for {candidate.scheme}:// devices failed: "
                                          f"{text}", NOT_CHECKED))
    return found
