"""Pose-pair files: the station poses a calibration is solved from.

A station is one robot pose and one measured target pose:

* ``gripper2base``: the flange pose in the robot base frame (maps flange points into the base);
* ``target2cam``: the calibration-target pose in the camera frame (maps target points into the
  camera).

:func:`load_pose_pairs` reads them from any of these formats (``format="auto"`` picks one from the
path: a directory is ``pose-yaml``; otherwise the suffix, then the content decides):

``csv``
    The hecal CSV (:data:`CSV_HEADER`): one row per station, a ``station`` name, then both poses as
    UR / OpenCV pose vectors: ``x, y, z`` and the rotation vector ``rx, ry, rz`` (axis * angle).
    Every header names its unit (``_m`` or ``_mm``; ``_rad`` or ``_deg``), columns may come in any
    order, blank lines and lines starting with ``#`` are skipped. Written by :func:`write_pose_csv`.
``json``
    MoveIt Calibration's sample file: a list of ``[eef_wrt_world, obj_wrt_sensor]`` entries, each a
    row-major 4x4 list (``gripper2base``, ``target2cam``); or a list of objects
    ``{"gripper2base": 4x4, "target2cam": 4x4, "station": name}`` (``station`` optional).
``opencv-yaml``
    An OpenCV ``FileStorage`` file (YAML or XML, read with ``cv2.FileStorage``) with two equally
    long sequences ``gripper2base`` and ``target2cam`` of 4x4 ``!!opencv-matrix`` (row-major, any
    float type) and an optional sequence ``station_names`` of strings. Written by
    :func:`write_opencv_yaml`, so C++ tools can produce it with ``cv::FileStorage`` too::

        %YAML:1.0
        ---
        gripper2base:
           - !!opencv-matrix {rows: 4, cols: 4, dt: d, data: [ ... 16 values ... ]}
        target2cam:
           - !!opencv-matrix {rows: 4, cols: 4, dt: d, data: [ ... ]}
        station_names: [ "s1" ]

``pose-yaml``
    A directory with one YAML file per station (``*.yaml`` / ``*.yml``), taken in natural order of
    the file names (``2`` before ``10``); the station name is the file stem unless the file has a
    ``station`` key. Each file has ``gripper2base`` and ``target2cam``, each one of: a pose vector
    ``[x, y, z, rx, ry, rz]`` (rotation vector); a mapping with exactly the keys
    ``x, y, z, qx, qy, qz, qw`` (unit quaternion, read by name); a row-major 4x4 list. Other
    top-level keys (timestamps, image paths) are ignored.

Translations are metres unless the file says otherwise (CSV headers) or ``units="mm"`` is given.
Every pose is validated by :func:`hecal.geometry.se3.check_transform`; every problem is a
:class:`~hecal.errors.BadInputFileError` with a one-line message naming the file, the line or
station, and what to do.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hecal.errors import BadInputError, BadInputFileError
from hecal.fileio import open_filestorage, parse_json, parse_yaml, read_text_file
from hecal.geometry.se3 import (
    check_transform,
    check_transforms,
    make_transform,
    matrix_from_quaternion,
    pose_vector_from_transform,
    transform_from_pose_vector,
)

FORMATS = ("csv", "json", "opencv-yaml", "pose-yaml")
#: Unit name -> metres per unit, for translations in files without units in their headers.
UNITS = {"m": 1.0, "mm": 1e-3}
FRAMES = ("gripper2base", "target2cam")
POSE_FIELDS = ("x", "y", "z", "rx", "ry", "rz")
_TRANSLATION_FIELDS = ("x", "y", "z")
def _csv_header(frames, key_column: str) -> list[str]:
    return [key_column] + [
        f"{frame}_{field}_{'m' if field in _TRANSLATION_FIELDS else 'rad'}"
        for frame in frames
        for field in POSE_FIELDS
    ]


#: The header :func:`write_pose_csv` writes and the CSV loader expects (column order may vary).
CSV_HEADER = _csv_header(FRAMES, "station")
#: Unit suffixes accepted in CSV headers, with their factor to metres / radians.
_CSV_UNITS = {"m": 1.0, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180.0}
_QUATERNION_KEYS = ("x", "y", "z", "qx", "qy", "qz", "qw")
_YAML_SUFFIXES = (".yaml", ".yml")


@dataclass
class PosePairs:
    """Station poses read from a file.

    Attributes:
        gripper2base: ``(N, 4, 4)`` flange poses in the robot base frame (m).
        target2cam: ``(N, 4, 4)`` target poses in the camera frame (m).
        station_names: ``N`` station names (from the file, else ``"0"``, ``"1"``, ...).
        source: the file or directory they were read from.
        format: the format it was read as (one of :data:`FORMATS`).
    """

    gripper2base: np.ndarray
    target2cam: np.ndarray
    station_names: list[str]
    source: str
    format: str = ""

    def __len__(self) -> int:
        return len(self.station_names)


def load_pose_pairs(path, format: str = "auto", units: str = "m") -> PosePairs:
    """Read station pose pairs from ``path`` (see the module docstring for the formats).

    Args:
        path: a file, or a directory for ``pose-yaml``.
        format: ``"auto"`` or one of :data:`FORMATS`.
        units: ``"m"`` or ``"mm"``: the unit of the translations in the file. CSV headers name
            their own unit, which wins; ``"mm"`` against a ``_m`` header is an error.

    Returns:
        :class:`PosePairs` with validated ``(N, 4, 4)`` transforms in metres, N >= 1.

    Raises:
        BadInputFileError: the file is missing, unreadable, malformed, or holds an invalid pose.
    """
    path = Path(path)
    if format not in ("auto", *FORMATS):
        raise BadInputError(
            f"pose file format {format!r} is unknown: use auto or {', '.join(FORMATS)}"
        )
    if units not in UNITS:
        raise BadInputError(f"units {units!r} are unknown: use 'm' or 'mm'")
    if not path.exists():
        raise BadInputFileError(f"{path}: no such file or directory: check the path")
    if format == "auto":
        format = detect_format(path)
    if format == "pose-yaml":
        if not path.is_dir():
            raise BadInputFileError(
                f"{path}: pose-yaml expects a directory with one YAML file per station, not a file"
            )
        pairs = _load_pose_yaml(path, units)
    elif path.is_dir():
        raise BadInputFileError(
            f"{path} is a directory: give a {format} file, or --format pose-yaml for a directory "
            "of per-station YAML files"
        )
    elif format == "opencv-yaml":
        _read_text(path)  # missing / empty / unreadable: the same messages as the other formats
        pairs = _load_opencv(path, units)
    else:
        text = _read_text(path)
        pairs = _load_csv(path, text, units) if format == "csv" else _load_json(path, text, units)
    pairs.format = format
    return pairs


def detect_format(path) -> str:
    """The format of ``path``: a directory is ``pose-yaml``, then the suffix, then the content."""
    path = Path(path)
    if path.is_dir():
        return "pose-yaml"
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix == ".json":
        return "json"
    if suffix == ".xml":
        return "opencv-yaml"
    head = _read_text(path)[:4096].lstrip()
    if head.startswith(("%YAML", "<?xml", "<opencv_storage")) or "!!opencv-matrix" in head:
        return "opencv-yaml"
    if suffix in _YAML_SUFFIXES:
        raise BadInputFileError(
            f"{path} is a YAML file but not an OpenCV FileStorage file (no %YAML header or "
            "!!opencv-matrix): for per-station pose YAML files pass their directory "
            "(--format pose-yaml)"
        )
    if head.startswith(("[", "{")):
        return "json"
    first_line = head.splitlines()[0] if head else ""
    if "gripper2base_" in first_line and "," in first_line:
        return "csv"
    raise BadInputFileError(
        f"{path}: cannot tell its format from the name or content: pass --format "
        + "|".join(FORMATS)
    )


def _read_text(path: Path) -> str:
    return read_text_file(path, "a pose file", "record some stations into it first")


def _checked(matrix, name: str, station, where: str) -> np.ndarray:
    """:func:`check_transform` with the file (and line) in front of its message."""
    try:
        return check_transform(matrix, name, station)
    except BadInputError as exc:
        raise BadInputFileError(f"{where}: {exc}") from None


def _scaled(a2b: np.ndarray, scale: float) -> np.ndarray:
    out = np.array(a2b, dtype=float)
    out[:3, 3] *= scale
    return out


def _pairs(path: Path, g: list, c: list, names: list) -> PosePairs:
    if not names:
        raise BadInputFileError(f"{path} holds no stations: record some stations into it first")
    seen = {}
    for i, name in enumerate(names):
        if name in seen:
            raise BadInputFileError(
                f"{path}: station name {name!r} is used twice (stations {seen[name]} and {i}): "
                "give every station its own name"
            )
        seen[name] = i
    return PosePairs(np.stack(g), np.stack(c), list(names), str(path))


# --------------------------------------------------------------------------------------- CSV


def _parse_csv_header(path: Path, header: list[str], units: str, frames=FRAMES, key_column="station") -> dict:
    """Map ``(frame, field)`` -> ``(column index, factor to m / rad)``, plus the key column."""
    expected_header = _csv_header(frames, key_column)
    expected = ",".join(expected_header)
    pattern = re.compile(rf"^({'|'.join(frames)})_(x|y|z|rx|ry|rz)_(m|mm|rad|deg)$")
    columns, unknown, duplicate = {}, [], []
    for index, raw in enumerate(header):
        name = raw.strip()
        match = pattern.match(name)
        if name == key_column:
            key = key_column
        elif match and (match[2] in _TRANSLATION_FIELDS) == (match[3] in ("m", "mm")):
            key = (match[1], match[2])
        else:
            unknown.append(name or f"(empty column {index + 1})")
            continue
        if key in columns:
            duplicate.append(name)
        columns[key] = (index, 1.0 if key == key_column else _CSV_UNITS[match[3]], name)
    missing = [
        name for name in expected_header[1:]
        if tuple(name.split("_")[:2]) not in columns
    ]
    if key_column not in columns:
        missing.insert(0, key_column)
    problems = []
    if unknown:
        problems.append("unknown columns " + ", ".join(unknown))
    if missing:
        more = f" and {len(missing) - 4} more" if len(missing) > 5 else ""
        problems.append("missing columns " + ", ".join(missing[: 4 if more else 5]) + more)
    if duplicate:
        problems.append("repeated columns " + ", ".join(duplicate))
    if problems:
        raise BadInputFileError(
            f"{path}, line 1: {'; '.join(problems)}: the header must be {expected} "
            "(any order; _mm for millimetres, _deg for degrees)"
        )
    if units == "mm":
        in_metres = [name for key, (_, factor, name) in columns.items()
                     if key != key_column and key[1] in _TRANSLATION_FIELDS and factor == 1.0]
        if in_metres:
            raise BadInputFileError(
                f"{path}: the header says metres ({in_metres[0]}) but units 'mm' were given: a CSV "
                "header states its own unit; drop --units mm, or rename the columns to _mm"
            )
    return columns


def _load_csv(path: Path, text: str, units: str) -> PosePairs:
    names, (g, c) = _read_csv_rows(path, text, units, FRAMES, "station")
    return _pairs(path, g, c, names)


def _read_csv_rows(path: Path, text: str, units: str, frames, key_column: str):
    """Rows of a pose CSV: the key column's values and, per frame, the list of (4, 4) poses."""
    rows = csv.reader(text.splitlines())
    header = None
    poses_by_frame = [[] for _ in frames]
    names = []
    for row in rows:
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        line = rows.line_num
        if header is None:
            header = _parse_csv_header(path, row, units, frames, key_column)
            width = len(row)
            continue
        if len(row) != width:
            raise BadInputFileError(
                f"{path}, line {line}: {len(row)} fields, the header has {width}: "
                "check for a missing or extra comma"
            )
        name = row[header[key_column][0]].strip() or str(len(names))
        for frame, poses in zip(frames, poses_by_frame):
            vector = []
            for field in POSE_FIELDS:
                index, factor, column = header[(frame, field)]
                cell = row[index].strip()
                try:
                    value = float(cell)
                except ValueError:
                    raise BadInputFileError(
                        f"{path}, line {line}, column {column}: {cell!r} is not a number: "
                        "fix or remove that station"
                    ) from None
                if not math.isfinite(value):
                    raise BadInputFileError(
                        f"{path}, line {line}, column {column}: {cell!r} is not a finite number: "
                        f"re-record station {name} or remove the line"
                    )
                vector.append(value * factor)
            pose = transform_from_pose_vector(vector)
            poses.append(_checked(pose, frame, name, f"{path}, line {line}"))
        names.append(name)
    if header is None:
        raise BadInputFileError(f"{path} has no header line: the first line must be "
                                + ",".join(_csv_header(frames, key_column)))
    return names, poses_by_frame


