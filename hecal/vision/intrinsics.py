"""Camera intrinsics: the pinhole camera matrix and OpenCV lens distortion of one camera mode.

:class:`CameraIntrinsics` holds a ``(3, 3)`` camera matrix ``K`` (px), the distortion
coefficients in OpenCV's order and the image size ``(width, height)`` (px) they belong to.
The distortion model is named from the number of coefficients ``k``:

======  ===========================  ==============================================
``k``   :attr:`~CameraIntrinsics.model`  coefficients
======  ===========================  ==============================================
0       ``pinhole``                  none
4, 5    ``plumb-bob``                ``k1 k2 p1 p2 [k3]`` (radial-tangential)
8       ``rational``                 ``... k4 k5 k6``
12      ``thin-prism``               ``... s1 s2 s3 s4``
14      ``tilted``                   ``... tau_x tau_y``
======  ===========================  ==============================================

Pixel coordinates follow OpenCV: the centre of the top-left pixel is ``(0, 0)``, so an image
``w`` px wide spans ``[-0.5, w - 0.5]``.

:func:`load_intrinsics` reads (``format="auto"`` decides from the suffix, then the content):

``opencv``
    An OpenCV ``FileStorage`` file (YAML or XML, read with ``cv2.FileStorage``), as OpenCV's
    calibration sample writes it: ``camera_matrix``, ``distortion_coefficients``,
    ``image_width``, ``image_height`` (``avg_reprojection_error`` becomes ``rms_px``). Key names
    are matched without regard to case or underscores, and these spellings are accepted too:
    ``K`` / ``cameraMatrix``, ``D`` / ``distCoeffs`` / ``dist_coeffs``, ``image_size`` /
    ``cameraResolution`` (``[width, height]``, OpenCV's interactive calibration app, whose
    ``cameraMatrix_std_dev`` / ``dist_coeffs_std_dev`` become :attr:`~CameraIntrinsics.std`).
    Matrices may be ``!!opencv-matrix`` or plain sequences. Written by :func:`save_intrinsics`.
``ros``
    A ROS ``sensor_msgs/CameraInfo`` YAML as ``camera_calibration_parsers`` writes it:
    ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix: {rows: 3, cols: 3, data}``,
    ``distortion_model`` (``plumb_bob`` or ``rational_polynomial``; ``equidistant``, the fisheye
    model, is refused), ``distortion_coefficients: {rows, cols, data}``. The rectification and
    projection matrices are ignored: hecal works on raw (distorted) images with ``K`` and ``D``.
``depthai``
    A Luxonis calibration JSON as ``dai.CalibrationHandler.eepromToJsonFile`` writes it:
    ``cameraData`` is a list of ``[socket, {width, height, intrinsicMatrix, distortionCoeff,
    cameraType, ...}]``. ``camera`` picks the socket (``"CAM_A"``, ``0``, ``"RGB"``, a
    ``dai.CameraBoardSocket``). The 14 stored coefficients are trimmed of trailing zeros to the
    shortest model that holds them. Fisheye (``cameraType`` 1) and other non-perspective
    cameras are refused.
``industrial-calibration``
    ROS-Industrial ``industrial_calibration``'s ``cal_data.yaml``: ``intrinsics: {fx, fy, cx,
    cy}`` (a pinhole camera without distortion). The file has no image size: it is read from the
    first image its ``data`` list names (relative to the file), or given as ``native_size``.

``size=(width, height)`` returns the intrinsics for another resolution of the same sensor mode
(:meth:`CameraIntrinsics.scaled_to`). Every problem with a file is a
:class:`~hecal.errors.BadInputFileError` with a one-line message that names the file.

:func:`calibrate_intrinsics` calibrates a camera from target views with
``cv2.calibrateCameraExtended`` and says how far to trust the answer (1-sigma per parameter,
per-view errors, warnings about too few, too alike or badly spread views).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hecal.errors import BadInputError, BadInputFileError
from hecal.fileio import open_filestorage, opencv_message, parse_json, parse_yaml, read_text_file

FORMATS = ("opencv", "ros", "depthai", "industrial-calibration")

#: Distortion-coefficient count -> model name.
MODELS = {0: "pinhole", 4: "plumb-bob", 5: "plumb-bob", 8: "rational", 12: "thin-prism", 14: "tilted"}
#: OpenCV's distortion coefficients, in order.
DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y")
#: The order of OpenCV's ``stdDeviationsIntrinsics``: fx, fy, cx, cy (px), then the distortion.
PARAMETER_NAMES = ("fx", "fy", "cx", "cy", *DIST_NAMES)
_PX_PARAMETERS = ("fx", "fy", "cx", "cy")

#: depthai ``CameraBoardSocket`` names -> board socket number (legacy aliases included).
DEPTHAI_SOCKETS = {
    **{f"CAM_{letter}": i for i, letter in enumerate("ABCDEFGHIJ")},
    "RGB": 0, "CENTER": 0, "LEFT": 1, "RIGHT": 2, "VERTICAL": 3,
}
_DEPTHAI_MODELS = {0: "perspective", 1: "fisheye", 2: "equirectangular", 3: "radial division"}

#: Pure resize when the requested size matches the aspect ratio to within this many pixels.
ASPECT_TOLERANCE_PX = 1.0
#: :meth:`CameraIntrinsics.scaled_to` refuses a centre crop that cuts more than this fraction.
MAX_CROP_FRACTION = 0.5

#: :func:`calibrate_intrinsics`: fewer usable views is an error; fewer than ``RECOMMENDED_VIEWS``
#: is a warning. The default model (``flags=None``) fixes the tangential terms p1, p2 below
#: ``TANGENTIAL_MIN_VIEWS`` views, and k3 below ``K3_MIN_VIEWS`` views or when the points cover
#: less than ``K3_MIN_COVERAGE`` of the image: with few views or no points near the edges those
#: terms fit the noise and trade off against fx, fy, cx, cy and k1, k2.
MIN_VIEWS = 3
RECOMMENDED_VIEWS = 10
TANGENTIAL_MIN_VIEWS = 10
K3_MIN_VIEWS = 20
K3_MIN_COVERAGE = 0.5
#: Warning thresholds: the target planes of all views within this angle of each other (deg);
#: relative 1-sigma of fx above this; image area covered by the views' point hulls below this;
#: a corner region (a fifth of the width and height) covered less than ``CORNER_MIN_COVERAGE``.
MIN_VIEW_SPREAD_DEG = 20.0
MAX_RELATIVE_FOCAL_SIGMA = 0.01
MIN_COVERAGE = 0.5
CORNER_MIN_COVERAGE = 0.25
#: A view whose RMS is above this many times the median (and above OUTLIER_VIEW_MIN_PX) is flagged.
OUTLIER_VIEW_RATIO = 3.0
OUTLIER_VIEW_MIN_PX = 0.5
HIGH_RMS_PX = 1.0
_COVERAGE_CELLS = 64  # cells along the longer image side for the coverage mask

_YAML_SUFFIXES = (".yaml", ".yml")


# ---------------------------------------------------------------------------- the intrinsics


@dataclass(eq=False)
class CameraIntrinsics:
    """One camera mode's pinhole matrix, lens distortion and image size.

    Attributes:
        camera_matrix: ``(3, 3)`` ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in px.
        dist_coeffs: ``(k,)`` OpenCV distortion coefficients (:data:`DIST_NAMES` order),
            ``k`` in 0, 4, 5, 8, 12, 14 (unitless).
        image_size: ``(width, height)`` in px.
        rms_px: RMS reprojection error of the calibration (px), if known: OpenCV's
            ``sqrt(mean(dx^2 + dy^2))`` over all points, so ``sqrt(2)`` times a per-axis noise.
        std: 1-sigma of each estimated parameter by name (:data:`PARAMETER_NAMES`; fx, fy, cx,
            cy in px, distortion unitless); parameters held fixed are absent. ``None`` if unknown.
        source: where the intrinsics came from (a file, a calibration, a rescaling).
        per_view_rms_px: ``(N,)`` RMS reprojection error of each calibration view (px).
        warnings: reasons to distrust the calibration, one sentence each.
        diagnostics: calibration quality figures (view count, coverage fraction, view spread
            in deg, flags), with units in the keys.

    Construction validates: finite values, fx, fy > 0, a camera matrix with last row
    ``[0, 0, 1]``, the principal point inside the image, a positive image size. Problems are
    :class:`~hecal.errors.BadInputError`.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    rms_px: float | None = None
    std: dict[str, float] | None = None
    source: str = ""
    per_view_rms_px: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)

    def __post_init__(self):
        self.camera_matrix = _checked_camera_matrix(self.camera_matrix)
        self.dist_coeffs = _checked_dist(self.dist_coeffs)
        self.image_size = _checked_size(self.image_size, "image_size")
        width, height = self.image_size
        cx, cy = self.camera_matrix[0, 2], self.camera_matrix[1, 2]
        if not (-0.5 <= cx <= width - 0.5 and -0.5 <= cy <= height - 0.5):
            raise BadInputError(
                f"principal point ({cx:g}, {cy:g}) px is outside the {width}x{height} image: "
                "is the image size the one the camera was calibrated at?"
            )
        if self.rms_px is not None:
            self.rms_px = float(self.rms_px)
            if not math.isfinite(self.rms_px) or self.rms_px < 0:
                raise BadInputError(f"rms_px is {self.rms_px}: it must be a finite number >= 0")
        if self.std is not None:
            self.std = _checked_std(self.std)
        if self.per_view_rms_px is not None:
            self.per_view_rms_px = np.asarray(self.per_view_rms_px, dtype=float).ravel()
        self.warnings = list(self.warnings)

    # -- read-only views
    @property
    def fx(self) -> float:
        """Focal length along x (px)."""
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y (px)."""
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x (px)."""
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y (px)."""
        return float(self.camera_matrix[1, 2])

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @property
    def model(self) -> str:
        """The distortion model: ``pinhole``, ``plumb-bob``, ``rational``, ``thin-prism``, ``tilted``."""
        return MODELS[len(self.dist_coeffs)]

    def scaling_to(self, width: int, height: int) -> Scaling:
        """How :meth:`scaled_to` would map this image onto ``width`` x ``height`` px.

        * Same aspect ratio (to within :data:`ASPECT_TOLERANCE_PX` of rounding): a plain resize,
          ``sx = width / W``, ``sy = height / H``.
        * Another aspect ratio: the image is resized by ``s = max(sx, sy)`` so that it covers the
          target, then cropped about its centre along the other axis (what depthai's
          ``getCameraIntrinsics`` assumes for a 4:3 sensor streamed at 16:9). Only the two sizes
          are known, so this is the smallest centred crop: a sensor mode that crops both axes
          before binning (an IMX378's 1920x1080 is 3840x2160 cut from 4056x3040, binned 2x, not
          4056x3040 scaled x0.473) is not what this computes: calibrate at the mode you stream.

        Raises:
            BadInputError: the target cannot be the same sensor mode: a crop that would cut more
                than :data:`MAX_CROP_FRACTION` of the image (e.g. portrait from landscape), or a
                crop of an upscaled image (a wider field of view than was calibrated).
        """
        width, height = _checked_size((width, height), "the requested size")
        w0, h0 = self.image_size
        sx, sy = width / w0, height / h0
        if abs(w0 * sy - width) < ASPECT_TOLERANCE_PX and abs(h0 * sx - height) < ASPECT_TOLERANCE_PX:
            return Scaling("resize", sx, sy, 0.0, 0.0, (w0, h0), (width, height))
        num, den = (width, w0) if sx >= sy else (height, h0)
        s = num / den
        cut_x, cut_y = (w0 * num - width * den) / (2 * den), (h0 * num - height * den) / (2 * den)
        axis, cut, extent = ("columns", cut_x, w0 * s) if cut_x > cut_y else ("rows", cut_y, h0 * s)
        fraction = 2 * cut / extent
        what = f"{w0}x{h0} px intrinsics cannot give {width}x{height} px"
        if fraction > MAX_CROP_FRACTION:
            raise BadInputError(
                f"{what}: it would cut {fraction:.0%} of the image {axis}, so it is not the same "
                "sensor mode (portrait vs landscape, or another sensor crop): calibrate the camera "
                f"at {width}x{height}"
            )
        if s > 1 + 1e-9:
            raise BadInputError(
                f"{what}: the aspect ratio differs and the image would be upscaled x{s:.3g}, so "
                f"the field of view was never calibrated: calibrate the camera at {width}x{height} "
                "or load intrinsics calibrated at a larger size"
            )
        return Scaling("crop", s, s, cut_x, cut_y, (w0, h0), (width, height))

    def scaled_to(self, width: int, height: int) -> CameraIntrinsics:
        """The intrinsics of the same sensor mode streamed at ``width`` x ``height`` px.

        Uses OpenCV's pixel-centre convention (pixel ``(0, 0)``'s centre is at 0):
        ``cx' = (cx + 0.5) * sx - 0.5 - cut_x`` (likewise y), ``fx' = fx * sx``, ``fy' = fy * sy``;
        the skew scales with ``sx``. depthai's ``getCameraIntrinsics`` scales ``cx`` without the
        half-pixel terms, a difference of ``0.5 * (s - 1)`` px. Distortion coefficients act on
        normalised coordinates and do not change; ``std``, ``rms_px`` and the per-view errors
        scale with the image. See :meth:`scaling_to` for when it is a resize or a centre crop,
        and when it is refused; :attr:`source` says which was done.
        """
        scaling = self.scaling_to(width, height)
        if scaling.is_identity:
            return self  # the same object: nothing to change
        sx, sy = scaling.sx, scaling.sy
        (num_x, den_x), (num_y, den_y) = scaling.ratios
        k = self.camera_matrix.copy()
        # multiply, then divide: 1920 -> 1280 gives fx * 1280 / 1920, correctly rounded
        k[0, 0] = k[0, 0] * num_x / den_x
        k[0, 1] = k[0, 1] * num_x / den_x
        k[1, 1] = k[1, 1] * num_y / den_y
        k[0, 2] = (k[0, 2] + 0.5) * num_x / den_x - 0.5 - scaling.cut_x
        k[1, 2] = (k[1, 2] + 0.5) * num_y / den_y - 0.5 - scaling.cut_y
        std = None
        if self.std is not None:
            factor = {"fx": sx, "cx": sx, "fy": sy, "cy": sy}
            std = {name: value * factor.get(name, 1.0) for name, value in self.std.items()}
        mean = math.sqrt(sx * sy)
        try:
            return replace(
                self,
                camera_matrix=k,
                image_size=scaling.size,
                rms_px=None if self.rms_px is None else self.rms_px * mean,
                std=std,
                per_view_rms_px=None if self.per_view_rms_px is None else self.per_view_rms_px * mean,
                source=f"{self.source}; {scaling.describe()}" if self.source else scaling.describe(),
                warnings=list(self.warnings),
                diagnostics=dict(self.diagnostics),
            )
        except BadInputError as exc:
            raise BadInputError(f"{scaling.describe()}: {exc}") from None

    def __repr__(self) -> str:
        return (
            f"CameraIntrinsics({self.width}x{self.height} px, fx={self.fx:.6g}, fy={self.fy:.6g}, "
            f"cx={self.cx:.6g}, cy={self.cy:.6g}, {self.model} {np.round(self.dist_coeffs, 6).tolist()}"
            + (f", rms={self.rms_px:.3g} px" if self.rms_px is not None else "")
            + (f", source={self.source!r}" if self.source else "")
            + ")"
        )


@dataclass(frozen=True)
class Scaling:
    """A change of resolution (:meth:`CameraIntrinsics.scaling_to`).

    Attributes:
        mode: ``"resize"`` (same aspect ratio) or ``"crop"`` (resize by ``sx == sy``, then a
            centre crop).
        sx, sy: scale factors (new px per old px).
        cut_x, cut_y: px cut off each side (left and right, top and bottom) after the resize.
        from_size, size: ``(width, height)`` before and after, px.
    """

    mode: str
    sx: float
    sy: float
    cut_x: float
    cut_y: float
    from_size: tuple[int, int]
    size: tuple[int, int]

    @property
    def ratios(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """``((new, old) px along x, (new, old) px along y)``: the scale factors as exact ratios."""
        (w0, h0), (w, h) = self.from_size, self.size
        if self.mode == "resize":
            return (w, w0), (h, h0)
        ratio = (w, w0) if self.cut_x <= self.cut_y else (h, h0)
        return ratio, ratio

    @property
    def is_identity(self) -> bool:
        return self.from_size == self.size

    def describe(self) -> str:
        (w0, h0), (w, h) = self.from_size, self.size
        if self.mode == "resize":
            factor = f"x{self.sx:.6g}" if abs(self.sx - self.sy) < 1e-12 else f"x{self.sx:.6g}, y{self.sy:.6g}"
            return f"resized {w0}x{h0} -> {w}x{h} px ({factor}, same aspect ratio)"
        axis, cut = ("columns", self.cut_x) if self.cut_x > self.cut_y else ("rows", self.cut_y)
        side = "left and right" if axis == "columns" else "top and bottom"
        return (
            f"resized {w0}x{h0} px x{self.sx:.6g} and centre-cropped to {w}x{h} px "
            f"({cut:.6g} px {axis} cut off {side}; the aspect ratio differs)"
        )


def _checked_size(size, name: str) -> tuple[int, int]:
    try:
        width, height = size
    except (TypeError, ValueError):
        raise BadInputError(f"{name} {size!r} must be (width, height) in px") from None
    out = []
    for value in (width, height):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise BadInputError(f"{name} {size!r} must be two whole numbers (width, height) in px")
        if not math.isfinite(value) or value != int(value) or value <= 0:
            raise BadInputError(f"{name} {tuple(size)!r} must be two positive whole numbers of px")
        out.append(int(value))
    return out[0], out[1]


def _checked_camera_matrix(matrix) -> np.ndarray:
    try:
        k = np.array(matrix, dtype=float)
    except (TypeError, ValueError):
        raise BadInputError("the camera matrix is not a 3x3 array of numbers") from None
    if k.shape in ((9,), (1, 9), (9, 1)):
        k = k.reshape(3, 3)  # a flat row-major list of 9 numbers
    if k.shape != (3, 3):
        raise BadInputError(f"the camera matrix has shape {k.shape}: it must be 3x3")
    if not np.all(np.isfinite(k)):
        raise BadInputError("the camera matrix contains NaN or infinite values: recalibrate the camera")
    if not np.allclose(k[2], (0.0, 0.0, 1.0), atol=1e-9) or abs(k[1, 0]) > 1e-9 * max(1.0, abs(k[1, 1])):
        raise BadInputError(
            f"the camera matrix {k.tolist()} is not of the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]]: "
            "is it transposed, or a projection matrix?"
        )
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise BadInputError(
            f"the focal lengths fx = {k[0, 0]:g}, fy = {k[1, 1]:g} px must be positive: "
            "the camera is uncalibrated or the matrix is wrong"
        )
    k[1, 0] = k[2, 0] = k[2, 1] = 0.0
    k[2, 2] = 1.0
    return k


def _checked_dist(dist) -> np.ndarray:
    try:
        d = np.array([] if dist is None else dist, dtype=float).ravel()
    except (TypeError, ValueError):
        raise BadInputError("the distortion coefficients are not a list of numbers") from None
    if len(d) not in MODELS:
        raise BadInputError(
            f"{len(d)} distortion coefficients: OpenCV models have 0, 4, 5, 8, 12 or 14 "
            "(k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tau_x tau_y]]]])"
        )
    if not np.all(np.isfinite(d)):
        raise BadInputError("the distortion coefficients contain NaN or infinite values: recalibrate the camera")
    return d


def _checked_std(std) -> dict[str, float]:
    if not isinstance(std, dict):
        raise BadInputError("std must be a dict of parameter name -> 1-sigma")
    out = {}
    for name, value in std.items():
        if name not in PARAMETER_NAMES:
            raise BadInputError(f"std has unknown parameter {name!r}: use {', '.join(PARAMETER_NAMES)}")
        value = float(value)
        if not math.isfinite(value) or value < 0:
            raise BadInputError(f"std of {name} is {value}: a 1-sigma must be a finite number >= 0")
        out[name] = value
    return out


def trimmed_dist(dist) -> np.ndarray:
    """``dist`` without trailing zeros, cut to the shortest OpenCV model that holds its non-zeros.

    All zeros give ``()`` (pinhole); ``k1 k2 p1 p2`` stay 5 long (``k3 = 0``).
    """
    d = np.asarray(dist, dtype=float).ravel()
    nonzero = np.flatnonzero(d)
    if len(nonzero) == 0:
        return d[:0]
    needed = nonzero[-1] + 1
    length = min(n for n in MODELS if n >= max(needed, 5))
    out = np.zeros(length)
    out[: min(length, len(d))] = d[:length]
    return out


# ------------------------------------------------------------------------------------ loading


def load_intrinsics(
    path, camera=None, size=None, format: str = "auto", native_size=None
) -> CameraIntrinsics:
    """Read camera intrinsics from a file (see the module docstring for the formats).

    Args:
        path: the file.
        camera: depthai files only: the camera, by socket name (``"CAM_A"``, ``"RGB"``) or board
            socket number (``0``). Required when the file holds more than one calibrated camera.
        size: ``(width, height)`` px to return the intrinsics for, if not the resolution they
            were calibrated at (:meth:`CameraIntrinsics.scaled_to`: resize or centre crop).
        format: ``"auto"`` or one of :data:`FORMATS`.
        native_size: ``(width, height)`` px the file's intrinsics were calibrated at, for files
            that do not say (an OpenCV file without ``image_width``; ``industrial-calibration``
            without readable images). A file that states its size must agree with it.

    Returns:
        validated :class:`CameraIntrinsics`; ``source`` names the file (and camera, and scaling).

    Raises:
        BadInputFileError: the file is missing, unreadable, malformed or holds invalid intrinsics.
        BadInputError: bad arguments, or a ``size`` that cannot be the same sensor mode.
    """
    path = Path(path)
    if format not in ("auto", *FORMATS):
        raise BadInputError(f"intrinsics format {format!r} is unknown: use auto or {', '.join(FORMATS)}")
    if native_size is not None:
        native_size = _checked_size(native_size, "native_size")
    if size is not None:
        size = _checked_size(size, "size")
    if not path.exists():
        raise BadInputFileError(f"{path}: no such file: check the path")
    if path.is_dir():
        raise BadInputFileError(f"{path} is a directory: give an intrinsics file")
    text = _read_text(path)
    if format == "auto":
        format = detect_format(path, text)
    if camera is not None and format != "depthai":
        raise BadInputError(
            f"camera={camera!r} picks a camera in a depthai calibration file, but {path} is a "
            f"{format} file with one camera: drop camera"
        )
    if format == "opencv":
        intrinsics = _load_opencv(path, native_size)
    elif format == "depthai":
        intrinsics = _load_depthai(path, text, camera, native_size)
    else:
        data = parse_yaml(text, path)
        if format == "ros":
            intrinsics = _load_ros(path, data, native_size)
        else:
            intrinsics = _load_industrial(path, data, native_size)
    if size is not None:
        intrinsics = intrinsics.scaled_to(*size)
    return intrinsics


def detect_format(path, text: str | None = None) -> str:
    """The intrinsics format of ``path`` (one of :data:`FORMATS`), from its suffix and content."""
    path = Path(path)
    if text is None:
        text = _read_text(path)
    head = text[:4096].lstrip()
    suffix = path.suffix.lower()
    if suffix == ".xml" or head.startswith(("%YAML", "<?xml", "<opencv_storage")) or "!!opencv-matrix" in head:
        return "opencv"
    if suffix == ".json" or head.startswith(("{", "[")):
        return "depthai"
    data = parse_yaml(text, path)
    if not isinstance(data, dict):
        raise BadInputFileError(
            f"{path}: expected a mapping of intrinsics (OpenCV, ROS camera_info, depthai JSON or "
            f"industrial_calibration), found {type(data).__name__}"
        )
    if isinstance(data.get("camera_matrix"), dict):
        return "ros"
    if isinstance(data.get("intrinsics"), dict):
        return "industrial-calibration"
    if set(_OPENCV_ALIASES["camera_matrix"]) & {_norm(k) for k in data}:
        return "opencv"  # plain YAML with OpenCV's key names: cv2.FileStorage reads it
    raise BadInputFileError(
        f"{path}: no camera intrinsics found (no camera_matrix, K or intrinsics key): give an OpenCV, "
        "ROS camera_info, depthai calibration JSON or industrial_calibration file"
    )


def _read_text(path: Path) -> str:
    return read_text_file(path, "an intrinsics file", "save the camera calibration into it first")


def _made(path: Path, where: str, native_size, **kwargs) -> CameraIntrinsics:
    """:class:`CameraIntrinsics` with the file in front of any validation message."""
    if native_size is not None and tuple(kwargs["image_size"]) != native_size:
        (w, h), (nw, nh) = kwargs["image_size"], native_size
        raise BadInputFileError(
            f"{where}: the file says {w}x{h} px but native_size is {nw}x{nh} px: drop native_size, "
            "or give size= to rescale"
        )
    try:
        return CameraIntrinsics(source=where, **kwargs)
    except BadInputError as exc:
        raise BadInputFileError(f"{where}: {exc}") from None


def _number(value, where: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadInputFileError(f"{where}: {name} is {value!r}, not a number")
    return float(value)


def _numbers(values, where: str, name: str) -> list[float]:
    if not isinstance(values, list):
        raise BadInputFileError(f"{where}: {name} must be a list of numbers, found {type(values).__name__}")
    return [_number(v, where, f"an entry of {name}") for v in values]


# ---------------------------------------------------------------------------- OpenCV


def _norm(key: str) -> str:
    return str(key).lower().replace("_", "").replace("-", "")


#: Accepted OpenCV key names, normalised by :func:`_norm` (lower case, no underscores).
_OPENCV_ALIASES = {
    "camera_matrix": ("cameramatrix", "k", "intrinsicmatrix", "cammat"),
    "distortion_coefficients": ("distortioncoefficients", "distcoeffs", "distcoeff", "d", "distortion"),
    "image_width": ("imagewidth", "width"),
    "image_height": ("imageheight", "height"),
    "image_size": ("imagesize", "cameraresolution", "resolution"),
    "rms": ("rmsreprojectionerrorpx", "avgreprojectionerror", "rms"),
    "per_view": ("perviewreprojectionerrorspx", "perviewreprojectionerrors"),
    "std": ("stddev",),
    "camera_matrix_std": ("cameramatrixstddev",),
    "dist_std": ("distcoeffsstddev",),
    "warnings": ("calibrationwarnings",),
}


def _node_array(node):
    """A FileNode as a float array: a matrix, a (nested) sequence of numbers or a number; else None."""
    if node.isMap():
        mat = node.mat()
        return None if mat is None else np.asarray(mat, dtype=float)
    if node.isSeq():
        rows = []
        for i in range(node.size()):
            item = node.at(i)
            if item.isSeq():
                rows.append([item.at(j).real() if item.at(j).isReal() or item.at(j).isInt() else math.nan
                             for j in range(item.size())])
            elif item.isReal() or item.isInt():
                rows.append(item.real())
            else:
                return None
        try:
            return np.array(rows, dtype=float)
        except ValueError:
            return None
    if node.isReal() or node.isInt():
        return np.array(node.real())
    return None


def _load_opencv(path: Path, native_size) -> CameraIntrinsics:

    layout = "expected camera_matrix, distortion_coefficients, image_width and image_height"
    storage = open_filestorage(path, layout)
    try:
        root = storage.root()
        keys = {}
        for key in root.keys() if root.isMap() else []:
            keys.setdefault(_norm(key), key)
        found = {}
        for role, aliases in _OPENCV_ALIASES.items():
            for alias in aliases:
                if alias in keys:
                    found[role] = (keys[alias], storage.getNode(keys[alias]))
                    break

        def array(role, what):
            key, node = found[role]
            value = _node_array(node)
            if value is None:
                raise BadInputFileError(f"{path}: {key} is not {what}: {layout}")
            return key, value

        if "camera_matrix" not in found:
            raise BadInputFileError(f"{path}: no camera_matrix (or K, cameraMatrix): {layout}")
        k_key, k = array("camera_matrix", "a 3x3 matrix")
        if k.size != 9:
            raise BadInputFileError(f"{path}: {k_key} has {k.size} values ({'x'.join(map(str, k.shape))}): "
                                    "a camera matrix is 3x3")
        if "distortion_coefficients" in found:
            d_key, node = found["distortion_coefficients"]
            d = _node_array(node)
            if d is None:
                d = np.zeros(0) if node.isMap() and node.getNode("rows").real() * node.getNode("cols").real() == 0 \
                    else None
            if d is None:
                raise BadInputFileError(f"{path}: {d_key} is not a list or matrix of numbers: {layout}")
        else:
            raise BadInputFileError(
                f"{path}: no distortion_coefficients (or D, distCoeffs): {layout}; write an empty "
                "matrix for a camera without distortion"
            )
        size = None
        if "image_width" in found and "image_height" in found:
            w = _node_array(found["image_width"][1])
            h = _node_array(found["image_height"][1])
            if w is None or h is None or w.size != 1 or h.size != 1:
                raise BadInputFileError(f"{path}: image_width and image_height must be numbers (px)")
            size = (float(w), float(h))
        elif "image_size" in found:
            s_key, s = array("image_size", "[width, height]")
            if s.size != 2:
                raise BadInputFileError(f"{path}: {s_key} must be [width, height] in px")
            size = tuple(float(v) for v in s.ravel())
        elif "image_width" in found or "image_height" in found:
            raise BadInputFileError(f"{path}: it has only one of image_width and image_height: give both (px)")
        if size is None:
            if native_size is None:
                raise BadInputFileError(
                    f"{path} does not say its image size: add image_width and image_height (px, the resolution "
                    "it was calibrated at) to the file (from Python: load_intrinsics(..., native_size=(w, h)))"
                )
            size = native_size
        try:
            size = _checked_size(size, "the image size")
        except BadInputError as exc:
            raise BadInputFileError(f"{path}: {exc}") from None
        rms = None
        if "rms" in found:
            _, value = array("rms", "a number")
            rms = float(value.ravel()[0]) if value.size == 1 else None
        per_view = array("per_view", "a list of numbers")[1].ravel() if "per_view" in found else None
        std = _opencv_std(path, found, len(d.ravel()))
        warnings = []
        if "warnings" in found:
            node = found["warnings"][1]
            if node.isString():  # XML reads a one-string sequence back as a string
                warnings = [node.string()]
            elif node.isSeq():
                warnings = [node.at(i).string() for i in range(node.size()) if node.at(i).isString()]
    finally:
        storage.release()
    return _made(path, str(path), native_size, camera_matrix=k, dist_coeffs=d, image_size=size,
                 rms_px=rms, std=std, per_view_rms_px=per_view, warnings=warnings)


def _opencv_std(path: Path, found: dict, n_dist: int) -> dict | None:
    """1-sigma from hecal's ``std_dev`` map or the interactive calibration app's two vectors."""
    if "std" in found:
        node = found["std"][1]
        if not node.isMap():
            raise BadInputFileError(f"{path}: std_dev must be a map of parameter name -> 1-sigma")
        std = {}
        for key in node.keys():
            name = key[:-3] if key.endswith("_px") and key[:-3] in _PX_PARAMETERS else key
            if name not in PARAMETER_NAMES:
                raise BadInputFileError(f"{path}: std_dev has unknown parameter {key!r}")
            std[name] = node.getNode(key).real()
        return std
    if "camera_matrix_std" in found:
        values = _node_array(found["camera_matrix_std"][1])
        std = dict(zip(_PX_PARAMETERS, [] if values is None else values.ravel()))
        if "dist_std" in found:
            dist = _node_array(found["dist_std"][1])
            std.update(zip(DIST_NAMES[:n_dist], [] if dist is None else dist.ravel()))
        return {name: value for name, value in std.items() if value > 0} or None
    return None


def save_intrinsics(path, intrinsics: CameraIntrinsics) -> Path:
    """Write intrinsics as an OpenCV FileStorage file that :func:`load_intrinsics` reads back.

    Args:
        path: ``.yaml`` / ``.yml`` (YAML) or ``.xml`` (XML): OpenCV picks the syntax from it.
        intrinsics: what to write.

    The layout is the one OpenCV's calibration sample writes (``image_width``, ``image_height``,
    ``camera_matrix``, ``distortion_coefficients``), so other OpenCV tools read it, plus, when
    known: ``distortion_model``, ``rms_reprojection_error_px``, ``std_dev`` (``fx_px``, ``fy_px``,
    ``cx_px``, ``cy_px``, ``k1``, ...), ``per_view_reprojection_errors_px`` and
    ``calibration_warnings``. Doubles are written exactly.
    """
    import cv2

    path = Path(path)
    if path.suffix.lower() not in (*_YAML_SUFFIXES, ".xml"):
        raise BadInputError(f"{path}: an OpenCV FileStorage intrinsics file must end .yaml, .yml or .xml")
    if not isinstance(intrinsics, CameraIntrinsics):
        raise BadInputError(f"save_intrinsics needs CameraIntrinsics, got {type(intrinsics).__name__}")
    if not path.parent.is_dir():
        raise BadInputFileError(f"{path}: cannot write it: directory {path.parent} does not exist")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    except (cv2.error, SystemError) as exc:
        raise BadInputFileError(f"{path}: cannot write it ({opencv_message(exc)})") from None
    if not storage.isOpened():
        raise BadInputFileError(f"{path}: cannot write it (OpenCV could not open it for writing)")
    try:
        storage.writeComment(
            "hecal camera intrinsics. Units: pixels (image size, camera matrix, errors); distortion "
            "in OpenCV order k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tau_x tau_y]]]], pixel (0, 0) "
            "centred at 0."
        )
        if intrinsics.source:
            storage.write("source", intrinsics.source)
        storage.write("image_width", intrinsics.width)
        storage.write("image_height", intrinsics.height)
        storage.write("camera_matrix", np.ascontiguousarray(intrinsics.camera_matrix, dtype=np.float64))
        storage.write("distortion_model", intrinsics.model)
        storage.write("distortion_coefficients",
                      np.ascontiguousarray(intrinsics.dist_coeffs.reshape(1, -1), dtype=np.float64))
        if intrinsics.rms_px is not None:
            storage.write("rms_reprojection_error_px", float(intrinsics.rms_px))
        if intrinsics.std:
            storage.startWriteStruct("std_dev", cv2.FileNode_MAP)
            for name in PARAMETER_NAMES:
                if name in intrinsics.std:
                    key = f"{name}_px" if name in _PX_PARAMETERS else name
                    storage.write(key, float(intrinsics.std[name]))
            storage.endWriteStruct()
        if intrinsics.per_view_rms_px is not None and len(intrinsics.per_view_rms_px):
            storage.write("per_view_reprojection_errors_px",
                          np.ascontiguousarray(intrinsics.per_view_rms_px.reshape(-1, 1), dtype=np.float64))
        if intrinsics.warnings:
            storage.startWriteStruct("calibration_warnings", cv2.FileNode_SEQ)
            for warning in intrinsics.warnings:
                storage.write("", warning)
            storage.endWriteStruct()
    finally:
        storage.release()
    return path


# ---------------------------------------------------------------------------- ROS camera_info

#: ROS ``distortion_model`` -> accepted coefficient counts.
_ROS_MODELS = {"plumb_bob": (0, 4, 5), "rational_polynomial": (0, 8, 12, 14)}


def _ros_matrix(path: Path, data: dict, key: str, shapes) -> np.ndarray | None:
    value = data.get(key)
    if value is None:
        return None
    if not isinstance(value, dict) or "data" not in value:
        raise BadInputFileError(f"{path}: {key} must be a mapping with rows, cols and data")
    numbers = np.array(_numbers(value["data"], str(path), f"{key}.data"), dtype=float)
    rows, cols = value.get("rows"), value.get("cols")
    if rows is not None and cols is not None:
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (rows, cols)):
            raise BadInputFileError(f"{path}: {key}.rows and .cols must be whole numbers")
        if rows * cols != len(numbers):
            raise BadInputFileError(
                f"{path}: {key} says {rows}x{cols} but has {len(numbers)} values: fix rows/cols or data"
            )
    if shapes is not None and len(numbers) not in shapes:
        raise BadInputFileError(f"{path}: {key} has {len(numbers)} values, expected {' or '.join(map(str, shapes))}")
    return numbers


def _load_ros(path: Path, data: dict, native_size) -> CameraIntrinsics:
    missing = [key for key in ("image_width", "image_height", "camera_matrix") if key not in data]
    if missing:
        raise BadInputFileError(
            f"{path}: no {', '.join(missing)}: a ROS camera_info file has image_width, image_height, "
            "camera_matrix, distortion_model and distortion_coefficients"
        )
    size = (data["image_width"], data["image_height"])
    try:
        size = _checked_size(size, "image_width x image_height")
    except BadInputError as exc:
        raise BadInputFileError(f"{path}: {exc}") from None
    k = _ros_matrix(path, data, "camera_matrix", (9,))
    d = _ros_matrix(path, data, "distortion_coefficients", None)
    d = np.zeros(0) if d is None else d
    model = data.get("distortion_model")
    if model is None:
        model = "plumb_bob" if len(d) in (0, 4, 5) else "rational_polynomial"
    if model in ("equidistant", "fisheye", "kannala_brandt"):
        raise BadInputFileError(
            f"{path}: distortion_model {model} is a fisheye model, which hecal does not support: "
            "calibrate the camera with plumb_bob or rational_polynomial"
        )
    if model not in _ROS_MODELS:
        raise BadInputFileError(
            f"{path}: distortion_model {model!r} is unknown: use plumb_bob or rational_polynomial"
        )
    if len(d) not in _ROS_MODELS[model]:
        raise BadInputFileError(
            f"{path}: distortion_model {model} with {len(d)} coefficients: {model} has "
            f"{' or '.join(map(str, _ROS_MODELS[model][1:]))}"
        )
    if model == "plumb_bob" and len(d) == 0:
        d = np.zeros(5)
    return _made(path, str(path), native_size, camera_matrix=k, dist_coeffs=d, image_size=size)


# ---------------------------------------------------------------------------- depthai


def depthai_socket(camera) -> int:
    """The board socket number of ``camera``: ``0``, ``"CAM_A"``, ``"rgb"``, a ``dai.CameraBoardSocket``."""
    if isinstance(camera, bool):
        raise BadInputError(f"camera {camera!r} is not a socket: use e.g. 'CAM_A' or 0")
    if isinstance(camera, (int, np.integer)):
        return int(camera)
    name = getattr(camera, "name", None)
    if not isinstance(camera, str) and isinstance(name, str):
        camera = name  # a dai.CameraBoardSocket
    if isinstance(camera, str):
        key = camera.strip().upper().removeprefix("CAMERABOARDSOCKET.")
        if key.lstrip("-").isdigit():
            return int(key)
        if key in DEPTHAI_SOCKETS:
            return DEPTHAI_SOCKETS[key]
    raise BadInputError(
        f"camera {camera!r} is not a depthai board socket: use CAM_A..CAM_J (or RGB, LEFT, RIGHT) "
        "or the socket number"
    )


def _socket_name(socket: int) -> str:
    return f"CAM_{'ABCDEFGHIJ'[socket]}" if 0 <= socket < 10 else f"socket {socket}"


def _load_depthai(path: Path, text: str, camera, native_size) -> CameraIntrinsics:
    data = parse_json(text, path)
    if not isinstance(data, dict) or "cameraData" not in data:
        raise BadInputFileError(
            f"{path}: not a depthai calibration (no cameraData): save one with "
            "device.readCalibration().eepromToJsonFile(path)"
        )
    version = data.get("version")
    if isinstance(version, int) and not isinstance(version, bool) and version < 4:
        raise BadInputFileError(
            f"{path}: depthai calibration version {version} holds no intrinsics: recalibrate the device"
        )
    cameras = {}
    entries = data["cameraData"]
    if not isinstance(entries, list):
        raise BadInputFileError(f"{path}: cameraData must be a list of [socket, camera] pairs")
    for n, entry in enumerate(entries):
        ok = (isinstance(entry, list) and len(entry) == 2 and isinstance(entry[0], int)
              and not isinstance(entry[0], bool) and isinstance(entry[1], dict))
        if not ok:
            raise BadInputFileError(f"{path}: cameraData entry {n} is not a [socket, camera] pair")
        cameras[entry[0]] = entry[1]
    calibrated = {s: c for s, c in cameras.items() if _has_intrinsics(c)}

    def listing(sockets):
        return ", ".join(
            f"{_socket_name(s)} ({cameras[s].get('width')}x{cameras[s].get('height')} px)" for s in sorted(sockets)
        ) or "none"

    if camera is None:
        if len(calibrated) != 1:
            raise BadInputFileError(
                f"{path} holds {len(calibrated)} calibrated cameras: pick one with camera= "
                f"({listing(calibrated)})"
            )
        socket = next(iter(calibrated))
    else:
        socket = depthai_socket(camera)
        if socket not in cameras:
            raise BadInputFileError(
                f"{path}: no {_socket_name(socket)} camera in cameraData: it has {listing(cameras)}"
            )
        if socket not in calibrated:
            raise BadInputFileError(
                f"{path}: {_socket_name(socket)} has no intrinsics: calibrate it, or pick one of "
                f"{listing(calibrated)}"
            )
    info = cameras[socket]
    where = f"{path} [{_socket_name(socket)}]"
    camera_type = info.get("cameraType", 0)
    if camera_type != 0:
        kind = _DEPTHAI_MODELS.get(camera_type, f"cameraType {camera_type!r}")
        raise BadInputFileError(
            f"{where}: a {kind} camera, which hecal does not support: calibrate it with a "
            "perspective model"
        )
    missing = [key for key in ("width", "height", "intrinsicMatrix") if key not in info]
    if missing:
        raise BadInputFileError(f"{where}: no {', '.join(missing)}: is it a depthai calibration file?")
    matrix = info["intrinsicMatrix"]
    if not (isinstance(matrix, list) and len(matrix) == 3 and all(isinstance(r, list) and len(r) == 3 for r in matrix)):
        raise BadInputFileError(f"{where}: intrinsicMatrix must be a 3x3 list of rows")
    k = [_numbers(row, where, "intrinsicMatrix") for row in matrix]
    d = _numbers(info.get("distortionCoeff", []), where, "distortionCoeff")
    if len(d) > 14:
        raise BadInputFileError(f"{where}: {len(d)} distortion coefficients: depthai stores at most 14")
    d = trimmed_dist(d)
    try:
        size = _checked_size((info["width"], info["height"]), "width x height")
    except BadInputError as exc:
        raise BadInputFileError(f"{where}: {exc}") from None
    return _made(path, where, native_size, camera_matrix=k, dist_coeffs=d, image_size=size)


def _has_intrinsics(info: dict) -> bool:
    matrix = info.get("intrinsicMatrix")
    try:
        return bool(matrix) and float(matrix[0][0]) != 0.0
    except (TypeError, ValueError, IndexError):
        return True  # malformed: let the loader say what is wrong


# ---------------------------------------------------------------------------- industrial_calibration


def _load_industrial(path: Path, data: dict, native_size) -> CameraIntrinsics:
    intrinsics = data.get("intrinsics") if isinstance(data, dict) else None
    if not isinstance(intrinsics, dict):
        raise BadInputFileError(f"{path}: no intrinsics mapping: expected intrinsics: {{fx, fy, cx, cy}}")
    missing = [key for key in ("fx", "fy", "cx", "cy") if key not in intrinsics]
    if missing:
        raise BadInputFileError(
            f"{path}: intrinsics has no {', '.join(missing)}: expected intrinsics: {{fx, fy, cx, cy}} (px)"
        )
    fx, fy, cx, cy = (_number(intrinsics[key], str(path), f"intrinsics.{key}") for key in ("fx", "fy", "cx", "cy"))
    size = native_size
    if size is None:
        size = _first_image_size(path, data)
        if size is None:
            raise BadInputFileError(
                f"{path} does not say its image size and none of the images of its data list can be read: "
                "put one where the list says (relative to the file), or save the intrinsics as an OpenCV "
                "file with image_width and image_height (px) (from Python: load_intrinsics(..., native_size=(w, h)))"
            )
    k = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return _made(path, str(path), None, camera_matrix=k, dist_coeffs=[], image_size=size)


def _first_image_size(path: Path, data: dict):
    entries = data.get("data")
    if not isinstance(entries, list):
        return None
    for entry in entries:
        image = entry.get("image") if isinstance(entry, dict) else None
        if isinstance(image, str):
            size = image_size_of(path.parent / image)
            if size is not None:
                return size
    return None


def image_size_of(path) -> tuple[int, int] | None:
    """``(width, height)`` px of an image file (PNG from its header, others through OpenCV), or None."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return struct.unpack(">II", head[16:24])
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    return None if image is None else (image.shape[1], image.shape[0])


