"""Kinematics of a pan-tilt unit: the flange (mounting plate) pose from the two joint angles.

A pan-tilt unit is an arm with two joints: pan about the base z axis, then tilt about the panned y
axis (positive tilt looks down). Its flange (the "gripper" of DESIGN.md) is the mounting plate::

    gripper2base(pan, tilt) = Rz(pan) @ Trans(tilt_axis_offset_m) @ Ry(tilt) @ Trans(flange_offset_m) @ PTU_MOUNT

At ``pan = tilt = 0`` the plate frame has z forward along the base x axis, x to the right (-y) and
y down (-z) (:data:`PTU_MOUNT`). Lengths are metres, angles radians, transforms ``(4, 4)``.

* :class:`PanTiltAxes` is the geometry of one unit (the two axis offsets and the joint limits) and
  how its step counts map to those angles (``pan_direction`` / ``tilt_direction``);
  :func:`default_axes` is the shipped default world's unit, :func:`load_axes` reads a model file.
* :class:`PanTiltKinematics` does forward and inverse kinematics and the station checks; both the
  simulated unit (``hecal.fakes.cell.SimulatedPanTilt``) and the serial driver
  (``hecal.drivers.ptu.PanTiltArm``) use it, so a station means the same joint angles on both.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hecal.cell.reach import joint_limit_problems
from hecal.errors import BadInputFileError
from hecal.fileio import read_yaml_file
from hecal.geometry.se3 import make_transform, rotation_distance

#: How far off the pan-tilt unit's manifold a station may be (rounding in plan files).
PTU_MANIFOLD_TOLERANCE_M = 1e-4
PTU_MANIFOLD_TOLERANCE_RAD = 1e-4
#: The plate frame of the pan-tilt unit in its tilted frame: z forward (x), x right (-y), y down (-z).
PTU_MOUNT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: The keys of a pan-tilt model file (or of a world file's ``pan_tilt`` section) that are kinematics.
AXES_KEYS = ("tilt_axis_offset_m", "flange_offset_m", "pan_limits_rad", "tilt_limits_rad", "pan_direction",
             "tilt_direction")
#: Keys of a world file's ``pan_tilt`` section that only the simulation reads: ignored here.
SIMULATION_KEYS = ("speed_rad_s", "repeatability_rad", "accuracy_rad", "encoder_noise_rad", "eye_in_hand",
                   "eye_to_hand")


@dataclass(frozen=True)
class PanTiltAxes:
    """The geometry of a pan-tilt unit and how its step counts map to the joint angles.

    Attributes:
        tilt_axis_offset_m: ``(3,)`` the tilt axis from the base origin, in the panned frame (m).
        flange_offset_m: ``(3,)`` the plate origin from the tilt axis, in the tilted frame (m).
        pan_limits_rad, tilt_limits_rad: ``(min, max)`` joint limits of the model (rad); a driver
            narrows them to what the unit itself allows.
        pan_direction, tilt_direction: ``+1`` or ``-1``: the sign of ``steps * resolution`` in the
            joint angle. FLIR units count tilt positive *up*, these kinematics positive *down*, hence
            ``tilt_direction = -1`` by default; if a small pan move turns the unit clockwise seen from
            above while the commanded pan grew, set ``pan_direction: -1``.
    """

    tilt_axis_offset_m: tuple
    flange_offset_m: tuple
    pan_limits_rad: tuple
    tilt_limits_rad: tuple
    pan_direction: int = 1
    tilt_direction: int = -1

    def with_limits(self, pan_limits_rad, tilt_limits_rad) -> PanTiltAxes:
        """A copy with other joint limits ``(min, max)`` (rad)."""
        return replace(self, pan_limits_rad=tuple(map(float, pan_limits_rad)),
                       tilt_limits_rad=tuple(map(float, tilt_limits_rad)))


class PanTiltKinematics:
    """Forward and inverse kinematics of a pan-tilt unit.

    ``gripper2base(pan, tilt) = Rz(pan) @ Trans(tilt_axis_offset_m) @ Ry(tilt) @ Trans(flange_offset_m)
    @ PTU_MOUNT``: pan about the base z axis, tilt about the panned y axis (positive looks down).

    Args:
        model: anything with ``tilt_axis_offset_m``, ``flange_offset_m``, ``pan_limits_rad`` and
            ``tilt_limits_rad``: a :class:`PanTiltAxes` or the simulated ``hecal.cell.world.PanTiltModel``.
    """

    def __init__(self, model):
        self.model = model
        self.tilt_axis_offset = np.array(model.tilt_axis_offset_m, dtype=float)
        self.flange_offset = np.array(model.flange_offset_m, dtype=float)

    def gripper2base(self, pan_rad, tilt_rad) -> np.ndarray:
        """Flange (plate) poses in the base frame at joint angles ``pan``, ``tilt`` (rad): ``(4, 4)``
        for two numbers, ``(..., 4, 4)`` for arrays (they broadcast), as the planner evaluates them."""
        pan, tilt = np.broadcast_arrays(np.asarray(pan_rad, dtype=float), np.asarray(tilt_rad, dtype=float))
        cp, sp, ct, st = np.cos(pan), np.sin(pan), np.cos(tilt), np.sin(tilt)
        rz = np.zeros(pan.shape + (3, 3))
        rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0], rz[..., 1, 1], rz[..., 2, 2] = cp, -sp, sp, cp, 1.0
        ry = np.zeros(pan.shape + (3, 3))
        ry[..., 0, 0], ry[..., 0, 2], ry[..., 1, 1], ry[..., 2, 0], ry[..., 2, 2] = ct, st, 1.0, -st, ct
        position = np.einsum("...ij,...j->...i", rz, self.tilt_axis_offset + ry @ self.flange_offset)
        return make_transform(rz @ ry @ PTU_MOUNT, position)

    def joints(self, gripper2base: np.ndarray) -> tuple[np.ndarray, float, float]:
        """``((pan, tilt) rad, rotation residual rad, translation residual m)`` of the joint angles
        nearest to ``gripper2base``; residuals are zero on the unit's manifold."""
        m = gripper2base[:3, :3] @ PTU_MOUNT.T  # = Rz(pan) Ry(tilt) on the manifold
        tilt = math.atan2(-m[2, 0], m[2, 2])
        pan = math.atan2(-m[0, 1], m[1, 1])
        reached = self.gripper2base(pan, tilt)
        rotation = float(rotation_distance(reached[:3, :3], gripper2base[:3, :3]))
        translation = float(np.linalg.norm(reached[:3, 3] - gripper2base[:3, 3]))
        return np.array([pan, tilt]), rotation, translation

    @property
    def joint_limits(self) -> tuple:
        """``(("pan", (lo, hi)), ("tilt", (lo, hi)))``: the model's joint limits (rad)."""
        return (("pan", tuple(self.model.pan_limits_rad)), ("tilt", tuple(self.model.tilt_limits_rad)))

    def limit_problem(self, joints) -> str | None:
        """Why joint angles ``(pan, tilt)`` (rad) are outside the joint limits, or None."""
        return next(iter(joint_limit_problems(joints, self.joint_limits)), None)

    def station_problem(self, gripper2base: np.ndarray) -> str | None:
        """Why the flange cannot go to ``gripper2base`` ``(4, 4)``: off the unit's 2-DOF manifold
        (beyond :data:`PTU_MANIFOLD_TOLERANCE_M` / ``_RAD``) or outside the joint limits; else None."""
        joints, rotation, translation = self.joints(gripper2base)
        if rotation > PTU_MANIFOLD_TOLERANCE_RAD or translation > PTU_MANIFOLD_TOLERANCE_M:
            return (f"not a pose of the pan-tilt unit: the nearest one (pan {math.degrees(joints[0]):.1f} deg, "
                    f"tilt {math.degrees(joints[1]):.1f} deg) is {translation * 1e3:.2f} mm and "
                    f"{rotation * 1e3:.2f} mrad away: make stations with pan_tilt_pose(pan, tilt)")
        return self.limit_problem(joints)

    def aim(self, point_in_base) -> np.ndarray:
        """Joint angles ``(2,)`` that point the plate's z axis at ``point_in_base`` (approximately:
        from the tilt axis, ignoring the plate offset), clipped to the joint limits."""
        d = np.asarray(point_in_base, dtype=float) - self.tilt_axis_offset
        pan = math.atan2(d[1], d[0])
        tilt = math.atan2(-d[2], math.hypot(d[0], d[1]))
        return np.array([np.clip(pan, *self.model.pan_limits_rad), np.clip(tilt, *self.model.tilt_limits_rad)])


