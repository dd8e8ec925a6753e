"""Tsai & Lenz's own predicted errors of X (Tsai & Lenz 1989, Sec. III-A, eqs. 25-31).

The paper predicts the RMS error of the hand-eye rotation ``R_cg`` and translation ``T_cg`` from the
station noise and the geometry of the motions. Every sigma here is, as the paper defines it, the
RMS of the *magnitude* of a 3-D error vector (rad for a rotation's ``P_R``, m for a translation),
the same sigma as :class:`~hecal.geometry.noise.NoiseModel` holds. The formulas, in the paper's
names (``g``: the robot side, ``c``: the camera; ``ij``: the motion between stations i and j):

* eq. 25a: ``sigma_R_ij = sqrt(sigma_R_i^2 + sigma_R_j^2)`` for an interstation rotation;
* eq. 28a (three stations): ``sigma_Rcg = sqrt(2/3 (s_g12^2 + s_c12^2) (1/theta_12^2 + 1/theta_23^2))
  / sin(angle(P_g12, P_g23))``;
* eq. 29 (redundant stations): ``sigma_Rcg = sqrt((s_g12^2 + s_c12^2) (1/(l1^2 + l2^2) + 1/(l2^2 + l3^2)
  + 1/(l3^2 + l1^2)))``, ``l_k`` the singular values of the matrix whose rows are the camera's
  interstation vectors ``P_cij = 2 sin(theta/2) n`` (eq. 9);
* eq. 31 (three stations, an upper bound): ``sigma_Tcg`` from the rotation error times the camera's
  distance ``|T_c1|`` to the target, plus ``cond(A)`` times the interstation translation errors of
  eqs. 26-27 (``A = [R_g12 - I; R_g23 - I]``, the coefficients of eq. 15), all over
  ``sqrt(2 (sin^2(theta_12 / 2) + sin^2(theta_23 / 2)))``. The robot term as extracted reads
  ``|T_g1 - T_g2|^2 |T_g2 - T_g3|^2``, which is not a squared length; its simplification, eq. 32,
  has ``2 * 2/3 sigma_Rg^2 |T_g1 - T_g2|^2`` for equal lengths, so the sum is used here.

For more than three stations the paper uses eq. 29 for the rotation, and for the translation the
three-station formula scaled by ``sqrt(3 / N)`` (Sec. IV-B: eq. 32 "scaled by sqrt(10/3)" at
N = 10; Sec. III-A: the error falls as ``1 / sqrt(N)``). :func:`predict_tsai_lenz` does exactly that on
any station set: the interstation motions are the paper's star drawing (Fig. 6, generalised to any
layout by :func:`star_cycle`), eq. 29 takes those N motions, and eq. 31 is evaluated for each motion
with the one whose axis is farthest from parallel to it (the two motions of three stations; on a
long star consecutive axes come close to parallel, which the paper's fixed pi/3 setup never has),
its RMS over the motions scaled by ``sqrt(3 / N)``.

The maximum-error forms (eqs. 28b, 28d, 30, 33) need the largest error of each pose, which a
noise model of RMS values does not hold, so they are not computed. These are errors of X alone:
the error of a camera pose predicted at a new station also holds that station's own robot and
camera error (Sec. IV-B), which :func:`hecal.calibration.uncertainty.predict_holdout` adds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hecal.calibration.solvers.pairs import interstation_angles
from hecal.errors import BadInputError
from hecal.geometry.motions import robot_side
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert, modified_rodrigues_from_matrix, rotation_angle

#: Fewest stations the formulas take (two interstation motions, Sec. II-B "Conditions of Uniqueness").
MIN_STATIONS = 3
#: What the prediction implements, for the output.
EQUATIONS = "Tsai & Lenz 1989, eq. 29 (rotation) and eq. 31 scaled by sqrt(3/N) (translation)"


def interstation_sigma(sigma_i: float, sigma_j: float | None = None) -> float:
    """Eq. 25a: the RMS error of an interstation rotation from its two stations' (rad)."""
    sigma_j = sigma_i if sigma_j is None else sigma_j
    return float(np.hypot(sigma_i, sigma_j))


def _degenerate(theta12: float, theta23: float, axis_angle: float) -> bool:
    """No rotation, or parallel axes: the three-station formulas divide by zero (X is not determined)."""
    return min(abs(theta12), abs(theta23), abs(np.sin(axis_angle))) < 1e-12


