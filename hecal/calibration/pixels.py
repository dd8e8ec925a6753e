"""A pose-based calibration refined on the pixels of its frames (:mod:`hecal.calibration.solvers.reprojection`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from hecal.calibration.pipeline import CalibrationResult
from hecal.calibration.solvers.reprojection import PixelRefinement, refine_on_pixels
from hecal.geometry.motions import robot_side
from hecal.geometry.se3 import invert, transform_distance
from hecal.vision.frames import camera_for
from hecal.vision.intrinsics import CameraIntrinsics


def refine_result_on_pixels(poses_result: CalibrationResult, gripper2base, detections, camera: CameraIntrinsics,
                            measured_target2cam) -> tuple[CalibrationResult, PixelRefinement]:
    """The pose-based ``poses_result`` refined on the detections' pixels (its used stations only).

    ``gripper2base`` ``(N, 4, 4)``, ``detections`` and ``measured_target2cam`` ``(N, 4, 4)`` are those of
    the stations the result used, in its order. The robot-pose prior is the robot noise the result
    estimated (or was given) when the camera's was measured from the pixels; otherwise the camera
    side of the noise is not pixel noise, which the refinement models itself, and the prior takes
    the whole loop noise (robot and camera in quadrature), the only slack the pixels leave. Returns
    the refined result (``method`` ends ``+pixels``) and the :class:`PixelRefinement`.
    """
    setup = poses_result.setup
    cam = camera_for(camera, detections[0].image_size)
    noise = poses_result.noise
    robot_sigma = (noise.robot_rotation_rad, noise.robot_translation_m) if noise is not None else (1e-3, 1e-3)
    if noise is not None and poses_result.noise_split is not None:
        robot_sigma = (float(np.hypot(noise.robot_rotation_rad, noise.camera_rotation_rad)),
                       float(np.hypot(noise.robot_translation_m, noise.camera_translation_m)))
    refinement = refine_on_pixels(
        gripper2base, [d.object_points for d in detections], [d.image_points for d in detections],
        cam.camera_matrix, cam.dist_coeffs, setup, poses_result.transform, poses_result.fixed,
        robot_sigma=(max(robot_sigma[0], 1e-5), max(robot_sigma[1], 1e-5)),
    )
    sides = robot_side(gripper2base, setup)
    rot, trans = transform_distance(measured_target2cam,
                                    invert(refinement.transform) @ invert(sides) @ refinement.fixed)
    result = dataclasses.replace(
        poses_result, transform=refinement.transform, fixed=refinement.fixed,
        method=f"{poses_result.method}+pixels", residual_rotation_rad=rot, residual_translation_m=trans,
        covariance=refinement.covariance[:6, :6],
    )
    return result, refinement
