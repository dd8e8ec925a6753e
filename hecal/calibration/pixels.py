"""A pose-based calibration refined on the pixels of its frames (:mod:`hecal.calibration.solvers.reprojection`).

A board with hundreds of features gives the refinement hundreds of nearly redundant rows per frame
(the robot's pose error, one 6-vector per frame, dominates): each frame keeps at most
:data:`MAX_FEATURES_PER_FRAME` of them, spread over the board (:func:`spread_features`).
benchmarks/images.py shows that the held-out reprojection error does not change.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hecal.calibration.pipeline import CalibrationResult
from hecal.calibration.solvers.reprojection import PixelRefinement, frame_pixel_noise, refine_on_pixels
from hecal.errors import HecalError
from hecal.geometry.motions import robot_side
from hecal.geometry.se3 import invert, transform_distance
from hecal.vision.frames import camera_for
from hecal.vision.intrinsics import CameraIntrinsics

#: The pixel refinement uses at most this many features of each frame.
MAX_FEATURES_PER_FRAME = 100
#: The pixel noise (px per axis, pooled over the frames) the refinement assumes at least: a detector's
#: error below it is not told from the lens model's own (the same floor as the default from the
#: start's residuals); the frames' own figures are scaled up together to meet it.
PIXEL_NOISE_FLOOR_PX = 0.05


def spread_features(object_points, count: int) -> np.ndarray:
    """Indices of ``count`` of the features ``(K, 3)`` (target frame, m) spread over the board.

    Farthest-point sampling from the four extreme features (those of least and greatest
    ``x + y`` and ``x - y`` in the board plane: a full board's corners): each next one is the feature
    farthest from those already taken, so the outline comes first and the rest fill the board
    evenly. All ``K`` (in order) when ``K <= count``.
    """
    points = np.asarray(object_points, dtype=float)
    if len(points) <= count:
        return np.arange(len(points))
    diagonals = (points[:, 0] + points[:, 1], points[:, 0] - points[:, 1])
    taken = list(dict.fromkeys(int(f(d)) for d in diagonals for f in (np.argmin, np.argmax)))[:count]
    distance = np.min(np.linalg.norm(points[:, None] - points[taken][None], axis=2), axis=1)
    while len(taken) < count:
        taken.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[taken[-1]], axis=1))
    return np.sort(taken)


def _chosen_over_measured(camera_rotation_rad: float, pose_noise) -> float:
    """How many times the camera rotation noise a chosen split gives (RMS magnitude, rad) exceeds the
    one the frames' pixels give (their PnP covariances, a :class:`PoseNoise`); 1 at least. The pixels
    are weighted as that split says: its camera noise then is pixel noise of that size."""
    rms = float(np.sqrt(np.mean(np.trace(pose_noise.covariance[:, :3, :3], axis1=1, axis2=2))))
    return max(camera_rotation_rad / rms, 1.0) if rms > 0 else 1.0


def refine_result_on_pixels(poses_result: CalibrationResult, gripper2base, detections, camera: CameraIntrinsics,
                            measured_target2cam, max_features: int = MAX_FEATURES_PER_FRAME,
                            pose_noise=None) -> tuple[CalibrationResult, PixelRefinement]:
    """The pose-based ``poses_result`` refined on the detections' pixels (its used stations only).

    ``gripper2base`` ``(N, 4, 4)``, ``detections`` and ``measured_target2cam`` ``(N, 4, 4)`` are those of
    the stations the result used, in its order. The robot-pose prior is the robot noise the result
    estimated (or was given) when the camera's was measured from the pixels; otherwise the camera
    side of the noise is not pixel noise, which the refinement models itself, and the prior takes
    the whole loop noise (robot and camera in quadrature), the only slack the pixels leave. The
    pixel noise is each frame's own (a steep or far view's is up to four times a near, head-on
    one's; one figure for all let the noisy frames pull X, 1.8x the rotation error of the pose
    solve in the dry-run world), the residual of each frame's own pose fit (``measured_target2cam``,
    :func:`~hecal.calibration.solvers.reprojection.frame_pixel_noise`): the residual predicted from the
    flange poses holds the robot's error too, and weighting the pixels by it (up to 10x the
    detector's on a robot-limited cell) let X turn to absorb the robot's error. Each
    frame contributes at most ``max_features`` features (:func:`spread_features`). ``pose_noise``
    (a :class:`~hecal.calibration.noise_choice.PoseNoise` of the same stations, as the pose solve had
    it) saves measuring the frames' PnP covariances again where a chosen split needs them. Returns the
    refined result (``method`` ends ``+pixels``) and the :class:`PixelRefinement`. On flange poses an
    arm-error fit corrected (``poses_result.arm_error`` used, weighted), the covariance adds what the
    fit's parameters' uncertainty gives X: the refinement holds the corrected poses fixed.
    """
    setup = poses_result.setup
    cam = camera_for(camera, detections[0].image_size)
    noise = poses_result.noise
    robot_sigma = (noise.robot_rotation_rad, noise.robot_translation_m) if noise is not None else (1e-3, 1e-3)
    if noise is not None and poses_result.noise_split is not None:
        robot_sigma = (float(np.hypot(noise.robot_rotation_rad, noise.camera_rotation_rad)),
                       float(np.hypot(noise.robot_translation_m, noise.camera_translation_m)))
    kept = [spread_features(d.object_points, max_features) for d in detections]
    object_points = [d.object_points[k] for d, k in zip(detections, kept)]
    image_points = [d.image_points[k] for d, k in zip(detections, kept)]
    sigma, pooled = frame_pixel_noise(object_points, image_points, measured_target2cam, cam.camera_matrix,
                                      cam.dist_coeffs)
    if np.isfinite(pooled):  # each frame weighted by its own noise, the floor on the pooled figure
        sigma = sigma * max(1.0, PIXEL_NOISE_FLOOR_PX / max(pooled, 1e-12))
    if noise is not None and poses_result.noise_split is not None and np.isfinite(pooled):
        if pose_noise is None:
            from hecal.calibration.noise_choice import PoseNoise

            pose_noise = PoseNoise.from_detections(detections, camera)
        sigma *= _chosen_over_measured(noise.camera_rotation_rad, pose_noise)
    refinement = refine_on_pixels(
        gripper2base, object_points, image_points,
        cam.camera_matrix, cam.dist_coeffs, setup, poses_result.transform, poses_result.fixed,
        robot_sigma=(max(robot_sigma[0], 1e-5), max(robot_sigma[1], 1e-5)),
        pixel_sigma=sigma if np.isfinite(pooled) else None,
    )
    sides = robot_side(gripper2base, setup)
    rot, trans = transform_distance(measured_target2cam,
                                    invert(refinement.transform) @ invert(sides) @ refinement.fixed)
    covariance = refinement.covariance[:6, :6]
    arm = poses_result.arm_error
    if arm is not None and arm.used and arm.parameter_covariance is not None:
        covariance = covariance + arm.parameter_covariance[:6, :6]  # the flanges' correction is uncertain too
    result = dataclasses.replace(
        poses_result, transform=refinement.transform, fixed=refinement.fixed,
        method=f"{poses_result.method}+pixels", residual_rotation_rad=rot, residual_translation_m=trans,
        covariance=covariance,
    )
    return result, refinement


#: Folds of the refinement's cross-validation, and the fewest stations it runs on: a fold's training
#: set keeps six, as many as the noise choice of the pose solve needs.
REFINEMENT_FOLDS = 4
REFINEMENT_CHOICE_MIN_STATIONS = 8


@dataclass
class PixelChoice:
    """Whether the pixel refinement predicts held-out frames better than the pose solve it starts from.

    ``held_out_px_with`` / ``held_out_px_without``: RMS over the stations of each held-out frame's
    reprojection error (px) under the camera pose predicted from its flange pose, by the fold's
    pose solve refined on the other frames' pixels, and by that pose solve alone.
    """

    used: bool
    held_out_px_with: float
    held_out_px_without: float
    folds: int

    def line(self) -> str:
        return (f"pixel refinement {'used' if self.used else 'not used'}: held-out reprojection ({self.folds}-fold) "
                f"with it {self.held_out_px_with:.3f} px, without {self.held_out_px_without:.3f} px")

    def to_dict(self) -> dict:
        return {"used": self.used, "held_out_px_with": self.held_out_px_with,
                "held_out_px_without": self.held_out_px_without, "folds": self.folds, "line": self.line()}


def refined_where_it_predicts_better(poses_result: CalibrationResult, gripper2base, detections,
                                     camera: CameraIntrinsics, measured_target2cam, pose_noise=None,
                                     folds: int = REFINEMENT_FOLDS) -> tuple[CalibrationResult, PixelRefinement]:
    """:func:`refine_result_on_pixels`, kept only where it predicts held-out frames better.

    Arguments as :func:`refine_result_on_pixels` (the result's used stations, in its order). Each of
    ``folds`` folds solves the other stations as ``poses_result`` was solved (its method and chosen
    noise model), refines that on their pixels, and reprojects the held-out frames' features under
    the camera poses both predict from the held-out flange poses. The answer is the refined result
    when its held-out RMS is the smaller, else ``poses_result``; either carries the
    :class:`PixelChoice` (``pixel_choice``). On a robot-limited set the refinement can fit the
    flanges' error into X (the in-sample pixel RMS falls while the held-out one grows): this is
    where it is left out.

    Not tried (the refined result, no choice) below :data:`REFINEMENT_CHOICE_MIN_STATIONS` stations,
    where a fold cannot be solved, or on flange poses an arm-error fit corrected: each fold would
    need the fit again, and the refinement holds those poses fixed. Returns the answer and the
    refinement of every station (its before / after figures).
    """
    refined, refinement = refine_result_on_pixels(poses_result, gripper2base, detections, camera, measured_target2cam,
                                                  pose_noise=pose_noise)
    arm = poses_result.arm_error
    if (arm is not None and arm.used) or len(detections) < REFINEMENT_CHOICE_MIN_STATIONS:
        return refined, refinement
    try:
        choice = _held_out_choice(poses_result, np.asarray(gripper2base, dtype=float), detections, camera,
                                  np.asarray(measured_target2cam, dtype=float), pose_noise, folds)
    except (HecalError, np.linalg.LinAlgError):
        return refined, refinement
    return dataclasses.replace(refined if choice.used else poses_result, pixel_choice=choice), refinement


def _held_out_choice(poses_result, g, detections, camera, c, pose_noise, folds) -> PixelChoice:
    from hecal.calibration.pipeline import calibrate
    from hecal.calibration.verify import _predicted_target2cam, kfold_splits, reprojection_px

    setup = poses_result.setup
    sigma = None if poses_result.noise_estimated else poses_result.noise
    chosen = poses_result.noise_choice.chosen if poses_result.noise_choice is not None else None
    errors = np.full((2, len(g)), np.nan)  # without, with the refinement
    for train, test in kfold_splits(len(g), folds):
        noise = None if pose_noise is None else pose_noise.subset(train)
        fold = calibrate(g[train], c[train], setup=setup, method=poses_result.method, sigma=sigma,
                         reject_outliers=False, pose_noise=noise, noise_model=chosen)
        fold_refined, _ = refine_result_on_pixels(fold, g[train], [detections[i] for i in train], camera, c[train],
                                                  pose_noise=noise)
        for row, answer in enumerate((fold, fold_refined)):
            predicted = _predicted_target2cam(g[test], answer.transform, answer.fixed, setup)
            errors[row, test] = reprojection_px(predicted, [detections[i] for i in test], camera)
    without, with_it = np.sqrt(np.mean(errors**2, axis=1))
    return PixelChoice(bool(with_it < without), float(with_it), float(without), folds)
