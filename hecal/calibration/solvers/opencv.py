"""OpenCV's ``calibrateHandEye`` methods, for comparison (Tsai, Park, Horaud, Andreff, Daniilidis)."""

from __future__ import annotations

import cv2
import numpy as np

from hecal.errors import SolverError
from hecal.geometry.se3 import make_transform

OPENCV_METHODS = {
    "opencv-tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


def solve_opencv(robot_poses, target2cam, method: str):
    """``cv2.calibrateHandEye`` on robot-side poses (its ``gripper2base`` argument; for
    eye-to-hand these are ``base2gripper``) and ``target2cam``, both ``(N, 4, 4)``.

    Returns ``(X, pairs)``; OpenCV uses every station pair internally.
    """
    try:
        rotation, translation = cv2.calibrateHandEye(
            list(robot_poses[:, :3, :3]),
            list(robot_poses[:, :3, 3:4]),
            list(target2cam[:, :3, :3]),
            list(target2cam[:, :3, 3:4]),
            method=OPENCV_METHODS[method],
        )
    except cv2.error as exc:
        reason = str(exc).strip().splitlines()[-1]
        raise SolverError(
            f"OpenCV's {method} failed on these stations ({reason}): use method 'ml', 'tsai' or 'chen'"
        ) from None
    n = len(robot_poses)
    i, j = np.triu_indices(n, k=1)
    return make_transform(rotation, translation.ravel()), np.stack([i, j], axis=1)
