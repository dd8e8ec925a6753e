"""From a detection to ``target2cam``, with an honest measure of how good it is.

:func:`estimate_pose` solves the perspective-n-point problem for a planar target with IPPE
(``cv2.solvePnPGeneric``, which returns both planar solutions), refines the better one with
Levenberg-Marquardt (``cv2.solvePnPRefineLM``) and reports per frame:

* ``points`` and ``coverage`` (fraction of the image inside the features' convex hull);
* ``rms_px``: the reprojection RMS of the refined pose;
* ``ambiguity``: the reprojection RMS of IPPE's *other* solution over that of the chosen one. A
  planar target seen nearly head-on, or small and far, has two poses that explain the pixels
  almost equally well (the "flip"); a ratio near 1 means the pose may be the wrong one;
* ``covariance``: ``(6, 6)`` of ``target2cam`` (rotation as ``R Exp(omega)``, rad^2; translation
  m^2) from the Jacobian of the projection, scaled by the residual variance.

:func:`check_quality` rejects a pose below :class:`QualityThresholds` with the reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from hecal.errors import BadInputError
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, rotation_distance, skew
from hecal.vision.detect import Detection

_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-12)
#: Two refined solutions closer than this (rad) are one pose.
SAME_POSE_RAD = 1e-3


@dataclass(frozen=True)
class QualityThresholds:
    """Limits a usable frame must meet (px, fraction, ratio)."""

    min_points: int = 6
    min_spread: float = 0.05
    max_rms_px: float = 2.0
    min_ambiguity: float = 2.0
    min_coverage: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class PoseEstimate:
    """``target2cam`` of one frame and its quality.

    Attributes:
        target2cam: ``(4, 4)`` target frame -> camera frame (m).
        rms_px: reprojection RMS of the refined pose (px).
        ambiguity: RMS of IPPE's other planar solution / RMS of the chosen one (>= 1; inf when
            the other solution is not physical).
        alternative: ``(4, 4)`` the other planar solution, for disambiguation by the caller.
        covariance: ``(6, 6)`` of ``target2cam``: rotation ``R Exp(omega)`` (rad^2), translation (m^2).
        points: features used; coverage: image fraction covered (0..1).
        spread: the features' smaller principal extent over the larger one on the target (0 for
            collinear features, 1 for a round spread): a pose from a strip of features is unreliable.
        residuals_px: ``(K, 2)`` reprojection residuals (px).
    """

    target2cam: np.ndarray
    rms_px: float
    ambiguity: float
    alternative: np.ndarray | None
    covariance: np.ndarray
    points: int
    coverage: float
    residuals_px: np.ndarray
    spread: float = 1.0

    @property
    def std_rotation_rad(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance)[:3], 0, None))

    @property
    def std_translation_m(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance)[3:], 0, None))

    def quality_dict(self) -> dict:
        """JSON-ready quality figures (units in the names)."""
        return {
            "points": int(self.points),
            "coverage": float(self.coverage),
            "spread": float(self.spread),
            "rms_px": float(self.rms_px),
            "ambiguity": float(self.ambiguity) if np.isfinite(self.ambiguity) else None,
            "std_rotation_rad": self.std_rotation_rad.tolist(),
            "std_translation_m": self.std_translation_m.tolist(),
        }


def check_camera(camera_matrix, dist_coeffs) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(3, 3)`` camera matrix (px) and distortion vector in OpenCV's order."""
    k = np.asarray(camera_matrix, dtype=float)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise BadInputError("camera matrix must be a finite 3x3 matrix with positive focal lengths (px)")
    d = np.zeros(0) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=float).ravel()
    if len(d) not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
        raise BadInputError(f"distortion has {len(d)} coefficients: OpenCV takes 4, 5, 8, 12 or 14")
    return k, d


