"""Tsai & Lenz (1989) closed-form hand-eye solution, eqs. (12)-(15)."""

from __future__ import annotations

import numpy as np

from hecal.calibration.solvers.pairs import usable_pairs
from hecal.geometry.motions import relative_motions
from hecal.geometry.se3 import (
    make_transform,
    matrix_from_modified_rodrigues,
    modified_rodrigues_from_matrix,
    rotation_angle,
    skew,
)

#: Above this hand-eye rotation angle eq. (13) is badly conditioned (|P'_cg| = tan(theta/2) grows
#: without bound at 180 degrees), so the camera frame is first turned by the rough answer.
REFRAME_ANGLE = np.radians(90.0)


def solve_tsai(robot_poses, target2cam, pairs=None):
    """Hand-eye ``X`` ``(4, 4)`` from robot-side poses and ``target2cam``, both ``(N, 4, 4)``.

    Returns ``(X, pairs)``; ``pairs`` defaults to :func:`~hecal.calibration.solvers.pairs.usable_pairs`.
    """
    if pairs is None:
        pairs = usable_pairs(robot_poses)
    a, b = relative_motions(robot_poses, target2cam, pairs)
    p_g = modified_rodrigues_from_matrix(a[:, :3, :3])
    p_c = modified_rodrigues_from_matrix(b[:, :3, :3])
    rough = _aligning_rotation(p_g, p_c)
    if rotation_angle(rough) > REFRAME_ANGLE:
        # Tsai's 180-degree exception: solve for X' = X Q with Q = R^T, near the identity,
        # from A X' = X' B' where B' = Q^T B Q, whose P_c is Q^T P_c; then X = X' Q^T.
        q = rough.T
        rotation = _rotation(p_g, p_c @ q) @ q.T
    else:
        rotation = _rotation(p_g, p_c)
    translation = _translation(a, b, rotation, p_g)
    return make_transform(rotation, translation), pairs


def _aligning_rotation(p_g: np.ndarray, p_c: np.ndarray) -> np.ndarray:
    """The rotation ``R`` minimising ``sum |P_g - R P_c|^2`` (SVD), valid at any angle.

    Since ``P_g = R_cg P_c`` for every pair, this is a rough ``R_cg`` that does not share eq. (13)'s
    singularity at 180 degrees; it only decides whether to reframe.
    """
    u, _, vt = np.linalg.svd(p_g.T @ p_c)
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


def _rotation(p_g: np.ndarray, p_c: np.ndarray) -> np.ndarray:
    """``R_cg`` from eqs. (12)-(14) by linear least squares over the motion pairs."""
    lhs = skew(p_g + p_c).reshape(-1, 3)  # eq. (12): Skew(P_gij + P_cij) P'_cg = P_cij - P_gij
    rhs = (p_c - p_g).reshape(-1)
    p_prime, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    norm = np.linalg.norm(p_prime)
    if not np.isfinite(norm):
        return np.eye(3)
    p_cg = 2.0 * p_prime / np.sqrt(1.0 + norm**2)  # eq. (14); theta = 2 atan|P'_cg| is eq. (13)
    rotation = matrix_from_modified_rodrigues(p_cg)
    u, _, vt = np.linalg.svd(rotation)
    return u @ vt


def _translation(a: np.ndarray, b: np.ndarray, rotation: np.ndarray, p_g: np.ndarray) -> np.ndarray:
    """``T_cg`` from eq. (15): ``(R_gij - I) T_cg = R_cg T_cij - T_gij``, least squares.

    Each pair's three rows are divided by ``|R_gij - I| = 2 sin(theta_ij / 2) = |P_gij|``: the right
    side's error grows with the distance between the stations, so unscaled rows over-trust the
    widest pairs (3-5 % larger translation error on Tsai & Lenz's ring, benchmarks/accuracy.py).
    """
    scale = 1.0 / np.maximum(np.linalg.norm(p_g, axis=1), 1e-6)
    lhs = (scale[:, None, None] * (a[:, :3, :3] - np.eye(3))).reshape(-1, 3)
    rhs = (scale[:, None] * (b[:, :3, 3] @ rotation.T - a[:, :3, 3])).reshape(-1)
    translation, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    return translation
