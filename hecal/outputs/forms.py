"""Ready-to-paste forms of a hand-eye result: ROS tf, easy_handeye YAML, URDF, UR pendant.

The result is ``X`` = ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand), a ``(4, 4)``
transform in metres that maps points from the camera frame into the flange (or base) frame. That is
the pose of the camera in its parent frame, which is exactly what a tf transform from ``parent`` to
``child`` holds (``p_in_parent = X @ p_in_child``):

============  ===============================  ==============================
frames        parent (tf ``frame_id``)         child (tf ``child_frame_id``)
============  ===============================  ==============================
cam2gripper   the flange, ``tool0``            ``camera_optical_frame``
cam2base      the robot base, ``base_link``    ``camera_optical_frame``
============  ===============================  ==============================

The camera frame is the *optical* frame (z forward, x right, y down: OpenCV's and ROS's
``*_optical_frame``). Frame names are :class:`FrameNames`, with those defaults.

Every form is built from the same numbers, rounded only when printed (:data:`DIGITS`):

* ``ros2_static_transform_publisher``: ``ros2 run tf2_ros static_transform_publisher --x .. --qw ..
  --frame-id PARENT --child-frame-id CHILD`` (ROS 2 Humble and later);
* ``ros1_static_transform_publisher``: the ROS 1 positional form ``x y z qx qy qz qw PARENT CHILD``;
* ``easy_handeye_yaml``: the calibration file easy_handeye writes and publishes
  (``eye_on_hand``, ``robot_base_frame``, ``robot_effector_frame``, ``tracking_base_frame``,
  ``transformation: {x, y, z, qx, qy, qz, qw}``);
* ``urdf_joint``: a ``<joint type="fixed">`` whose ``<origin rpy>`` is URDF's fixed-axis
  roll-pitch-yaw: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (:func:`urdf_rpy_from_matrix`);
* ``ur_pendant_pose_mm_rad``: ``[x, y, z, rx, ry, rz]`` in mm and rad (rotation vector), what a UR
  pendant's TCP screen (eye-in-hand) takes, and ``urscript_pose``: the same as a URScript ``p[...]``
  in metres.

A note on UR robots: the controller (and RTDE) reports flange poses in its own base frame, which
``ur_description`` calls ``base``; its ``base_link`` is turned 180 degrees about z from it. An
eye-to-hand result solved from controller poses therefore belongs under ``base``: pass
``base_frame="base"`` (``--base-frame base``) unless your poses came from tf in ``base_link``.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from hecal.errors import BadInputError, BadInputFileError
from hecal.fileio import jsonable
from hecal.geometry.se3 import (
    check_transform,
    euler_from_matrix,
    make_transform,
    matrix_from_rotvec,
    quaternion_xyzw_from_matrix,
    rotvec_from_matrix,
)
from hecal.outputs.frames import DEFAULT_BASE_FRAME, DEFAULT_CAMERA_FRAME, DEFAULT_FLANGE_FRAME

#: Decimals printed per quantity: metres (1 um), quaternion and radians (~1e-8), mm (1 um), UR rad.
DIGITS = {"m": 6, "quaternion": 9, "rad": 9, "mm": 3, "ur_rad": 6}
#: The name result.yaml is written under, next to result.json.
RESULT_YAML = "result.yaml"
_FRAME_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_./-]*$")
_HAND_EYE_FRAMES = ("cam2gripper", "cam2base")


@dataclass(frozen=True)
class FrameNames:
    """tf / URDF frame names the forms use.

    Attributes:
        base: the robot base frame (parent of an eye-to-hand camera).
        flange: the flange / tool frame the robot poses are of (parent of an eye-in-hand camera).
        camera: the camera's optical frame (z forward, x right, y down): the child.
    """

    base: str = DEFAULT_BASE_FRAME
    flange: str = DEFAULT_FLANGE_FRAME
    camera: str = DEFAULT_CAMERA_FRAME

    def __post_init__(self):
        for role in ("base", "flange", "camera"):
            name = getattr(self, role)
            if not isinstance(name, str) or not _FRAME_NAME.match(name):
                raise BadInputError(
                    f"{role} frame name {name!r} is not a tf frame name: use letters, digits, '_', '.', '-' "
                    "and '/', starting with a letter or '_' (no spaces or quotes)"
                )

    def parent_child(self, frames: str) -> tuple[str, str]:
        """``(parent, child)`` tf frames of a hand-eye transform named ``frames``."""
        if frames == "cam2gripper":
            return self.flange, self.camera
        if frames == "cam2base":
            return self.base, self.camera
        raise BadInputError(f"frames {frames!r} is not a hand-eye transform: expected one of {_HAND_EYE_FRAMES}")


# ----------------------------------------------------------------------------- numbers


def _num(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals; never ``-0.000``."""
    text = f"{float(value):.{digits}f}"
    if float(text) == 0.0:
        text = text.lstrip("-")
    return text