#: The header of a robot-pose CSV for image input (``hecal solve --images DIR --poses FILE``).
ROBOT_CSV_HEADER = _csv_header(("gripper2base",), "image")


@dataclass
class RobotPoses:
    """Flange poses recorded with images.

    Attributes:
        gripper2base: ``(N, 4, 4)`` flange poses in the robot base frame (m).
        images: ``N`` image file names (relative to the image directory).
        source: the file they were read from.
    """

    gripper2base: np.ndarray
    images: list[str]
    source: str

    def __len__(self) -> int:
        return len(self.images)


def load_robot_poses(path, units: str = "m") -> RobotPoses:
    """Read a robot-pose CSV (:data:`ROBOT_CSV_HEADER`: ``image`` then the flange pose vector)."""
    path = Path(path)
    if units not in UNITS:
        raise BadInputError(f"units {units!r} are unknown: use 'm' or 'mm'")
    text = _read_text(path)
    images, (g,) = _read_csv_rows(path, text, units, ("gripper2base",), "image")
    if not images:
        raise BadInputFileError(f"{path}: no robot poses in it (only a header)")
    repeated = sorted({i for i in images if images.count(i) > 1})
    if repeated:
        raise BadInputFileError(f"{path}: image {repeated[0]} is listed twice: one row per image")
    return RobotPoses(np.stack(g), images, str(path))


