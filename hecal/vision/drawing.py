"""A target's printed shapes (mm, in the pattern frame, y down) and its texture at a given resolution.

The shapes are what :mod:`hecal.outputs.printing` writes to SVG and PDF and what the renderer
(:mod:`hecal.fakes.render`) textures the target with (via :func:`texture_image`, filled at
sub-pixel precision and area-averaged), so a printed board and a rendered one are the same board.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hecal.errors import BadInputError
from hecal.vision.targets import TargetSpec, load_target


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle (mm): top-left ``(x_mm, y_mm)``, y down."""

    x_mm: float
    y_mm: float
    w_mm: float
    h_mm: float

    def moved(self, dx_mm: float, dy_mm: float) -> Rect:
        return Rect(self.x_mm + dx_mm, self.y_mm + dy_mm, self.w_mm, self.h_mm)


@dataclass(frozen=True)
class Circle:
    """A filled circle (mm): centre ``(cx_mm, cy_mm)``, radius ``r_mm``."""

    cx_mm: float
    cy_mm: float
    r_mm: float

    def moved(self, dx_mm: float, dy_mm: float) -> Circle:
        return Circle(self.cx_mm + dx_mm, self.cy_mm + dy_mm, self.r_mm)


@dataclass(frozen=True)
class Marker:
    """One ArUco/AprilTag marker: its id, its outer square and its black cells (row runs)."""

    id: int
    outline: Rect
    cells: tuple[Rect, ...]

    def moved(self, dx_mm: float, dy_mm: float) -> Marker:
        return Marker(self.id, self.outline.moved(dx_mm, dy_mm), tuple(c.moved(dx_mm, dy_mm) for c in self.cells))


@dataclass(frozen=True)
class TargetShapes:
    """The printed pattern as vector shapes in the pattern frame (mm, origin top-left, y down)."""

    width_mm: float
    height_mm: float
    squares: tuple[Rect, ...] = ()
    markers: tuple[Marker, ...] = ()
    circles: tuple[Circle, ...] = ()

    def moved(self, dx_mm: float, dy_mm: float) -> TargetShapes:
        return TargetShapes(
            self.width_mm, self.height_mm,
            tuple(s.moved(dx_mm, dy_mm) for s in self.squares),
            tuple(m.moved(dx_mm, dy_mm) for m in self.markers),
            tuple(c.moved(dx_mm, dy_mm) for c in self.circles),
        )


def target_shapes(spec) -> TargetShapes:
    """The vector shapes of ``spec``'s pattern (see the module docstring for the frame)."""
    spec = load_target(spec)
    lo, _ = spec.pattern_bounds_opencv
    width_mm, height_mm = (float(v) * 1e3 for v in spec.pattern_size_m)
    if spec.type == "chessboard":
        s = spec.square_size_m * 1e3
        squares = tuple(
            Rect(i * s, j * s, s, s)
            for j in range(spec.rows) for i in range(spec.columns) if (i + j) % 2 == 0
        )
        return TargetShapes(width_mm, height_mm, squares=squares)
    if spec.type in ("circles", "asymmetric-circles"):
        centres = feature_positions_mm(spec)
        r = spec.circle_diameter_m / 2 * 1e3
        return TargetShapes(width_mm, height_mm, circles=tuple(Circle(float(x), float(y), r) for x, y in centres))
    markers = _markers(spec, lo)
    squares = ()
    if spec.type == "charuco":
        s = spec.square_size_m
        holding = set()
        for corners in spec.board.getObjPoints():
            centre = np.asarray(corners, dtype=float).reshape(-1, 3)[:, :2].mean(axis=0) - lo
            holding.add(tuple(int(v) for v in np.floor(centre / s)))
        s_mm = s * 1e3
        squares = tuple(
            Rect(i * s_mm, j * s_mm, s_mm, s_mm)
            for j in range(spec.rows) for i in range(spec.columns) if (i, j) not in holding
        )
    return TargetShapes(width_mm, height_mm, squares=squares, markers=markers)


