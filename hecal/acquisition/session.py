"""Acquisition sessions: a folder that is complete after every station.

A session folder holds::

    session.yaml      what was run: schema_version, hecal_version, started_utc, then the caller's
                      metadata (driver URIs, setup, world or cell, plan, target spec, intrinsics,
                      noise, thresholds, ...); written once, atomically
    stations.jsonl    one JSON object per line per station, appended, flushed and fsync'ed as each
                      station ends (see :func:`station_record` for the fields)
    frames/           the frames as PNG (``station-0003.png``), each written to a temporary name,
                      fsync'ed and renamed into place
    .lock             the PID (and host) of the hecal writing the session, created with O_EXCL
    result.json       what ``hecal solve DIR`` found (:meth:`Session.write_result`), atomically

So a crash, a kill or a pulled cable loses at most the station in progress: the next
:meth:`Session.open` finds a torn last line (no newline, or not valid JSON), cuts it off (the cut
bytes are kept in ``stations.jsonl.torn``), and says so in :attr:`Session.repaired`;
``hecal handeye --resume --output DIR`` then redoes only the stations not in :meth:`Session.finished_indices`.

A station record's ``status`` is ``"ok"`` (robot pose and target pose measured) or ``"failed"``
with a ``reason``. A failure is ``final`` (target not found, unreachable, bad quality: redoing it
gives the same answer, so resume skips it) unless recorded with ``final=False`` (interrupted, a
driver error: resume redoes it). When a station has several records, the last one counts.

Transforms are ``(4, 4)`` row-major nested lists in metres; pose vectors are ``x, y, z`` (m),
``rx, ry, rz`` (rotation vector, rad). Non-finite numbers are written as ``null``. Problems with a
session folder are one-line :class:`~hecal.errors.BadInputFileError` messages that name the file
(and line) and say what to do.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shlex
import socket
import time
from datetime import UTC, datetime
from pathlib import Path, PurePath

import numpy as np
import yaml

import hecal
from hecal.calibration.posefiles import PosePairs
from hecal.errors import BadInputError, BadInputFileError, SessionLockedError
from hecal.fileio import jsonable as _jsonable
from hecal.fileio import parse_yaml, read_text_file
from hecal.geometry.se3 import check_transform, pose_vector_from_transform

log = logging.getLogger("hecal.acquisition.session")

#: The newest session layout this hecal reads and the one it writes.
SESSION_SCHEMA_VERSION = 1
SESSION_FILE = "session.yaml"
STATIONS_FILE = "stations.jsonl"
FRAMES_DIR = "frames"
LOCK_FILE = ".lock"
TORN_FILE = STATIONS_FILE + ".torn"
STATUSES = ("ok", "failed")
#: Keys of session.yaml that hecal writes itself; the caller's metadata may not use them.
HEADER_KEYS = ("schema_version", "hecal_version", "started_utc")
#: Keys of a station record, in the order they are written (extra keys follow).
RECORD_KEYS = (
    "index", "status", "reason", "final", "time_utc", "gripper2base", "gripper2base_pose_m_rad", "joints_rad",
    "frame", "detection", "target2cam", "quality", "timings_s",
)
#: Metadata that must be the same to resume a session (:meth:`Session.check_resumable`).
RESUME_KEYS = ("setup", "plan", "target")
#: A lock file still empty after this long was left by a crash between creating and writing it.
_EMPTY_LOCK_GRACE_S = 10.0
_TMP_PREFIX = ".tmp-"
_O_BINARY = getattr(os, "O_BINARY", 0)


def _same(a, b) -> bool:
    """Equal, numbers to 1e-9 (a plan read back from its own document differs in the last digits)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    numbers = all(isinstance(v, float | int) and not isinstance(v, bool) for v in (a, b))
    if numbers:
        return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))
    return a == b


