"""Sub-pixel refinement of ChArUco corners on the target plane, for views at any tilt.

``cv2.cornerSubPix`` finds the point where the image gradients in a square window around a corner
are orthogonal to the lines to it. Seen at an angle, the pattern in an image-square window is not
point-symmetric (its far side compressed), the lens blur mixes the edges unevenly near the vertex,
and at steep views the window reaches the ChArUco markers' borders. Measured on hecal's renderer
(ChArUco 8x6 30 mm, markers 22 mm, 1280 x 800, fx 905 px, 0.42 m, blur 0.7 px, noiseless), the
corners of session 5's detector (markers refined, then ``detectBoard``) were shifted away from the
camera by 15 um on the board at 55 degrees of tilt, more on its far side (a 1.6e-4 stretch along
the tilt: a tilt bias of the pose), 50 um RMS, against 10 um at 25 degrees.

:func:`refine_on_target_plane` takes the perspective out: each corner's neighbourhood is resampled
onto the target plane through a homography fitted to the detected corners within two squares of it
(Hartley & Zisserman's normalised direct linear transform, all corners in one batch), at 1.5 times
the image's finest scale there, so that the corner is a right-angled X-junction again. The patch is
turned 45 degrees, so that the square window's corners point along the squares' edges, where the
pattern is the corner's two edges only, and not at the markers: the window then covers twice the
board area of an upright one that keeps clear of them. ``cornerSubPix`` runs on the patch and the
result is mapped back. Same views, noiseless: the shift 0.6 um, the stretch 3e-5, 13-18 um RMS at 55
degrees, 6.5 um at 25. With the world's read noise (60 views at 25 / 40 / 55 degrees): corner RMS
0.034 / 0.051 / 0.078 px before, 0.022 / 0.031 / 0.041 now; single-view rotation RMS 0.21 / 0.17 /
0.25 mrad before, 0.12 / 0.12 / 0.13 now; the rotation bias about the tilt axis at 55 degrees
0.061 +- 0.022 mrad before, 0.017 +- 0.013 now.

The patches are stacked into one mosaic image, so that one ``cornerSubPix`` call refines them all
(~2-3 ms for 35 corners).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: The neighbours (within this many squares along each axis) that fix a corner's local homography.
NEIGHBOUR_SQUARES = 2
#: How far along the board's axes the turned window reaches, as a fraction of twice the free margin
#: (where the nearest marker corner would enter it).
WINDOW_FRACTION = 0.9
#: Patch pixels per image pixel along the image's finest direction (1.5: as accurate as 2, 1.4x faster).
OVERSAMPLING = 1.5
#: Limits of the window's half-side in patch pixels (24: 16 image px; wider windows gained nothing).
MIN_HALF_PX, MAX_HALF_PX = 3, 24
#: Smallest ratio of the second-smallest to the largest eigenvalue of a well-posed DLT (measured: 2e-3 and
#: more for the corners of rendered boards, 1e-8 for three neighbours on a line and one off it).
WELL_POSED = 1e-5
_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 1e-3)


def _neighbours(object_xy: np.ndarray, square_m: float) -> np.ndarray:
    """``(K, M)`` indices of each corner's neighbours within :data:`NEIGHBOUR_SQUARES` squares
    (itself included), -1 where the board has no detected corner."""
    n = NEIGHBOUR_SQUARES
    cells = np.round((object_xy - object_xy.min(axis=0)) / square_m).astype(int) + n
    table = np.full(tuple(cells.max(axis=0)[::-1] + n + 1), -1)
    table[cells[:, 1], cells[:, 0]] = np.arange(len(cells))
    dy, dx = (g.ravel() for g in np.mgrid[-n:n + 1, -n:n + 1])
    return table[cells[:, 1, None] + dy, cells[:, 0, None] + dx]


def local_homographies(object_xy: np.ndarray, image_points: np.ndarray,
                       square_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Each corner's homography from board offsets to image pixels, fitted to its neighbours.

    Args:
        object_xy: ``(K, 2)`` corners on the board (m); image_points: ``(K, 2)`` the same in the image (px).
        square_m: the pattern's square side (m): neighbours are the corners within
            :data:`NEIGHBOUR_SQUARES` squares of a corner along each board axis.

    Returns:
        ``(H, ok, nearest)``: ``(K, 3, 3)`` maps ``[dx, dy, 1]``, an offset (m) from corner ``k`` on
        the board, to homogeneous image pixels; ``ok`` ``(K,)`` is False where the neighbours do not
        fix one (fewer than four, all on one board row or column, or three of four on a line);
        ``nearest`` ``(K,)`` is the image distance (px) to the nearest neighbour (inf: none).
    """
    object_xy = np.asarray(object_xy, float)
    image_points = np.asarray(image_points, float)
    index = _neighbours(object_xy, square_m)
    near = index >= 0
    offsets = np.where(near[..., None], (object_xy[index] - object_xy[:, None, :]) / square_m, 0.0)  # squares
    pixels = np.where(near[..., None], image_points[index] - image_points[:, None, :], 0.0)
    low = np.where(near[..., None], offsets, np.inf).min(axis=1)
    high = np.where(near[..., None], offsets, -np.inf).max(axis=1)
    ok = (near.sum(axis=1) >= 4) & np.all(high - low > 0.5, axis=1)
    # Normalised DLT: board offsets in squares, image offsets from the corner in units of their RMS.
    spread = np.sqrt(np.sum(pixels**2, axis=(1, 2)) / np.maximum(near.sum(axis=1), 1))
    spread = np.maximum(spread, 1e-9)
    uv = pixels / spread[:, None, None]
    x, y = offsets[..., 0], offsets[..., 1]
    u, v = uv[..., 0], uv[..., 1]
    one, zero = near.astype(float), np.zeros_like(x)
    rows_u = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y, -u], axis=-1)
    rows_v = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y, -v], axis=-1)
    a = np.concatenate([rows_u, rows_v], axis=1)
    values, vectors = np.linalg.eigh(np.swapaxes(a, 1, 2) @ a)
    # One homography fits: a one-dimensional null space (three of four neighbours on a line leave two).
    ok &= values[:, 1] > WELL_POSED * values[:, -1]
    h = vectors[:, :, 0].reshape(-1, 3, 3)
    to_pixels = np.zeros((len(object_xy), 3, 3))
    to_pixels[:, 0, 0] = to_pixels[:, 1, 1] = spread
    to_pixels[:, :2, 2] = image_points
    to_pixels[:, 2, 2] = 1.0
    from_metres = np.diag([1 / square_m, 1 / square_m, 1.0])
    distance = np.where(near, np.linalg.norm(pixels, axis=2), np.inf)
    distance[distance == 0] = np.inf  # the corner itself
    return to_pixels @ h @ from_metres, ok, distance.min(axis=1)