def write_robot_poses(path, gripper2base, images) -> Path:
    """Write a robot-pose CSV (:data:`ROBOT_CSV_HEADER`; metres, rotation vectors in rad)."""
    path = _writable(path)
    vectors = pose_vector_from_transform(np.asarray(gripper2base, dtype=float))
    try:
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(ROBOT_CSV_HEADER)
            for name, v in zip(images, vectors, strict=True):
                writer.writerow([name] + [f"{x:.17g}" for x in v])
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return path


def write_pose_csv(path, gripper2base, target2cam, station_names=None) -> Path:
    """Write stations as the hecal CSV (:data:`CSV_HEADER`; metres, rotation vectors in rad).

    Args:
        path: the file to write.
        gripper2base: ``(N, 4, 4)`` flange poses in the base frame (m).
        target2cam: ``(N, 4, 4)`` target poses in the camera frame (m).
        station_names: ``N`` names (default ``"0"``, ``"1"``, ...).

    Values are written with 17 significant digits, so :func:`load_pose_pairs` reads back the
    same poses (to rounding of the rotation vector).
    """
    g, c, names = _checked_stack(gripper2base, target2cam, station_names)
    g_vec, c_vec = pose_vector_from_transform(g), pose_vector_from_transform(c)
    path = _writable(path)
    try:
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(CSV_HEADER)
            for name, a, b in zip(names, g_vec, c_vec, strict=True):
                writer.writerow([name] + [f"{v:.17g}" for v in (*a, *b)])
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return path


