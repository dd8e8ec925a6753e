"""Station plans: where the flange goes so the camera sees the target from well-spread views.

:func:`default_plan` is the plan ``hecal handeye`` uses when none is given: Tsai & Lenz's ring
(views tilted about in-plane axes through the target origin, 360/N degrees apart; Sec. IV-A) with
two additions that cost nothing in visibility: the tilt alternates between two values, and the
camera rolls about its optical axis by alternating angles, which adds interstation rotation about
a third axis (larger angles and better spread axes, Tsai & Lenz Sec. III-B). Every view is checked
to show the whole target with a margin, and pulled back until it does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from hecal.errors import BadInputError, BadInputFileError
from hecal.motions import EYE_IN_HAND, SETUPS, check_setup
from hecal.se3 import (
    check_transform,
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    rotvec_from_matrix,
    transform_from_pose_vector,
)
from hecal.targets import TargetSpec

PLAN_SCHEMA_VERSION = 1


@dataclass
class Plan:
    """An ordered list of stations.

    Attributes:
        gripper2base: ``(N, 4, 4)`` flange poses to visit (m).
        cam2target: ``(N, 4, 4)`` the views they give, with the nominal hand-eye transform.
        setup: ``eye-in-hand`` or ``eye-to-hand``.
    """

    gripper2base: np.ndarray
    cam2target: np.ndarray
    setup: str

    def __len__(self) -> int:
        return len(self.gripper2base)

    @property
    def target2cam(self) -> np.ndarray:
        return invert(self.cam2target)


def ring_with_roll(n_stations: int, distance_m: float, tilts_rad=(np.radians(22), np.radians(34)),
                   rolls_rad=(np.radians(45), np.radians(-45))) -> np.ndarray:
    """``(N, 4, 4)`` ``cam2target`` views: the camera on the target's -z side looking at its origin."""
    views = []
    for k in range(n_stations):
        azimuth = 2 * np.pi * k / n_stations
        axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        roll = make_transform(matrix_from_rotvec([0.0, 0.0, rolls_rad[k % len(rolls_rad)]]), np.zeros(3))
        base = make_transform(np.eye(3), [0.0, 0.0, -distance_m]) @ roll
        tilt = make_transform(matrix_from_rotvec(axis * tilts_rad[k % len(tilts_rad)]), np.zeros(3))
        views.append(tilt @ base)
    return np.stack(views)


def target_in_view(target: TargetSpec, target2cam, camera_matrix, dist_coeffs, image_size,
                   margin_px: float = 20.0) -> bool:
    """Whether the whole pattern (its four outer corners) projects inside the image with a margin."""
    lo, hi = target.pattern_bounds_opencv
    corners = target.opencv_to_target(np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0],
                                                [lo[0], hi[1], 0]], dtype=float))
    in_cam = corners @ target2cam[:3, :3].T + target2cam[:3, 3]
    if np.any(in_cam[:, 2] <= 0.05):
        return False
    proj, _ = cv2.projectPoints(corners, rotvec_from_matrix(target2cam[:3, :3]), target2cam[:3, 3],
                                np.asarray(camera_matrix, float), np.asarray(dist_coeffs, float))
    p = proj.reshape(-1, 2)
    w, h = image_size
    return bool(np.all((p >= margin_px) & (p <= [w - 1 - margin_px, h - 1 - margin_px])))


def default_plan(n_stations: int, setup: str, hand_eye, fixed, target: TargetSpec, intrinsics,
                 distance_m: float = 0.4) -> Plan:
    """The default plan for ``n_stations`` stations.

    Args:
        hand_eye: nominal ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand), 4x4 (m).
        fixed: nominal ``target2base`` (eye-in-hand) or ``target2gripper`` (eye-to-hand).
        target, intrinsics: the target and the camera (``CameraIntrinsics``) for the view check.
        distance_m: camera-target distance to start from; views that do not show the whole target
            are pulled back by 5 % steps (up to 2x).
    """
    check_setup(setup)
    if n_stations < 3:
        raise BadInputError(f"{n_stations} stations: a plan needs at least 3 (10 to 20 is typical)")
    views = []
    for view in ring_with_roll(n_stations, distance_m):
        for scale in np.arange(1.0, 2.0001, 0.05):
            pulled = view.copy()
            pulled[:3, 3] = view[:3, 3] * scale
            if target_in_view(target, invert(pulled), intrinsics.camera_matrix, intrinsics.dist_coeffs,
                              intrinsics.image_size):
                views.append(pulled)
                break
        else:
            raise BadInputError(
                f"the target ({target.describe()}) does not fit the {intrinsics.image_size[0]}x"
                f"{intrinsics.image_size[1]} image even at {2 * distance_m:.2f} m: use a smaller target or a wider lens"
            )
    views = np.stack(views)
    if setup == EYE_IN_HAND:
        gripper2base = fixed @ views @ invert(hand_eye)  # target2base @ cam2target @ gripper2cam
    else:
        gripper2base = hand_eye @ invert(views) @ invert(fixed)  # cam2base @ target2cam @ gripper2target
    return Plan(gripper2base, views, setup)


def save_plan(path, plan: Plan) -> Path:
    """Write a plan as YAML: ``schema_version``, ``setup``, ``stations`` (flange pose vectors in the
    base: x, y, z in m, rx, ry, rz rotation vector in rad, one list per station)."""
    path = Path(path)
    data = {
        "schema_version": PLAN_SCHEMA_VERSION,
        "setup": plan.setup,
        "stations_gripper2base_m_rad": [[round(float(v), 9) for v in row]
                                        for row in pose_vector_from_transform(plan.gripper2base)],
    }
    path.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None), encoding="utf-8")
    return path


def load_plan(path) -> Plan:
    """Read a plan written by :func:`save_plan` (or by hand); errors name the file and station."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInputFileError(f"{path}: plan not found") from None
    except (OSError, yaml.YAMLError) as exc:
        raise BadInputFileError(f"{path}: not a readable YAML plan ({exc})") from None
    if not isinstance(data, dict) or "stations_gripper2base_m_rad" not in data:
        raise BadInputFileError(f"{path}: a plan needs stations_gripper2base_m_rad: a list of [x, y, z, rx, ry, rz]")
    version = data.get("schema_version", PLAN_SCHEMA_VERSION)
    if not isinstance(version, int) or version > PLAN_SCHEMA_VERSION:
        raise BadInputFileError(f"{path}: plan schema {version!r} is newer than this hecal reads "
                                f"({PLAN_SCHEMA_VERSION}): upgrade hecal")
    setup = data.get("setup", EYE_IN_HAND)
    if setup not in SETUPS:
        raise BadInputFileError(f"{path}: setup {setup!r} is unknown: use eye-in-hand or eye-to-hand")
    stations = []
    for k, row in enumerate(data["stations_gripper2base_m_rad"]):
        if not isinstance(row, list) or len(row) != 6 or not all(isinstance(v, (int, float)) for v in row):
            raise BadInputFileError(f"{path}: station {k} must be six numbers [x, y, z, rx, ry, rz] (m, rad)")
        try:
            stations.append(check_transform(transform_from_pose_vector(row), "station", k))
        except BadInputError as exc:
            raise BadInputFileError(f"{path}: {exc}") from None
    if len(stations) < 3:
        raise BadInputFileError(f"{path}: {len(stations)} station(s): a plan needs at least 3")
    return Plan(np.stack(stations), np.full((len(stations), 4, 4), np.nan), setup)
