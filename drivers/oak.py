"""Luxonis OAK cameras through depthai v3 (``oak://``).

URI forms::

    oak://                                    the first OAK found
    oak://MXID?socket=CAM_A&width_px=1920&height_px=1080&fps=10
    oak://192.168.1.44                        a PoE device by IP (any DeviceInfo name works)
    oak://?replay=/path/video.avi&calibration=/path/calib.json   no device: host-side replay

Live path: a ``dai.node.Camera`` on ``socket`` with one ``requestOutput`` of ``width_px`` x ``height_px``
BGR888i (``ImgResizeMode.CROP``, on-device undistortion off: hecal wants the raw image that the
calibration's distortion describes), read through an output queue of size 1, non-blocking.

Host-side path (``replay=``): a host-only pipeline (``dai.Pipeline(False)``) whose
``dai.node.ReplayVideo`` plays the video in a loop at ``fps`` (the file's rate by default), BGR888i,
resized to ``width_px`` x ``height_px`` if given; the intrinsics come from ``calibration=`` (a depthai
calibration JSON, as ``device.readCalibration().eepromToJsonFile(path)`` writes it). The frames,
timestamps and intrinsics go through the same code as on a device, so tests run it without hardware.

Intrinsics: the socket's calibration from the device EEPROM (or ``calibration=PATH``):
``getDefaultIntrinsics`` (the matrix and the size it was calibrated at) and
``getDistortionCoefficients`` (14 stored, trimmed of trailing zeros), then
:meth:`hecal.vision.intrinsics.CameraIntrinsics.scaled_to` the streamed size. That is the scaling
:func:`hecal.vision.intrinsics.load_intrinsics` applies to the same JSON, so ``oak://`` and a saved
calibration file agree; depthai's ``getCameraIntrinsics(socket, w, h)`` omits the half-pixel terms
and differs from it by ``0.5 * (s - 1)`` px in ``cx``, ``cy`` (``s`` the scale). On a device, the
first frame's ``ImgTransformation`` (depthai's own account of the sensor mode and crop) is checked
(:func:`first_frame_intrinsics`): an invalid one, or one of another size than asked for, is a
one-line error saying what to do; one whose matrix differs from the scaled calibration by more than
:data:`TRANSFORM_TOLERANCE_PX` means the sensor mode is not a centred crop of the calibrated one,
and depthai's matrix is used, with a warning in ``intrinsics().warnings``. Fisheye and other
non-perspective calibrations are refused.

Focus and exposure are locked before the first frame is handed out (autofocus moves the lens and
changes the intrinsics):

* ``focus`` (lens position 0..255) is set as manual focus in the camera's ``initialControl``, so the
  sensor never autofocuses. Default: the lens position stored with the calibration
  (``CalibrationHandler.getLensPosition``), the one position at which the factory intrinsics hold.
  Another value logs a warning and adds it to the intrinsics' warnings (recalibrate at that focus).
  On a fixed-focus module the command has no effect.
* ``exposure_us`` with ``iso``: manual exposure from the first frame. Without them, auto-exposure
  converges for :data:`AE_SETTLE_S`, then auto-exposure and auto-white-balance are locked, and no
  frame from before the lock took effect is returned.

Timestamps: :attr:`Frame.timestamp_s` is the start of the frame's exposure,
``ImgFrame.getTimestamp(CameraExposureOffset.START)``: device time, stamped on the device at
capture, that depthai keeps synchronised to the host's ``std::chrono::steady_clock``
(``dai.Clock``). ``getTimestampDevice`` is the device's own monotonic clock with another origin
and is not comparable with host times. The offset from ``dai.Clock`` to the driver's clock
(``time.monotonic`` by default, the same clock on Linux, so about 0) is measured once at open, so
``grab(after_s)`` with ``after_s = clock.now()`` taken after the arm settled returns a frame whose
exposure started after that moment. Exposure start, not end: a frame that began exposing while the
arm was still settling is never accepted.

Device search polls ``dai.Device.getAllAvailableDevices`` for at most ``search_timeout_s`` (depthai
itself waits 10 s) and then connects to the device it found; no device, or not the one asked for,
is a one-line :class:`~hecal.errors.DriverInitError` that lists the devices seen and what to check.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import depthai as dai
import numpy as np

from hecal.acquisition.devices import NONE_FOUND, Camera, DiscoveredDevice, DriverURI, Frame
from hecal.errors import BadInputError, BadInputFileError, DriverInitError, DriverOperationError, one_line
from hecal.fileio import read_text_file
from hecal.vision.intrinsics import CameraIntrinsics, depthai_socket, trimmed_dist

log = logging.getLogger("hecal.drivers.oak")

#: Default longest wait for the device to show up (s); depthai's own default is 10 s.
DEFAULT_SEARCH_TIMEOUT_S = 3.0
#: Auto-exposure convergence time before AE/AWB are locked, when no manual exposure is given (s).
AE_SETTLE_S = 1.0
#: Frames from up to this long after the AE lock is sent are discarded (s): the lock takes a few frames.
AE_LOCK_LATENCY_S = 0.25
#: depthai's per-frame intrinsics may differ from the scaled calibration by this much before they win (px).
TRANSFORM_TOLERANCE_PX = 1.0
_POLL_S = 0.2


def _seconds(delta) -> float:
    return delta.total_seconds()


class OakCamera(Camera):
    """One camera socket of a Luxonis OAK device (depthai v3), or a host-side replay of a video.

    Args:
        mxid: the device's MXID (device id) or DeviceInfo name (IP address, USB path); None: any.
        socket: the board socket, ``CAM_A`` (the colour camera on most OAKs) .. ``CAM_J``.
        width_px, height_px: the streamed size. Default: the size the socket was calibrated at
            (on a device), or the video's size (replay).
        fps: frame rate (frames/s); default: depthai's choice (device) or the video's rate (replay).
        focus: manual lens position 0..255; default: the calibration's lens position.
        exposure_us, iso: manual exposure time (us) and sensitivity (ISO), both or neither.
        search_timeout_s: longest wait for the device to appear.
        replay: a video file to play on the host instead of a device (needs ``calibration``).
        calibration: a depthai calibration JSON whose intrinsics replace the device's.
        timeout_s, clock: see :class:`hecal.acquisition.devices.Camera`.

    Frames are ``(height, width, 3)`` BGR uint8, ``timestamp_s`` the exposure start on ``clock``.

    URI options (:attr:`OPTIONS`): the arguments above from ``socket`` to ``calibration``, by the
    same names; the old names ``width``, ``height`` and ``search_timeout`` still work
    (:attr:`OPTION_ALIASES`).
    """

    OPTIONS = {
        "socket": str, "width_px": int, "height_px": int, "fps": float, "focus": int, "exposure_us": int,
        "iso": int, "search_timeout_s": float, "replay": str, "calibration": str,
    }
    OPTION_ALIASES = {"width": "width_px", "height": "height_px", "search_timeout": "search_timeout_s"}
    IDENTITY_OPTIONS = ("socket", "replay")

    def __init__(self, mxid: str | None = None, *, socket: str = "CAM_A", width_px: int | None = None,
                 height_px: int | None = None, fps: float | None = None, focus: int | None = None,
                 exposure_us: int | None = None, iso: int | None = None,
                 search_timeout_s: float = DEFAULT_SEARCH_TIMEOUT_S, replay: str | None = None,
                 calibration: str | None = None, **camera_options):
        super().__init__(**camera_options)
        self.mxid = mxid or None
        self.socket = _board_socket(socket)
        size = _checked_size(width_px, height_px)
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise BadInputError(f"fps={fps!r} must be a positive number of frames per second")
        if focus is not None and not 0 <= focus <= 255:
            raise BadInputError(f"focus={focus} is not a lens position: use 0..255")
        if (exposure_us is None) != (iso is None):
            raise BadInputError("give exposure_us and iso together (manual exposure), or neither (auto, then locked)")
        if exposure_us is not None and not (1 <= exposure_us <= 1_000_000 and 50 <= iso <= 12_800):
            raise BadInputError(f"exposure_us={exposure_us}, iso={iso}: use 1..1000000 us and ISO 50..12800")
        if not (np.isfinite(search_timeout_s) and search_timeout_s >= 0):
            raise BadInputError(f"search_timeout_s={search_timeout_s!r} must be a number of seconds >= 0")
        self.device = None
        self.pipeline = None
        self.device_info = None
        self._queue = None
        self._control = None
        self._last: Frame | None = None
        self._floor_s = -np.inf  # frames exposed before this (driver clock) are never returned
        self._check_transform = False
        try:
            if replay is not None:
                if self.mxid is not None:
                    raise BadInputError(f"oak://{self.mxid} with replay=: a replay uses no device: drop the MXID")
                if calibration is None:
                    raise BadInputError(
                        "replay= needs calibration=PATH (a depthai calibration JSON, e.g. saved with "
                        "device.readCalibration().eepromToJsonFile): a video has no intrinsics"
                    )
                if focus is not None or exposure_us is not None:
                    log.info("replay: focus, exposure_us and iso apply to a device's sensor and are ignored")
                self._open_replay(Path(replay), Path(calibration), size, fps)
            else:
                self._open_device(size, fps, focus, exposure_us, iso, search_timeout_s,
                                  None if calibration is None else Path(calibration))
        except BaseException:
            self._close()
            raise

    @classmethod
    def from_uri(cls, uri: DriverURI, **options) -> OakCamera:
        """``oak://[MXID][?options]``: ``uri.location`` is the MXID (or name/IP), empty for any device."""
        location = uri.location.strip("/")
        return cls(location or None, **options)

    @classmethod
    def discover(cls, *, locations=(), timeout_s: float = 2.0) -> list[DiscoveredDevice]:
        """The devices depthai's scan sees (USB and PoE), each ``oak://MXID`` with its XLink state
        (``unbooted``, ``booted``, ``bootloader``, ...); nothing is opened."""
        found = [DiscoveredDevice("oak", f"oak://{info.deviceId}", f"{info.name} ({info.protocol.name})",
                                  info.state.name.removeprefix("X_LINK_").lower())
                 for info in dai.Device.getAllAvailableDevices()]
        return found or [DiscoveredDevice("oak", "-", "plug an OAK into a USB3 port (or check its PoE link)",
                                          NONE_FOUND)]

    # ------------------------------------------------------------------ opening
    def _open_replay(self, video: Path, calibration: Path, size, fps) -> None:
        if not video.is_file():
            raise BadInputFileError(f"replay={video}: no such video file: check the path")
        calib = _load_calibration(calibration)
        native = _video_size(video)
        if size is None:
            size = native
        elif abs(size[0] * native[1] - size[1] * native[0]) > max(native):
            raise BadInputError(
                f"replay={video} is {native[0]}x{native[1]} px: width x height {size[0]}x{size[1]} would stretch it "
                "(another aspect ratio): keep its aspect ratio or drop width_px and height_px"
            )
        self._intrinsics_value = calibration_intrinsics(calib, self.socket, size, f"{calibration}")
        self.pipeline = dai.Pipeline(False)
        replay = self.pipeline.create(dai.node.ReplayVideo)
        replay.setReplayVideoFile(video.resolve())
        replay.setLoop(True)
        replay.setOutFrameType(dai.ImgFrame.Type.BGR888i)
        replay.setSize(*size)
        if fps is not None:
            replay.setFps(float(fps))
        self._queue = replay.out.createOutputQueue(maxSize=1, blocking=False)
        self._start()
        log.info("replaying %s as %s at %dx%d px", video, self.socket.name, *size)

    def _open_device(self, size, fps, focus, exposure_us, iso, search_timeout_s, calibration: Path | None) -> None:
        self.device_info = find_device(self.mxid, search_timeout_s)
        name = self.device_info.deviceId or self.device_info.name
        try:
            self.device = dai.Device(self.device_info)
        except RuntimeError as exc:
            raise DriverInitError(
                f"OAK {name} was found but could not be opened ({one_line(exc)}): is another program using it? "
                "replug it and retry"
            ) from None
        connected = list(self.device.getConnectedCameras())
        if self.socket not in connected:
            found = ", ".join(s.name for s in connected) or "none"
            raise DriverInitError(
                f"OAK {name} has no camera on {self.socket.name} (it has {found}): pick one with socket="
            )
        if calibration is not None:
            calib, source = _load_calibration(calibration), f"{calibration}"
        else:
            try:
                calib = self.device.readCalibration()
            except RuntimeError as exc:
                raise DriverInitError(
                    f"OAK {name}: cannot read the factory calibration ({one_line(exc)}): give calibration=PATH"
                ) from None
            source = f"OAK {name} calibration"
        if size is None:
            size = _calibrated_size(calib, self.socket, source)
        intrinsics = calibration_intrinsics(calib, self.socket, size, source)
        lens = calib.getLensPosition(self.socket)
        if focus is None:
            focus = lens
            if lens == 0:
                note = (f"{source} stores no lens position for {self.socket.name} (0): focus is locked at 0; give "
                        "focus= the position the intrinsics were calibrated at")
                log.warning(note)
                intrinsics.warnings.append(note)
        elif focus != lens:
            note = (f"focus={focus} but {source} was made at lens position {lens}: the intrinsics are off at this "
                    "focus: calibrate them at it or drop focus")
            log.warning(note)
            intrinsics.warnings.append(note)
        self._intrinsics_value = intrinsics

        self.pipeline = dai.Pipeline(self.device)
        if calibration is not None:
            self.pipeline.setCalibrationData(calib)  # so depthai's own frame intrinsics come from the same file
        cam = self.pipeline.create(dai.node.Camera).build(self.socket)
        lock_focus_and_exposure(cam.initialControl, focus, exposure_us, iso)
        out = cam.requestOutput(size=size, type=dai.ImgFrame.Type.BGR888i, resizeMode=dai.ImgResizeMode.CROP,
                                fps=fps, enableUndistortion=False)
        self._queue = out.createOutputQueue(maxSize=1, blocking=False)
        self._control = cam.inputControl.createInputQueue()
        self._check_transform = True
        self._start()
        if exposure_us is None:
            self._lock_auto_exposure()
        try:  # the first frame settles the intrinsics (first_frame_intrinsics) before anyone reads them
            self.grab()
        except DriverOperationError as exc:
            raise DriverInitError(f"OAK {name} opened but sent no frame: {exc}") from None
        log.info("OAK %s %s streaming %dx%d px, lens position %d, %s", name, self.socket.name, *size, focus,
                 f"exposure {exposure_us} us ISO {iso}" if exposure_us is not None else "auto-exposure locked")

    def _start(self) -> None:
        self._clock_offset_s = self._measure_clock_offset()
        try:
            self.pipeline.start()
        except RuntimeError as exc:
            raise DriverInitError(f"the depthai pipeline did not start ({one_line(exc)}): check the options") from None

    def _measure_clock_offset(self) -> float:
        """``clock.now() - dai.Clock.now()`` (s), from the tightest of a few bracketed readings."""
        best = None
        for _ in range(5):
            before = self.clock.now()
            dai_now = _seconds(dai.Clock.now())
            after = self.clock.now()
            if best is None or after - before < best[0]:
                best = (after - before, 0.5 * (before + after) - dai_now)
        return best[1]

    def _lock_auto_exposure(self) -> None:
        deadline = time.monotonic() + AE_SETTLE_S
        while time.monotonic() < deadline:  # let AE/AWB converge on the scene; keep the queue drained
            self._poll()
            time.sleep(0.02)
        self._control.send(auto_exposure_lock())
        self._floor_s = self.clock.now() + AE_LOCK_LATENCY_S
        self._last = None

    # ------------------------------------------------------------------ hooks
    def _intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics_value

    def _poll(self):
        """The newest ImgFrame in the queue (draining it), or None."""
        newest = None
        try:
            while (message := self._queue.tryGet()) is not None:
                newest = message
        except dai.MessageQueue.QueueException as exc:  # the queue was closed
            raise DriverOperationError(f"the OAK stream stopped ({one_line(exc)}): {self._stopped_hint()}") from None
        if newest is None and not self.pipeline.isRunning():
            raise DriverOperationError(f"the OAK pipeline stopped: {self._stopped_hint()}")
        return newest

    def _grab(self) -> Frame | None:
        if self._closed:
            raise DriverOperationError("the OAK camera is closed: open it again")
        message = self._poll()
        if message is not None:
            timestamp_s = _seconds(message.getTimestamp(dai.CameraExposureOffset.START)) + self._clock_offset_s
            if timestamp_s >= self._floor_s:
                image = message.getCvFrame()
                if image.shape[1::-1] != self._intrinsics_value.image_size:
                    raise DriverOperationError(
                        f"the OAK sent {image.shape[1]}x{image.shape[0]} px frames, not the "
                        f"{self._intrinsics_value.width}x{self._intrinsics_value.height} px asked for: give a size "
                        "the sensor supports"
                    )
                if self._check_transform:
                    self._check_transform = False
                    self._intrinsics_value = first_frame_intrinsics(message, self._intrinsics_value, self._name())
                self._last = Frame(image, timestamp_s)
        return self._last

    def _name(self) -> str:
        info = self.device_info
        return f"OAK {info.deviceId or info.name}" if info is not None else "OAK replay"

    def _stopped_hint(self) -> str:
        if self.device is None:
            return "the replay video could not be read: check that OpenCV/ffmpeg can play it"
        return "was the device unplugged or did it crash? replug it and reopen the camera"

    def _close(self) -> None:
        for step in (lambda: self.pipeline and self.pipeline.stop(), lambda: self.device and self.device.close()):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - closing must not mask an error on the way out
                log.debug("closing the OAK: %s", exc)
        self.pipeline = None
        self.device = None


