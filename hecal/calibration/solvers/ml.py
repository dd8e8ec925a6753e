"""Maximum-likelihood refinement of the hand-eye transform.

Unknowns: ``X`` (``cam2gripper`` or ``cam2base``), ``Y`` (``target2base`` or ``target2gripper``)
and the true robot poses. Station ``i`` measures the flange pose ``G_i`` and the target pose
``C_i``; with the robot-side pose ``M_i`` (``G_i`` or ``inv(G_i)``, see :mod:`hecal.geometry.motions`) the
loop ``M_i X C_i = Y`` closes exactly for the true poses. Its discrepancy

    e_i = ( log(R_Y^T R_P),  t_P - t_Y ),   P = M_i X C_i            (6,)

is, to first order, ``J_r,i xi_r,i + J_c,i xi_c,i``: the robot and camera noise ``xi`` (rotation
``R Exp(omega)``, translation ``+ v``) mapped through the station's own geometry. Minimising over
the true robot poses in closed form (the Schur complement of the joint problem, as bundle
adjusters eliminate points) leaves the whitened residuals ``L_i^-1 e_i`` with
``L_i L_i^T = Sigma_i = J_r S_r J_r^T + J_c S_c J_c^T``: 12 unknowns, ``6 N`` residuals, so
N = 1000 stays fast. The eliminated robot poses come back as ``S_r J_r^T Sigma_i^-1 e_i``.

Without a noise model the variance components (robot rotation, camera rotation, translation) are
estimated from the residuals by maximising their Gaussian likelihood (Helmert's variance-component
estimation), alternating with the solve. Two other forms fix what the residuals cannot tell apart:

* ``split = (p_rot, p_trans)``: the robot's share of the rotation and of the translation variance;
  only the total rotation and translation variances are estimated (a candidate of
  :mod:`hecal.calibration.noise_choice`);
* ``camera_covariance`` ``(N, 6, 6)``: each station's measured target-pose covariance (the PnP
  covariance of :mod:`hecal.vision.pose`), so ``Sigma_i = J_r S_r J_r^T + J_c C_i J_c^T`` and only the
  robot's rotation and translation variances are estimated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize

from hecal.errors import BadInputError
from hecal.geometry.motions import EYE_IN_HAND
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import average_transforms, invert, make_transform, matrix_from_rotvec, skew
from hecal.geometry.se3 import rotvec_from_matrix as _log


@dataclass
class MLSolution:
    """Result of :func:`refine_ml`.

    Attributes:
        transform: ``(4, 4)`` X.
        fixed: ``(4, 4)`` Y, the transform on the far side of the loop.
        covariance: ``(12, 12)`` covariance of ``(X rot, X trans, Y rot, Y trans)``, local
            perturbations ``R Exp(omega)``, ``t + v`` (rad^2, m^2).
        noise: the noise model used (given, or estimated from the data). With a measured
            ``camera_covariance`` its camera part is the RMS over the stations of that covariance.
        noise_estimated: True when ``noise`` came from the data.
        robot_corrections: ``(N, 6)`` estimated flange-pose errors (rad, m) that the solve removed.
        cost: final sum of squared whitened residuals (chi-square with ``6 N - 12`` dof).
    """

    transform: np.ndarray
    fixed: np.ndarray
    covariance: np.ndarray
    noise: NoiseModel
    noise_estimated: bool
    robot_corrections: np.ndarray
    cost: float


def _oplus(a2b: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Perturb transforms: ``R Exp(delta[:3])``, ``t + delta[3:]``; broadcasts over leading dims."""
    return make_transform(
        a2b[..., :3, :3] @ matrix_from_rotvec(delta[..., :3]), a2b[..., :3, 3] + delta[..., 3:]
    )


def loop_discrepancy(gripper2base, target2cam, x, y, setup) -> np.ndarray:
    """``e`` ``(..., 6)`` of the loop ``M X C = Y`` (rotation in Y's frame, rad; translation, m)."""
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    loop = robot @ x @ target2cam
    rotation = _log(np.swapaxes(y[..., :3, :3], -1, -2) @ loop[..., :3, :3])
    return np.concatenate([rotation, loop[..., :3, 3] - y[..., :3, 3]], axis=-1)


