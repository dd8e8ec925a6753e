"""Finding a calibration target in a frame: image points, object points and feature ids.

:func:`detect_target` takes a frame (BGR or grey ``uint8``, any resolution) and a
:class:`~hecal.vision.targets.TargetSpec` and returns a :class:`Detection`: the sub-pixel image position
(px, in the distorted image as the camera delivers it) of every feature found, its id and its
point in the target frame (m). ChArUco boards and marker grids may be seen partially.

Patterns that look the same turned (a circle grid, 180 deg; a chessboard whose square counts are
both odd or both even; and 90 deg for the square ones) cannot say which of their corners is the
printed top-left one. Of the numberings they allow, hecal takes the one whose x axis points most
to the right of the image, so ``target2cam`` is that of the target as printed (origin top-left,
the information block below) whenever the camera's roll to the print is within 90 deg (45 deg
for the square ones). Asymmetric circle grids need an odd number of rows (OpenCV's 4 x 11): with
an even number, ``cv2.findCirclesGrid`` numbers about half the views' rows in swapped pairs (a
mirrored grid, whose pose fails the RMS check).

Corners (``corners=``): ``accurate`` finds chessboards with ``findChessboardCornersSB`` (exhaustive,
with its accuracy flag) on the full frame; ``fast`` finds them with the classic
``findChessboardCorners`` on a copy reduced to at most :data:`CHESSBOARD_SEARCH_WIDTH` px, then refines
each corner with ``cornerSubPix`` on the full frame (falling back to ``accurate`` when the coarse find
fails). ChArUco boards are found alike in both modes: the markers' corners are not refined (only the
start of the interpolation), ``detectBoard`` interpolates and refines the ChArUco corners, and
:func:`hecal.vision.corners.refine_on_target_plane` refines them again on the board's plane, where
the window neither depends on the view's tilt nor reaches the markers (the corners' median error
0.027 against 0.044 px for plain ``detectBoard``, the pose's median rotation error half of plain
OpenCV's). benchmarks/detection.py measures the modes against the renderer's truth.

Speed: on large frames ArUco markers are searched on a downscaled copy (their corners are then
refined at full resolution); ChArUco corners are interpolated from the markers and refined on the
full-resolution image, so accuracy is that of the full frame. The copy is
reduced by a whole factor where one fits (``INTER_AREA``'s block-average fast path, ~30x faster than
a fractional ``INTER_AREA``: 0.07 against 2.2 ms at 1920 x 1080). Each search first thresholds at
one adaptive-threshold window (13 px) and keeps that if it finds every marker of the board; else it
runs OpenCV's three-window search (3, 13, 23 px) as before. A whole board in view costs one
threshold pass instead of three; a partial one pays the quick pass on top (~1 ms at 1000 px).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hecal.errors import BadInputError, BadInputFileError, TargetNotFoundError
from hecal.vision.corners import refine_on_target_plane
from hecal.vision.targets import TargetSpec

#: Frames wider than this (px) are downscaled for the marker search.
MARKER_SEARCH_WIDTH = 1000
#: Markers found downscaled with a side under this (px) may mean smaller ones were lost.
SMALL_MARKER_PX = 28.0
#: The one adaptive-threshold window (px) of the quick first search (OpenCV's middle one).
QUICK_WINDOW_PX = 13
#: How corners are found: ``fast`` (a coarse find on a downscaled copy, then ``cornerSubPix`` at
#: full size) or ``accurate`` (OpenCV's sector-based chessboard detector at full size).
CORNER_MODES = ("fast", "accurate")
#: ``fast`` chessboards: the coarse find runs on a copy reduced by a whole factor to at most this width (px).
CHESSBOARD_SEARCH_WIDTH = 1000


@dataclass
class Detection:
    """The features of one target found in one frame.

    Attributes:
        ids: ``(K,)`` feature ids (rows of ``target.object_points``).
        image_points: ``(K, 2)`` px, sub-pixel, in the frame as delivered (with distortion).
        object_points: ``(K, 3)`` m, the same features in the target frame.
        image_size: ``(width, height)`` px of the frame.
        markers: ArUco markers found (0 for chessboards and circle grids).
    """

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    image_size: tuple[int, int]
    markers: int = 0

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def coverage(self) -> float:
        """Fraction of the image inside the convex hull of the features (0..1)."""
        if len(self) < 3:
            return 0.0
        hull = cv2.convexHull(self.image_points.astype(np.float32))
        return float(cv2.contourArea(hull)) / float(self.image_size[0] * self.image_size[1])


def as_grey(frame) -> np.ndarray:
    """A ``uint8`` grey image from a BGR, BGRA or grey frame; errors say what was given."""
    image = np.asarray(frame)
    if image.dtype != np.uint8:
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        else:
            raise BadInputError(f"frame has dtype {image.dtype}: expected 8-bit (uint8) pixels")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise BadInputError(f"frame has shape {image.shape}: expected (H, W) grey or (H, W, 3) BGR")


def read_frame(path) -> np.ndarray:
    """Read an image file as grey ``uint8`` (one-line error when it cannot be read)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise BadInputFileError(f"{path}: not a readable image (PNG, JPEG, TIFF, BMP)")
    return as_grey(image)