# ------------------------------------------------------------------------------------ model files
def _vector(value, length: int, key: str, source: str) -> tuple:
    ok = isinstance(value, (list, tuple)) and len(value) == length and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise BadInputFileError(f"{source}: {key} = {value!r} must be a list of {length} finite numbers")
    return tuple(float(v) for v in value)


def axes_from_dict(data: dict, source: str = "pan-tilt model", base: PanTiltAxes | None = None) -> PanTiltAxes:
    """A :class:`PanTiltAxes` from a mapping of :data:`AXES_KEYS` (m, rad, +-1); missing keys keep
    ``base``'s values (default: :func:`default_axes`). A whole world file works too (its
    ``pan_tilt`` section is read; the simulation-only keys are ignored).

    Raises:
        BadInputFileError: one line naming ``source`` and the key.
    """
    if not isinstance(data, dict):
        raise BadInputFileError(f"{source}: a pan-tilt model must be a mapping of {', '.join(AXES_KEYS)}")
    if "pan_tilt" in data:
        data = data["pan_tilt"]
        if not isinstance(data, dict):
            raise BadInputFileError(f"{source}: pan_tilt must be a mapping of {', '.join(AXES_KEYS)}")
    unknown = sorted(str(k) for k in data if k not in AXES_KEYS and k not in SIMULATION_KEYS)
    if unknown:
        hint = " (lengths are metres and angles radians)" if any(k.endswith(("_mm", "_deg")) for k in unknown) else ""
        raise BadInputFileError(f"{source}: unknown key(s) {', '.join(unknown)}{hint}; known: {', '.join(AXES_KEYS)}")
    base = base or default_axes()
    values = {}
    for key in ("tilt_axis_offset_m", "flange_offset_m"):
        values[key] = _vector(data[key], 3, key, source) if key in data else getattr(base, key)
    for key in ("pan_limits_rad", "tilt_limits_rad"):
        values[key] = _vector(data[key], 2, key, source) if key in data else getattr(base, key)
        lo, hi = values[key]
        if not lo < hi:
            raise BadInputFileError(f"{source}: {key} = [{lo:g}, {hi:g}] must be [min, max] with min < max")
        if max(abs(lo), abs(hi)) > 2 * math.pi + 1e-9:
            raise BadInputFileError(f"{source}: {key} = [{lo:g}, {hi:g}] is beyond 2 pi: limits are radians")
    for key in ("pan_direction", "tilt_direction"):
        value = data.get(key, getattr(base, key))
        if isinstance(value, bool) or value not in (1, -1):
            raise BadInputFileError(f"{source}: {key} = {value!r} must be 1 or -1")
        values[key] = int(value)
    return PanTiltAxes(**values)


