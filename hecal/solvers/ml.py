"""Maximum-likelihood refinement of the hand-eye transform.

Unknowns: ``X`` (``cam2gripper`` or ``cam2base``), ``Y`` (``target2base`` or ``target2gripper``)
and the true robot poses. Station ``i`` measures the flange pose ``G_i`` and the target pose
``C_i``; with the robot-side pose ``M_i`` (``G_i`` or ``inv(G_i)``, see :mod:`hecal.motions`) the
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
estimation), alternating with the solve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize

from hecal.errors import BadInputError
from hecal.motions import EYE_IN_HAND
from hecal.noise import NoiseModel
from hecal.se3 import average_transforms, invert, make_transform, matrix_from_rotvec
from hecal.se3 import rotvec_from_matrix as _log

_STEP = 1e-6  # central-difference step for the noise and parameter Jacobians (rad, m)


@dataclass
class MLSolution:
    """Result of :func:`refine_ml`.

    Attributes:
        transform: ``(4, 4)`` X.
        fixed: ``(4, 4)`` Y, the transform on the far side of the loop.
        covariance: ``(12, 12)`` covariance of ``(X rot, X trans, Y rot, Y trans)``, local
            perturbations ``R Exp(omega)``, ``t + v`` (rad^2, m^2).
        noise: the noise model used (given, or estimated from the data).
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
    return make_transform(a2b[..., :3, :3] @ matrix_from_rotvec(delta[..., :3]), a2b[..., :3, 3] + delta[..., 3:])


def loop_discrepancy(gripper2base, target2cam, x, y, setup) -> np.ndarray:
    """``e`` ``(..., 6)`` of the loop ``M X C = Y`` (rotation in Y's frame, rad; translation, m)."""
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    loop = robot @ x @ target2cam
    rotation = _log(np.swapaxes(y[..., :3, :3], -1, -2) @ loop[..., :3, :3])
    return np.concatenate([rotation, loop[..., :3, 3] - y[..., :3, 3]], axis=-1)


def _perturbations(dim: int) -> np.ndarray:
    """``(2 dim, dim)`` +/- unit steps for central differences."""
    eye = np.eye(dim) * _STEP
    return np.concatenate([eye, -eye])


def noise_jacobians(gripper2base, target2cam, x, y, setup):
    """``J_r, J_c`` ``(N, 6, 6)``: d e_i / d xi of robot and camera noise (central differences)."""
    steps = _perturbations(6)[:, None, :]
    g = _oplus(gripper2base[None], steps)
    c = _oplus(target2cam[None], steps)
    e_r = loop_discrepancy(g, target2cam[None], x, y, setup)
    e_c = loop_discrepancy(gripper2base[None], c, x, y, setup)

    def jac(e):
        return np.moveaxis((e[:6] - e[6:]) / (2 * _STEP), 0, -1)

    return jac(e_r), jac(e_c)


def _components(j_r, j_c) -> np.ndarray:
    """``(3, N, 6, 6)`` covariance per unit per-axis variance: robot rot, camera rot, translation."""
    def outer(j):
        return j @ np.swapaxes(j, -1, -2)

    return np.stack(
        [outer(j_r[..., :3]), outer(j_c[..., :3]), outer(j_r[..., 3:]) + outer(j_c[..., 3:])]
    )


def _covariances(j_r, j_c, variances: np.ndarray) -> np.ndarray:
    """``Sigma_i`` ``(N, 6, 6)`` for per-axis variances (robot rot, robot trans, cam rot, cam trans)."""
    s_r = np.diag(np.repeat(variances[:2], 3))
    s_c = np.diag(np.repeat(variances[2:], 3))
    sigma = j_r @ s_r @ np.swapaxes(j_r, -1, -2) + j_c @ s_c @ np.swapaxes(j_c, -1, -2)
    return sigma + 1e-18 * np.eye(6)


def _whitener(sigma: np.ndarray) -> np.ndarray:
    return np.linalg.inv(np.linalg.cholesky(sigma))


