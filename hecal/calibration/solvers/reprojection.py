"""Hand-eye refinement on pixels: minimise the reprojection error of every target feature.

Pixels are the real measurement: a PnP pose per frame hides how well each feature was seen. Here
the unknowns are X (``cam2gripper`` or ``cam2base``), Y (``target2base`` or ``target2gripper``)
and, optionally, a correction ``delta_i`` of each flange pose ``gripper2base_i``
(``R Exp(omega)``, ``t + v``). Frame ``i`` predicts

    target2cam_i = inv(X) @ inv(M_i) @ Y,    M_i = gripper2base_i (+) delta_i  (or its inverse, eye-to-hand)

and the residuals are the pixel errors of every detected feature, divided by the pixel noise,
plus the corrections divided by the robot noise (their prior), so the robot poses move only as
far as their noise allows. scipy's ``least_squares`` with an analytic Jacobian, sparse: frame ``i``'s
pixels depend on X, Y and ``delta_i`` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from hecal.geometry.motions import EYE_IN_HAND
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, rotvec_from_matrix, skew


@dataclass
class PixelRefinement:
    """Result of :func:`refine_on_pixels`.

    Attributes:
        transform: ``(4, 4)`` refined X; ``fixed``: ``(4, 4)`` refined Y.
        rms_px_before / rms_px_after: ``(N,)`` per-frame reprojection RMS (px) of the start and
            of the refined solution (predicted from the robot poses, not per-frame PnP).
        robot_corrections: ``(N, 6)`` flange-pose corrections (rad, m), zeros when disabled.
        pixel_sigma: the pixel noise used (px per axis; the RMS over frames of their own); covariance: ``(12, 12)`` of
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


def frame_pixel_noise(object_points, image_points, target2cam, camera_matrix, dist_coeffs) -> tuple[np.ndarray, float]:
    """Per-axis pixel noise (px) of detected features: the residual of each frame's own pose fit,
    ``(N,)`` frame by frame (the pooled figure where a frame has 3 or fewer features), and pooled
    over the frames (nan when none has more).

    ``target2cam`` ``(N, 4, 4)`` are the frames' PnP poses, so the residual holds the detector's
    error alone; the robot's, which a prediction from the flange poses adds, is not in it. Six
    degrees of freedom per frame are taken off (each pose was fitted to its own features). The
    noise of a steep or far view can be four times that of a near, head-on one."""
    counts = np.array([len(obj) for obj in object_points], dtype=float)
    rms = frame_rms(object_points, image_points, target2cam, camera_matrix, dist_coeffs)
    dof = np.maximum(2 * counts - 6, 0)
    pooled = float(np.sqrt(np.sum(counts * rms**2) / np.sum(dof))) if np.sum(dof) > 0 else float("nan")
    own = np.sqrt(counts * rms**2 / np.maximum(dof, 1))
    return np.where(dof > 0, own, pooled), pooled


#: Up to this many Jacobian entries (rows x parameters; 8 bytes each) the refinement runs
#: Levenberg-Marquardt on the dense Jacobian (30 frames of 100 features: 1.2 million, 4 to 6
#: steps); above it, the trust-region solver on the sparse one (more, inexact steps).
DENSE_JACOBIAN_ENTRIES = 5_000_000


def _right_jacobian(phi: np.ndarray) -> np.ndarray:
    """``J_r(phi)`` ``(..., 3, 3)`` of SO(3): ``Exp(phi + d) = Exp(phi) Exp(J_r(phi) d) + O(d^2)``."""
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) - a * k + b * (k @ k)


class _Features:
    """Every frame's features stacked: ``obj`` ``(F, 3)`` target points (m), ``img`` ``(F, 2)`` px,
    ``frame`` ``(F,)`` the index of the frame each came from."""

    def __init__(self, object_points, image_points):
        self.obj = np.concatenate([np.asarray(o, dtype=np.float64).reshape(-1, 3) for o in object_points])
        self.img = np.concatenate([np.asarray(i, dtype=np.float64).reshape(-1, 2) for i in image_points])
        counts = [len(np.asarray(o).reshape(-1, 3)) for o in object_points]
        self.frame = np.repeat(np.arange(len(counts)), counts)


