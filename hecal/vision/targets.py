"""Calibration targets: a small YAML spec, validated, and its OpenCV board and geometry.

A spec file (all lengths in metres, names say so)::

    type: charuco              # charuco (default) | chessboard | circles | asymmetric-circles
                               # | aruco-grid | apriltag-grid
    columns: 5                 # along the target's x: squares (charuco, chessboard), circles,
    rows: 7                    # or markers (grids); rows along y
    square_size_m: 0.036195    # charuco / chessboard square; circle-grid centre spacing (for the
                               # asymmetric grid: within a row; rows are half of it apart)
    marker_size_m: 0.018256    # charuco marker side; grid marker side
    marker_separation_m: 0.01  # grids only: gap between markers
    circle_diameter_m: 0.02    # circle grids only (for printing and rendering)
    dictionary: DICT_6X6_250   # any cv2.aruco DICT_* name; apriltag-grid defaults to DICT_APRILTAG_36h11
    legacy_pattern: false      # charuco boards made by OpenCV < 4.6 with an even number of rows
    origin: corner             # corner: OpenCV's board frame; center: the board's centre
    margin_m: 0.01             # white border around the pattern (printing and rendering)

Target frame (``target`` in ``target2cam``): OpenCV's board frame, x along the columns, y along
the rows, z into the board, so a camera sees the printed side from negative z. With
``origin: corner`` the origin is OpenCV's (the board's outer corner for charuco and grids, the
first inner corner for a chessboard, the first circle's centre for circle grids); with
``origin: center`` it is shifted to the pattern's centre, axes unchanged.

Object points: every detectable feature has an integer id and a 3-D point in the target frame,
``object_points[id]`` ``(K, 3)`` metres; charuco ids are OpenCV's inner-corner ids, grid ids are
marker ids times 4 plus the corner index.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
import yaml

from hecal.errors import BadInputError, BadInputFileError
from hecal.fileio import read_yaml_file
from hecal.vision.target_types import ORIGINS, TARGET_TYPES

#: The most squares, circles or markers along one side of a target. Checked from the spec, before
#: any feature point, shape or image is made, so a mistyped size is one line instead of a MemoryError.
MAX_GRID_SIDE = 200
#: The largest printed pattern side (m): a target larger than this is not one a cell is calibrated with.
MAX_PATTERN_SIDE_M = 5.0
_KNOWN_KEYS = {
    "type", "columns", "rows", "square_size_m", "marker_size_m", "marker_separation_m",
    "circle_diameter_m", "dictionary", "legacy_pattern", "origin", "margin_m", "name",
}


@dataclass(frozen=True)
class TargetSpec:
    """A calibration target. Lengths in metres; see the module docstring for the fields."""

    type: str = "charuco"
    columns: int = 5
    rows: int = 7
    square_size_m: float = 0.04
    marker_size_m: float | None = None
    marker_separation_m: float | None = None
    circle_diameter_m: float | None = None
    dictionary: str | None = None
    legacy_pattern: bool = False
    origin: str = "corner"
    margin_m: float = 0.01
    name: str = field(default="", compare=False)

    def __post_init__(self):
        _validate(self)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: dict, source: str = "target spec") -> TargetSpec:
        if not isinstance(data, dict):
            raise BadInputFileError(f"{source}: expected a mapping of target fields, got {type(data).__name__}")
        unknown = sorted(set(data) - _KNOWN_KEYS)
        if unknown:
            hint = ""
            if any(k.endswith("_mm") or k in ("square_size", "marker_size") for k in unknown):
                hint = " (lengths are given in metres, as square_size_m)"
            raise BadInputFileError(
                f"{source}: unknown field(s) {', '.join(unknown)}{hint}; known: {', '.join(sorted(_KNOWN_KEYS))}"
            )
        try:
            return cls(**data)
        except BadInputError as exc:
            raise BadInputFileError(f"{source}: {exc}") from None
        except TypeError as exc:
            raise BadInputFileError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path) -> TargetSpec:
        """Read a spec from a YAML file (errors name the file)."""
        path = Path(path)
        data = read_yaml_file(path, "a target spec (YAML)", "give type, columns, rows, square_size_m, ...",
                              missing="target spec")
        spec = cls.from_dict(data, str(path))
        return spec if spec.name else TargetSpec(**{**asdict(spec), "name": path.stem})

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None and k != "name"}

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False), encoding="utf-8")
        return path

    # ------------------------------------------------------------------ OpenCV objects
    @property
    def is_aruco(self) -> bool:
        """True for targets detected through ArUco markers (charuco and marker grids)."""
        return self.type in ("charuco", "aruco-grid", "apriltag-grid")

    @cached_property
    def aruco_dictionary(self):
        """The ``cv2.aruco.Dictionary`` of a marker target (None for chessboards and circles)."""
        if not self.is_aruco:
            return None
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary_name))

    @property
    def dictionary_name(self) -> str:
        if self.dictionary:
            return self.dictionary
        return "DICT_APRILTAG_36h11" if self.type == "apriltag-grid" else "DICT_6X6_250"

    @cached_property
    def board(self):
        """``cv2.aruco.CharucoBoard`` / ``GridBoard`` for marker targets, else None."""
        if self.type == "charuco":
            board = cv2.aruco.CharucoBoard(
                (self.columns, self.rows), self.square_size_m, self.marker_size_m, self.aruco_dictionary
            )
            board.setLegacyPattern(bool(self.legacy_pattern))
            return board
        if self.type in ("aruco-grid", "apriltag-grid"):
            return cv2.aruco.GridBoard(
                (self.columns, self.rows), self.marker_size_m, self.marker_separation_m, self.aruco_dictionary
            )
        return None

    # ------------------------------------------------------------------ geometry
    @cached_property
    def _origin_offset(self) -> np.ndarray:
        """Translation (m) from OpenCV's board origin to this spec's origin."""
        if self.origin == "corner":
            return np.zeros(3)
        lo, hi = self.pattern_bounds_opencv
        return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])

    @property
    def pattern_bounds_opencv(self) -> tuple[np.ndarray, np.ndarray]:
        """(min xy, max xy) of the printed pattern in OpenCV's board frame (m), without margin."""
        s = self.square_size_m
        if self.type == "charuco":
            return np.zeros(2), np.array([self.columns * s, self.rows * s])
        if self.type == "chessboard":
            return np.array([-s, -s]), np.array([(self.columns - 1) * s, (self.rows - 1) * s])
        if self.type in ("aruco-grid", "apriltag-grid"):
            m, g = self.marker_size_m, self.marker_separation_m
            return np.zeros(2), np.array([self.columns * (m + g) - g, self.rows * (m + g) - g])
        r = self.circle_diameter_m / 2
        pts = self._feature_points_opencv
        return pts[:, :2].min(axis=0) - r, pts[:, :2].max(axis=0) + r

    @property
    def pattern_size_m(self) -> np.ndarray:
        """Width and height (m) of the printed pattern, margin excluded."""
        lo, hi = self.pattern_bounds_opencv
        return hi - lo

    @cached_property
    def _feature_points_opencv(self) -> np.ndarray:
        """``(K, 3)`` feature points in OpenCV's board frame, index = feature id."""
        s = self.square_size_m
        if self.type == "charuco":
            return np.asarray(self.board.getChessboardCorners(), dtype=float).reshape(-1, 3)
        if self.type == "chessboard":
            ii, jj = np.meshgrid(np.arange(self.columns - 1), np.arange(self.rows - 1))
            return np.stack([ii.ravel() * s, jj.ravel() * s, np.zeros(ii.size)], axis=1)
        if self.type == "circles":
            ii, jj = np.meshgrid(np.arange(self.columns), np.arange(self.rows))
            return np.stack([ii.ravel() * s, jj.ravel() * s, np.zeros(ii.size)], axis=1)
        if self.type == "asymmetric-circles":
            # OpenCV's asymmetric grid: `columns` circles per row, every other row shifted by s/2;
            # rows are s/2 apart (points_per_row = columns, pattern size (columns, rows)).
            pts = [((2 * j + i % 2) * s / 2, i * s / 2, 0.0) for i in range(self.rows) for j in range(self.columns)]
            return np.array(pts, dtype=float)
        obj = self.board.getObjPoints()
        return np.asarray(obj, dtype=float).reshape(-1, 3)

    @cached_property
    def object_points(self) -> np.ndarray:
        """``(K, 3)`` feature points in the target frame (m); row ``k`` is feature id ``k``."""
        return self._feature_points_opencv - self._origin_offset

    def opencv_to_target(self, points_opencv: np.ndarray) -> np.ndarray:
        """Points ``(..., 3)`` from OpenCV's board frame into this spec's target frame."""
        return np.asarray(points_opencv, dtype=float) - self._origin_offset

    @property
    def feature_count(self) -> int:
        return len(self.object_points)

    @property
    def min_features(self) -> int:
        """Fewest features a usable detection must have (a pose needs >= 4 non-collinear)."""
        return 6 if self.type in ("charuco", "aruco-grid", "apriltag-grid") else self.feature_count

    # ------------------------------------------------------------------ appearance
    def describe(self) -> str:
        kind = {"charuco": "ChArUco", "chessboard": "chessboard", "circles": "circle grid",
                "asymmetric-circles": "asymmetric circle grid", "aruco-grid": "ArUco grid",
                "apriltag-grid": "AprilTag grid"}[self.type]
        text = f"{kind} {self.columns}x{self.rows}"
        if self.type in ("aruco-grid", "apriltag-grid"):
            return (f"{text}, marker {self.marker_size_m * 1e3:.2f} mm, gap "
                    f"{self.marker_separation_m * 1e3:.2f} mm, {self.dictionary_name}")
        word = "square" if self.type in ("charuco", "chessboard") else "spacing"
        text += f", {word} {self.square_size_m * 1e3:.2f} mm"
        if self.type == "charuco":
            text += f", marker {self.marker_size_m * 1e3:.2f} mm, {self.dictionary_name}"
        if self.type in ("circles", "asymmetric-circles"):
            text += f", circle {self.circle_diameter_m * 1e3:.2f} mm"
        return text


