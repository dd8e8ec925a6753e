"""Station-pair selection (Tsai & Lenz 1989, Sec. III-B, Fig. 6).

Accuracy grows with the interstation rotation angle (error ~ 1 / angle) and with the angle between
interstation rotation axes (error ~ 1 / sin). On a ring of stations, joining each station to the
one across the ring ("star drawing") gives every pair a large angle and spreads the axes round the
ring. Two selections, for two uses:

* :func:`usable_pairs`: the pairs the closed-form solvers use by default: every pair whose rotation
  carries an axis, up to :data:`~hecal.geometry.motions.ALL_PAIRS_UP_TO` stations (measured: no
  subset does better), else O(N) star-drawn and spread partners;
* :func:`partner_pairs`: a few partners per station (the star drawing generalised to any layout:
  the largest rotation, then rotations about axes far from those chosen), the short list a plan
  file names.
"""

from __future__ import annotations

import numpy as np

from hecal.geometry.motions import ALL_PAIRS_UP_TO, all_pairs, spread_pairs, unique_pairs
from hecal.geometry.se3 import quaternion_xyzw_from_matrix, rotation_angle, rotvec_from_matrix

#: Interstation rotations closer than this to a half-turn are left out: their axis sign is
#: arbitrary under noise, which breaks Tsai's eq. (12) (the 180-degree exception).
MAX_PAIR_ANGLE = np.radians(170.0)


def interstation_angles(robot_poses: np.ndarray) -> np.ndarray:
    """``(N, N)`` rotation angles (rad) between robot-side station orientations.

    Uses ``|q_i . q_j| = cos(theta_ij / 2)``, so it costs one ``(N, 4) @ (4, N)`` product.
    """
    q = quaternion_xyzw_from_matrix(robot_poses[:, :3, :3])
    return 2.0 * np.arccos(np.clip(np.abs(q @ q.T), 0.0, 1.0))


def usable_pairs(
    robot_poses: np.ndarray, partners: int = 1, spread: int = 4, min_angle: float = 1e-3
) -> np.ndarray:
    """Station pairs ``(P, 2)`` for Tsai's equations: every usable pair, thinned to O(N) for large N.

    Pairs whose interstation rotation is too small to carry an axis (``min_angle``, rad) or too
    close to a half-turn (:data:`MAX_PAIR_ANGLE`) are left out. Up to :data:`ALL_PAIRS_UP_TO`
    stations every other pair is kept: measured on Tsai & Lenz's ring (benchmarks/accuracy.py),
    no subset of them gave a smaller error than all of them. Above it, each station is joined to
    its ``partners`` farthest stations in rotation (the star drawing of Tsai & Lenz Fig. 6) and to
    ``spread`` stations spread over the index range, so the cost stays O(N).

    If the chosen pairs' rotation axes all lie close to one direction, the pair whose axis is most
    perpendicular to it is added, so the axes span two directions whenever the stations allow it.
    """
    n = len(robot_poses)
    if n <= ALL_PAIRS_UP_TO:
        angles = interstation_angles(robot_poses)
        pairs = np.argwhere(np.triu((angles > min_angle) & (angles < MAX_PAIR_ANGLE), k=1))
    else:
        pairs = _sparse_pairs(robot_poses, partners, spread, min_angle)
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    return _with_second_axis_direction(robot_poses, pairs, min_angle)


def partner_pairs(robot_poses: np.ndarray, partners: int = 2) -> np.ndarray:
    """A few station pairs ``(P, 2)`` (``i < j``, sorted) in which every station takes part: for
    every station, the partner with the largest interstation rotation, then ``partners - 1`` more
    that add the most rotation about an axis far from those already chosen (``theta sin(axis
    angle)``). O(N^2); ``robot_poses`` are the robot-side poses ``(N, 4, 4)``."""
    pairs = all_pairs(len(robot_poses))
    motions = np.swapaxes(robot_poses[pairs[:, 1], :3, :3], 1, 2) @ robot_poses[pairs[:, 0], :3, :3]
    theta = rotation_angle(motions)
    axes = rotvec_from_matrix(motions) / np.maximum(theta, 1e-12)[:, None]
    chosen = set()
    for k in range(len(robot_poses)):
        mine = np.flatnonzero((pairs == k).any(axis=1))
        picked = []
        for _ in range(min(partners, len(mine))):
            if not picked:
                score = theta[mine]
            else:
                sines = np.array([[np.linalg.norm(np.cross(axes[m], axes[p])) for p in picked] for m in mine])
                score = theta[mine] * sines.min(axis=1)
                score[np.isin(mine, picked)] = -1
            picked.append(int(mine[int(np.argmax(score))]))
        chosen.update(picked)
    return pairs[sorted(chosen)]


def _sparse_pairs(robot_poses, partners: int, spread: int, min_angle: float) -> np.ndarray:
    """O(N) pairs: ``spread`` partners per station spread over the indices, plus each station's
    ``partners`` farthest in rotation among 64 evenly spread candidates (the star drawing)."""
    n = len(robot_poses)
    q = quaternion_xyzw_from_matrix(robot_poses[:, :3, :3])
    candidates = np.unique(np.linspace(1, n - 1, min(64, n - 1)).astype(int))
    others = (np.arange(n)[:, None] + candidates[None, :]) % n
    cos_half = np.abs(np.einsum("ik,ijk->ij", q, q[others]))  # cos(theta_ij / 2)
    cos_half[cos_half < np.cos(MAX_PAIR_ANGLE / 2)] = 2.0
    pick = np.argmin(cos_half, axis=1)[:, None] if partners == 1 else np.argsort(cos_half, axis=1)[:, :partners]
    star = np.stack([np.repeat(np.arange(n), partners), np.take_along_axis(others, pick, 1).ravel()], 1)
    pairs = unique_pairs(np.vstack([star, spread_pairs(n, spread)]), n)
    cos_pair = np.abs(np.einsum("ik,ik->i", q[pairs[:, 0]], q[pairs[:, 1]]))
    theta = 2 * np.arccos(np.clip(cos_pair, 0.0, 1.0))
    return pairs[(theta > min_angle) & (theta < MAX_PAIR_ANGLE)]


def _with_second_axis_direction(robot_poses, pairs, min_angle) -> np.ndarray:
    sample = pairs[np.linspace(0, len(pairs) - 1, min(len(pairs), 500)).astype(int)]
    axes = _pair_axes(robot_poses, sample)
    _, s, vt = np.linalg.svd(axes, full_matrices=False)
    if len(s) > 1 and s[1] > 0.2 * s[0]:
        return pairs
    angles = interstation_angles(robot_poses)
    candidates = np.argwhere(np.triu((angles > min_angle) & (angles < MAX_PAIR_ANGLE), k=1))
    if len(candidates) > 20000:
        candidates = candidates[np.linspace(0, len(candidates) - 1, 20000).astype(int)]
    cand_axes = _pair_axes(robot_poses, candidates)
    off_axis = np.linalg.norm(cand_axes - (cand_axes @ vt[0])[:, None] * vt[0], axis=1)
    best = candidates[np.argmax(off_axis)]
    return unique_pairs(np.vstack([pairs, best]), len(robot_poses))


def _pair_axes(robot_poses, pairs) -> np.ndarray:
    """Interstation rotation vectors (rad) of the robot-side motions of ``pairs``."""
    ri = robot_poses[pairs[:, 0], :3, :3]
    rj = robot_poses[pairs[:, 1], :3, :3]
    return rotvec_from_matrix(np.swapaxes(rj, 1, 2) @ ri)
