"""One frame measured: the target detected, its pose estimated and judged against the quality thresholds.

``measure_frame`` is what acquisition and the image solve do to every frame; ``camera_for`` gives
the intrinsics at a frame's own size (the same sensor, scaled).
"""

from __future__ import annotations

from dataclasses import dataclass

from hecal.errors import HecalError
from hecal.vision.detect import Detection, TargetDetector
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.pose import PoseEstimate, QualityThresholds, check_quality, estimate_pose


@dataclass
class FrameMeasurement:
    """One image: what was found in it, or why it was rejected.

    Attributes:
        name: the image file name; detection / pose: None when not found.
        rejected: the reason the frame is not used, or None.
    """

    name: str
    detection: Detection | None = None
    pose: PoseEstimate | None = None
    rejected: str | None = None

    @property
    def usable(self) -> bool:
        return self.rejected is None

    def quality_dict(self) -> dict:
        out = {"image": self.name, "used": self.usable, "rejected": self.rejected}
        if self.detection is not None:
            out["features"] = len(self.detection)
            out["markers"] = self.detection.markers
        if self.pose is not None:
            out.update(self.pose.quality_dict())
        return out


def camera_for(intrinsics: CameraIntrinsics, size: tuple[int, int]) -> CameraIntrinsics:
    """The intrinsics at the frame size ``(width, height)``: as given, or scaled (same sensor)."""
    if tuple(intrinsics.image_size) == tuple(size):
        return intrinsics
    return intrinsics.scaled_to(*size)


def measure_frame(name: str, frame, detector: TargetDetector, intrinsics: CameraIntrinsics,
                  thresholds: QualityThresholds) -> FrameMeasurement:
    """Detect, estimate the pose and judge one frame; a failure is a rejection, not an error."""
    try:
        measured = FrameMeasurement(name, detection=detector.detect(frame))
    except HecalError as exc:
        return FrameMeasurement(name, rejected=f"target not found: {exc}")
    return judge_frame(measured, intrinsics, thresholds)


def judge_frame(measured: FrameMeasurement, intrinsics: CameraIntrinsics,
                thresholds: QualityThresholds) -> FrameMeasurement:
    """Pose and quality verdict of a frame whose target was detected (set in place, and returned)."""
    camera = camera_for(intrinsics, measured.detection.image_size)
    try:
        measured.pose = estimate_pose(measured.detection, camera.camera_matrix, camera.dist_coeffs)
    except HecalError as exc:
        measured.rejected = f"no pose: {exc}"
        return measured
    measured.rejected = check_quality(measured.pose, thresholds)
    return measured
