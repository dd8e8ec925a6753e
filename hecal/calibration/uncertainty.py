"""How sure is a hand-eye result, and how far off should it be at a station it never saw?

Three figures, all first order in the noise and all in the local perturbation of
:mod:`hecal.calibration.solvers.ml` (``R Exp(omega)``: ``omega`` about the axes of X's own frame, the camera;
``t + v``: ``v`` along the axes of X's parent frame, gripper or base):

* the covariance of X from the refinement (``CalibrationResult.covariance``), reported as 1 sigma
  per axis in mrad and mm (:func:`result_uncertainty`);
* a bootstrap over stations as a check on it (:func:`bootstrap_covariance`): the stations are
  drawn with replacement, the maximum-likelihood solve is repeated from the full-sample answer,
  and the spread of the answers is the covariance. It needs no noise model and no linearisation,
  but it sees only the scatter the recorded stations show;
* the predicted verification error (:func:`predict_holdout`): the error of the camera pose
  predicted at a held-out station, which Tsai & Lenz (1989, Sec. IV-B) measure. Their Sec. III
  (the RMS forms eqs. 28a, 28c, 29, 31, 32) predicts the error of X itself from the noise and the
  geometry; the prediction here comes from hecal's own noise model and also carries the robot's
  error at the held-out station, which Sec. IV-B notes is part of the measured error. Calibrating on stations ``S``
  gives X and Y with the covariance of :func:`hecal.calibration.solvers.ml.cramer_rao_bound` (its Fisher
  information, evaluated at the estimate); the held-out station ``k``'s camera pose predicted from
  its robot pose, ``target2cam_k = inv(X) inv(M_k) Y``, then differs from the measured one by the
  loop discrepancy ``e_k`` of :mod:`hecal.calibration.solvers.ml` (the rotation angle of the difference is
  ``|e_rot|`` and the translation distance ``|e_trans|`` exactly, as ``e`` and the camera-frame
  difference are the same vector in two rotated frames), and to first order

      Cov(e_k) = J_p,k Cov(X, Y) J_p,k^T + J_r,k S_r J_r,k^T + J_c,k S_c J_c,k^T,

  the X/Y uncertainty plus the held-out station's own robot and camera noise. The predicted RMS
  errors are ``sqrt(trace)`` of its rotation and translation blocks.

The noise model is the one given (``sigma``) or, without one, the one the ``ml`` solve estimates
from the training stations' residuals. A measured verification error far above the prediction
(:data:`FAR_ABOVE_RATIO`) is what Tsai & Lenz's Sec. III-A point 4 calls a sign that something in
the setup is wrong (:func:`far_above_warning`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hecal.calibration.options import BOOTSTRAP_RESAMPLES
from hecal.calibration.solvers.ml import (
    cramer_rao_bound,
    noise_jacobians,
    parameter_jacobian,
    refine_ml,
    solve_fixed_noise,
    station_covariances,
)
from hecal.errors import HecalError
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import rotvec_from_matrix

#: A measured RMS verification error more than this many times the predicted one gets a warning.
#: Under the noise model the ratio of RMS to prediction is ``sqrt(chi2(3 m) / (3 m))`` for ``m``
#: held-out stations: above 3 with probability below 5e-6 even for one station.
FAR_ABOVE_RATIO = 3.0
#: Bootstrap draws with fewer distinct stations than this are drawn again (they cannot determine X).
MIN_DISTINCT_STATIONS = 4
#: The bootstrap's 1 sigma more than this many times the covariance's gets a warning ...
BOOTSTRAP_RATIO = 2.0
#: ... from this many stations on (fewer make the bootstrap itself too rough).
BOOTSTRAP_MIN_STATIONS = 10


def axis_std(covariance) -> tuple[np.ndarray, np.ndarray]:
    """1 sigma per axis ``(3,)`` rotation (mrad) and ``(3,)`` translation (mm) of a ``(6, 6)`` covariance."""
    std = np.sqrt(np.clip(np.diag(np.asarray(covariance, dtype=float))[:6], 0.0, None))
    return std[:3] * 1e3, std[3:6] * 1e3


def local_difference(a2b, reference) -> np.ndarray:
    """``(..., 6)``: ``(log(R_ref^T R), t - t_ref)`` (rad, m), the perturbation taking ``reference`` to ``a2b``."""
    a2b = np.asarray(a2b, dtype=float)
    reference = np.asarray(reference, dtype=float)
    rotation = rotvec_from_matrix(np.swapaxes(reference[..., :3, :3], -1, -2) @ a2b[..., :3, :3])
    return np.concatenate([rotation, a2b[..., :3, 3] - reference[..., :3, 3]], axis=-1)


@dataclass
class Bootstrap:
    """A bootstrap over stations (:func:`bootstrap_covariance`).

    Attributes:
        covariance: ``(6, 6)`` covariance of X (rotation rad^2, then translation m^2, local
            perturbation about the full-sample X).
        resamples: resamples solved; discarded: draws that could not be solved (or had fewer than
            :data:`MIN_DISTINCT_STATIONS` distinct stations); seed: the generator's seed.
    """

    covariance: np.ndarray
    resamples: int
    discarded: int
    seed: int

    @property
    def std_rotation_mrad(self) -> np.ndarray:
        return axis_std(self.covariance)[0]

    @property
    def std_translation_mm(self) -> np.ndarray:
        return axis_std(self.covariance)[1]

    def to_dict(self) -> dict:
        return {
            "std_rotation_mrad": self.std_rotation_mrad.tolist(),
            "std_translation_mm": self.std_translation_mm.tolist(),
            "resamples": self.resamples,
            "discarded": self.discarded,
            "seed": self.seed,
        }


def bootstrap_covariance(gripper2base, target2cam, setup: str, transform, sigma: NoiseModel | None = None,
                         resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> Bootstrap:
    """Covariance of X by resampling the stations with replacement.

    Args:
        gripper2base, target2cam: ``(N, 4, 4)`` the stations the result was solved on (m).
        setup: ``"eye-in-hand"`` or ``"eye-to-hand"``.
        transform: ``(4, 4)`` the full-sample X: every resample's ``ml`` solve starts from it, and
            the spread is measured about it.
        sigma: the noise model for the ``ml`` solve (None: estimated in every resample).
        resamples: how many resamples to solve; seed: the seed of numpy's default generator, so the
            same call gives the same numbers.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    x = np.asarray(transform, dtype=float)
    n = len(g)
    rng = np.random.default_rng(seed)
    deltas, discarded = [], 0
    attempts = 0
    while len(deltas) < resamples and attempts < 3 * resamples + 10:
        attempts += 1
        draw = rng.integers(0, n, size=n)
        if len(np.unique(draw)) < MIN_DISTINCT_STATIONS:
            discarded += 1
            continue
        try:
            transform = refine_ml(g[draw], c[draw], setup, x, sigma).transform if sigma is None else \
                solve_fixed_noise(g[draw], c[draw], setup, x, sigma)
        except (HecalError, np.linalg.LinAlgError, ValueError):
            discarded += 1
            continue
        deltas.append(local_difference(transform, x))
    if len(deltas) < 2:
        covariance = np.full((6, 6), np.nan)
    else:
        covariance = np.cov(np.asarray(deltas).T)
    return Bootstrap(covariance, len(deltas), discarded, int(seed))


