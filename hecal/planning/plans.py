"""Station plans: where the flange goes so the camera sees the target from well-spread views.

A :class:`Plan` is an ordered list of flange poses (and, for a pan-tilt unit, joint targets) with
what it was made for. :func:`make_plan` plans one with :mod:`hecal.planning.optimiser` (Tsai & Lenz's ring,
optimised to minimise the Cramer-Rao bound of the noise model under the cell's constraints);
:func:`default_plan` is the plan ``hecal handeye`` uses when none is given. Plans are YAML files
(:func:`save_plan`, :func:`load_plan`), checked by :func:`check_plan` and exported for a robot by
:func:`export_plan` (CSV of UR pose vectors, JSON, a URScript program).

Plan file, ``schema_version: 3`` (lengths m, angles rad, as the key names say). An arm's plan
stores its stations *relative to the target*, so that it travels: made on one cell (or shipped in
plans/), it runs on another where the board lies elsewhere, re-anchored by one detection at the
start pose (:func:`anchor_plan`)::

    schema_version: 3
    setup: eye-in-hand
    device: arm
    stations:
      - name: s00
        cam2target_m_rad: [x, y, z, rx, ry, rz]     # eye-in-hand: the camera in the target frame
        # target2cam_m_rad: [...]                   # eye-to-hand: the target in the camera frame
    made_for: {hand_eye_m_rad: ..., fixed_m_rad: ..., ...}   # the estimate the plan was made with
    ...                                 # pairs, constraints, predicted, travel as below

A relative plan has no flange poses until it is anchored (``Plan.relative``); exporting one for a
robot needs an anchor. Absolute plans, ``schema_version: 2`` (a pan-tilt unit's plans, plans
anchored to a cell, and every file written before version 3)::

    schema_version: 2
    setup: eye-in-hand                  # or eye-to-hand
    device: arm                         # or pan-tilt
    stations:                           # in the order to visit them
      - name: s00
        gripper2base_m_rad: [x, y, z, rx, ry, rz]   # flange in the robot base, UR pose vector
        joints_rad: [pan, tilt]         # optional: joint targets (a pan-tilt unit's)
    pairs: [[0, 6], ...]                # station pairs for Tsai & Lenz's solver (Fig. 6)
    made_for:                           # optional: what the plan was made for
      target: {type: charuco, ...}      # the target spec
      camera: {camera_matrix: ..., dist_coeffs: ..., image_size: [w, h]}
      frames: [cam2gripper, target2base]
      hand_eye_m_rad: [...]             # the nominal X and Y the views were computed with
      fixed_m_rad: [...]
      cell: the world the plan was made in
    constraints: {margin_px: 20, min_distance_m: ..., ...}   # hecal.planning.optimiser.Constraints
    predicted: {bound_rotation_rad: ..., bound_translation_m: ..., monte_carlo: {...}, verdict: unique, ...}
    travel: {time_s: ..., translation_m: ..., rotation_rad: ...}

Version 1 files (``schema_version: 1`` with ``stations_gripper2base_m_rad``, a list of pose
vectors, and ``setup``) are still read. JSON with the same keys is read too (the JSON export).
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from hecal.cell.ur_kinematics import ARM_MODELS
from hecal.errors import BadInputError, BadInputFileError, HecalError
from hecal.fileio import jsonable, read_yaml_file
from hecal.geometry.motions import EYE_IN_HAND, EYE_TO_HAND, FRAMES, SETUPS, check_setup, robot_side, views_of
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import (
    check_transform,
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    transform_from_pose_vector,
)
from hecal.planning.optimiser import (
    ACCURACY_MAX_STATIONS,
    MAX_STATIONS,
    MIN_STATIONS,
    Constraints,
    PlannerNoise,
    PlanRequest,
    bound_of,
    monte_carlo,
    plan_for_accuracy,
    plan_stations,
    pose_vectors,
    predicted_covariance,
    station_problems,
    summary_of,
)
from hecal.planning.views import (
    ARM,
    DEVICES,
    PAN_TILT,
    pattern_corners,
    view_geometry,
)
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.targets import TargetSpec

PLAN_SCHEMA_VERSION = 3
#: The version of an absolute plan file (flange poses in the base frame of one cell).
ABSOLUTE_SCHEMA_VERSION = 2
#: Plan file versions this module reads.
READABLE_VERSIONS = (1, 2, 3)
PLAN_KEYS = (
    "schema_version",
    "setup",
    "device",
    "stations",
    "pairs",
    "made_for",
    "constraints",
    "predicted",
    "travel",
    "name",
)
STATION_KEYS = ("name", "gripper2base_m_rad", "joints_rad")
#: A relative station's key (version 3), by setup: the camera in the target frame, or the target in the camera's.
RELATIVE_KEYS = {EYE_IN_HAND: "cam2target_m_rad", EYE_TO_HAND: "target2cam_m_rad"}
#: Export formats of :func:`export_plan`.
EXPORT_FORMATS = ("csv", "json", "urscript")
CSV_HEADER = ("x_m", "y_m", "z_m", "rx_rad", "ry_rad", "rz_rad")


@dataclass
class Plan:
    """An ordered list of stations and what they were planned for.

    Attributes:
        gripper2base: ``(N, 4, 4)`` flange poses to visit, in the robot base frame (m).
        cam2target: ``(N, 4, 4)`` the views they give with the nominal hand-eye transform (NaN
            when the plan does not say what it was made for).
        setup: ``eye-in-hand`` or ``eye-to-hand``.
        device: ``arm`` or ``pan-tilt``.
        joints_rad: ``(N, J)`` joint targets (a pan-tilt unit's ``(pan, tilt)``), or None.
        pairs: ``(P, 2)`` station pairs for Tsai & Lenz's solver, or None.
        names: station names (default ``s00``, ``s01``, ...).
        made_for: target, camera, frames, nominal ``hand_eye_m_rad`` / ``fixed_m_rad``, cell.
        constraints, predicted, travel: the sections of the plan file (plain dicts, SI units).
        schema_version: the version of the file it was read from (written files are the newest).
    """

    gripper2base: np.ndarray
    cam2target: np.ndarray
    setup: str
    device: str = ARM
    joints_rad: np.ndarray | None = None
    pairs: np.ndarray | None = None
    names: list | None = None
    made_for: dict = field(default_factory=dict)
    constraints: dict | None = None
    predicted: dict | None = None
    travel: dict | None = None
    schema_version: int = PLAN_SCHEMA_VERSION

    def __len__(self) -> int:
        return len(self.gripper2base)

    @property
    def relative(self) -> bool:
        """True for a plan read from a relative file: views only, no flange poses until anchored."""
        return not np.all(np.isfinite(self.gripper2base))

    @property
    def travels(self) -> bool:
        """Whether the plan can be written relative to the target: an arm's, with its views known."""
        return self.device == ARM and bool(np.all(np.isfinite(self.cam2target))) and self.nominal() is not None

    @property
    def target2cam(self) -> np.ndarray:
        return invert(self.cam2target)

    @property
    def station_names(self) -> list:
        return list(self.names) if self.names else [f"s{k:02d}" for k in range(len(self))]

    def nominal(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(X, Y)`` the plan was made with (``made_for``), or None."""
        if "hand_eye_m_rad" not in self.made_for or "fixed_m_rad" not in self.made_for:
            return None
        return (
            transform_from_pose_vector(np.asarray(self.made_for["hand_eye_m_rad"], float)),
            transform_from_pose_vector(np.asarray(self.made_for["fixed_m_rad"], float)),
        )

    def target(self) -> TargetSpec | None:
        spec = self.made_for.get("target")
        return TargetSpec.from_dict(spec, "plan made_for.target") if isinstance(spec, dict) else None

    def camera(self) -> CameraIntrinsics | None:
        """The ``CameraIntrinsics`` the plan was made for, or None."""
        cam = self.made_for.get("camera")
        return camera_from_document(cam) if isinstance(cam, dict) else None


def camera_document(intrinsics) -> dict:
    """``made_for.camera`` of a plan file: the pinhole matrix (px), OpenCV distortion and
    ``[width, height]`` (px) of ``intrinsics`` (a ``CameraIntrinsics``)."""
    return {
        "camera_matrix": np.asarray(intrinsics.camera_matrix, float).tolist(),
        "dist_coeffs": np.asarray(intrinsics.dist_coeffs, float).ravel().tolist(),
        "image_size": [int(v) for v in intrinsics.image_size],
    }


def camera_from_document(cam: dict) -> CameraIntrinsics:
    """The ``CameraIntrinsics`` of a plan file's ``made_for.camera`` (:func:`camera_document`)."""
    return CameraIntrinsics(
        np.asarray(cam["camera_matrix"], float),
        np.asarray(cam["dist_coeffs"], float),
        tuple(int(v) for v in cam["image_size"]),
    )


def ring_with_roll(
    n_stations: int,
    distance_m: float,
    tilts_rad=(np.radians(22), np.radians(34)),
    rolls_rad=(np.radians(45), np.radians(-45)),
) -> np.ndarray:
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


def make_plan(
    request,
    optimise: bool = True,
    monte_carlo_trials: int = 0,
    seed: int = 0,
    cell: str = "",
    *,
    on_progress=None,
    planned=None,
    accuracy: tuple[float, float] | None = None,
    max_stations: int | None = None,
) -> Plan:
    """Plan the stations of a :class:`hecal.planning.optimiser.PlanRequest` and say what it was made for.

    ``monte_carlo_trials`` > 0 adds a quick Monte Carlo of the solve to the prediction.
    ``on_progress`` (``Callable[[str], None]``) is called with one short line at each stage of the
    planning and the Monte Carlo. ``planned``: stations already planned for ``request`` (a
    :class:`hecal.planning.optimiser.PlannedStations`), made into the plan as they are.
    ``accuracy`` ``(rotation_rad, translation_m)``: instead of ``request.n_stations``, the fewest
    stations whose predicted bound meets both (:func:`hecal.planning.optimiser.plan_for_accuracy`,
    6 to ``max_stations``, default 40); ``request.n_stations`` becomes that count.

    Raises:
        BadInputError: infeasible requests, one line each (see :func:`hecal.planning.optimiser.plan_stations`).
        DegenerateMotionError: the planned motions cannot determine X.
    """
    if planned is None and accuracy is not None:
        planned = plan_for_accuracy(*accuracy, request, on_progress=on_progress,
                                    max_stations=max_stations or ACCURACY_MAX_STATIONS)
        request.n_stations = len(planned.gripper2base)
    if planned is None:
        planned = plan_stations(request, optimise=optimise, on_progress=on_progress)
    monte = None
    if monte_carlo_trials > 0:
        monte = monte_carlo(
            planned.gripper2base,
            planned.cam2target,
            request.hand_eye,
            request.fixed,
            request.setup,
            request.noise,
            monte_carlo_trials,
            seed,
            on_progress=on_progress,
        )
    made_for = {
        "target": request.target.to_dict(),
        "camera": camera_document(request.camera),
        "frames": list(FRAMES[request.setup][:2]),
        "hand_eye_m_rad": pose_vectors(np.asarray(request.hand_eye)[None])[0],
        "fixed_m_rad": pose_vectors(np.asarray(request.fixed)[None])[0],
        "distance_m": float(request.distance_m),
    }
    if cell:
        made_for["cell"] = cell
    return Plan(
        planned.gripper2base,
        planned.cam2target,
        request.setup,
        request.device,
        planned.joints_rad,
        planned.pairs,
        None,
        made_for,
        request.constraints.to_dict(),
        summary_of(planned, request, monte),
        planned.travel,
    )


def pan_tilt_constraints(model, distance_m: float, min_view_angle_rad: float = 0.0,
                         max_view_angle_rad: float = math.radians(75.0), **overrides) -> Constraints:
    """Constraints for a pan-tilt unit ``model`` (a ``PanTiltModel`` or ``PanTiltAxes``): its joint
    limits, and the views its mounting allows. Two joints cannot change the camera's distance or
    roll, so only the view angles the user gives bound the views; the stations lie on a small
    patch of views (3 deg apart at least) and the camera hardly moves (no spacing)."""
    values = {
        "min_distance_m": min(0.25, 0.75 * distance_m), "max_distance_m": max(0.8, 1.5 * distance_m),
        "min_view_angle_rad": min_view_angle_rad, "max_view_angle_rad": max_view_angle_rad,
        "min_separation_rad": math.radians(3.0), "min_spacing_m": 0.0,
    }
    return Constraints.for_pan_tilt(model, **{**values, **overrides})


def default_plan(
    n_stations: int,
    setup: str,
    hand_eye,
    fixed,
    target: TargetSpec,
    intrinsics,
    distance_m: float = 0.4,
    *,
    robot=None,
    constraints=None,
    optimise: bool = True,
    on_progress=None,
    accuracy: tuple[float, float] | None = None,
    arm_parameters: bool | None = None,
) -> Plan:
    """The default plan for ``n_stations`` stations (or, with ``accuracy``, the fewest that meet it:
    see :func:`make_plan`): :func:`make_plan` without the Monte Carlo.

    Args:
        hand_eye: nominal ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand), 4x4 (m).
        fixed: nominal ``target2base`` (eye-in-hand) or ``target2gripper`` (eye-to-hand).
        target, intrinsics: the target and the camera (``CameraIntrinsics``) for the view check.
        distance_m: camera-target distance the ring starts from (m); with the default constraints
            the camera stays at least 0.95 of it from the target.
        robot: the arm's reach model (``hecal.cell.world.RobotModel``); default: the shipped
            simulated world's UR-class arm. ``constraints`` (:class:`hecal.planning.optimiser.Constraints`)
            replaces the constraints altogether.
        optimise: False gives the starting ring (Tsai & Lenz's, alternating tilt and roll).
        on_progress: ``Callable[[str], None]`` called with one short line at each stage (see
            :func:`hecal.planning.optimiser.plan_stations`).
        arm_parameters: plan for the arm's kinematic parameters too (``PlanRequest.arm_parameters``;
            None: when the default solve estimates them).
    """
    check_setup(setup)
    if not MIN_STATIONS <= n_stations <= MAX_STATIONS:
        raise BadInputError(f"{n_stations} stations: a plan needs at least {MIN_STATIONS} and at most {MAX_STATIONS} "
                            "(10 to 20 is typical)")
    if constraints is None:
        if robot is None:
            from hecal.cell.world import load_world

            robot = load_world().robot
        # Not closer than 0.95 distance_m: the bound would gain little more (0.212 -> 0.195 mrad at
        # 12 stations) and close oblique views cost the dry-run's renderer 2.4x the time.
        floor_m = min(0.95 * distance_m, Constraints().max_distance_m / 2)
        constraints = Constraints.for_robot(robot, min_distance_m=floor_m)
    request = PlanRequest(
        n_stations,
        setup,
        np.asarray(hand_eye, float),
        np.asarray(fixed, float),
        target,
        intrinsics,
        constraints=constraints,
        distance_m=distance_m,
        arm_parameters=arm_parameters,
    )
    return make_plan(request, optimise=optimise, on_progress=on_progress, accuracy=accuracy)


# ============================================================================================ files
def plan_document(plan: Plan, relative: bool | None = None) -> dict:
    """The plan as the plain dict of a plan file (JSON- and YAML-ready): ``schema_version: 3``, the
    stations relative to the target, when ``relative`` (default: whenever the plan travels), else
    ``schema_version: 2`` with the flange poses in the base frame."""
    relative = plan.travels if relative is None else relative
    if relative and not plan.travels:
        raise BadInputError("this plan cannot be written relative to the target: it has no views "
                            "(a pan-tilt unit's plan, or one that does not say what it was made for)")
    if not relative and plan.relative:
        raise BadInputError("a relative plan has no flange poses to write: anchor it to a cell first")
    key = RELATIVE_KEYS[plan.setup]
    rows = pose_vector_from_transform(plan.cam2target if plan.setup == EYE_IN_HAND else invert(plan.cam2target)) \
        if relative else pose_vector_from_transform(plan.gripper2base)
    stations = []
    for k, (name, row) in enumerate(zip(plan.station_names, rows)):
        station = {"name": str(name), (key if relative else "gripper2base_m_rad"): [round(float(v), 9) for v in row]}
        if plan.joints_rad is not None and not relative:
            station["joints_rad"] = [round(float(v), 9) for v in plan.joints_rad[k]]
        stations.append(station)
    version = PLAN_SCHEMA_VERSION if relative else ABSOLUTE_SCHEMA_VERSION
    data = {"schema_version": version, "setup": plan.setup, "device": plan.device, "stations": stations}
    if plan.pairs is not None:
        data["pairs"] = [[int(i), int(j)] for i, j in plan.pairs]
    for key in ("made_for", "constraints", "predicted", "travel"):
        value = getattr(plan, key)
        if value:
            data[key] = jsonable(value)
    return data


def save_plan(path, plan: Plan, relative: bool | None = None) -> Path:
    """Write a plan as YAML (see the module docstring; :func:`plan_document` for ``relative``)."""
    path = Path(path)
    text = yaml.safe_dump(plan_document(plan, relative), sort_keys=False, default_flow_style=None, width=120)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write the plan ({exc.strerror or exc})") from None
    return path


def _numbers(value, count: int | None, where: str) -> list:
    if (
        not isinstance(value, list)
        or (count is not None and len(value) != count)
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    ):
        size = f"{count} " if count else ""
        raise BadInputFileError(f"{where} must be a list of {size}numbers")
    return [float(v) for v in value]


def load_plan(path) -> Plan:
    """Read a plan file (YAML or JSON, schema version 1 or 2); errors name the file, key and station."""
    path = Path(path)
    data = read_yaml_file(path, "a plan file (YAML or JSON)", "plan one with hecal plan -o PLAN.yaml", missing="plan")
    return plan_from_dict(data, str(path))


def plan_from_dict(data, source: str = "plan") -> Plan:
    """A :class:`Plan` from the contents of a plan file (see :func:`load_plan`)."""
    if not isinstance(data, dict):
        raise BadInputFileError(
            f"{source}: a plan is a mapping with stations (schema_version 2) or "
            "stations_gripper2base_m_rad (schema_version 1)"
        )
    version = data.get("schema_version", 1 if "stations_gripper2base_m_rad" in data else None)
    if version is None:
        raise BadInputFileError(
            f"{source}: schema_version is missing: a plan file starts with schema_version: {PLAN_SCHEMA_VERSION}"
        )
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise BadInputFileError(f"{source}: schema_version = {version!r} must be a whole number >= 1")
    if version > PLAN_SCHEMA_VERSION:
        raise BadInputFileError(
            f"{source}: plan schema {version!r} is newer than this hecal reads ({PLAN_SCHEMA_VERSION}): upgrade hecal"
        )
    setup = data.get("setup", EYE_IN_HAND)
    if setup not in SETUPS:
        raise BadInputFileError(f"{source}: setup {setup!r} is unknown: use eye-in-hand or eye-to-hand")
    if version == 1:
        return _plan_v1(data, source, setup)
    unknown = sorted(set(map(str, data)) - set(PLAN_KEYS))
    if unknown:
        raise BadInputFileError(f"{source}: unknown key(s) {', '.join(unknown)}; a plan has {', '.join(PLAN_KEYS)}")
    device = data.get("device", ARM)
    if device not in DEVICES:
        raise BadInputFileError(f"{source}: device {device!r} is unknown: use arm or pan-tilt")
    stations = data.get("stations")
    if not isinstance(stations, list) or not stations:
        raise BadInputFileError(
            f"{source}: stations must be a list of mappings with gripper2base_m_rad [x, y, z, rx, ry, rz] (m, rad)"
        )
    relative = version >= 3 and device == ARM
    pose_key = RELATIVE_KEYS[setup] if relative else "gripper2base_m_rad"
    station_keys = ("name", pose_key) if relative else STATION_KEYS
    poses, joints, names = [], [], []
    for k, station in enumerate(stations):
        where = f"{source}: station {k}"
        if not isinstance(station, dict) or pose_key not in station:
            raise BadInputFileError(f"{where} needs {pose_key}: [x, y, z, rx, ry, rz] (m, rad)")
        extra = sorted(set(map(str, station)) - set(station_keys))
        if extra:
            raise BadInputFileError(
                f"{where}: unknown key(s) {', '.join(extra)}; a station has {', '.join(station_keys)}"
            )
        row = _numbers(station[pose_key], 6, f"{where} {pose_key}")
        try:
            poses.append(check_transform(transform_from_pose_vector(row), "station", k))
        except BadInputError as exc:
            raise BadInputFileError(f"{source}: {exc}") from None
        if "joints_rad" in station:
            joints.append(_numbers(station["joints_rad"], None, f"{where} joints_rad"))
        names.append(str(station.get("name", f"s{k:02d}")))
    if joints and (len(joints) != len(poses) or len({len(j) for j in joints}) != 1):
        raise BadInputFileError(f"{source}: joints_rad must be given for every station or none, each the same length")
    if device == PAN_TILT and joints and len(joints[0]) != 2:
        raise BadInputFileError(f"{source}: a pan-tilt unit's joints_rad are [pan, tilt] (rad)")
    if len(poses) < 3:
        raise BadInputFileError(f"{source}: {len(poses)} station(s): a plan needs at least 3")
    if len(set(names)) != len(names):
        raise BadInputFileError(f"{source}: station names must be unique")
    n = len(poses)
    pairs = data.get("pairs")
    if pairs is not None:
        if not isinstance(pairs, list) or not all(
            isinstance(p, list)
            and len(p) == 2
            and all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n for i in p)
            and p[0] != p[1]
            for p in pairs
        ):
            raise BadInputFileError(f"{source}: pairs must be a list of [i, j] station indices 0..{n - 1}, i != j")
        pairs = np.array(pairs, dtype=int).reshape(-1, 2)
    sections = {}
    for key in ("made_for", "constraints", "predicted", "travel"):
        value = data.get(key)
        if value is not None and not isinstance(value, dict):
            raise BadInputFileError(f"{source}: {key} must be a mapping")
        sections[key] = value
    made_for = sections["made_for"] or {}
    _check_made_for(made_for, source)
    if sections["constraints"] is not None:
        try:
            Constraints.from_dict(sections["constraints"], f"{source}: constraints")
        except BadInputError as exc:
            raise BadInputFileError(str(exc)) from None
    if relative:
        if "hand_eye_m_rad" not in made_for or "fixed_m_rad" not in made_for:
            raise BadInputFileError(f"{source}: a relative plan needs made_for.hand_eye_m_rad and fixed_m_rad: the "
                                    "estimate it was made with, to anchor it")
        views = np.stack(poses) if setup == EYE_IN_HAND else invert(np.stack(poses))
        return Plan(np.full((n, 4, 4), np.nan), views, setup, device, None, pairs, names, made_for,
                    sections["constraints"], sections["predicted"], sections["travel"], version)
    gripper2base = np.stack(poses)
    plan = Plan(
        gripper2base,
        np.full((n, 4, 4), np.nan),
        setup,
        device,
        np.array(joints) if joints else None,
        pairs,
        names,
        made_for,
        sections["constraints"],
        sections["predicted"],
        sections["travel"],
        version,
    )
    nominal = plan.nominal()
    if nominal is not None:
        plan.cam2target = views_of(gripper2base, *nominal, setup)
    return plan


def anchor_plan(plan: Plan, start_gripper2base, start_target2cam, hand_eye=None, fixed=None) -> Plan:
    """The plan anchored to a cell by one detection at the start pose: flange poses ``(N, 4, 4)``.

    Eye-in-hand, the target is located from the start, ``target2base = start @ X @ target2cam_0``,
    and each station is ``target2base @ cam2target_k @ inv(X)``, with ``X`` (``cam2gripper``) the
    plan's estimate or ``hand_eye``. Eye-to-hand, the camera is located, ``cam2base = start @ Y @
    inv(target2cam_0)``, and each station is ``cam2base @ inv(cam2target_k) @ inv(Y)``, with ``Y``
    (``target2gripper``) the plan's or ``fixed``. The anchored plan's ``made_for`` holds the located
    transform; its views are unchanged.
    """
    nominal = plan.nominal()
    if nominal is None or not np.all(np.isfinite(plan.cam2target)):
        raise BadInputError("this plan does not say what it was made for (made_for.hand_eye_m_rad, fixed_m_rad): "
                            "it cannot be anchored; plan one for this cell (hecal handeye with no --plan)")
    start = check_transform(start_gripper2base, "start pose")
    start_view = check_transform(start_target2cam, "start target2cam")
    x = check_transform(hand_eye, "hand_eye") if hand_eye is not None else nominal[0]
    y = check_transform(fixed, "fixed") if fixed is not None else nominal[1]
    made_for = dict(plan.made_for)
    if plan.setup == EYE_IN_HAND:
        y = start @ x @ start_view  # target2base, located
        gripper2base = y @ plan.cam2target @ invert(x)
    else:
        x = start @ y @ invert(start_view)  # cam2base, located
        gripper2base = x @ invert(plan.cam2target) @ invert(y)
    made_for["hand_eye_m_rad"] = [float(v) for v in pose_vector_from_transform(x)]
    made_for["fixed_m_rad"] = [float(v) for v in pose_vector_from_transform(y)]
    return Plan(gripper2base, plan.cam2target.copy(), plan.setup, plan.device, None, plan.pairs, plan.names,
                made_for, plan.constraints, plan.predicted, plan.travel, ABSOLUTE_SCHEMA_VERSION)


def anchored_to_world(plan: Plan, world) -> Plan:
    """A relative plan placed in ``world`` (a :class:`hecal.cell.world.World`): the world's
    target (eye-in-hand) or camera (eye-to-hand) and the plan's own estimate on the rig side."""
    if not plan.relative:
        return plan
    x, y = plan.nominal()
    if plan.setup == EYE_IN_HAND:
        y = world.geometry(plan.setup)[1]
    else:
        x = world.geometry(plan.setup)[0]
    return _placed(plan, x, y)


def anchored_on_estimate(plan: Plan) -> Plan:
    """A relative plan placed where the estimate it carries (``made_for``: X and Y it was planned
    with) puts the target (eye-in-hand) or the camera (eye-to-hand): on the cell it was made for."""
    if not plan.relative:
        return plan
    return _placed(plan, *plan.nominal())


def _placed(plan: Plan, x: np.ndarray, y: np.ndarray) -> Plan:
    """``plan``'s views as flange poses with hand-eye ``x`` and fixed ``y``; ``made_for`` holds them."""
    if plan.setup == EYE_IN_HAND:
        gripper2base = y @ plan.cam2target @ invert(x)
    else:
        gripper2base = x @ invert(plan.cam2target) @ invert(y)
    made_for = dict(plan.made_for)
    made_for["hand_eye_m_rad"] = [float(v) for v in pose_vector_from_transform(x)]
    made_for["fixed_m_rad"] = [float(v) for v in pose_vector_from_transform(y)]
    return Plan(gripper2base, plan.cam2target.copy(), plan.setup, plan.device, None, plan.pairs, plan.names,
                made_for, plan.constraints, plan.predicted, plan.travel, plan.schema_version)


def _check_made_for(made_for: dict, source: str) -> None:
    for key in ("hand_eye_m_rad", "fixed_m_rad"):
        if key in made_for:
            _numbers(made_for[key], 6, f"{source}: made_for.{key}")
    try:
        if "target" in made_for:
            TargetSpec.from_dict(made_for["target"], f"{source}: made_for.target")
        cam = made_for.get("camera")
        if cam is not None:
            if not isinstance(cam, dict) or not {"camera_matrix", "dist_coeffs", "image_size"} <= set(cam):
                raise BadInputFileError(f"{source}: made_for.camera needs camera_matrix, dist_coeffs and image_size")
            camera_from_document(cam)
    except BadInputFileError:
        raise
    except (BadInputError, TypeError, ValueError) as exc:
        raise BadInputFileError(f"{source}: made_for: {exc}") from None


def _plan_v1(data: dict, source: str, setup: str) -> Plan:
    if "stations_gripper2base_m_rad" not in data:
        raise BadInputFileError(f"{source}: a plan needs stations_gripper2base_m_rad: a list of [x, y, z, rx, ry, rz]")
    rows = data["stations_gripper2base_m_rad"]
    if not isinstance(rows, list):
        raise BadInputFileError(f"{source}: stations_gripper2base_m_rad must be a list of [x, y, z, rx, ry, rz]")
    stations = []
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 6 or not all(isinstance(v, (int, float)) for v in row):
            raise BadInputFileError(f"{source}: station {k} must be six numbers [x, y, z, rx, ry, rz] (m, rad)")
        try:
            stations.append(check_transform(transform_from_pose_vector(row), "station", k))
        except BadInputError as exc:
            raise BadInputFileError(f"{source}: {exc}") from None
    if len(stations) < 3:
        raise BadInputFileError(f"{source}: {len(stations)} station(s): a plan needs at least 3")
    return Plan(np.stack(stations), np.full((len(stations), 4, 4), np.nan), setup, schema_version=1)


# ============================================================================================ check
@dataclass
class PlanCheck:
    """What :func:`check_plan` found: ``problems`` (one line each; empty when the plan is good) and
    ``notes`` (what was checked against what)."""

    problems: list
    notes: list
    analysis: object = None

    @property
    def ok(self) -> bool:
        return not self.problems


def check_plan(path_or_plan, world=None) -> PlanCheck:
    """Check a plan: the file's schema, every station's reach (the world's robot or pan-tilt model
    and the plan's own constraints), the whole target in view, the motion analysis (Chen).

    Views come from what the plan was made for (``made_for``); a plan that does not say (schema
    version 1) is checked with ``world``'s geometry, target and camera. ``world`` defaults to the
    shipped simulated world (``hecal.cell.world.load_world()``).
    """
    from hecal.calibration.analysis import analyze

    problems, notes = [], []
    if isinstance(path_or_plan, Plan):
        plan = path_or_plan
    else:
        try:
            plan = load_plan(path_or_plan)
        except HecalError as exc:
            return PlanCheck([f"schema: {exc}"], notes)
    if world is None:
        from hecal.cell.world import load_world

        world = load_world()
    kind = "ptu" if plan.device == PAN_TILT else "arm"
    notes.append(f"{len(plan)} stations, {plan.setup}, {plan.device}, schema version {plan.schema_version}")
    if plan.relative:
        notes.append(f"relative to the target: checked where {world.source or 'the world'} puts the "
                     f"{'target' if plan.setup == EYE_IN_HAND else 'camera'}")
        plan = anchored_to_world(plan, world)
    # reach: the cell's own model
    if kind == "ptu":
        from hecal.cell.pantilt import PanTiltKinematics

        kin = PanTiltKinematics(world.pan_tilt)
        for k, g in enumerate(plan.gripper2base):
            joints = kin.joints(g)[0]
            if (why := kin.station_problem(g)) is not None:
                problems.append(f"station {k}: {why}")
            if plan.joints_rad is not None and np.max(np.abs(plan.joints_rad[k] - joints)) > 1e-4:
                problems.append(
                    f"station {k}: joints_rad do not give gripper2base_m_rad (off by "
                    f"{math.degrees(np.max(np.abs(plan.joints_rad[k] - joints))):.2f} deg)"
                )
    else:
        reach = world.robot.reach
        for k, g in enumerate(plan.gripper2base):
            if (why := reach.problem(g)) is not None:
                problems.append(f"station {k}: {why}")
    notes.append(f"reach checked against {world.source or 'the default world'} ({kind})")
    # visibility and the plan's own constraints
    nominal = plan.nominal()
    target, camera = plan.target(), plan.camera()
    if nominal is None:
        nominal = world.geometry(plan.setup, kind)
        notes.append("the plan does not say what it was made for: views from the world's geometry")
    target = target or world.target
    camera = camera or world.intrinsics()
    views = views_of(plan.gripper2base, *nominal, plan.setup)
    constraints = (
        Constraints.from_dict(plan.constraints)
        if plan.constraints
        else Constraints(
            min_distance_m=1e-3, max_distance_m=100.0, min_view_angle_rad=0.0, max_view_angle_rad=math.radians(89)
        )
    )
    for line in station_problems(plan.gripper2base, views, target, camera, constraints, plan.joints_rad):
        if line not in problems:
            problems.append(line)
    distance, angle = view_geometry(views)
    notes.append(
        f"views: {distance.min():.3f}-{distance.max():.3f} m from the target, view angle "
        f"{math.degrees(angle.min()):.1f}-{math.degrees(angle.max()):.1f} deg"
    )
    # the motions
    analysis = analyze(plan.gripper2base, invert(robot_side(plan.gripper2base, plan.setup)), plan.setup)
    if not analysis.determined:
        problems.append(f"motions: {analysis.verdict}: {analysis.message}")
    for warning in analysis.warnings:
        problems.append(f"motions: {warning}")
    notes.append(f"motion analysis: {analysis.verdict}")
    return PlanCheck(problems, notes, analysis)


# ============================================================================================ prediction
#: Relative difference between a stored and a recomputed bound above which the stations are not the
#: ones the prediction was made for (a plan file rounds poses to 1e-9: the bound moves by ~1e-9).
STALE_BOUND_RTOL = 1e-6
#: What the prediction of a plan holds that only planning again can redo (Monte Carlo, the ring it started from).
_REPLANNED_ONLY = ("monte_carlo", "start_ring_bound_rotation_rad", "start_ring_bound_translation_m", "optimiser",
                   "cannot_determine")


@dataclass
class Prediction:
    """A plan's ``predicted`` section checked against its stations (:func:`current_prediction`).

    ``values``: the section, with the Cramer-Rao bound and the motion analysis recomputed for the
    stations in the file; ``stale``: the stored numbers were for other stations (a hand-edited plan),
    so what only planning can redo (Monte Carlo, start ring, travel) is left out of ``values``;
    ``stored``: the section as the file holds it.
    """

    values: dict
    stale: bool
    stored: dict


def current_prediction(plan: Plan) -> Prediction | None:
    """The prediction of ``plan`` for the stations it holds now, or None when it has none.

    The bound is :func:`hecal.planning.optimiser.predicted_covariance` of the stations under the
    plan's noise model and nominal X, Y (``made_for``), with the arm's kinematic parameters where the
    plan was made for them (``arm_parameters_of``); the motion analysis is Chen's (as
    :func:`check_plan`). A relative plan's flange poses are placed with its nominal Y (the bound
    does not depend on where the base is). When the file says too little to recompute (no noise
    model or nominal X), the stored section is returned as it is, not stale.
    """
    from hecal.calibration.analysis import analyze

    stored = dict(plan.predicted or {})
    if not stored:
        return None
    nominal = plan.nominal()
    noise = stored.get("noise")
    if nominal is None or not isinstance(noise, dict) or "bound_rotation_rad" not in stored:
        return Prediction(stored, False, stored)
    x, y = nominal
    gripper2base = plan.gripper2base
    if plan.relative:
        gripper2base = y @ plan.cam2target @ invert(x) if plan.setup == EYE_IN_HAND \
            else x @ invert(plan.cam2target) @ invert(y)
    try:
        sigmas = {k: float(v) for k, v in noise.items() if k != "camera_noise_reference_distance_m"}
        reference = noise.get("camera_noise_reference_distance_m")
        model = PlannerNoise(NoiseModel(**sigmas), None if reference is None else float(reference))
        arm_model = stored.get("arm_parameters_of")
        if arm_model is not None and arm_model not in ARM_MODELS:
            raise ValueError(arm_model)
        rotation, translation = bound_of(predicted_covariance(gripper2base, plan.cam2target, x, y, plan.setup, model,
                                                              arm_model))
    except (TypeError, ValueError, np.linalg.LinAlgError):
        rotation = translation = math.inf  # the stations determine nothing: certainly not what was predicted
    analysis = analyze(gripper2base, invert(robot_side(gripper2base, plan.setup)), plan.setup)
    values = {**stored, "bound_rotation_rad": rotation, "bound_translation_m": translation,
              "verdict": analysis.verdict, "message": analysis.message,
              "axis_separation_rad": float(analysis.axis_separation_rad)}
    stale = analysis.verdict != stored.get("verdict") or not all(
        isinstance(stored.get(key), (int, float)) and math.isclose(values[key], stored[key], rel_tol=STALE_BOUND_RTOL)
        for key in ("bound_rotation_rad", "bound_translation_m"))
    if stale:
        for key in _REPLANNED_ONLY:
            values.pop(key, None)
    return Prediction(values, stale, stored)


# ============================================================================================ export
def export_plan(plan: Plan, fmt: str, speed_m_s: float = 0.1, accel_m_s2: float = 0.3, pause_s: float = 1.0,
                tcp=None) -> str:
    """The plan as text: ``csv`` (UR pose vectors, one station a row), ``json`` (the plan file's
    contents) or ``urscript`` (a program that visits each station with ``movel`` and pauses; ``tcp``:
    :func:`export_urscript`)."""
    if plan.relative:
        raise BadInputError("the plan is relative to the target: it has flange poses only once anchored to a cell; "
                            "give an anchor: hecal plan export PLAN --session DIR takes the start of a session "
                            "recorded on that cell")
    if fmt == "csv":
        return export_csv(plan)
    if fmt == "json":
        return json.dumps(plan_document(plan, relative=False), indent=2, allow_nan=False) + "\n"
    if fmt == "urscript":
        return export_urscript(plan, speed_m_s, accel_m_s2, pause_s, tcp)
    raise BadInputError(f"export format {fmt!r} is unknown: use {', '.join(EXPORT_FORMATS)}")


def export_csv(plan: Plan) -> str:
    """``x_m,y_m,z_m,rx_rad,ry_rad,rz_rad`` of every flange pose (base frame, UR pose vectors)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    for row in pose_vector_from_transform(plan.gripper2base):
        writer.writerow([f"{v:.9f}" for v in row])
    return out.getvalue()


def read_csv_export(text: str) -> np.ndarray:
    """``(N, 4, 4)`` flange poses back from :func:`export_csv`'s text."""
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != CSV_HEADER:
        raise BadInputError(f"a plan CSV starts with the header {','.join(CSV_HEADER)}")
    return transform_from_pose_vector(np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float))