def utc_now() -> str:
    """The current time as ISO 8601 UTC with milliseconds, e.g. ``2025-03-01T09:30:12.345Z``."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def is_session(directory) -> bool:
    """True if ``directory`` is a folder with a ``session.yaml`` (it may still be unreadable).

    Raises:
        BadInputFileError: the folder holds a session's ``stations.jsonl`` or ``frames/`` but its
            ``session.yaml`` is gone: one line naming the missing file, not a question for devices.
    """
    directory = Path(directory)
    if (directory / SESSION_FILE).is_file():
        return True
    evidence = [name + ("/" if name == FRAMES_DIR else "") for name in (STATIONS_FILE, FRAMES_DIR)
                if os.path.lexists(directory / name)]
    if evidence:
        raise BadInputFileError(
            f"{SESSION_FILE} is missing in {directory}, which holds a session's {' and '.join(evidence)}: it records "
            "the cell, setup, target and plan the stations were taken with and cannot be made again from them: put "
            "it back from a copy, or record a new session in another folder (-o NEW_DIR)"
        )
    return False


def free_session_folder(directory) -> Path:
    """``directory`` when a new session may start there (:meth:`Session.check_new`), else the first of
    ``DIRECTORY-2``, ``DIRECTORY-3``, ... that is free: a new folder, never one that holds anything."""
    directory = candidate = Path(directory)
    number = 1
    while not _is_free(candidate):
        number += 1
        candidate = directory.with_name(f"{directory.name}-{number}")
    return candidate


def _is_free(directory: Path) -> bool:
    try:
        Session.check_new(directory)
    except BadInputFileError:
        return False
    return True


# ------------------------------------------------------------------------------ JSON values


def jsonable(value):
    """``value`` as plain JSON types for a session (see :func:`hecal.fileio.jsonable`); anything
    that is not a number, string, list or dict is an error."""
    try:
        return _jsonable(value, strict=True)
    except BadInputError as exc:
        raise BadInputError(f"{exc} (in a session)") from None


def _dumps(value) -> str:
    return json.dumps(jsonable(value), allow_nan=False, separators=(",", ":"))


# ----------------------------------------------------------------------------- station records


def station_record(
    index: int,
    *,
    gripper2base=None,
    joints_rad=None,
    frame=None,
    detection=None,
    estimate=None,
    target2cam=None,
    quality: dict | None = None,
    reason: str | None = None,
    final: bool = True,
    timings_s: dict | None = None,
    time_utc: str | None = None,
    **extra,
) -> dict:
    """A station record for :meth:`Session.append_station`, built from numpy / hecal objects.

    Args:
        index: the station's index in the plan (0-based).
        gripper2base: ``(4, 4)`` flange pose in the robot base frame (m), as the robot reported it.
        joints_rad: the arm's joint angles (rad) read with that pose (:meth:`hecal.acquisition.devices.Arm.read_joints`:
            ``(6,)`` for a UR arm, ``(pan, tilt)`` for a pan-tilt unit), or None: the driver cannot read them.
        frame: the frame's path relative to the session folder (from :meth:`Session.save_frame`).
        detection: the :class:`hecal.vision.detect.Detection` in the frame (ids, image points, size).
        estimate: the :class:`hecal.vision.pose.PoseEstimate`: gives ``target2cam`` and ``quality``.
        target2cam / quality: ``(4, 4)`` (m) and a quality dict, when there is no ``estimate``.
        reason: why the station failed (its status is then ``"failed"``); None for a good station.
        final: a failure resume should not redo (target not found, unreachable, bad quality);
            ``False`` for an interruption or a driver error, which resume redoes.
        timings_s: seconds spent per phase: ``move``, ``settle``, ``grab``, ``detect``, ``write``.
        time_utc: when the station ended (default: now).
        extra: further JSON-able fields (a station name, ...).

    Returns:
        A JSON-ready dict with the keys :data:`RECORD_KEYS` then ``extra``.

    Raises:
        BadInputError: a good station without both poses, a bad transform, a clash with a key.
    """
    index = _check_index(index)
    failed = reason is not None
    if failed and (not isinstance(reason, str) or not reason.strip()):
        raise BadInputError(f"station {index}: the reason of a failed station must be a non-empty string")
    if estimate is not None:
        if target2cam is None:
            target2cam = estimate.target2cam
        if quality is None:
            quality = estimate.quality_dict()
    if not failed and (gripper2base is None or target2cam is None):
        missing = " and ".join(n for n, v in (("gripper2base", gripper2base), ("target2cam", target2cam)) if v is None)
        raise BadInputError(f"station {index} has no {missing}: record it with a reason as a failed station")
    clash = sorted(set(extra) & set(RECORD_KEYS))
    if clash:
        raise BadInputError(f"station {index}: {', '.join(clash)} are record fields, pass them by their own argument")
    g = None if gripper2base is None else _raw_transform(gripper2base, "gripper2base", index)
    joints = None if joints_rad is None else _joints(joints_rad, f"station {index}")
    c = None if target2cam is None else _raw_transform(target2cam, "target2cam", index)
    record = {
        "index": index,
        "status": "failed" if failed else "ok",
        "reason": reason,
        "final": bool(final) if failed else True,
        "time_utc": time_utc or utc_now(),
        "gripper2base": None if g is None else g.tolist(),
        "gripper2base_pose_m_rad": None if g is None else pose_vector_from_transform(g).tolist(),
        "joints_rad": joints,
        "frame": None if frame is None else PurePath(frame).as_posix(),
        "detection": None if detection is None else detection_dict(detection),
        "target2cam": None if c is None else c.tolist(),
        "quality": quality,
        "timings_s": dict(timings_s or {}),
        **extra,
    }
    return jsonable(record)


def _joints(joints_rad, where: str) -> list:
    """Joint angles (rad) as a list of finite numbers, or a one-line error naming ``where``."""
    try:
        joints = np.asarray(joints_rad, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        joints = np.array([np.nan])
    if joints.size == 0 or not np.all(np.isfinite(joints)):
        raise BadInputError(f"{where}: joints_rad must be a list of finite angles (rad), got {joints_rad!r}")
    return joints.tolist()


def _raw_transform(a2b, name: str, index: int) -> np.ndarray:
    """``a2b`` as given (the bits the robot or PnP produced), once it passes :func:`check_transform`."""
    check_transform(a2b, name, index)
    return np.array(a2b, dtype=float)


def detection_dict(detection) -> dict:
    """The JSON form of a :class:`hecal.vision.detect.Detection`: ids, image points (px), size, markers."""
    ids = np.asarray(detection.ids).reshape(-1)
    points = np.asarray(detection.image_points, dtype=float).reshape(-1, 2)
    if len(ids) != len(points):
        raise BadInputError(f"detection has {len(ids)} ids but {len(points)} image points")
    out = {"ids": ids.astype(int).tolist(), "image_points_px": points.tolist()}
    size = getattr(detection, "image_size", None)
    if size is not None:
        out["image_size_px"] = [int(size[0]), int(size[1])]
    out["markers"] = int(getattr(detection, "markers", 0))
    return out


def _check_index(index) -> int:
    if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)) or index < 0:
        raise BadInputError(f"station index {index!r} must be an integer >= 0")
    return int(index)


# ------------------------------------------------------------------------------------ files


def _fsync_dir(directory: Path) -> None:
    """Make a rename or a new file in ``directory`` durable (POSIX; a no-op on Windows)."""
    if os.name == "nt":
        return
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems cannot sync a folder; the file itself is synced
    finally:
        os.close(fd)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``path`` whole or not at all: temporary file, fsync, rename, fsync the folder."""
    tmp = path.with_name(f"{_TMP_PREFIX}{os.getpid()}-{path.name}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | _O_BINARY, 0o644)
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise BadInputFileError(
            f"{path}: cannot write it ({exc.strerror or exc}): check the disk and permissions"
        ) from None


def refuse_links(directory: Path) -> None:
    """Refuse a session folder that holds a symbolic link, in it or in ``frames/`` (``frames`` itself
    included): appending to ``stations.jsonl``, repairing it or writing a result would go through the
    link to a file outside the session, or to another of its files.

    Raises:
        BadInputFileError: one line naming the first link and the command that puts the file itself there.
    """
    directory = Path(directory)
    frames = directory / FRAMES_DIR
    try:
        entries = sorted(directory.iterdir())
        if frames.is_dir() and not frames.is_symlink():
            entries += sorted(frames.iterdir())
    except OSError as exc:
        raise BadInputFileError(f"{directory}: cannot list the session folder ({exc.strerror or exc})") from None
    for entry in entries:
        if not entry.is_symlink():
            continue
        target = Path(os.path.realpath(entry))
        link, to = shlex.quote(str(entry)), shlex.quote(str(target))
        if target.is_dir():
            fix = f"put the folder itself there (rm {link} && cp -r {to} {link})"
        elif target.is_file():
            fix = f"put the file itself there (cp --remove-destination {to} {link})"
        else:
            fix = f"it points to nothing: remove it (rm {link})"
        raise BadInputFileError(f"{entry} is a symbolic link (to {target}): a session folder holds its own files, "
                                f"never links; {fix} and retry")


def _ignorable(name: str) -> bool:
    """Entries a crashed create or write may leave behind: the lock and temporary files."""
    return name == LOCK_FILE or name.startswith(_TMP_PREFIX)


# ------------------------------------------------------------------------------------ locks


def _pid_alive(pid: int) -> bool | None:
    """True / False if process ``pid`` runs on this machine; None if this system cannot tell."""
    if os.name != "posix":
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # it exists, as another user
    except OSError:
        return None
    return True


def _read_lock(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    pid = data.get("pid") if isinstance(data, dict) else None
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return None
    return data


class _Lock:
    """``DIR/.lock``: created with O_EXCL, holds our PID and host; stale locks are taken over."""

    def __init__(self, directory: Path):
        self.path = directory / LOCK_FILE
        self.directory = directory
        self.warning: str | None = None
        self.held = False

    def acquire(self) -> None:
        me = {"pid": os.getpid(), "host": socket.gethostname(), "since_utc": utc_now()}
        data = (json.dumps(me) + "\n").encode("utf-8")
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _O_BINARY, 0o644)
            except FileExistsError:
                self._take_over_if_stale()
                continue
            except OSError as exc:
                raise BadInputFileError(
                    f"{self.path}: cannot create the lock ({exc.strerror or exc}): make the session folder writable "
                    f"to record into it; to solve it as it is, write the result elsewhere (hecal solve "
                    f"{shlex.quote(str(self.directory))} -o FILE)"
                ) from None
            try:
                _write_all(fd, data)
                os.fsync(fd)
            finally:
                os.close(fd)
            self.held = True
            return
        raise SessionLockedError(
            f"{self.directory}: another hecal keeps taking the session lock {self.path}: stop it, then retry"
        )

    def _take_over_if_stale(self) -> None:
        holder = _read_lock(self.path)
        remove = f"if no hecal is writing it, delete {self.path} and retry"
        if holder is None:
            try:
                age = time.time() - self.path.stat().st_mtime
            except FileNotFoundError:
                return  # released meanwhile: retry
            if age < _EMPTY_LOCK_GRACE_S:
                raise SessionLockedError(f"{self.directory} is being opened by another hecal right now ({self.path})")
            self.warning = f"{self.path} was empty or unreadable (left by a crash): took the session over"
        else:
            pid, host = holder["pid"], holder.get("host")
            where = f"PID {pid}" + (f" on {host}" if host else "")
            if host and host != socket.gethostname():
                raise SessionLockedError(f"{self.directory} is locked by hecal {where}: {remove}")
            alive = _pid_alive(pid)
            if alive is None:
                raise SessionLockedError(
                    f"{self.directory} is locked by hecal {where}, which this system cannot check: {remove}"
                )
            if alive:
                mine = " (this process)" if pid == os.getpid() else ""
                raise SessionLockedError(
                    f"{self.directory} is being written by hecal {where}{mine}: wait for it to finish or stop it; "
                    f"if that process is not hecal, delete {self.path}"
                )
            self.warning = f"{self.path}: hecal {where} is no longer running (stale lock): took the session over"
        log.warning(self.warning)
        self.path.unlink(missing_ok=True)

    def release(self) -> None:
        if not self.held:
            return
        self.held = False
        holder = _read_lock(self.path)
        if holder is not None and holder["pid"] == os.getpid():
            self.path.unlink(missing_ok=True)


# ---------------------------------------------------------------------------------- session


class Session:
    """One acquisition session folder (see the module docstring).

    Make one with :meth:`create`, or :meth:`open` an existing one (to resume or solve it). A
    writable session holds ``DIR/.lock`` until :meth:`close` (or the end of a ``with`` block).

    Attributes:
        directory: the session folder.
        metadata: the caller's metadata from session.yaml (without the header keys).
        schema_version, hecal_version, started_utc: the header of session.yaml.
        records: every station record in file order (a redone station appears more than once).
        repaired: None, or a sentence saying the last line was torn and cut off (warn with it).
        warnings: sentences for the user: a repair, a stale lock taken over.
        readonly: opened without the lock; nothing can be written.
    """

    def __init__(self, directory: Path, header: dict, metadata: dict, readonly: bool):
        self.directory = directory
        self.schema_version = header["schema_version"]
        self.hecal_version = header.get("hecal_version")
        self.started_utc = header.get("started_utc")
        self.metadata = metadata
        self.readonly = readonly
        self.records: list[dict] = []
        self.repaired: str | None = None
        self.warnings: list[str] = []
        self._line_of: dict[int, int] = {}  # id(record) -> its line in stations.jsonl
        self._line_count = 0
        self._lock: _Lock | None = None
        self._fd: int | None = None
        self._stations_missing = False

    # ------------------------------------------------------------------ construction
    @classmethod
    def create(cls, directory, metadata: dict, resume: bool = False, force: bool = False) -> Session:
        """Start a new session in ``directory`` (made if missing; an existing one must be empty).

        With ``resume=True`` an existing session there is opened instead (``--resume``), after
        :meth:`check_resumable` against ``metadata``; a folder that is not a session is refused,
        and so is one whose evidence is damaged (:meth:`damage`) unless ``force``: then its frames
        without a record are moved aside (:meth:`set_aside_unrecorded`) and the damage is in
        :attr:`warnings`.

        Raises:
            BadInputFileError: the folder is a session already (resume it), or not empty; resuming
                a session whose evidence is damaged without ``force``.
            BadInputError: resuming with a different setup, plan or target.
            SessionLockedError: another hecal holds the folder.
        """
        directory = Path(directory)
        if resume:
            session = cls.open(directory)
            try:
                session.check_resumable(metadata)
                session.check_evidence(force)
            except BaseException:
                session.close()
                raise
            return session
        if not isinstance(metadata, dict):
            raise BadInputError(f"session metadata must be a dict, got {type(metadata).__name__}")
        reserved = sorted(set(map(str, metadata)) & set(HEADER_KEYS))
        if reserved:
            raise BadInputError(f"session metadata may not set {', '.join(reserved)}: hecal writes them itself")
        header = {
            "schema_version": SESSION_SCHEMA_VERSION,
            "hecal_version": hecal.__version__,
            "started_utc": utc_now(),
        }
        metadata = jsonable(metadata)
        text = yaml.safe_dump({**header, **metadata}, sort_keys=False, allow_unicode=True, default_flow_style=None)
        cls.check_new(directory)
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BadInputFileError(f"{directory}: cannot make the session folder ({exc.strerror or exc})") from None
        session = cls(directory, header, metadata, readonly=False)
        session._take_lock()
        try:
            cls.check_new(directory)  # another hecal may have created it while we waited
            session._remove_temporaries()
            _atomic_write(directory / SESSION_FILE, text.encode("utf-8"))
            (directory / FRAMES_DIR).mkdir(exist_ok=True)
            session._open_stations()
        except BaseException:
            session.close()
            raise
        return session

    @staticmethod
    def check_new(directory) -> None:
        """A one-line :class:`BadInputFileError` unless a new session may start in ``directory``: a
        folder that does not exist yet, or an empty one (what :meth:`create` checks, callable before
        anything is planned or moved)."""
        directory = Path(directory)
        if not directory.exists():
            return
        if not directory.is_dir():
            raise BadInputFileError(f"{directory} is a file, not a folder: give a new folder for the session")
        if is_session(directory):
            raise BadInputFileError(
                f"{directory} already holds a hecal session: carry on with "
                f"hecal handeye --resume --output {shlex.quote(str(directory))}, or give a new folder"
            )
        if any(not _ignorable(p.name) for p in directory.iterdir()):
            raise BadInputFileError(
                f"{directory} is not empty and is not a hecal session: give a new or empty folder"
            )

    @classmethod
    def open(cls, directory, readonly: bool = False) -> Session:
        """Open an existing session to resume (or solve) it.

        A writable open takes the lock, cuts off a torn last line of stations.jsonl (and says so
        in :attr:`repaired`) and removes temporary files left by a crash. ``readonly=True`` takes
        no lock and changes nothing (a torn last line is only skipped): for reading a session
        another hecal may be writing. A folder holding a symbolic link is refused before anything
        is written (:func:`refuse_links`).

        Raises:
            BadInputFileError: not a session, garbled files, a session schema newer than this hecal,
                a symbolic link in the folder.
            SessionLockedError: (writable) another hecal is writing the session.
        """
        directory = Path(directory)
        header, metadata = cls._read_header(directory)
        refuse_links(directory)
        session = cls(directory, header, metadata, readonly)
        if readonly:
            session._read_stations()
            return session
        session._take_lock()
        try:
            session._read_stations()
            session._remove_temporaries()
            (directory / FRAMES_DIR).mkdir(exist_ok=True)
            session._open_stations()
        except BaseException:
            session.close()
            raise
        return session

    @staticmethod
    def _read_header(directory: Path) -> tuple[dict, dict]:
        path = directory / SESSION_FILE
        if not directory.is_dir():
            raise BadInputFileError(f"{directory}: no such session folder: check the path")
        if not is_session(directory):  # a session whose session.yaml was deleted is named as such
            raise BadInputFileError(
                f"{directory} is not a hecal session (no {SESSION_FILE}): give the folder an acquisition wrote"
            )
        text = read_text_file(path, "the session file hecal wrote", "the session file is damaged")
        data = parse_yaml(text, path, ": the session file is damaged")
        if not isinstance(data, dict):
            raise BadInputFileError(f"{path}: expected a mapping with schema_version, found {type(data).__name__}: "
                                    "the session file is damaged or not a hecal session")
        version = data.get("schema_version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise BadInputFileError(f"{path}: schema_version is {version!r}, expected an integer >= 1: "
                                    "the session file is damaged or not a hecal session")
        if version > SESSION_SCHEMA_VERSION:
            raise BadInputFileError(
                f"{path} was written by hecal {data.get('hecal_version', '(unknown)')} with session schema "
                f"{version}; this hecal ({hecal.__version__}) reads up to {SESSION_SCHEMA_VERSION}: upgrade hecal"
            )
        header = {k: data[k] for k in HEADER_KEYS if k in data}
        metadata = {k: v for k, v in data.items() if k not in HEADER_KEYS}
        return header, metadata

    def _take_lock(self) -> None:
        self._lock = _Lock(self.directory)
        self._lock.acquire()
        if self._lock.warning:
            self.warnings.append(self._lock.warning)

    def _read_stations(self) -> None:
        path = self.directory / STATIONS_FILE
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            self._stations_missing = True  # a crash right after session.yaml was written, or deleted
            return
        except OSError as exc:
            raise BadInputFileError(f"{path}: cannot read it ({exc.strerror or exc})") from None
        lines = data.split(b"\n")
        torn = lines.pop()  # the bytes after the last newline: a line cut off mid-write, or b""
        if not torn:
            # A complete last line that is not JSON is a crash's leftover too (a filesystem that
            # kept the newline but not all the bytes before it).
            last = max((i for i, raw in enumerate(lines) if _parse_line(raw) is not None), default=None)
            if last is not None and isinstance(_parse_line(lines[last]), Exception):
                torn = b"\n".join(lines[last:]) + b"\n"
                del lines[last:]
        for number, raw in enumerate(lines, start=1):
            value = _parse_line(raw)
            if value is None:
                continue
            if isinstance(value, Exception):
                raise BadInputFileError(
                    f"{path}, line {number}: not valid JSON ({value}): the session file is damaged in the "
                    "middle; fix or delete that line"
                )
            record = _checked_record(value, f"{path}, line {number}")
            self.records.append(record)
            self._line_of[id(record)] = number
        self._line_count = len(lines)
        if torn:
            self._cut(path, torn, len(data) - len(torn), len(lines) + 1)

    def _cut(self, path: Path, torn: bytes, complete: int, line: int) -> None:
        match = re.search(rb'"index"\s*:\s*(\d+)', torn)
        which = f"station {int(match[1])}" if match else f"line {line}"
        if not torn.strip(b"\0 \t\r\n"):
            which = f"line {line}, zero bytes or blanks only"
        if self.readonly:
            self.repaired = (f"{path}: the last line ({which}) is incomplete, being written or cut off by a crash; "
                             "it is skipped")
        else:
            try:
                with open(self.directory / TORN_FILE, "ab") as keep:
                    keep.write(torn if torn.endswith(b"\n") else torn + b"\n")
                    keep.flush()
                    os.fsync(keep.fileno())
                with open(path, "r+b") as f:
                    f.truncate(complete)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as exc:
                raise BadInputFileError(f"{path}: cannot repair its torn last line ({exc.strerror or exc})") from None
            self.repaired = (f"{path}: the last line ({which}) was cut off mid-write and was removed "
                             f"(kept in {TORN_FILE}): that station will be redone")
        log.warning(self.repaired)
        self.warnings.append(self.repaired)

    def _remove_temporaries(self) -> None:
        for folder in (self.directory, self.directory / FRAMES_DIR):
            if folder.is_dir():
                for p in folder.iterdir():
                    if p.name.startswith(_TMP_PREFIX) and p.is_file():
                        p.unlink(missing_ok=True)

    def _open_stations(self) -> None:
        path = self.directory / STATIONS_FILE
        try:
            self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | _O_BINARY, 0o644)
            os.fsync(self._fd)
            _fsync_dir(self.directory)
        except OSError as exc:
            raise BadInputFileError(f"{path}: cannot open it for appending ({exc.strerror or exc})") from None

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Close stations.jsonl and release the lock (safe to call twice)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Session({str(self.directory)!r}, {len(self.records)} records{', read-only' if self.readonly else ''})"

    def _writable(self) -> None:
        if self.readonly:
            raise BadInputError(f"{self.directory}: the session was opened read-only: open it writable to record")
        if self._fd is None:
            raise BadInputError(f"{self.directory}: the session is closed: open it again to record")

    # ------------------------------------------------------------------ writing
    def path(self, relative) -> Path:
        """The absolute path of a file named relative to the session folder (a record's frame)."""
        return self.directory / relative

    def save_frame(self, index: int, image) -> str:
        """Write a frame as ``frames/station-NNNN.png`` (atomically); returns that relative path.

        ``image`` is a ``uint8`` or ``uint16`` grey, BGR or BGRA array. PNG is lossless, so the
        detection can be rerun on exactly these pixels.
        """
        import cv2

        self._writable()
        index = _check_index(index)
        image = np.asarray(image)
        if image.dtype not in (np.uint8, np.uint16) or not (
            image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3, 4))
        ) or image.size == 0:
            raise BadInputError(
                f"frame of station {index} is a {image.dtype} array of shape {image.shape}: "
                "expected a uint8 or uint16 grey, BGR or BGRA image"
            )
        # Encoded in memory, so the bytes go through _atomic_write (fsync, rename) and paths
        # that OpenCV's imwrite cannot open (non-ASCII on Windows) still work.
        ok, png = cv2.imencode(".png", np.ascontiguousarray(image))
        if not ok:
            raise BadInputError(f"frame of station {index}: OpenCV could not encode it as PNG")
        relative = f"{FRAMES_DIR}/station-{index:04d}.png"
        _atomic_write(self.directory / relative, png.tobytes())
        return relative

    def append_station(self, record: dict) -> dict:
        """Append one station record to stations.jsonl and make it durable (flush + fsync).

        ``record`` is best built by :func:`station_record`; a hand-built dict needs ``index``,
        ``status`` (``"ok"`` with ``gripper2base`` and ``target2cam``, or ``"failed"`` with a
        ``reason``). ``time_utc`` is filled in when missing. Returns the record as stored.
        """
        self._writable()
        if not isinstance(record, dict):
            raise BadInputError(f"a station record must be a dict, got {type(record).__name__}")
        record = jsonable(record)
        record.setdefault("time_utc", utc_now())
        record = _checked_record(record, "station record")
        for key in ("gripper2base", "target2cam"):
            if record.get(key) is not None:
                record[key] = _raw_transform(record[key], key, record["index"]).tolist()
        if record.get("gripper2base") is not None and record.get("gripper2base_pose_m_rad") is None:
            record["gripper2base_pose_m_rad"] = pose_vector_from_transform(np.array(record["gripper2base"])).tolist()
        line = (_dumps(record) + "\n").encode("utf-8")
        path = self.directory / STATIONS_FILE
        try:
            _write_all(self._fd, line)
            os.fsync(self._fd)
        except OSError as exc:
            raise BadInputFileError(
                f"{path}: cannot append station {record['index']} ({exc.strerror or exc}): check the disk; "
                "the stations before it are safe, resume when fixed"
            ) from None
        self.records.append(record)
        self._line_count += 1
        self._line_of[id(record)] = self._line_count
        return record

    def write_result(self, data: dict, name: str = "result.json") -> Path:
        """Write ``data`` as JSON to ``DIR/name`` atomically (indented, NaN as null); returns the path."""
        if self.readonly:
            raise BadInputError(f"{self.directory}: the session was opened read-only: open it writable to write")
        if (not isinstance(name, str) or not name or Path(name).name != name or name.startswith(".")
                or name in (SESSION_FILE, STATIONS_FILE, TORN_FILE, FRAMES_DIR)):
            raise BadInputError(f"result name {name!r} must be a plain file name that is not a session file")
        path = self.directory / name
        _atomic_write(path, (json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n").encode("utf-8"))
        return path

    # ------------------------------------------------------------------ reading
    def latest(self) -> dict[int, dict]:
        """Station index -> its last record (a redone station's latest attempt), by index."""
        out = {}
        for record in self.records:
            out[record["index"]] = record
        return dict(sorted(out.items()))

    def finished_indices(self) -> set[int]:
        """Stations resume must not redo: last recorded ok, or failed with a final reason."""
        return {i for i, r in self.latest().items() if r["status"] == "ok" or r.get("final", True)}

    def remaining(self, count: int | None = None) -> list[int]:
        """Station indices in ``range(count)`` still to do (``count``: default the plan's length)."""
        if count is None:
            plan = self.metadata.get("plan")
            if not isinstance(plan, list):
                raise BadInputFileError(f"{self.directory / SESSION_FILE}: no plan list: give the station count")
            count = len(plan)
        done = self.finished_indices()
        return [i for i in range(count) if i not in done]

    def ok_records(self) -> list[dict]:
        """The latest record of every station that ended ok, by index."""
        return [r for r in self.latest().values() if r["status"] == "ok"]

    def failed_records(self) -> list[dict]:
        """The latest record of every station that failed, by index."""
        return [r for r in self.latest().values() if r["status"] == "failed"]

    def damage(self) -> tuple[list[str], list[Path]]:
        """What is wrong with the evidence on disk: sentences, and the frames no record names.

        A record's frame must exist, be a whole PNG (every chunk's checksum right, checked by Pillow
        without decoding the pixels: a fifth of the time) and have the size its detection recorded.
        A frame with no record is left by a crash between writing the frame and its record (at most
        one: the station in progress, which resume redoes over it) or by a damaged or deleted
        ``stations.jsonl`` (then resuming would shoot over recorded frames).
        """
        from PIL import Image

        problems, named = [], set()
        for record in self.records:
            relative = record.get("frame")
            if not isinstance(relative, str):
                continue
            path = self.directory / relative
            named.add(path.name)
            where = f"station {record['index']}'s frame {relative}"
            if not path.is_file():
                problems.append(f"{where} is missing")
                continue
            try:
                with Image.open(path) as image:
                    width, height = image.size
                    readable = image.format == "PNG"
                    image.verify()
            except (OSError, SyntaxError, ValueError):  # Pillow's errors for a truncated or corrupt file
                readable = False
            if not readable:
                problems.append(f"{where} is damaged (not a readable PNG)")
                continue
            size = (record.get("detection") or {}).get("image_size_px")
            if size and [width, height] != list(size):
                problems.append(f"{where} is {width}x{height} px, recorded as {size[0]}x{size[1]}")
        frames = self.directory / FRAMES_DIR
        unrecorded = sorted(p for p in frames.glob("station-*.png") if p.name not in named) if frames.is_dir() else []
        if self._stations_missing and unrecorded:
            problems.append(f"{STATIONS_FILE} is missing but {FRAMES_DIR}/ holds {len(unrecorded)} frame(s): the "
                            "records of those stations are lost")
        elif len(unrecorded) > 1:
            listed = ", ".join(p.name for p in unrecorded[:3]) + (", ..." if len(unrecorded) > 3 else "")
            problems.append(f"{len(unrecorded)} frames have no station record ({listed}): {STATIONS_FILE} lost "
                            "their lines")
        else:
            unrecorded = []  # the station in progress at a crash: redone over its own frame
        return problems, unrecorded

    def check_evidence(self, force: bool = False) -> None:
        """Refuse to carry on a session whose evidence is damaged (:meth:`damage`) unless ``force``;
        with ``force`` a writable session moves its frames without a record aside and warns.

        Raises:
            BadInputFileError: damaged evidence and no ``force``; the message names the damage and
                the command that carries on anyway.
        """
        problems, unrecorded = self.damage()
        if not problems or (force and self.readonly):
            return
        damage = "; ".join(problems[:4]) + ("; ..." if len(problems) > 4 else "")
        if not force:
            stations = self.directory / STATIONS_FILE
            if self._stations_missing and stations.is_file() and stations.stat().st_size == 0:
                stations.unlink()  # opened for appending just now: leave the folder as it was found
            raise BadInputFileError(
                f"{self.directory}: the session's evidence is damaged: {damage}: resuming would re-shoot over it; "
                "restore the files if you can, or carry on with hecal handeye --resume --output "
                f"{shlex.quote(str(self.directory))} --force (frames without a record are moved aside, not overwritten)"
            )
        kept = self.set_aside_unrecorded(unrecorded)
        note = f" (frames without a record moved to {kept})" if kept else ""
        self.warnings.append(f"{self.directory}: the session's evidence is damaged: {damage}; resumed anyway{note}")
        log.warning(self.warnings[-1])

    def set_aside_unrecorded(self, frames: list[Path]) -> Path | None:
        """Move ``frames`` into a new ``set-aside-<UTC time>/`` folder of the session, so that no
        station shot again overwrites them; returns that folder (None if there was nothing to move)."""
        if not frames:
            return None
        stamp = utc_now().replace(":", "").replace("-", "")
        folder = self.directory / f"set-aside-{stamp}"
        try:
            folder.mkdir()
            for frame in frames:
                os.replace(frame, folder / frame.name)
            _fsync_dir(folder)
            _fsync_dir(frames[0].parent)
        except OSError as exc:
            raise BadInputFileError(f"{folder}: cannot move the unrecorded frames there ({exc.strerror or exc}): "
                                    "check the disk and permissions") from None
        return folder

    def check_resumable(self, metadata: dict, keys=RESUME_KEYS) -> None:
        """Refuse to resume with different ``keys`` of metadata than the session was started with."""
        given = jsonable(metadata)
        differ = [k for k in keys
                  if (k in given or k in self.metadata) and not _same(given.get(k), self.metadata.get(k))]
        if differ:
            raise BadInputError(
                f"{self.directory} was started with a different {', '.join(differ)}: resume it with the same "
                "settings, or start a new session"
            )

    def _where(self, record: dict) -> str:
        line = self._line_of.get(id(record))
        return f"{self.directory / STATIONS_FILE}" + (f", line {line}" if line else "")

    def pose_pairs(self) -> PosePairs:
        """The ok stations as :class:`~hecal.calibration.posefiles.PosePairs` (format ``"session"``), by index.

        Station names are the record's ``name`` if it has one, else the index (``"3"``).
        """
        ok = self._ok_or_raise()
        g, c, names = [], [], []
        for record in ok:
            name = str(record.get("name", record["index"]))
            g.append(self._transform(record, "gripper2base", name))
            c.append(self._transform(record, "target2cam", name))
            names.append(name)
        if len(set(names)) != len(names):
            raise BadInputFileError(f"{self.directory / STATIONS_FILE}: two stations have the same name: "
                                    "give every station its own name")
        return PosePairs(np.stack(g), np.stack(c), names, str(self.directory), "session")

    def intrinsics(self):
        """The :class:`~hecal.vision.intrinsics.CameraIntrinsics` the session was recorded with (its
        ``intrinsics`` block), or None when it has none.

        Raises:
            BadInputFileError: the block is there but not a valid camera model.
        """
        from hecal.vision.intrinsics import CameraIntrinsics

        block = self.metadata.get("intrinsics")
        if not isinstance(block, dict):
            return None
        where = self.directory / SESSION_FILE
        try:
            return CameraIntrinsics(np.asarray(block["camera_matrix"], dtype=float),
                                    np.asarray(block["dist_coeffs"], dtype=float), tuple(block["image_size"]),
                                    source=str(where))
        except (KeyError, TypeError, ValueError, BadInputError) as exc:
            raise BadInputFileError(f"{where}: intrinsics: {exc}") from None

    def joints_rad(self) -> list:
        """The joint angles (rad) of every ok station, in :meth:`pose_pairs` order: an ``(n,)`` array
        each (6 for a UR arm, pan and tilt for a pan-tilt unit), or None where none were recorded (a
        driver that cannot read joints, or a session written before hecal recorded them)."""
        out = []
        for record in self._ok_or_raise():
            value = record.get("joints_rad")
            try:
                out.append(None if value is None else np.asarray(_joints(value, f"station {record['index']}")))
            except BadInputError as exc:
                raise BadInputFileError(f"{self._where(record)}: {exc}") from None
        return out

    def detections(self) -> list:
        """The :class:`~hecal.vision.detect.Detection` of every ok station, in :meth:`pose_pairs` order.

        Object points come from the target spec in the metadata (``target``), so pixel
        refinement can run on the recorded image points without re-detecting.
        """
        from hecal.vision.detect import Detection
        from hecal.vision.targets import load_target

        ok = self._ok_or_raise()
        spec_path = self.directory / SESSION_FILE
        if "target" not in self.metadata:
            raise BadInputFileError(f"{spec_path}: no target spec: cannot give object points; solve from the poses")
        try:
            target = load_target(self.metadata["target"])
        except BadInputError as exc:
            raise BadInputFileError(f"{spec_path}: target: {exc}") from None
        intrinsics = self.metadata.get("intrinsics")
        size = intrinsics.get("size") if isinstance(intrinsics, dict) else None
        out = []
        for record in ok:
            where = self._where(record)
            d = record.get("detection")
            if not isinstance(d, dict) or "ids" not in d or "image_points_px" not in d:
                raise BadInputFileError(f"{where}: station {record['index']} has no detection: solve from the poses")
            try:
                ids = np.asarray(d["ids"], dtype=int).reshape(-1)
                points = np.asarray(d["image_points_px"], dtype=float).reshape(-1, 2)
            except (TypeError, ValueError):
                raise BadInputFileError(f"{where}: the detection of station {record['index']} is malformed") from None
            if len(ids) != len(points) or not np.all(np.isfinite(points)):
                raise BadInputFileError(f"{where}: the detection of station {record['index']} has "
                                        f"{len(ids)} ids for {len(points)} points, or non-finite points")
            if len(ids) and (ids.min() < 0 or ids.max() >= len(target.object_points)):
                raise BadInputFileError(f"{where}: station {record['index']} has feature ids outside the target "
                                        f"({len(target.object_points)} features): is it the session's target?")
            image_size = d.get("image_size_px") or size
            if not image_size:
                raise BadInputFileError(f"{where}: station {record['index']}: no image size, nor intrinsics size")
            out.append(Detection(ids, points, target.object_points[ids], (int(image_size[0]), int(image_size[1])),
                                 int(d.get("markers") or 0)))
        return out

    def _ok_or_raise(self) -> list[dict]:
        ok = self.ok_records()
        if not ok:
            failed = self.failed_records()
            why = ""
            if failed:
                reasons = sorted({str(r.get("reason")) for r in failed})
                why = f" ({len(failed)} failed: {'; '.join(reasons[:3])}{'; ...' if len(reasons) > 3 else ''})"
            raise BadInputFileError(
                f"{self.directory}: no station was recorded ok{why}: nothing to solve; resume or redo the acquisition"
            )
        return ok

    def _transform(self, record: dict, key: str, name: str) -> np.ndarray:
        try:
            return check_transform(record.get(key), key, name)
        except BadInputError as exc:
            raise BadInputFileError(f"{self._where(record)}: {exc}") from None


def _parse_line(raw: bytes):
    """A line's JSON value; None for a blank line; the error (as an exception) if it is not JSON."""
    if not raw.strip(b" \t\r"):
        return None
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        return ValueError("not UTF-8")
    except json.JSONDecodeError as exc:
        return ValueError(exc.msg)


def _checked_record(value, where: str) -> dict:
    """A station record with a valid index and status (the poses are checked when used)."""
    if not isinstance(value, dict):
        raise BadInputFileError(f"{where}: expected a JSON object (a station record), found {type(value).__name__}")
    index, status = value.get("index"), value.get("status")
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise BadInputFileError(f"{where}: index is {index!r}, expected an integer >= 0")
    if status not in STATUSES:
        raise BadInputFileError(f"{where}: status is {status!r}, expected 'ok' or 'failed'")
    if status == "ok":
        missing = [k for k in ("gripper2base", "target2cam") if value.get(k) is None]
        if missing:
            raise BadInputFileError(f"{where}: station {index} is ok but has no {' or '.join(missing)}")
    elif not isinstance(value.get("reason"), str) or not value["reason"].strip():
        raise BadInputFileError(f"{where}: station {index} failed but gives no reason")
    return value


__all__ = [
    "FRAMES_DIR",
    "RESUME_KEYS",
    "SESSION_FILE",
    "SESSION_SCHEMA_VERSION",
    "STATIONS_FILE",
    "Session",
    "SessionLockedError",
    "detection_dict",
    "is_session",
    "jsonable",
    "refuse_links",
    "station_record",
    "utc_now",
]
