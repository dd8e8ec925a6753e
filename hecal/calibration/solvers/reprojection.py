"""Hand-eye refinement on pixels: minimise the reprojection error of every target feature.

Pixels are the real measurement: a PnP pose per frame hides how well each feature was seen. Here
the unknowns are X (``cam2gripper`` or ``cam2base``), Y (``target2base`` or ``target2gripper``)
and, optionally, a correction ``delta_i`` of each flange pose ``gripper2base_i``
(``R Exp(omega)``, ``t + v``). Frame ``i`` predicts

    target2cam_i = inv(X) @ inv(M_i) @ Y,    M_i = gripper2base_i (+) delta_i  (or its inverse, eye-to-hand)

and the residuals are the pixel errors of every detected feature, divided by the pixel noise,
plus the corrections divided by the robot noise (their prior), so the robot poses move only as
far as their noise allows. scipy's ``least_squares`` (trust-region reflective) with a sparse
Jacobian pattern: frame ``i``'s pixels depend on X, Y and ``delta_i`` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from hecal.geometry.motions import EYE_IN_HAND
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, rotvec_from_matrix


@dataclass
class PixelRefinement:
    """Result of :func:`refine_on_pixels`.

    Attributes:
        transform: ``(4, 4)`` refined X; ``fixed``: ``(4, 4)`` refined Y.
        rms_px_before / rms_px_after: ``(N,)`` per-frame reprojection RMS (px) of the start and
            of the refined solution (predicted from the robot poses, not per-frame PnP).
        robot_corrections: ``(N, 6)`` flange-pose corrections (rad, m), zeros when disabled.
        pixel_sigma: the pixel noise used (px per axis); covariance: ``(12, 12)`` of
            (X rot, X trans, Y rot, Y trans) local perturbations (rad^2, m^2).
    """

    transform: np.ndarray
    fixed: np.ndarray
    rms_px_before: np.ndarray
    rms_px_after: np.ndarray
    robot_corrections: np.ndarray
    pixel_sigma: float
    covariance: np.ndarray


def _oplus(a2b, delta):
    """``R Exp(delta[:3])``, ``t + delta[3:]`` for one ``(4, 4)`` or a stack ``(N, 4, 4)`` with ``(N, 6)``."""
    return make_transform(a2b[..., :3, :3] @ matrix_from_rotvec(delta[..., :3]), a2b[..., :3, 3] + delta[..., 3:])


def predicted_target2cam(gripper2base, x, y, setup) -> np.ndarray:
    """``(N, 4, 4)`` target2cam predicted from flange poses, X and Y."""
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    return invert(x)[None] @ invert(robot) @ y


def frame_rms(object_points, image_points, target2cam, camera_matrix, dist_coeffs) -> np.ndarray:
    """``(N,)`` reprojection RMS (px) of each frame's features under the given poses."""
    out = []
    for obj, img, pose in zip(object_points, image_points, target2cam):
        proj, _ = cv2.projectPoints(obj, rotvec_from_matrix(pose[:3, :3]), pose[:3, 3], camera_matrix, dist_coeffs)
        out.append(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    return np.asarray(out)


def refine_on_pixels(
    gripper2base, object_points, image_points, camera_matrix, dist_coeffs, setup, x0, y0,
    robot_sigma=(1e-3, 1e-3), pixel_sigma=None, correct_robot=True,
) -> PixelRefinement:
    """Refine X and Y (and the flange poses) on the pixels of every frame.

    Args:
        gripper2base: ``(N, 4, 4)`` measured flange poses (m).
        object_points / image_points: per frame, ``(K_i, 3)`` target-frame points (m) and their
            ``(K_i, 2)`` detected pixels.
        camera_matrix, dist_coeffs: the camera (px, OpenCV model).
        setup: ``"eye-in-hand"`` or ``"eye-to-hand"``; x0, y0: ``(4, 4)`` start (e.g. the ml result).
        robot_sigma: RMS flange rotation (rad) and translation (m) error magnitudes: the prior.
        pixel_sigma: per-axis pixel noise (px); default from the start's residuals.
        correct_robot: estimate the flange-pose corrections (else only X and Y).
    """
    n = len(gripper2base)
    obj = [np.ascontiguousarray(o, dtype=np.float64) for o in object_points]
    img = [np.asarray(i, dtype=np.float64) for i in image_points]
    k = np.asarray(camera_matrix, dtype=float)
    d = np.zeros(0) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=float)
    before = frame_rms(obj, img, predicted_target2cam(gripper2base, x0, y0, setup), k, d)
    if pixel_sigma is None:
        pixel_sigma = max(float(np.median(before)) / np.sqrt(2.0), 0.05)
    prior = np.repeat(np.asarray(robot_sigma, dtype=float) / np.sqrt(3.0), 3)
    n_params = 12 + (6 * n if correct_robot else 0)
    counts = [len(o) for o in obj]
    offsets = np.concatenate([[0], np.cumsum(2 * np.asarray(counts))])

    def unpack(p):
        x, y = _oplus(x0, p[:6]), _oplus(y0, p[6:12])
        deltas = p[12:].reshape(n, 6) if correct_robot else np.zeros((n, 6))
        g = _oplus(gripper2base, deltas) if correct_robot else gripper2base
        return x, y, g, deltas

    def residuals(p):
        x, y, g, deltas = unpack(p)
        poses = predicted_target2cam(g, x, y, setup)
        rvecs = rotvec_from_matrix(poses[:, :3, :3])
        parts = []
        for i in range(n):
            proj, _ = cv2.projectPoints(obj[i], rvecs[i], poses[i, :3, 3], k, d)
            parts.append(((proj.reshape(-1, 2) - img[i]) / pixel_sigma).ravel())
        if correct_robot:
            parts.append((deltas / prior).ravel())
        return np.concatenate(parts)

    sparsity = lil_matrix((int(offsets[-1]) + (6 * n if correct_robot else 0), n_params), dtype=int)
    sparsity[: int(offsets[-1]), :12] = 1
    if correct_robot:
        for i in range(n):
            sparsity[offsets[i]:offsets[i + 1], 12 + 6 * i:18 + 6 * i] = 1
            row = int(offsets[-1]) + 6 * i
            sparsity[row:row + 6, 12 + 6 * i:18 + 6 * i] = 1
    fit = least_squares(residuals, np.zeros(n_params), jac_sparsity=sparsity, method="trf",
                        x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200)
    x, y, g, deltas = unpack(fit.x)
    after = frame_rms(obj, img, predicted_target2cam(g, x, y, setup), k, d)
    jac = fit.jac.toarray() if hasattr(fit.jac, "toarray") else fit.jac
    dof = max(len(fit.fun) - n_params, 1)
    scale = max(2 * fit.cost / dof, 1.0)  # inflate when the pixel noise was underestimated
    covariance = np.linalg.pinv(jac.T @ jac)[:12, :12] * scale
    return PixelRefinement(x, y, before, after, deltas, float(pixel_sigma), covariance)
