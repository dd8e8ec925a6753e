"""The cell model: a world file and what it says about a real or simulated cell.

A *world* (:class:`World`, a versioned YAML file; :func:`load_world`) says what the cell is: where
the target is and the hand-eye transform (the truth, for a simulated cell; an estimate for a real
one), the target itself, the camera's intrinsics and image noise, the robot's reach, safety limits
and noise, how the flange settles after a move, and a pan-tilt unit's axes. The shipped default is
``world.yaml`` next to this module; the simulator (:mod:`hecal.fakes.cell`) runs it, the planner
plans for it, and its robot's :attr:`RobotModel.reach` (:class:`hecal.cell.reach.Reach`) says whether the
arm reaches a flange pose.

Frames and units follow docs/conventions.md: transforms ``(4, 4)`` named ``src2dst``, metres,
radians, seconds.
"""

from __future__ import annotations

import copy
import importlib.resources
import math
from dataclasses import dataclass, field

import numpy as np

from hecal.cell.reach import Reach
from hecal.errors import BadInputError, BadInputFileError
from hecal.fileio import parse_yaml, read_yaml_file
from hecal.geometry.motions import EYE_IN_HAND, EYE_TO_HAND, check_setup, flange_poses
from hecal.geometry.se3 import check_transform, transform_from_pose_vector
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.targets import TargetSpec

#: The world file format this module reads and writes.
SCHEMA_VERSION = 1
#: The shipped default world (package data of ``hecal.cell``).
DEFAULT_WORLD = "world.yaml"
#: Source name of the shipped default world.
DEFAULT_WORLD_SOURCE = f"hecal.cell/{DEFAULT_WORLD}"
#: Without ``robot.start_gripper2base`` the arm starts where the camera sees the board head-on from this far (m).
START_VIEW_DISTANCE_M = 0.42

# ============================================================================================ world
@dataclass(frozen=True, eq=False)
class CameraModel:
    """The simulated camera: intrinsics (px), OpenCV distortion, and the renderer's photometry."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple
    noise_sigma: float
    blur_sigma_px: float
    exposure: float
    vignetting: float
    background: float
    frame_rate_hz: float
    supersample: int

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def intrinsics(self, source: str = "simulated camera") -> CameraIntrinsics:
        return CameraIntrinsics(self.camera_matrix, np.array(self.dist, dtype=float),
                                (self.width, self.height), source=source)


@dataclass(frozen=True, eq=False)
class RobotModel:
    """The simulated arm: reach and safety limits (m, rad), noise (RMS magnitudes), speed (m/s)."""

    reach_min_m: float
    reach_max_m: float
    workspace_min_m: tuple
    workspace_max_m: tuple
    floor_z_m: float
    max_flange_elevation_rad: float
    repeatability_m: float
    repeatability_rad: float
    accuracy_m: float
    accuracy_rad: float
    encoder_noise_m: float
    encoder_noise_rad: float
    speed_m_s: float
    kinematics: str | None = None  # a UR model of hecal.cell.ur_kinematics.ARM_MODELS: stations need its joint solution
    start_gripper2base: np.ndarray | None = None  # (4, 4) where the arm stands at the start; None: a view of the board

    @property
    def reach(self) -> Reach:
        """Where this arm can put its flange (:class:`hecal.cell.reach.Reach`): ``robot.reach.problem(g)``."""
        return Reach.of(self)


@dataclass(frozen=True, eq=False)
class SettleModel:
    """How the reported pose lags (s) and the flange rings (m, rad, Hz, s) after a move."""

    lag_time_constant_s: float
    ring_amplitude_m: float
    ring_amplitude_rad: float
    ring_frequency_hz: float
    ring_decay_s: float


@dataclass(frozen=True, eq=False)
class PanTiltModel:
    """The simulated pan-tilt unit: kinematics (m), joint limits (rad), speed (rad/s), per-joint
    noise (rad, 1-sigma), and its own cell geometry per setup (``(4, 4)`` transforms)."""

    tilt_axis_offset_m: tuple
    flange_offset_m: tuple
    pan_limits_rad: tuple
    tilt_limits_rad: tuple
    speed_rad_s: float
    repeatability_rad: float
    accuracy_rad: float
    encoder_noise_rad: float
    cam2gripper: np.ndarray
    target2base: np.ndarray
    cam2base: np.ndarray
    target2gripper: np.ndarray


@dataclass(frozen=True, eq=False)
class World:
    """A simulated cell's truth and behaviour, as read from a world file.

    Attributes:
        setup: the default setup, ``eye-in-hand`` or ``eye-to-hand``.
        cam2gripper, target2base: ``(4, 4)`` eye-in-hand truth (camera on the flange, target fixed).
        cam2base, target2gripper: ``(4, 4)`` eye-to-hand truth (camera fixed, target on the flange).
        target: the printed target; camera, robot, settle, pan_tilt: the models above.
        source: the file it was read from; name: its ``name`` (free text).
    """

    setup: str
    cam2gripper: np.ndarray
    target2base: np.ndarray
    cam2base: np.ndarray
    target2gripper: np.ndarray
    target: TargetSpec
    camera: CameraModel
    robot: RobotModel
    settle: SettleModel
    pan_tilt: PanTiltModel
    source: str = ""
    name: str = ""
    data: dict = field(default_factory=dict, repr=False)

    def geometry(self, setup: str, kind: str = "arm") -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)`` of ``setup`` for a cell holding ``kind``: ``(cam2gripper, target2base)`` for
        eye-in-hand, ``(cam2base, target2gripper)`` for eye-to-hand (the X and Y of docs/conventions.md)."""
        check_setup(setup)
        source = self.pan_tilt if kind == "ptu" else self
        if setup == EYE_IN_HAND:
            return source.cam2gripper.copy(), source.target2base.copy()
        return source.cam2base.copy(), source.target2gripper.copy()

    def intrinsics(self) -> CameraIntrinsics:
        return self.camera.intrinsics(f"simulated camera of {self.source or 'the default world'}")

    def start_pose(self, setup: str | None = None) -> np.ndarray:
        """Where the arm stands at the start: ``(4, 4)`` flange pose in the base (m).

        ``robot.start_gripper2base`` when the file gives one; else the flange pose from which the
        camera sees the board head-on from :data:`START_VIEW_DISTANCE_M`, in ``setup`` (default
        the world's own; :func:`hecal.geometry.motions.flange_poses`).
        """
        if self.robot.start_gripper2base is not None:
            return np.array(self.robot.start_gripper2base, dtype=float)
        setup = setup or self.setup
        cam2target = np.eye(4)
        cam2target[2, 3] = -START_VIEW_DISTANCE_M
        return flange_poses(cam2target, *self.geometry(setup), setup)

    def to_dict(self) -> dict:
        """The world as a plain dict (the merged file contents), ready for ``yaml.safe_dump``."""
        return copy.deepcopy(self.data)