def rotation_error_three_stations(sigma_rg12: float, sigma_rc12: float, theta12: float, theta23: float,
                                  axis_angle: float) -> float:
    """Eq. 28a: ``sigma_Rcg`` (rad) of three stations.

    Args:
        sigma_rg12, sigma_rc12: RMS error of the robot's and the camera's interstation rotation (rad, eq. 25a).
        theta12, theta23: the two interstation rotation angles (rad).
        axis_angle: the angle between their axes, ``angle(P_g12, P_g23)`` (rad).
    """
    if _degenerate(theta12, theta23, axis_angle):
        return float("inf")
    total = sigma_rg12**2 + sigma_rc12**2
    return float(np.sqrt(2.0 / 3.0 * total * (1.0 / theta12**2 + 1.0 / theta23**2)) / abs(np.sin(axis_angle)))


def rotation_error_redundant(sigma_rg12: float, sigma_rc12: float, p_c) -> float:
    """Eq. 29: ``sigma_Rcg`` (rad) from ``p_c`` ``(P, 3)``, the camera's interstation ``P_cij`` (eq. 9).

    Returns inf when the axes do not span two directions (a singular value pair sums to zero).
    """
    lam = np.linalg.svd(np.asarray(p_c, dtype=float).reshape(-1, 3), compute_uv=False)
    lam = np.concatenate([lam, np.zeros(3 - len(lam))])
    sums = np.array([lam[0] ** 2 + lam[1] ** 2, lam[1] ** 2 + lam[2] ** 2, lam[2] ** 2 + lam[0] ** 2])
    if lam[0] == 0.0 or np.any(sums <= 1e-12 * lam[0] ** 2):
        return float("inf")
    return float(np.sqrt((sigma_rg12**2 + sigma_rc12**2) * np.sum(1.0 / sums)))


def translation_error_three_stations(noise: NoiseModel, theta12: float, theta23: float, axis_angle: float,
                                     camera_distance: float, gripper_move12: float, gripper_move23: float,
                                     cond_a: float) -> float:
    """Eq. 31: the bound on ``sigma_Tcg`` (m) of three stations.

    Args:
        noise: the stations' noise (``sigma_Rg``, ``sigma_Tg``, ``sigma_Rc``, ``sigma_Tc``).
        theta12, theta23, axis_angle: as :func:`rotation_error_three_stations` (rad).
        camera_distance: ``|T_c1|``, the camera's distance to the target at station 1 (m).
        gripper_move12, gripper_move23: ``|T_g1 - T_g2|``, ``|T_g2 - T_g3|``, how far the robot-side
            frame's origin moves (m).
        cond_a: the condition number of ``A = [R_g12 - I; R_g23 - I]``.
    """
    if _degenerate(theta12, theta23, axis_angle) or not np.isfinite(cond_a):
        return float("inf")
    s_rg, s_tg = noise.robot_rotation_rad, noise.robot_translation_m
    s_rc, s_tc = noise.camera_rotation_rad, noise.camera_translation_m
    s_rg12, s_rc12 = interstation_sigma(s_rg), interstation_sigma(s_rc)
    angles = (theta12**2 + theta23**2) ** 2 / (theta12**2 * theta23**2)
    from_rotation = 16.0 / 9.0 * (s_rg12**2 + s_rc12**2) / np.sin(axis_angle) ** 2 * camera_distance**2 * angles
    camera = 8.0 / 3.0 * s_rc**2 * camera_distance**2 + 4.0 * s_tc**2  # twice eq. 26b: two motions
    robot = 2.0 / 3.0 * s_rg**2 * (gripper_move12**2 + gripper_move23**2) + 4.0 * s_tg**2  # eq. 27b, twice
    scale = 1.0 / np.sqrt(2.0 * (np.sin(theta12 / 2) ** 2 + np.sin(theta23 / 2) ** 2))
    return float(scale * np.sqrt(from_rotation + cond_a * (camera + robot)))


def star_cycle(robot_poses) -> np.ndarray:
    """Station order ``(N,)`` of the star drawing (Fig. 6), for any layout.

    From station 0, always on to the station not yet visited whose orientation differs most from
    the current one; on the paper's ring of an odd N this is the star (each station joined to the one
    across the ring). Closing the cycle gives N interstation motions, each station in two.
    """
    angles = interstation_angles(np.asarray(robot_poses, dtype=float))
    order, left = [0], set(range(1, len(angles)))
    while left:
        here = order[-1]
        nxt = max(sorted(left), key=lambda j: angles[here, j])
        order.append(nxt)
        left.remove(nxt)
    return np.asarray(order, dtype=int)