class TargetDetector:
    """Detects one target type; reuse it across frames (it keeps OpenCV's detector objects)."""

    def __init__(self, target: TargetSpec, marker_search_width: int = MARKER_SEARCH_WIDTH,
                 corners: str = "accurate"):
        if corners not in CORNER_MODES:
            raise BadInputError(f"corners {corners!r}: give one of {', '.join(CORNER_MODES)}")
        self.target = target
        self.marker_search_width = marker_search_width
        self.corners = corners
        if target.is_aruco:
            # (quick, full) searches of the frame itself, with OpenCV's minimum marker perimeter
            # (3 % of the larger side: 14 px markers at 1920 px, which decode), and of the
            # downscaled copy, where contours under 5 % of its side (12 px markers there) are left
            # to the full-frame search that small markers trigger.
            self._aruco = (_aruco_detector(target, 0.03, quick=True), _aruco_detector(target, 0.03))
            self._aruco_small = (_aruco_detector(target, 0.05, quick=True), _aruco_detector(target, 0.05))
            self._board_ids = frozenset(int(i) for i in np.asarray(target.board.getIds()).ravel())
        if target.type == "charuco":
            self._charuco = cv2.aruco.CharucoDetector(target.board)
        self._turns = _symmetric_turns(target)

    def __call__(self, frame) -> Detection:
        return self.detect(frame)

    def detect(self, frame) -> Detection:
        """Features of the target in ``frame``; raises :class:`TargetNotFoundError` if none."""
        grey = as_grey(frame)
        size = (grey.shape[1], grey.shape[0])
        kind = self.target.type
        if kind == "charuco":
            ids, points, markers = self._detect_charuco(grey)
        elif kind in ("aruco-grid", "apriltag-grid"):
            ids, points, markers = self._detect_grid(grey)
        elif kind == "chessboard":
            ids, points, markers = self._detect_chessboard(grey)
        else:
            ids, points, markers = self._detect_circles(grey)
        if len(ids) < self.target.min_features:
            raise TargetNotFoundError(
                f"{self.target.describe()}: {len(ids)} feature(s) found, {self.target.min_features} needed"
                + (f" ({markers} marker(s) seen)" if self.target.is_aruco else "")
                + ": check that the target is in view, in focus and well lit, and that the spec matches it"
            )
        order = np.argsort(ids)
        ids, points = ids[order], points[order]
        return Detection(ids, points, self.target.object_points[ids], size, markers)

    # ------------------------------------------------------------------ marker targets
    def _markers(self, grey):
        """ArUco marker corners at full resolution.

        Large frames are searched downscaled first; if that finds fewer markers than the board
        has and the ones it found are small there (so others may have been lost to the scale),
        the full frame is searched. Corners are refined with ``cornerSubPix`` on the full frame.
        """
        small, scale = self._search_copy(grey)
        if scale != 1.0:
            corners, ids = self._search(small, self._aruco_small)
            found = 0 if ids is None else len(ids)
            side = np.median([np.linalg.norm(c[0, 0] - c[0, 1]) for c in corners]) if found else 0.0
            if found < self._board_markers and side < SMALL_MARKER_PX:
                scale = 1.0
        if scale == 1.0:
            corners, ids = self._search(grey, self._aruco)
        if ids is None or len(ids) == 0:
            return [], None
        stacked = np.concatenate(corners, axis=1).reshape(-1, 1, 2).astype(np.float32)
        if scale != 1.0:
            stacked = (stacked + 0.5) / scale - 0.5  # pixel centres: full = (small + 0.5) / s - 0.5
        if self.target.type == "charuco":  # the ChArUco corners are refined, not the markers'
            return tuple(stacked.reshape(-1, 1, 4, 2)), ids
        side = np.median(np.linalg.norm(stacked[0::4] - stacked[1::4], axis=2))
        window = int(np.clip(side / 10, 2, 8))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        cv2.cornerSubPix(grey, stacked, (window, window), (-1, -1), criteria)
        return tuple(stacked.reshape(-1, 1, 4, 2)), ids

    def _search(self, image, detectors):
        """``(corners, ids)`` of ``detectMarkers``: the quick one-window search, kept when it finds
        every marker of the board, else OpenCV's three-window search."""
        quick, full = detectors
        corners, ids, _ = quick.detectMarkers(image)
        if ids is not None and self._board_ids.issubset(ids.ravel().tolist()):
            return corners, ids
        corners, ids, _ = full.detectMarkers(image)
        return corners, ids

    def _search_copy(self, grey) -> tuple[np.ndarray, float]:
        """The frame reduced for the marker search, and its scale (1.0: the frame itself).

        Frames up to 1.25 x ``marker_search_width`` are searched as they are. Wider ones are first
        reduced by the whole factor ``k = int(width / (0.95 marker_search_width))`` if ``k >= 2``
        (cropped to a multiple of ``k``, each small pixel the mean of a k x k block), then, if still
        wider than 1.25 x ``marker_search_width``, resampled to it: bilinearly for a mild reduction
        (to 0.7 or more: 0.25 against 1.3 ms for ``INTER_AREA`` at 1280 x 800, markers found alike),
        by area below that, where bilinear sampling would skip pixels. Either way the centre of
        small pixel ``j`` is at full pixel ``(j + 0.5) / scale - 0.5``.
        """
        width = grey.shape[1]
        if width <= self.marker_search_width * 1.25:
            return grey, 1.0
        small, scale = grey, 1.0
        k = int(width / (0.95 * self.marker_search_width))
        if k >= 2:
            h, w = grey.shape[0] // k, width // k
            small = cv2.resize(grey[: h * k, : w * k], (w, h), interpolation=cv2.INTER_AREA)
            scale = 1.0 / k
        if small.shape[1] > self.marker_search_width * 1.25:
            fraction = self.marker_search_width / small.shape[1]
            interpolation = cv2.INTER_LINEAR if fraction >= 0.7 else cv2.INTER_AREA
            small = cv2.resize(small, None, fx=fraction, fy=fraction, interpolation=interpolation)
            scale *= fraction
        return small, scale

    @property
    def _board_markers(self) -> int:
        return len(self._board_ids)

    def _detect_charuco(self, grey):
        corners, marker_ids = self._markers(grey)
        if marker_ids is None:
            return np.zeros(0, int), np.zeros((0, 2)), 0
        # detectBoard interpolates the chessboard corners from the markers and refines them with
        # cornerSubPix on the full-resolution frame; they are then refined again on the target plane
        # (hecal.vision.corners: cornerSubPix's square image window is biased at steep views).
        ch_corners, ch_ids, _, _ = self._charuco.detectBoard(
            grey, markerCorners=tuple(corners), markerIds=marker_ids
        )
        if ch_ids is None or len(ch_ids) == 0:
            return np.zeros(0, int), np.zeros((0, 2)), len(marker_ids)
        ids = ch_ids.ravel().astype(int)
        t = self.target
        points = refine_on_target_plane(grey, ch_corners.reshape(-1, 2).astype(float), t.object_points[ids, :2],
                                        t.square_size_m, (t.square_size_m - t.marker_size_m) / 2)
        return ids, points, len(marker_ids)

    def _detect_grid(self, grey):
        corners, marker_ids = self._markers(grey)
        if marker_ids is None:
            return np.zeros(0, int), np.zeros((0, 2)), 0
        board_ids = set(int(i) for i in np.asarray(self.target.board.getIds()).ravel())
        index = {int(m): k for k, m in enumerate(np.asarray(self.target.board.getIds()).ravel())}
        ids, points = [], []
        for c, m in zip(corners, marker_ids.ravel()):
            if int(m) not in board_ids:
                continue
            ids.extend(4 * index[int(m)] + np.arange(4))
            points.append(c.reshape(4, 2))
        if not ids:
            return np.zeros(0, int), np.zeros((0, 2)), 0
        return np.asarray(ids, int), np.concatenate(points).astype(float), len(points)

    # ------------------------------------------------------------------ classic patterns
    def _detect_chessboard(self, grey):
        size = (self.target.columns - 1, self.target.rows - 1)
        points = self._chessboard_fast(grey, size) if self.corners == "fast" else None
        if points is None:
            points = self._chessboard_accurate(grey, size)
        if points is None:
            return np.zeros(0, int), np.zeros((0, 2)), 0
        if self._starts_on_white(grey, points, size[0]):
            points = points[::-1]  # the same grid numbered from the opposite corner
        return self._upright_ids(points), points, 0

    @staticmethod
    def _chessboard_fast(grey, size) -> np.ndarray | None:
        """``(K, 2)`` corners: the classic finder (then the sector-based one) on a copy reduced by a
        whole factor, then ``cornerSubPix`` on the full frame in a window of 0.4 squares (3-15 px half-side); None
        when the copy shows no board."""
        k = int(np.ceil(grey.shape[1] / CHESSBOARD_SEARCH_WIDTH))
        small = grey
        if k >= 2:
            h, w = grey.shape[0] // k, grey.shape[1] // k
            small = cv2.resize(grey[: h * k, : w * k], (w, h), interpolation=cv2.INTER_AREA)
        found, corners = cv2.findChessboardCorners(small, size,
                                                   flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found and k >= 2:
            # a board cut by the image's edge: the sector-based finder on the copy, without its
            # exhaustive and accuracy flags (0.3 s and ~90 MB at 964 px, against ~2 s and ~500 MB
            # for the full-size accurate search)
            found, corners = cv2.findChessboardCornersSB(small, size)
        if not found:
            return None
        corners = ((corners + 0.5) * k - 0.5).astype(np.float32)  # pixel centres, as in _markers
        grid = corners.reshape(size[1], size[0], 2)
        side = min(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)),
                   np.median(np.linalg.norm(np.diff(grid, axis=0), axis=2)))
        window = int(np.clip(0.4 * side, 3, 15))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        cv2.cornerSubPix(grey, corners, (window, window), (-1, -1), criteria)
        return corners.reshape(-1, 2).astype(float)

    @staticmethod
    def _chessboard_accurate(grey, size) -> np.ndarray | None:
        """``(K, 2)`` corners of ``findChessboardCornersSB`` on the full frame, or None."""
        # CALIB_CB_NORMALIZE_IMAGE equalises the histogram, and the corners are then refined on
        # that distorted profile (rendered 9x6 board, 1280 x 800: p95 0.20 px against 0.076
        # without it); it is only the fallback, for frames not found without it.
        flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(grey, size, flags=flags)
        if not found:
            found, corners = cv2.findChessboardCornersSB(grey, size, flags=flags | cv2.CALIB_CB_NORMALIZE_IMAGE)
        return corners.reshape(-1, 2).astype(float) if found else None

    @staticmethod
    def _starts_on_white(grey, points, per_row: int) -> bool:
        """Whether the outer square at the first corner is white (hecal's square (0, 0) is black).

        Compares the grey level at the centre of that square with the one beside it along the
        row, which has the other colour. On boards whose two outer corner squares share a colour
        (both square counts odd, or both even) the order stays OpenCV's: such a board looks the
        same turned 180 degrees (see :meth:`_upright_ids`).
        """
        p0, along, across = points[0], points[1] - points[0], points[per_row] - points[0]
        outer = p0 - 0.5 * along - 0.5 * across
        beside = p0 + 0.5 * along - 0.5 * across
        h, w = grey.shape

        def level(p):
            x, y = int(round(p[0])), int(round(p[1]))
            if not (0 <= x < w and 0 <= y < h):
                return None
            return float(grey[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].mean())

        a, b = level(outer), level(beside)
        return a is not None and b is not None and a > b

    def _detect_circles(self, grey):
        size = (self.target.columns, self.target.rows)
        flags = cv2.CALIB_CB_SYMMETRIC_GRID if self.target.type == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
        found, centres = cv2.findCirclesGrid(grey, size, flags=flags | cv2.CALIB_CB_CLUSTERING)
        if not found:
            found, centres = cv2.findCirclesGrid(grey, size, flags=flags)
        if not found:
            return np.zeros(0, int), np.zeros((0, 2)), 0
        points = centres.reshape(-1, 2).astype(float)
        if self.target.type == "circles" and self._mirrored(points):
            # findCirclesGrid without CALIB_CB_CLUSTERING numbers about half the views of a
            # symmetric grid mirrored (rows or columns reversed): reverse its rows back.
            grid = np.arange(len(points)).reshape(self.target.rows, self.target.columns)
            points = points[grid[::-1].ravel()]
        return self._upright_ids(points), points, 0

    def _mirrored(self, points) -> bool:
        """Whether ``points`` ``(K, 2)``, numbered as the target's features, are a mirror image of
        them: the printed side seen from the front keeps the target's x, y handedness in the image
        (an affine fit of image to object points has a positive determinant)."""
        xy1 = np.c_[self.target.object_points[:, :2], np.ones(len(points))]
        affine = np.linalg.lstsq(xy1, points, rcond=None)[0][:2]
        return bool(np.linalg.det(affine) < 0)

    def _upright_ids(self, points) -> np.ndarray:
        """Feature ids of ``points`` ``(K, 2)`` in OpenCV's grid order: OpenCV's own, or, for a
        pattern that looks the same turned, the turn whose target x axis (an affine fit of the
        image points to the object points) points most along the image's +u."""
        ids = np.arange(len(points))
        if not self._turns:
            return ids

        def rightward(candidate):
            xy1 = np.c_[self.target.object_points[candidate, :2], np.ones(len(candidate))]
            x_axis = np.linalg.lstsq(xy1, points, rcond=None)[0][0]
            return x_axis[0] / max(np.hypot(*x_axis), 1e-12)

        return max([ids, *self._turns], key=rightward)