def _chain(features: _Features, gripper2base, x, y, setup):
    """The target points carried to the camera, with the intermediate frames the Jacobian needs.

    Returns ``q`` ``(F, 3)`` in Y's destination frame (base eye-in-hand, gripper eye-to-hand),
    ``r`` ``(F, 3)`` in X's destination frame (gripper, base) and ``p`` ``(F, 3)`` in the camera:
    ``p = inv(X) @ inv(M_i) @ Y @ P``.
    """
    q = features.obj @ y[:3, :3].T + y[:3, 3]
    r_g, t_g = gripper2base[features.frame, :3, :3], gripper2base[features.frame, :3, 3]
    if setup == EYE_IN_HAND:  # inv(M_i) = base2gripper
        r = np.einsum("fji,fj->fi", r_g, q - t_g)
    else:  # inv(M_i) = gripper2base
        r = np.einsum("fij,fj->fi", r_g, q) + t_g
    p = (r - x[:3, 3]) @ x[:3, :3]
    return q, r, p


def _project(p, camera_matrix, dist_coeffs, jacobian: bool = False):
    """Pixels ``(F, 2)`` of camera-frame points ``p`` ``(F, 3)``; with ``jacobian``, also
    ``d pixel / d p`` ``(F, 2, 3)`` (``projectPoints`` at the identity pose: its tvec columns)."""
    zero = np.zeros(3)
    pixels, jac = cv2.projectPoints(p, zero, zero, camera_matrix, dist_coeffs)
    if not jacobian:
        return pixels.reshape(-1, 2)
    return pixels.reshape(-1, 2), jac[:, 3:6].reshape(-1, 2, 3)


