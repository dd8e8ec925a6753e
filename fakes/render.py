"""What a camera sees of a planar calibration target: a renderer that is exact through the lens model.

:func:`render_view` traces one ray per supersampled pixel centre. The distorted pixel coordinate is
undistorted to a normalised ray with OpenCV's own iterative inverse (``cv2.undistortPoints`` run to
convergence), the ray is intersected with the target plane ``z = 0`` of the target frame, and the
printed target (:meth:`hecal.vision.targets.TargetSpec.texture`) is sampled there with ``cv2.remap``. The
supersampled image is then box-filtered down (``cv2.resize`` ``INTER_AREA``), so edges are
antialiased by their true coverage of each pixel. Because the map goes through the distortion model
pixel by pixel, straight board edges come out curved exactly as ``cv2.projectPoints`` bends them; a
plain homography warp is only right for a pinhole camera.

Frames and units (docs/conventions.md): ``target2cam`` ``(4, 4)`` maps points from the target frame (OpenCV's
board frame: x right, y down, z into the board; the printed side is seen from negative z) into the
camera frame (OpenCV: x right, y down, z forward), metres. Pixel coordinates follow OpenCV: the
centre of pixel ``(u, v)`` (column, row) is at ``(u, v)``. Grey levels are 0..255.

Costs: the undistorted ray grid depends only on ``(camera_matrix, dist_coeffs, image_size,
supersample)`` and is cached (:func:`ray_grid`), so a sequence of frames from one camera pays the
undistortion once. Textures are cached per target and resolution level.

Photometric model, in this order: the scene radiance (target, or ``background`` where the ray misses
the target and its white margin) times ``exposure`` and the vignetting falloff; Gaussian blur (the
lens point spread, ``blur_sigma_px`` output pixels); shot noise (Poisson, ``full_well_e`` electrons at
grey level 255) and Gaussian read noise (``noise_sigma`` grey levels); rounding and clipping to
0..255 (saturation).
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from hecal.errors import BadInputError
from hecal.geometry.se3 import check_transform, invert
from hecal.vision.drawing import texture_image
from hecal.vision.targets import TargetSpec

#: Distortion vector lengths OpenCV's model accepts.
DIST_LENGTHS = (4, 5, 8, 12, 14)
#: A ray whose reprojection misses its pixel by more than this (px) is no ray of the lens model
#: (beyond the fold of a strongly distorting polynomial): such pixels see the background.
ROUNDTRIP_TOLERANCE_PX = 1e-3
#: Texture pixels per supersample footprint at the closest point of the target (>= 1: a texture
#: pixel is no bigger than one supersample, i.e. 1/supersample of an output pixel, and never bigger
#: than half an output pixel). Finer is not better: bilinear sampling of a texture much finer than
#: the samples is point sampling, which quantises edge coverage instead of prefiltering it.
TEXELS_PER_SAMPLE = 1.0
#: Memory cap of one texture (grey + coverage, 2 bytes per texel) and of its side (``cv2.remap``
#: addresses source pixels with 16-bit integers).
MAX_TEXELS = 40_000_000
MAX_TEXTURE_SIDE = 32_000
#: Default full-well capacity (electrons at grey level 255) for ``shot_noise=True``.
FULL_WELL_E = 10_000.0

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6)
#: Supersamples between the nodes of the interpolated ray grid (:func:`_interpolated_rays`), and the
#: nodes beyond each edge.
INTERPOLATION_STEP = 16
INTERPOLATION_PAD = 2
_RAY_CACHE_SIZE = 4
_TEXTURE_CACHE_SIZE = 4
_ray_cache: OrderedDict = OrderedDict()
_texture_cache: OrderedDict = OrderedDict()


# ---------------------------------------------------------------------------------------- inputs
def _check_camera(camera_matrix, dist_coeffs) -> tuple[np.ndarray, np.ndarray]:
    try:
        k = np.array(camera_matrix, dtype=float)
    except (TypeError, ValueError):
        raise BadInputError("camera_matrix is not a numeric 3x3 matrix") from None
    if k.shape != (3, 3):
        raise BadInputError(f"camera_matrix has shape {k.shape}, expected 3x3 [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
    if not np.all(np.isfinite(k)):
        raise BadInputError("camera_matrix contains NaN or infinite values")
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise BadInputError(f"camera_matrix focal lengths fx = {k[0, 0]:g}, fy = {k[1, 1]:g} px must be positive")
    if not np.allclose(k[2], [0.0, 0.0, 1.0]) or k[1, 0] != 0 or k[0, 1] != 0:
        raise BadInputError(
            "camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (OpenCV's model has no skew)"
        )
    try:
        d = np.array([] if dist_coeffs is None else dist_coeffs, dtype=float).ravel()
    except (TypeError, ValueError):
        raise BadInputError("dist_coeffs is not a numeric vector") from None
    if d.size == 0:
        d = np.zeros(5)
    if d.size not in DIST_LENGTHS:
        raise BadInputError(
            f"dist_coeffs has {d.size} values: OpenCV's model takes 4, 5, 8, 12 or 14 "
            "(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tau_x, tau_y]]]])"
        )
    if not np.all(np.isfinite(d)):
        raise BadInputError("dist_coeffs contains NaN or infinite values")
    return k, d


def _check_size(image_size) -> tuple[int, int]:
    try:
        width, height = image_size
    except (TypeError, ValueError):
        raise BadInputError(f"image_size = {image_size!r} must be (width, height) in pixels") from None
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise BadInputError(f"image {name} = {value!r} must be a positive whole number of pixels")
    return int(width), int(height)


def _check_supersample(supersample) -> int:
    if isinstance(supersample, bool) or not isinstance(supersample, (int, np.integer)) or not 1 <= supersample <= 8:
        raise BadInputError(f"supersample = {supersample!r} must be a whole number from 1 to 8")
    return int(supersample)


def _check_level(name: str, value, upper: float | None = None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BadInputError(f"{name} = {value!r} must be a number") from None
    if not np.isfinite(v) or v < 0 or (upper is not None and v > upper):
        bound = f" and <= {upper:g}" if upper is not None else ""
        raise BadInputError(f"{name} = {value!r} must be >= 0{bound}")
    return v


# ---------------------------------------------------------------------------------------- lens model
def distort_normalized(xy: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """OpenCV's distortion of normalised image points ``(N, 2)`` -> distorted normalised ``(N, 2)``.

    The radial (k1..k6, rational), tangential (p1, p2) and thin-prism (s1..s4) terms of OpenCV's
    model; the tilted-sensor terms (tau_x, tau_y) are not applied here (see :func:`_project_rays`).
    """
    d = np.zeros(14)
    d[: len(dist_coeffs)] = dist_coeffs
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[:12]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if k4 or k5 or k6:
        radial /= 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    out = np.empty_like(xy)
    out[:, 0] = x * radial
    out[:, 1] = y * radial
    if p1 or p2:
        xy2 = 2 * x * y
        out[:, 0] += p1 * xy2 + p2 * (r2 + 2 * x * x)
        out[:, 1] += p1 * (r2 + 2 * y * y) + p2 * xy2
    if s1 or s2 or s3 or s4:
        r4 = r2 * r2
        out[:, 0] += s1 * r2 + s2 * r4
        out[:, 1] += s3 * r2 + s4 * r4
    return out


def _project_rays(xy: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """Pixels ``(N, 2)`` of the normalised rays ``(N, 2)`` (camera frame, z = 1) through the lens."""
    if len(dist_coeffs) == 14 and np.any(dist_coeffs[12:] != 0):
        out = np.empty_like(xy)
        for start in range(0, len(xy), 1 << 20):
            chunk = xy[start:start + (1 << 20)]
            points = np.concatenate([chunk, np.ones((len(chunk), 1))], axis=1)
            pix, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), camera_matrix, dist_coeffs)
            out[start:start + len(chunk)] = pix.reshape(-1, 2)
        return out
    xd = distort_normalized(xy, dist_coeffs)
    xd[:, 0] = xd[:, 0] * camera_matrix[0, 0] + camera_matrix[0, 2]
    xd[:, 1] = xd[:, 1] * camera_matrix[1, 1] + camera_matrix[1, 2]
    return xd


@dataclass(frozen=True, eq=False)
class RayGrid:
    """The undistorted ray of every supersampled pixel centre of one camera.

    Attributes:
        xy: ``(H * s, W * s, 2)`` float32 normalised ray coordinates ``(x, y)`` (the ray is
            ``(x, y, 1)`` in the camera frame) of supersample ``(i, j)``, whose centre is at output
            pixel coordinate ``((j + 0.5) / s - 0.5, (i + 0.5) / s - 0.5)``.
        valid: ``(H * s, W * s)`` bool, False where the lens model has no ray (undistortion does
            not round-trip); None when every pixel has one.
        max_roundtrip_px: largest ``|projectPoints(ray) - pixel|`` over the valid rays (px).
        min_step: smallest distance between the rays of neighbouring supersamples (normalised units).
        max_radius: largest ``|(x, y)|`` over the valid rays.
        bounds: ``(x_min, x_max, y_min, y_max)`` of the valid rays.
        cos4: ``(H, W)`` float32, each output pixel's mean ``cos^4`` of its rays' angle to the optical axis.
        image_size: ``(width, height)`` of the output image; ``supersample``: ``s``.
    """

    xy: np.ndarray
    valid: np.ndarray | None
    max_roundtrip_px: float
    min_step: float
    max_radius: float
    bounds: tuple[float, float, float, float]
    cos4: np.ndarray
    image_size: tuple[int, int]
    supersample: int


def ray_grid(camera_matrix, dist_coeffs, image_size, supersample: int = 2) -> RayGrid:
    """The (cached) :class:`RayGrid` of a camera: ``camera_matrix`` ``(3, 3)`` px, ``dist_coeffs``
    OpenCV's ``(k,)``, ``image_size`` ``(width, height)`` px, ``supersample`` samples per pixel side."""
    k, d = _check_camera(camera_matrix, dist_coeffs)
    width, height = _check_size(image_size)
    s = _check_supersample(supersample)
    key = (k.tobytes(), d.tobytes(), width, height, s)
    grid = _ray_cache.get(key)
    if grid is None:
        grid = _build_ray_grid(k, d, width, height, s)
        _ray_cache[key] = grid
        while len(_ray_cache) > _RAY_CACHE_SIZE:
            _ray_cache.popitem(last=False)
    else:
        _ray_cache.move_to_end(key)
    return grid