def xy_covariance(gripper2base, target2cam, x, y, setup: str, noise: NoiseModel) -> np.ndarray:
    """``(12, 12)`` covariance of ``(X rot, X trans, Y rot, Y trans)`` solved on these stations.

    The Cramer-Rao bound of :func:`hecal.calibration.solvers.ml.cramer_rao_bound` evaluated at the estimate
    (the ``ml`` solve attains it to first order).
    """
    return cramer_rao_bound(np.asarray(gripper2base, dtype=float), np.asarray(target2cam, dtype=float),
                            np.asarray(x, dtype=float), np.asarray(y, dtype=float), setup, noise)


def discrepancy_covariance(gripper2base, target2cam, x, y, setup: str, noise: NoiseModel,
                           covariance_xy=None, camera_covariance=None) -> np.ndarray:
    """``(N, 6, 6)`` first-order covariance of the loop discrepancy ``e`` at held-out stations.

    ``gripper2base``, ``target2cam`` ``(N, 4, 4)`` are the held-out stations; ``x``, ``y`` the
    answer solved without them and ``covariance_xy`` its ``(12, 12)`` covariance (None: X and Y
    taken as exact, leaving the stations' own noise); ``camera_covariance`` ``(N, 6, 6)``, the
    stations' measured pose covariances, replaces the noise model's camera part.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    j_r, j_c = noise_jacobians(g, c, x, y, setup)
    sigma = station_covariances(j_r, j_c, noise.per_axis_variances(), camera_covariance)
    if covariance_xy is not None:
        j_p = parameter_jacobian(g, c, x, y, setup)
        sigma = sigma + j_p @ np.asarray(covariance_xy, dtype=float) @ np.swapaxes(j_p, 1, 2)
    return sigma


@dataclass
class HoldoutPrediction:
    """The predicted verification error at held-out stations (:func:`predict_holdout`).

    Attributes:
        rotation_rad / translation_m: ``(M,)`` predicted RMS error of each held-out station's
            predicted camera pose: rotation angle (rad) and translation distance (m).
        from_xy_rotation_rad / from_xy_translation_m: ``(M,)`` the part due to the X/Y uncertainty
            alone (the rest is the held-out station's own noise).
        noise: the noise model used; noise_estimated: it came from the training stations.
    """

    rotation_rad: np.ndarray
    translation_m: np.ndarray
    from_xy_rotation_rad: np.ndarray
    from_xy_translation_m: np.ndarray
    noise: NoiseModel
    noise_estimated: bool

    @property
    def rms_rotation_rad(self) -> float:
        return float(np.sqrt(np.mean(self.rotation_rad**2)))

    @property
    def rms_translation_m(self) -> float:
        return float(np.sqrt(np.mean(self.translation_m**2)))


def _rms_of_blocks(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rot = np.sqrt(np.clip(np.trace(cov[:, :3, :3], axis1=1, axis2=2), 0.0, None))
    trans = np.sqrt(np.clip(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2), 0.0, None))
    return rot, trans


def predict_holdout(train_gripper2base, train_target2cam, test_gripper2base, test_target2cam, x, y, setup: str,
                    noise: NoiseModel, noise_estimated: bool = False) -> HoldoutPrediction:
    """Predicted RMS errors of the camera poses predicted at held-out stations (module docstring).

    Args:
        train_gripper2base, train_target2cam: ``(N, 4, 4)`` the stations X and Y were solved on.
        test_gripper2base, test_target2cam: ``(M, 4, 4)`` the held-out stations.
        x, y: ``(4, 4)`` the answer solved on the training stations (X and the far side Y).
        noise: the noise model (given, or estimated on the training stations).
    """
    cov_xy = xy_covariance(train_gripper2base, train_target2cam, x, y, setup, noise)
    g = np.asarray(test_gripper2base, dtype=float)
    c = np.asarray(test_target2cam, dtype=float)
    total = discrepancy_covariance(g, c, x, y, setup, noise, cov_xy)
    j_p = parameter_jacobian(g, c, x, y, setup)
    from_xy = j_p @ cov_xy @ np.swapaxes(j_p, 1, 2)
    rot, trans = _rms_of_blocks(total)
    rot_xy, trans_xy = _rms_of_blocks(from_xy)
    return HoldoutPrediction(rot, trans, rot_xy, trans_xy, noise, noise_estimated)


def far_above_warning(measured_rotation_mrad: float, measured_translation_mm: float, predicted_rotation_mrad: float,
                      predicted_translation_mm: float, what: str = "held-out stations",
                      ratio: float = FAR_ABOVE_RATIO) -> str | None:
    """A warning when a measured RMS verification error is more than ``ratio`` times the prediction.

    Returns None when both are within it.
    """
    over = []
    if measured_rotation_mrad > ratio * predicted_rotation_mrad:
        over.append(f"rotation {measured_rotation_mrad:.3g} mrad RMS, "
                    f"{measured_rotation_mrad / max(predicted_rotation_mrad, 1e-300):.1f}x the predicted "
                    f"{predicted_rotation_mrad:.3g} mrad")
    if measured_translation_mm > ratio * predicted_translation_mm:
        over.append(f"translation {measured_translation_mm:.3g} mm RMS, "
                    f"{measured_translation_mm / max(predicted_translation_mm, 1e-300):.1f}x the predicted "
                    f"{predicted_translation_mm:.3g} mm")
    if not over:
        return None
    return (
        f"the camera poses predicted at the {what} are far worse than the noise model predicts ("
        + "; ".join(over)
        + "): something in the setup is wrong (Tsai & Lenz 1989, Sec. III-A): the target or camera moved or "
        "flexed between stations, robot poses read before the arm settled or in another frame (a TCP "
        "instead of the flange), wrong intrinsics, or a noise model (--sigma) that is too optimistic"
    )


@dataclass
class Uncertainty:
    """1 sigma per axis of a hand-eye result (:func:`result_uncertainty`).

    Attributes:
        frames: what X is (``cam2gripper`` / ``cam2base``); parent: the frame its translation
            axes are in (``gripper`` / ``base``).
        std_rotation_mrad / std_translation_mm: ``(3,)`` from the refinement's covariance
            (rotation about the camera axes, translation along the parent's axes), or None.
        source: which refinement gave the covariance (the result's method).
        bootstrap: the :class:`Bootstrap` check, or None.
        reference_std_rotation_mrad / reference_std_translation_mm: ``(3,)`` the covariance of the
            pose-based ``ml`` solve that the bootstrap repeats, when the result is another one
            (refined on pixels, or a closed form); else None (the result's own is the reference).
        warnings: the bootstrap spreads far more than the covariance says.
    """

    frames: str
    parent: str
    std_rotation_mrad: np.ndarray | None
    std_translation_mm: np.ndarray | None
    source: str
    bootstrap: Bootstrap | None = None
    reference_std_rotation_mrad: np.ndarray | None = None
    reference_std_translation_mm: np.ndarray | None = None
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {
            "frames": self.frames,
            "rotation_axes": "camera",
            "translation_axes": self.parent,
            "source": self.source,
            "std_rotation_mrad": None if self.std_rotation_mrad is None else self.std_rotation_mrad.tolist(),
            "std_translation_mm": None if self.std_translation_mm is None else self.std_translation_mm.tolist(),
        }
        if self.bootstrap is not None:
            out["bootstrap"] = self.bootstrap.to_dict()
        if self.reference_std_rotation_mrad is not None:
            out["pose_ml"] = {"std_rotation_mrad": self.reference_std_rotation_mrad.tolist(),
                              "std_translation_mm": self.reference_std_translation_mm.tolist()}
        out["warnings"] = list(self.warnings)
        return out


def result_uncertainty(result, gripper2base, target2cam, bootstrap: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                       sigma: NoiseModel | None = None) -> Uncertainty:
    """The uncertainty of ``result`` (a :class:`hecal.calibration.pipeline.CalibrationResult`).

    ``gripper2base``, ``target2cam`` ``(N, 4, 4)`` are the stations ``result`` was solved on (its
    ``stations_used``), which the bootstrap resamples. ``bootstrap`` resamples (0: none), drawn
    from numpy's default generator seeded with ``seed``; ``sigma`` as for the ``ml`` solve. The
    bootstrap repeats the pose-based ``ml`` solve even when ``result`` was refined on pixels; where
    the result used an arm-error fit weighted by measured covariances, on the flange poses that fit
    corrected (the poses its noise model describes; on the reported ones the kinematic error it
    removed would spread the resamples as noise the model says is not there).
    """
    rot = trans = None
    if result.covariance is not None:
        rot, trans = axis_std(result.covariance)
    parent = result.frames.split("2", 1)[1]
    source = f"{result.method} covariance" if rot is not None else f"{result.method} (gives no covariance)"
    out = Uncertainty(result.frames, parent, rot, trans, source)
    if bootstrap <= 0:
        return out
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    arm = getattr(result, "arm_error", None)
    if arm is not None and arm.used and arm.noise is not None and len(arm.gripper2base) == len(g):
        g = np.asarray(arm.gripper2base, dtype=float)
    # the resamples are solved with the noise model fixed (given, or the result's estimate): the
    # weights change only the efficiency of each solve, not what the spread measures, and it is
    # three times faster than estimating the noise again in every resample
    weights = sigma if sigma is not None else result.noise
    out.bootstrap = bootstrap_covariance(g, c, result.setup, result.transform, weights, bootstrap, seed)
    reference_rot, reference_trans = rot, trans
    if result.method != "ml" or rot is None:
        reference = refine_ml(g, c, result.setup, result.transform, sigma).covariance[:6, :6]
        reference_rot, reference_trans = axis_std(reference)
        out.reference_std_rotation_mrad, out.reference_std_translation_mm = reference_rot, reference_trans
    boot_rot = float(np.linalg.norm(out.bootstrap.std_rotation_mrad))
    boot_trans = float(np.linalg.norm(out.bootstrap.std_translation_mm))
    ref_rot, ref_trans = float(np.linalg.norm(reference_rot)), float(np.linalg.norm(reference_trans))
    if len(g) >= BOOTSTRAP_MIN_STATIONS and (boot_rot > BOOTSTRAP_RATIO * ref_rot
                                            or boot_trans > BOOTSTRAP_RATIO * ref_trans):
        out.warnings.append(
            f"the bootstrap over stations spreads {boot_rot:.3g} mrad / {boot_trans:.3g} mm (1 sigma, all axes), "
            f"more than {BOOTSTRAP_RATIO:g}x the {ref_rot:.3g} mrad / {ref_trans:.3g} mm the noise model gives: "
            "some stations are much noisier than the others (or do not fit), so trust the bootstrap's figure"
        )
    return out