def _right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """``J_r^-1(phi)`` ``(..., 3, 3)`` of SO(3): ``log(Exp(phi) Exp(d)) = phi + J_r^-1(phi) d + O(d^2)``."""
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    coef = np.where(
        small, 1.0 / 12.0, 1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe))
    )
    return np.eye(3) + 0.5 * k + coef * (k @ k)


def _loop_parts(gripper2base, target2cam, x, y, setup):
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
    return robot, e, _right_jacobian_inverse(e[:, :3])


def noise_jacobians(gripper2base, target2cam, x, y, setup):
    """``J_r, J_c`` ``(N, 6, 6)``: d e_i / d xi of the robot and camera noise (analytic).

    A perturbation of ``M`` by ``R_M Exp(w)``, ``t_M + u`` moves ``e`` by
    ``J_r^-1(e_rot) (R_X R_C)^T w`` and ``-R_M [R_X t_C + t_X]_x w + u``. For eye-in-hand
    ``(w, u) = (omega_r, v_r)``; for eye-to-hand, ``M = inv(G)`` gives
    ``w = -R_M^T omega_r`` and ``u = [t_M]_x omega_r - R_M v_r``. Camera noise moves ``e`` by
    ``J_r^-1(e_rot) omega_c`` and ``R_M R_X v_c``.
    """
    robot, e, jr_inv = _loop_parts(gripper2base, target2cam, x, y, setup)
    n = len(e)
    r_m, t_m = robot[:, :3, :3], robot[:, :3, 3]
    r_xc = x[:3, :3] @ target2cam[:, :3, :3]
    lever = target2cam[:, :3, 3] @ x[:3, :3].T + x[:3, 3]
    d_rot_dw = jr_inv @ np.swapaxes(r_xc, 1, 2)
    d_trans_dw = -r_m @ skew(lever)
    if setup == EYE_IN_HAND:
        dw_domega, du_domega, du_dv = np.eye(3), np.zeros((3, 3)), np.eye(3)
    else:
        dw_domega = -np.swapaxes(r_m, 1, 2)
        du_domega = skew(t_m)
        du_dv = -r_m
    j_r = np.zeros((n, 6, 6))
    j_r[:, :3, :3] = d_rot_dw @ dw_domega
    j_r[:, 3:, :3] = d_trans_dw @ dw_domega + du_domega
    j_r[:, 3:, 3:] = du_dv
    j_c = np.zeros((n, 6, 6))
    j_c[:, :3, :3] = jr_inv
    j_c[:, 3:, 3:] = r_m @ x[:3, :3]
    return j_r, j_c


def _components(j_r, j_c) -> np.ndarray:
    """``(3, N, 6, 6)`` covariance per unit per-axis variance: robot rot, camera rot, translation."""
    return np.stack(
        [_outer(j_r[..., :3]), _outer(j_c[..., :3]), _outer(j_r[..., 3:]) + _outer(j_c[..., 3:])]
    )


def station_covariances(j_r, j_c, variances, camera_covariance=None) -> np.ndarray:
    """``Sigma_i`` ``(N, 6, 6)`` of the loop discrepancy ``e_i`` of stations with noise Jacobians ``j_r``,
    ``j_c`` (:func:`noise_jacobians`), for per-axis variances (robot rot, robot trans, cam rot, cam
    trans; rad^2, m^2); a measured ``camera_covariance`` ``(N, 6, 6)`` replaces the camera's two."""
    variances = np.asarray(variances, dtype=float)
    s_r = np.diag(np.repeat(variances[:2], 3))
    sigma = j_r @ s_r @ np.swapaxes(j_r, -1, -2)
    if camera_covariance is None:
        s_c = np.diag(np.repeat(variances[2:], 3))
        sigma = sigma + j_c @ s_c @ np.swapaxes(j_c, -1, -2)
    else:
        sigma = sigma + j_c @ camera_covariance @ np.swapaxes(j_c, -1, -2)
    return _regularised(sigma)


def _outer(j) -> np.ndarray:
    return j @ np.swapaxes(j, -1, -2)


def _split_components(j_r, j_c, split) -> np.ndarray:
    """``(2, N, 6, 6)`` per unit rotation and translation variance, the robot taking ``split``'s shares."""
    p_rot, p_trans = split
    return np.stack([p_rot * _outer(j_r[..., :3]) + (1 - p_rot) * _outer(j_c[..., :3]),
                     p_trans * _outer(j_r[..., 3:]) + (1 - p_trans) * _outer(j_c[..., 3:])])