def _undistort_rows(k: np.ndarray, d: np.ndarray, width: int, s: int, rows: np.ndarray,
                    xy: np.ndarray, error: np.ndarray) -> None:
    """Rays and round-trip errors (px) of supersample rows ``rows``, written into ``xy`` and ``error``."""
    pixels = np.empty((len(rows), width * s, 2))
    pixels[..., 0] = ((np.arange(width * s) + 0.5) / s - 0.5)[None, :]
    pixels[..., 1] = ((rows + 0.5) / s - 0.5)[:, None]
    pixels = pixels.reshape(-1, 2)
    if np.any(d != 0):
        rays = cv2.undistortPoints(pixels.reshape(-1, 1, 2), k, d, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
        err = np.hypot(*(_project_rays(rays, k, d) - pixels).T)
    else:
        rays = (pixels - k[:2, 2]) / np.diag(k)[:2]
        err = np.zeros(len(rays))
    xy[rows] = rays.reshape(len(rows), width * s, 2)
    error[rows] = err.reshape(len(rows), width * s)


def _lagrange_matrix(n_fine: int, step: int) -> np.ndarray:
    """``(n_fine, n_coarse)``: 4-point Lagrange interpolation from nodes every ``step`` samples,
    node ``m`` at sample ``(m - INTERPOLATION_PAD) * step``, onto samples ``0 .. n_fine - 1``."""
    u = np.arange(n_fine) / step + INTERPOLATION_PAD
    m = np.floor(u).astype(int)
    f = u - m
    weights = (-f * (f - 1) * (f - 2) / 6, (f + 1) * (f - 1) * (f - 2) / 2, -(f + 1) * f * (f - 2) / 2,
               (f + 1) * f * (f - 1) / 6)
    out = np.zeros((n_fine, -(-n_fine // step) + 2 * INTERPOLATION_PAD + 2))
    for offset, w in zip((-1, 0, 1, 2), weights):
        out[np.arange(n_fine), m + offset] += w
    return out


def _interpolated_rays(k: np.ndarray, d: np.ndarray, width: int, height: int, s: int):
    """The rays of every supersample, undistorted exactly on nodes every :data:`INTERPOLATION_STEP`
    supersamples and interpolated between them (the lens map is smooth: a 4-point Lagrange
    interpolation of the default lens round-trips to 1.1e-6 px, as the exact undistortion does, in
    a tenth of its time). Returns ``(xy, max round-trip px)``, or None where a node does not
    round-trip or a sample of the interpolated rays (every 7th row and column) is off by more than a
    tenth of :data:`ROUNDTRIP_TOLERANCE_PX`: the caller then undistorts every supersample."""
    rows, cols = _lagrange_matrix(height * s, INTERPOLATION_STEP), _lagrange_matrix(width * s, INTERPOLATION_STEP)
    node_rows = (np.arange(rows.shape[1]) - INTERPOLATION_PAD) * INTERPOLATION_STEP
    node_cols = (np.arange(cols.shape[1]) - INTERPOLATION_PAD) * INTERPOLATION_STEP
    nodes = np.empty((len(node_rows), len(node_cols), 2))
    nodes[..., 0] = ((node_cols + 0.5) / s - 0.5)[None, :]
    nodes[..., 1] = ((node_rows + 0.5) / s - 0.5)[:, None]
    flat = nodes.reshape(-1, 2)
    rays = cv2.undistortPoints(flat.reshape(-1, 1, 2), k, d, criteria=_UNDISTORT_CRITERIA).reshape(nodes.shape)
    node_error = np.hypot(*(_project_rays(rays.reshape(-1, 2), k, d) - flat).T)
    if not np.all(np.isfinite(node_error)) or node_error.max() > ROUNDTRIP_TOLERANCE_PX / 10:
        return None
    xy = np.stack([rows @ rays[..., c] @ cols.T for c in range(2)], axis=-1)
    sample = xy[::7, ::7].reshape(-1, 2)
    pixels = np.stack(np.meshgrid((np.arange(width * s)[::7] + 0.5) / s - 0.5,
                                  (np.arange(height * s)[::7] + 0.5) / s - 0.5), axis=-1).reshape(-1, 2)
    error = np.hypot(*(_project_rays(sample, k, d) - pixels).T)
    if not np.all(np.isfinite(error)) or error.max() > ROUNDTRIP_TOLERANCE_PX / 10:
        return None
    return xy.astype(np.float32), float(max(error.max(), node_error.max()))


def _build_ray_grid(k: np.ndarray, d: np.ndarray, width: int, height: int, s: int) -> RayGrid:
    shape = (height * s, width * s)
    fast = _interpolated_rays(k, d, width, height, s) if np.any(d != 0) else None
    if fast is not None:
        xy, max_roundtrip = fast
        good = np.ones(shape, dtype=bool)
    else:
        xy = np.empty((*shape, 2), np.float32)
        error = np.empty(shape, np.float32)
        # Bands of rows, on every core (OpenCV and numpy release the GIL on big arrays).
        bands = np.array_split(np.arange(shape[0]), max(1, shape[0] * shape[1] // (1 << 17)))
        with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            list(pool.map(lambda rows: _undistort_rows(k, d, width, s, rows, xy, error), bands))
        good = np.isfinite(error) & (error <= ROUNDTRIP_TOLERANCE_PX)
        max_roundtrip = float(error[good].max(initial=0.0))
    valid = None if good.all() else good
    if valid is not None:
        xy[~valid] = 0.0
    x, y = xy[..., 0], xy[..., 1]
    steps = [np.inf]
    if shape[1] > 1:
        step = np.hypot(np.diff(x, axis=1), np.diff(y, axis=1))
        if valid is not None:
            step = step[valid[:, 1:] & valid[:, :-1]]
        steps.append(step.min(initial=np.inf))
    if shape[0] > 1:
        step = np.hypot(np.diff(x, axis=0), np.diff(y, axis=0))
        if valid is not None:
            step = step[valid[1:] & valid[:-1]]
        steps.append(step.min(initial=np.inf))
    min_step = float(min(steps))
    if not np.isfinite(min_step) or min_step <= 0:
        min_step = 1.0 / (s * max(k[0, 0], k[1, 1]))
    r2 = x * x + y * y
    cos4 = 1.0 / (1.0 + r2)
    cos4 *= cos4
    if s > 1:
        cos4 = cv2.resize(cos4, (width, height), interpolation=cv2.INTER_AREA)
    if valid is None:
        bounds = (x.min(), x.max(), y.min(), y.max())
    else:
        bounds = (x[valid].min(initial=0), x[valid].max(initial=0), y[valid].min(initial=0), y[valid].max(initial=0))
    return RayGrid(
        xy=xy, valid=valid,
        max_roundtrip_px=max_roundtrip,
        min_step=min_step,
        max_radius=float(np.sqrt(r2.max())),
        bounds=tuple(float(b) for b in bounds),
        cos4=cos4,
        image_size=(width, height),
        supersample=s,
    )


def clear_caches() -> None:
    """Forget the cached ray grids and textures (they hold tens of MB each)."""
    _ray_cache.clear()
    _texture_cache.clear()


# ---------------------------------------------------------------------------------------- texture
def _exact_lengths(target: TargetSpec) -> list[float]:
    """Lengths (m) whose texture edges land exactly on texel boundaries when each is a whole
    number of texels: the pattern offset (margin) and the feature geometry."""
    if target.type in ("charuco", "chessboard"):
        lengths = [target.square_size_m]
    elif target.type in ("aruco-grid", "apriltag-grid"):
        lengths = [target.marker_size_m, target.marker_separation_m]
    else:  # circles are drawn with sub-texel centres
        lengths = []
    if target.margin_m > 0:
        lengths.append(target.margin_m)
    return lengths


def _commensurate_ppm(lengths: list[float], low: float, high: float) -> float:
    """A resolution in ``[low, high]`` texels/m at which every length is (nearly) a whole number
    of texels: the first within 0.01 texel, else the one closest to that."""
    if not lengths:
        return low
    first = lengths[0]
    n = np.arange(math.ceil(low * first), max(math.floor(high * first), math.ceil(low * first)) + 1, dtype=float)
    if len(n) > 4096:
        n = n[:4096]
    ppm = n / first
    error = np.zeros(len(n))
    for length in lengths[1:]:
        texels = length * ppm
        error = np.maximum(error, np.abs(texels - np.round(texels)))
    good = np.flatnonzero(error < 0.01)
    return float(ppm[good[0]] if len(good) else ppm[np.argmin(error)])


def _target_corners(target: TargetSpec) -> np.ndarray:
    """``(4, 3)`` corners of the printed target, margin included, in the target frame (m)."""
    lo, hi = target.pattern_bounds_opencv
    m = target.margin_m
    corners = np.array([[lo[0] - m, lo[1] - m, 0], [hi[0] + m, lo[1] - m, 0],
                        [hi[0] + m, hi[1] + m, 0], [lo[0] - m, hi[1] + m, 0]], dtype=float)
    return target.opencv_to_target(corners)


def texture_pixels_per_m(target: TargetSpec, target2cam, grid: RayGrid) -> float:
    """The texture resolution (texels/m) :func:`render_view` samples ``target`` at for this view.

    A texel is at most :data:`TEXELS_PER_SAMPLE` ``**-1`` of one supersample's footprint at the
    closest point of the target, and at most half an output pixel there (``1 / max(supersample, 2)``
    of an output pixel, by a conservative bound through the lens model); the
    value is rounded up to a ladder of levels 2^(1/4) apart (so textures are shared between
    similar views), then chosen so the target's lengths are whole numbers of texels (exact edges),
    and capped by :data:`MAX_TEXELS` and :data:`MAX_TEXTURE_SIDE`.
    """
    target2cam = np.asarray(target2cam, dtype=float)
    corners_in_cam = _target_corners(target) @ target2cam[:3, :3].T + target2cam[:3, 3]
    lo, hi = target.pattern_bounds_opencv
    extent = hi - lo + 2 * target.margin_m
    depth = max(float(corners_in_cam[:, 2].min()), 1e-4)
    # A step dn between neighbouring rays moves the hit point on the plane by >= Z |dn| / sqrt(1 + |n|^2).
    footprint = depth * grid.min_step / math.sqrt(1.0 + grid.max_radius ** 2)
    wanted = TEXELS_PER_SAMPLE * max(1.0, 2.0 / grid.supersample) / footprint
    cap = min(math.sqrt(MAX_TEXELS / (extent[0] * extent[1])), (MAX_TEXTURE_SIDE - 2) / extent.max())
    level = 2.0 ** (math.ceil(4 * math.log2(wanted)) / 4)
    if level * 2 ** 0.25 > cap:
        level = 2.0 ** (math.floor(4 * math.log2(cap)) / 4 - 0.25)
    return _commensurate_ppm(_exact_lengths(target), level, level * 2 ** 0.25)


def _texture(target: TargetSpec, pixels_per_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cached ``((H, W, 2) uint8 grey + coverage, corner_xy)`` of ``texture_image(target, pixels_per_m)``."""
    key = (target, pixels_per_m)
    hit = _texture_cache.get(key)
    if hit is None:
        grey, corner_xy = texture_image(target, pixels_per_m)
        hit = (cv2.merge([grey, np.full_like(grey, 255)]), np.asarray(corner_xy, dtype=float))
        _texture_cache[key] = hit
        while len(_texture_cache) > _TEXTURE_CACHE_SIZE:
            _texture_cache.popitem(last=False)
    else:
        _texture_cache.move_to_end(key)
    return hit


# ---------------------------------------------------------------------------------------- rendering
def _check_view(target2cam, target: TargetSpec) -> np.ndarray:
    target2cam = check_transform(target2cam, "target2cam")
    camera_in_target = invert(target2cam)[:3, 3]
    if camera_in_target[2] >= 0:
        raise BadInputError(
            f"target2cam puts the camera {'on' if camera_in_target[2] == 0 else 'behind'} the target plane "
            f"(camera at z = {camera_in_target[2]:+.4f} m in the target frame): the printed side is seen from "
            "negative z (OpenCV's board frame, z into the board)"
        )
    depth = _target_corners(target) @ target2cam[2, :3] + target2cam[2, 3]
    if np.all(depth <= 0):
        raise BadInputError(
            f"target2cam puts the target behind the camera (its corners at camera z = {depth.max():+.4f} m "
            "or less): target2cam maps target points into the camera frame, z forward"
        )
    return target2cam


def _texel_homography(target2cam: np.ndarray, corner_xy: np.ndarray, pixels_per_m: float) -> np.ndarray:
    """``(3, 3)`` map from a normalised ray ``(x, y, 1)`` to homogeneous texel coordinates of its hit
    on the plane ``z = 0``; the third coordinate is positive for rays that hit it in front."""
    cam2target = invert(target2cam)
    rot, origin = cam2target[:3, :3], cam2target[:3, 3]
    # Ray p(s) = o + s R d; z = 0 at s = -o_z / (R d)_z; xy = (o_xy (R d)_z - o_z (R d)_xy) / (R d)_z.
    plane = np.stack([origin[0] * rot[2] - origin[2] * rot[0],
                      origin[1] * rot[2] - origin[2] * rot[1],
                      rot[2]])
    texel = np.array([[pixels_per_m, 0.0, -corner_xy[0] * pixels_per_m - 0.5],
                      [0.0, pixels_per_m, -corner_xy[1] * pixels_per_m - 0.5],
                      [0.0, 0.0, 1.0]])
    return texel @ plane


def _remap_map(h: np.ndarray, grid: RayGrid, texture_shape, roi: tuple[slice, slice]) -> np.ndarray:
    """``(rows, cols, 2)`` float32 texel coordinates of the rays of ``grid.xy[roi]``; rays that do not
    hit the plane in front of the camera, or are no rays of the lens model, point outside the texture."""
    xy = grid.xy[roi]
    x_min, x_max, y_min, y_max = grid.bounds
    # w is affine in the ray: its minimum over the rays' bounding box is at a corner of the box.
    w_min = min(h[2, 0] * x + h[2, 1] * y + h[2, 2] for x in (x_min, x_max) for y in (y_min, y_max))
    if grid.valid is None and w_min > 1e-9:
        texel = cv2.perspectiveTransform(np.ascontiguousarray(xy), h)
        # Rays near the horizon land far outside: keep them within cv2.remap's 16-bit addressing.
        return np.clip(texel, -8.0, max(texture_shape[:2]) + 8.0, out=texel)
    x, y = xy[..., 0].astype(np.float64), xy[..., 1].astype(np.float64)
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    ahead = w > 1e-9
    if grid.valid is not None:
        ahead &= grid.valid[roi]
    inv_w = np.divide(1.0, w, out=np.zeros_like(w), where=ahead)
    out = np.empty(xy.shape, np.float32)
    outside = -8.0
    out[..., 0] = np.where(ahead, np.clip((h[0, 0] * x + h[0, 1] * y + h[0, 2]) * inv_w, outside,
                                          texture_shape[1] + 8), outside)
    out[..., 1] = np.where(ahead, np.clip((h[1, 0] * x + h[1, 1] * y + h[1, 2]) * inv_w, outside,
                                          texture_shape[0] + 8), outside)
    return out


def _region_of_interest(h: np.ndarray, grid: RayGrid, texture_shape) -> tuple[slice, slice]:
    """Output pixel rows and columns that can see the texture, from a coarse pass every 4 output
    pixels (image borders included) widened by two coarse cells; everything if it sees nothing."""
    rows, cols = grid.xy.shape[:2]
    step = 4 * grid.supersample
    r = np.unique(np.r_[0:rows:step, rows - 1])
    c = np.unique(np.r_[0:cols:step, cols - 1])
    coarse = RayGrid(grid.xy[np.ix_(r, c)], None if grid.valid is None else grid.valid[np.ix_(r, c)],
                     0.0, 0.0, 0.0, grid.bounds, grid.cos4, grid.image_size, grid.supersample)
    texel = _remap_map(h, coarse, texture_shape, (slice(None), slice(None)))
    inside = ((texel[..., 0] > -1) & (texel[..., 0] < texture_shape[1])
              & (texel[..., 1] > -1) & (texel[..., 1] < texture_shape[0]))
    width, height = grid.image_size
    hit_r, hit_c = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
    if len(hit_r) == 0:
        return slice(0, height), slice(0, width)
    s = grid.supersample

    def span(hit, index, n):
        lo = index[max(hit[0] - 2, 0)] // s
        hi = index[min(hit[-1] + 2, len(index) - 1)] // s + 1
        return slice(int(lo), int(min(hi, n)))

    return span(hit_r, r, height), span(hit_c, c, width)


def _background(background, width: int, height: int) -> np.ndarray | float:
    if np.isscalar(background):
        return _check_level("background", background, 255.0)
    image = np.asarray(background)
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image.astype(np.float32), cv2.COLOR_BGR2GRAY)
    if image.shape != (height, width):
        raise BadInputError(
            f"background image has shape {np.asarray(background).shape}, expected ({height}, {width}) "
            "grey or (height, width, 3) BGR"
        )
    if not np.issubdtype(image.dtype, np.number) or not np.all(np.isfinite(image)):
        raise BadInputError("background image must hold finite grey levels")
    return image.astype(np.float32)


def render_view(
    target: TargetSpec,
    target2cam,
    camera_matrix,
    dist_coeffs,
    image_size,
    *,
    supersample: int = 2,
    blur_sigma_px: float = 0.0,
    noise_sigma: float = 0.0,
    shot_noise: bool = False,
    full_well_e: float = FULL_WELL_E,
    exposure: float = 1.0,
    vignetting: float = 0.0,
    background=128,
    rng=None,
    as_bgr: bool = False,
) -> np.ndarray:
    """The image a camera takes of a planar target.

    Args:
        target: the printed target (its texture, margin included, is what the camera sees).
        target2cam: ``(4, 4)`` maps points from the target frame into the camera frame (m).
        camera_matrix: ``(3, 3)`` ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (px).
        dist_coeffs: OpenCV's distortion ``(k,)``, ``k`` in 4, 5, 8, 12, 14 (zeros or None: pinhole).
        image_size: ``(width, height)`` (px).
        supersample: rays per pixel side (the image is traced at ``supersample`` times the
            resolution and box-filtered down).
        blur_sigma_px: Gaussian point spread of the lens, output pixels.
        noise_sigma: Gaussian read noise, grey levels (RMS).
        shot_noise: add photon shot noise (Poisson; ``full_well_e`` electrons at grey level 255).
        exposure: gain on the scene radiance (1: the white paper is grey level 255).
        vignetting: 0..1, strength of the ``cos^4`` falloff: each pixel is scaled by
            ``1 - vignetting * (1 - cos^4(angle of its ray to the optical axis))``.
        background: grey level where the rays miss the target, or an ``(H, W)`` grey /
            ``(H, W, 3)`` BGR image of the scene behind it.
        rng: seed or ``numpy.random.Generator`` for the noise (same seed, same bytes).
        as_bgr: return ``(H, W, 3)`` BGR instead of ``(H, W)`` grey.

    Returns:
        ``(H, W)`` uint8 (or ``(H, W, 3)`` with ``as_bgr``).

    Raises:
        BadInputError: malformed camera, distortion, size or options; a ``target2cam`` that puts the
            target behind the camera, or the camera behind the target's printed side.
    """
    if not isinstance(target, TargetSpec):
        raise BadInputError(f"target must be a TargetSpec, got {type(target).__name__}")
    grid = ray_grid(camera_matrix, dist_coeffs, image_size, supersample)
    width, height = grid.image_size
    target2cam = _check_view(target2cam, target)
    blur_sigma_px = _check_level("blur_sigma_px", blur_sigma_px)
    noise_sigma = _check_level("noise_sigma", noise_sigma)
    exposure = _check_level("exposure", exposure)
    vignetting = _check_level("vignetting", vignetting, 1.0)
    full_well_e = _check_level("full_well_e", full_well_e)
    if shot_noise and full_well_e <= 0:
        raise BadInputError("full_well_e must be a positive number of electrons for shot noise")
    back = _background(background, width, height)

    ppm = texture_pixels_per_m(target, target2cam, grid)
    texture, corner_xy = _texture(target, ppm)
    h = _texel_homography(target2cam, corner_xy, ppm)
    s = grid.supersample

    # Trace only the output pixels that can see the target; the rest is background.
    rows, cols = _region_of_interest(h, grid, texture.shape)
    texel = _remap_map(h, grid, texture.shape, (slice(rows.start * s, rows.stop * s),
                                                 slice(cols.start * s, cols.stop * s)))
    sampled = cv2.remap(texture, texel, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    sampled = sampled.astype(np.float32)
    if s > 1:
        sampled = cv2.resize(sampled, (cols.stop - cols.start, rows.stop - rows.start), interpolation=cv2.INTER_AREA)
    # Premultiplied compositing: grey was sampled with its coverage, so add the uncovered background.
    radiance = np.empty((height, width), np.float32)
    radiance[:] = back
    seen = radiance[rows, cols]
    seen *= 1.0 - sampled[..., 1] * np.float32(1 / 255)
    seen += sampled[..., 0]

    gain = np.float32(exposure)
    if vignetting > 0:
        radiance *= gain * (1.0 - np.float32(vignetting) * (1.0 - grid.cos4))
    elif exposure != 1.0:
        radiance *= gain
    if blur_sigma_px > 0:
        radiance = cv2.GaussianBlur(radiance, (0, 0), blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    if shot_noise or noise_sigma > 0:
        rng = np.random.default_rng(rng)
        if shot_noise:
            per_level = full_well_e / 255.0
            electrons = rng.poisson(np.maximum(radiance, 0.0).astype(np.float64) * per_level)
            radiance = (electrons / per_level).astype(np.float32)
        if noise_sigma > 0:
            radiance += rng.standard_normal(radiance.shape, dtype=np.float32) * np.float32(noise_sigma)
    image = np.clip(np.rint(radiance), 0, 255).astype(np.uint8)
    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if as_bgr else image


def project_points(points_in_target, target2cam, camera_matrix, dist_coeffs) -> np.ndarray:
    """Pixels ``(K, 2)`` of points ``(K, 3)`` of the target frame (m), through ``cv2.projectPoints``.

    ``target2cam`` ``(4, 4)`` maps target points into the camera frame; ``camera_matrix`` ``(3, 3)``
    and ``dist_coeffs`` ``(k,)`` are OpenCV's. Points at or behind the camera (z <= 0) are NaN.
    These are the ground-truth positions of the features :func:`render_view` draws.
    """
    k, d = _check_camera(camera_matrix, dist_coeffs)
    target2cam = check_transform(target2cam, "target2cam")
    points = np.asarray(points_in_target, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise BadInputError(f"points_in_target has shape {points.shape}, expected (K, 3)")
    if len(points) == 0:
        return np.zeros((0, 2))
    rvec, _ = cv2.Rodrigues(target2cam[:3, :3])
    pixels, _ = cv2.projectPoints(points, rvec, target2cam[:3, 3], k, d)
    pixels = pixels.reshape(-1, 2)
    behind = points @ target2cam[2, :3] + target2cam[2, 3] <= 0
    pixels[behind] = np.nan
    return pixels
