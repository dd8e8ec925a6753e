"""Chen's (1991) screw-congruence solution of AX = XB.

By the screw congruence theorem each robot motion ``A`` and its camera motion ``B`` share
``theta`` and ``d``, and ``X`` lays the camera screw axis onto the robot's:
``n_A = R_X n_B`` and ``c_A = R_X c_B + t_X - (n_A . t_X) n_A``. So ``R_X`` is the rotation that
best aligns the camera axis directions with the robot's (a weighted Wahba problem, solved by SVD),
and ``t_X`` follows from ``(I - n_A n_A^T) t_X = c_A - R_X c_B`` by least squares. All station
pairs are used, which includes every composite motion ``A_jk A_ij = A_ik``.
"""

from __future__ import annotations

import numpy as np

from hecal.geometry.motions import relative_motions, station_pairs
from hecal.geometry.screw import screws_from_transforms
from hecal.geometry.se3 import make_transform

#: Screws steeper than this are left out: a half-turn's axis sign is arbitrary under noise.
MAX_SCREW_ANGLE = np.radians(175.0)
#: Screws flatter than this have axes too noisy to align (rad).
MIN_SCREW_ANGLE = np.radians(0.5)


def solve_chen(robot_poses, target2cam, pairs=None):
    """Hand-eye ``X`` ``(4, 4)`` from robot-side poses and ``target2cam`` ``(N, 4, 4)``.

    Returns ``(X, pairs)`` with the station pairs whose screws were used.
    """
    n = len(robot_poses)
    if pairs is None:
        pairs = station_pairs(n, 16)
    a, b = relative_motions(robot_poses, target2cam, pairs)
    sa = screws_from_transforms(a)
    sb = screws_from_transforms(b)
    theta = 0.5 * (sa.theta + sb.theta)
    good = (theta > MIN_SCREW_ANGLE) & (theta < MAX_SCREW_ANGLE)
    if np.count_nonzero(good) < 2:
        good = theta > 1e-9
    # The axis direction's error falls as 1 / sin(theta / 2); weight by its inverse variance.
    weight = np.sin(theta[good] / 2.0) ** 2
    n_a, n_b = sa.n[good], sb.n[good]
    correlation = (weight[:, None] * n_a).T @ n_b
    u, _, vt = np.linalg.svd(correlation)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rotation = u @ fix @ vt
    # The axis point c carries error ~ 1 / (2 sin(theta/2)); scale each equation by its inverse.
    scale = 2.0 * np.sin(theta[good] / 2.0)
    projector = np.eye(3) - n_a[:, :, None] * n_a[:, None, :]
    lhs = (scale[:, None, None] * projector).reshape(-1, 3)
    rhs = (scale[:, None] * (sa.c[good] - sb.c[good] @ rotation.T)).reshape(-1)
    translation, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    return make_transform(rotation, translation), np.asarray(pairs)[good]