def urdf_rpy_from_matrix(rotation) -> np.ndarray:
    """URDF ``rpy`` (rad) of a ``(3, 3)`` rotation: fixed-axis roll about x, pitch about y, yaw about z.

    URDF applies roll first, then pitch, then yaw, all about the parent's fixed axes, so
    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (:func:`matrix_from_urdf_rpy`); pitch is in
    ``[-pi/2, pi/2]``. At pitch = +-pi/2 (gimbal lock) only roll -+ yaw is defined and yaw is set
    to 0; the angles still compose to ``R``.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's gimbal-lock notice; the angles are still exact
        return np.asarray(euler_from_matrix(rotation, "xyz"), dtype=float)


def matrix_from_urdf_rpy(rpy) -> np.ndarray:
    """``(3, 3)`` rotation of URDF ``rpy`` (rad): ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    roll, pitch, yaw = np.asarray(rpy, dtype=float)
    return (matrix_from_rotvec([0.0, 0.0, yaw]) @ matrix_from_rotvec([0.0, pitch, 0.0])
            @ matrix_from_rotvec([roll, 0.0, 0.0]))


def ur_pose_vector_mm_rad(a2b) -> np.ndarray:
    """``[x, y, z, rx, ry, rz]`` of a ``(4, 4)`` transform: translation in mm, rotation vector in rad."""
    a2b = np.asarray(a2b, dtype=float)
    return np.concatenate([a2b[:3, 3] * 1e3, rotvec_from_matrix(a2b[:3, :3])])


def transform_from_ur_pose_vector_mm_rad(pose) -> np.ndarray:
    """The ``(4, 4)`` transform (m) of a UR pendant vector ``[x, y, z (mm), rx, ry, rz (rad)]``."""
    pose = np.asarray(pose, dtype=float)
    return make_transform(matrix_from_rotvec(pose[3:]), pose[:3] * 1e-3)


# ----------------------------------------------------------------------------- the forms


def ros2_static_transform_publisher(child2parent, parent: str, child: str) -> str:
    """``ros2 run tf2_ros static_transform_publisher --x .. --frame-id PARENT --child-frame-id CHILD``.

    ``child2parent``: ``(4, 4)`` (m), the child's pose in the parent frame.
    """
    x, y, z, qx, qy, qz, qw = _xyz_q(child2parent)
    return (f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} "
            f"--qx {qx} --qy {qy} --qz {qz} --qw {qw} --frame-id {parent} --child-frame-id {child}")


def ros1_static_transform_publisher(child2parent, parent: str, child: str) -> str:
    """ROS 1: ``rosrun tf2_ros static_transform_publisher x y z qx qy qz qw PARENT CHILD``."""
    return f"rosrun tf2_ros static_transform_publisher {' '.join(_xyz_q(child2parent))} {parent} {child}"


def easy_handeye_dict(child2parent, frames: str, names: FrameNames = FrameNames()) -> dict:
    """easy_handeye's calibration content (its own key names: metres, quaternion x, y, z, w)."""
    x, y, z, qx, qy, qz, qw = (float(v) for v in _xyz_q(child2parent))
    return {
        "eye_on_hand": frames == "cam2gripper",
        "robot_base_frame": names.base,
        "robot_effector_frame": names.flange,
        "tracking_base_frame": names.camera,
        "transformation": {"x": x, "y": y, "z": z, "qx": qx, "qy": qy, "qz": qz, "qw": qw},
    }


def easy_handeye_yaml(child2parent, frames: str, names: FrameNames = FrameNames(), note: str | None = None) -> str:
    """The easy_handeye calibration file as YAML text (the numbers as printed by :data:`DIGITS`)."""
    data = easy_handeye_dict(child2parent, frames, names)
    x, y, z, qx, qy, qz, qw = _xyz_q(child2parent)
    lines = [f"# {line}" for line in (note or "").splitlines() if line.strip()]
    lines += [
        f"eye_on_hand: {'true' if data['eye_on_hand'] else 'false'}",
        f"robot_base_frame: {_yaml_scalar(names.base)}",
        f"robot_effector_frame: {_yaml_scalar(names.flange)}",
        f"tracking_base_frame: {_yaml_scalar(names.camera)}",
        "transformation:",
        *(f"  {k}: {v}" for k, v in zip(("x", "y", "z", "qx", "qy", "qz", "qw"), (x, y, z, qx, qy, qz, qw))),
    ]
    return "\n".join(lines) + "\n"