# ---------------------------------------------------------------------------- calibration


def calibrate_intrinsics(
    object_points, image_points, image_size, flags: int | None = None, criteria=None
) -> CameraIntrinsics:
    """Calibrate a camera from views of a target with ``cv2.calibrateCameraExtended``.

    Args:
        object_points: one ``(K_i, 3)`` array per view: the target points seen, in the target
            frame (m; any unit works, it only scales the views' translations). A planar target
            (z = 0 for a board) is needed unless ``flags`` has ``CALIB_USE_INTRINSIC_GUESS``.
        image_points: one ``(K_i, 2)`` array per view: where those points are in the image (px).
        image_size: ``(width, height)`` px.
        flags: OpenCV ``CALIB_*`` flags; ``None`` picks the model from the data: k1, k2, p1, p2,
            k3 (``plumb-bob``), with p1 = p2 = 0 fixed below :data:`TANGENTIAL_MIN_VIEWS` views
            and k3 = 0 fixed below :data:`K3_MIN_VIEWS` views or below :data:`K3_MIN_COVERAGE`
            image coverage (those terms then fit the noise, not the lens).
        criteria: OpenCV termination criteria (default: 100 iterations or a step of 1e-12).

    Returns:
        :class:`CameraIntrinsics` with ``rms_px``, ``std`` (1-sigma of every estimated parameter:
        fx, fy, cx, cy in px, k1... unitless), ``per_view_rms_px``, ``warnings`` (too few views,
        views too alike, a poorly determined focal length, points not covering the image or its
        corners, outlier views, a high RMS) and ``diagnostics`` (``views``, ``points``,
        ``coverage_fraction``, ``view_spread_deg``, ``max_tilt_deg``, ``flags``,
        ``fixed``).

    Raises:
        BadInputError: mismatched or non-finite points, points outside the image, fewer than
            :data:`MIN_VIEWS` usable views (4 or more points each), or OpenCV refusing the data.
    """
    import cv2

    width, height = _checked_size(image_size, "image_size")
    objects, images, skipped = _checked_views(object_points, image_points, (width, height))
    n = len(objects)
    if n < MIN_VIEWS:
        raise BadInputError(
            f"{n} usable view{'s' if n != 1 else ''} (4 or more points each): calibration needs at least "
            f"{MIN_VIEWS}, and {RECOMMENDED_VIEWS} or more at varied tilts for a trustworthy answer"
        )
    coverage, empty_corners = _coverage(images, (width, height))
    auto = flags is None
    if auto:
        flags = 0
        if n < TANGENTIAL_MIN_VIEWS:
            flags |= cv2.CALIB_ZERO_TANGENT_DIST
        if n < K3_MIN_VIEWS or coverage < K3_MIN_COVERAGE:
            flags |= cv2.CALIB_FIX_K3
    if criteria is None:
        criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    camera_matrix = None
    if flags & cv2.CALIB_USE_INTRINSIC_GUESS:
        raise BadInputError("CALIB_USE_INTRINSIC_GUESS needs an initial camera matrix, which "
                            "calibrate_intrinsics does not take: drop the flag and use a planar target")
    try:
        rms, camera_matrix, dist, rvecs, tvecs, std_intrinsics, _, per_view = cv2.calibrateCameraExtended(
            objects, images, (width, height), camera_matrix, None, flags=flags, criteria=criteria
        )
    except cv2.error as exc:
        raise BadInputError(
            f"OpenCV cannot calibrate from these views ({opencv_message(exc)}): check that the object "
            "points are planar (z = 0) and match the image points"
        ) from None
    dist = np.asarray(dist, dtype=float).ravel()
    std_all = np.asarray(std_intrinsics, dtype=float).ravel()
    names = PARAMETER_NAMES[: 4 + len(dist)]
    std = {name: float(s) for name, s in zip(names, std_all) if s > 0 and math.isfinite(s)}
    fixed = [name for name, s in zip(names, std_all) if not s > 0]
    per_view = np.asarray(per_view, dtype=float).ravel()
    normals = _view_normals(objects, rvecs)
    spread_deg = _max_angle_deg(normals)
    tilts_deg = np.degrees(np.arccos(np.clip(np.abs(normals[:, 2]), 0.0, 1.0)))

    warnings = list(skipped)
    if n < RECOMMENDED_VIEWS:
        warnings.append(
            f"only {n} views: take at least {RECOMMENDED_VIEWS} (15-20 for the distortion), with the target "
            "tilted 20-45 degrees in different directions"
            + ("; p1, p2 and k3 were held at 0" if auto else "")
        )
    if spread_deg < MIN_VIEW_SPREAD_DEG:
        warnings.append(
            f"the views are too alike: the target planes of all views lie within {spread_deg:.1f} degrees "
            f"of each other (need {MIN_VIEW_SPREAD_DEG:g}+): tilt the target 20-45 degrees about different "
            "axes, or the focal length trades off against the distance"
        )
    relative_fx = std.get("fx", 0.0) / float(camera_matrix[0, 0])
    if relative_fx > MAX_RELATIVE_FOCAL_SIGMA:
        warnings.append(
            f"the focal length is poorly determined: fx = {camera_matrix[0, 0]:.1f} +- {std['fx']:.1f} px "
            f"(1-sigma {relative_fx:.1%}): add views at larger and varied tilts"
        )
    if coverage < MIN_COVERAGE or empty_corners:
        warnings.append(
            f"the target covers {coverage:.0%} of the image"
            + (f" and never the {', '.join(empty_corners)} corner{'s' if len(empty_corners) > 1 else ''}"
               if empty_corners else "")
            + ": move it into every part of the image, corners included, or the distortion there is "
              "extrapolated"
        )
    median = float(np.median(per_view))
    for i in np.flatnonzero((per_view > OUTLIER_VIEW_RATIO * median) & (per_view > OUTLIER_VIEW_MIN_PX)):
        warnings.append(
            f"view {int(i)} has RMS {per_view[i]:.2f} px, {per_view[i] / median:.1f} times the median "
            f"{median:.2f} px: check its detection, or leave it out"
        )
    if rms > HIGH_RMS_PX:
        warnings.append(
            f"RMS reprojection error {rms:.2f} px is high: check the detections, the target dimensions and "
            "whether the lens needs a richer model (flags=cv2.CALIB_RATIONAL_MODEL)"
        )
    diagnostics = {
        "views": n,
        "points": int(sum(len(p) for p in objects)),
        "coverage_fraction": coverage,
        "view_spread_deg": spread_deg,
        "max_tilt_deg": float(tilts_deg.max()),
        "flags": int(flags),
        "fixed": fixed,
        "auto_flags": auto,
    }
    return CameraIntrinsics(
        camera_matrix=camera_matrix,
        dist_coeffs=dist,
        image_size=(width, height),
        rms_px=float(rms),
        std=std,
        source=f"calibrate_intrinsics ({n} views, {diagnostics['points']} points)",
        per_view_rms_px=per_view,
        warnings=warnings,
        diagnostics=diagnostics,
    )


