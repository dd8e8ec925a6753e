"""Calibration from recorded images and robot poses.

``measure_frames`` detects the target in every image and estimates its pose, rejecting frames
that do not meet the quality thresholds (with the reason); ``solve_images`` then solves the hand-eye
transform from the usable stations and refines it on the pixels of every frame
(:mod:`hecal.calibration.solvers.reprojection`), since pixels are the real measurement.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hecal.calibration.noise_choice import PoseNoise
from hecal.calibration.pipeline import CalibrationResult, calibrate
from hecal.calibration.pixels import refine_result_on_pixels
from hecal.calibration.posefiles import RobotPoses, load_robot_poses
from hecal.calibration.solvers.reprojection import PixelRefinement
from hecal.errors import BadInputError, BadInputFileError, HecalError
from hecal.vision.detect import TargetDetector, read_frame
from hecal.vision.frames import FrameMeasurement, judge_frame
from hecal.vision.intrinsics import CameraIntrinsics, calibrate_intrinsics, load_intrinsics
from hecal.vision.pose import QualityThresholds
from hecal.vision.targets import TargetSpec, load_target


def _frames(image_dir, names):
    """``(name, frame or None, reason)`` for every image, reading each file once."""
    for name in names:
        path = Path(image_dir) / name
        if not path.is_file():
            yield name, None, f"image {path} not found"
            continue
        try:
            yield name, read_frame(path), None
        except BadInputFileError as exc:
            yield name, None, str(exc)


def measure_frames(image_dir, names, target: TargetSpec, intrinsics: CameraIntrinsics | None,
                   thresholds: QualityThresholds = QualityThresholds()):
    """:func:`measure_frame` for every image ``names`` in ``image_dir`` (missing files rejected).

    With ``intrinsics=None`` the camera is first calibrated from these frames' own detections
    (:func:`hecal.vision.intrinsics.calibrate_intrinsics`). Returns ``(frames, intrinsics)``.
    """
    detector = TargetDetector(target)
    found = []
    for name, frame, reason in _frames(image_dir, names):
        if frame is None:
            found.append(FrameMeasurement(name, rejected=reason))
            continue
        try:
            found.append(FrameMeasurement(name, detection=detector.detect(frame)))
        except HecalError as exc:
            found.append(FrameMeasurement(name, rejected=f"target not found: {exc}"))
    if intrinsics is None:
        intrinsics = self_calibrate(found)
    for frame in found:
        if frame.detection is not None:
            judge_frame(frame, intrinsics, thresholds)
    return found, intrinsics


def self_calibrate(frames: list[FrameMeasurement]) -> CameraIntrinsics:
    """Intrinsics from the frames' own detections, for a session recorded without them."""
    seen = [f.detection for f in frames if f.detection is not None]
    if not seen:
        raise BadInputError("no image shows the target, so the camera cannot be calibrated from them")
    sizes = {d.image_size for d in seen}
    if len(sizes) > 1:
        raise BadInputError(f"the images have different sizes {sorted(sizes)}: give --intrinsics")
    return calibrate_intrinsics([d.object_points for d in seen], [d.image_points for d in seen], seen[0].image_size)


@dataclass
class ImageCalibration:
    """The result of :func:`solve_images`.

    Attributes:
        result: the calibration, with ``transform`` refined on pixels (``method`` ends ``+pixels``)
            unless refinement was off.
        poses_result: the calibration from the per-frame PnP poses alone.
        frames: every image's :class:`FrameMeasurement`, in the order of the pose file.
        refinement: the :class:`PixelRefinement`, or None.
        intrinsics: the camera used.
        station_names: the image names the calibration's station indices refer to.
    """

    result: CalibrationResult
    poses_result: CalibrationResult
    frames: list[FrameMeasurement]
    refinement: PixelRefinement | None
    intrinsics: CameraIntrinsics
    station_names: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        out = self.result.to_dict(self.station_names)
        out["frames"] = [f.quality_dict() for f in self.frames]
        out["transform_from_pnp_poses"] = self.poses_result.transform.tolist()
        if self.refinement is not None:
            r = self.refinement
            used = [f.name for f in self.frames if f.usable]
            out["reprojection"] = {
                "pixel_sigma_px": r.pixel_sigma,
                "rms_px_before": float(np.sqrt(np.mean(r.rms_px_before**2))),
                "rms_px_after": float(np.sqrt(np.mean(r.rms_px_after**2))),
                "per_frame": [
                    {"image": n, "rms_px_before": float(b), "rms_px_after": float(a)}
                    for n, b, a in zip(used, r.rms_px_before, r.rms_px_after)
                ],
            }
        out["warnings"] = list(out.get("warnings", [])) + list(self.warnings)
        return out


