"""A fake UVC device for the ``uvc://`` driver: a video file played through ``cv2.VideoCapture``,
with the camera controls a device has and a file lacks.

OpenCV gives a file no focus or exposure controls, and a test machine has no ``/dev/video*``. A
:class:`FakeUVCDevice` answers ``cv2.VideoCapture``'s calls the way a V4L2 device does: frames come
from the file (decoded by OpenCV), and ``CAP_PROP_AUTOFOCUS`` / ``CAP_PROP_AUTO_EXPOSURE`` behave
as the camera's firmware would. Each control is one of:

* ``"lockable"``: it powers on automatic (autofocus 1, auto-exposure 3, V4L2's aperture priority),
  takes a new value and reads it back;
* ``"ignored"``: ``set`` reports success but the firmware keeps it automatic (what ``get`` reads);
* ``"absent"``: the camera has no such control: ``set`` fails and ``get`` reads -1.

``UVCCamera.capture_factory = FakeUVCDevice.factory(video, autofocus="ignored")`` makes the driver
open it for a device index.
"""

from __future__ import annotations

import cv2

#: What each control reads when automatic (V4L2 values through OpenCV's V4L2 backend).
AUTOMATIC = {cv2.CAP_PROP_AUTOFOCUS: 1.0, cv2.CAP_PROP_AUTO_EXPOSURE: 3.0}
MODES = ("lockable", "ignored", "absent")


class FakeUVCDevice:
    """``cv2.VideoCapture``'s interface over ``video`` (a file), with a device's focus and exposure controls.

    Attributes:
        sets: every ``(property, value)`` the driver set, in order.
    """

    def __init__(self, video, *, autofocus: str = "lockable", auto_exposure: str = "lockable"):
        for mode in (autofocus, auto_exposure):
            if mode not in MODES:
                raise ValueError(f"control mode {mode!r}: use one of {MODES}")
        self._file = cv2.VideoCapture(str(video))
        self.modes = {cv2.CAP_PROP_AUTOFOCUS: autofocus, cv2.CAP_PROP_AUTO_EXPOSURE: auto_exposure}
        self.values = dict(AUTOMATIC)
        self.sets: list[tuple[int, float]] = []

    @classmethod
    def factory(cls, video, **modes):
        """A stand-in for ``cv2.VideoCapture(source)`` that opens this fake for any source; the
        device it made last is the factory's ``last`` attribute."""
        def make(source):
            make.last = cls(video, **modes)
            return make.last

        make.last = None
        return make

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self._file.isOpened()

    def read(self):
        ok, image = self._file.read()
        if not ok:  # a live camera does not end: replay the recording
            self._file.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, image = self._file.read()
        return ok, image

    def set(self, prop: int, value: float) -> bool:
        self.sets.append((prop, float(value)))
        mode = self.modes.get(prop)
        if mode is None:
            return prop in (cv2.CAP_PROP_BUFFERSIZE, cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT,
                            cv2.CAP_PROP_FPS)
        if mode == "absent":
            return False
        if mode == "lockable":
            self.values[prop] = float(value)
        return True

    def get(self, prop: int) -> float:
        mode = self.modes.get(prop)
        if mode is None:
            return self._file.get(prop)
        return -1.0 if mode == "absent" else self.values[prop]

    def release(self) -> None:
        self._file.release()
