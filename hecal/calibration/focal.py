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
Eye-in-hand only: eye-to-hand a focal length error stretches the board's depth alone (and turns its
tilt), X and the far side take the depth, and the scale of the camera's translations does not show it
(1.0000 on the simulated cell with the focal length 1 % long).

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

from hecal.calibration.noise_choice import measured_poses
from hecal.calibration.scale import estimate_scale
from hecal.calibration.solvers.ml import refine_ml
from hecal.errors import BadInputError
from hecal.geometry.setups import EYE_IN_HAND
from hecal.vision.intrinsics import CameraIntrinsics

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
        BadInputError: an eye-to-hand session (there the scale does not follow the focal length:
            X and the far side take the board's stretched depth); the focal
            length would move by more than :data:`MAX_FACTOR`; or the steps do not converge.
    """
    if setup != EYE_IN_HAND:
        raise BadInputError(
            "--refine-intrinsics refines the focal length of an eye-in-hand session only: eye-to-hand X takes the "
            "depth a focal length error stretches, so the scale cannot show it; calibrate the camera again "
            "(--intrinsics) and record a new session"
        )
    g = np.asarray(gripper2base, dtype=float)
    factor, before, std, steps = 1.0, None, 0.0, 0
    for _ in range(MAX_STEPS):
        steps += 1
        c, pose_noise = measured_poses(detections, with_focal_factor(camera, factor))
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


#: A focal length explains the robot noise a solve had to assume when, with it, the noise falls to this
#: fraction or less (each part over the limit of a corrected arm, :mod:`hecal.calibration.verdict`) ...
EXPLAINED_FRACTION = 1 / 3
#: ... and it is this far from the given one at least (0.2 %: within it the scale check reads it).
EXPLAINED_MIN_RELATIVE = 0.002
#: The range the search looks in (factors of the given focal length).
SEARCH_RANGE = (0.95, 1.05)


@dataclass
class FocalTest:
    """Whether a focal length other than the given one makes the stations agree (:func:`focal_test`).

    Attributes:
        factor: the focal length, over the given one, at which the solve needs the least robot noise;
        before, after: that noise (RMS rotation rad, translation m) at the given focal length and at ``factor``.
    """

    factor: float
    before: tuple[float, float]
    after: tuple[float, float]

    @property
    def explains(self) -> bool:
        """Whether ``factor`` takes the noise down to :data:`EXPLAINED_FRACTION` and is
        :data:`EXPLAINED_MIN_RELATIVE` or more from 1."""
        return (_size(self.after) <= EXPLAINED_FRACTION * _size(self.before)
                and abs(self.factor - 1.0) >= EXPLAINED_MIN_RELATIVE)

    def line(self) -> str:
        percent = (1.0 / self.factor - 1.0) * 100
        return (f"the stations agree with the focal length x{self.factor:.4f} (the robot noise they need falls from "
                f"{self.before[0] * 1e3:.2f} mrad, {self.before[1] * 1e3:.2f} mm to {self.after[0] * 1e3:.2f} mrad, "
                f"{self.after[1] * 1e3:.2f} mm RMS): the focal length is about {abs(percent):.1f} % too "
                f"{'long' if percent > 0 else 'short'} (calibrate the camera again, --intrinsics)")

    def to_dict(self) -> dict:
        return {"factor": self.factor, "before": list(self.before), "after": list(self.after),
                "explains": self.explains, "line": self.line()}


def _size(noise) -> float:
    """A robot noise ``(rad, m)`` in units of what a corrected arm repeats to (both parts together)."""
    from hecal.calibration.verdict import CORRECTED_ROBOT_NOISE_LIMIT

    return float(np.hypot(noise[0] / CORRECTED_ROBOT_NOISE_LIMIT[0], noise[1] / CORRECTED_ROBOT_NOISE_LIMIT[1]))


def focal_test(gripper2base, detections, camera: CameraIntrinsics, setup: str, x) -> FocalTest:
    """The focal length (``fx`` and ``fy`` scaled together, within :data:`SEARCH_RANGE`) at which the
    stations' poses, estimated again from their detections' pixels, need the least robot noise in the
    maximum-likelihood solve (starting at ``x`` ``(4, 4)``; ``gripper2base`` ``(N, 4, 4)`` m, the flange
    poses the answer used). A focal length error turns every tilted board's pose (by about the error
    times sin 2 tilt / 2: 4 mrad at 1 %) and stretches its depth; eye-to-hand X and the far side take
    the depth, so the scale check cannot see it, and the robot noise takes the turn. The verdict asks
    this when that noise is more than an arm has and the scale is not off."""
    from scipy.optimize import minimize_scalar

    g = np.asarray(gripper2base, dtype=float)

    def noise_at(factor: float) -> tuple[float, float]:
        c, pose_noise = measured_poses(detections, with_focal_factor(camera, factor))
        noise = refine_ml(g, c, setup, x, camera_covariance=pose_noise.covariance).noise
        return noise.robot_rotation_rad, noise.robot_translation_m

    before = noise_at(1.0)
    found = minimize_scalar(lambda k: _size(noise_at(k)), bounds=SEARCH_RANGE, method="bounded",
                            options={"xatol": 2e-4})
    factor = float(found.x)
    return FocalTest(factor, before, noise_at(factor))