def camera_variances(camera_covariance) -> np.ndarray:
    """``(2,)`` per-axis rotation and translation variance of measured ``(N, 6, 6)`` camera covariances
    (the mean over stations and axes: the camera part of a summarising :class:`NoiseModel`)."""
    diag = np.diagonal(np.asarray(camera_covariance, dtype=float), axis1=-2, axis2=-1)
    return np.array([np.mean(diag[:, :3]), np.mean(diag[:, 3:])])


def _regularised(sigma: np.ndarray) -> np.ndarray:
    """``Sigma_i`` plus a jitter of 1e-10 of its mean diagonal, so that it stays invertible when
    one noise component is (or is driven to) zero."""
    scale = np.trace(sigma, axis1=-2, axis2=-1)[..., None, None] / 6.0
    return sigma + (1e-10 * scale + 1e-30) * np.eye(6)


#: The ML solve's alternation of X and the noise stops when a round moves X by less than this
#: (rad or m; the figures it prints go to 0.01 mrad and 0.01 mm) and the noise by under 5 %.
CONVERGED_STEP = 1e-7


def _whitener(sigma: np.ndarray) -> np.ndarray:
    return np.linalg.inv(np.linalg.cholesky(sigma))


def weighting(j_r, j_c, variances, camera_covariance=None) -> np.ndarray:
    """``(N, 6, 6)`` ``L_i^-1`` with ``L_i L_i^T = Sigma_i``: whitens the loop discrepancies of
    stations with noise Jacobians ``j_r``, ``j_c`` (:func:`noise_jacobians`) under per-axis variances
    (robot rot, robot trans, camera rot, camera trans), the camera's replaced by a measured
    ``camera_covariance`` ``(N, 6, 6)`` where given."""
    return _whitener(station_covariances(j_r, j_c, np.asarray(variances, dtype=float), camera_covariance))


def parameter_jacobian(gripper2base, target2cam, x, y, setup) -> np.ndarray:
    """``(N, 6, 12)``: d e_i / d (X rot, X trans, Y rot, Y trans) at ``x``, ``y`` (analytic).

    With ``R_X Exp(w_x)``, ``t_X + v_x``, ``R_Y Exp(w_y)``, ``t_Y + v_y``:
    ``d e_rot = J_r^-1(e_rot) R_C^T w_x - J_r^-1(-e_rot) w_y`` and
    ``d e_trans = -R_M R_X [t_C]_x w_x + R_M v_x - v_y``.
    """
    robot, e, jr_inv = _loop_parts(gripper2base, target2cam, x, y, setup)
    n = len(e)
    r_m = robot[:, :3, :3]
    j = np.zeros((n, 6, 12))
    j[:, :3, :3] = jr_inv @ np.swapaxes(target2cam[:, :3, :3], 1, 2)
    j[:, 3:, :3] = -(r_m @ x[:3, :3]) @ skew(target2cam[:, :3, 3])
    j[:, 3:, 3:6] = r_m
    j[:, :3, 6:9] = -_right_jacobian_inverse(-e[:, :3])
    j[:, 3:, 9:12] = -np.eye(3)
    return j


def _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener):
    """Gauss-Newton (scipy ``least_squares``, LM) on the 12 local parameters of X and Y."""

    def residuals(p):
        e = loop_discrepancy(gripper2base, target2cam, _oplus(x, p[:6]), _oplus(y, p[6:]), setup)
        return np.einsum("nij,nj->ni", whitener, e).ravel()

    def jacobian(p):
        j = parameter_jacobian(gripper2base, target2cam, _oplus(x, p[:6]), _oplus(y, p[6:]), setup)
        return (whitener @ j).reshape(-1, 12)

    fit = least_squares(residuals, np.zeros(12), jac=jacobian, method="lm", xtol=1e-12, ftol=1e-12)
    return _oplus(x, fit.x[:6]), _oplus(y, fit.x[6:]), fit