class _Invalid(Exception):
    """A bad value: the message says why; the caller adds the file and key."""


def _number(value, *, positive=False, nonnegative=False, upper=None, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Invalid(f"{value!r} is not a number")
    if integer and not isinstance(value, int):
        raise _Invalid(f"{value!r} must be a whole number")
    if not math.isfinite(value):
        raise _Invalid(f"{value!r} must be a finite number")
    if positive and value <= 0:
        raise _Invalid(f"{value!r} must be > 0")
    if nonnegative and value < 0:
        raise _Invalid(f"{value!r} must be >= 0")
    if upper is not None and value > upper:
        raise _Invalid(f"{value!r} must be <= {upper:g}")
    return int(value) if integer else float(value)


def _numbers(value, length=None, lengths=None) -> tuple:
    if not isinstance(value, (list, tuple)):
        raise _Invalid(f"{value!r} must be a list of numbers")
    if length is not None and len(value) != length:
        raise _Invalid(f"has {len(value)} values, expected {length}")
    if lengths is not None and len(value) not in lengths:
        raise _Invalid(f"has {len(value)} values, expected {' or '.join(map(str, lengths))}")
    return tuple(_number(v) for v in value)


def _pose(value) -> np.ndarray:
    if isinstance(value, (list, tuple)) and len(value) == 4 and all(isinstance(r, (list, tuple)) for r in value):
        rows = [_numbers(r, 4) for r in value]
        try:
            return check_transform(np.array(rows), "pose")
        except BadInputError as exc:
            raise _Invalid(str(exc).removeprefix("pose ")) from None
    values = _numbers(value, lengths=(6,)) if isinstance(value, (list, tuple)) else None
    if values is None:
        raise _Invalid(f"{value!r} must be [x, y, z, rx, ry, rz] (m, rad) or a 4x4 matrix")
    if np.linalg.norm(values[3:]) > 2 * math.pi + 1e-9:
        raise _Invalid("the rotation vector is longer than 2 pi: rx, ry, rz are radians, not degrees")
    return transform_from_pose_vector(np.array(values))


def _optional_pose(value) -> np.ndarray | None:
    return None if value is None else _pose(value)


def _interval(value) -> tuple:
    lo, hi = _numbers(value, 2)
    if not lo < hi:
        raise _Invalid(f"[{lo:g}, {hi:g}] must be [min, max] with min < max")
    return lo, hi


def _positive(v):
    return _number(v, positive=True)


def _nonnegative(v):
    return _number(v, nonnegative=True)


def _any_number(v):
    return _number(v)


def _pixels(v):
    return _number(v, positive=True, integer=True)


def _fraction(v):
    return _number(v, nonnegative=True, upper=1.0)


def _grey(v):
    return _number(v, nonnegative=True, upper=255.0)


def _supersample(v):
    value = _number(v, positive=True, integer=True)
    if value > 8:
        raise _Invalid(f"{value} must be 1..8")
    return value


def _vector3(v):
    return _numbers(v, 3)


def _dist(v):
    return _numbers(v, lengths=(0, 4, 5, 8, 12, 14))


def _setup(v):
    if v not in (EYE_IN_HAND, EYE_TO_HAND):
        raise _Invalid(f"{v!r} must be eye-in-hand or eye-to-hand")
    return v


def _text(v):
    if not isinstance(v, str):
        raise _Invalid(f"{v!r} must be text")
    return v


def _arm_model(v):
    from hecal.cell.ur_kinematics import ARM_MODELS

    if v is not None and v not in ARM_MODELS:
        raise _Invalid(f"{v!r} must be one of {', '.join(ARM_MODELS)}")
    return v


_EYE_IN_HAND_KEYS = {"cam2gripper": _pose, "target2base": _pose}
_EYE_TO_HAND_KEYS = {"cam2base": _pose, "target2gripper": _pose}
#: Every key a world file may have: a checker, or a nested section. ``target`` is a TargetSpec.
SCHEMA = {
    "schema_version": None,
    "name": _text,
    "description": _text,
    "setup": _setup,
    "eye_in_hand": _EYE_IN_HAND_KEYS,
    "eye_to_hand": _EYE_TO_HAND_KEYS,
    "target": "target",
    "camera": {
        "width": _pixels, "height": _pixels, "fx": _positive, "fy": _positive, "cx": _any_number,
        "cy": _any_number, "dist": _dist, "noise_sigma": _nonnegative, "blur_sigma_px": _nonnegative,
        "exposure": _nonnegative, "vignetting": _fraction, "background": _grey, "frame_rate_hz": _positive,
        "supersample": _supersample,
    },
    "robot": {
        "reach_min_m": _nonnegative, "reach_max_m": _positive, "workspace_min_m": _vector3,
        "workspace_max_m": _vector3, "floor_z_m": _any_number, "max_flange_elevation_rad": _any_number,
        "repeatability_m": _nonnegative, "repeatability_rad": _nonnegative, "accuracy_m": _nonnegative,
        "accuracy_rad": _nonnegative, "encoder_noise_m": _nonnegative, "encoder_noise_rad": _nonnegative,
        "speed_m_s": _positive, "kinematics": _arm_model, "start_gripper2base": _optional_pose,
    },
    "settle": {
        "lag_time_constant_s": _nonnegative, "ring_amplitude_m": _nonnegative, "ring_amplitude_rad": _nonnegative,
        "ring_frequency_hz": _positive, "ring_decay_s": _nonnegative,
    },
    "pan_tilt": {
        "tilt_axis_offset_m": _vector3, "flange_offset_m": _vector3, "pan_limits_rad": _interval,
        "tilt_limits_rad": _interval, "speed_rad_s": _positive, "repeatability_rad": _nonnegative,
        "accuracy_rad": _nonnegative, "encoder_noise_rad": _nonnegative,
        "eye_in_hand": _EYE_IN_HAND_KEYS, "eye_to_hand": _EYE_TO_HAND_KEYS,
    },
}


def _check_keys(data: dict, schema: dict, source: str, prefix: str = "") -> None:
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if key not in schema:
            known = ", ".join(sorted(schema))
            hint = ""
            if isinstance(key, str) and (key.endswith("_mm") or key.endswith("_deg")):
                hint = " (lengths are metres and angles radians, as in *_m and *_rad)"
            raise BadInputFileError(f"{source}: unknown key {dotted!r}{hint}; known here: {known}")
        if isinstance(schema[key], dict):
            if not isinstance(value, dict):
                raise BadInputFileError(f"{source}: {dotted} must be a mapping of {', '.join(schema[key])}")
            _check_keys(value, schema[key], source, dotted + ".")


def _merged(base: dict, override: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "target":
            out[key] = _merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _parsed_section(data: dict, schema: dict, source: str, prefix: str) -> dict:
    out = {}
    for key, check in schema.items():
        dotted = f"{prefix}{key}"
        if key not in data:
            raise BadInputFileError(f"{source}: {dotted} is missing")
        if isinstance(check, dict):
            out[key] = _parsed_section(data[key], check, source, dotted + ".")
            continue
        try:
            out[key] = check(data[key])
        except _Invalid as exc:
            shown = repr(data[key])
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            raise BadInputFileError(f"{source}: {dotted} = {shown}: {exc}") from None
    return out


def _default_text() -> str:
    return importlib.resources.files("hecal.cell").joinpath(DEFAULT_WORLD).read_text(encoding="utf-8")


def default_world_dict() -> dict:
    """The shipped default world as a plain dict (a copy: change it and pass it to :meth:`world_from_dict`)."""
    return parse_yaml(_default_text(), DEFAULT_WORLD_SOURCE)


def world_from_dict(data: dict, source: str = "world") -> World:
    """A :class:`World` from the contents of a world file (missing keys keep the default's values).

    Raises:
        BadInputFileError: one line naming ``source`` and the key: a missing or newer
            ``schema_version``, an unknown key, a value of the wrong kind, range or shape.
    """
    if not isinstance(data, dict):
        raise BadInputFileError(f"{source}: the world must be a mapping of sections, got {type(data).__name__}")
    version = data.get("schema_version")
    if version is None:
        raise BadInputFileError(f"{source}: schema_version is missing: start the file with schema_version: 1")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise BadInputFileError(f"{source}: schema_version = {version!r} must be a whole number >= 1")
    if version > SCHEMA_VERSION:
        raise BadInputFileError(
            f"{source}: schema_version {version} was written by a newer hecal: upgrade "
            f"(this one reads schema_version {SCHEMA_VERSION})"
        )
    _check_keys(data, SCHEMA, source)
    is_default = source == DEFAULT_WORLD_SOURCE
    merged = data if is_default else _merged(default_world_dict(), data)
    merged["schema_version"] = SCHEMA_VERSION
    sections = {k: v for k, v in SCHEMA.items() if isinstance(v, dict) or k == "setup"}
    sections.update({k: SCHEMA[k] for k in ("name", "description") if k in merged})
    parsed = _parsed_section(merged, sections, source, "")
    target = TargetSpec.from_dict(merged["target"], f"{source}: target")

    cam = parsed["camera"]
    camera = CameraModel(**cam)
    try:
        camera.intrinsics()
    except BadInputError as exc:
        raise BadInputFileError(f"{source}: camera: {exc}") from None
    robot = RobotModel(**parsed["robot"])
    if not robot.reach_min_m < robot.reach_max_m:
        raise BadInputFileError(
            f"{source}: robot.reach_min_m = {robot.reach_min_m:g} must be below reach_max_m = {robot.reach_max_m:g}"
        )
    if not all(lo < hi for lo, hi in zip(robot.workspace_min_m, robot.workspace_max_m)):
        raise BadInputFileError(f"{source}: robot.workspace_min_m must be below workspace_max_m on every axis")
    settle = SettleModel(**parsed["settle"])
    ptu = dict(parsed["pan_tilt"])
    ptu_eih, ptu_eth = ptu.pop("eye_in_hand"), ptu.pop("eye_to_hand")
    pan_tilt = PanTiltModel(**ptu, **ptu_eih, **ptu_eth)
    return World(
        setup=parsed["setup"],
        **parsed["eye_in_hand"], **parsed["eye_to_hand"],
        target=target, camera=camera, robot=robot, settle=settle, pan_tilt=pan_tilt,
        source=source, name=str(merged.get("name", "")), data=merged,
    )


def load_world(path=None) -> World:
    """Read a world file; ``path=None`` reads the shipped default (``hecal/cell/world.yaml``).

    A world file needs ``schema_version: 1``; every other key is optional and keeps the default's
    value (the ``target``, when given, is taken whole). See ``world.yaml`` for the keys.
    """
    if path is None:
        return world_from_dict(default_world_dict(), DEFAULT_WORLD_SOURCE)
    data = read_yaml_file(path, "a world file (YAML)", "start it with schema_version: 1", missing="world file")
    return world_from_dict(data, str(path))
