"""Screw decomposition of rigid motions (Chen 1991, eqs. 4-10).

Every rigid motion ``(R, t)`` with rotation angle ``theta > 0`` is a screw: a rotation by
``theta`` about the axis line ``L = {c + k n}`` followed by a translation ``d`` along ``n``.
With ``t_perp = t - (t . n) n``:

* ``d = t . n`` (the pitch times the angle),
* ``c = (t_perp + n x t_perp cot(theta/2)) / 2`` (eq. 10), the point of ``L`` closest to the
  origin of the frame the motion is expressed in, so ``c . n = 0``.

A pure translation (``theta = 0``) has no axis; a half-turn (``theta = pi``) has an axis whose
direction sign is arbitrary. Screws are batched: all arrays carry a leading motion index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hecal.geometry.se3 import make_transform, matrix_from_rotvec, rotvec_from_matrix


@dataclass(frozen=True)
class Screws:
    """Screw parameters of ``M`` motions.

    Attributes:
        theta: ``(M,)`` rotation angle in [0, pi] (rad).
        n: ``(M, 3)`` unit axis direction (the rotation-vector direction; arbitrary for theta = 0).
        d: ``(M,)`` translation along the axis (m).
        c: ``(M, 3)`` point of the axis line closest to the frame origin (m); zero for theta = 0.
    """

    theta: np.ndarray
    n: np.ndarray
    d: np.ndarray
    c: np.ndarray

    def __len__(self) -> int:
        return len(self.theta)


def screws_from_transforms(motions, min_angle: float = 1e-9) -> Screws:
    """Screw decomposition (Chen eqs. 4-10) of motions ``(M, 4, 4)`` (or one ``(4, 4)``).

    Motions with ``theta < min_angle`` (rad) are treated as pure translations: ``n`` is then the
    translation direction (or z for no motion at all), ``d = |t|`` and ``c = 0``.
    """
    motions = np.asarray(motions, dtype=float).reshape(-1, 4, 4)
    rotvec = rotvec_from_matrix(motions[:, :3, :3])
    t = motions[:, :3, 3]
    theta = np.linalg.norm(rotvec, axis=1)
    rotating = theta >= min_angle
    n = np.zeros_like(rotvec)
    n[rotating] = rotvec[rotating] / theta[rotating, None]
    tnorm = np.linalg.norm(t, axis=1)
    moving = ~rotating & (tnorm > 0)
    n[moving] = t[moving] / tnorm[moving, None]
    n[~rotating & ~moving] = (0.0, 0.0, 1.0)
    d = np.einsum("ij,ij->i", t, n)
    t_perp = t - d[:, None] * n
    cot_half = np.zeros_like(theta)
    cot_half[rotating] = 1.0 / np.tan(theta[rotating] / 2.0)
    c = 0.5 * (t_perp + np.cross(n, t_perp) * cot_half[:, None])
    c[~rotating] = 0.0
    return Screws(theta=theta, n=n, d=d, c=c)


def transforms_from_screws(screws: Screws) -> np.ndarray:
    """Inverse of :func:`screws_from_transforms`: ``t = (I - R) c + d n``, shape ``(M, 4, 4)``."""
    rotation = matrix_from_rotvec(screws.n * screws.theta[:, None])
    c = np.asarray(screws.c, dtype=float)
    t = c - np.einsum("mij,mj->mi", rotation, c) + screws.d[:, None] * screws.n
    return make_transform(rotation, t)


def line_distance(c1, n1, c2, n2) -> np.ndarray:
    """Shortest distance (m) between lines ``c1 + k n1`` and ``c2 + k n2`` (batched ``(..., 3)``)."""
    c1, n1, c2, n2 = (np.asarray(a, dtype=float) for a in (c1, n1, c2, n2))
    cross = np.cross(n1, n2)
    sin = np.linalg.norm(cross, axis=-1)
    dc = c2 - c1
    skew_dist = np.abs(np.einsum("...i,...i->...", dc, cross)) / np.where(sin > 1e-12, sin, 1.0)
    along = np.einsum("...i,...i->...", dc, n1)
    parallel_dist = np.linalg.norm(dc - along[..., None] * n1, axis=-1)
    return np.where(sin > 1e-6, skew_dist, parallel_dist)


def axis_angle_between(n1, n2) -> np.ndarray:
    """Angle (rad, in [0, pi/2]) between axis directions, ignoring their sign (lines, not vectors)."""
    dot = np.abs(np.einsum("...i,...i->...", np.asarray(n1), np.asarray(n2)))
    return np.arccos(np.clip(dot, 0.0, 1.0))
