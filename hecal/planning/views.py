"""What a station looks like from the camera: views (``cam2target``; the flange poses that give them
are :func:`hecal.geometry.motions.flange_poses`), where points fall in the image, and whether the whole
target is in it. Shared by the plan files and the optimiser.

Frames: ``cam2target`` ``(..., 4, 4)`` maps camera points into the target frame; ``hand_eye`` is
``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand) and ``fixed`` is ``target2base`` or
``target2gripper`` (docs/conventions.md). Metres, radians, pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from hecal.geometry.se3 import rotvec_from_matrix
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


def project_camera_points(intrinsics, points_in_cam: np.ndarray) -> np.ndarray:
    """``(..., 2)`` pixels of ``(..., 3)`` points in the camera frame through ``intrinsics`` (a
    ``CameraIntrinsics``): OpenCV's model up to the rational terms k4..k6, vectorised in numpy for
    the optimiser's smooth constraints (thin-prism and tilt terms are ignored; :func:`target_in_view`
    projects with OpenCV itself). Points at or behind the camera plane are clamped to just in front."""
    dist = np.asarray(intrinsics.dist_coeffs, float).ravel()
    d = np.zeros(8)
    d[: min(8, len(dist))] = dist[:8]
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    z = np.maximum(points_in_cam[..., 2], 1e-9)
    x, y = points_in_cam[..., 0] / z, points_in_cam[..., 1] / z
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    k = np.asarray(intrinsics.camera_matrix, float)
    return np.stack([k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]], axis=-1)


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
