"""The station planner: stations that minimise the predicted error of the hand-eye transform.

A plan starts from Tsai & Lenz's ring (1989, Sec. IV-A: the view above the target rotated about
in-plane axes through the target origin, 360/N degrees apart), with the camera rolled about its
optical axis by alternating angles (a free extra interstation rotation, Sec. III-B), and moves every
station to minimise the Cramer-Rao bound of the noise model (:func:`hecal.calibration.solvers.ml.cramer_rao_bound`):

    f = trace(C_X,rot) + w * trace(C_X,trans)        (rad^2 + w m^2; w = 1: 1 mm counts as 1 mrad)

with the camera's scale (a focal length or a target size off) one more unknown under a prior of
:data:`SCALE_PRIOR_RELATIVE`, marginalised: stations that cannot tell it from X's translation cost
what it would move X by (the bound reported for a plan is the solve's, with the scale known);

(from 8 stations on, eye-in-hand, for an arm of known model, with the arm's kinematic parameters in the
information, as the default solve estimates them: :mod:`hecal.planning.arm_information`; C_X is
then X's block of the inverse, the parameters marginalised), subject to, at every station
(:class:`Constraints`): the whole target inside the image with a
margin, the camera-to-target distance in a range, the view angle (between the target normal and the
line of sight to the target origin) in a range, and the robot's reach, workspace box, floor
clearance and wrist limit, or for a pan-tilt unit its joint limits. The optimiser is scipy's SLSQP.
The Fisher information is a sum of one term per station, so every gradient needs only each
station's own perturbations, evaluated in one vectorised batch.

SLSQP's work per iteration grows with its constraint rows (every bound is two more), so the rows
are kept few without changing what is constrained: station pairs far from their separation and
spacing limits at the start share one row per station (a smooth minimum, never above the true one);
each range's two ends (distance, view angle) share a row; the box of an arm station's parameters is
one row of its own instead of bounds, and the roll, periodic, is free. The starting ring is repaired
one station at a time. SLSQP stops at its iteration limit wherever it is, often just outside the
constraints: from there a few iterations find the nearest point inside. Measured on a shared 2-core
machine, the default world (``benchmarks/planning.py``): 12 / 30 / 60 stations in 0.3 / 1.3 / 6-10 s
(0.5 / 3.8 / 78-94 s before), the same bound within 0.2 %. ``on_progress`` callbacks get a line at
each stage (:func:`plan_stations`), and :func:`plan_for_accuracy` finds the fewest stations that
meet a rotation and a translation target.

A station of an arm has six parameters: the in-plane tilt ``(wx, wy)`` (rad) about an axis through
the aim point, the log of the distance, the roll about the optical axis (rad) and the aim point
``(ax, ay)`` on the target plane (dm)::

    cam2target = Trans(ax, ay, 0) @ Rot(wx, wy, 0) @ Trans(0, 0, -d) @ Rot_z(roll)

A pan-tilt unit's station has two, its joint angles. Two joints cannot roll the camera about its
optical axis or change its distance to the target, and each joint's zero offset is a constant
factor on one side of the loop (:func:`pan_tilt_limitations`).

Stations are then ordered for short travel (nearest neighbour from every start, then 2-opt, on
the move time of the arm or unit), and the prediction is made before anything moves: the analytic
bound, a quick Monte Carlo of the solve on noisy copies of the planned stations, and Chen's motion
analysis (a plan whose motions cannot determine X is refused with the reason).

Frames follow DESIGN.md: ``X`` is ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand),
``Y`` is ``target2base`` or ``target2gripper``; the camera looks at the target from its -z side.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes
import io
import math
import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, is_dataclass, replace

import numpy as np
from scipy.optimize import minimize

from hecal.calibration.arm_error import AUTO_MIN_STATIONS
from hecal.calibration.solvers.ml import noise_jacobians, parameter_jacobian
from hecal.calibration.solvers.pairs import partner_pairs
from hecal.cell.pantilt import PanTiltKinematics
from hecal.cell.reach import Reach, joint_limit_margins, joint_limit_problems
from hecal.cell.ur_kinematics import ARM_MODELS
from hecal.errors import BadInputError, DegenerateMotionError
from hecal.geometry.motions import EYE_IN_HAND, FRAMES, all_pairs, check_setup, flange_poses, robot_side, views_of
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import (
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    rotation_angle,
    transform_distance,
)
from hecal.planning import arm_information
from hecal.planning.views import (
    ARM,
    DEVICES,
    PAN_TILT,
    pattern_corners,
    project_camera_points,
    target_in_view,
    view_geometry,
)

#: Fewest stations a plan may have; Tsai & Lenz's error falls as 1/sqrt(N), 10 to 20 is typical.
MIN_STATIONS = 3
#: The most stations a plan may have (a calibration gains little past 40; hundreds is a typing slip).
MAX_STATIONS = 200
#: Buffers the optimiser keeps from each constraint, so that the exact checks pass afterwards.
BUFFER_PX = 3.0
BUFFER_M = 2e-3
#: Rolls about the line of sight (rad) tried for a starting view the arm cannot take.
START_ROLLS_RAD = tuple(math.radians(a) for a in (90, -90, 180, 45, -45, 135, -135))
#: How far (m) planned wrist centres keep from a UR's shoulder cylinder (where it has no joint solution).
SHOULDER_BUFFER_M = 0.03
BUFFER_RAD = math.radians(0.3)
#: Station pairs whose camera axes are more than this farther apart than the minimum separation, and
#: whose camera centres more than this farther apart than the minimum spacing, at the start of the
#: optimisation share one constraint row per station instead of one row each (see ``_pair_rows``).
#: SLSQP's work per iteration grows with the rows; measured at 60 stations (1770 pairs): 3540 pair
#: rows before, 432 with these screens, the bound within 0.2 % of the one with a row per pair.
PAIR_SCREEN_RAD = math.radians(5.0)
PAIR_SCREEN_M = 0.05
#: The boxed parameters of an arm station (all but the roll, see box_of) and the scale of their
#: margins in the constraint rows (rad and log distance x 10, aim dm x 1: 1 mm / 1 mrad is 0.01).
BOXED = np.array([0, 1, 2, 4, 5])
BOX_SCALE = np.array([10.0, 10.0, 10.0, 1.0, 1.0])
#: Iterations of the step that restores the constraints when the optimiser ends outside them.
RESTORE_ITERATIONS = 20
#: Seconds between the optimiser's progress lines (``on_progress``).
PROGRESS_INTERVAL_S = 2.0
#: The log distance an arm station's parameters reach at most (the box of box_of is far inside it): a
#: wild SLSQP step sees a camera 20x as far, not one whose noise overflows.
LOG_DISTANCE_LIMIT = 3.0
#: Aim-point parameters are in decimetres (keeps the optimiser's variables of similar size).
AIM_SCALE_M = 0.1
#: Closest a target corner may come to the camera plane (m) before it counts as behind the camera.
MIN_DEPTH_M = 0.05
#: Default arm speed (m/s) and angular speed (rad/s) for travel estimates (hecal.cell.limits.Limits caps).
TRAVEL_SPEED_M_S = 0.1
TRAVEL_ANGULAR_SPEED_RAD_S = 0.5
#: Default noise of the prediction: a UR-class arm's absolute accuracy (0.5 mm, 0.5 mrad) and a
#: PnP pose of the target at the reference distance; camera noise grows with distance.
DEFAULT_NOISE = NoiseModel(
    robot_rotation_rad=5e-4, robot_translation_m=5e-4, camera_rotation_rad=5e-4, camera_translation_m=5e-5
)
DEFAULT_NOISE_REFERENCE_M = 0.4
#: Fields of :class:`Constraints` that are the arm's reach model (:class:`hecal.cell.reach.Reach`'s,
#: whose ``kinematics`` is ``arm_kinematics`` here).
REACH_FIELDS = ("reach_min_m", "reach_max_m", "workspace_min_m", "workspace_max_m", "floor_z_m", "floor_clearance_m",
                "max_flange_elevation_rad")
#: Joint speed (rad/s) of a pan-tilt unit's travel estimate.
TRAVEL_JOINT_SPEED_RAD_S = 0.4


# ============================================================================================ inputs
@dataclass(frozen=True)
class Constraints:
    """What every station must satisfy (SI units; None: not constrained).

    Attributes:
        margin_px: the four outer corners of the pattern this far inside the image (px).
        min_distance_m, max_distance_m: camera centre to target origin (m).
        min_separation_rad: smallest rotation between the camera orientations of any two stations
            (rad): the bound alone would put stations on top of each other at a few extreme
            views, which repeats the arm's systematic error instead of averaging it.
        min_spacing_m: smallest distance between the camera centres of any two stations (m), for
            the same reason (an arm's kinematic error changes smoothly with its joints).
        min_view_angle_rad, max_view_angle_rad: angle between the target normal (towards the
            camera) and the line from the target origin to the camera (rad). Head-on views are
            avoided: a planar target seen head-on can flip (hecal.vision.pose's ambiguity check).
        reach_min_m, reach_max_m: flange distance from the base origin (m).
        workspace_min_m, workspace_max_m: ``(3,)`` box the flange stays in (base frame, m).
        floor_z_m: the flange stays at or above this height (m), plus ``floor_clearance_m``.
        max_flange_elevation_rad: how far the tool z axis may point above the horizontal (rad).
        arm_kinematics: a UR model (:data:`hecal.cell.ur_kinematics.ARM_MODELS`): every station needs a joint
            solution, and the wrist stays out of the cylinder around the base axis that has none.
        pan_limits_rad, tilt_limits_rad: ``(lo, hi)`` joint limits of a pan-tilt unit (rad).
    """

    margin_px: float = 20.0
    min_distance_m: float = 0.25
    max_distance_m: float = 0.8
    min_view_angle_rad: float = math.radians(10.0)
    max_view_angle_rad: float = math.radians(45.0)
    min_separation_rad: float = math.radians(10.0)
    min_spacing_m: float = 0.05
    reach_min_m: float | None = None
    reach_max_m: float | None = None
    workspace_min_m: tuple | None = None
    workspace_max_m: tuple | None = None
    floor_z_m: float | None = None
    floor_clearance_m: float = 0.0
    max_flange_elevation_rad: float | None = None
    arm_kinematics: str | None = None
    pan_limits_rad: tuple | None = None
    tilt_limits_rad: tuple | None = None

    def __post_init__(self):
        if not (0 < self.min_distance_m < self.max_distance_m):
            raise BadInputError(
                f"distance range [{self.min_distance_m:g}, {self.max_distance_m:g}] m must be 0 < min < max"
            )
        if not (0 <= self.min_view_angle_rad < self.max_view_angle_rad < math.pi / 2):
            raise BadInputError(
                f"view angle range [{math.degrees(self.min_view_angle_rad):.1f}, "
                f"{math.degrees(self.max_view_angle_rad):.1f}] deg must be 0 <= min < max < 90"
            )
        if self.margin_px < 0:
            raise BadInputError(f"margin {self.margin_px:g} px must be >= 0")

    @classmethod
    def for_robot(cls, robot, **overrides) -> Constraints:
        """Constraints with the reach model of ``robot`` (a ``hecal.cell.world.RobotModel`` or any
        object with its attributes; see :meth:`hecal.cell.reach.Reach.of`)."""
        reach = Reach.of(robot)
        values = {name: getattr(reach, name) for name in REACH_FIELDS}
        values["arm_kinematics"] = reach.kinematics
        return cls(**{**values, **overrides})

    @classmethod
    def for_pan_tilt(cls, model, **overrides) -> Constraints:
        """Constraints with the joint limits of a pan-tilt ``model`` (``PanTiltModel``)."""
        return cls(
            **{
                "pan_limits_rad": tuple(model.pan_limits_rad),
                "tilt_limits_rad": tuple(model.tilt_limits_rad),
                **overrides,
            }
        )

    @property
    def reach(self) -> Reach:
        """The arm's reach model these constraints hold (:class:`hecal.cell.reach.Reach`)."""
        return Reach(**{name: getattr(self, name) for name in REACH_FIELDS}, kinematics=self.arm_kinematics)

    @property
    def joint_limits(self) -> tuple:
        """``(("pan", limits), ("tilt", limits))`` of a pan-tilt unit (limits None: not limited)."""
        return (("pan", self.pan_limits_rad), ("tilt", self.tilt_limits_rad))

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, data: dict, source: str = "constraints") -> Constraints:
        if not isinstance(data, dict):
            raise BadInputError(f"{source}: expected a mapping of constraint fields")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise BadInputError(
                f"{source}: unknown constraint(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        values = {}
        for key, value in data.items():
            if key == "arm_kinematics":
                if value is not None and value not in ARM_MODELS:
                    raise BadInputError(f"{source}: arm_kinematics = {value!r} must be one of {', '.join(ARM_MODELS)}")
                values[key] = value
                continue
            if isinstance(value, list):
                if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                    raise BadInputError(f"{source}: {key} must be a list of numbers")
                value = tuple(float(v) for v in value)
            elif value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise BadInputError(f"{source}: {key} = {value!r} must be a number")
            values[key] = value
        return cls(**values)


@dataclass(frozen=True)
class PlannerNoise:
    """The noise model of the prediction: :class:`NoiseModel` with the camera's sigmas at
    ``reference_distance_m``; at distance ``d`` the camera's rotation sigma scales as ``d / d_ref``
    and its translation sigma as ``(d / d_ref)^2`` (a PnP pose: depth error grows as d^2).
    ``reference_distance_m=None`` keeps the camera noise constant (the plain CRB)."""

    model: NoiseModel = DEFAULT_NOISE
    reference_distance_m: float | None = DEFAULT_NOISE_REFERENCE_M

    def camera_variances(self, distance_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis camera rotation (rad^2) and translation (m^2) variances ``(K,)`` at ``distance_m``."""
        var = self.model.per_axis_variances()
        scale = (
            np.ones_like(distance_m) if self.reference_distance_m is None else distance_m / self.reference_distance_m
        )
        return var[2] * scale**2, var[3] * scale**4

    def to_dict(self) -> dict:
        return {**self.model.to_dict(), "camera_noise_reference_distance_m": self.reference_distance_m}


@dataclass
class PlanRequest:
    """What to plan for.

    Attributes:
        n_stations: how many stations.
        setup: ``eye-in-hand`` or ``eye-to-hand``; device: ``arm`` or ``pan-tilt``.
        hand_eye: nominal ``(4, 4)`` X (``cam2gripper`` or ``cam2base``), a rough guess is enough.
        fixed: nominal ``(4, 4)`` Y (``target2base`` or ``target2gripper``).
        target: the ``TargetSpec``; camera: the ``hecal.vision.intrinsics.CameraIntrinsics`` (or
            anything with its ``camera_matrix``, ``dist_coeffs`` and ``image_size``).
        constraints: :class:`Constraints`; distance_m: the ring's starting distance (m).
        noise: :class:`PlannerNoise`; translation_weight: ``w`` of the objective (rad^2 / m^2).
        pan_tilt: the unit's ``hecal.cell.pantilt.PanTiltKinematics`` (device ``pan-tilt`` only).
        travel_speed_m_s, travel_angular_speed_rad_s: move speeds of an arm's travel estimate;
            travel_joint_speed_rad_s: a pan-tilt unit's joint speed (a ``PanTiltModel``'s ``speed_rad_s``).
        arm_parameters: plan for the arm's kinematic parameters as well, which the solve estimates
            with X (:mod:`hecal.planning.arm_information`); needs ``constraints.arm_kinematics``.
            None (default): when the default solve estimates them, for an arm of known model and
            :data:`hecal.calibration.arm_error.AUTO_MIN_STATIONS` stations or more, eye-in-hand.
    """

    n_stations: int
    setup: str
    hand_eye: np.ndarray
    fixed: np.ndarray
    target: object
    camera: object
    constraints: Constraints = Constraints()
    distance_m: float = 0.4
    device: str = ARM
    noise: PlannerNoise = PlannerNoise()
    translation_weight: float = 1.0
    pan_tilt: PanTiltKinematics | None = None
    travel_speed_m_s: float = TRAVEL_SPEED_M_S
    travel_angular_speed_rad_s: float = TRAVEL_ANGULAR_SPEED_RAD_S
    travel_joint_speed_rad_s: float = TRAVEL_JOINT_SPEED_RAD_S
    arm_parameters: bool | None = None


# ============================================================================================ geometry
def arm_views(params: np.ndarray, distance_m: float) -> np.ndarray:
    """``(..., 4, 4)`` ``cam2target`` of arm station parameters ``(..., 6)`` (see the module docstring)."""
    params = np.asarray(params, float)
    w = np.concatenate([params[..., :2], np.zeros(params.shape[:-1] + (1,))], axis=-1)
    tilt = matrix_from_rotvec(w)
    roll = matrix_from_rotvec(np.concatenate([np.zeros(params.shape[:-1] + (2,)), params[..., 3:4]], axis=-1))
    d = distance_m * np.exp(np.clip(params[..., 2], -LOG_DISTANCE_LIMIT, LOG_DISTANCE_LIMIT))
    aim = np.concatenate([params[..., 4:6] * AIM_SCALE_M, np.zeros(params.shape[:-1] + (1,))], axis=-1)
    position = aim - tilt[..., :, 2] * d[..., None]
    return make_transform(tilt @ roll, position)


def box_of(c: Constraints, distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` ``(6,)`` of an arm station's parameters: the tilt up to 0.2 rad past the largest
    view angle, the log distance 0.1 past the distance range, the aim point within 15 cm of the
    target origin along each axis; the roll is free (it is periodic).

    The optimiser keeps it as one smooth constraint row per station (a smooth minimum), not as
    bounds: SLSQP makes two rows of its subproblem of every bound of every station (measured: the
    60-station plan 1.7x faster this way, the bound the same within 0.1 %)."""
    tilt = c.max_view_angle_rad + 0.2
    log_lo = math.log(c.min_distance_m / distance_m) - 0.1
    log_hi = math.log(c.max_distance_m / distance_m) + 0.1
    return (np.array([-tilt, -tilt, log_lo, -np.inf, -1.5, -1.5]), np.array([tilt, tilt, log_hi, np.inf, 1.5, 1.5]))


def ring_parameters(n: int, tilts_rad, rolls_rad) -> np.ndarray:
    """``(N, 6)`` arm parameters of Tsai & Lenz's ring: tilt about the in-plane axis at azimuth
    ``360 k / N`` degrees, alternating tilts and rolls. With an odd ``N`` the last station takes
    the next roll, so that it does not repeat the first one's view (the ring closes between them)."""
    params = np.zeros((n, 6))
    for k in range(n):
        azimuth = 2 * np.pi * k / n
        params[k, :2] = np.array([np.cos(azimuth), np.sin(azimuth)]) * tilts_rad[k % len(tilts_rad)]
        params[k, 3] = rolls_rad[k % len(rolls_rad)]
    if n > 2 and (n - 1) % len(rolls_rad) == 0:
        params[-1, 3] = rolls_rad[1 % len(rolls_rad)]
    return params


def pan_tilt_limitations(setup: str) -> list[str]:
    """What two joints cannot determine or do (one sentence each), for ``setup``."""
    check_setup(setup)
    # gripper2base(pan + e, tilt) = Rz(e) @ gripper2base(pan, tilt) (a constant factor on the base
    # side) and gripper2base(pan, tilt + e) = gripper2base(pan, tilt) @ K(e) (on the plate side).
    if setup == EYE_IN_HAND:
        offsets = (
            "the tilt joint's zero offset (and any error of the plate's mounting) is a constant factor on "
            "the plate side of every pose: it cannot be told apart from cam2gripper and goes into it; the "
            "pan joint's goes into target2base"
        )
    else:
        offsets = (
            "the pan joint's zero offset is a constant factor on the base side of every pose: it cannot be "
            "told apart from cam2base and goes into it; the tilt joint's goes into target2gripper"
        )
    return [
        offsets,
        "two joints cannot roll the camera about its optical axis or change its distance to the target: the "
        "views are fixed by the mounting, so the plan can only choose pan/tilt combinations",
        "motions of one joint alone are coaxial (all about the pan axis, or all about one tilt axis): only "
        "stations that change both joints give screw axes that are neither parallel nor coaxial",
    ]


# ============================================================================================ the problem
class _Problem:
    """The optimisation problem of a :class:`PlanRequest`, vectorised over stations."""

    def __init__(self, request: PlanRequest):
        self.r = request
        self.setup = check_setup(request.setup)
        if request.device not in DEVICES:
            raise BadInputError(f"device {request.device!r} is unknown: use arm or pan-tilt")
        self.x = np.asarray(request.hand_eye, float)
        self.y = np.asarray(request.fixed, float)
        self.camera = request.camera
        self.corners = pattern_corners(request.target)
        self.c = request.constraints
        self.ptu = request.device == PAN_TILT
        if self.ptu and request.pan_tilt is None:
            raise BadInputError("a pan-tilt plan needs the unit's kinematics (PlanRequest.pan_tilt)")
        self.n_params = 2 if self.ptu else 6
        wanted = request.arm_parameters
        if wanted is None:  # eye-to-hand, the optimiser gains 6 % on the ring at 8 stations with them: not yet
            wanted = (self.c.arm_kinematics is not None and request.n_stations >= AUTO_MIN_STATIONS
                      and self.setup == EYE_IN_HAND)
        if wanted and not self.ptu and self.c.arm_kinematics is None:
            raise BadInputError("planning for the arm's kinematic parameters needs its model: give the "
                                "constraints' arm_kinematics (ur3e, ur5e, ur10e or ur16e)")
        self._set_arm(self.c.arm_kinematics if wanted and not self.ptu else None, request.translation_weight)
        if not self.ptu:
            self.box = box_of(self.c, request.distance_m)

    def _set_arm(self, model: str | None, translation_weight: float = 1.0) -> None:
        """Plan for the kinematic parameters of the UR ``model`` (None: X and Y alone): the
        objective's weight and the prior, over (X, Y) or (X, Y, the parameters)."""
        self.arm_model = model
        self.kinematics = ARM_MODELS[model] if model is not None else None
        extra = len(arm_information.PARAMETERS) if model is not None else 0
        w = translation_weight
        self.weight = np.diag([1.0, 1.0, 1.0, w, w, w] + [0.0] * (6 + extra + 1))
        arm_prior = 1.0 / arm_information.PRIOR_VARIANCE if extra else np.zeros(0)
        self.prior = np.diag(np.concatenate([np.zeros(12), arm_prior, [1.0 / SCALE_PRIOR_RELATIVE**2]]))

    # ------------------------------------------------------------------ stations
    def poses(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(gripper2base, cam2target)``, each ``(K, 4, 4)``, of ``(K, n_params)`` parameters."""
        if self.ptu:
            gripper2base = self.r.pan_tilt.gripper2base(params[:, 0], params[:, 1])
            return gripper2base, views_of(gripper2base, self.x, self.y, self.setup)
        views = arm_views(params, self.r.distance_m)
        return flange_poses(views, self.x, self.y, self.setup), views

    def joints(self, gripper2base: np.ndarray) -> np.ndarray:
        """``(K, 6)`` joints (rad) of flange poses ``(K, 4, 4)``: the working posture's branch
        (:func:`hecal.planning.arm_information.station_joints`)."""
        return arm_information.station_joints(self.kinematics, gripper2base)

    def information(self, gripper2base: np.ndarray, cam2target: np.ndarray) -> np.ndarray:
        """``(D, D)``: the stations' Fisher information with the prior (D = 12, or 12 + the planned
        arm parameters, then the log of the camera's scale); its inverse is the objective's covariance."""
        joints = self.joints(gripper2base) if self.kinematics is not None else None
        return self.fisher(gripper2base, cam2target, joints).sum(axis=0) + self.prior

    def fisher(self, gripper2base: np.ndarray, cam2target: np.ndarray, joints=None) -> np.ndarray:
        """``(K, D, D)`` Fisher information of each station about (X rot, X trans, Y rot, Y trans),
        planning for the arm's parameters those at the stations' ``joints`` ``(K, 6)``, and the log of
        the camera's scale (:data:`SCALE_PRIOR_RELATIVE`)."""
        target2cam = invert(cam2target)
        j_r, j_c = noise_jacobians(gripper2base, target2cam, self.x, self.y, self.setup)
        j = parameter_jacobian(gripper2base, target2cam, self.x, self.y, self.setup)
        var = self.r.noise.model.per_axis_variances()
        if self.kinematics is not None:
            j = np.concatenate([j, j_r @ arm_information.parameter_jacobian(self.kinematics, joints)], axis=2)
        # the log of the scale of the camera's translations (a focal length or target size off): a
        # perturbation of the translation by s t_C (noise_jacobians' v_c)
        j = np.concatenate([j, j_c[:, :, 3:] @ target2cam[:, :3, 3:]], axis=2)
        if self.kinematics is not None:
            var = var.copy()
            var[:2] = NoiseModel(*arm_information.RESIDUAL_ROBOT_NOISE, 1.0, 1.0).per_axis_variances()[:2]
        s_r = np.diag(np.repeat(var[:2], 3))
        distance, _ = view_geometry(cam2target)
        var_cr, var_ct = self.r.noise.camera_variances(distance)
        s_c = np.zeros((len(distance), 6, 6))
        s_c[:, [0, 1, 2], [0, 1, 2]] = var_cr[:, None]
        s_c[:, [3, 4, 5], [3, 4, 5]] = var_ct[:, None]
        sigma = j_r @ s_r @ np.swapaxes(j_r, 1, 2) + j_c @ s_c @ np.swapaxes(j_c, 1, 2)
        sigma = sigma + (1e-10 * np.trace(sigma, axis1=1, axis2=2)[:, None, None] / 6 + 1e-30) * np.eye(6)
        return np.swapaxes(j, 1, 2) @ np.linalg.solve(sigma, j)

    def constraint_values(self, gripper2base: np.ndarray, cam2target: np.ndarray, params: np.ndarray) -> np.ndarray:
        """``(K, m)`` constraint values, each >= 0 when satisfied (with the buffers), of similar scale."""
        c, out = self.c, []
        target2cam = invert(cam2target)
        corners_cam = np.einsum("kij,pj->kpi", target2cam[:, :3, :3], self.corners) + target2cam[:, None, :3, 3]
        uv = project_camera_points(self.camera, corners_cam)
        w, h = self.camera.image_size
        m = c.margin_px + BUFFER_PX
        image = [
            (uv[..., 0] - m) / 100,
            (w - 1 - m - uv[..., 0]) / 100,
            (uv[..., 1] - m) / 100,
            (h - 1 - m - uv[..., 1]) / 100,
            (corners_cam[..., 2] - MIN_DEPTH_M) * 10,
        ]
        out = [_softmin(np.concatenate(image, axis=1))[:, None]]
        # A range's two ends share a row: their smooth minimum is the nearer end's margin to within
        # exp(-width / T) (the ranges are far wider than SOFTMIN_T), one row fewer for SLSQP each.
        distance, angle = view_geometry(cam2target)
        ends = [(distance - c.min_distance_m - BUFFER_M) * 10, (c.max_distance_m - BUFFER_M - distance) * 10]
        out.append(_softmin(np.stack(ends, axis=1))[:, None])
        cos_angle = np.cos(angle)
        ends = [
            (cos_angle - math.cos(c.max_view_angle_rad - BUFFER_RAD)) * 10,
            (math.cos(c.min_view_angle_rad + BUFFER_RAD) - cos_angle) * 10,
        ]
        out.append(_softmin(np.stack(ends, axis=1))[:, None])
        place = [c.reach.margins(gripper2base, BUFFER_M, BUFFER_RAD, SHOULDER_BUFFER_M) * 10]
        if self.ptu:
            place.append(joint_limit_margins(params, c.joint_limits, BUFFER_RAD))
        place = [m for m in place if m.shape[1]]
        if place:
            out.append(_softmin(np.concatenate(place, axis=1))[:, None])
        if not self.ptu:  # the box of an arm station's parameters (see box_of), a row of its own
            lo, hi = self.box[0][BOXED], self.box[1][BOXED]
            boxed = params[:, BOXED]
            out.append(_softmin(np.concatenate([(boxed - lo) * BOX_SCALE, (hi - boxed) * BOX_SCALE], axis=1))[:, None])
        return np.concatenate(out, axis=1)

    # ------------------------------------------------------------------ exact checks
    def station_problems(self, gripper2base: np.ndarray, cam2target: np.ndarray, joints=None) -> list[str]:
        """One line per station that breaks a constraint (exact, no buffers), ``station k: why``."""
        return station_problems(gripper2base, cam2target, self.r.target, self.camera, self.c, joints)

    def stations_breaking(self, gripper2base: np.ndarray, cam2target: np.ndarray) -> set[int]:
        """The indices of the stations that break a constraint, alone or with another."""
        problems = indexed_station_problems(gripper2base, cam2target, self.r.target, self.camera, self.c)
        return {k for stations, _ in problems for k in stations}

    # ------------------------------------------------------------------ objective
    def objective_of(self, info: np.ndarray) -> float:
        cov = np.linalg.inv(info)
        return float(np.trace(self.weight @ cov))

    def covariance(self, gripper2base: np.ndarray, cam2target: np.ndarray) -> np.ndarray:
        """``(12, 12)`` the bound of (X, Y) at these stations (the arm's parameters marginalised, the
        camera's scale known, as the solve takes it: the objective alone holds it unknown)."""
        return np.linalg.inv(self.information(gripper2base, cam2target)[:-1, :-1])[:12, :12]


#: How well the camera's scale is known before the stations (relative, 1 sigma): a focal length or a
#: target's square size is rarely known better than 0.2 %. The objective holds it as an unknown with
#: this prior, so a plan whose stations cannot tell a scale error from X's translation (a board held
#: at one distance from the camera) pays for it and spreads its distances; the bound a plan reports
#: is the solve's, with the scale known.
SCALE_PRIOR_RELATIVE = 2e-3

#: Temperature of the smooth minimum that folds a group of constraints into one row (scaled units:
#: 2 px, 2 mm); it is below the true minimum by at most T log(rows), so it errs on the safe side.
SOFTMIN_T = 0.02


def _softmin(values: np.ndarray) -> np.ndarray:
    """Smooth minimum over the last axis: ``-T log sum exp(-v / T)`` (<= min)."""
    low = values.min(axis=-1, keepdims=True)
    return low[..., 0] - SOFTMIN_T * np.log(np.exp(-(values - low) / SOFTMIN_T).sum(axis=-1))


def station_problems(gripper2base, cam2target, target, camera, constraints: Constraints, joints=None) -> list[str]:
    """``station k: why`` for every station of ``gripper2base`` / ``cam2target`` ``(N, 4, 4)`` that
    breaks ``constraints``: the whole target in view with the margin (OpenCV's projection), the
    distance and view angle ranges, reach, workspace, floor and wrist, joint limits; ``stations i and
    j: why`` for pairs too alike."""
    return [text for _, text in indexed_station_problems(gripper2base, cam2target, target, camera, constraints,
                                                         joints)]


def indexed_station_problems(gripper2base, cam2target, target, camera, constraints: Constraints,
                             joints=None) -> list[tuple[tuple[int, ...], str]]:
    """:func:`station_problems` with the stations each line is about: ``((k,), text)`` or ``((i, j), text)``."""
    c, problems = constraints, []
    distance, angle = view_geometry(cam2target)
    for k in range(len(gripper2base)):
        why = []
        if not target_in_view(
            target, invert(cam2target[k]), camera.camera_matrix, camera.dist_coeffs, camera.image_size, c.margin_px
        ):
            why.append(f"the whole target is not in the image with a {c.margin_px:g} px margin")
        if not c.min_distance_m - 1e-6 <= distance[k] <= c.max_distance_m + 1e-6:
            why.append(
                f"the camera is {distance[k]:.3f} m from the target, outside "
                f"[{c.min_distance_m:.3f}, {c.max_distance_m:.3f}] m"
            )
        if not c.min_view_angle_rad - 1e-6 <= angle[k] <= c.max_view_angle_rad + 1e-6:
            why.append(
                f"the view angle {math.degrees(angle[k]):.1f} deg is outside "
                f"[{math.degrees(c.min_view_angle_rad):.1f}, {math.degrees(c.max_view_angle_rad):.1f}] deg"
            )
        why += c.reach.problems(gripper2base[k])
        if joints is not None:
            why += joint_limit_problems(joints[k], c.joint_limits)
        problems += [((k,), f"station {k}: {w}") for w in why]
    if c.min_separation_rad > 0 and len(cam2target) > 1:
        pairs = all_pairs(len(cam2target))
        apart = rotation_angle(np.swapaxes(cam2target[pairs[:, 0], :3, :3], 1, 2) @ cam2target[pairs[:, 1], :3, :3])
        for (i, j), angle_ij in zip(pairs, apart):
            if angle_ij < c.min_separation_rad - 1e-6:
                problems.append(((i, j), f"stations {i} and {j}: the camera turns only {math.degrees(angle_ij):.1f} "
                                 f"deg between them (at least {math.degrees(c.min_separation_rad):.1f} deg)"))
    if c.min_spacing_m > 0 and len(cam2target) > 1:
        pairs = all_pairs(len(cam2target))
        gaps = np.linalg.norm(cam2target[pairs[:, 0], :3, 3] - cam2target[pairs[:, 1], :3, 3], axis=1)
        for (i, j), gap in zip(pairs, gaps):
            if gap < c.min_spacing_m - 1e-6:
                problems.append(((i, j), f"stations {i} and {j}: the camera centres are only {gap * 1e3:.0f} mm "
                                 f"apart (at least {c.min_spacing_m * 1e3:.0f} mm)"))
    return problems


# ============================================================================================ prediction
def predicted_covariance(gripper2base, cam2target, hand_eye, fixed, setup, noise: PlannerNoise = PlannerNoise(),
                         arm_model: str | None = None):
    """``(12, 12)`` Cramer-Rao bound of (X rot, X trans, Y rot, Y trans) for noise-free stations
    ``(N, 4, 4)`` under ``noise`` (equal to :func:`hecal.calibration.solvers.ml.cramer_rao_bound` when the
    camera noise does not scale with distance); with ``arm_model`` (a UR model name), the bound with
    that arm's kinematic parameters estimated too (:mod:`hecal.planning.arm_information`)."""
    problem = _Problem.__new__(_Problem)
    problem.r = PlanRequest(len(gripper2base), setup, hand_eye, fixed, None, None, noise=noise)
    problem.setup, problem.x, problem.y = setup, np.asarray(hand_eye, float), np.asarray(fixed, float)
    problem._set_arm(arm_model)
    return problem.covariance(np.asarray(gripper2base, float), np.asarray(cam2target, float))


def station_information(gripper2base, cam2target, hand_eye, fixed, setup,
                        noise: PlannerNoise = PlannerNoise()) -> np.ndarray:
    """``(K, 12, 12)``: each station's Fisher information about (X rot, X trans, Y rot, Y trans)
    under ``noise``, the camera's scale known: the terms whose sum :func:`predicted_covariance`
    inverts (without the arm's parameters), for stations ``(K, 4, 4)`` one at a time."""
    problem = _Problem.__new__(_Problem)
    problem.r = PlanRequest(len(gripper2base), setup, hand_eye, fixed, None, None, noise=noise)
    problem.setup, problem.x, problem.y = setup, np.asarray(hand_eye, float), np.asarray(fixed, float)
    problem._set_arm(None)
    return problem.fisher(np.asarray(gripper2base, float), np.asarray(cam2target, float))[:, :12, :12]


def bound_of(covariance: np.ndarray) -> tuple[float, float]:
    """RMS rotation (rad) and translation (m) error bound of X: sqrt of the traces of its blocks."""
    return float(np.sqrt(np.trace(covariance[:3, :3]))), float(np.sqrt(np.trace(covariance[3:6, 3:6])))


def monte_carlo(
    gripper2base,
    cam2target,
    hand_eye,
    fixed,
    setup,
    noise: PlannerNoise = PlannerNoise(),
    trials: int = 50,
    seed: int = 0,
    method: str = "ml",
    on_progress: Callable[[str], None] | None = None,
) -> dict:
    """RMS error of X over ``trials`` solves of noisy copies of the planned stations.

    Noise as :class:`PlannerNoise` (rotation ``R Exp(omega)``, translation ``t + v``, per-axis
    sigma / sqrt(3)); each trial is solved by ``hecal.calibrate(method, sigma=noise.model)``.
    ``on_progress`` is called with a line at the start and every :data:`PROGRESS_INTERVAL_S` seconds.
    """
    from hecal.calibration.pipeline import calibrate
    from hecal.errors import HecalError

    rng = np.random.default_rng(seed)
    target2cam = invert(cam2target)
    distance, _ = view_geometry(cam2target)
    var = noise.model.per_axis_variances()
    var_cr, var_ct = noise.camera_variances(distance)
    n, errors, failed = len(gripper2base), [], 0
    if on_progress is not None:
        on_progress(f"Monte Carlo: {trials} noisy solves of the plan ({method})")
    said = time.monotonic()
    for trial in range(trials):
        if on_progress is not None and time.monotonic() - said >= PROGRESS_INTERVAL_S:
            said = time.monotonic()
            on_progress(f"Monte Carlo: {trial}/{trials} solves")
        g = _perturb(gripper2base, np.sqrt(var[0]), np.sqrt(var[1]), rng)
        c = _perturb(target2cam, np.sqrt(var_cr)[:, None], np.sqrt(var_ct)[:, None], rng, n)
        try:
            result = calibrate(g, c, setup=setup, method=method, sigma=noise.model if method == "ml" else None)
        except HecalError:
            failed += 1
            continue
        errors.append(transform_distance(result.transform, hand_eye))
    errors = np.array(errors).reshape(-1, 2)
    rms = np.sqrt(np.mean(errors**2, axis=0)) if len(errors) else np.array([np.nan, np.nan])
    return {
        "trials": int(trials),
        "method": method,
        "failed": int(failed),
        "seed": int(seed),
        "rms_rotation_rad": float(rms[0]),
        "rms_translation_m": float(rms[1]),
    }


def _perturb(a2b, sigma_rot, sigma_trans, rng, n=None):
    n = len(a2b)
    omega = rng.normal(size=(n, 3)) * (np.broadcast_to(sigma_rot, (n, 1)))
    v = rng.normal(size=(n, 3)) * (np.broadcast_to(sigma_trans, (n, 1)))
    return make_transform(a2b[:, :3, :3] @ matrix_from_rotvec(omega), a2b[:, :3, 3] + v)


def motion_verdict(gripper2base, cam2target, setup):
    """Chen's analysis of the planned (noise-free) stations: a :class:`~hecal.calibration.analysis.MotionAnalysis`."""
    from hecal.calibration.analysis import analyze

    return analyze(gripper2base, invert(cam2target), setup)


# ============================================================================================ travel
def move_costs(
    gripper2base,
    speed_m_s=TRAVEL_SPEED_M_S,
    angular_speed_rad_s=TRAVEL_ANGULAR_SPEED_RAD_S,
    joints=None,
    joint_speed_rad_s=None,
) -> np.ndarray:
    """``(N, N)`` move times (s) between stations: ``max(|dt| / speed, angle / angular speed)`` for an
    arm (the simulated arm's model), ``max |d joint| / joint speed`` for a pan-tilt unit."""
    if joints is not None:
        joints = np.asarray(joints, float)
        return np.abs(joints[:, None, :] - joints[None, :, :]).max(axis=-1) / joint_speed_rad_s
    rot, trans = transform_distance(gripper2base[:, None], gripper2base[None, :])
    return np.maximum(trans / speed_m_s, rot / angular_speed_rad_s)


def order_stations(costs: np.ndarray) -> np.ndarray:
    """An open path through every station with a short total cost: nearest neighbour from every
    start, the best improved by 2-opt (segment reversals) until no reversal shortens it."""
    n = len(costs)
    best, best_cost = None, np.inf
    for start in range(n):
        path, left = [start], set(range(n)) - {start}
        while left:
            nxt = min(left, key=lambda j: costs[path[-1], j])
            path.append(nxt)
            left.remove(nxt)
        path = _two_opt(np.array(path), costs)
        cost = path_cost(path, costs)
        if cost < best_cost - 1e-12:
            best, best_cost = path, cost
    return best


def _two_opt(path: np.ndarray, costs: np.ndarray) -> np.ndarray:
    path = path.copy()
    n, improved = len(path), True
    while improved:
        improved = False
        for i in range(0, n - 1):
            for j in range(i + 1, n):
                # reverse path[i..j]: edges (i-1, i) and (j, j+1) become (i-1, j) and (i, j+1)
                before = (costs[path[i - 1], path[i]] if i > 0 else 0.0) + (
                    costs[path[j], path[j + 1]] if j < n - 1 else 0.0
                )
                after = (costs[path[i - 1], path[j]] if i > 0 else 0.0) + (
                    costs[path[i], path[j + 1]] if j < n - 1 else 0.0
                )
                if after < before - 1e-12:
                    path[i : j + 1] = path[i : j + 1][::-1]
                    improved = True
    return path


def path_cost(path, costs) -> float:
    path = np.asarray(path)
    return float(costs[path[:-1], path[1:]].sum())


def travel_of(gripper2base, costs, path=None) -> dict:
    """Travel along ``path`` (default the given order): time (s), translation (m), rotation (rad)."""
    path = np.arange(len(gripper2base)) if path is None else np.asarray(path)
    rot, trans = transform_distance(gripper2base[path[:-1]], gripper2base[path[1:]])
    return {"time_s": path_cost(path, costs), "translation_m": float(np.sum(trans)), "rotation_rad": float(np.sum(rot))}


# ============================================================================================ planning
_BLAS_THREADS = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


@contextlib.contextmanager
def single_thread_blas():
    """OpenBLAS (numpy's and scipy's) on one thread inside the block, as it was after.

    SLSQP solves many small dense subproblems: on a busy 2-core machine threaded BLAS makes them
    several times slower (measured 4x). Does nothing where the libraries cannot be found.
    """
    restore = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line})
        for path in paths:
            lib = ctypes.CDLL(path)
            for get, put in _BLAS_THREADS:
                if hasattr(lib, get) and hasattr(lib, put):
                    getattr(lib, put).argtypes = [ctypes.c_int]
                    restore.append((getattr(lib, put), int(getattr(lib, get)())))
                    getattr(lib, put)(1)
                    break
    except (OSError, AttributeError, ValueError):
        pass
    try:
        yield
    finally:
        for put, threads in restore:
            with contextlib.suppress(Exception):
                put(threads)


@dataclass
class PlannedStations:
    """What :func:`plan_stations` returns (the ordered stations and the figures about them)."""

    gripper2base: np.ndarray
    cam2target: np.ndarray
    joints_rad: np.ndarray | None
    pairs: np.ndarray
    covariance: np.ndarray
    start_covariance: np.ndarray
    travel: dict
    analysis: object
    optimiser: dict
    notes: list
    arm_model: str | None = None


#: Plans made in this process, by request: the same request (a test suite's or a benchmark's many
#: runs of one cell) is planned once; the optimiser is deterministic, so the answer is the same.
_PLANNED: dict[bytes, tuple[PlannedStations, list[str]]] = {}
_PLANNED_MAX = 32


class _KeyPickler(pickle.Pickler):
    """Pickles a request for a key: a dataclass by its type and fields alone (not what it caches
    beside them), OpenCV's objects (a board's ArUco dictionary, made from the target spec's own
    fields) by their type alone."""

    def reducer_override(self, obj):
        kind = type(obj)
        if kind.__module__.startswith("cv2"):
            return str, (kind.__qualname__,)
        if is_dataclass(obj) and not isinstance(obj, type):
            return tuple, ((kind.__module__, kind.__qualname__, *(getattr(obj, f.name) for f in fields(obj))),)
        return NotImplemented


def _request_key(*request) -> bytes | None:
    """The bytes that tell a planning request from another, or None when it cannot be pickled."""
    buffer = io.BytesIO()
    try:
        _KeyPickler(buffer).dump(request)
    except (pickle.PicklingError, TypeError, AttributeError):
        return None
    return buffer.getvalue()


def plan_stations(
    request: PlanRequest,
    optimise: bool = True,
    max_iterations: int = 100,
    on_progress: Callable[[str], None] | None = None,
) -> PlannedStations:
    """Plan ``request.n_stations`` stations (see the module docstring).

    ``on_progress`` is called with one short line at each stage (the start ring, the optimiser's
    bound every :data:`PROGRESS_INTERVAL_S` seconds, the ordering), for a console to print. A request
    planned before in this process is answered from memory (a copy), its lines said again.

    Raises:
        BadInputError: one line: too few stations, a distance out of reach, a target that does not
            fit the image, no station set that meets the constraints.
        DegenerateMotionError: the planned motions cannot determine X (Chen's verdict).
    """
    key = _request_key(request, optimise, max_iterations, PROGRESS_INTERVAL_S)
    if key is not None and key in _PLANNED:
        planned, lines = _PLANNED[key]
        for line in lines:
            (on_progress or (lambda _: None))(line)
        return copy.deepcopy(planned)
    lines: list[str] = []

    def say(line: str) -> None:
        lines.append(line)
        if on_progress is not None:
            on_progress(line)

    planned = _plan_stations(request, optimise, max_iterations, say)
    if key is not None:
        if len(_PLANNED) >= _PLANNED_MAX:
            _PLANNED.clear()
        _PLANNED[key] = (copy.deepcopy(planned), lines)
    return planned


def check_station_count(n) -> None:
    """A plan's station count: a whole number from :data:`MIN_STATIONS` to :data:`MAX_STATIONS`,
    refused in one line before anything is planned (a count in the thousands would take the
    optimiser hours and its pair tables gigabytes)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not MIN_STATIONS <= n <= MAX_STATIONS:
        raise BadInputError(
            f"{n} stations: a plan needs at least {MIN_STATIONS} and at most {MAX_STATIONS} (10 to 20 is typical; "
            "Tsai & Lenz's error falls as 1/sqrt(N))"
        )


def _plan_stations(request: PlanRequest, optimise: bool, max_iterations: int,
                   say: Callable[[str], None]) -> PlannedStations:
    """:func:`plan_stations` itself, saying its lines through ``say``."""
    on_progress = say
    n = request.n_stations
    check_station_count(n)
    problem = _Problem(request)
    start = _pan_tilt_start(problem) if problem.ptu else _arm_start(problem)
    params, info = start, {"iterations": 0, "message": "not optimised", "objective_start": None, "objective": None}
    g0, v0 = problem.poses(start)
    start_cov = problem.covariance(g0, v0)
    info["objective_start"] = float(np.trace(problem.weight[:12, :12] @ start_cov))
    say(f"planning {n} stations: start ring: bound {_bound_text(start_cov)}")
    if optimise:
        say(f"optimising the bound under the constraints (at most {max_iterations} iterations)")
        with single_thread_blas():
            params, info = _optimise(problem, start, max_iterations, info, on_progress)
    gripper2base, cam2target = problem.poses(params)
    joints = params.copy() if problem.ptu else None
    problems = problem.station_problems(gripper2base, cam2target, joints)
    if problems:  # the optimiser ended outside: the furthest point towards it that is inside
        say(f"stepping back inside the constraints ({len(problems)} problem(s) at the optimiser's end)")
        params, gripper2base, cam2target, joints = _back_inside(problem, start, params)
        info["message"] += "; stepped back inside the constraints"
    cov = problem.covariance(gripper2base, cam2target)
    info["objective"] = float(np.trace(problem.weight[:12, :12] @ cov))
    if optimise:
        say(f"optimised in {info['iterations']} iterations: bound {_bound_text(cov)}")
    analysis = motion_verdict(gripper2base, cam2target, problem.setup)
    if not analysis.determined:
        raise DegenerateMotionError(f"the planned stations cannot determine the answer: {analysis.message}", analysis)
    say("ordering for short travel")
    costs = move_costs(
        gripper2base,
        request.travel_speed_m_s,
        request.travel_angular_speed_rad_s,
        joints,
        request.travel_joint_speed_rad_s if problem.ptu else None,
    )
    unordered = travel_of(gripper2base, costs)
    order = order_stations(costs)
    travel = travel_of(gripper2base, costs, order)
    travel["unordered_time_s"] = unordered["time_s"]
    gripper2base, cam2target = gripper2base[order], cam2target[order]
    joints = joints[order] if joints is not None else None
    notes = pan_tilt_limitations(problem.setup) if problem.ptu else []
    return PlannedStations(
        gripper2base,
        cam2target,
        joints,
        partner_pairs(robot_side(gripper2base, problem.setup)),
        cov,
        start_cov,
        travel,
        analysis,
        info,
        notes,
        problem.arm_model,
    )


#: Station counts :func:`plan_for_accuracy` tries by default.
ACCURACY_MIN_STATIONS = 6
ACCURACY_MAX_STATIONS = 40


def plan_for_accuracy(
    rotation_rad: float,
    translation_m: float,
    request: PlanRequest,
    *,
    min_stations: int = ACCURACY_MIN_STATIONS,
    max_stations: int = ACCURACY_MAX_STATIONS,
    max_iterations: int = 100,
    on_progress: Callable[[str], None] | None = None,
) -> PlannedStations:
    """The plan of :func:`plan_stations` with the fewest stations (``min_stations`` to
    ``max_stations``) whose predicted bound (:func:`bound_of`) is at most ``rotation_rad`` and
    ``translation_m``; ``request.n_stations`` is not used.

    The bound falls about as 1/sqrt(N). Until a count meets the targets, the next count tried is the
    one that law predicts from the last plan, ``N max(bound / target)^2`` (at least doubling the step
    past a count that missed). Then, between the largest count that misses and the smallest that
    meets, the next is the one a power law through those two plans predicts (each of rotation and
    translation), or the middle after two tries that did not halve the range. From 6 to 40 this
    takes 2 to 4 plans when the law holds.

    Raises:
        BadInputError: a target that is not a positive number, a bad range of counts, or no count
            up to ``max_stations`` that meets both (with the bound reached there).
        DegenerateMotionError: as :func:`plan_stations`.
    """
    for name, value in (("rotation", rotation_rad), ("translation", translation_m)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise BadInputError(f"the {name} accuracy {value!r} must be a positive number")
    if not MIN_STATIONS <= min_stations <= max_stations:
        raise BadInputError(
            f"station counts {min_stations} to {max_stations}: need {MIN_STATIONS} <= smallest <= largest"
        )
    say = on_progress or (lambda line: None)
    target = f"{rotation_rad * 1e3:.3g} mrad, {translation_m * 1e3:.3g} mm"
    planned: dict[int, PlannedStations] = {}

    def needed(n: int, others: int | None = None) -> int:
        """The count a power law predicts for both targets: through the plans of ``n`` and ``others``
        stations, or with the exponent 1/2 from ``n`` alone."""
        bound = np.array(bound_of(planned[n].covariance))
        goal = np.array([rotation_rad, translation_m])
        slope = np.full(2, 0.5)
        if others is not None:
            other = np.array(bound_of(planned[others].covariance))
            with np.errstate(divide="ignore", invalid="ignore"):
                fitted = np.log(other / bound) / math.log(n / others)
            slope = np.where(np.isfinite(fitted) & (fitted > 0.05), fitted, 0.5)
        return math.ceil(float(np.max(n * (bound / goal) ** (1.0 / slope))) - 1e-9)

    lo, hi, step, n = min_stations - 1, None, 1, min_stations  # counts <= lo miss; hi meets
    slow = 0  # tries in a row that did not halve the range
    while True:
        say(f"accuracy {target}: trying {n} stations")
        planned[n] = plan_stations(replace(request, n_stations=n), max_iterations=max_iterations,
                                   on_progress=on_progress)
        rot, trans = bound_of(planned[n].covariance)
        ok = rot <= rotation_rad and trans <= translation_m
        say(f"{n} stations: bound {_bound_text(planned[n].covariance)}: {'meets' if ok else 'misses'} {target}")
        width = None if hi is None else hi - lo
        lo, hi = (lo, n) if ok else (n, hi)
        if hi is not None and hi - lo <= 1:
            say(f"{hi} stations is the fewest that meets {target}")
            return planned[hi]
        if hi is None:
            if lo >= max_stations:
                raise BadInputError(
                    f"no plan of up to {max_stations} stations meets {target}: {max_stations} stations reach "
                    f"{rot * 1e3:.3f} mrad, {trans * 1e3:.3f} mm (about {needed(lo)} would, by 1/sqrt(N)); "
                    "relax the targets, or plan from closer (the camera's noise grows with the distance)"
                )
            n = min(max_stations, max(needed(lo), lo + step))
            step *= 2
            continue
        slow = slow + 1 if width is not None and 2 * (hi - lo) > width else 0
        if slow >= 2:
            n, slow = (lo + hi) // 2, 0
        else:
            n = min(hi - 1, max(lo + 1, needed(hi, lo)))


def _bound_text(covariance: np.ndarray) -> str:
    rot, trans = bound_of(covariance)
    return f"{rot * 1e3:.3f} mrad, {trans * 1e3:.3f} mm"


def _first_fit(problem: _Problem, views_at) -> tuple[np.ndarray | None, float | None]:
    """The smallest distance scale (1, 1.05, ... up to the range's maximum) at which ``views_at``
    shows the whole target."""
    cam = problem.camera
    for scale in np.exp(np.arange(0.0, math.log(problem.c.max_distance_m / problem.r.distance_m) + 1e-9, 0.04)):
        view = views_at(scale)
        if target_in_view(
            problem.r.target, invert(view), cam.camera_matrix, cam.dist_coeffs, cam.image_size, problem.c.margin_px
        ):
            return view, scale
    return None, None


def _arm_start(problem: _Problem) -> np.ndarray:
    c, d = problem.c, problem.r.distance_m
    if not c.min_distance_m <= d <= c.max_distance_m:
        raise BadInputError(
            f"--distance-m {d:g} is outside the distance range [{c.min_distance_m:g}, {c.max_distance_m:g}] m"
        )
    # The target must fit the image somewhere in the distance range, seen head-on at worst.
    head_on, _ = _first_fit(problem, lambda s: arm_views(np.array([0, 0, math.log(s), 0, 0, 0.0]), d))
    if head_on is None:
        size, (w, h) = problem.r.target.pattern_size_m, problem.camera.image_size
        raise BadInputError(
            f"the target ({size[0] * 1e3:.0f} x {size[1] * 1e3:.0f} mm) does not fit the {w}x{h} image with a "
            f"{c.margin_px:g} px margin at any distance up to "
            f"{c.max_distance_m:.2f} m: use a smaller target, a wider lens or a larger maximum distance"
        )
    # ... and the flange must reach the view from above at the requested distance.
    own = c.reach.problems(flange_poses(arm_views(np.zeros(6), d), problem.x, problem.y, problem.setup))
    if own:
        distances = np.linspace(c.min_distance_m, c.max_distance_m, 12)
        ok = [
            s
            for s in distances
            if not c.reach.problems(
                flange_poses(
                    arm_views(np.array([0, 0, math.log(s / d), 0, 0, 0.0]), d), problem.x, problem.y, problem.setup
                )
            )
        ]
        hint = (
            f"try --distance-m between {ok[0]:.2f} and {ok[-1]:.2f} m"
            if ok
            else f"no view from {c.min_distance_m:g} to {c.max_distance_m:g} m is reachable: move the target closer"
        )
        raise BadInputError(f"--distance-m {d:g} is out of reach: {own[0]}; {hint}")
    lo, hi = c.min_view_angle_rad, c.max_view_angle_rad
    tilts = (lo + 0.45 * (hi - lo), lo + 0.8 * (hi - lo))
    params = ring_parameters(problem.r.n_stations, tilts, (math.radians(45), math.radians(-45)))
    for k in range(len(params)):  # pull each view back until the whole target is in it
        base = params[k].copy()

        def at(scale, base=base):
            p = base.copy()
            p[2] = math.log(scale)
            return arm_views(p, d)

        view, scale = _first_fit(problem, at)
        if view is None:
            base[3] = 0.0  # a rolled view may not fit; unrolled it is the plain ring
            view, scale = _first_fit(problem, at)
        if view is None:
            raise BadInputError(
                f"the target does not fit the image at a view angle of {math.degrees(tilts[k % 2]):.0f} "
                f"deg up to {c.max_distance_m:.2f} m: lower --max-view-angle-deg or raise --distance-m"
            )
        params[k] = base
        params[k, 2] = math.log(scale) + 0.02
    return _repaired_start(problem, params)


def _repaired_start(problem: _Problem, params: np.ndarray) -> np.ndarray:
    """The ring with each station that breaks a constraint (a UR's wrist in its shoulder cylinder, a
    view too close to another) rolled about the line of sight or tilted the other way, the first
    variant that breaks none; stations that no variant repairs stay as they are.

    A variant is checked in its pairs with the other stations (vectorised), then alone (the exact
    per-station checks): the rest of the ring does not change, so this is the whole check of the
    ring at the cost of one station's (the whole ring per variant was O(N^2) reach checks).
    """
    params = params.copy()
    _, views = problem.poses(params)
    for k in sorted(problem.stations_breaking(*problem.poses(params))):
        for tilt_scale, roll in [(t, r) for t in (1.0, -1.0, 0.6, -0.6) for r in (params[k, 3], *START_ROLLS_RAD)]:
            trial = params[k].copy()
            trial[:2] *= tilt_scale
            trial[3] = roll
            g, v = problem.poses(trial[None])
            if _pair_breaks(problem.c, v[0], np.delete(views, k, axis=0)):
                continue  # too alike another station (the cheap check first)
            if not problem.stations_breaking(g, v):  # and this station alone breaks nothing
                params[k], views[k] = trial, v[0]
                break
    return params


def _pair_breaks(c: Constraints, view: np.ndarray, others: np.ndarray) -> bool:
    """Whether ``view`` ``(4, 4)`` is too alike any of ``others`` ``(M, 4, 4)`` (``cam2target``): the
    pair checks of :func:`indexed_station_problems`, for one station against the rest."""
    if not len(others):
        return False
    if c.min_separation_rad > 0:
        apart = rotation_angle(view[None, :3, :3].swapaxes(1, 2) @ others[:, :3, :3])
        if np.any(apart < c.min_separation_rad - 1e-6):
            return True
    if c.min_spacing_m > 0:
        gaps = np.linalg.norm(others[:, :3, 3] - view[None, :3, 3], axis=1)
        if np.any(gaps < c.min_spacing_m - 1e-6):
            return True
    return False


def _pan_tilt_start(problem: _Problem) -> np.ndarray:
    """Joint angles ``(N, 2)`` on a ring (an ellipse in joint space) around the joints that aim at the
    target, shrunk until every view shows the whole target."""
    c = problem.c
    centre = problem.r.pan_tilt.aim(problem.y[:3, 3] if problem.setup == EYE_IN_HAND else problem.x[:3, 3])
    # refine the aim: the joints whose view puts the target origin closest to the image centre
    cam = problem.camera

    def offcentre(j):
        _, view = problem.poses(j[None])
        p = invert(view)[0][:3, 3]
        if p[2] <= 0:
            return 1e9
        uv = project_camera_points(cam, p)
        return float(np.hypot(*(uv - np.array(cam.image_size) / 2)))

    centre = minimize(offcentre, centre, method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-3}).x
    n = problem.r.n_stations
    phase = 2 * np.pi * np.arange(n) / n
    for radius in np.linspace(math.radians(20), math.radians(1), 40):
        joints = centre + radius * np.stack([np.cos(phase), 0.7 * np.sin(phase)], axis=1)
        for k, limits in ((0, c.pan_limits_rad), (1, c.tilt_limits_rad)):
            if limits is not None:
                joints[:, k] = np.clip(joints[:, k], *limits)
        _, views = problem.poses(joints)
        if all(
            target_in_view(problem.r.target, invert(v), cam.camera_matrix, cam.dist_coeffs, cam.image_size, c.margin_px)
            for v in views
        ):
            return joints
    raise BadInputError(
        f"the target does not fit the {cam.image_size[0]}x{cam.image_size[1]} image from the pan-tilt "
        f"unit with a {c.margin_px:g} px margin: use a smaller target or a wider lens"
    )


def _optimise(problem: _Problem, start: np.ndarray, max_iterations: int, info: dict, on_progress=None):
    n, k = start.shape
    h = 1e-5
    cache = {}
    steps = np.concatenate([np.zeros((1, k)), h * np.eye(k)])
    c = problem.c
    pair_terms = _pair_terms(c, problem.poses(start)[1])

    def evaluate(z):
        key = z.tobytes()
        if key in cache:
            return cache[key]
        p = z.reshape(n, k)
        # the stations, then each parameter perturbed by +h (forward differences): (1 + k) n stations in one batch
        batch = (p[None, :, :] + steps[:, None, :]).reshape(-1, k)
        g, v = problem.poses(batch)
        joints = problem.joints(g) if problem.kinematics is not None else None
        size = len(problem.weight)
        fisher = problem.fisher(g, v, joints).reshape(1 + k, n, size, size)
        cons = problem.constraint_values(g, v, batch).reshape(1 + k, n, -1)
        cov = np.linalg.inv(fisher[0].sum(axis=0) + problem.prior)
        value = float(np.trace(problem.weight @ cov))
        m = cov @ problem.weight @ cov  # d trace(W C) = -trace(C W C dF)
        d_fisher = (fisher[1:] - fisher[0]) / h  # (k, n, D, D)
        grad = -np.einsum("ij,knij->nk", m, d_fisher)
        d_cons = (cons[1:] - cons[0]) / h  # (k, n, rows): block diagonal
        rows = cons.shape[-1]
        jac = np.zeros((n, rows, n, k))
        jac[np.arange(n), :, np.arange(n), :] = np.transpose(d_cons, (1, 2, 0))
        values, jacs = [cons[0].ravel()], [jac.reshape(n * rows, n * k)]
        for quantity, margin, pairs, near in pair_terms:
            x = v[:, :3, :3] if quantity == "rotation" else v[:, :3, 3]
            pair_values, pair_jac = _pair_rows(margin, x.reshape((1 + k, n) + x.shape[1:]), pairs, near, h)
            values.append(pair_values)
            jacs.append(pair_jac)
        out = (value, grad.ravel(), np.concatenate(values), np.concatenate(jacs), cov[:12, :12])
        cache.clear()
        cache[key] = out
        return out

    scale = evaluate(start.ravel())[0]
    if problem.ptu:
        pan = c.pan_limits_rad if c.pan_limits_rad is not None else (-math.pi, math.pi)
        tilt = c.tilt_limits_rad if c.tilt_limits_rad is not None else (-math.pi / 2, math.pi / 2)
        bounds = [tuple(pan), tuple(tilt)] * n
    else:  # the box of an arm's parameters is in the stations' constraint rows (see box_of)
        bounds = None
    progress = {"iteration": 0, "said": time.monotonic()}

    def step(z):
        progress["iteration"] += 1
        now = time.monotonic()
        if on_progress is not None and now - progress["said"] >= PROGRESS_INTERVAL_S:
            progress["said"] = now
            on_progress(f"iteration {progress['iteration']}: bound {_bound_text(evaluate(z)[4])}")

    fit = minimize(
        lambda q: (evaluate(q)[0] / scale, evaluate(q)[1] / scale),
        start.ravel(),
        jac=True,
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "ineq", "fun": lambda q: evaluate(q)[2], "jac": lambda q: evaluate(q)[3]}],
        options={"maxiter": max_iterations, "ftol": 1e-5},
        callback=step,
    )
    z = fit.x
    info = dict(info, iterations=int(fit.nit), message=str(fit.message))
    g, v = problem.poses(z.reshape(n, k))
    broken = problem.station_problems(g, v, z.reshape(n, k) if problem.ptu else None)
    if broken:
        # SLSQP's iterates approach the constraints from outside (the buffers absorb that), and it
        # stops at its iteration limit wherever it is: the nearest point that meets the smooth
        # constraints, found from there in a few more iterations (the bound hardly changes).
        if on_progress is not None:
            on_progress(f"restoring the constraints ({len(broken)} problem(s) at the optimiser's end)")
        end = z.copy()
        fix = minimize(
            lambda q: (0.5 * float(np.sum((q - end) ** 2)), q - end),
            end,
            jac=True,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "ineq", "fun": lambda q: evaluate(q)[2], "jac": lambda q: evaluate(q)[3]}],
            options={"maxiter": RESTORE_ITERATIONS, "ftol": 1e-12},
        )
        if np.all(np.isfinite(fix.x)):
            z = fix.x
            info["message"] += f"; constraints restored in {int(fix.nit)} iterations"
    return z.reshape(n, k), info


def _pair_terms(c: Constraints, views: np.ndarray) -> list:
    """The pair constraints of stations ``views`` ``(N, 4, 4)`` (``cam2target``), each
    ``(quantity, margin, pairs, near)``: ``margin(a, b) >= 0`` keeps two stations' rotations (or
    camera centres) apart, and ``near`` marks the pairs within the screens
    (:data:`PAIR_SCREEN_RAD`, :data:`PAIR_SCREEN_M`) of their limit, which get a row each.

    The rotations are screened on the camera axes: the angle between two axes is at most the
    rotation between the two views, whatever their rolls (and the optimiser turns the rolls a lot).
    """
    n, terms = len(views), []
    if n < 2:
        return terms
    pairs = all_pairs(n)
    i, j = pairs[:, 0], pairs[:, 1]
    if c.min_separation_rad > 0:
        min_cos = math.cos(c.min_separation_rad + BUFFER_RAD)
        axes = views[:, :3, 2]
        screen = math.cos(min(math.pi, c.min_separation_rad + BUFFER_RAD + PAIR_SCREEN_RAD))
        near = np.einsum("pi,pi->p", axes[i], axes[j]) > screen

        def apart(a, b):  # (min cos - cos angle) * 10: >= 0 when the angle between a and b is large enough
            return (min_cos - (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0) * 10

        terms.append(("rotation", apart, pairs, near))
    if c.min_spacing_m > 0:
        spacing = c.min_spacing_m + BUFFER_M
        centres = views[:, :3, 3]
        near = np.linalg.norm(centres[i] - centres[j], axis=1) < spacing + PAIR_SCREEN_M

        def gap(a, b):  # (|a - b|^2 - s^2) / s^2
            return (np.sum((a - b) ** 2, axis=-1) - spacing**2) / spacing**2

        terms.append(("centre", gap, pairs, near))
    return terms


def _pair_rows(margin, x: np.ndarray, pairs: np.ndarray, near: np.ndarray, h: float):
    """Values ``(R,)`` and Jacobian ``(R, n k)`` of pair constraints ``margin(x_i, x_j) >= 0``.

    ``x`` is a per-station quantity ``(1 + k, n, ...)`` at the stations and at each of the ``k``
    parameters perturbed by ``+h`` (forward differences). Each ``near`` pair has a row of its own; the other
    pairs of station ``i`` (with ``i < j``) share one row, their smooth minimum (:func:`_softmin`, at
    most the true minimum, so still every pair is kept apart). Far pairs rarely come close, so the
    rows are O(N) instead of O(N^2), and SLSQP's work per iteration, which grows with the rows, with
    them.
    """
    k = x.shape[0] - 1
    n = x.shape[1]
    i, j = pairs[:, 0], pairs[:, 1]
    base = margin(x[0, i], x[0, j])
    d_i = (margin(x[1:, i], x[0, j]) - base) / h  # (k, P)
    d_j = (margin(x[0, i], x[1:, j]) - base) / h
    own = np.flatnonzero(near)
    jac = np.zeros((len(own), n, k))
    jac[np.arange(len(own)), i[own], :] = d_i[:, own].T
    jac[np.arange(len(own)), j[own], :] = d_j[:, own].T
    values, jacs = [base[own]], [jac.reshape(len(own), n * k)]
    far = np.flatnonzero(~near)  # sorted by i (all_pairs' order): groups are runs of one i
    if len(far):
        fi, fj, v = i[far], j[far], base[far]
        stations, first, group = np.unique(fi, return_index=True, return_inverse=True)
        low = np.minimum.reduceat(v, first)
        e = np.exp(-(v - low[group]) / SOFTMIN_T)
        total = np.add.reduceat(e, first)
        weight = e / total[group]
        folded = np.zeros((len(stations), n, k))
        folded[np.arange(len(stations)), stations, :] = np.add.reduceat((weight * d_i[:, far]).T, first, axis=0)
        folded[group, fj, :] = (weight * d_j[:, far]).T
        values.append(low - SOFTMIN_T * np.log(total))
        jacs.append(folded.reshape(len(stations), n * k))
    return np.concatenate(values), np.concatenate(jacs)


def _back_inside(problem: _Problem, start: np.ndarray, end: np.ndarray):
    """The parameters ``start + t (end - start)`` with the largest ``t`` (halving from 1) that meet every constraint."""
    for t in [0.5**i for i in range(1, 12)] + [0.0]:
        params = start + t * (end - start)
        g, v = problem.poses(params)
        joints = params.copy() if problem.ptu else None
        problems = problem.station_problems(g, v, joints)
        if not problems:
            return params, g, v, joints
    raise BadInputError(
        f"no plan meets every constraint: {problems[0]} (and {len(problems) - 1} more); relax the "
        "constraints (--distance-m, --max-view-angle-deg, --margin-px) or move the target"
    )


def summary_of(planned: PlannedStations, request: PlanRequest, monte: dict | None) -> dict:
    """The ``predicted`` section of a plan file (SI units in every key)."""
    rot, trans = bound_of(planned.covariance)
    rot0, trans0 = bound_of(planned.start_covariance)
    out = {
        "noise": request.noise.to_dict(),
        "translation_weight_rad2_per_m2": request.translation_weight,
        "bound_rotation_rad": rot,
        "bound_translation_m": trans,
        "start_ring_bound_rotation_rad": rot0,
        "start_ring_bound_translation_m": trans0,
        "verdict": planned.analysis.verdict,
        "message": planned.analysis.message,
        "axis_separation_rad": float(planned.analysis.axis_separation_rad),
        "optimiser": planned.optimiser,
    }
    if monte is not None:
        out["monte_carlo"] = monte
    if planned.notes:
        out["cannot_determine"] = list(planned.notes)
    if planned.arm_model is not None:
        out["arm_parameters_of"] = planned.arm_model  # the bound holds that arm's kinematic parameters
    return out


def frames_of(setup: str) -> tuple[str, str]:
    x_name, y_name, _ = FRAMES[setup]
    return x_name, y_name


def pose_vectors(a2b: np.ndarray) -> list:
    return [[round(float(v), 9) for v in row] for row in pose_vector_from_transform(a2b)]
