"""What a station looks like from the camera: views (``cam2target``), the flange poses that give them,
and whether the whole target is in the image. Shared by the plan files and the optimiser.

Frames: ``cam2target`` ``(..., 4, 4)`` maps camera points into the target frame; ``hand_eye`` is
``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand) and ``fixed`` is ``target2base`` or
``target2gripper`` (docs/conventions.md). Metres, radians, pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from hecal.geometry.motions import EYE_IN_HAND
from hecal.geometry.se3 import invert, rotvec_from_matrix
from hecal.vision.targets import TargetSpec

#: The devices a plan can be made for.
ARM = "arm"
PAN_TILT = "pan-tilt"
DEVICES = (ARM, PAN_TILT)

#: Points nearer the camera than this (m) count as not in view.
MIN_DEPTH_IN_VIEW_M = 0.05


def view_geometry(cam2target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-target-origin distance (m) and view angle (rad) ``(...,)`` of ``cam2target`` views:
    the angle between the target normal on the camera side (-z) and the line of sight."""
    p = cam2target[..., :3, 3]
    distance = np.linalg.norm(p, axis=-1)
    angle = np.arccos(np.clip(-p[..., 2] / np.maximum(distance, 1e-12), -1.0, 1.0))
    return distance, angle


def flange_poses(cam2target: np.ndarray, hand_eye: np.ndarray, fixed: np.ndarray, setup: str) -> np.ndarray:
    """``gripper2base`` ``(..., 4, 4)`` at which the camera sees the target from ``cam2target``."""
    if setup == EYE_IN_HAND:  # target2base = gripper2base @ cam2gripper @ target2cam
        return fixed @ cam2target @ invert(hand_eye)
    return hand_eye @ invert(cam2target) @ invert(fixed)  # target2base = cam2base @ target2cam


def views_of(gripper2base: np.ndarray, hand_eye: np.ndarray, fixed: np.ndarray, setup: str) -> np.ndarray:
    """The ``cam2target`` ``(..., 4, 4)`` a flange pose gives (the inverse of :func:`flange_poses`)."""
    if setup == EYE_IN_HAND:
        return invert(fixed) @ gripper2base @ hand_eye
    return invert(fixed) @ invert(gripper2base) @ hand_eye


def pattern_corners(target) -> np.ndarray:
    """``(4, 3)`` outer corners of the printed pattern in the target frame (m)."""
    lo, hi = target.pattern_bounds_opencv
    return target.opencv_to_target(
        np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]], dtype=float)
    )


def target_in_view(
    target: TargetSpec, target2cam, camera_matrix, dist_coeffs, image_size, margin_px: float = 20.0
) -> bool:
    """Whether the whole pattern (its four outer corners) projects inside the image with a margin."""
    corners = pattern_corners(target)
    in_cam = corners @ target2cam[:3, :3].T + target2cam[:3, 3]
    if np.any(in_cam[:, 2] <= MIN_DEPTH_IN_VIEW_M):
        return False
    proj, _ = cv2.projectPoints(
        corners,
        rotvec_from_matrix(target2cam[:3, :3]),
        target2cam[:3, 3],
        np.asarray(camera_matrix, float),
        np.asarray(dist_coeffs, float),
    )
    p = proj.reshape(-1, 2)
    w, h = image_size
    return bool(np.all((p >= margin_px) & (p <= [w - 1 - margin_px, h - 1 - margin_px])))
