"""Which noise model the default ``ml`` solve weights by: measured where it can be, else chosen by
held-out prediction.

The loop residuals of a station set fix the total rotation and translation noise well, but not how
it splits between the robot and the camera: robot and camera translation noise enter the loop
alike, and the rotation split is only weakly visible (on real robot-limited data the estimate put
0.011 mrad on a 640x480 camera). The split decides the weights, and so the answer.

* **Image data**: each station's target-pose covariance is measured from its corners' residuals
  (:class:`PoseNoise`, from :func:`hecal.vision.pose.estimate_pose`); only the robot's noise is
  estimated from the loops.
* **Candidates**: the robot's share of the rotation variance, one of :data:`SHARES` (the robot's
  error mostly in rotation, or mostly in translation with the rotation noise on the camera), beside
  the model the residuals give alone (image data: the measured camera; pose pairs: the estimated
  split). The translation split is no candidate: isotropic robot and camera translation noise
  enter the loop with the same covariance (``I`` and ``R_M R_X``), so no data tell them apart and
  the weights do not depend on it (it is kept half and half). Each candidate is solved on all
  stations (:func:`hecal.calibration.solvers.ml.refine_ml` with its ``split``) and scored by
  leave-one-out prediction of the camera pose at every station, and the best is used. The
  held-out solves are one Gauss-Newton step from the full solve with the station's rows removed
  (exact for a linear model; the loop is nearly linear at the noise level), so the whole choice
  costs about one ``ml`` solve per candidate.
* **Score**: with :class:`PoseNoise`, the RMS reprojection error (px) of each station's features
  under its held-out prediction, to second order from the PnP information ``J^T J`` (the PnP pose
  minimises the reprojection error, so the error there adds to the PnP's own RMS); for pose pairs,
  ``sqrt(mean(|e_rot|^2 + |e_trans|^2 / reach^2))`` (mrad), ``e`` the held-out loop discrepancy
  (the camera-pose error; see :mod:`hecal.calibration.uncertainty`) and ``reach`` the median
  camera-target distance: the target centre's displacement over its distance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hecal.calibration.solvers.ml import (
    MLSolution,
    loop_discrepancy,
    noise_jacobians,
    parameter_jacobian,
    refine_ml,
    weighting,
)
from hecal.errors import BadInputError, HecalError

#: The robot's share of the rotation variance in the candidates.
SHARES = (0.01, 0.1, 0.5, 0.9, 0.99)
#: The robot's share of the translation variance (no data identify it, see the module docstring).
TRANSLATION_SHARE = 0.5
#: Fewest stations for a choice by leave-one-out (fewer: the residuals' own model is used).
MIN_STATIONS = 8
#: Another candidate replaces the residuals' own model only when it predicts this much better.
MIN_GAIN = 0.02
#: The statement for pose pairs with no measured camera noise.
SPLIT_NOT_IDENTIFIED = (
    "the robot/camera noise split cannot be identified from pose pairs alone (the loop residuals give the "
    "total rotation and translation noise, not whose it is): the split shown is {how}, not measured; a "
    "solve from the images themselves (hecal solve with --images, or a session folder) measures the camera's "
    "noise from each frame"
)
#: The statement when the measured camera noise lost to a chosen split (image data).
SPLIT_CHOSEN_OVER_MEASURED = (
    "the camera's noise measured from its pose covariances predicted the held-out stations worse than a split "
    "chosen by held-out prediction, so the split shown is chosen, not measured"
)


@dataclass
class PoseNoise:
    """Measured noise of each station's ``target2cam`` (from its PnP), ``N`` stations.

    Attributes:
        covariance: ``(N, 6, 6)`` rotation ``R Exp(omega)`` (rad^2) then translation (m^2).
        information: ``(N, 6, 6)`` ``J^T J / K``: the mean squared reprojection change (px^2) per
            feature of a pose perturbation, ``d^T information d``.
        rms_px: ``(N,)`` the PnP pose's own reprojection RMS (px).
    """

    covariance: np.ndarray
    information: np.ndarray
    rms_px: np.ndarray

    def __len__(self) -> int:
        return len(self.rms_px)

    def subset(self, indices) -> PoseNoise:
        idx = np.asarray(indices, dtype=int)
        return PoseNoise(self.covariance[idx], self.information[idx], self.rms_px[idx])

    @classmethod
    def from_poses(cls, poses) -> PoseNoise:
        """From :class:`hecal.vision.pose.PoseEstimate` s: ``covariance = s^2 (J^T J)^-1`` with
        ``s^2 = K rms^2 / (2K - 6)``, so ``J^T J / K = rms^2 / (2K - 6) covariance^-1``."""
        covariance = np.stack([np.asarray(p.covariance, dtype=float) for p in poses])
        if not np.all(np.isfinite(covariance)):
            raise BadInputError("a station's pose has no finite covariance: its view is degenerate")
        rms = np.array([float(p.rms_px) for p in poses])
        scale = rms**2 / np.maximum(2 * np.array([p.points for p in poses]) - 6, 1)
        return cls(covariance, scale[:, None, None] * np.linalg.pinv(covariance), rms)

    @classmethod
    def from_detections(cls, detections, camera) -> PoseNoise:
        """PnP of each :class:`hecal.vision.detect.Detection` with the intrinsics ``camera`` (scaled to its frame)."""
        from hecal.vision.pose import estimate_poses

        return cls.from_poses(estimate_poses(detections, camera))


def measured_poses(detections, camera) -> tuple[np.ndarray, PoseNoise]:
    """``(target2cam (N, 4, 4) m, PoseNoise)``: the PnP pose of each detection under ``camera`` (a
    :class:`~hecal.vision.intrinsics.CameraIntrinsics`, scaled to each frame) and its measured noise."""
    from hecal.vision.pose import estimate_poses

    estimates = estimate_poses(detections, camera)
    return np.stack([estimate.target2cam for estimate in estimates]), PoseNoise.from_poses(estimates)


@dataclass
class NoiseChoice:
    """Which noise model the ``ml`` solve used, and why (:func:`choose_noise`).

    Attributes:
        chosen: the candidate's name; reason: one sentence for people.
        metric: ``"reprojection px"`` or ``"camera pose mrad"`` (see the module docstring).
        scores: candidate name -> leave-one-out score (lower is better).
        noise: candidate name -> its noise model (dict of the four sigmas).
        measured: the camera's noise was measured (image data); else the split is not identified.
    """

    chosen: str
    reason: str
    metric: str
    scores: dict
    noise: dict
    measured: bool
    failed: dict = field(default_factory=dict)

    @property
    def own(self) -> str:
        """The name of the model the residuals give alone (the first candidate)."""
        return candidates(self.measured)[0][0]

    def to_dict(self) -> dict:
        return {
            "chosen": self.chosen,
            "reason": self.reason,
            "by": f"leave-one-out prediction, {self.metric}",
            "camera_noise_measured": self.measured,
            "candidates": [{"name": name, "score": float(score), "noise": self.noise[name]}
                           for name, score in self.scores.items()],
            **({"failed": dict(self.failed)} if self.failed else {}),
        }


def split_name(share: float) -> str:
    """``"robot 1 % of the rotation noise"`` for the robot's share of the rotation variance."""
    return f"robot {share * 100:.0f} % of the rotation noise"