def _validate(spec: TargetSpec) -> None:
    if spec.type not in TARGET_TYPES:
        raise BadInputError(f"target type {spec.type!r} is unknown: use one of {', '.join(TARGET_TYPES)}")
    if spec.origin not in ORIGINS:
        raise BadInputError(f"target origin {spec.origin!r} is unknown: use 'corner' or 'center'")
    for name in ("columns", "rows"):
        value = getattr(spec, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 2:
            raise BadInputError(f"target {name} = {value!r} must be a whole number >= 2")
        if value > MAX_GRID_SIDE:
            raise BadInputError(f"target {name} = {value} is more than {MAX_GRID_SIDE}: no printed target has that "
                                f"many; give at most {MAX_GRID_SIDE}")
    if spec.type == "chessboard" and (spec.columns < 3 or spec.rows < 3):
        raise BadInputError("a chessboard needs at least 3x3 squares (2x2 inner corners)")
    if spec.type == "charuco" and spec.columns * spec.rows < 6:
        raise BadInputError("a ChArUco board needs at least 6 squares")
    required = {"square_size_m": spec.square_size_m}
    if spec.type == "charuco":
        required["marker_size_m"] = spec.marker_size_m
    if spec.type in ("aruco-grid", "apriltag-grid"):
        required = {"marker_size_m": spec.marker_size_m, "marker_separation_m": spec.marker_separation_m}
    if spec.type in ("circles", "asymmetric-circles"):
        required["circle_diameter_m"] = spec.circle_diameter_m
    for name, value in required.items():
        if value is None:
            raise BadInputError(f"a {spec.type} target needs {name}")
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value) or value <= 0:
            raise BadInputError(f"target {name} = {value!r} must be a positive length in metres")
        if value > 1.0:
            raise BadInputError(
                f"target {name} = {value:g} is more than a metre: lengths are metres (did you give millimetres?)"
            )
    side = _pattern_side_m(spec)
    if side > MAX_PATTERN_SIDE_M:
        raise BadInputError(
            f"the pattern would be {side:.3g} m across, more than {MAX_PATTERN_SIDE_M:g} m: use fewer columns or "
            "rows, or smaller squares or markers (lengths are metres)"
        )
    if spec.type == "charuco" and spec.marker_size_m >= spec.square_size_m:
        raise BadInputError(
            f"marker_size_m ({spec.marker_size_m:g}) must be smaller than square_size_m ({spec.square_size_m:g})"
        )
    if spec.type in ("circles", "asymmetric-circles"):
        spacing = spec.square_size_m / (2 if spec.type == "asymmetric-circles" else 1)
        if spec.circle_diameter_m >= spacing * (1.42 if spec.type == "asymmetric-circles" else 1.0):
            raise BadInputError("circle_diameter_m is too large for the spacing: the circles would touch")
    margin = spec.margin_m
    if not isinstance(margin, (int, float)) or isinstance(margin, bool) or not np.isfinite(margin) or margin < 0:
        raise BadInputError(f"margin_m = {margin!r} must be >= 0 (metres)")
    if not isinstance(spec.legacy_pattern, (bool, np.bool_)):
        raise BadInputError(f"legacy_pattern = {spec.legacy_pattern!r} must be true or false")
    if spec.dictionary is not None and not isinstance(spec.dictionary, str):
        raise BadInputError(f"dictionary = {spec.dictionary!r} must be a cv2.aruco DICT_* name (e.g. DICT_6X6_250)")
    if not isinstance(spec.name, str):
        raise BadInputError(f"name = {spec.name!r} must be text")
    if spec.is_aruco:
        name = spec.dictionary_name
        if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
            raise BadInputError(f"dictionary {name!r} is not an OpenCV ArUco dictionary (e.g. DICT_6X6_250)")
        markers = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
        needed = spec.columns * spec.rows // (2 if spec.type == "charuco" else 1)
        if needed > markers:
            raise BadInputError(f"{name} has {markers} markers but the board needs {needed}: use a larger dictionary")


def _pattern_side_m(spec: TargetSpec) -> float:
    """The longer side (m) of the pattern, from the spec's numbers alone (nothing allocated); an upper
    bound of :attr:`TargetSpec.pattern_size_m` within a circle's diameter."""
    if spec.type in ("aruco-grid", "apriltag-grid"):
        pitch = spec.marker_size_m + spec.marker_separation_m
    else:
        pitch = spec.square_size_m
    return max(spec.columns, spec.rows) * pitch + (spec.circle_diameter_m or 0.0)


def load_target(spec) -> TargetSpec:
    """A :class:`TargetSpec` from a spec, a path to a YAML file, or a dict."""
    if isinstance(spec, TargetSpec):
        return spec
    if isinstance(spec, dict):
        return TargetSpec.from_dict(spec)
    return TargetSpec.load(spec)