def cramer_rao_bound(gripper2base, target2cam, x, y, setup, sigma: NoiseModel) -> np.ndarray:
    """``(12, 12)`` Cramer-Rao bound of ``(X rot, X trans, Y rot, Y trans)`` at the true poses.

    The inverse Fisher information ``sum_i J_i^T Sigma_i^-1 J_i`` of the model in the module
    docstring, evaluated on noise-free ``gripper2base`` / ``target2cam`` ``(N, 4, 4)`` and the
    true ``x`` / ``y``. Its X blocks' traces are the smallest achievable mean squared rotation
    (rad^2) and translation (m^2) errors of any unbiased estimator, to first order.
    """
    j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
    sigma_i = station_covariances(j_r, j_c, sigma.per_axis_variances())
    j = parameter_jacobian(gripper2base, target2cam, x, y, setup)
    info = np.einsum("nki,nkl,nlj->ij", j, np.linalg.inv(sigma_i), j)
    return np.linalg.inv(info)


def _estimate_variances(e, components, n_params: int, start: np.ndarray, fixed=None) -> np.ndarray:
    """Variance components ``s_k`` maximising the likelihood of ``e`` under ``sum_k s_k K_k + F``.

    ``components`` ``(K, N, 6, 6)`` are the covariances per unit variance (by default robot rot,
    camera rot, translation), ``fixed`` an ``(N, 6, 6)`` known part ``F`` (or None); the gradient of
    the negative log-likelihood in ``log s_k`` is ``s_k / 2 sum_i tr(Sigma_i^-1 K_ki) -
    (Sigma_i^-1 e_i)^T K_ki (Sigma_i^-1 e_i)``.
    """
    n = len(e)
    known = 0.0 if fixed is None else fixed

    def objective(log_s):
        s = np.exp(log_s)
        sigma = _regularised(np.einsum("k,knij->nij", s, components) + known)
        inv = np.linalg.inv(sigma)
        w = np.einsum("nij,nj->ni", inv, e)
        _, logdet = np.linalg.slogdet(sigma)
        value = 0.5 * (np.sum(logdet) + np.einsum("ni,ni->", e, w))
        trace = np.einsum("nij,knji->k", inv, components)
        quad = np.einsum("ni,knij,nj->k", w, components, w)
        return value, 0.5 * s * (trace - quad)

    fit = minimize(
        objective,
        np.log(start),
        jac=True,
        method="L-BFGS-B",
        bounds=[(np.log(1e-16), np.log(1.0))] * len(components),
    )
    dof_correction = 6 * n / max(6 * n - n_params, 1)
    return np.exp(fit.x) * dof_correction


def _variance_model(j_r, j_c, split, camera_covariance):
    """What the residuals estimate: ``(components (K, N, 6, 6), fixed part or None, to_variances)``.

    ``to_variances`` maps the ``K`` estimated components to the 4 per-axis variances (robot rot,
    robot trans, camera rot, camera trans).
    """
    if camera_covariance is not None:
        cam = camera_variances(camera_covariance)
        return (np.stack([_outer(j_r[..., :3]), _outer(j_r[..., 3:])]), _outer_with(j_c, camera_covariance),
                lambda s: np.array([s[0], s[1], cam[0], cam[1]]))
    if split is not None:
        p_rot, p_trans = split
        return (_split_components(j_r, j_c, split), None,
                lambda s: np.array([p_rot * s[0], p_trans * s[1], (1 - p_rot) * s[0], (1 - p_trans) * s[1]]))
    # robot and camera translation noise cannot be told apart: both get the common value
    return _components(j_r, j_c), None, lambda s: np.array([s[0], s[2], s[1], s[2]])


def _outer_with(j, covariance) -> np.ndarray:
    return j @ covariance @ np.swapaxes(j, -1, -2)


def _components_of(variances, split, camera_covariance) -> np.ndarray:
    """The estimated components' starting values from 4 per-axis variances (see :func:`_variance_model`)."""
    if camera_covariance is not None:
        return variances[:2]
    if split is not None:
        return np.array([variances[0] + variances[2], variances[1] + variances[3]])
    return np.array([variances[0], variances[2], (variances[1] + variances[3]) / 2])


def solve_fixed_noise(gripper2base, target2cam, setup, start, sigma: NoiseModel) -> np.ndarray:
    """X ``(4, 4)`` of the maximum-likelihood solve under the fixed noise ``sigma``, its weights taken
    once at ``start`` (and the far side it implies) instead of again at the answer as
    :func:`refine_ml` does: for a solve that starts within its own uncertainty of the answer (a
    bootstrap resample) the re-weighting moves X by a small fraction of that uncertainty, at up to
    three times the cost."""
    x = np.asarray(start, dtype=float)
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    y = average_transforms(robot @ x @ target2cam)
    j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
    whitener = weighting(j_r, j_c, sigma.per_axis_variances())
    return _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener)[0]