def candidates(measured: bool) -> list:
    """``(name, split)``: the residuals' own model first (``split`` None), then one per share of :data:`SHARES`."""
    first = "camera measured, robot estimated" if measured else "estimated split"
    return [(first, None)] + [(split_name(r), (r, TRANSLATION_SHARE)) for r in SHARES]


def held_out_discrepancies(gripper2base, target2cam, setup, solution: MLSolution, camera_covariance=None):
    """``(N, 6)`` loop discrepancy at each station of the solve without it (one Gauss-Newton step).

    With whitened rows ``A_k = W_k J_k``, ``r_k = W_k e_k`` and ``H = sum A^T A``, ``g = sum A^T r``,
    dropping station ``k`` moves the parameters by ``-(H - A_k^T A_k)^-1 (g - A_k^T r_k)``, and its
    discrepancy becomes ``e_k + J_k delta_k``.
    """
    x, y = solution.transform, solution.fixed
    j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
    whitener = weighting(j_r, j_c, solution.noise.per_axis_variances(), camera_covariance)
    e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
    j = parameter_jacobian(gripper2base, target2cam, x, y, setup)
    a = whitener @ j
    r = np.einsum("nij,nj->ni", whitener, e)
    h_k = np.einsum("nki,nkj->nij", a, a)
    g_k = np.einsum("nki,nk->ni", a, r)
    delta = -np.linalg.solve(h_k.sum(axis=0)[None] - h_k, (g_k.sum(axis=0)[None] - g_k)[..., None])[..., 0]
    return e + np.einsum("nij,nj->ni", j, delta), j_c


def score(gripper2base, target2cam, setup, solution: MLSolution, pose_noise: PoseNoise | None = None,
          camera_covariance=None) -> float:
    """Leave-one-out score of a solve (module docstring): px with ``pose_noise``, else mrad.

    ``camera_covariance`` ``(N, 6, 6)`` if the solve weighted by it (the measured model), else None:
    the held-out solves keep the solve's own weights.
    """
    e, j_c = held_out_discrepancies(gripper2base, target2cam, setup, solution, camera_covariance)
    if pose_noise is not None:
        xi = np.linalg.solve(j_c, e[..., None])[..., 0]  # the camera-pose error of each prediction
        squared = pose_noise.rms_px**2 + np.einsum("ni,nij,nj->n", xi, pose_noise.information, xi)
        return float(np.sqrt(np.mean(squared)))
    reach = max(float(np.median(np.linalg.norm(target2cam[:, :3, 3], axis=1))), 1e-3)
    return float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1) + np.sum(e[:, 3:] ** 2, axis=1) / reach**2)) * 1e3)