def solve_images(image_dir, poses, target, intrinsics, setup: str = "eye-in-hand", method: str = "ml",
                 thresholds: QualityThresholds = QualityThresholds(), sigma=None, refine: bool = True,
                 reject_outliers: bool = True) -> ImageCalibration:
    """Detect the target in recorded images, solve AX = XB, and refine on the pixels.

    Args:
        image_dir: folder of the images named in ``poses``.
        poses: a robot-pose CSV (:data:`hecal.calibration.posefiles.ROBOT_CSV_HEADER`) or :class:`RobotPoses`.
        target: a :class:`TargetSpec` or its YAML file; intrinsics: :class:`CameraIntrinsics`, a
            file, or None to calibrate the camera from these images (with warnings on its quality).
        setup, method, sigma, reject_outliers: as :func:`hecal.calibrate`.
        thresholds: frame quality limits; refine: run the pixel refinement.
    """
    robot = poses if isinstance(poses, RobotPoses) else load_robot_poses(poses)
    target = load_target(target)
    camera = intrinsics if intrinsics is None or isinstance(intrinsics, CameraIntrinsics) else \
        load_intrinsics(intrinsics)
    if not Path(image_dir).is_dir():
        raise BadInputFileError(f"{image_dir}: image directory not found")
    frames, camera = measure_frames(image_dir, robot.images, target, camera, thresholds)
    used = [i for i, f in enumerate(frames) if f.usable]
    warnings = []
    if intrinsics is None:
        warnings.append(
            f"no intrinsics given: calibrated from these {sum(f.detection is not None for f in frames)} frames, "
            f"RMS {camera.rms_px:.2f} px, fx {camera.fx:.1f} +- {camera.std.get('fx', float('nan')):.1f} px"
        )
        warnings.extend(f"intrinsics: {w}" for w in camera.warnings)
    if target.type == "chessboard" and target.columns % 2 == target.rows % 2:
        warnings.append(
            f"a {target.columns}x{target.rows} chessboard looks the same turned 180 deg: keep the camera's roll "
            "within 90 deg of the first station, or use a board with one odd and one even square count"
        )
    if len(used) < 3:
        reasons = "; ".join(f"{f.name}: {f.rejected}" for f in frames if not f.usable)[:400]
        raise BadInputError(
            f"only {len(used)} of {len(frames)} images are usable (at least 3 needed): {reasons}"
        )
    g = robot.gripper2base[used]
    target2cam = np.stack([frames[i].pose.target2cam for i in used])
    names = [frames[i].name for i in used]
    poses_result = calibrate(g, target2cam, setup=setup, method=method, sigma=sigma,
                             reject_outliers=reject_outliers, station_names=names,
                             pose_noise=PoseNoise.from_poses([frames[i].pose for i in used]))
    for k, reason in poses_result.stations_rejected.items():
        frames[used[k]].rejected = f"station outlier: {reason}"
    kept = [used[k] for k in poses_result.stations_used]
    if not refine:
        return ImageCalibration(poses_result, poses_result, frames, None, camera, names, warnings)
    detections = [frames[i].detection for i in kept]
    result, refinement = refine_result_on_pixels(poses_result, robot.gripper2base[kept], detections, camera,
                                                 target2cam[poses_result.stations_used])
    return ImageCalibration(result, poses_result, frames, refinement, camera, names, warnings)


