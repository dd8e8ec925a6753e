"""The focal length from the robot's motions: the intrinsics refined where the scale check finds
the camera's lengths off the robot's.

A focal length ``f`` too long by a factor ``k`` puts every board ``k`` times too far (PnP keeps the
image, so the depth scales with ``f``); the loop ``M_i X C_i = Y`` then measures the camera's
translations ``s`` times the robot's (:mod:`hecal.calibration.scale`). The robot's motions are
known in metres, so ``s`` is observable, and with it the focal length: :func:`refine_focal` scales
``fx`` and ``fy`` together (the principal point and the distortion kept) until the stations'
poses, estimated again from the detections' pixels under the scaled camera, measure lengths as the
robot does (``s = 1``). Each step divides the focal length by the scale found, which for a focal
length error is the error itself to first order; a few steps (at most :data:`MAX_STEPS`) converge.
Eye-in-hand only: eye-to-hand the stations hold the board at about one distance from the camera,
so a focal length error moves X along the optical axis and the scale does not show it.

A target whose squares are not the size its spec says scales the camera's translations in the same
way, exactly, and cannot be told from the focal length by the loop: the refinement then puts the
size error into the focal length, and the answer's X is as right (its translation is measured in
the robot's metres either way), the intrinsics are not. Measure the printed squares first.

Frames and units: ``gripper2base`` ``(N, 4, 4)`` m, detections as
:class:`hecal.vision.detect.Detection`, camera as :class:`hecal.vision.intrinsics.CameraIntrinsics` (px).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hecal.calibration.noise_choice import PoseNoise
from hecal.calibration.scale import estimate_scale
from hecal.calibration.solvers.ml import refine_ml
from hecal.errors import BadInputError
from hecal.geometry.setups import EYE_IN_HAND
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.pose import estimate_poses

#: Steps of the focal length's fixed-point iteration; it ends where the scale is within this
#: fraction of its standard error of 1.
MAX_STEPS = 6
CONVERGED = 0.1
#: A focal length more than this factor off is no refinement but another camera (or units).
MAX_FACTOR = 1.2


@dataclass
class FocalRefinement:
    """The focal length the robot's motions give.

    Attributes:
        factor: the refined focal length over the given one (``fx`` and ``fy`` alike);
        std: its standard error (from the scale's);
        camera: the given camera with ``fx``, ``fy`` multiplied by ``factor``;
        scale_before: the camera/robot scale under the given camera (:class:`ScaleCheck` dict);
        steps: iterations made.
    """

    factor: float
    std: float
    camera: CameraIntrinsics
    scale_before: dict
    steps: int

    def line(self, given: CameraIntrinsics) -> str:
        """One line: the factor with its error and the focal lengths before and after (px)."""
        fx0, fy0 = given.camera_matrix[0][0], given.camera_matrix[1][1]
        fx1, fy1 = self.camera.camera_matrix[0][0], self.camera.camera_matrix[1][1]
        return (f"focal length refined from the robot's motions: x{self.factor:.5f} +- {self.std:.5f} "
                f"(fx {fx0:.1f} -> {fx1:.1f} px, fy {fy0:.1f} -> {fy1:.1f} px)")

    def to_dict(self) -> dict:
        return {"factor": self.factor, "std": self.std, "camera_matrix": np.asarray(self.camera.camera_matrix).tolist(),
                "scale_before": self.scale_before, "steps": self.steps}


def with_focal_factor(camera: CameraIntrinsics, factor: float) -> CameraIntrinsics:
    """``camera`` with ``fx`` and ``fy`` (and the skew) multiplied by ``factor``, the rest kept."""
    k = np.array(camera.camera_matrix, dtype=float)
    k[0, :2] *= factor
    k[1, 1] *= factor
    return dataclasses.replace(camera, camera_matrix=k, source=f"{camera.source or 'intrinsics'}, focal x{factor:.5f}")


def refine_focal(gripper2base, detections, camera: CameraIntrinsics, setup: str, x, y) -> FocalRefinement:
    """The focal length at which the stations' camera and robot lengths agree (module docstring).

    ``x``, ``y`` ``(4, 4)`` the answer under the given camera, the start of every scale fit.

    Raises:
        BadInputError: an eye-to-hand session (there the camera's distances do not follow the focal
            length: the stations hold the board at about one depth and X takes the rest); the focal
            length would move by more than :data:`MAX_FACTOR`; or the steps do not converge.
    """
    if setup != EYE_IN_HAND:
        raise BadInputError(
            "--refine-intrinsics refines the focal length of an eye-in-hand session only: eye-to-hand the board stays "
            "at about one distance from the camera, so X takes a focal length error and the scale cannot show it; "
            "calibrate the camera again (--intrinsics) and record a new session"
        )
    g = np.asarray(gripper2base, dtype=float)
    factor, before, std, steps = 1.0, None, 0.0, 0
    for _ in range(MAX_STEPS):
        steps += 1
        estimates = estimate_poses(detections, with_focal_factor(camera, factor))
        c = np.stack([estimate.target2cam for estimate in estimates])
        pose_noise = PoseNoise.from_poses(estimates)
        noise = refine_ml(g, c, setup, x, camera_covariance=pose_noise.covariance).noise
        check = estimate_scale(g, c, setup, x, y, noise, pose_noise.covariance)
        if before is None:
            before = check.to_dict()
        factor /= check.scale
        std = factor * check.std / check.scale
        if not 1 / MAX_FACTOR < factor < MAX_FACTOR:
            raise BadInputError(
                f"the robot's motions put the focal length {factor:.3f} times the given one: that is another camera "
                "or lens, or the poses are in another unit, not a refinement; calibrate the camera again "
                "(--intrinsics) or check the units"
            )
        if abs(check.scale - 1.0) < CONVERGED * check.std:
            break
    else:
        raise BadInputError(
            f"the focal length did not settle in {MAX_STEPS} steps (the last scale {check.scale:.5f} +- "
            f"{check.std:.5f}): these stations do not determine it; calibrate the camera again (--intrinsics)"
        )
    return FocalRefinement(float(factor), float(std), with_focal_factor(camera, factor), before, steps)