@functools.lru_cache(maxsize=1)
def default_axes() -> PanTiltAxes:
    """The pan-tilt unit of the shipped default world (``hecal.cell/world.yaml``'s ``pan_tilt``
    section), with the FLIR step directions (``pan_direction = 1``, ``tilt_direction = -1``)."""
    from hecal.cell.world import DEFAULT_WORLD_SOURCE, default_world_dict

    section = default_world_dict().get("pan_tilt", {})
    return PanTiltAxes(
        _vector(section.get("tilt_axis_offset_m"), 3, "pan_tilt.tilt_axis_offset_m", DEFAULT_WORLD_SOURCE),
        _vector(section.get("flange_offset_m"), 3, "pan_tilt.flange_offset_m", DEFAULT_WORLD_SOURCE),
        _vector(section.get("pan_limits_rad"), 2, "pan_tilt.pan_limits_rad", DEFAULT_WORLD_SOURCE),
        _vector(section.get("tilt_limits_rad"), 2, "pan_tilt.tilt_limits_rad", DEFAULT_WORLD_SOURCE),
    )


def load_axes(path) -> PanTiltAxes:
    """Read a pan-tilt model file (YAML, :data:`AXES_KEYS`, or a world file); see :func:`axes_from_dict`."""
    data = read_yaml_file(Path(path), "a pan-tilt model (YAML)", "give tilt_axis_offset_m, flange_offset_m, ...")
    return axes_from_dict(data, str(path))