def _yaml_scalar(text: str) -> str:
    """``text`` as a YAML scalar that loads back as that string (``true``, ``null`` get quoted)."""
    return text if yaml.safe_load(text) == text else "'" + text.replace("'", "''") + "'"


def urdf_joint(child2parent, parent: str, child: str, name: str | None = None, note: str | None = None) -> str:
    """A URDF ``<joint type="fixed">`` placing ``child`` in ``parent`` (``<origin xyz>`` m, ``rpy`` rad)."""
    a2b = np.asarray(child2parent, dtype=float)
    xyz = " ".join(_num(v, DIGITS["m"]) for v in a2b[:3, 3])
    rpy = " ".join(_num(v, DIGITS["rad"]) for v in urdf_rpy_from_matrix(a2b[:3, :3]))
    name = name or f"{parent}_to_{child}".replace("/", "_")
    lines = [f"<!-- {re.sub('-{2,}', '-', ' '.join(note.split()))} -->"] if note else []
    lines += [
        f'<joint name="{name}" type="fixed">',
        f'  <parent link="{parent}"/>',
        f'  <child link="{child}"/>',
        f'  <origin xyz="{xyz}" rpy="{rpy}"/>',
        "</joint>",
    ]
    return "\n".join(lines) + "\n"


def _xyz_q(child2parent) -> list[str]:
    a2b = np.asarray(child2parent, dtype=float)
    q = quaternion_xyzw_from_matrix(a2b[:3, :3])
    return [_num(v, DIGITS["m"]) for v in a2b[:3, 3]] + [_num(v, DIGITS["quaternion"]) for v in q]


def forms(transform, frames: str, names: FrameNames = FrameNames(), note: str | None = None) -> dict:
    """Every ready-to-paste form of a hand-eye transform.

    Args:
        transform: ``(4, 4)`` ``cam2gripper`` or ``cam2base`` (m).
        frames: ``"cam2gripper"`` (eye-in-hand) or ``"cam2base"`` (eye-to-hand).
        names: the tf / URDF frame names.
        note: a provenance line put as a comment into the YAML and URDF forms.

    Returns:
        A JSON-ready dict: ``parent_frame``, ``child_frame``, ``ros2_static_transform_publisher``,
        ``ros1_static_transform_publisher``, ``easy_handeye`` (dict) and ``easy_handeye_yaml``
        (text), ``urdf_joint`` (text) with ``urdf_origin`` (``xyz_m``, ``rpy_rad``),
        ``ur_pendant_pose_mm_rad``, ``ur_pendant`` (where it goes) and ``urscript_pose``.
    """
    a2b = check_transform(transform, frames)
    parent, child = names.parent_child(frames)
    ur = ur_pose_vector_mm_rad(a2b)
    ur_printed = [float(_num(v, DIGITS["mm"])) for v in ur[:3]] + [float(_num(v, DIGITS["ur_rad"])) for v in ur[3:]]
    script = ", ".join([_num(v, DIGITS["m"]) for v in a2b[:3, 3]] + [_num(v, DIGITS["ur_rad"]) for v in ur[3:]])
    if frames == "cam2gripper":
        where = ("Installation > General > TCP: X, Y, Z (mm) and RX, RY, RZ (rad, rotation vector): "
                 "the camera's optical frame as the tool centre point")
    else:
        where = ("the camera's optical frame in the robot base frame, e.g. as a pose variable in URScript "
                 "(urscript_pose, m and rad)")
    return {
        "frames": frames,
        "parent_frame": parent,
        "child_frame": child,
        "ros2_static_transform_publisher": ros2_static_transform_publisher(a2b, parent, child),
        "ros1_static_transform_publisher": ros1_static_transform_publisher(a2b, parent, child),
        "easy_handeye": easy_handeye_dict(a2b, frames, names),
        "easy_handeye_yaml": easy_handeye_yaml(a2b, frames, names, note),
        "urdf_joint": urdf_joint(a2b, parent, child, note=note),
        "urdf_origin": {"xyz_m": a2b[:3, 3].tolist(), "rpy_rad": urdf_rpy_from_matrix(a2b[:3, :3]).tolist()},
        "ur_pendant_pose_mm_rad": ur_printed,
        "ur_pendant": where,
        "urscript_pose": f"p[{script}]",
    }