def _checked_views(object_points, image_points, size):
    """Validated float32 views; views with fewer than 4 points are left out (with a note)."""
    try:
        n_obj, n_img = len(object_points), len(image_points)
    except TypeError:
        raise BadInputError("object_points and image_points must be lists with one array per view") from None
    if n_obj != n_img:
        raise BadInputError(f"{n_obj} views of object points but {n_img} of image points: give one of each per view")
    width, height = size
    objects, images, skipped = [], [], []
    for i, (obj, img) in enumerate(zip(object_points, image_points)):
        try:
            obj = np.asarray(obj, dtype=np.float64).reshape(-1, 3)
            img = np.asarray(img, dtype=np.float64).reshape(-1, 2)
        except ValueError:
            raise BadInputError(
                f"view {i}: object points must be (K, 3) and image points (K, 2)"
            ) from None
        if len(obj) != len(img):
            raise BadInputError(f"view {i}: {len(obj)} object points but {len(img)} image points")
        if not (np.all(np.isfinite(obj)) and np.all(np.isfinite(img))):
            raise BadInputError(f"view {i} has NaN or infinite points: drop the undetected ones")
        outside = (img[:, 0] < -0.5) | (img[:, 0] > width - 0.5) | (img[:, 1] < -0.5) | (img[:, 1] > height - 0.5)
        if outside.any():
            x, y = img[np.argmax(outside)]
            raise BadInputError(
                f"view {i}: image point ({x:g}, {y:g}) px lies outside the {width}x{height} image: "
                "is image_size right?"
            )
        if len(obj) < 4:
            skipped.append(f"view {i} has {len(obj)} points (4 needed): left out")
            continue
        objects.append(obj.astype(np.float32))
        images.append(img.astype(np.float32).reshape(-1, 1, 2))
    return objects, images, skipped