def refine_on_target_plane(grey: np.ndarray, image_points: np.ndarray, object_xy: np.ndarray, square_m: float,
                           free_margin_m: float) -> np.ndarray:
    """ChArUco corners refined on patches resampled onto the target plane (module docstring).

    Args:
        grey: ``(H, W)`` uint8 frame; image_points: ``(K, 2)`` the corners found (px), the start.
        object_xy: ``(K, 2)`` the same corners on the board (m); square_m: the square side (m).
        free_margin_m: the white margin (m) between a corner and the markers beside it along both
            board axes, ``(square - marker) / 2``.

    Returns:
        ``(K, 2)`` refined corners (px); a corner whose neighbours fix no homography, whose patch
        leaves the frame or whose refinement leaves its patch, keeps its starting position.
    """
    image_points = np.asarray(image_points, float)
    out = image_points.copy()
    if len(image_points) < 4:
        return out
    homographies, ok, nearest = local_homographies(object_xy, image_points, square_m)
    at_corner = homographies[:, :2, :2] - image_points[:, :, None] * homographies[:, 2:3, :2]
    # px per m along the board direction the image stretches most (the Jacobian's largest singular value)
    with np.errstate(divide="ignore", invalid="ignore"):  # a degenerate fit (ok False) may divide by 0
        finest = np.linalg.norm(at_corner, 2, axis=(1, 2)) / np.abs(homographies[:, 2, 2])
    ok &= np.isfinite(finest) & (finest > 0)
    if not ok.any():
        return out
    # The turned window's corners reach sqrt(2) x its half-side along the board's axes, and clear
    # the markers (at the free margin along both axes) as far out as twice the margin.
    window_m = WINDOW_FRACTION * free_margin_m * math.sqrt(2)
    scale = max(OVERSAMPLING * finest[ok].max(), MIN_HALF_PX / window_m)  # patch px per m on the board
    half = int(min(math.floor(scale * window_m), MAX_HALF_PX))
    pad = half // 4 + 2
    side = 2 * (half + pad) + 1
    centre = (side - 1) / 2
    c = math.sqrt(0.5)
    turn = np.array([[c, -c, 0], [c, c, 0], [0, 0, 1]])
    patch_to_board = turn @ np.array([[1 / scale, 0, -centre / scale], [0, 1 / scale, -centre / scale], [0, 0, 1]])
    selected = np.flatnonzero(ok)
    to_image = homographies[selected] @ patch_to_board  # (S, 3, 3) patch px -> image px
    # A patch is in the frame when its four corners are (the image of a square is a quadrilateral).
    square = np.array([[0, 0, 1], [side - 1, 0, 1], [0, side - 1, 1], [side - 1, side - 1, 1]], float)
    ends = np.einsum("kab,pb->kpa", to_image, square)
    ends = ends[..., :2] / ends[..., 2:3]
    width, height = grey.shape[1], grey.shape[0]
    inside = np.all((ends >= 0) & (ends <= np.array([width - 1, height - 1])), axis=(1, 2))
    if not inside.any():
        return out
    selected, to_image = selected[inside], to_image[inside]
    x0, y0 = np.floor(ends[inside].reshape(-1, 2).min(axis=0)).astype(int)
    x1, y1 = np.ceil(ends[inside].reshape(-1, 2).max(axis=0)).astype(int) + 1
    crop = grey[y0:y1 + 1, x0:x1 + 1].astype(np.float32)  # cornerSubPix works on float32 patches
    shift = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], float)
    mosaic = np.empty((len(selected) * side, side), np.float32)
    for k, h in enumerate(to_image):
        mosaic[k * side:(k + 1) * side] = cv2.warpPerspective(
            crop, shift @ h, (side, side), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    # Start from each detected corner, mapped into its patch (the homography need not pass through it).
    start = np.einsum("kab,kb->ka", np.linalg.inv(to_image), np.column_stack([image_points[selected],
                                                                              np.ones(len(selected))]))
    start = start[:, :2] / start[:, 2:3]
    tiles = np.column_stack([np.zeros(len(selected)), np.arange(len(selected)) * side])
    points = (start + tiles).astype(np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(mosaic, points, (half, half), (-1, -1), _CRITERIA)
    points = points.reshape(-1, 2).astype(float) - tiles
    back = np.einsum("kab,kb->ka", to_image, np.column_stack([points, np.ones(len(selected))]))
    back = back[:, :2] / back[:, 2:3]
    # Not past the patch's pad, nor farther in the image than a fifth of the way to the nearest corner.
    reach = 0.2 * nearest[selected]
    good = (np.linalg.norm(points - start, axis=1) <= pad) & np.all(np.isfinite(back), axis=1)
    good &= np.linalg.norm(back - image_points[selected], axis=1) <= reach
    out[selected[good]] = back[good]
    return out