def _writable(path) -> Path:
    path = Path(path)
    if not path.parent.is_dir():
        raise BadInputFileError(f"{path}: cannot write it: directory {path.parent} does not exist")
    return path


def _checked_stack(gripper2base, target2cam, station_names):
    g = check_transforms(gripper2base, "gripper2base")
    c = check_transforms(target2cam, "target2cam")
    if len(g) != len(c):
        raise BadInputError(f"{len(g)} gripper2base poses but {len(c)} target2cam poses")
    if station_names is None:
        station_names = range(len(g))
    names = [str(s) for s in station_names]
    if len(names) != len(g):
        raise BadInputError(f"{len(names)} station names for {len(g)} stations")
    return g, c, names


# -------------------------------------------------------------------------------------- JSON


def _matrix_from_rows(value, name: str, station, where: str, scale: float) -> np.ndarray:
    """A 4x4 transform from a row-major nested list of numbers, validated."""
    ok = (
        isinstance(value, list) and len(value) == 4
        and all(isinstance(row, list) and len(row) == 4 for row in value)
        and all(_is_number(v) for row in value for v in row)
    )
    if not ok:
        raise BadInputFileError(
            f"{where}: {name} of station {station} is not a 4x4 list of numbers "
            "(4 rows of 4, row-major)"
        )
    return _checked(_scaled(value, scale), name, station, where)