def export_urscript(plan: Plan, speed_m_s: float = 0.1, accel_m_s2: float = 0.3, pause_s: float = 1.0,
                    tcp=None) -> str:
    """A URScript program visiting every station: ``movel`` at a capped speed and acceleration
    (``hecal.cell.limits.Limits``) until the flange is at the station's pose, then ``sleep(pause_s)``
    for the picture.

    The program keeps the TCP the pendant has set: each station's flange pose (in the robot's base
    frame, as the controller reports it) is reached through it, ``movel(pose_trans(FLANGE,
    get_tcp_offset()))``. ``tcp`` (a ``(4, 4)`` flange-to-TCP transform) sets another one first,
    ``set_tcp(p[...])``; the flange goes to the same poses either way.
    """
    from hecal.cell.limits import Limits

    if plan.device != ARM:
        raise BadInputError("URScript is for a UR arm: this plan is for a pan-tilt unit (export csv or json)")
    limits = Limits()
    limits.check(speed_m_s, accel_m_s2)
    if not math.isfinite(pause_s) or pause_s < 0:
        raise BadInputError(f"pause {pause_s!r} s must be a number >= 0")
    lines = [
        f"# hecal plan: {len(plan)} stations ({plan.setup}), flange poses in the robot base frame (m, rad)",
        f"# speed {speed_m_s:g} m/s (cap {limits.max_speed_m_s:g}), acceleration {accel_m_s2:g} m/s^2 "
        f"(cap {limits.max_accel_m_s2:g}), pause {pause_s:g} s at each station",
        "def hecal_plan():",
    ]
    if tcp is None:
        lines.insert(2, "# TCP: the pendant's, kept; the flange reaches each pose through it")
    else:
        offset = ", ".join(f"{v:.6f}" for v in pose_vector_from_transform(check_transform(tcp, "tcp")))
        lines.insert(2, f"# TCP: set to p[{offset}] (flange to TCP); the flange reaches each pose through it")
        lines.append(f"  set_tcp(p[{offset}])")
    lines.append(f'  textmsg("hecal plan: {len(plan)} stations")')
    for k, (name, row) in enumerate(zip(plan.station_names, pose_vector_from_transform(plan.gripper2base))):
        pose = ", ".join(f"{v:.6f}" for v in row)
        safe = "".join(ch for ch in str(name) if ch.isalnum() or ch in "-_.")
        lines += [
            f"  # station {k} ({safe})",
            f"  movel(pose_trans(p[{pose}], get_tcp_offset()), a={accel_m_s2:g}, v={speed_m_s:g})",
            f'  textmsg("hecal station {k} {safe}")',
            f"  sleep({pause_s:g})",
        ]
    lines += ['  textmsg("hecal plan done")', "end", "hecal_plan()", ""]
    return "\n".join(lines)


