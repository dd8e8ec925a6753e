"""One frame measured: the target detected, its pose estimated and judged against the quality thresholds.

``measure_frame`` is what acquisition and the image solve do to every frame; ``camera_for`` gives
the intrinsics at a frame's own size (the same sensor, scaled); ``start_view_problem`` says whether
the view at the start pose can start a calibration (the whole board, large enough, not edge-on);
``start_view_verdict`` says the same in words for a person jogging the arm (``hecal view``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from hecal.errors import HecalError
from hecal.vision.detect import Detection, TargetDetector
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.pose import PoseEstimate, QualityThresholds, check_quality, estimate_pose
from hecal.vision.targets import TargetSpec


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


#: A start view must show the board over at least this fraction of the image (the features' hull).
START_MIN_COVERAGE = 0.02
#: ... and see it within this angle of face-on (rad): the line of sight against the board's normal.
START_MAX_VIEW_ANGLE_RAD = math.radians(60.0)
#: What a target's features are called in messages.
FEATURE_WORDS = {"charuco": "inner corners", "chessboard": "inner corners", "circles": "circles",
                 "asymmetric-circles": "circles", "aruco-grid": "marker corners", "apriltag-grid": "marker corners"}


def start_view_problem(measured: FrameMeasurement, target: TargetSpec, intrinsics: CameraIntrinsics) -> str | None:
    """Why the frame at the start pose cannot start a calibration, as one line saying what to do; None if it can.

    The start view must show the whole board (every feature), large enough (hull of the features
    at least :data:`START_MIN_COVERAGE` of the image) and not edge-on (within
    :data:`START_MAX_VIEW_ANGLE_RAD` of face-on). A cut board names the image edges that cut it:
    the board's features are projected with the frame's pose and those outside the image are
    counted per edge.
    """
    jog = "jog the arm until the camera sees the whole board"
    words = FEATURE_WORDS.get(target.type, "features")
    detection = measured.detection
    if detection is None:
        return f"{jog}: the target is not found in the start frame ({measured.rejected})"
    seen, total = len(detection), target.feature_count
    counted = f"{seen} of {total} {words} seen"
    edges = _cut_edges(measured, target, intrinsics) if seen < total else []
    if edges:
        return f"{jog}: {counted}, the {' and '.join(edges)} {'edge is' if len(edges) == 1 else 'edges are'} cut"
    if measured.pose is not None:
        angle, distance = view_angle(measured.pose.target2cam, target)
        if angle > START_MAX_VIEW_ANGLE_RAD:
            return (f"the board is seen almost edge-on ({math.degrees(angle):.0f} deg from face-on, {counted}): turn "
                    f"the camera to face the board (within {math.degrees(START_MAX_VIEW_ANGLE_RAD):.0f} deg)")
        if detection.coverage < START_MIN_COVERAGE:
            return (f"the board is too far or too small in the image: it covers {100 * detection.coverage:.1f} % of "
                    f"the image at {distance:.2f} m: move the camera closer, until the board fills a good part of it")
    if seen < total:
        return f"{jog}: {counted} (some are too blurred, dark or oblique to find)"
    if measured.pose is None:
        return f"{jog}: {measured.rejected}"
    if measured.rejected:
        return f"the start view is not usable ({measured.rejected}): jog the arm to a clear, face-on view of the board"
    return None


def view_angle(target2cam: np.ndarray, target: TargetSpec) -> tuple[float, float]:
    """``(angle_rad, distance_m)``: the line of sight to the board's centre against the board's
    normal (0: face-on), and the distance from the camera to that centre; ``target2cam`` ``(4, 4)``, m."""
    centre = target2cam[:3, :3] @ target.object_points.mean(axis=0) + target2cam[:3, 3]
    distance = float(np.linalg.norm(centre))
    angle = math.acos(min(1.0, abs(float(target2cam[:3, 2] @ centre)) / max(distance, 1e-12)))
    return angle, distance


def start_view_verdict(measured: FrameMeasurement, target: TargetSpec,
                       intrinsics: CameraIntrinsics) -> tuple[bool, str]:
    """``(ready, line)``: :func:`start_view_problem` in words for a person jogging the arm; when
    the view can start a calibration, the line gives the board's share of the image, its tilt
    (the view angle of :func:`view_angle`) and its distance: ``whole board seen, 4.2 % of the
    image, tilt 12 deg, 0.45 m away: ready to start``."""
    problem = start_view_problem(measured, target, intrinsics)
    if problem is not None:
        return False, problem
    angle, distance = view_angle(measured.pose.target2cam, target)
    return True, (f"whole board seen, {100 * measured.detection.coverage:.1f} % of the image, tilt "
                  f"{math.degrees(angle):.0f} deg, {distance:.2f} m away: ready to start")


def _cut_edges(measured: FrameMeasurement, target: TargetSpec, intrinsics: CameraIntrinsics) -> list[str]:
    """The image edges (left, right, top, bottom) beyond which the board's unseen features fall."""
    width, height = measured.detection.image_size
    if measured.pose is not None:
        camera = camera_for(intrinsics, (width, height))
        in_cam = target.object_points @ measured.pose.target2cam[:3, :3].T + measured.pose.target2cam[:3, 3]
        ahead = in_cam[:, 2] > 1e-6
        uv, _ = cv2.projectPoints(target.object_points[ahead], cv2.Rodrigues(measured.pose.target2cam[:3, :3])[0],
                                  measured.pose.target2cam[:3, 3], camera.camera_matrix, camera.dist_coeffs)
        uv = uv.reshape(-1, 2)
    else:  # no pose: the edges the seen features crowd against
        uv = measured.detection.image_points
        margin = 0.05 * min(width, height)
        uv = np.where(uv < margin, -1.0, np.where(uv > [width - margin, height - margin], np.inf, uv))
    edges = []
    for name, outside in (("left", uv[:, 0] < 0), ("right", uv[:, 0] > width - 1),
                          ("top", uv[:, 1] < 0), ("bottom", uv[:, 1] > height - 1)):
        if np.any(outside):
            edges.append(name)
    return edges
