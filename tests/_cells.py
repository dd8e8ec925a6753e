"""Random cells for tests: world files (hecal.cell.world) with the board anywhere within reach at
any yaw, the camera's bracket up to 80 mm and 30 deg off the default and at any roll about its
optical axis, and a start pose from which the camera sees the whole board (eye-in-hand), or the
fixed camera sees the board on the flange (eye-to-hand).

Frames: docs/conventions.md. Everything is drawn from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from hecal.cell.world import load_world
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, pose_vector_from_transform
from hecal.planning.views import pattern_corners, target_in_view

DEFAULT = load_world()
BRACKET_OFFSET_M = 0.08
BRACKET_TILT_RAD = math.radians(30)


def _rz(angle: float) -> np.ndarray:
    return matrix_from_rotvec([0.0, 0.0, angle])


def _tilt(rng, max_angle: float) -> np.ndarray:
    """A rotation by up to ``max_angle`` about a random axis."""
    axis = rng.normal(size=3)
    return matrix_from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle))


def _ball(rng, radius: float) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v) * radius * rng.uniform() ** (1 / 3)


def _view(rng, distance: tuple) -> np.ndarray:
    """``cam2target``: the camera looking at the pattern centre from ``distance`` (m), within 25 deg of
    face-on, at any roll about its line of sight."""
    centre = pattern_corners(DEFAULT.target).mean(axis=0)
    tilt = matrix_from_rotvec(np.r_[rng.normal(size=2) * math.radians(12), 0.0]) @ _rz(rng.uniform(-math.pi, math.pi))
    return make_transform(tilt, centre - tilt[:, 2] * rng.uniform(*distance))


def random_world(seed: int, setup: str = "eye-in-hand") -> dict:
    """A world dict (ready for yaml.safe_dump) of a random cell whose start view shows the whole board."""
    rng = np.random.default_rng([seed, 11 if setup == "eye-in-hand" else 12])
    reach = DEFAULT.robot.reach
    camera = DEFAULT.intrinsics()
    base = DEFAULT.data
    centre = pattern_corners(DEFAULT.target).mean(axis=0)
    for _ in range(2000):
        bracket = make_transform(_tilt(rng, BRACKET_TILT_RAD) @ _rz(rng.uniform(-math.pi, math.pi)),
                                 _ball(rng, BRACKET_OFFSET_M))
        if setup == "eye-in-hand":
            x = DEFAULT.cam2gripper @ bracket  # cam2gripper
            r, phi = rng.uniform(0.3, 0.6), rng.uniform(-math.pi / 2, math.pi / 2)
            board = make_transform(_rz(rng.uniform(-math.pi, math.pi)) @ matrix_from_rotvec([math.pi, 0, 0]),
                                   [r * math.cos(phi), r * math.sin(phi), 0.0])
            y = board @ make_transform(np.eye(3), -centre)  # target2base, board centre at ``board``
            view = _view(rng, (0.35, 0.5))
            start = y @ view @ invert(x)
        else:
            x = make_transform(DEFAULT.cam2base[:3, :3] @ _tilt(rng, math.radians(15)),
                               DEFAULT.cam2base[:3, 3] + _ball(rng, 0.15))  # cam2base
            y = DEFAULT.target2gripper @ bracket  # target2gripper
            view = _view(rng, (0.45, 0.7))
            start = x @ invert(view) @ invert(y)
        target2cam = invert(view)
        if reach.problem(start) is None and target_in_view(
                DEFAULT.target, target2cam, camera.camera_matrix, camera.dist_coeffs, camera.image_size, 40.0):
            break
    else:
        raise RuntimeError(f"no random {setup} cell found for seed {seed}")
    world = {
        "schema_version": 1,
        "name": f"random {setup} cell {seed}",
        "setup": setup,
        "robot": {"start_gripper2base": pose_vector_from_transform(start).tolist()},
    }
    if setup == "eye-in-hand":
        world["eye_in_hand"] = {"cam2gripper": pose_vector_from_transform(x).tolist(),
                                "target2base": pose_vector_from_transform(y).tolist()}
    else:
        world["eye_to_hand"] = {"cam2base": pose_vector_from_transform(x).tolist(),
                                "target2gripper": pose_vector_from_transform(y).tolist()}
    assert set(world) - {"name"} <= set(base)
    return world


def write_world(path: Path, world: dict) -> Path:
    path = Path(path)
    path.write_text(yaml.safe_dump(world, sort_keys=False), encoding="utf-8")
    return path