def solve_candidate(gripper2base, target2cam, setup, start, split, pose_noise: PoseNoise | None = None,
                    max_rounds: int | None = None) -> MLSolution:
    """The ``ml`` solve under one candidate of :func:`candidates`: ``split`` None the residuals' own
    model (with ``pose_noise`` the measured camera's covariance as the camera's weights), else the
    robot's share of the rotation and translation variance. ``start`` a closed-form X."""
    rounds = {} if max_rounds is None else {"max_rounds": max_rounds}
    if split is None:
        return refine_ml(gripper2base, target2cam, setup, start,
                         camera_covariance=None if pose_noise is None else pose_noise.covariance, **rounds)
    return refine_ml(gripper2base, target2cam, setup, start, split=split, **rounds)


def choose_noise(gripper2base, target2cam, setup, start, pose_noise: PoseNoise | None = None
                 ) -> tuple[MLSolution, NoiseChoice]:
    """The ``ml`` solve under the candidate noise model that predicts held-out stations best.

    ``gripper2base``, ``target2cam`` ``(N, 4, 4)``; ``start`` a closed-form X; ``pose_noise`` the
    stations' measured pose noise (image data) or None (pose pairs). Returns the chosen solve and
    the :class:`NoiseChoice` that says why.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    measured = pose_noise is not None
    covariance = pose_noise.covariance if measured else None
    solutions, scores, noise, failed = {}, {}, {}, {}
    for name, split in candidates(measured):
        try:
            # a split candidate spreads the camera's share as sigmas: the measured covariance is not used
            weights = covariance if split is None else None
            # from the own model's answer, one round of estimating the two totals is enough
            solution = solve_candidate(g, c, setup, start, split, pose_noise, None if split is None else 1)
            if split is None:
                start = solution.transform
            value = score(g, c, setup, solution, pose_noise, weights)
        except (HecalError, np.linalg.LinAlgError, ValueError) as exc:
            failed[name] = str(exc)
            continue
        if not np.isfinite(value):
            failed[name] = "no finite held-out score"
            continue
        solutions[name], scores[name], noise[name] = solution, value, solution.noise.to_dict()
    if not solutions:
        raise BadInputError("no noise model could be solved on these stations: " + "; ".join(failed.values()))
    own = candidates(measured)[0][0]
    best = min(scores, key=scores.get)
    if own in scores and scores[best] > (1 - MIN_GAIN) * scores[own]:
        best = own
    metric = "reprojection px" if measured else "camera pose mrad"
    unit = "px" if measured else "mrad"
    if best == own:
        reason = (f"the {own} model predicts the held-out stations best or within {MIN_GAIN:.1%} of the best "
                  f"({scores[best]:.4g} {unit}, leave-one-out)")
    else:
        reason = (f"{best} predicts the held-out stations best: {scores[best]:.4g} {unit} against "
                  f"{scores[own]:.4g} {unit} for the {own} model (leave-one-out)" if own in scores else
                  f"{best} predicts the held-out stations best: {scores[best]:.4g} {unit} (leave-one-out)")
    return solutions[best], NoiseChoice(best, reason, metric, scores, noise, measured, failed)


def noise_summary(noise: dict | None, choice: dict | None) -> list[str]:
    """Lines for people from a result's ``noise`` and ``noise_choice`` entries (``to_dict`` forms)."""
    if not noise:
        return []
    kind = ("camera measured, robot estimated" if noise.get("camera_measured") else
            "estimated" if noise.get("estimated") else "given")
    lines = [f"noise ({kind}, RMS): robot {noise['robot_rotation_rad'] * 1e3:.3f} mrad, "
             f"{noise['robot_translation_m'] * 1e3:.3f} mm; camera {noise['camera_rotation_rad'] * 1e3:.3f} mrad, "
             f"{noise['camera_translation_m'] * 1e3:.3f} mm"]
    if noise.get("after_arm_error"):
        from hecal.calibration.arm_error import LEAST_ROBOT_NOISE

        floor = [noise["robot_rotation_rad"] <= LEAST_ROBOT_NOISE[0] * (1 + 1e-9),
                 noise["robot_translation_m"] <= LEAST_ROBOT_NOISE[1] * (1 + 1e-9)]
        held = ("; " + " and ".join(part for part, at in zip(("its rotation", "its translation"), floor) if at)
                + " held at the least an arm repeats to" if any(floor) else "")
        lines[0] += f" (the robot's after the arm error's correction{held})"
    if choice and "chosen" in choice:
        before = " of the solve before the arm error's correction" if noise.get("after_arm_error") else ""
        lines.append(f"noise model{before}: {choice['chosen']}, by {choice['by']}: {choice['reason']}")
    if noise.get("split"):
        lines.append(f"noise split: {noise['split']}")
    return lines