def texture_image(spec, pixels_per_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``spec``'s pattern with its margin as a grey ``uint8`` image at ``pixels_per_m``.

    Anti-aliased by exact area coverage: every pixel's grey level is the fraction of it that the
    shapes of :func:`target_shapes` leave white. Rectangles (squares, marker cells) are covered
    exactly (separable overlaps of pixel and rectangle); circles by the distance of the pixel
    centre to the rim, ``clip(r - d + 1/2, 0, 1)``, which is exact to well under 1/100 px for
    circles many pixels wide. Returns ``(image, corner_xy)``: the target-frame xy (m) of the outer
    corner of pixel (0, 0) (see :meth:`TargetSpec.texture`).
    """
    spec = load_target(spec)
    if not np.isfinite(pixels_per_m) or pixels_per_m <= 0:
        raise BadInputError(f"pixels_per_m = {pixels_per_m!r} must be a positive number")
    shapes = target_shapes(spec)
    margin_mm = spec.margin_m * 1e3
    px_per_mm = pixels_per_m / 1e3
    width = int(math.ceil(round((shapes.width_mm + 2 * margin_mm) * px_per_mm, 6)))
    height = int(math.ceil(round((shapes.height_mm + 2 * margin_mm) * px_per_mm, 6)))
    ink = np.zeros((height, width), np.float32)

    def overlap(lo: float, hi: float, size: int):
        first, last = max(int(math.floor(lo)), 0), min(int(math.ceil(hi)), size)
        cells = np.arange(first, last)
        return first, np.clip(np.minimum(cells + 1, hi) - np.maximum(cells, lo), 0.0, 1.0)

    rects = list(shapes.squares) + [cell for marker in shapes.markers for cell in marker.cells]
    for r in rects:
        u0, cover_x = overlap((r.x_mm + margin_mm) * px_per_mm, (r.x_mm + r.w_mm + margin_mm) * px_per_mm, width)
        v0, cover_y = overlap((r.y_mm + margin_mm) * px_per_mm, (r.y_mm + r.h_mm + margin_mm) * px_per_mm, height)
        ink[v0:v0 + len(cover_y), u0:u0 + len(cover_x)] += np.outer(cover_y, cover_x)
    for c in shapes.circles:
        cx, cy, radius = (c.cx_mm + margin_mm) * px_per_mm, (c.cy_mm + margin_mm) * px_per_mm, c.r_mm * px_per_mm
        u0, v0 = max(int(cx - radius - 2), 0), max(int(cy - radius - 2), 0)
        u1, v1 = min(int(cx + radius + 3), width), min(int(cy + radius + 3), height)
        uu, vv = np.meshgrid(np.arange(u0, u1) + 0.5, np.arange(v0, v1) + 0.5)
        ink[v0:v1, u0:u1] += np.clip(radius - np.hypot(uu - cx, vv - cy) + 0.5, 0.0, 1.0)
    image = np.round(255.0 * (1.0 - np.clip(ink, 0.0, 1.0))).astype(np.uint8)
    lo, _ = spec.pattern_bounds_opencv
    corner = spec.opencv_to_target(np.array([lo[0] - spec.margin_m, lo[1] - spec.margin_m, 0.0]))
    return image, corner[:2]


def marker_cells(spec: TargetSpec, marker_id: int) -> np.ndarray:
    """``(n, n)`` bool, True for black: marker ``marker_id``'s cells, one-cell black border included."""
    dictionary = spec.aruco_dictionary
    n = dictionary.markerSize + 2
    image = dictionary.generateImageMarker(int(marker_id), n, borderBits=1)
    return np.asarray(image) < 128


def _markers(spec: TargetSpec, lo: np.ndarray) -> tuple[Marker, ...]:
    board = spec.board
    ids = np.asarray(board.getIds()).ravel()
    markers = []
    for marker_id, corners in zip(ids, board.getObjPoints()):
        corners = (np.asarray(corners, dtype=float).reshape(-1, 3)[:, :2] - lo) * 1e3
        cells = marker_cells(spec, marker_id)
        n = cells.shape[0]
        origin, along_u, along_v = corners[0], (corners[1] - corners[0]) / n, (corners[3] - corners[0]) / n
        if abs(along_u[0] * along_u[1]) > 1e-9 or abs(along_v[0] * along_v[1]) > 1e-9:
            raise BadInputError(f"marker {marker_id} of the board is not axis-aligned: cannot print it")

        frame = (origin, along_u, along_v)
        runs = []
        for v, row in enumerate(cells):
            u = 0
            while u < n:
                if row[u]:
                    start = u
                    while u < n and row[u]:
                        u += 1
                    runs.append(_cell_box(frame, start, v, u, v + 1))
                else:
                    u += 1
        markers.append(Marker(int(marker_id), _cell_box(frame, 0, 0, n, n), tuple(runs)))
    return tuple(markers)


def _cell_box(frame, u0, v0, u1, v1) -> Rect:
    """The page rectangle of marker cells ``[u0, u1) x [v0, v1)`` (u along a row, v down the rows)."""
    origin, along_u, along_v = frame
    pts = np.array([origin + u * along_u + v * along_v for u in (u0, u1) for v in (v0, v1)])
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    return Rect(float(x0), float(y0), float(x1 - x0), float(y1 - y0))


def feature_positions_mm(spec, layout=None) -> np.ndarray:
    """``(K, 2)`` where feature ``k`` (``object_points[k]``) is printed: mm in the pattern frame, or
    on the page (from its top-left corner, y down) with ``layout`` (a :class:`hecal.outputs.printing.PageLayout`)."""
    spec = load_target(spec)
    lo, _ = spec.pattern_bounds_opencv
    lo_target = spec.opencv_to_target(np.array([lo[0], lo[1], 0.0]))[:2]
    xy = (spec.object_points[:, :2] - lo_target) * 1e3
    if layout is not None:
        xy = xy + [layout.pattern_x_mm, layout.pattern_y_mm]
    return xy