def _load_json(path: Path, text: str, units: str) -> PosePairs:
    data = parse_json(text, path, ": fix the file or pass the right --format")
    if not isinstance(data, list):
        raise BadInputFileError(
            f"{path}: expected a JSON list of stations ([gripper2base, target2cam] pairs or "
            f"objects), found a {type(data).__name__}"
        )
    scale = UNITS[units]
    g, c, names = [], [], []
    for k, entry in enumerate(data):
        where = f"{path}, entry {k}"
        if isinstance(entry, dict):
            missing = [key for key in FRAMES if key not in entry]
            unknown = sorted(set(entry) - {*FRAMES, "station"})
            if missing or unknown:
                raise BadInputFileError(
                    f"{where}: "
                    + "; ".join(
                        ([f"missing keys {', '.join(missing)}"] if missing else [])
                        + ([f"unknown keys {', '.join(unknown)}"] if unknown else [])
                    )
                    + ": each object needs gripper2base, target2cam and optionally station"
                )
            name = str(entry.get("station", k))
            first, second = entry["gripper2base"], entry["target2cam"]
        elif isinstance(entry, list) and len(entry) == 2:
            name = str(k)
            first, second = entry
        else:
            raise BadInputFileError(
                f"{where}: expected [gripper2base, target2cam] (two 4x4 lists) or an object with "
                "gripper2base and target2cam"
            )
        g.append(_matrix_from_rows(first, "gripper2base", name, where, scale))
        c.append(_matrix_from_rows(second, "target2cam", name, where, scale))
        names.append(name)
    return _pairs(path, g, c, names)


# ------------------------------------------------------------------------------- OpenCV YAML


def _load_opencv(path: Path, units: str) -> PosePairs:

    layout = ("expected sequences gripper2base and target2cam of 4x4 !!opencv-matrix "
              "(see hecal.calibration.posefiles.write_opencv_yaml)")
    storage = open_filestorage(path, layout)
    try:
        nodes = {}
        for name in FRAMES:
            node = storage.getNode(name)
            if node.empty() or node.isNone():
                raise BadInputFileError(f"{path}: no {name!r} sequence: {layout}")
            if not node.isSeq():
                raise BadInputFileError(f"{path}: {name!r} is not a sequence: {layout}")
            nodes[name] = node
        sizes = {name: node.size() for name, node in nodes.items()}
        if sizes["gripper2base"] != sizes["target2cam"]:
            raise BadInputFileError(
                f"{path}: {sizes['gripper2base']} gripper2base matrices but "
                f"{sizes['target2cam']} target2cam matrices: every station needs both"
            )
        n = sizes["gripper2base"]
        names = [str(i) for i in range(n)]
        names_node = storage.getNode("station_names")
        if not names_node.isNone():
            if not names_node.isSeq() or names_node.size() != n:
                raise BadInputFileError(
                    f"{path}: station_names must be a sequence of {n} strings, one per station"
                )
            names = [_node_text(names_node.at(i)) for i in range(n)]
        scale = UNITS[units]
        stacks = {}
        for name, node in nodes.items():
            stack = []
            for i in range(n):
                matrix = node.at(i).mat() if node.at(i).isMap() else None
                if matrix is None or matrix.shape != (4, 4):
                    raise BadInputFileError(
                        f"{path}: element {i} of {name} (station {names[i]}) is not a 4x4 "
                        f"!!opencv-matrix: {layout}"
                    )
                stack.append(_checked(_scaled(matrix, scale), name, names[i], str(path)))
            stacks[name] = stack
    finally:
        storage.release()
    return _pairs(path, stacks["gripper2base"], stacks["target2cam"], names)


def _node_text(node) -> str:
    if node.isString():
        return node.string()
    if node.isInt():
        return str(int(node.real()))
    return f"{node.real():g}"


def write_opencv_yaml(path, gripper2base, target2cam, station_names=None) -> Path:
    """Write stations as an OpenCV FileStorage file (the ``opencv-yaml`` layout; metres).

    Args:
        path: ``.yaml`` / ``.yml`` (YAML) or ``.xml`` (XML): OpenCV picks the syntax from it.
        gripper2base: ``(N, 4, 4)`` flange poses in the base frame (m).
        target2cam: ``(N, 4, 4)`` target poses in the camera frame (m).
        station_names: ``N`` names (default ``"0"``, ``"1"``, ...), written as ``station_names``.

    Doubles are written exactly, so :func:`load_pose_pairs` reads back the same matrices.
    """
    import cv2

    path = Path(path)
    if path.suffix.lower() not in (*_YAML_SUFFIXES, ".xml"):
        raise BadInputError(f"{path}: an OpenCV FileStorage pose file must end .yaml, .yml or .xml")
    g, c, names = _checked_stack(gripper2base, target2cam, station_names)
    _writable(path)
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not storage.isOpened():
        raise BadInputFileError(f"{path}: cannot write it (OpenCV could not open it for writing)")
    try:
        for name, stack in (("gripper2base", g), ("target2cam", c)):
            storage.startWriteStruct(name, cv2.FileNode_SEQ)
            for matrix in stack:
                storage.write("", np.ascontiguousarray(matrix, dtype=np.float64))
            storage.endWriteStruct()
        storage.startWriteStruct("station_names", cv2.FileNode_SEQ)
        for name in names:
            storage.write("", name)
        storage.endWriteStruct()
    finally:
        storage.release()
    return path