def _symmetric_turns(target: TargetSpec) -> list[np.ndarray]:
    """The turns (90, 270 and 180 deg) under which a classic pattern looks the same, as feature
    numberings: ``turn[k]`` is the id of the feature the turned pattern has where feature ``k`` is.

    A circle grid is the same turned 180 deg, and 90 deg when square; a chessboard of ``c x r``
    squares 180 deg when ``c + r`` is even (its corner squares share a colour), 90 deg when square
    and odd. (An asymmetric grid with an odd number of rows is not; see the module docstring.)
    """
    c, r = target.columns, target.rows
    if target.type == "chessboard":
        grid, half, quarter = np.arange((c - 1) * (r - 1)).reshape(r - 1, c - 1), (c + r) % 2 == 0, c == r and c % 2
    elif target.type == "circles":
        grid, half, quarter = np.arange(c * r).reshape(r, c), True, c == r
    else:
        return []
    turns = [np.rot90(grid, 1).ravel(), np.rot90(grid, 3).ravel()] if quarter else []
    return turns + ([grid[::-1, ::-1].ravel()] if half else [])


def _aruco_detector(target: TargetSpec, min_perimeter_rate: float, quick: bool = False):
    """An ``ArucoDetector`` without corner refinement (hecal refines at full resolution); ``quick``
    thresholds at the one window :data:`QUICK_WINDOW_PX` instead of OpenCV's 3, 13 and 23 px."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    params.minMarkerPerimeterRate = min_perimeter_rate
    if quick:
        params.adaptiveThreshWinSizeMin = params.adaptiveThreshWinSizeMax = QUICK_WINDOW_PX
    return cv2.aruco.ArucoDetector(target.aruco_dictionary, params)


def detect_target(frame, target: TargetSpec, corners: str = "accurate") -> Detection:
    """One-off :meth:`TargetDetector.detect` (build a :class:`TargetDetector` for many frames)."""
    return TargetDetector(target, corners=corners).detect(frame)