def _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener):
    """Gauss-Newton (scipy ``least_squares``, LM) on the 12 local parameters of X and Y."""
    steps = _perturbations(12)

    def residuals(p):
        e = loop_discrepancy(gripper2base, target2cam, _oplus(x, p[:6]), _oplus(y, p[6:]), setup)
        return np.einsum("nij,nj->ni", whitener, e).ravel()

    def jacobian(p):
        q = p + steps
        e = loop_discrepancy(
            gripper2base[None], target2cam[None], _oplus(x, q[:, None, :6]),
            _oplus(y, q[:, None, 6:]), setup,
        )
        r = np.einsum("nij,knj->kni", whitener, e).reshape(24, -1)
        return ((r[:12] - r[12:]) / (2 * _STEP)).T

    fit = least_squares(residuals, np.zeros(12), jac=jacobian, method="lm", xtol=1e-12, ftol=1e-12)
    return _oplus(x, fit.x[:6]), _oplus(y, fit.x[6:]), fit


def _estimate_variances(e, components, n_params: int, start: np.ndarray) -> np.ndarray:
    """Per-axis variances (robot rot, camera rot, translation) maximising the likelihood of ``e``."""
    n = len(e)

    def negative_log_likelihood(log_s):
        sigma = np.einsum("k,knij->nij", np.exp(log_s), components) + 1e-18 * np.eye(6)
        sign, logdet = np.linalg.slogdet(sigma)
        quad = np.einsum("ni,ni->", e, np.linalg.solve(sigma, e[..., None])[..., 0])
        return 0.5 * (np.sum(logdet) + quad)

    fit = minimize(
        negative_log_likelihood, np.log(start), method="L-BFGS-B",
        bounds=[(np.log(1e-16), np.log(1.0))] * 3,
    )
    dof_correction = 6 * n / max(6 * n - n_params, 1)
    return np.exp(fit.x) * dof_correction


def refine_ml(gripper2base, target2cam, setup, start, sigma: NoiseModel | None = None,
              max_rounds: int = 6) -> MLSolution:
    """Maximum-likelihood X from measured ``gripper2base`` and ``target2cam`` ``(N, 4, 4)``.

    ``start`` is a ``(4, 4)`` closed-form X. ``sigma`` is a :class:`NoiseModel`; without it the
    noise is estimated from the data (see the module docstring).
    """
    x = np.asarray(start, dtype=float)
    robot = gripper2base if setup == EYE_IN_HAND else invert(gripper2base)
    y = average_transforms(robot @ x @ target2cam)
    if sigma is not None:
        variances = sigma.per_axis_variances()
        if variances[0] + variances[2] <= 0 or variances[1] + variances[3] <= 0:
            raise BadInputError(
                "the noise model needs a non-zero rotation sigma and a non-zero translation sigma"
            )
    else:
        e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
        rot = max(np.mean(e[:, :3] ** 2), 1e-14)
        trans = max(np.mean(e[:, 3:] ** 2), 1e-14)
        variances = np.array([rot / 2, trans / 2, rot / 2, trans / 2])
    fit = None
    for _ in range(max_rounds):
        j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
        whitener = _whitener(_covariances(j_r, j_c, variances))
        x_new, y_new, fit = _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener)
        moved = np.max(np.abs(fit.x))
        x, y = x_new, y_new
        if sigma is None:
            e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
            start3 = np.array([variances[0], variances[2], variances[1] + variances[3]])
            s = _estimate_variances(e, _components(j_r, j_c), 12, np.maximum(start3, 1e-16))
            new = np.array([s[0], s[2] / 2, s[1], s[2] / 2])
            change = np.max(np.abs(np.log(new / np.maximum(variances, 1e-300))))
            variances = new
            if change < 0.05 and moved < 1e-9:
                break
        elif moved < 1e-9:
            break
    j_r, j_c = noise_jacobians(gripper2base, target2cam, x, y, setup)
    covariance_i = _covariances(j_r, j_c, variances)
    whitener = _whitener(covariance_i)
    x, y, fit = _solve_fixed_weights(gripper2base, target2cam, x, y, setup, whitener)
    jtj = fit.jac.T @ fit.jac
    covariance = np.linalg.pinv(jtj)
    e = loop_discrepancy(gripper2base, target2cam, x, y, setup)
    s_r = np.diag(np.repeat(variances[:2], 3))
    corrections = np.einsum(
        "ij,nkj,nk->ni", s_r, j_r, np.linalg.solve(covariance_i, e[..., None])[..., 0]
    )
    noise = NoiseModel(*np.sqrt(3.0 * variances)) if sigma is None else sigma
    return MLSolution(x, y, covariance, noise, sigma is None, corrections, float(2 * fit.cost))
