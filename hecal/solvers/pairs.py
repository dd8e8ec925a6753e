"""Station-pair selection for the closed-form solvers (Tsai & Lenz 1989, Sec. III-B, Fig. 6).

Accuracy grows with the interstation rotation angle (error ~ 1 / angle) and with the angle between
interstation rotation axes (error ~ 1 / sin). On a ring of stations, joining each station to the
one across the ring ("star drawing") gives every pair a large angle and spreads the axes round the
ring; :func:`select_pairs` generalises that to any layout.
"""

from __future__ import annotations

import numpy as np

from hecal.se3 import quaternion_xyzw_from_matrix, rotvec_from_matrix

#: Interstation rotations closer than this to a half-turn are left out: their axis sign is
#: arbitrary under noise, which breaks Tsai's eq. (12) (the 180-degree exception).
MAX_PAIR_ANGLE = np.radians(170.0)


def interstation_angles(robot_poses: np.ndarray) -> np.ndarray:
    """``(N, N)`` rotation angles (rad) between robot-side station orientations.

    Uses ``|q_i . q_j| = cos(theta_ij / 2)``, so it costs one ``(N, 4) @ (4, N)`` product.
    """
    q = quaternion_xyzw_from_matrix(robot_poses[:, :3, :3])
    return 2.0 * np.arccos(np.clip(np.abs(q @ q.T), 0.0, 1.0))


def select_pairs(robot_poses: np.ndarray, partners: int = 2, min_angle: float = 1e-3) -> np.ndarray:
    """Station pairs ``(P, 2)`` for Tsai's equations: each station joined to its ``partners``
    farthest stations in rotation (below :data:`MAX_PAIR_ANGLE`), duplicates removed.

    On a ring this is the star drawing of Tsai & Lenz Fig. 6. If the chosen pairs' rotation axes
    all lie close to one direction, the pair whose axis is most perpendicular to it is added, so
    the axes span at least two directions whenever the stations allow it.
    """
    n = len(robot_poses)
    angles = interstation_angles(robot_poses)
    usable = (angles > min_angle) & (angles < MAX_PAIR_ANGLE)
    score = np.where(usable, angles, -1.0)
    k = min(partners, n - 1)
    partner_idx = np.argsort(-score, axis=1)[:, :k]
    rows = np.repeat(np.arange(n), k)
    cols = partner_idx.ravel()
    keep = score[rows, cols] > 0
    pairs = np.unique(np.sort(np.stack([rows[keep], cols[keep]], axis=1), axis=1), axis=0)
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    return _with_second_axis_direction(robot_poses, pairs, usable)


def _with_second_axis_direction(robot_poses, pairs, usable) -> np.ndarray:
    axes = _pair_axes(robot_poses, pairs)
    u, s, vt = np.linalg.svd(axes, full_matrices=False)
    if len(s) > 1 and s[1] > 0.2 * s[0]:
        return pairs
    candidates = np.argwhere(np.triu(usable, k=1))
    if len(candidates) == 0:
        return pairs
    if len(candidates) > 20000:
        candidates = candidates[np.linspace(0, len(candidates) - 1, 20000).astype(int)]
    cand_axes = _pair_axes(robot_poses, candidates)
    off_axis = np.linalg.norm(cand_axes - (cand_axes @ vt[0])[:, None] * vt[0], axis=1)
    best = candidates[np.argmax(off_axis)]
    return np.unique(np.vstack([pairs, best]), axis=0)


def _pair_axes(robot_poses, pairs) -> np.ndarray:
    """Interstation rotation vectors (rad) of the robot-side motions of ``pairs``."""
    ri = robot_poses[pairs[:, 0], :3, :3]
    rj = robot_poses[pairs[:, 1], :3, :3]
    return rotvec_from_matrix(np.swapaxes(rj, 1, 2) @ ri)