# --------------------------------------------------------------------------------- pose YAML


def natural_key(name: str) -> list:
    """Sort key that orders digit runs by value: ``2`` before ``10``, ``st2`` before ``st10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _pose_from_yaml(value, name: str, station: str, where: str, scale: float) -> np.ndarray:
    if isinstance(value, dict):
        keys = set(value)
        missing = [k for k in _QUATERNION_KEYS if k not in keys]
        unknown = sorted(map(str, keys - set(_QUATERNION_KEYS)))
        if missing or unknown:
            raise BadInputFileError(
                f"{where}: {name} "
                + "; ".join(
                    ([f"misses keys {', '.join(missing)}"] if missing else [])
                    + ([f"has unknown keys {', '.join(unknown)}"] if unknown else [])
                )
                + ": a pose mapping has exactly x, y, z, qx, qy, qz, qw"
            )
        numbers = [value[k] for k in _QUATERNION_KEYS]
        _require_numbers(numbers, name, where)
        try:
            rotation = matrix_from_quaternion([value[k] for k in ("qx", "qy", "qz", "qw")], "xyzw")
        except BadInputError as exc:
            raise BadInputFileError(f"{where}: {name}: {exc}") from None
        pose = make_transform(rotation, [value[k] * scale for k in "xyz"])
    elif isinstance(value, list) and len(value) == 6 and not any(
        isinstance(v, list) for v in value
    ):
        _require_numbers(value, name, where)
        pose = transform_from_pose_vector([*(v * scale for v in value[:3]), *value[3:]])
    elif isinstance(value, list) and len(value) == 4:
        return _matrix_from_rows(value, name, station, where, scale)
    else:
        raise BadInputFileError(
            f"{where}: {name} must be a pose vector [x, y, z, rx, ry, rz] (m, rad), a mapping "
            "with x, y, z, qx, qy, qz, qw, or a 4x4 list"
        )
    return _checked(pose, name, station, where)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _require_numbers(values, name: str, where: str) -> None:
    for v in values:
        if not _is_number(v):
            raise BadInputFileError(f"{where}: {name} has {v!r}, which is not a number")
        if not math.isfinite(v):
            raise BadInputFileError(
                f"{where}: {name} has {v!r}, which is not a finite number: re-record that station"
            )


def _load_pose_yaml(directory: Path, units: str) -> PosePairs:
    files = sorted(
        (p for p in directory.iterdir() if p.is_file() and p.suffix.lower() in _YAML_SUFFIXES),
        key=lambda p: natural_key(p.name),
    )
    if not files:
        raise BadInputFileError(
            f"{directory}: no .yaml or .yml files: pose-yaml expects one file per station with "
            "gripper2base and target2cam"
        )
    scale = UNITS[units]
    g, c, names = [], [], []
    for file in files:
        text = _read_text(file)
        data = parse_yaml(text, file)
        if not isinstance(data, dict):
            raise BadInputFileError(
                f"{file}: expected a mapping with gripper2base and target2cam, found "
                f"{type(data).__name__}"
            )
        missing = [key for key in FRAMES if key not in data]
        if missing:
            looks_single = set(_QUATERNION_KEYS) <= set(data)
            raise BadInputFileError(
                f"{file}: no {' or '.join(missing)}: "
                + ("it holds a single pose; " if looks_single else "")
                + "each station file needs gripper2base and target2cam"
            )
        name = str(data.get("station", file.stem))
        g.append(_pose_from_yaml(data["gripper2base"], "gripper2base", name, str(file), scale))
        c.append(_pose_from_yaml(data["target2cam"], "target2cam", name, str(file), scale))
        names.append(name)
    return _pairs(directory, g, c, names)


__all__ = [
    "CSV_HEADER",
    "FORMATS",
    "PosePairs",
    "detect_format",
    "load_pose_pairs",
    "natural_key",
    "write_opencv_yaml",
    "write_pose_csv",
]