@dataclass
class TsaiLenzPrediction:
    """Tsai & Lenz's predicted RMS error of X (:func:`predict_tsai_lenz`).

    Attributes:
        rotation_rad: ``sigma_Rcg``, eq. 29 (rad, RMS magnitude of the rotation error of X).
        translation_m: ``sigma_Tcg``: eq. 31 per motion (with its best-spread partner), RMS, times ``sqrt(3 / N)`` (m).
        n_stations: N; order: the star-drawing order of the stations (``(N,)``).
        noise: the noise model the formulas were given.
    """

    rotation_rad: float
    translation_m: float
    n_stations: int
    order: np.ndarray
    noise: NoiseModel

    def to_dict(self) -> dict:
        """JSON form (mrad, mm); None for a figure the geometry leaves unbounded (parallel axes, no rotation)."""
        def finite(value):
            return float(value) if np.isfinite(value) else None

        return {"rotation_mrad": finite(self.rotation_rad * 1e3), "translation_mm": finite(self.translation_m * 1e3),
                "stations": self.n_stations, "equations": EQUATIONS}


def _two_motion_geometry(motion_a, motion_b):
    """theta12, theta23, angle(P_g12, P_g23), cond(A) of two robot-side interstation motions ``(4, 4)``."""
    theta12, theta23 = float(rotation_angle(motion_a[:3, :3])), float(rotation_angle(motion_b[:3, :3]))
    p12, p23 = modified_rodrigues_from_matrix(motion_a[:3, :3]), modified_rodrigues_from_matrix(motion_b[:3, :3])
    cosine = np.dot(p12, p23) / max(np.linalg.norm(p12) * np.linalg.norm(p23), 1e-300)
    axis_angle = float(np.arccos(np.clip(cosine, -1.0, 1.0)))
    a = np.vstack([motion_a[:3, :3] - np.eye(3), motion_b[:3, :3] - np.eye(3)])  # the coefficients of eq. 15
    singular = np.linalg.svd(a, compute_uv=False)
    cond_a = float(singular[0] / singular[-1]) if singular[-1] > 0 else float("inf")
    return theta12, theta23, axis_angle, cond_a


def predict_tsai_lenz(gripper2base, target2cam, setup: str, noise: NoiseModel) -> TsaiLenzPrediction:
    """Tsai & Lenz's predicted RMS error of X for these stations and this noise (module docstring).

    Args:
        gripper2base, target2cam: ``(N, 4, 4)`` the stations X is solved on (m).
        setup: ``"eye-in-hand"`` or ``"eye-to-hand"`` (the robot side is ``inv(gripper2base)`` for the latter).
        noise: the per-station noise (RMS magnitudes).

    Raises:
        BadInputError: fewer than :data:`MIN_STATIONS` stations.
    """
    g = robot_side(np.asarray(gripper2base, dtype=float), setup)
    c = np.asarray(target2cam, dtype=float)
    n = len(g)
    if n < MIN_STATIONS:
        raise BadInputError(f"Tsai & Lenz's error formulas need at least {MIN_STATIONS} stations, got {n}")
    order = star_cycle(g)
    following = np.roll(order, -1)
    # the camera's interstation rotations H_cij = H_cj H_ci^-1 (eq. 7), as P_cij (eq. 9)
    c_ij = c[following, :3, :3] @ np.swapaxes(c[order, :3, :3], 1, 2)
    p_c = modified_rodrigues_from_matrix(c_ij)
    rotation = rotation_error_redundant(interstation_sigma(noise.robot_rotation_rad),
                                        interstation_sigma(noise.camera_rotation_rad), p_c)
    g_ij = invert(g[following]) @ g[order]  # H_gij = H_gj^-1 H_gi (eq. 6)
    axes = modified_rodrigues_from_matrix(g_ij[:, :3, :3])
    axes = axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-300)
    moves = np.linalg.norm(g[order, :3, 3] - g[following, :3, 3], axis=1)
    bounds = []
    for k in range(n):
        # eq. 31 takes two motions: this one and the one whose axis is farthest from parallel to it
        partner = int(np.argmin(np.abs(axes @ axes[k])))
        theta12, theta23, axis_angle, cond_a = _two_motion_geometry(g_ij[k], g_ij[partner])
        distance = float(np.linalg.norm(c[order[k], :3, 3]))  # |T_c1|: the target's origin seen from the camera
        bounds.append(translation_error_three_stations(noise, theta12, theta23, axis_angle, distance, moves[k],
                                                       moves[partner], cond_a))
    bounds = np.asarray(bounds)
    translation = float(np.sqrt(np.mean(bounds**2)) * np.sqrt(MIN_STATIONS / n))
    return TsaiLenzPrediction(rotation, translation, n, order, noise)
