"""From station poses to the relative motions of AX = XB.

Station ``i`` has the robot flange pose ``gripper2base[i]`` and the measured target pose
``target2cam[i]``. With the *robot-side* pose ``M_i`` (``gripper2base`` for eye-in-hand,
``inv(gripper2base)`` = ``base2gripper`` for eye-to-hand, docs/conventions.md), every pair of stations
``(i, j)`` gives one motion pair

* ``A_ij = inv(M_j) @ M_i`` (robot side: gripper frame for eye-in-hand, base frame for eye-to-hand),
* ``B_ij = target2cam[j] @ inv(target2cam[i])`` (camera frame),

with ``A_ij X = X B_ij`` and ``X`` = ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand).
The fixed transform on the other side of the loop, ``Y = M_i X target2cam[i]``, is
``target2base`` (eye-in-hand) or ``target2gripper`` (eye-to-hand).
"""

from __future__ import annotations

import numpy as np

from hecal.errors import BadInputError
from hecal.geometry.se3 import invert
from hecal.geometry.setups import EYE_IN_HAND, EYE_TO_HAND, FRAMES, SETUPS  # noqa: F401  (re-exported)


def check_setup(setup: str) -> str:
    """Return ``setup`` if it is one of :data:`SETUPS`, else raise a one-line error."""
    if setup not in SETUPS:
        raise BadInputError(f"setup {setup!r} is unknown: use 'eye-in-hand' or 'eye-to-hand'")
    return setup


def other_setup(setup: str) -> str:
    """The setup that is not ``setup`` (what a wrong ``--setup`` was meant to be)."""
    return EYE_TO_HAND if check_setup(setup) == EYE_IN_HAND else EYE_IN_HAND


def robot_side(gripper2base: np.ndarray, setup: str) -> np.ndarray:
    """The robot-side station poses ``M`` ``(N, 4, 4)``: ``gripper2base`` or ``base2gripper``."""
    return gripper2base if check_setup(setup) == EYE_IN_HAND else invert(gripper2base)


def relative_motions(robot_poses: np.ndarray, target2cam: np.ndarray, pairs) -> tuple:
    """Motion pairs ``(A, B)``, each ``(P, 4, 4)``, for station index pairs ``pairs`` ``(P, 2)``.

    ``robot_poses`` are the robot-side poses ``M`` of :func:`robot_side`.
    """
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    a = invert(robot_poses[j]) @ robot_poses[i]
    b = target2cam[j] @ invert(target2cam[i])
    return a, b


#: Up to this many stations every pair is used; above it, a spread of partners per station (O(N)).
ALL_PAIRS_UP_TO = 60


def station_pairs(n_stations: int, partners: int) -> np.ndarray:
    """Every pair up to :data:`ALL_PAIRS_UP_TO` stations, else :func:`spread_pairs` with ``partners``."""
    return all_pairs(n_stations) if n_stations <= ALL_PAIRS_UP_TO else spread_pairs(n_stations, partners)


def all_pairs(n_stations: int) -> np.ndarray:
    """Every station pair ``(i, j)`` with ``i < j``, shape ``(N (N - 1) / 2, 2)``."""
    i, j = np.triu_indices(n_stations, k=1)
    return np.stack([i, j], axis=1)


def spread_pairs(n_stations: int, partners: int) -> np.ndarray:
    """About ``partners`` pairs per station, spread over the whole index range (for large N).

    Station ``i`` is paired with ``i + k * N / (partners + 1)``: every station takes part and the
    pairs span near and far stations alike, without the O(N^2) cost of :func:`all_pairs`.
    """
    if n_stations - 1 <= partners:
        return all_pairs(n_stations)
    offsets = np.unique(
        np.round(np.arange(1, partners + 1) * n_stations / (partners + 1)).astype(int)
    )
    offsets = offsets[(offsets > 0) & (offsets < n_stations)]
    i = np.repeat(np.arange(n_stations), len(offsets))
    j = (i + np.tile(offsets, n_stations)) % n_stations
    return unique_pairs(np.stack([i, j], axis=1), n_stations)


def unique_pairs(pairs: np.ndarray, n_stations: int) -> np.ndarray:
    """Pairs ``(P, 2)`` as ``i < j``, each once, sorted (an integer key instead of a row sort)."""
    pairs = np.sort(np.asarray(pairs, dtype=int).reshape(-1, 2), axis=1)
    keys = np.unique(pairs[:, 0] * n_stations + pairs[:, 1])
    return np.stack([keys // n_stations, keys % n_stations], axis=1)


def flange_poses(cam2target: np.ndarray, hand_eye: np.ndarray, fixed: np.ndarray, setup: str) -> np.ndarray:
    """``gripper2base`` ``(..., 4, 4)`` at which the camera sees the target from ``cam2target``
    (``hand_eye`` X and ``fixed`` Y of ``setup``, docs/conventions.md)."""
    if setup == EYE_IN_HAND:  # target2base = gripper2base @ cam2gripper @ target2cam
        return fixed @ cam2target @ invert(hand_eye)
    return hand_eye @ invert(cam2target) @ invert(fixed)  # target2base = cam2base @ target2cam


def views_of(gripper2base: np.ndarray, hand_eye: np.ndarray, fixed: np.ndarray, setup: str) -> np.ndarray:
    """The ``cam2target`` ``(..., 4, 4)`` a flange pose gives (the inverse of :func:`flange_poses`)."""
    if setup == EYE_IN_HAND:
        return invert(fixed) @ gripper2base @ hand_eye
    return invert(fixed) @ invert(gripper2base) @ hand_eye