def _coverage(images, size) -> tuple[float, list[str]]:
    """Fraction of the image inside the union of the views' point hulls, and the corners never reached."""
    import cv2

    width, height = size
    cell = max(width, height) / _COVERAGE_CELLS
    cols, rows = max(1, round(width / cell)), max(1, round(height / cell))
    mask = np.zeros((rows, cols), np.uint8)
    scale = np.array([cols / width, rows / height])
    for img in images:
        points = (img.reshape(-1, 2) + 0.5) * scale
        hull = cv2.convexHull(np.round(points * 16).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
    corner_w, corner_h = max(1, cols // 5), max(1, rows // 5)
    corners = {
        "top-left": mask[:corner_h, :corner_w],
        "top-right": mask[:corner_h, -corner_w:],
        "bottom-left": mask[-corner_h:, :corner_w],
        "bottom-right": mask[-corner_h:, -corner_w:],
    }
    empty = [name for name, region in corners.items() if region.mean() < CORNER_MIN_COVERAGE]
    return float(mask.mean()), empty


def _view_normals(objects, rvecs) -> np.ndarray:
    """``(N, 3)`` unit normal of each view's target (best-fit plane of its points) in the camera frame."""
    import cv2

    normals = []
    for obj, rvec in zip(objects, rvecs):
        centred = obj.astype(float) - obj.mean(axis=0)
        normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
        rotation = cv2.Rodrigues(np.asarray(rvec, dtype=float))[0]
        n = rotation @ normal
        normals.append(n if n[2] <= 0 else -n)  # the side facing the camera
    return np.array(normals)


def _max_angle_deg(normals: np.ndarray) -> float:
    cosines = np.clip(normals @ normals.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cosines.min())))


__all__ = [
    "DEPTHAI_SOCKETS",
    "DIST_NAMES",
    "FORMATS",
    "MODELS",
    "PARAMETER_NAMES",
    "CameraIntrinsics",
    "Scaling",
    "calibrate_intrinsics",
    "depthai_socket",
    "detect_format",
    "image_size_of",
    "load_intrinsics",
    "save_intrinsics",
    "trimmed_dist",
]