def refine_ml(
    gripper2base, target2cam, setup, start, sigma: NoiseModel | None = None, max_rounds: int = 3,
    split=None, camera_covariance=None, fitted_parameters: float = 12,
) -> MLSolution:
    """Maximum-likelihood X from measured ``gripper2base`` and ``target2cam`` ``(N, 4, 4)``.

    ``start`` is a ``(4, 4)`` closed-form X. ``sigma`` is a :class:`NoiseModel`; without it the
    noise is estimated from the data (see the module docstring): all three components, or with
    ``split`` ``(p_rot, p_trans)`` (the robot's shares, each in [0, 1]) the total rotation and
    translation variances only. ``camera_covariance`` ``(N, 6, 6)`` (rad^2, m^2, local
    perturbation of ``target2cam``) replaces the camera part of the noise, given or estimated;
    then only the robot's two variances are estimated.

    ``fitted_parameters``: how many parameters the residuals were fitted with, for the estimated
    variances' degrees of freedom (X and Y's 12; a fit that bent more parameters to the same
    residuals, the arm's kinematic error, passes its effective number).

    ``max_rounds``: rounds of the alternation (weights, X, noise) before the last solve under the
    last noise; on the dry-run's solves a fourth round moved X by 1e-7 to 1e-6 (rad or m) and the
    noise by under 3 %, and cost a fifth of the whole solve.
    """
    x = np.asarray(start, dtype=float)
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    y = average_transforms(robot @ x @ target2cam)
    if camera_covariance is not None:
        camera_covariance = np.asarray(camera_covariance, dtype=float)
        if camera_covariance.shape != (len(gripper2base), 6, 6) or \
                not np.all(np.isfinite(camera_covariance)):
            raise BadInputError(f"camera_covariance must be {len(gripper2base)} finite 6x6 covariances, one a station")
    if sigma is not None:
        variances = sigma.per_axis_variances()
        if camera_covariance is not None:
            variances[2:] = camera_variances(camera_covariance)
        if variances[0] + variances[2] <= 0 or variances[1] + variances[3] <= 0:
            raise BadInputError(
                "the noise model needs a non-zero rotation sigma and a non-zero translation sigma"
            )
    else:
        e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
        rot = max(np.mean(e[:, :3] ** 2), 1e-14)
        trans = max(np.mean(e[:, 3:] ** 2), 1e-14)
        variances = np.array([rot / 2, trans / 2, rot / 2, trans / 2])
        if split is not None:
            variances = np.array([split[0] * rot, split[1] * trans, (1 - split[0]) * rot, (1 - split[1]) * trans])
    fit = None
    for _ in range(max_rounds):
        j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
        whitener = weighting(j_r, j_c, variances, camera_covariance)
        x_new, y_new, fit = _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener)
        moved = np.max(np.abs(fit.x))
        x, y = x_new, y_new
        if sigma is None:
            e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
            components, fixed, to_variances = _variance_model(j_r, j_c, split, camera_covariance)
            start_k = np.maximum(_components_of(variances, split, camera_covariance), 1e-16)
            new = to_variances(_estimate_variances(e, components, fitted_parameters, start_k, fixed))
            change = np.max(np.abs(np.log(np.maximum(new, 1e-300) / np.maximum(variances, 1e-300))))
            variances = new
            if change < 0.05 and moved < CONVERGED_STEP:
                break
        elif moved < CONVERGED_STEP:
            break
    j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
    covariance_i = station_covariances(j_r, j_c, variances, camera_covariance)
    whitener = _whitener(covariance_i)
    x, y, fit = _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener)
    jtj = fit.jac.T @ fit.jac
    covariance = np.linalg.pinv(jtj)
    e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
    s_r = np.diag(np.repeat(variances[:2], 3))
    corrections = np.einsum(
        "ij,nkj,nk->ni", s_r, j_r, np.linalg.solve(covariance_i, e[..., None])[..., 0]
    )
    noise = NoiseModel.from_per_axis_variances(variances) if sigma is None or camera_covariance is not None \
        else sigma
    return MLSolution(x, y, covariance, noise, sigma is None, corrections, float(2 * fit.cost))