def _rms(obj, img, rvec, tvec, k, d) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def estimate_pose(detection: Detection, camera_matrix, dist_coeffs) -> PoseEstimate:
    """``target2cam`` of a detection by IPPE + LM, with its quality (see the module docstring)."""
    k, d = check_camera(camera_matrix, dist_coeffs)
    obj = np.ascontiguousarray(detection.object_points, dtype=np.float64)
    img = np.ascontiguousarray(detection.image_points, dtype=np.float64)
    if len(obj) < 4:
        raise BadInputError(f"{len(obj)} points: a pose needs at least 4")
    try:
        count, rvecs, tvecs, errors = cv2.solvePnPGeneric(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error as exc:
        raise BadInputError(f"solvePnP failed on these points ({str(exc).strip().splitlines()[-1]})") from None
    if count == 0:
        raise BadInputError("solvePnP found no pose for these points (are they collinear?)")
    candidates = []
    for rvec, tvec in zip(rvecs, tvecs):
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvec.copy(), tvec.copy(), criteria=_LM_CRITERIA)
        in_front = float(tvec.ravel()[2]) > 0
        candidates.append((_rms(obj, img, rvec, tvec, k, d) if in_front else np.inf, rvec, tvec))
    candidates = [c for c in candidates if np.isfinite(c[0]) and np.all(np.isfinite(np.vstack([c[1], c[2]])))]
    if not candidates:
        raise BadInputError("no finite pose in front of the camera fits these points: a partial or edge-on view")
    candidates.sort(key=lambda c: c[0])
    best_rms, rvec, tvec = candidates[0]
    ambiguity, alternative = np.inf, None
    if len(candidates) > 1 and np.isfinite(candidates[1][0]):
        other = make_transform(matrix_from_rotvec(candidates[1][1].ravel()), candidates[1][2].ravel())
        chosen = matrix_from_rotvec(rvec.ravel())
        # When LM takes IPPE's second solution to the first, the flip is no separate minimum.
        if rotation_distance(chosen, other[:3, :3]) > SAME_POSE_RAD:
            ambiguity = candidates[1][0] / max(best_rms, 1e-9)
            alternative = other
    proj, jac = cv2.projectPoints(obj, rvec, tvec, k, d)
    residuals = proj.reshape(-1, 2) - img
    target2cam = make_transform(matrix_from_rotvec(rvec.ravel()), tvec.ravel())
    covariance = _pose_covariance(jac[:, :6], residuals, rvec.ravel(), target2cam)
    return PoseEstimate(
        target2cam=target2cam, rms_px=best_rms, ambiguity=float(ambiguity), alternative=alternative,
        covariance=covariance, points=len(obj), coverage=detection.coverage, residuals_px=residuals,
        spread=_spread(obj),
    )


def estimate_poses(detections, camera) -> list[PoseEstimate]:
    """:func:`estimate_pose` of each detection under ``camera`` (a
    :class:`~hecal.vision.intrinsics.CameraIntrinsics`, scaled to each frame's size)."""
    from hecal.vision.frames import camera_for

    estimates = []
    for detection in detections:
        cam = camera_for(camera, detection.image_size)
        estimates.append(estimate_pose(detection, cam.camera_matrix, cam.dist_coeffs))
    return estimates


def _spread(object_points) -> float:
    """Smaller over larger principal extent of the features on the target plane (0..1)."""
    centred = object_points[:, :2] - object_points[:, :2].mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    return float(singular[-1] / singular[0]) if singular[0] > 0 else 0.0


def _pose_covariance(jac_rt, residuals, rvec, target2cam) -> np.ndarray:
    """``(6, 6)`` covariance of (omega, t) from the projection Jacobian w.r.t. (rvec, tvec).

    Gauss-Newton: ``cov(rvec, tvec) = s^2 (J^T J)^-1`` with ``s^2 = RSS / (2K - 6)``; ``rvec`` is
    mapped to the local rotation ``omega`` (``R Exp(omega)``) by the right Jacobian of SO(3).
    """
    dof = max(residuals.size - 6, 1)
    s2 = float(np.sum(residuals**2)) / dof
    normal = jac_rt.T @ jac_rt
    if not (np.all(np.isfinite(normal)) and np.isfinite(s2)):
        return np.full((6, 6), np.inf)  # a degenerate view: no finite uncertainty (quality rejects it)
    try:
        cov = s2 * np.linalg.pinv(normal)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    theta = np.linalg.norm(rvec)
    if theta > 1e-9:
        a = skew(rvec)
        right = (np.eye(3) - (1 - np.cos(theta)) / theta**2 * a
                 + (theta - np.sin(theta)) / theta**3 * (a @ a))
    else:
        right = np.eye(3)
    to_local = np.eye(6)
    to_local[:3, :3] = right
    return to_local @ cov @ to_local.T


def check_quality(pose: PoseEstimate, thresholds: QualityThresholds = QualityThresholds()) -> str | None:
    """The reason a pose is not good enough, or None when it passes ``thresholds``."""
    if not (np.all(np.isfinite(pose.target2cam)) and np.isfinite(pose.rms_px)):
        return "pose estimation failed (no finite pose): a partial or edge-on view"
    if not np.all(np.isfinite(pose.covariance)):
        return "degenerate view: the pose has no finite uncertainty (the features are nearly collinear)"
    if pose.points < thresholds.min_points:
        return f"only {pose.points} features (at least {thresholds.min_points} needed)"
    if pose.spread < thresholds.min_spread:
        return (f"the features seen lie nearly on a line (spread {pose.spread:.3f}, at least "
                f"{thresholds.min_spread:g}): bring more of the target into view")
    if pose.rms_px > thresholds.max_rms_px:
        return (f"reprojection RMS {pose.rms_px:.2f} px above {thresholds.max_rms_px:g} px: "
                "blur, a wrong target spec or wrong intrinsics")
    if pose.ambiguity < thresholds.min_ambiguity:
        return (f"ambiguous planar pose (the flipped solution fits {pose.ambiguity:.2f}x as badly, "
                f"below {thresholds.min_ambiguity:g}): tilt the target 15-40 deg to the camera")
    if pose.coverage < thresholds.min_coverage:
        return f"the target covers {pose.coverage:.1%} of the image (at least {thresholds.min_coverage:.0%})"
    return None
