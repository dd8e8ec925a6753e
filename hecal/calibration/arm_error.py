"""The arm's own kinematic error, estimated jointly with X and the far-side transform.

A UR arm reports its flange at the *nominal* forward kinematics of its encoder joints ``q`` (6,)
rad; the flange really is at the kinematics of ``q + dq`` with slightly different DH lengths and
twists. With the joints recorded at every station, the loop of each station (conventions.md,
``M_i X C_i = Y`` with ``M_i`` the robot side of ``flange2base(q_i; p)``) is solved for X, Y and
the kinematic parameters ``p`` together, by :func:`scipy.optimize.least_squares`:

* parameters: six joint zero offsets ``dq``, the link lengths ``a2, a3, d1..d6`` (m) and the
  twists ``alpha1..alpha6`` (rad), each a deviation from the nominal table; joints 2, 3 and 4 are
  parallel, so only ``d2 + d3 + d4`` moves the flange and it is solved as ``d4`` (d2, d3 stay
  nominal: holding their sum's share at zero would push its error into a2, a3 and X);
* residuals: each station's loop error ``Y^-1 M_i X C_i`` as a rotation vector (rad) and a
  translation (m), divided by the RMS loop spread of the hand-eye answer without the arm error
  (rotation and translation each; then solved again weighted by the first answer's spread), plus
  a prior row ``p_k / prior_k`` per parameter (a factory calibration leaves errors of about
  :data:`PRIOR_LENGTH_M` and :data:`PRIOR_ANGLE_RAD`);
* with the camera's measured pose covariances (image data), the loop errors are then weighted as
  the maximum-likelihood solve weights them (:mod:`hecal.calibration.solvers.ml`): station ``i``'s
  discrepancy whitened by ``Sigma_i = J_r S_r J_r^T + J_c C_i J_c^T``, ``C_i`` its measured pose
  covariance and ``S_r`` the robot's noise left once the arm error is corrected (estimated by
  :func:`~hecal.calibration.solvers.ml.refine_ml` on the corrected flange poses), in
  :data:`ML_ROUNDS` rounds. An isotropic weight lets the noisy views (steep, far: along the view
  axis a pose is several times less certain than across it) pull X: in the dry-run world at 24
  stations 0.036 mm of translation error against 0.021 mm weighted by the covariances;
* identifiability, as kinematic calibration tools report it: the covariance from the Jacobian at
  the answer, ``(J^T J)^-1`` scaled by the residual variance, each parameter's std, its largest
  correlation with another unknown, and whether the stations shrink its std below
  :data:`IDENTIFIABLE_RATIO` of its prior. A parameter the stations cannot see (joint 1's zero
  about the base axis is a turn of Y eye-in-hand; d6 and joint 6's zero move X) is not
  identifiable; the solve is redone with those held at their nominal value.

:func:`cross_validated_gain` decides whether the arm error helps: k-fold held-out prediction of the
camera pose at stations not solved on, with and without it.

Frames and shapes: ``gripper2base`` (N, 4, 4) m, ``target2cam`` (N, 4, 4) m, ``joints_rad`` (N, 6).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from hecal.calibration.options import ARM_ERROR_MODES
from hecal.calibration.solvers.ml import (
    loop_discrepancy,
    noise_jacobians,
    parameter_jacobian,
    refine_ml,
    station_covariances,
    weighting,
)
from hecal.errors import BadInputError
from hecal.geometry.dh import dh_chain
from hecal.geometry.motions import robot_side
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert, matrix_from_rotvec, perturbed, rotvec_from_matrix

#: Parameter deviations a UR's factory calibration leaves behind, the prior's scale (m, rad).
PRIOR_LENGTH_M = 1e-3
PRIOR_ANGLE_RAD = 1e-3
#: A parameter is identifiable when the stations bring its std below this fraction of its prior.
IDENTIFIABLE_RATIO = 0.5
#: The least robot noise (RMS rotation rad, translation m) the joint solve weights and predicts with
#: once the arm's kinematic error is corrected. Translation: a UR e-Series arm's pose repeatability
#: (0.03 mm). Rotation: 0.025 mrad (a UR states none; 0.03 mm over its 0.1-0.2 m wrist is at most
#: 0.15-0.3 mrad). A few stations split their loops' scatter between the camera and the robot
#: poorly, and a fold of 7 often puts none of it on the robot (0.0001 mrad, 0.0000 mm); eye-to-hand
#: the robot's noise hides under the camera's at any count (the board turns with the flange on a
#: short lever arm). Weighted so, the kinematic parameters and X look better known than they are:
#: a held-out station is predicted 4-7x too tightly, and on 8 stations eye-to-hand X's x 1-sigma
#: read 0.052 mm where 20 noise draws of the same cell scattered it by 0.094 mm (0.079 mm with this
#: floor). The translation floor sets X's translation sigma there; at 0.05 mrad the rotation floor
#: made X's rotation sigma too wide (197 of 200 consistent cells inside the 95 % region).
LEAST_ROBOT_NOISE = (2.5e-5, 3e-5)
#: Fewest stations for the estimate, and the folds of the cross-validation.
MIN_STATIONS = 6
FOLDS = 4
#: Below this many stations the arm error's cross-validation leaves one station out at a time.
LEAVE_ONE_OUT_BELOW = 10
#: ``auto`` needs this many used stations: each fold then trains on MIN_STATIONS or more.
AUTO_MIN_STATIONS = 8
#: ``auto`` uses the arm error when its held-out prediction is this much better (ratio) or more.
AUTO_GAIN = 1.05
#: Rounds of the weighted solve with measured camera covariances (robot noise, then X, Y and p).
ML_ROUNDS = 2

PARAMETER_NAMES = ([f"joint{k + 1}_offset" for k in range(6)] + ["a2", "a3"]
                   + [f"d{k + 1}" for k in range(6)] + [f"alpha{k + 1}" for k in range(6)])
_A_INDEX = (1, 2)  # the UR's non-zero link lengths a2, a3 (the others stay zero)
_IS_LENGTH = np.array([False] * 6 + [True] * 8 + [False] * 6)
#: Unknowns before the kinematic parameters: X (6) and Y (6).
_K = 12
#: The parameters the solve starts from (PARAMETER_NAMES order); the unidentifiable ones are then dropped.
#: Joints 2, 3 and 4 are parallel, so only d2 + d3 + d4 moves the flange: it is solved as d4.
CANDIDATES = np.array([name not in ("d2", "d3") for name in PARAMETER_NAMES])


@dataclass
class ArmParameter:
    """One kinematic parameter: its estimated deviation from nominal (m or rad), its std, its
    largest correlation with another unknown (named), and whether the stations identify it."""

    name: str
    estimate: float
    std: float
    max_correlation: float
    correlated_with: str
    identifiable: bool
    unit: str

    def to_dict(self) -> dict:
        return {"name": self.name, "estimate": self.estimate, "std": self.std, "unit": self.unit,
                "max_correlation": self.max_correlation, "correlated_with": self.correlated_with,
                "identifiable": self.identifiable}


@dataclass
class ArmErrorFit:
    """The joint solve: X (``transform``), the far-side ``fixed``, the kinematic parameters
    ``deviations`` (20,) in :data:`PARAMETER_NAMES` order (zero where not identifiable), the
    per-parameter report, the corrected flange poses ``gripper2base`` (N, 4, 4) and the loop
    residual RMS ``(rad, m)`` before and after. Weighted by measured camera covariances, also
    ``noise`` (the robot's left after the correction, the camera's summarised), ``covariance``
    ``(12, 12)`` of (X rot, X trans, Y rot, Y trans) with the parameters' uncertainty in it, and
    ``parameter_covariance`` ``(12, 12)``, the part of it that uncertainty adds (what a solve on the
    corrected flange poses, which holds the parameters fixed, leaves out of its own covariance)."""

    transform: np.ndarray
    fixed: np.ndarray
    deviations: np.ndarray
    parameters: list[ArmParameter]
    gripper2base: np.ndarray
    residual_before: tuple[float, float]
    residual_after: tuple[float, float]
    notes: list[str] = field(default_factory=list)
    used: bool = False
    noise: NoiseModel | None = None
    covariance: np.ndarray | None = None
    parameter_covariance: np.ndarray | None = None
    #: ``(12 + P, 12 + P)`` the covariance of X, Y and the ``free`` parameters (indices into
    #: :data:`PARAMETER_NAMES`) together, when weighted by measured camera covariances: every candidate
    #: parameter, those the stations do not identify (left at nominal in the answer) held by their prior,
    #: so that a station the fit did not see is predicted with what they may still do there.
    full_covariance: np.ndarray | None = None
    free: np.ndarray | None = None
    #: The whitened residual's variance per degree of freedom (at least 1), which scales the covariances.
    variance_factor: float = 1.0
    #: The held-out prediction of every station by the folds of the cross-validated choice
    #: (:class:`HeldOut`), when ``auto`` made it.
    held_out: HeldOut | None = None

    @property
    def joint_offsets_rad(self) -> np.ndarray:
        return self.deviations[:6].copy()

    def to_dict(self) -> dict:
        return {"used": self.used, "joint_offsets_rad": self.joint_offsets_rad.tolist(), "notes": list(self.notes),
                "parameters": [p.to_dict() for p in self.parameters],
                "residual_before": {"rotation_rad": self.residual_before[0], "translation_m": self.residual_before[1]},
                "residual_after": {"rotation_rad": self.residual_after[0], "translation_m": self.residual_after[1]},
                **({} if self.noise is None else {"robot_noise_after": {
                    "rotation_rad": self.noise.robot_rotation_rad, "translation_m": self.noise.robot_translation_m}})}


def report_lines(fit: dict) -> list[str]:
    """The identifiability report of an :meth:`ArmErrorFit.to_dict`, one line per parameter (mm, mrad)."""
    lines = [f"{'parameter':<15}{'estimate':>13}{'std':>8}  {'max corr.':>9} {'with':<16}identifiable"]
    for p in fit["parameters"]:
        unit = "mm" if p["unit"] == "m" else "mrad"
        lines.append(f"{p['name']:<15}{p['estimate'] * 1e3:>8.3f} {unit:<4}{p['std'] * 1e3:>8.3f}  "
                     f"{p['max_correlation']:>9.2f} {p['correlated_with']:<16}{'yes' if p['identifiable'] else 'no'}")
    return lines


def flange_poses(kinematics, joints_rad, deviations) -> np.ndarray:
    """``flange2base`` ``(..., 4, 4)`` of joints ``joints_rad`` ``(..., 6)`` through the DH table of
    ``kinematics`` (an object with nominal ``a``, ``d``, ``alpha`` (6,), e.g.
    :class:`hecal.cell.ur_kinematics.URKinematics`) changed by ``deviations`` ``(..., 20)``
    (:data:`PARAMETER_NAMES` order), the two broadcast together: ``(N, 6)`` joints and ``(20,)``
    give N poses, ``(P, 1, 20)`` give P tables at each of them."""
    dev = np.asarray(deviations, dtype=float)
    a = np.broadcast_to(np.asarray(kinematics.a, dtype=float), dev.shape[:-1] + (6,)).copy()
    a[..., list(_A_INDEX)] += dev[..., 6:8]
    d = np.asarray(kinematics.d, dtype=float) + dev[..., 8:14]
    alpha = np.asarray(kinematics.alpha, dtype=float) + dev[..., 14:20]
    return dh_chain(np.asarray(joints_rad, dtype=float) + dev[..., :6], d, a, alpha)


#: The forward-difference step of the joint fit's Jacobian, relative (scipy's default, sqrt of machine epsilon).
_FD_STEP = float(np.sqrt(np.finfo(float).eps))


def _perturbed_stack(a2b: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    """``(P, 4, 4)``: ``a2b`` moved by each of ``deltas`` ``(P, 6)`` as :func:`~hecal.geometry.se3.perturbed`."""
    out = np.broadcast_to(np.asarray(a2b, dtype=float), (len(deltas), 4, 4)).copy()
    out[:, :3, :3] = out[:, :3, :3] @ matrix_from_rotvec(deltas[:, :3])
    out[:, :3, 3] += deltas[:, 3:]
    return out


def _loop_errors(robot, x, c, y) -> np.ndarray:
    """``(N, 6)``: rotation vector (rad) and translation (m) of ``Y^-1 M_i X C_i``."""
    loops = invert(y)[None] @ robot @ x[None] @ c
    return np.concatenate([rotvec_from_matrix(loops[:, :3, :3]), loops[:, :3, 3]], axis=1)


def _rms(errors) -> tuple[float, float]:
    return (float(np.sqrt(np.mean(np.sum(errors[:, :3] ** 2, axis=1)))),
            float(np.sqrt(np.mean(np.sum(errors[:, 3:] ** 2, axis=1)))))


def _check(gripper2base, target2cam, joints_rad) -> np.ndarray:
    if joints_rad is None or any(q is None for q in joints_rad):
        raise BadInputError("the arm error needs the joints of every station (joints_rad in the session's "
                            "records); record them with a driver that reads joints, or solve without --arm-error")
    joints = np.asarray(joints_rad, dtype=float)
    if joints.shape != (len(gripper2base), 6) or len(target2cam) != len(gripper2base):
        raise BadInputError(f"joints_rad has shape {joints.shape}: the arm error needs six joints for each of the "
                            f"{len(gripper2base)} stations")
    if len(joints) < MIN_STATIONS:
        raise BadInputError(f"{len(joints)} stations: estimating the arm's error needs at least {MIN_STATIONS}; "
                            "take more stations or solve without --arm-error")
    return joints


def estimate_arm_error(target2cam, joints_rad, kinematics, setup: str, x0, y0, gripper2base=None,
                       camera_covariance=None) -> ArmErrorFit:
    """X, Y and the arm's kinematic parameters solved together (see the module docstring).

    Args:
        target2cam: ``(N, 4, 4)`` camera measurements (m).
        joints_rad: ``(N, 6)`` the encoder joints at each station (rad).
        kinematics: the arm's nominal DH table (``a``, ``d``, ``alpha``).
        setup: ``eye-in-hand`` or ``eye-to-hand``.
        x0, y0: ``(4, 4)`` the hand-eye answer without the arm error and its far-side transform.
        gripper2base: ``(N, 4, 4)`` the reported flange poses, only to check the joints match them.
        camera_covariance: ``(N, 6, 6)`` the measured covariance of each ``target2cam`` (rad^2, m^2,
            local perturbation), or None: the loop errors are then weighted isotropically.
    """
    c = np.asarray(target2cam, dtype=float)
    joints = _check(c if gripper2base is None else gripper2base, c, joints_rad)
    nominal = flange_poses(kinematics, joints, np.zeros(20))
    if gripper2base is not None and np.abs(nominal[:, :3, 3] - np.asarray(gripper2base)[:, :3, 3]).max() > 1e-3:
        raise BadInputError("the recorded joints do not give the recorded flange poses through the arm model's "
                            "nominal kinematics (over 1 mm apart): wrong --arm-model, or a TCP left in the poses")
    before = _loop_errors(robot_side(nominal, setup), x0, c, y0)
    scale = np.repeat(np.maximum(np.array(_rms(before)) / np.sqrt(3), [1e-7, 1e-7]), 3)
    prior = np.where(_IS_LENGTH, PRIOR_LENGTH_M, PRIOR_ANGLE_RAD)

    def unpack(free, v):
        dev = np.zeros(20)
        dev[free] = v[_K:]
        return perturbed(x0, v[:6]), perturbed(y0, v[6:12]), dev

    def problem(free, scale, whitener=None):
        """The residuals of one parameter vector (X, Y, the ``free`` deviations) and their Jacobian."""

        def residuals_of(values):
            """Residuals ``(P, 6 N + F)`` of parameter vectors ``(P, K + F)``, all in one pass."""
            dev = np.zeros((len(values), 20))
            dev[:, free] = values[:, _K:]
            xs, ys = _perturbed_stack(x0, values[:, :6]), _perturbed_stack(y0, values[:, 6:12])
            flange = flange_poses(kinematics, joints, dev[:, None, :])  # (P, N, 4, 4)
            if whitener is None:
                loops = invert(ys)[:, None] @ robot_side(flange, setup) @ xs[:, None] @ c[None]
                errors = np.concatenate([rotvec_from_matrix(loops[..., :3, :3]), loops[..., :3, 3]], axis=-1) / scale
            else:
                errors = np.einsum("nij,pnj->pni", whitener,
                                   loop_discrepancy(flange, c[None], xs[:, None], ys[:, None], setup))
            return np.concatenate([errors.reshape(len(values), -1), values[:, _K:] / prior[free]], axis=1)

        def jacobian(v):
            # forward differences, every column from one batched pass (scipy's would call residuals per column)
            steps = _FD_STEP * np.maximum(1.0, np.abs(v))
            shifted = residuals_of(np.vstack([v, v + np.diag(steps)]))
            return ((shifted[1:] - shifted[0]) / steps[:, None]).T

        return (lambda v: residuals_of(v[None])[0]), jacobian

    def solve(free, scale, start=None, whitener=None):
        residuals, jacobian = problem(free, scale, whitener)
        start = np.zeros(_K + len(free)) if start is None else start
        return least_squares(residuals, start, jac=jacobian, x_scale=np.concatenate(
            [np.repeat(scale[[0, 3]], 3), np.repeat(scale[[0, 3]], 3), prior[free]]), method="lm")

    def reweighted(free):
        """Solve, then again with each side weighted by its own residual RMS at the first answer;
        with measured camera covariances, then :data:`ML_ROUNDS` rounds weighted as the ML solve
        weights (see the module docstring). Returns the fit and the noise model of the last round."""
        fit = solve(free, scale)
        loops = fit.fun[:6 * len(c)].reshape(-1, 6) * scale
        side_scale = np.repeat(np.maximum(np.array(_rms(loops)) / np.sqrt(3), [1e-7, 1e-7]), 3)
        fit = solve(free, side_scale)
        noise = whitener = None
        for _ in range(ML_ROUNDS if camera_covariance is not None else 0):
            x, y, dev = unpack(free, fit.x)
            flange = flange_poses(kinematics, joints, dev)
            noise = with_least_robot_noise(refine_ml(flange, c, setup, x, camera_covariance=camera_covariance,
                                                     fitted_parameters=_effective_parameters(fit, 6 * len(c))).noise)
            j_r, j_c = noise_jacobians(flange, c, x, y, setup)
            whitener = weighting(j_r, j_c, noise.per_axis_variances(), camera_covariance)
            fit = solve(free, side_scale, fit.x, whitener)
        return fit, noise, (side_scale, whitener)

    if camera_covariance is not None:
        camera_covariance = np.asarray(camera_covariance, dtype=float)
        if camera_covariance.shape != (len(c), 6, 6) or not np.all(np.isfinite(camera_covariance)):
            raise BadInputError(f"camera_covariance must be {len(c)} finite 6x6 covariances, one a station")
    candidates = free = np.flatnonzero(CANDIDATES)
    fit, noise, weights = reweighted(free)
    std, corr, _ = _covariance(fit)
    identifiable = np.zeros(20, dtype=bool)
    identifiable[free] = std[_K:] < IDENTIFIABLE_RATIO * prior[free]
    report_std = prior.copy()
    report_std[free] = std[_K:]
    columns = np.concatenate([np.arange(_K), _K + free])
    report_corr = np.zeros((20, _K + 20))  # parameter against X, Y and every parameter
    report_corr[np.ix_(free, columns)] = corr[_K:]
    reduced = len(np.flatnonzero(identifiable)) != len(free)
    if reduced:
        free = np.flatnonzero(identifiable)
        fit, noise, weights = reweighted(free)
    deviations = np.zeros(20)
    deviations[free] = fit.x[_K:]
    axes = ("rx", "ry", "rz", "x", "y", "z")
    names = [f"X {k}" for k in axes] + [f"Y {k}" for k in axes] + PARAMETER_NAMES
    parameters = []
    for k in range(20):
        row = report_corr[k].copy()
        row[_K + k] = 0.0
        j = int(np.argmax(np.abs(row)))
        correlation, partner = (float(abs(row[j])), names[j]) if CANDIDATES[k] else (1.0, "d4 (parallel)")
        parameters.append(ArmParameter(PARAMETER_NAMES[k], float(deviations[k]), float(report_std[k]),
                                       correlation, partner, bool(identifiable[k]), "m" if _IS_LENGTH[k] else "rad"))
    x, y = perturbed(x0, fit.x[:6]), perturbed(y0, fit.x[6:12])
    corrected = flange_poses(kinematics, joints, deviations)
    after = _loop_errors(robot_side(corrected, setup), x, c, y)
    covariance = share = full = None
    if noise is not None:
        full = _covariance(fit)[2]
        covariance = full[:_K, :_K]
        if reduced:
            # the parameters left at nominal still deviate by about their prior: a station the fit did not see
            # is predicted with every candidate's uncertainty (its prior where the stations say little)
            _, jacobian = problem(candidates, *weights)
            jac = jacobian(np.concatenate([fit.x[:_K], deviations[candidates]]))
            full = np.linalg.pinv(jac.T @ jac) * _variance_factor(fit)
        # X and Y's covariance with the parameters known is the inverse of their own block of the
        # information; the parameters' uncertainty adds the rest (the Schur complement's difference)
        given_parameters = np.linalg.pinv(fit.jac[:, :_K].T @ fit.jac[:, :_K]) * _variance_factor(fit)
        share = covariance - given_parameters
    return ArmErrorFit(x, y, deviations, parameters, corrected, _rms(before), _rms(after), noise=noise,
                       covariance=covariance, parameter_covariance=share, full_covariance=full,
                       free=candidates,
                       variance_factor=_variance_factor(fit))


def with_least_robot_noise(noise: NoiseModel) -> NoiseModel:
    """``noise`` with its robot parts at least :data:`LEAST_ROBOT_NOISE`."""
    return dataclasses.replace(noise, robot_rotation_rad=max(noise.robot_rotation_rad, LEAST_ROBOT_NOISE[0]),
                               robot_translation_m=max(noise.robot_translation_m, LEAST_ROBOT_NOISE[1]))


def _effective_parameters(fit, data_rows: int) -> float:
    """How many parameters a prior-regularised least-squares ``fit`` took from its first
    ``data_rows`` residuals (the loops; the rest are the prior's rows): the trace of the data's
    share of the information, ``tr((J^T J)^-1 J_d^T J_d)``. X and Y count 12; a kinematic parameter
    counts 1 where the stations determine it and less where its prior holds it."""
    jac = fit.jac
    data = jac[:data_rows]
    return float(np.trace(np.linalg.pinv(jac.T @ jac) @ (data.T @ data)))


def _variance_factor(fit) -> float:
    """The residual variance per degree of freedom of a least-squares ``fit``, at least 1."""
    dof = max(len(fit.fun) - fit.jac.shape[1], 1)
    return max(float(fit.fun @ fit.fun) / dof, 1.0)


def _covariance(fit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Std (per unknown), correlation and covariance matrices from the Jacobian at the answer:
    ``(J^T J)^-1`` times the residual variance per degree of freedom (the prior rows count as
    observations), at least 1."""
    jac = fit.jac
    covariance = np.linalg.pinv(jac.T @ jac) * _variance_factor(fit)
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    corr = covariance / np.maximum(np.outer(std, std), 1e-300)
    return std, corr, covariance


@dataclass
class HeldOut:
    """Every station predicted by a solve on the other folds (:func:`held_out`).

    Attributes:
        errors: ``(N, 2)`` the predicted camera pose against the measured one: rotation angle (rad)
            and translation distance (m, in the camera frame).
        discrepancy: ``(N, 6)`` the loop discrepancy of the prediction (rotation, rad; translation,
            m: :func:`~hecal.calibration.solvers.ml.loop_discrepancy`).
        covariance: ``(N, 6, 6)`` its predicted covariance (:func:`predicted_covariance`) with the arm
            error and measured camera covariances; else None.
        folds: the held-out station indices of each fold.
    """

    errors: np.ndarray
    discrepancy: np.ndarray
    covariance: np.ndarray | None
    folds: list


def predicted_covariance(fit: ArmErrorFit, target2cam, joints_rad, kinematics, setup: str,
                         camera_covariance) -> np.ndarray:
    """``(M, 6, 6)`` the first-order covariance of the loop discrepancy at stations ``fit`` did not use
    (``target2cam`` ``(M, 4, 4)``, ``joints_rad`` ``(M, 6)``, their measured ``camera_covariance``
    ``(M, 6, 6)``), predicted from their corrected flange poses:
    ``J_r S_r J_r^T + J_c C_k J_c^T + J_t Sigma_t J_t^T``, the robot's noise ``S_r`` left after the
    correction (at least :data:`LEAST_ROBOT_NOISE`), and ``Sigma_t`` the fit's covariance of X, Y and
    the kinematic parameters, whose Jacobian ``J_t`` holds X and Y analytically and the parameters by
    forward differences (they move the corrected flange of each station through its own joints)."""
    c = np.asarray(target2cam, dtype=float)
    joints = np.asarray(joints_rad, dtype=float)
    x, y = fit.transform, fit.fixed
    flange = flange_poses(kinematics, joints, fit.deviations)
    e = loop_discrepancy(flange, c, x, y, setup)
    j_r, j_c = noise_jacobians(flange, c, x, y, setup)
    # the noise re-estimated on the stations the fit bent its parameters to is too small by the
    # degrees of freedom those parameters took: the fit's variance factor restores it
    variances = with_least_robot_noise(fit.noise).per_axis_variances()
    sigma = fit.variance_factor * station_covariances(j_r, j_c, variances, camera_covariance)
    step = 1e-7  # m or rad: the parameters are deviations of about 1e-3
    j_p = np.zeros((len(c), 6, len(fit.free)))
    for col, k in enumerate(fit.free):
        moved = fit.deviations.copy()
        moved[k] += step
        j_p[:, :, col] = (loop_discrepancy(flange_poses(kinematics, joints, moved), c, x, y, setup) - e) / step
    j_t = np.concatenate([parameter_jacobian(flange, c, x, y, setup), j_p], axis=2)
    return sigma + j_t @ fit.full_covariance @ np.swapaxes(j_t, 1, 2)


def held_out(target2cam, joints_rad, kinematics, setup: str, solve_x, folds: int = FOLDS,
             with_arm_error: bool = True, camera_covariance=None) -> HeldOut:
    """Each station's camera pose predicted from a solve on the other folds (fold ``f`` holds out
    stations ``f, f + folds, ...``), with its discrepancy and, with the arm error and measured
    camera covariances, its predicted covariance.

    ``solve_x(train_indices) -> (x, y)`` gives the hand-eye answer without the arm error on a
    subset (the caller's solver); with ``with_arm_error`` the arm error is then solved on the same
    subset (weighted by its ``camera_covariance`` ``(N, 6, 6)`` where given) and used for the prediction."""
    c = np.asarray(target2cam, dtype=float)
    joints = np.asarray(joints_rad, dtype=float)
    covariances = None if camera_covariance is None else np.asarray(camera_covariance, dtype=float)
    n = len(c)
    errors, discrepancy = np.zeros((n, 2)), np.zeros((n, 6))
    covariance = np.zeros((n, 6, 6)) if with_arm_error and covariances is not None else None
    order = np.arange(n)
    splits = [order[fold::folds] for fold in range(folds)]
    for test in splits:
        train = np.setdiff1d(order, test)
        x, y = solve_x(train)
        deviations = np.zeros(20)
        if with_arm_error:
            fit = estimate_arm_error(c[train], joints[train], kinematics, setup, x, y,
                                     camera_covariance=None if covariances is None else covariances[train])
            x, y, deviations = fit.transform, fit.fixed, fit.deviations
            if covariance is not None:
                covariance[test] = predicted_covariance(fit, c[test], joints[test], kinematics, setup,
                                                        covariances[test])
        flange = flange_poses(kinematics, joints[test], deviations)
        predicted = invert(x)[None] @ np.linalg.inv(robot_side(flange, setup)) @ y[None]
        relative = np.linalg.inv(predicted) @ c[test]
        errors[test, 0] = np.linalg.norm(rotvec_from_matrix(relative[:, :3, :3]), axis=1)
        errors[test, 1] = np.linalg.norm(c[test][:, :3, 3] - predicted[:, :3, 3], axis=1)
        discrepancy[test] = loop_discrepancy(flange, c[test], x, y, setup)
    return HeldOut(errors, discrepancy, covariance, [t.tolist() for t in splits])


def folds_for(n_stations: int) -> int:
    """The folds of the arm error's cross-validation for ``n_stations``: :data:`FOLDS`, or one per
    station below :data:`LEAVE_ONE_OUT_BELOW` stations, where a fold's quarter held out leaves too
    few stations for X, Y and the kinematic parameters (six of eight: 36 loop rows for up to 25
    parameters)."""
    return n_stations if n_stations < LEAVE_ONE_OUT_BELOW else FOLDS


def _once_per_subset(solve_x):
    """``solve_x`` remembering its answer for each training subset it was given."""
    answers = {}

    def remembered(train):
        key = tuple(int(i) for i in train)
        if key not in answers:
            answers[key] = solve_x(train)
        return answers[key]

    return remembered


def cross_validated_gain(target2cam, joints_rad, kinematics, setup: str, solve_x,
                         camera_covariance=None) -> tuple[float, str, HeldOut]:
    """How many times better the held-out camera pose is predicted with the arm error than without
    (RMS over the stations of rotation / its own scale plus translation / its own scale), one line
    saying so, and the prediction with the arm error (:class:`HeldOut`). Both predictions hold out
    the same folds, so each fold's ``solve_x`` runs once."""
    solve_x = _once_per_subset(solve_x)
    folds = folds_for(len(target2cam))
    without = held_out(target2cam, joints_rad, kinematics, setup, solve_x, folds, with_arm_error=False).errors
    with_arm = held_out(target2cam, joints_rad, kinematics, setup, solve_x, folds, with_arm_error=True,
                        camera_covariance=camera_covariance)
    rms = lambda e: np.sqrt(np.mean(e**2, axis=0))  # noqa: E731
    r0, r1 = rms(without), rms(with_arm.errors)
    score0, score1 = 2.0, float(r1[0] / max(r0[0], 1e-12) + r1[1] / max(r0[1], 1e-12))
    gain = score0 / max(score1, 1e-12)
    line = (f"held-out prediction ({folds}-fold) with the arm error: {r1[0] * 1e3:.2f} mrad, {r1[1] * 1e3:.2f} mm; "
            f"without: {r0[0] * 1e3:.2f} mrad, {r0[1] * 1e3:.2f} mm ({gain:.2f}x)")
    return gain, line, with_arm


def with_arm_error(result, gripper2base, target2cam, joints_rad, kinematics, mode: str, solve_x,
                   camera_covariance=None):
    """``result`` (a :class:`~hecal.calibration.pipeline.CalibrationResult`) with X and the far side
    solved together with the arm's kinematic error on its used stations, or unchanged.

    ``mode`` is one of :data:`ARM_ERROR_MODES`: ``joint-offsets`` always uses the arm error;
    ``auto`` only when :func:`cross_validated_gain` reaches :data:`AUTO_GAIN`. Either way
    ``result.arm_error`` holds the fit (with ``used``, and in its notes one line why: a choice, not a
    warning). ``solve_x(train) -> (x, y)`` solves without the arm error on
    stations ``train`` (indices into the used ones). ``camera_covariance`` ``(N, 6, 6)``, the measured
    pose covariances of every station (image data), weights the fit as the ML solve does; the result
    used then carries the fit's noise (the robot's left after the correction) and covariance, and its
    camera noise counts as measured."""
    import dataclasses

    if mode not in ARM_ERROR_MODES:
        raise BadInputError(f"arm error {mode!r} is unknown: choose one of {', '.join(ARM_ERROR_MODES)}")
    if mode == "none":
        return result
    if kinematics is None:
        raise BadInputError("the arm error needs the arm's nominal kinematics, and no UR model's give the recorded "
                            "poses from the recorded joints: give it (hecal solve DIR --arm-model ur10e), or solve "
                            "with --arm-error none")
    used = result.stations_used
    if mode == "auto" and len(used) < AUTO_MIN_STATIONS:
        return result  # too few to solve the arm error on every fold's training stations
    g, c = np.asarray(gripper2base)[used], np.asarray(target2cam)[used]
    joints = _check(g, c, None if joints_rad is None else [joints_rad[i] for i in used])
    covariance = None if camera_covariance is None else np.asarray(camera_covariance, dtype=float)[used]
    fit = estimate_arm_error(c, joints, kinematics, result.setup, result.transform, result.fixed, g, covariance)
    if mode == "auto":
        gain, line, fit.held_out = cross_validated_gain(c, joints, kinematics, result.setup, solve_x, covariance)
        chosen = gain >= AUTO_GAIN
        choice = f"arm error {'used' if chosen else 'not used'}: {line}"
    else:
        chosen, choice = True, "arm error used (--arm-error joint-offsets)"
    fit.notes.append(choice)
    fit.used = chosen
    if not chosen:
        return dataclasses.replace(result, arm_error=fit)
    robot = robot_side(fit.gripper2base, result.setup)
    loops = invert(fit.transform)[None] @ np.linalg.inv(robot) @ fit.fixed[None]
    relative = np.linalg.inv(loops) @ c
    rot = np.linalg.norm(rotvec_from_matrix(relative[:, :3, :3]), axis=1)
    trans = np.linalg.norm(c[:, :3, 3] - loops[:, :3, 3], axis=1)
    # weighted by the measured covariances, the answer's noise is the fit's (the plain solve's choice
    # stays on record: the noise summary says it was made before the correction)
    weighted = {} if fit.noise is None else {"noise": fit.noise, "covariance": fit.covariance[:6, :6],
                                              "camera_noise_measured": True, "noise_split": None}
    return dataclasses.replace(result, transform=fit.transform, fixed=fit.fixed, residual_rotation_rad=rot,
                               residual_translation_m=trans, arm_error=fit, **weighted)
