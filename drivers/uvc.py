"""Any camera OpenCV can open (``uvc://``): ``cv2.VideoCapture`` with intrinsics from a file.

URI forms::

    uvc://0?intrinsics=/path/cam.yaml&width_px=1280&height_px=720&fps=30    device index 0 (/dev/video0)
    uvc:///path/recording.avi?intrinsics=/path/cam.yaml                 a video file, replayed

A UVC camera has no factory calibration, so ``intrinsics`` (a file :func:`hecal.vision.intrinsics.load_intrinsics`
reads: OpenCV FileStorage, ROS camera_info, depthai JSON, industrial_calibration) is required.

Frames: a reader thread reads the capture continuously and keeps only the newest frame, so no
backlog builds up in OpenCV's or the driver's buffers (``CAP_PROP_BUFFERSIZE`` is also set to 1
where the backend supports it). Timestamps are host times on the driver's clock: a UVC camera's
own timestamps are not exposed portably. For a device, :attr:`Frame.timestamp_s` is the arrival
time minus two frame periods, a conservative estimate of the exposure start (exposure and readout
take at most one period, the USB transfer about one more), so ``grab(after_s)`` never accepts a
frame that may have started exposing before ``after_s``, at the cost of up to two frames' wait.
A video file is read at ``fps`` (its own rate by default) as if it were live, looping unless
``loop=false``; its frames are stamped with their read time.

Size: the frames must be the size the intrinsics were calibrated at. Another size with the same
aspect ratio is accepted with ``rescale=true`` (the mode is a plain resize of the calibrated one,
which only you can know: many cameras crop for small modes); another aspect ratio is refused.

Focus and exposure: on a device, autofocus (``CAP_PROP_AUTOFOCUS``) and auto-exposure
(``CAP_PROP_AUTO_EXPOSURE``) are turned off and read back (:attr:`UVCCamera.controls`). A focus that
moves changes the focal length, and an exposure that moves changes the blur and the timing, so a
control that cannot be locked is a warning (:attr:`UVCCamera.warnings`): ``hecal handeye`` records
it in the session, and the result says the intrinsics cannot be trusted across stations.

Errors: a camera that cannot be opened, or that ignores the requested size, is a
:class:`~hecal.errors.DriverInitError`; one that stops delivering frames (unplugged, or a video that
ended with ``loop=false``) is a :class:`~hecal.errors.DriverTimeoutError`.
"""

from __future__ import annotations

import glob
import logging
import math
import re
import threading
import time
from pathlib import Path

import cv2

from hecal.acquisition.devices import NONE_FOUND, PRESENT, Camera, DiscoveredDevice, DriverURI, Frame
from hecal.errors import BadInputError, BadInputFileError, DriverInitError, DriverOperationError, DriverTimeoutError
from hecal.vision.intrinsics import CameraIntrinsics, load_intrinsics

log = logging.getLogger("hecal.drivers.uvc")

#: Frame rate assumed when the backend does not report one (frames/s).
DEFAULT_FPS = 30.0
#: A live frame's exposure is taken to start this many frame periods before it arrived.
LATENCY_PERIODS = 2.0
#: The most the exposure-start estimate is moved back from the arrival (s), whatever the periods measured.
MAX_LATENCY_S = 0.5
#: Consecutive failed reads for this long mean the camera stopped delivering (s).
STALL_S = 1.0
#: The automatic controls turned off on a device: name -> (OpenCV property, what it is, the values that
#: turn it off, tried in order). OpenCV's V4L2 backend takes V4L2's own menu values (1: manual
#: exposure); DirectShow and older V4L2 builds take 0.25.
LOCKS = {"autofocus": (cv2.CAP_PROP_AUTOFOCUS, "focus", (0.0,)),
         "auto-exposure": (cv2.CAP_PROP_AUTO_EXPOSURE, "exposure", (1.0, 0.25))}