# ---------------------------------------------------------------------------------------- helpers
def lock_focus_and_exposure(control: dai.CameraControl, focus: int, exposure_us: int | None = None,
                            iso: int | None = None) -> dai.CameraControl:
    """Set ``control`` (a Camera node's ``initialControl``) so the sensor never autofocuses: autofocus
    off, the lens at ``focus`` (0..255); with ``exposure_us`` (us) and ``iso``, manual exposure from
    the first frame. Returns ``control``."""
    control.setAutoFocusMode(dai.CameraControl.AutoFocusMode.OFF)
    control.setManualFocus(int(focus))
    if exposure_us is not None:
        control.setManualExposure(int(exposure_us), int(iso))
    return control


def auto_exposure_lock() -> dai.CameraControl:
    """The control message that locks auto-exposure and auto-white-balance where they converged."""
    lock = dai.CameraControl()
    lock.setAutoExposureLock(True)
    lock.setAutoWhiteBalanceLock(True)
    return lock


def first_frame_intrinsics(message: dai.ImgFrame, ours: CameraIntrinsics, name: str = "OAK") -> CameraIntrinsics:
    """The intrinsics for a device's frames, checked on its first ``message`` (an ``ImgFrame``).

    Its ``ImgTransformation`` is depthai's account of the sensor mode and crop. It must be valid and
    of the size asked for (``ours.image_size``), else the frames are not what the intrinsics
    describe: a one-line :class:`~hecal.errors.DriverInitError` saying what to do. Where its matrix
    differs from ``ours`` (the calibration scaled to that size) by more than
    :data:`TRANSFORM_TOLERANCE_PX`, the sensor mode is not a centred crop of the calibrated one and
    depthai's matrix is returned, with a warning in its ``warnings``.
    """
    width, height = ours.image_size
    try:
        transformation = message.getTransformation()
        valid = transformation.isValid()
        size = tuple(int(v) for v in transformation.getSize())
        theirs = np.asarray(transformation.getIntrinsicMatrix(), dtype=float)
    except RuntimeError as exc:
        valid, size, theirs = False, (0, 0), None
        log.debug("the first frame's ImgTransformation cannot be read: %s", exc)
    if not valid:
        raise DriverInitError(
            f"{name}: the first frame's ImgTransformation is not valid, so depthai cannot say which part of the sensor "
            "it shows and the intrinsics cannot be checked: update depthai and the device's firmware "
            "(pip install -U depthai), then open it again"
        )
    if size != (width, height):
        raise DriverInitError(
            f"{name}: the first frame is {size[0]}x{size[1]} px by its ImgTransformation, not the {width}x{height} px "
            "asked for: the sensor has no such output: give width_px and height_px of a size it streams (drop them "
            "for its calibrated size)"
        )
    if theirs.shape != (3, 3) or np.max(np.abs(theirs - ours.camera_matrix)) <= TRANSFORM_TOLERANCE_PX:
        return ours
    note = (f"depthai's frame intrinsics (fx {theirs[0, 0]:.6g}, cx {theirs[0, 2]:.6g}, cy {theirs[1, 2]:.6g}) "
            f"differ from the calibration scaled to {width}x{height} px (fx {ours.fx:.6g}, "
            f"cx {ours.cx:.6g}, cy {ours.cy:.6g}): the sensor mode crops differently; using depthai's")
    log.warning(note)
    try:
        return CameraIntrinsics(theirs, ours.dist_coeffs, ours.image_size,
                                source=f"{ours.source}; depthai frame transformation", warnings=[*ours.warnings, note])
    except BadInputError as exc:
        raise DriverInitError(f"{name}: depthai's frame intrinsics are not usable ({exc}): update depthai "
                              "(pip install -U depthai), or give calibration=PATH") from None