# ============================================================================================ show
def png_path(path) -> Path:
    """``path`` as a :class:`Path` once its name ends ``.png``; a one-line error otherwise."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise BadInputError(f"{path}: the picture is a PNG: give a file name ending .png")
    return path


def plan_figure(plan: Plan, path, world=None) -> Path:
    """A PNG of the stations around the target (matplotlib, Agg): camera positions and optical axes
    in the target frame, numbered in visiting order, the travel path, the target's outline.

    Refuses a ``path`` not ending ``.png`` (:func:`png_path`), before anything is drawn."""
    path = png_path(path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    views = plan.cam2target
    target = plan.target()
    if not np.all(np.isfinite(views)):
        if world is None:
            from hecal.cell.world import load_world

            world = load_world()
        views = views_of(plan.gripper2base, *world.geometry(plan.setup, "ptu" if plan.device == PAN_TILT else "arm"),
                         plan.setup
        )
        target = target or world.target
    fig = plt.figure(figsize=(9, 7), dpi=100)
    ax = fig.add_subplot(projection="3d")
    flip = np.diag([1.0, 1.0, -1.0])  # the camera side (-z of the target) up
    if target is not None:
        corners = pattern_corners(target) @ flip
        loop = np.vstack([corners, corners[:1]])
        ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], color="black", lw=2, label="target")
    centres = views[:, :3, 3] @ flip
    axes = views[:, :3, 2] @ flip
    length = 0.25 * float(np.median(np.linalg.norm(centres, axis=1)))
    ax.plot(centres[:, 0], centres[:, 1], centres[:, 2], color="tab:gray", lw=1, ls="--", label="travel")
    ax.scatter(centres[:, 0], centres[:, 1], centres[:, 2], color="tab:blue", s=30, label="camera")
    for k, (c, a) in enumerate(zip(centres, axes)):
        tip = c + length * a
        ax.plot([c[0], tip[0]], [c[1], tip[1]], [c[2], tip[2]], color="tab:red", lw=1)
        ax.text(c[0], c[1], c[2], f" {k}", fontsize=8)
    span = max(float(np.abs(centres).max()), 0.1)
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_zlim(0, span * 1.2)
    ax.set_xlabel("target x (m)")
    ax.set_ylabel("target y (m)")
    ax.set_zlabel("height above the target (m)")
    title = f"{len(plan)} stations, {plan.setup}, {plan.device}"
    if plan.predicted and "bound_rotation_rad" in plan.predicted:
        title += (
            f"\npredicted bound {plan.predicted['bound_rotation_rad'] * 1e3:.3f} mrad, "
            f"{plan.predicted['bound_translation_m'] * 1e3:.3f} mm"
        )
    ax.set_title(title)
    ax.legend(loc="upper left")
    path = Path(path)
    try:
        fig.savefig(path)
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write the picture ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    return path
