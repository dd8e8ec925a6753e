"""What an OAK's Camera node sends, built from depthai's own objects on the host (no device).

A device's ``dai.node.Camera`` output is an ``ImgFrame`` whose ``ImgTransformation`` says which
part of the sensor it shows: the calibrated intrinsics at the calibrated size, then the scale and
crop of the requested output. :func:`sensor_frame` builds that frame, or a faulty one, so the
driver's first-frame check (:func:`hecal.drivers.oak.first_frame_intrinsics`) runs on depthai's
objects as it does on a device:

* ``fault=None``: the transformation of a plain resize (or a centred crop) to the size asked for;
* ``"invalid"``: no transformation (what an old device firmware sends);
* ``"size"``: the sensor streams another size than the one asked for (its nearest mode);
* ``"offset-crop"``: the output is cut from off the sensor's centre (another sensor mode).
"""

from __future__ import annotations

import depthai as dai
import numpy as np

FAULTS = ("invalid", "size", "offset-crop")


def sensor_frame(calib: dai.CalibrationHandler, socket: dai.CameraBoardSocket, size, *,
                 fault: str | None = None, level: int = 128) -> dai.ImgFrame:
    """An ``ImgFrame`` of ``size`` ``(width, height)`` px (uniform grey ``level``) as the Camera node
    on ``socket`` sends it, with the ``ImgTransformation`` made from ``calib`` (or ``fault``)."""
    if fault is not None and fault not in FAULTS:
        raise ValueError(f"fault {fault!r}: use one of {FAULTS}")
    width, height = size
    frame = dai.ImgFrame()
    frame.setCvFrame(np.full((height, width, 3), level, np.uint8), dai.ImgFrame.Type.BGR888i)
    if fault == "invalid":
        return frame
    matrix, sensor_width, sensor_height = calib.getDefaultIntrinsics(socket)
    transformation = dai.ImgTransformation(int(sensor_width), int(sensor_height), matrix)
    if fault == "size":
        width, height = 2 * width, 2 * height  # the nearest mode the sensor has
    scale = max(width / sensor_width, height / sensor_height)
    transformation.addScale(scale, scale)
    scaled_width, scaled_height = round(sensor_width * scale), round(sensor_height * scale)
    left, top = (scaled_width - width) // 2, (scaled_height - height) // 2
    if fault == "offset-crop":
        left, top = left + width // 10, top + height // 10
    if (left, top, scaled_width, scaled_height) != (0, 0, width, height):
        transformation.addCrop(left, top, width, height)
    frame.setTransformation(transformation)
    return frame


class SensorQueue:
    """An output queue of a device's Camera node: ``tryGet()`` hands out ``frames`` in order, then None."""

    def __init__(self, frames):
        self.frames = list(frames)

    def tryGet(self):  # noqa: N802 - depthai's name
        return self.frames.pop(0) if self.frames else None