def find_device(mxid: str | None, timeout_s: float) -> dai.DeviceInfo:
    """The :class:`dai.DeviceInfo` of ``mxid`` (device id or name; None: the first), polled for ``timeout_s``.

    Raises:
        DriverInitError: no such device within ``timeout_s``; the message lists the devices seen.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        available = list(dai.Device.getAllAvailableDevices())
        for info in available:
            if mxid is None or mxid in (info.deviceId, info.name):
                return info
        if time.monotonic() >= deadline:
            break
        time.sleep(_POLL_S)
    seen = list(dai.Device.getAllConnectedDevices()) or available
    listing = ", ".join(f"{i.deviceId or '?'} ({i.name}, {i.state.name.removeprefix('X_LINK_').lower()})"
                        for i in seen) or "none"
    what = f"OAK {mxid}" if mxid else "OAK device"
    raise DriverInitError(
        f"no {what} found within {timeout_s:g} s (found: {listing}): check "
        + ("the MXID, " if mxid else "")
        + "the cable (USB3) and power, the udev rules (Linux), and that no other program holds the device; "
        "or raise search_timeout_s"
    )


def calibration_intrinsics(calib: dai.CalibrationHandler, socket: dai.CameraBoardSocket, size,
                           source: str) -> CameraIntrinsics:
    """The intrinsics of ``socket`` in ``calib`` at ``size`` ``(width, height)`` px.

    The stored matrix at its calibrated size, the trimmed distortion coefficients, then
    :meth:`CameraIntrinsics.scaled_to` ``size`` (resize, or centre crop for another aspect ratio).

    Raises:
        DriverInitError: the socket is not calibrated, or not with a perspective model.
        BadInputError: ``size`` cannot be the calibrated sensor mode (see ``scaled_to``).
    """
    where = f"{source} [{socket.name}]"
    try:
        matrix, width, height = calib.getDefaultIntrinsics(socket)
        dist = calib.getDistortionCoefficients(socket)
        model = calib.getDistortionModel(socket)
    except RuntimeError:
        raise DriverInitError(
            f"{source} has no calibration for {socket.name} (calibrated: {_calibrated_sockets(calib)}): "
            "pick one with socket= or give calibration=PATH"
        ) from None
    if model != dai.CameraModel.Perspective:
        raise DriverInitError(f"{where}: a {model.name} camera model, which hecal does not support: "
                              "calibrate it with a perspective model and give calibration=PATH")
    try:
        intrinsics = CameraIntrinsics(matrix, trimmed_dist(dist), (width, height), source=where)
    except BadInputError as exc:
        raise DriverInitError(f"{where}: the calibration is not usable ({exc}): give calibration=PATH") from None
    return intrinsics.scaled_to(*size)


def _calibrated_size(calib, socket, source: str) -> tuple[int, int]:
    try:
        _, width, height = calib.getDefaultIntrinsics(socket)
    except RuntimeError:
        raise DriverInitError(
            f"{source} has no calibration for {socket.name} (calibrated: {_calibrated_sockets(calib)}): "
            "pick one with socket= or give calibration=PATH"
        ) from None
    return int(width), int(height)


def _calibrated_sockets(calib) -> str:
    try:
        entries = calib.eepromToJson().get("cameraData", [])
        names = [f"{dai.CameraBoardSocket(s).name} ({c.get('width')}x{c.get('height')} px)" for s, c in entries
                 if c.get("intrinsicMatrix") and c["intrinsicMatrix"][0][0]]
    except (RuntimeError, ValueError, TypeError, IndexError):
        return "unknown"
    return ", ".join(names) or "none"


def _load_calibration(path: Path) -> dai.CalibrationHandler:
    if not path.is_file():
        raise BadInputFileError(f"calibration={path}: no such file: save one with "
                                "device.readCalibration().eepromToJsonFile(path)")
    read_text_file(path, "a depthai calibration (JSON)",  # depthai's own reader raises UnicodeDecodeError
                   "save one with device.readCalibration().eepromToJsonFile(path)")
    try:
        return dai.CalibrationHandler(path.resolve())
    except RuntimeError as exc:
        raise BadInputFileError(f"{path}: not a depthai calibration JSON ({one_line(exc)})") from None


def _video_size(video: Path) -> tuple[int, int]:
    import cv2

    capture = cv2.VideoCapture(str(video))
    try:
        ok, image = capture.read()
    finally:
        capture.release()
    if not ok:
        raise BadInputFileError(f"replay={video}: OpenCV cannot read a frame from it: is it a video file?")
    return image.shape[1], image.shape[0]


def _board_socket(socket) -> dai.CameraBoardSocket:
    try:
        number = depthai_socket(socket)
        return dai.CameraBoardSocket(number)
    except (BadInputError, ValueError):
        raise BadInputError(f"socket={socket!r} is not a depthai board socket: use CAM_A..CAM_J") from None


def _checked_size(width, height):
    if width is None and height is None:
        return None
    if width is None or height is None:
        raise BadInputError("give width and height together (width_px= and height_px=), or neither for the calibrated "
                            "size")
    if not (16 <= width <= 16384 and 16 <= height <= 16384):
        raise BadInputError(f"width_px={width}, height_px={height}: give a frame size in px (16..16384)")
    return int(width), int(height)

