"""Synthetic station sets with a known answer, for tests and benchmarks.

:func:`tsai_lenz_ring` is the simulation setup of Tsai & Lenz (1989, Sec. IV-A): the camera starts
above the target at distance ``|T_c|``; station ``k`` is that pose rotated by ``tilt`` about an axis
through the target origin, lying in the target plane, at azimuth ``360 k / N`` degrees.
All transforms follow docs/conventions.md: ``(N, 4, 4)`` arrays named ``src2dst``, metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hecal.geometry.motions import EYE_IN_HAND, check_setup
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec

INCH = 0.0254

#: A fixed, generic true hand-eye transform (|t| = 9.5 in, Tsai & Lenz's |T_cg|).
DEFAULT_CAM2GRIPPER = make_transform(
    matrix_from_rotvec([0.35, -0.25, 1.1]),
    np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74]) * 9.5 * INCH,
)
#: Where the target lies in the base frame (eye-in-hand), or the camera (eye-to-hand).
DEFAULT_TARGET2BASE = make_transform(matrix_from_rotvec([0.0, 0.0, 0.4]), [0.55, 0.1, 0.02])
DEFAULT_CAM2BASE = make_transform(matrix_from_rotvec([2.6, 0.4, -0.3]), [0.9, -0.5, 0.8])
DEFAULT_TARGET2GRIPPER = make_transform(matrix_from_rotvec([0.1, 3.0, 0.2]), [0.02, -0.01, 0.12])


@dataclass
class SyntheticStations:
    """Measured station poses plus the truth they were made from.

    Attributes:
        gripper2base: ``(N, 4, 4)`` measured flange poses (m).
        target2cam: ``(N, 4, 4)`` measured target poses (m).
        truth: ``(4, 4)`` true ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand).
        fixed: ``(4, 4)`` true ``target2base`` (eye-in-hand) or ``target2gripper`` (eye-to-hand).
        setup: ``"eye-in-hand"`` or ``"eye-to-hand"``.
        gripper2base_true / target2cam_true: the noise-free poses.
    """

    gripper2base: np.ndarray
    target2cam: np.ndarray
    truth: np.ndarray
    fixed: np.ndarray
    setup: str
    gripper2base_true: np.ndarray
    target2cam_true: np.ndarray


def perturb(a2b: np.ndarray, rotation_sigma: float, translation_sigma: float, rng) -> np.ndarray:
    """Add noise to transforms ``(N, 4, 4)``: ``R Exp(omega)``, ``t + v``; sigmas are RMS magnitudes."""
    n = len(a2b)
    omega = rng.normal(scale=rotation_sigma / np.sqrt(3.0), size=(n, 3))
    v = rng.normal(scale=translation_sigma / np.sqrt(3.0), size=(n, 3))
    return make_transform(a2b[:, :3, :3] @ matrix_from_rotvec(omega), a2b[:, :3, 3] + v)


def stations_from_views(
    cam2target: np.ndarray,
    setup: str = EYE_IN_HAND,
    noise: NoiseModel | None = None,
    rng=None,
    truth: np.ndarray | None = None,
    fixed: np.ndarray | None = None,
) -> SyntheticStations:
    """Stations whose camera sees the target from the views ``cam2target`` ``(N, 4, 4)``."""
    check_setup(setup)
    rng = np.random.default_rng(rng)
    target2cam = invert(cam2target)
    if setup == EYE_IN_HAND:
        truth = DEFAULT_CAM2GRIPPER if truth is None else truth
        fixed = DEFAULT_TARGET2BASE if fixed is None else fixed
        # target2base = gripper2base @ cam2gripper @ target2cam
        gripper2base = fixed @ cam2target @ invert(truth)
    else:
        truth = DEFAULT_CAM2BASE if truth is None else truth
        fixed = DEFAULT_TARGET2GRIPPER if fixed is None else fixed
        # target2gripper = base2gripper @ cam2base @ target2cam
        gripper2base = truth @ target2cam @ invert(fixed)
    measured_g, measured_c = gripper2base, target2cam
    if noise is not None:
        measured_g = perturb(gripper2base, noise.robot_rotation_rad, noise.robot_translation_m, rng)
        measured_c = perturb(target2cam, noise.camera_rotation_rad, noise.camera_translation_m, rng)
    return SyntheticStations(measured_g, measured_c, truth, fixed, setup, gripper2base, target2cam)


def ring_views(n_stations: int, tilt_rad: float, distance_m: float = 6.65 * INCH) -> np.ndarray:
    """Tsai & Lenz's ring of views ``(N, 4, 4)`` ``cam2target`` (Sec. IV-A).

    Target frames are OpenCV's board frames: x right, y down, z into the board, so a camera sees
    the printed side from negative z. ``C0`` looks straight at the target origin from
    ``distance_m`` on that side, its axes parallel to the target's;
    view ``k`` is ``C0`` rotated by ``tilt_rad`` about the in-plane axis at azimuth ``2 pi k / N``.
    """
    c0 = make_transform(np.eye(3), [0.0, 0.0, -distance_m])
    azimuth = 2.0 * np.pi * np.arange(n_stations) / n_stations
    axes = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros_like(azimuth)], axis=1)
    tilt = make_transform(matrix_from_rotvec(axes * tilt_rad), np.zeros((n_stations, 3)))
    return tilt @ c0


def tsai_lenz_ring(
    n_stations: int,
    tilt_rad: float,
    noise: NoiseModel | None = None,
    rng=None,
    setup: str = EYE_IN_HAND,
    distance_m: float = 6.65 * INCH,
) -> SyntheticStations:
    """Tsai & Lenz's simulation setup (Sec. IV-A) with optional noise (``NoiseModel``)."""
    return stations_from_views(ring_views(n_stations, tilt_rad, distance_m), setup, noise, rng)


def random_views(
    n_stations: int,
    rng=None,
    max_tilt_rad: float = np.radians(35),
    distance_m: tuple[float, float] = (0.3, 0.6),
) -> np.ndarray:
    """Random views ``(N, 4, 4)`` ``cam2target`` of a target: tilt up to ``max_tilt_rad``,
    any azimuth, any roll about the optical axis, distance in ``distance_m``."""
    rng = np.random.default_rng(rng)
    views = []
    for _ in range(n_stations):
        distance = rng.uniform(*distance_m)
        roll = make_transform(matrix_from_rotvec([0.0, 0.0, rng.uniform(-np.pi, np.pi)]), [0, 0, 0])
        c0 = make_transform(np.eye(3), [0.0, 0.0, -distance]) @ roll
        azimuth = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        tilt = make_transform(matrix_from_rotvec(axis * rng.uniform(0, max_tilt_rad)), [0, 0, 0])
        views.append(tilt @ c0)
    return np.stack(views)


def random_stations(
    n_stations: int,
    setup: str = EYE_IN_HAND,
    noise: NoiseModel | None = None,
    rng=None,
) -> SyntheticStations:
    """A generic random station set (see :func:`random_views`) with optional noise."""
    rng = np.random.default_rng(rng)
    return stations_from_views(random_views(n_stations, rng), setup, noise, rng)