def result_note(result: dict) -> str:
    """One provenance line from a result dict: frames, method, 1-sigma and held-out verification."""
    parts = [f"hecal {result.get('hecal_version', '')}".strip() + f": {result.get('frames')}",
             f"{result.get('setup')}", f"method {result.get('method')}"]
    if result.get("std_rotation_rad") and result.get("std_translation_m"):
        rot = ", ".join(f"{v * 1e3:.2f}" for v in result["std_rotation_rad"])
        trans = ", ".join(f"{v * 1e3:.2f}" for v in result["std_translation_m"])
        parts.append(f"1-sigma rotation ({rot}) mrad, translation ({trans}) mm")
    verification = result.get("verification") or {}
    if "rms_rotation_mrad" in verification:
        held_out = len(verification.get("stations_predicted", []))
        parts.append(f"held-out verification RMS {verification['rms_rotation_mrad']:.2f} mrad, "
                     f"{verification['rms_translation_mm']:.2f} mm over {held_out} stations")
    return "; ".join(parts)


def forms_from_result(result: dict, names: FrameNames = FrameNames()) -> dict:
    """:func:`forms` of a ``result.json`` dict (its ``transform`` and ``frames``), with its provenance note."""
    try:
        transform, frames = result["transform"], result["frames"]
    except (KeyError, TypeError):
        raise BadInputError("the result has no transform and frames: is it a hecal result?") from None
    return forms(transform, frames, names, result_note(result))


# ----------------------------------------------------------------------------- result.yaml


class _Dumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):
    """YAML for people: multi-line strings as literal blocks, short lists of numbers in flow style.
    On libyaml's emitter where PyYAML has it (the same text, a quarter of the time)."""


def _str_representer(dumper, value):
    style = "|" if "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


def _list_representer(dumper, value):
    flow = all(isinstance(v, (int, float, bool, str)) or v is None for v in value)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", value, flow_style=flow)


_Dumper.add_representer(str, _str_representer)
_Dumper.add_representer(list, _list_representer)


def result_yaml(result: dict) -> str:
    """``result`` (a JSON-ready result dict) as YAML text; it loads back to the same values."""
    return yaml.dump(jsonable(result), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=120,
                     allow_unicode=True)


def write_result_yaml(result: dict, directory, name: str = RESULT_YAML) -> Path:
    """Write ``result`` as ``DIRECTORY/result.yaml``, whole or not at all (temporary file, rename)."""
    path = Path(directory) / name
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")  # the session's temporary prefix: cleaned on open
    try:
        with open(tmp, "w", encoding="utf-8") as stream:
            stream.write(result_yaml(result))
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise BadInputFileError(
            f"{path}: cannot write it ({exc.strerror or exc}): check the disk and permissions"
        ) from None
    return path


def add_forms(result: dict, session=None, names: FrameNames = FrameNames()) -> dict:
    """Put ``result["forms"]`` (:func:`forms_from_result`) and write ``result.yaml`` into the session.

    Called by :func:`hecal.jobs.handeye.solve_session` just before it writes ``result.json``, so the two
    files hold the same content. ``session``: a writable :class:`~hecal.acquisition.session.Session` (or None:
    no file). Returns ``result``.
    """
    result["forms"] = forms_from_result(result, names)
    if session is not None:
        if getattr(session, "readonly", False):
            raise BadInputError(f"{session.directory}: the session was opened read-only: open it writable to write")
        write_result_yaml(result, session.directory)
    return result


__all__ = [
    "DEFAULT_BASE_FRAME",
    "DEFAULT_CAMERA_FRAME",
    "DEFAULT_FLANGE_FRAME",
    "FrameNames",
    "RESULT_YAML",
    "add_forms",
    "easy_handeye_dict",
    "easy_handeye_yaml",
    "forms",
    "forms_from_result",
    "matrix_from_urdf_rpy",
    "result_note",
    "result_yaml",
    "ros1_static_transform_publisher",
    "ros2_static_transform_publisher",
    "transform_from_ur_pose_vector_mm_rad",
    "ur_pose_vector_mm_rad",
    "urdf_joint",
    "urdf_rpy_from_matrix",
    "write_result_yaml",
]