def _pixel_jacobian(features, gripper2base, x, y, setup, params, d_pixel_d_p, correct_robot) -> np.ndarray:
    """``(F, 2, 18)`` (``(F, 2, 12)`` without robot corrections) d pixel / d parameters, analytic.

    Local perturbations on the right (docs/conventions.md) and their parameters ``R0 Exp(a)``
    meet through ``J_r(a)``. Through the chain ``p = R_x^T (r - t_x)``, ``r = inv(M_i)(q)``,
    ``q = R_y P + t_y``: ``dp/dw_x = [p]x``, ``dp/dt_x = -R_x^T``; ``dq/dw_y = -R_y [P]x``,
    ``dq/dt_y = I``; eye-in-hand ``r = R_g^T (q - t_g)``: ``dr/dw_g = [r]x``, ``dr/dt_g = -R_g^T``;
    eye-to-hand ``r = R_g q + t_g``: ``dr/dw_g = -R_g [q]x``, ``dr/dt_g = I``.
    """
    q, r, p = _chain(features, gripper2base, x, y, setup)
    n_f = len(p)
    r_x_t = x[:3, :3].T
    r_g = gripper2base[features.frame, :3, :3]
    dr_dq = np.swapaxes(r_g, 1, 2) if setup == EYE_IN_HAND else r_g
    dp_dq = r_x_t @ dr_dq  # (F, 3, 3)
    blocks = [skew(p) @ _right_jacobian(params[:3]), np.broadcast_to(-r_x_t, (n_f, 3, 3)),
              dp_dq @ (-y[:3, :3] @ skew(features.obj)) @ _right_jacobian(params[6:9]), dp_dq]
    if correct_robot:
        deltas = params[12:].reshape(-1, 6)[features.frame]
        if setup == EYE_IN_HAND:
            dr_dw, dr_dt = skew(r), -np.swapaxes(r_g, 1, 2)
        else:
            dr_dw, dr_dt = -r_g @ skew(q), np.broadcast_to(np.eye(3), (n_f, 3, 3))
        blocks += [r_x_t @ dr_dw @ _right_jacobian(deltas[:, :3]), r_x_t @ dr_dt]
    return d_pixel_d_p @ np.concatenate(blocks, axis=2)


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
        pixel_sigma: per-axis pixel noise (px), one for all frames or ``(N,)`` one per frame; default
            from the start's residuals, which hold the robot's error as well (an overestimate where
            it dominates): give :func:`frame_pixel_noise` of the frames' own poses where they are known.
        correct_robot: estimate the flange-pose corrections (else only X and Y).

    The Jacobian is analytic (:func:`_pixel_jacobian`) and sparse: frame ``i``'s pixels depend on
    X, Y and ``delta_i`` only, so it has ``2 F x 18`` entries for ``F`` features, and each
    evaluation projects every feature once. See :data:`DENSE_JACOBIAN_ENTRIES` for the solver.
    """
    n = len(gripper2base)
    gripper2base = np.asarray(gripper2base, dtype=float)
    object_points = [np.ascontiguousarray(o, dtype=np.float64) for o in object_points]
    image_points = [np.asarray(i, dtype=np.float64) for i in image_points]
    features = _Features(object_points, image_points)
    k = np.asarray(camera_matrix, dtype=float)
    d = np.zeros(0) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=float)
    before = frame_rms(object_points, image_points, predicted_target2cam(gripper2base, x0, y0, setup), k, d)
    if pixel_sigma is None:
        pixel_sigma = max(float(np.median(before)) / np.sqrt(2.0), 0.05)
    frame_sigma = np.broadcast_to(np.asarray(pixel_sigma, dtype=float), (n,))
    feature_sigma = frame_sigma[features.frame][:, None]  # (F, 1) px
    prior = np.repeat(np.asarray(robot_sigma, dtype=float) / np.sqrt(3.0), 3)
    n_params = 12 + (6 * n if correct_robot else 0)
    n_pixels = 2 * len(features.obj)

    def unpack(p):
        x, y = _oplus(x0, p[:6]), _oplus(y0, p[6:12])
        deltas = p[12:].reshape(n, 6) if correct_robot else np.zeros((n, 6))
        g = _oplus(gripper2base, deltas) if correct_robot else gripper2base
        return x, y, g, deltas

    def residuals(p):
        x, y, g, deltas = unpack(p)
        pixels = _project(_chain(features, g, x, y, setup)[2], k, d)
        out = ((pixels - features.img) / feature_sigma).ravel()
        return np.concatenate([out, (deltas / prior).ravel()]) if correct_robot else out

    # Sparsity: each pixel row has X and Y's 12 columns, then its frame's 6; a prior row one column.
    width = 18 if correct_robot else 12
    columns = np.broadcast_to(np.arange(width), (len(features.obj), 2, width)).copy()
    if correct_robot:
        columns[:, :, 12:] += 6 * features.frame[:, None, None]
    rows = np.broadcast_to(np.arange(n_pixels).reshape(-1, 2, 1), columns.shape)
    prior_rows = n_pixels + np.arange(6 * n) if correct_robot else np.zeros(0, int)
    shape = (n_pixels + len(prior_rows), n_params)
    prior_values = np.tile(1.0 / prior, n) if correct_robot else np.zeros(0)

    def jacobian(p):
        x, y, g, _ = unpack(p)
        _, d_pixel_d_p = _project(_chain(features, g, x, y, setup)[2], k, d, jacobian=True)
        values = _pixel_jacobian(features, g, x, y, setup, p, d_pixel_d_p, correct_robot) / feature_sigma[..., None]
        return csr_matrix((np.concatenate([values.ravel(), prior_values]),
                           (np.concatenate([rows.ravel(), prior_rows]),
                            np.concatenate([columns.ravel(), 12 + np.arange(len(prior_rows))]))), shape=shape)

    if shape[0] * shape[1] <= DENSE_JACOBIAN_ENTRIES:  # Levenberg-Marquardt: converges in a few steps
        fit = least_squares(residuals, np.zeros(n_params), jac=lambda p: jacobian(p).toarray(), method="lm",
                            x_scale="jac", xtol=1e-10, ftol=1e-8, gtol=1e-10, max_nfev=200)
    else:  # too large to hold dense: trust-region steps on the sparse Jacobian (LSMR)
        fit = least_squares(residuals, np.zeros(n_params), jac=jacobian, method="trf",
                            x_scale="jac", xtol=1e-10, ftol=1e-8, gtol=1e-10, max_nfev=200)
    x, y, g, deltas = unpack(fit.x)
    after = frame_rms(object_points, image_points, predicted_target2cam(g, x, y, setup), k, d)
    jac = fit.jac
    information = (jac.T @ jac).toarray() if hasattr(jac, "toarray") else jac.T @ jac
    dof = max(len(fit.fun) - n_params, 1)
    scale = max(2 * fit.cost / dof, 1.0)  # inflate when the pixel noise was underestimated
    # Jacobi-scaled (unit diagonal): the SVD of the raw matrix, whose entries span ~12 orders of
    # magnitude (px per rad against px per m, and the priors), took 1 s at 192 parameters
    d = 1.0 / np.sqrt(np.maximum(np.diag(information), 1e-300))
    covariance = (d[:, None] * np.linalg.pinv(d[:, None] * information * d[None, :], hermitian=True)
                  * d[None, :])[:12, :12] * scale
    return PixelRefinement(x, y, before, after, deltas, float(np.sqrt(np.mean(frame_sigma**2))), covariance)