class UVCCamera(Camera):
    """A camera (or a video file) read through ``cv2.VideoCapture``.

    Args:
        source: a device index (``0``) or a video file path.
        intrinsics: a path :func:`~hecal.vision.intrinsics.load_intrinsics` reads, or a
            :class:`~hecal.vision.intrinsics.CameraIntrinsics`. Required.
        width_px, height_px: the frame size to request from a device; a video file must already be it.
        fps: the frame rate to request from a device, or to replay a file at (frames/s).
        rescale: accept frames of another size with the same aspect ratio and scale the intrinsics.
        loop: replay a video file from the start when it ends (default True).
        timeout_s, clock: see :class:`hecal.acquisition.devices.Camera`.

    Frames are ``(height, width, 3)`` BGR uint8 (as OpenCV decodes them), ``timestamp_s`` on ``clock``.

    URI options (:attr:`OPTIONS`): the arguments above from ``intrinsics`` to ``loop`` (a path for
    ``intrinsics``), by the same names; the old names ``width`` and ``height`` still work
    (:attr:`OPTION_ALIASES`).
    """

    OPTIONS = {"intrinsics": str, "width_px": int, "height_px": int, "fps": float, "rescale": bool, "loop": bool}
    OPTION_ALIASES = {"width": "width_px", "height": "height_px"}
    #: What opens the source (``cv2.VideoCapture``); :class:`hecal.fakes.uvc.FakeUVCDevice` stands in for a device.
    capture_factory = cv2.VideoCapture

    def __init__(self, source: int | str, *, intrinsics=None, width_px: int | None = None,
                 height_px: int | None = None, fps: float | None = None, rescale: bool = False, loop: bool = True,
                 **camera_options):
        super().__init__(**camera_options)
        self.source = source
        self.name = f"uvc://{source}" if isinstance(source, int) else f"uvc://{Path(source)}"
        self.is_file = not isinstance(source, int) and not Path(source).is_char_device()
        self.loop = loop
        if intrinsics is None:
            raise BadInputError(
                f"{self.name} needs intrinsics=PATH: a UVC camera has no factory calibration: calibrate it "
                "(hecal.vision.intrinsics.calibrate_intrinsics, OpenCV's or ROS's camera calibration) and give the file"
            )
        width, height = width_px, height_px
        if (width is None) != (height is None):
            raise BadInputError("give width and height together (width_px= and height_px=), or neither")
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise BadInputError(f"fps={fps!r} must be a positive number of frames per second")
        calibrated = intrinsics if isinstance(intrinsics, CameraIntrinsics) else load_intrinsics(intrinsics)
        if self.is_file and not Path(source).is_file():
            raise BadInputFileError(f"{self.name}: no such video file: check the path")

        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._first = threading.Event()
        self._latest: Frame | None = None
        self._arrived_s = -math.inf
        self._error: str | None = None
        self._thread = None
        self._release_when_done = False
        self.controls: dict[str, str] = {}  # autofocus / auto-exposure -> "off", or why it is not
        self.warnings: list[str] = []
        self._capture = type(self).capture_factory(str(source) if self.is_file else source)
        try:
            if not self._capture.isOpened():
                hint = ("is it a video OpenCV/ffmpeg can decode?" if self.is_file else
                        "check the index (ls /dev/video*), the cable, and that no other program uses it")
                raise DriverInitError(f"{self.name} cannot be opened: {hint}")
            self._configure(width, height, fps)
            self._thread = threading.Thread(target=self._run, name=f"hecal {self.name} reader", daemon=True)
            self._thread.start()
            if not self._first.wait(self.timeout_s) or self._latest is None:
                raise DriverInitError(
                    f"{self.name} opened but sent no frame within {self.timeout_s:g} s: "
                    + (self._error or "is another program using it? replug it and retry")
                )
            sent_height, sent_width = self._latest.image.shape[:2]
            if width is not None and (sent_width, sent_height) != (width, height):
                raise DriverInitError(
                    f"{self.name} sends {sent_width}x{sent_height} px, not the {width}x{height} px asked for: "
                    + ("a video file cannot be resized: drop width_px and height_px" if self.is_file else
                       "pick a mode it supports (v4l2-ctl --list-formats-ext)")
                )
            self._intrinsics_value = _fitted(calibrated, (sent_width, sent_height), rescale, self.name)
        except BaseException:
            self._close()
            raise
        log.info("%s streaming %dx%d px at %.3g frames/s", self.name, sent_width, sent_height, 1 / self._period_s)

    @classmethod
    def from_uri(cls, uri: DriverURI, **options) -> UVCCamera:
        """``uvc://INDEX`` (a device) or ``uvc:///path/to/video`` (a file; ``uvc://name.avi`` is relative)."""
        location = uri.location
        if not location:
            raise BadInputError(f"{uri.text}: give a device index (uvc://0) or a video path (uvc:///path/video.avi)")
        source = int(location) if location.isdigit() else location
        if isinstance(source, str) and Path(source).is_char_device():
            match = re.fullmatch(r"/dev/video(\d+)", source)
            source = int(match.group(1)) if match else source  # a V4L2 device node is a live camera
        return cls(source, **options)

    @classmethod
    def discover(cls, *, locations=(), timeout_s: float = 2.0) -> list[DiscoveredDevice]:
        """The V4L2 device nodes ``/dev/video<N>``, each ``uvc://N?intrinsics=FILE`` (the intrinsics are
        for the user to give), or one :data:`NONE_FOUND` row; nothing is opened, so a node may be a
        metadata one that gives no frames."""
        found = []
        for path in sorted(glob.glob("/dev/video*")):
            index = path.removeprefix("/dev/video")
            if index.isdigit():
                found.append(DiscoveredDevice("uvc", f"uvc://{index}?intrinsics=FILE", path, PRESENT))
        return found or [DiscoveredDevice("uvc", "-", "no /dev/video* device: plug in a USB camera (a recorded video "
                                          "plays as uvc:///path/video.avi?intrinsics=FILE)", NONE_FOUND)]

    # ------------------------------------------------------------------ capture
    def _configure(self, width, height, fps) -> None:
        capture = self._capture
        if not self.is_file:
            if not capture.set(cv2.CAP_PROP_BUFFERSIZE, 1):
                log.debug("%s: the backend does not take CAP_PROP_BUFFERSIZE", self.name)
            if width is not None:
                capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
                capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
            if fps is not None:
                capture.set(cv2.CAP_PROP_FPS, fps)
            self._lock_controls()
        reported = capture.get(cv2.CAP_PROP_FPS)
        rate = fps if (self.is_file and fps is not None) else reported
        if not (math.isfinite(rate) and rate > 0):
            rate = fps or DEFAULT_FPS
        self._period_s = 1.0 / rate
        self._latency_s = 0.0 if self.is_file else LATENCY_PERIODS * self._period_s

    def _lock_controls(self) -> None:
        """Turn autofocus and auto-exposure off and read them back; one warning per control that stays on."""
        for name, (prop, what, values) in LOCKS.items():
            accepted, reading = False, -1.0
            for value in values:
                accepted = bool(self._capture.set(prop, value))
                reading = float(self._capture.get(prop))
                if accepted and reading == value:
                    break
            if accepted and reading in values:
                self.controls[name] = "off"
                continue
            why = ("the camera offers no such control" if not accepted and reading < 0 else
                   f"it still reads {reading:g} after being set off")
            self.controls[name] = why
            warning = (f"{self.name}: {name} could not be turned off ({why}): the {what} may change between stations, "
                       f"so the intrinsics cannot be trusted across stations: lock it with the camera's controls "
                       f"(v4l2-ctl -d /dev/video{self.source} --list-ctrls) or use a camera that can")
            log.warning(warning)
            self.warnings.append(warning)

    def _run(self) -> None:
        try:
            self._read_frames()
        finally:
            if self._release_when_done:
                self._capture.release()

    def _read_frames(self) -> None:
        due = time.monotonic()
        failing_since = None
        frames = 0
        while not self._stop.is_set():
            if self.is_file:  # pace a file like a live camera
                self._stop.wait(max(due - time.monotonic(), 0.0))
                due = max(due + self._period_s, time.monotonic() - self._period_s)
            ok, image = self._capture.read()
            arrived = self.clock.now()
            if ok and image is not None:
                failing_since = None
                frames += 1
                if image.ndim == 2:
                    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
                with self._lock:
                    if not self.is_file and math.isfinite(self._arrived_s):
                        # a long auto-exposure stretches the real period past the nominal one: the exposure
                        # start estimate must stay early, or a frame begun while the arm settled would pass
                        measured = arrived - self._arrived_s
                        self._latency_s = max(self._latency_s, min(LATENCY_PERIODS * measured, MAX_LATENCY_S))
                    self._latest = Frame(image, arrived - self._latency_s)
                    self._arrived_s = arrived
                self._first.set()
                continue
            if self.is_file and self.loop and frames:
                self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                frames = 0
                continue
            if self.is_file:
                if self._latest is None:
                    self._fail(f"{self.name}: no frame could be decoded: is it a video OpenCV/ffmpeg can read?")
                elif self.loop:
                    self._fail(f"{self.name}: the video cannot be rewound to loop: give loop=false or re-encode it")
                else:
                    self._fail(f"{self.name}: the video ended: give loop=true to replay it")
                return
            failing_since = failing_since if failing_since is not None else time.monotonic()
            if time.monotonic() - failing_since > STALL_S:
                self._fail(f"{self.name} stopped delivering frames (reads failed for {STALL_S:g} s): "
                           "is it unplugged or used by another program? replug it and reopen the camera")
                return
            self._stop.wait(min(self._period_s, 0.05))

    def _fail(self, message: str) -> None:
        with self._lock:
            self._error = message
        log.error(message)
        self._first.set()

    # ------------------------------------------------------------------ hooks
    def _intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics_value

    def _grab(self) -> Frame | None:
        if self._closed:
            raise DriverOperationError(f"{self.name} is closed: open it again")
        with self._lock:
            if self._error is not None:
                raise DriverTimeoutError(self._error)
            frame = self._latest
            stale = self.clock.now() - self._arrived_s > max(STALL_S, 10 * self._period_s)
        if frame is None or stale:
            return None  # the base class waits, then times out
        return Frame(frame.image.copy(), frame.timestamp_s)

    def _close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():  # stuck in a read: it releases the capture itself when the read returns
                self._release_when_done = True
                return
        self._capture.release()


def _fitted(intrinsics: CameraIntrinsics, size: tuple[int, int], rescale: bool, name: str) -> CameraIntrinsics:
    """``intrinsics`` for frames of ``size`` ``(width, height)`` px, or a one-line refusal."""
    if intrinsics.image_size == size:
        return intrinsics
    (w0, h0), (w, h) = intrinsics.image_size, size
    what = f"{name} sends {w}x{h} px frames but the intrinsics are for {w0}x{h0} px"
    try:
        scaling = intrinsics.scaling_to(w, h)
    except BadInputError:
        scaling = None
    if scaling is None or scaling.mode != "resize":
        raise BadInputError(
            f"{what} (another aspect ratio, so another sensor crop): calibrate at {w}x{h} px, or stream "
            f"width_px={w0}&height_px={h0}"
        )
    if not rescale:
        raise BadInputError(
            f"{what}: stream width_px={w0}&height_px={h0}, calibrate at {w}x{h} px, or give rescale=true if this mode "
            "is a plain resize of the calibrated one"
        )
    scaled = intrinsics.scaled_to(w, h)
    log.info("%s: intrinsics %s", name, scaled.source)
    return scaled
