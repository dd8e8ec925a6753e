"""The simulated cell: one truth that the simulated arm, pan-tilt unit and camera all observe.

A *world* (:class:`World`, a versioned YAML file; :func:`load_world`) says what the cell is: the
true hand-eye transform and where the target is, the target itself, the camera's intrinsics and
image noise, the robot's reach and noise, and how the flange settles after a move. The shipped
default is ``world.yaml`` next to this module.

A :class:`SimulatedCell` is that world running in simulated time: a :class:`SimClock` whose
``sleep`` advances time instantly, the true flange pose at any time, what the controller reports,
and the target as the camera sees it. :func:`get_cell` hands out one cell per
``(world, setup, seed, kind, run)``, so ``open_arm("sim://?seed=3")`` and ``open_camera("sim://?seed=3")``
drive and watch the same cell. The backends are real :class:`~hecal.acquisition.devices.Arm` and
:class:`~hecal.acquisition.devices.Camera` subclasses, so the base classes' policy (station checks, settle
detection, timeouts, stop on error) runs unchanged against them:

* :class:`SimulatedArm` (``sim://``): a 6-DOF arm with a reach, floor, workspace box and wrist
  model, and injected faults (``fault=protective-stop@3``, ``disconnect@5``, ``unreachable@2``);
* :class:`SimulatedPanTilt` (``sim://?kind=ptu``): pan about the base z axis, then tilt about the
  rotated y axis, with joint limits; stations must lie on its 2-DOF manifold
  (:meth:`SimulatedPanTilt.pan_tilt_pose` makes them);
* :class:`SimulatedCamera` (``sim://``): frames rendered by :func:`hecal.fakes.render.render_view`
  from the true ``target2cam`` at the frame's exposure time, so a dry-run detects the target in
  pixels.

Frames and units follow DESIGN.md: transforms ``(4, 4)`` named ``src2dst``, metres, radians,
seconds. Eye-in-hand: ``cam2base(t) = gripper2base(t) @ cam2gripper``, target fixed at
``target2base``. Eye-to-hand: camera fixed at ``cam2base``, ``target2base(t) = gripper2base(t) @
target2gripper``. In both, ``target2cam(t) = inv(cam2base(t)) @ target2base(t)``.

What the controller reports (:meth:`SimulatedCell.reported_gripper2base`) is the true flange pose
with, in this order of origin:

* the settle lag: the reported motion trails the true one through a first-order lag
  (``settle.lag_time_constant_s``), so it arrives a little after the flange;
* the ringing: after every stop the flange itself oscillates along the direction of the move and
  about its rotation axis, ``A exp(-dt / ring_decay_s) sin(2 pi f dt)`` (seen by the camera too);
* the arm's kinematic error (``robot.accuracy_m`` / ``accuracy_rad``, the RMS magnitude of the
  flange error over the poses around the start): joint zero offsets and DH length and twist errors
  of the world's UR model (:class:`hecal.cell.ur_kinematics.KinematicError`, the fake UR
  controller's too), fixed by the seed. The encoders read the joints at which the *true*
  kinematics put the flange where it is; the controller reports the *nominal* kinematics of those
  joints, so the error depends on the joints, as on a real arm;
* a repeatability error drawn for each move (``robot.repeatability_m`` / ``_rad``);
* encoder noise drawn for each read (``robot.encoder_noise_m`` / ``_rad``).

Errors are applied as in :mod:`hecal.geometry.noise`: rotation ``R @ Exp(omega)``, translation ``t + v``,
each sigma the RMS of the 3-D error magnitude (``sigma / sqrt(3)`` per axis). The true flange pose
at rest is the commanded pose. The pan-tilt unit's errors are per joint: a zero offset per axis
(``pan_tilt.accuracy_rad``), a repeatability per move and encoder noise per read, all in joint
space, so its reported pose always lies on its 2-DOF manifold.

Moves run at constant speed (acceleration is not modelled): an arm move from A to B takes
``max(|t_B - t_A| / speed, angle(R_A^T R_B) / angular speed)`` simulated seconds, the rotation
interpolated along the geodesic; a pan-tilt move takes ``max |joint change| / joint speed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hecal.acquisition.devices import Arm, Camera, Clock, DriverURI, Frame
from hecal.cell.pantilt import PanTiltKinematics
from hecal.cell.ur_kinematics import ARM_MODELS, KinematicError
from hecal.cell.world import PanTiltModel, SettleModel, World, load_world
from hecal.errors import BadInputError, DriverOperationError
from hecal.fakes.faults import AT_ONCE, BUMP_AXIS, parse_bump
from hecal.fakes.faults import parse_fault as _parse_fault
from hecal.fakes.render import render_view
from hecal.fakes.ur_robot import HOME_Q
from hecal.geometry.motions import EYE_IN_HAND, check_setup, flange_poses
from hecal.geometry.se3 import (
    check_transform,
    invert,
    make_transform,
    matrix_from_rotvec,
    rotvec_from_matrix,
)
from hecal.vision.intrinsics import CameraIntrinsics
from hecal.vision.targets import TargetSpec

#: Device kinds a cell can hold.
KINDS = ("arm", "ptu")
#: Injected faults (``fault=NAME@STATION``).
FAULTS = ("protective-stop", "disconnect", "unreachable")
#: Fraction of the move at which a protective stop or a disconnect interrupts the motion.
FAULT_AT_FRACTION = 0.5
#: A move of this length (m) or angle (rad) or more rings with the full amplitude; shorter ones less.
RING_FULL_M = 0.05
RING_FULL_RAD = 0.1
#: The kinematic error's RMS is scaled to the world's ``robot.accuracy_m`` / ``accuracy_rad`` over
#: this many reachable views of the target: tilted up to ACCURACY_VIEW_TILT_RAD, rolled up to
#: ACCURACY_VIEW_ROLL_RAD, ACCURACY_VIEW_DISTANCE_M away (the poses a calibration visits).
ACCURACY_VIEWS = 64
ACCURACY_VIEW_TILT_RAD = 0.6
ACCURACY_VIEW_ROLL_RAD = 1.0
ACCURACY_VIEW_DISTANCE_M = (0.35, 0.5)

# Random streams: np.random.default_rng([seed, STREAM, ...]).
_READ_STREAM, _MOVE_STREAM, _ACCURACY_STREAM, _FRAME_STREAM = 1, 2, 3, 4


# ============================================================================================ time
class SimClock(Clock):
    """Simulated time (s): ``sleep`` advances it at once, nothing waits."""

    def __init__(self, start_s: float = 0.0):
        self._now_s = float(start_s)

    def now(self) -> float:
        return self._now_s

    def sleep(self, seconds: float) -> None:
        if seconds > 0 and math.isfinite(seconds):
            self._now_s += float(seconds)

    advance = sleep


# ============================================================================================ motion
def _perturbed(a2b: np.ndarray, v, omega) -> np.ndarray:
    """``a2b`` with rotation ``R @ Exp(omega)`` and translation ``t + v`` (hecal.geometry.noise's convention)."""
    return make_transform(a2b[:3, :3] @ matrix_from_rotvec(np.asarray(omega, dtype=float)),
                          a2b[:3, 3] + np.asarray(v, dtype=float))


def _draw(rng, sigma_rms: float, size: int = 3) -> np.ndarray:
    """A 3-vector whose RMS magnitude is ``sigma_rms`` (``sigma / sqrt(3)`` per axis)."""
    return rng.normal(scale=sigma_rms / math.sqrt(3.0), size=size) if sigma_rms > 0 else np.zeros(size)


@dataclass
class _Segment:
    """One motion from configuration ``start`` to ``end`` (an arm's ``(4, 4)`` pose, or a pan-tilt
    unit's ``(2,)`` joints), at constant speed from ``t0_s`` for ``duration_s``, unless halted at
    ``halt_s``; ``ring``: the ringing amplitude vector after it ends (arm ``(6,)`` [v, omega],
    unit ``(2,)`` joints); ``error_before`` / ``error_after``: the repeatability error (same layout)
    blended from one to the other along the reported motion."""

    start: np.ndarray
    end: np.ndarray
    t0_s: float
    duration_s: float
    ring: np.ndarray
    error_before: np.ndarray
    error_after: np.ndarray
    halt_s: float = math.inf

    @property
    def end_s(self) -> float:
        return min(self.t0_s + self.duration_s, self.halt_s)

    def progress(self, t: float) -> float:
        """Path parameter of the true motion, 0..1."""
        if self.duration_s <= 0:
            return 1.0
        return min(max((min(t, self.end_s) - self.t0_s) / self.duration_s, 0.0), 1.0)

    def lagged(self, t: float, tau: float) -> float:
        """Path parameter of the reported motion: :meth:`progress` through a first-order lag ``tau``."""
        if tau <= 0 or self.duration_s <= 0:
            return self.progress(t)
        if t <= self.t0_s:
            return 0.0
        te, duration = self.end_s, self.duration_s
        u = min(t, te) - self.t0_s
        during = u / duration - tau / duration * (1.0 - math.exp(-u / tau))
        if t <= te:
            return during
        s_end = self.progress(te)
        return s_end - (s_end - during) * math.exp(-(t - te) / tau)

    def ringing(self, t: float, settle: SettleModel) -> np.ndarray:
        dt = t - self.end_s
        if dt <= 0 or settle.ring_decay_s <= 0 or not np.any(self.ring):
            return np.zeros_like(self.ring)
        return self.ring * (math.exp(-dt / settle.ring_decay_s) * math.sin(2 * math.pi * settle.ring_frequency_hz * dt))


class _KinematicErrorField:
    """The arm's kinematic error as a function of the true flange pose: ``(v (3,) m, omega (3,) rad)``,
    reported minus true (``R_true @ Exp(omega)``, ``t_true + v``).

    The encoder joints of a pose are tracked from the previous ones (the nearest inverse-kinematics
    branch, as the arm's joint readings are), and the last poses asked for are remembered."""

    def __init__(self, error: KinematicError, start_joints):
        self.error = error
        self.joints = np.asarray(start_joints, dtype=float)
        self._cache: dict[bytes, np.ndarray] = {}

    def __call__(self, gripper2base: np.ndarray) -> np.ndarray:
        key = np.asarray(gripper2base, dtype=float).tobytes()
        if key not in self._cache:
            joints = self.error.encoder_joints(gripper2base, self.joints)
            if joints is None:
                return np.zeros(6)
            self.joints = joints
            omega, v = self.error.flange_errors(joints[None])
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = np.concatenate([v[0], omega[0]])
        return self._cache[key]


# ============================================================================================ the cell
class SimulatedCell:
    """One simulated cell: the world running in simulated time (see the module docstring).

    Args:
        world: a :class:`World` (default: the shipped one).
        setup: ``eye-in-hand`` or ``eye-to-hand`` (default: the world's).
        seed: seeds every random draw (kinematic error, per-move, per-read and per-frame noise).
        kind: ``"arm"`` or ``"ptu"`` (a pan-tilt unit, with the world's ``pan_tilt`` geometry).

    Attributes:
        clock: the :class:`SimClock` every device of the cell shares.
        home: ``(4, 4)`` the flange pose the cell starts in (the camera sees the target).
        moves: how many moves the cell has started.
    """

    def __init__(self, world: World | None = None, setup: str | None = None, seed: int = 0, kind: str = "arm",
                 run: int = 0):
        self.world = world if world is not None else load_world()
        self.setup = check_setup(setup or self.world.setup)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise BadInputError(f"seed = {seed!r} must be a whole number >= 0")
        if kind not in KINDS:
            raise BadInputError(f"kind {kind!r} is unknown: use arm or ptu (pan-tilt unit)")
        if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or run < 0:
            raise BadInputError(f"run = {run!r} must be a whole number >= 0")
        self.seed, self.kind, self.run = int(seed), kind, int(run)
        self.clock = SimClock()
        self.moves = 0
        self._x, self._y = self.world.geometry(self.setup, kind)
        self._read_rng = np.random.default_rng(self._stream(_READ_STREAM))
        accuracy_rng = np.random.default_rng([self.seed, _ACCURACY_STREAM])
        if kind == "ptu":
            self.kinematics = PanTiltKinematics(self.world.pan_tilt)
            self._zero_offsets = accuracy_rng.normal(scale=self.world.pan_tilt.accuracy_rad, size=2)
            aim = self._y[:3, 3] if self.setup == EYE_IN_HAND else self._x[:3, 3]
            start = self.kinematics.aim(aim)
            self.home = self.kinematics.gripper2base(*start)
        else:
            self.kinematics = None
            self.home = start = self.world.start_pose(self.setup)
            self._accuracy = self._kinematic_error(accuracy_rng)
        zero = np.zeros(2 if kind == "ptu" else 6)
        self._segment = _Segment(start, start, 0.0, 0.0, zero, zero, zero)
        #: Pan-tilt unit: the joints ``(2,)`` (rad) behind the latest :meth:`reported_gripper2base`.
        self.reported_joints: np.ndarray | None = None

    def _stream(self, stream: int, *more: int) -> list[int]:
        """The seed of one random stream: the cell's seed, the stream, its index, and the run (a run
        after the first draws afresh; the kinematic error, seeded by the cell's seed alone, stays)."""
        return [self.seed, stream, *more, *([self.run] if self.run else [])]

    def _kinematic_error(self, rng) -> _KinematicErrorField:
        robot = self.world.robot
        model = ARM_MODELS[robot.kinematics or "ur5e"]
        start = model.inverse(self.home, np.eye(4), HOME_Q)
        start = HOME_Q if start is None else start
        #: The arm's :class:`KinematicError` (a UR5e's when the world names no UR model).
        self.arm_error = KinematicError.for_flange_accuracy(rng, model, robot.accuracy_m, robot.accuracy_rad,
                                                            self._view_joints(model, start, rng))
        return _KinematicErrorField(self.arm_error, start)

    def _view_joints(self, model, start, rng) -> np.ndarray:
        """Joints ``(M, 6)`` rad of up to :data:`ACCURACY_VIEWS` random reachable views of the target
        (the start joints alone when none is reachable)."""
        joints = [start]
        for _ in range(4 * ACCURACY_VIEWS):
            if len(joints) > ACCURACY_VIEWS:
                break
            axis_angle, tilt = rng.uniform(0, 2 * math.pi), rng.uniform(0, ACCURACY_VIEW_TILT_RAD)
            axis = np.array([math.cos(axis_angle), math.sin(axis_angle), 0.0])
            cam2target = (make_transform(matrix_from_rotvec(axis * tilt), np.zeros(3))
                          @ make_transform(np.eye(3), [0.0, 0.0, -rng.uniform(*ACCURACY_VIEW_DISTANCE_M)])
                          @ make_transform(matrix_from_rotvec([0.0, 0.0, rng.uniform(-1, 1) * ACCURACY_VIEW_ROLL_RAD]),
                                           np.zeros(3)))
            flange2base = self.gripper2base_for_view(cam2target)
            reachable = self.world.robot.reach.problem(flange2base) is None
            q = model.inverse(flange2base, np.eye(4), start) if reachable else None
            if q is not None:
                joints.append(q)
        return np.array(joints)

    def __repr__(self) -> str:
        return (f"SimulatedCell({self.setup}, kind={self.kind}, seed={self.seed}, "
                f"world={self.world.source!r}, t={self.clock.now():.3f} s)")

    # ------------------------------------------------------------------ the fixed truth
    @property
    def target(self) -> TargetSpec:
        return self.world.target

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.world.intrinsics()

    def truth(self, setup: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)``: the true hand-eye transform and the fixed one on the other side of the loop,
        ``(cam2gripper, target2base)`` eye-in-hand or ``(cam2base, target2gripper)`` eye-to-hand
        (``setup`` defaults to the cell's)."""
        if setup is None or setup == self.setup:
            return self._x.copy(), self._y.copy()
        return self.world.geometry(setup, self.kind)

    def move_part(self, part: str, translation_m: float, rotation_rad: float) -> None:
        """Move the ``target`` or the ``camera`` by ``translation_m`` and turn it by ``rotation_rad``,
        along and about :data:`hecal.fakes.faults.BUMP_AXIS` in its own frame (a bump, a slip on its
        bracket): what it is mounted on stays, so the truth recorded before is no longer true."""
        axis = np.asarray(BUMP_AXIS) / np.linalg.norm(BUMP_AXIS)
        delta = make_transform(matrix_from_rotvec(axis * rotation_rad), axis * translation_m)
        if part == "target":
            self._y = self._y @ delta
        else:
            self._x = self._x @ delta

    def identifiable_truth(self, setup: str | None = None) -> np.ndarray:
        """The true X ``(4, 4)`` as the stations can tell it (:meth:`KinematicError.identifiable`: the
        arm's last link's error folded in eye-in-hand, its first link's eye-to-hand); the mechanical
        :meth:`truth` where the arm has no kinematic error (a pan-tilt unit)."""
        setup = setup or self.setup
        x = self.truth(setup)[0]
        error = getattr(self, "arm_error", None)
        return x if error is None else error.identifiable(x, setup)

    def gripper2base_for_view(self, cam2target) -> np.ndarray:
        """The flange pose ``(4, 4)`` at which the camera sees the target from ``cam2target``."""
        return flange_poses(check_transform(cam2target, "cam2target"), self._x, self._y, self.setup)

    # ------------------------------------------------------------------ the flange over time
    def _now(self, t):
        return self.clock.now() if t is None else float(t)

    def _config(self, s: float) -> np.ndarray:
        seg = self._segment
        if self.kind == "ptu":
            return seg.start + s * (seg.end - seg.start)
        a, b = seg.start, seg.end
        omega = rotvec_from_matrix(a[:3, :3].T @ b[:3, :3])
        return make_transform(a[:3, :3] @ matrix_from_rotvec(s * omega), a[:3, 3] + s * (b[:3, 3] - a[:3, 3]))

    def true_joints(self, t: float | None = None) -> np.ndarray:
        """Pan-tilt unit only: the true joint angles ``(2,)`` (rad) at time ``t`` (default now)."""
        if self.kind != "ptu":
            raise BadInputError("true_joints: this cell holds an arm, not a pan-tilt unit")
        t = self._now(t)
        return self._config(self._segment.progress(t)) + self._segment.ringing(t, self.world.settle)

    def true_gripper2base(self, t: float | None = None) -> np.ndarray:
        """The true flange pose ``(4, 4)`` at time ``t`` (default now), ringing included."""
        t = self._now(t)
        if self.kind == "ptu":
            return self.kinematics.gripper2base(*self.true_joints(t))
        ring = self._segment.ringing(t, self.world.settle)
        return _perturbed(self._config(self._segment.progress(t)), ring[:3], ring[3:])

    def true_cam2base(self, t: float | None = None) -> np.ndarray:
        if self.setup == EYE_IN_HAND:
            return self.true_gripper2base(t) @ self._x
        return self._x.copy()

    def true_target2base(self, t: float | None = None) -> np.ndarray:
        if self.setup == EYE_IN_HAND:
            return self._y.copy()
        return self.true_gripper2base(t) @ self._y

    def true_target2cam(self, t: float | None = None) -> np.ndarray:
        """``(4, 4)`` the target in the camera frame at time ``t`` (default now): what a perfect
        pose estimate of the frame exposed at ``t`` would give."""
        return self.target2cam_at(self.true_gripper2base(self._now(t)))

    def target2cam_at(self, gripper2base: np.ndarray) -> np.ndarray:
        """``(4, 4)`` the target in the camera frame with the true flange at ``gripper2base``."""
        if self.setup == EYE_IN_HAND:
            return invert(gripper2base @ self._x) @ self._y
        return invert(self._x) @ gripper2base @ self._y

    def reported_gripper2base(self, t: float | None = None, noise: bool = True) -> np.ndarray:
        """The flange pose ``(4, 4)`` the controller reports at ``t`` (default now): the lagged
        motion, ringing, the systematic error, this move's repeatability error and (``noise``) a
        fresh encoder-noise draw."""
        t = self._now(t)
        seg, settle = self._segment, self.world.settle
        s = seg.lagged(t, settle.lag_time_constant_s)
        repeat = seg.error_before + min(max(s, 0.0), 1.0) * (seg.error_after - seg.error_before)
        ring = seg.ringing(t, settle)
        if self.kind == "ptu":
            model = self.world.pan_tilt
            encoder = self._read_rng.normal(scale=model.encoder_noise_rad, size=2) if noise else np.zeros(2)
            self.reported_joints = self._config(s) + ring + self._zero_offsets + repeat + encoder
            return self.kinematics.gripper2base(*self.reported_joints)
        robot = self.world.robot
        nominal = _perturbed(self._config(s), ring[:3], ring[3:])
        error = self._systematic_along(s) + repeat
        if noise:
            error = error + np.concatenate([_draw(self._read_rng, robot.encoder_noise_m),
                                            _draw(self._read_rng, robot.encoder_noise_rad)])
        return _perturbed(nominal, error[:3], error[3:])

    def _systematic_along(self, s: float) -> np.ndarray:
        """The kinematic error ``(6,)`` [v, omega] at progress ``s`` of the current move: exact at its
        two ends (the end is where a station is measured; the ringing after it moves the flange by
        under 0.2 mm, where the error changes by about 1e-7 m), linear in ``s`` between them (the error
        is smooth along a move, and a read mid-move only says the arm moves). So a move costs the
        arm's inverse kinematics twice, not at every read of the pose."""
        seg = self._segment
        start = self._accuracy(seg.start)  # the start first: the encoder joints are tracked along the path
        end = self._accuracy(seg.end)
        return start + min(max(s, 0.0), 1.0) * (end - start)

    def encoder_joints_near(self) -> np.ndarray:
        """Arm only: the encoder joints ``(6,)`` rad behind the latest reported pose, tracked along the
        flange's path (the branch of the arm's kinematic error)."""
        return self._accuracy.joints.copy()

    def systematic_error(self, gripper2base) -> tuple[np.ndarray, np.ndarray]:
        """Arm only: the kinematic error ``(v (3,) m, omega (3,) rad)`` the controller reports at rest
        with the true flange at ``gripper2base`` (deterministic from the seed, the pose and the
        inverse-kinematics branch the arm is on)."""
        if self.kind == "ptu":
            raise BadInputError("systematic_error: a pan-tilt unit's systematic error is its joint zero offsets")
        error = self._accuracy(check_transform(gripper2base, "gripper2base"))
        return error[:3], error[3:]

    def is_moving(self, t: float | None = None) -> bool:
        return self._now(t) < self._segment.end_s

    @property
    def move_end_s(self) -> float:
        """When the current move ends (or ended), simulated s."""
        return self._segment.end_s

    def _start(self, end: np.ndarray, duration: float, ring: np.ndarray, error_after: np.ndarray) -> float:
        t = self.clock.now()
        old, settle = self._segment, self.world.settle
        s_old = min(max(old.lagged(t, settle.lag_time_constant_s), 0.0), 1.0)
        error_before = old.error_before + s_old * (old.error_after - old.error_before)
        start = self._config(old.progress(t))
        self._segment = _Segment(start, end, t, duration, ring, error_before, error_after)
        self.moves += 1
        return duration

    def start_move(self, gripper2base, speed_m_s: float, angular_speed_rad_s: float) -> float:
        """Arm: start a move of the flange to ``gripper2base`` (4x4) at constant speed (m/s, rad/s);
        returns its duration (simulated s). It does not wait: advance the clock to see it arrive."""
        if self.kind != "arm":
            raise BadInputError("start_move: this cell holds a pan-tilt unit: use start_joint_move")
        end = check_transform(gripper2base, "gripper2base")
        start = self._config(self._segment.progress(self.clock.now()))
        delta = end[:3, 3] - start[:3, 3]
        omega = rotvec_from_matrix(start[:3, :3].T @ end[:3, :3])
        distance, angle = float(np.linalg.norm(delta)), float(np.linalg.norm(omega))
        duration = max(distance / speed_m_s, angle / angular_speed_rad_s)
        settle, robot = self.world.settle, self.world.robot
        ring = np.zeros(6)
        if distance > 0:
            ring[:3] = delta / distance * settle.ring_amplitude_m * min(1.0, distance / RING_FULL_M)
        if angle > 0:
            # omega is in the start frame; the ringing rotates about the same axis in the flange frame.
            ring[3:] = omega / angle * settle.ring_amplitude_rad * min(1.0, angle / RING_FULL_RAD)
        rng = np.random.default_rng(self._stream(_MOVE_STREAM, self.moves))
        error = np.concatenate([_draw(rng, robot.repeatability_m), _draw(rng, robot.repeatability_rad)])
        return self._start(end, duration, ring, error)

    def start_joint_move(self, joints, speed_rad_s: float) -> float:
        """Pan-tilt unit: start a move to ``joints`` ``(pan, tilt)`` (rad) at ``speed_rad_s`` on the
        joint that moves most; returns its duration (simulated s)."""
        if self.kind != "ptu":
            raise BadInputError("start_joint_move: this cell holds an arm: use start_move")
        end = np.asarray(joints, dtype=float).reshape(2)
        start = self._config(self._segment.progress(self.clock.now()))
        delta = end - start
        largest = float(np.abs(delta).max())
        duration = largest / speed_rad_s
        model, settle = self.world.pan_tilt, self.world.settle
        ring = np.zeros(2)
        if largest > 0:
            ring = delta / float(np.linalg.norm(delta)) * settle.ring_amplitude_rad * min(1.0, largest / RING_FULL_RAD)
        rng = np.random.default_rng(self._stream(_MOVE_STREAM, self.moves))
        error = rng.normal(scale=model.repeatability_rad, size=2) if model.repeatability_rad > 0 else np.zeros(2)
        return self._start(end, duration, ring, error)

    def halt(self, at_s: float | None = None) -> None:
        """Stop the flange where it is at ``at_s`` (default now); it rings from there."""
        t = self._now(at_s)
        if t < self._segment.end_s:
            self._segment.halt_s = max(t, self._segment.t0_s)

    # ------------------------------------------------------------------ the camera
    def frame_index(self, t: float | None = None) -> int:
        """Index of the latest frame exposed at or before ``t`` (frames at ``k / frame_rate_hz``)."""
        return int(math.floor(self._now(t) * self.world.camera.frame_rate_hz + 1e-9))

    def frame_time(self, index: int) -> float:
        return index / self.world.camera.frame_rate_hz

    def render(self, index: int, target2cam: np.ndarray | None = None) -> np.ndarray:
        """Frame ``index``: ``(H, W)`` uint8, the target as seen at :meth:`frame_time` (or from
        ``target2cam``), with the world's image noise seeded by ``(seed, index)``. A camera behind
        the target sees only the background."""
        cam = self.world.camera
        rng = np.random.default_rng(self._stream(_FRAME_STREAM, index))
        if target2cam is None:
            target2cam = self.true_target2cam(self.frame_time(index))
        try:
            return render_view(
                self.target, target2cam, cam.camera_matrix, np.array(cam.dist, dtype=float),
                (cam.width, cam.height), supersample=cam.supersample, blur_sigma_px=cam.blur_sigma_px,
                noise_sigma=cam.noise_sigma, exposure=cam.exposure, vignetting=cam.vignetting,
                background=cam.background, rng=rng,
            )
        except BadInputError:
            # The world was validated when loaded: the only refusal left is a view from behind the
            # target or with the target behind the camera. The camera then sees the scene only.
            image = np.full((cam.height, cam.width), cam.background * cam.exposure, dtype=np.float32)
            image += rng.standard_normal(image.shape, dtype=np.float32) * np.float32(cam.noise_sigma)
            return np.clip(np.rint(image), 0, 255).astype(np.uint8)


_worlds: dict = {}
_cells: dict = {}


def _world_key(world_path) -> str:
    return "<default>" if world_path in (None, "") else str(Path(world_path).expanduser().resolve())


def get_cell(world_path=None, setup: str | None = None, seed: int = 0, kind: str = "arm",
             run: int = 0) -> SimulatedCell:
    """The one cell for ``(world_path, setup, seed, kind, run)``, made on first use and then shared.

    ``world_path=None`` is the shipped default world; ``setup=None`` is the world's own. Drivers
    opened separately with the same values (``sim://?seed=3`` for the arm and the camera) get the
    same cell, hence the same clock and the same truth. ``run`` (``sim://?run=N``) is the same cell
    on another occasion: the same truth and the same arm error, fresh noise draws, its own clock and
    its own parts (a bump in one run does not move the others'). :func:`reset_cells` forgets them all.
    """
    key = _world_key(world_path)
    world = _worlds.get(key)
    if world is None:
        world = load_world(None if key == "<default>" else world_path)
        _worlds[key] = world
    resolved = check_setup(setup or world.setup)
    cell_key = (key, resolved, int(seed) if isinstance(seed, (int, np.integer)) else seed, kind,
                int(run) if isinstance(run, (int, np.integer)) else run)
    cell = _cells.get(cell_key)
    if cell is None:
        cell = SimulatedCell(world, resolved, seed, kind, run)
        _cells[cell_key] = cell
    return cell


def reset_cells() -> None:
    """Forget every shared cell and loaded world (tests start from a fresh cell)."""
    _cells.clear()
    _worlds.clear()


def _check_location(uri: DriverURI) -> None:
    if uri.location not in ("", "/"):
        raise BadInputError(
            f"{uri.text}: sim:// takes no host or path (got {uri.location!r}): give a world file as ?world=PATH"
        )


def parse_fault(text: str | None) -> tuple[str, int] | None:
    """``"protective-stop@3"`` -> ``("protective-stop", 3)``; None or ``""`` -> None (:mod:`hecal.fakes.faults`)."""
    return _parse_fault(text, FAULTS, index="STATION")


# ============================================================================================ devices
class _SimulatedMotion(Arm):
    """What the simulated arm and pan-tilt unit share: the cell, station counting, faults.

    Stations are counted from 0 by moves started (:attr:`station` is the index of the next move).
    ``fault=protective-stop@K`` / ``disconnect@K`` interrupt move ``K`` halfway: the flange stops
    there and the next driver call raises :class:`~hecal.errors.DriverOperationError`; the fault
    stays latched (moves refused, and after a disconnect reads too) until :meth:`clear_fault`.
    ``fault=unreachable@K`` makes station ``K`` unreachable: :meth:`check_plan` reports it for plan
    index ``K``, and :meth:`check_station` for the next move when that is move ``K``.
    """

    KIND = "arm"
    OPTIONS = {"world": str, "setup": str, "seed": int, "kind": str, "speed_m_s": float, "speed_rad_s": float,
               "speed": float, "fault": str, "settle_delay_s": float, "bump": str, "slip": str, "tcp_z_mm": float,
               "early_read_ms": float, "joints": str, "run": int}
    OPTION_ALIASES = {"settle_delay": "settle_delay_s"}
    IDENTITY_OPTIONS = ("world", "setup", "seed", "kind")

    def __init__(self, cell: SimulatedCell, *, fault: str | None = None, bump: str | None = None,
                 slip: str | None = None, tcp_z_mm: float = 0.0, early_read_ms: float = 0.0,
                 joints: str = "reported", **arm_options):
        arm_options.pop("clock", None)  # the cell's clock is the only one
        super().__init__(clock=cell.clock, **arm_options)
        self.cell = cell
        self.world = cell.world
        self.fault = parse_fault(fault)
        self.bump, self.slip = parse_bump(bump), parse_bump(slip, what="slip")
        self.tcp = make_transform(np.eye(3), [0.0, 0.0, float(tcp_z_mm) * 1e-3])
        early_read_ms = float(early_read_ms)
        if not (math.isfinite(early_read_ms) and 0.0 <= early_read_ms <= 10_000.0):
            raise BadInputError(f"early_read_ms={early_read_ms:g}: give the milliseconds, from 0 to 10000, by which "
                                "the poses read after a move are older than its end")
        self.early_read_s = early_read_ms * 1e-3
        if joints not in ("reported", "none"):
            raise BadInputError(f"joints={joints!r}: use reported (the default) or none (a controller whose log "
                                "holds poses alone)")
        self.joints_reported = joints == "reported"
        self.station = 0
        self._pending: tuple[str, int, float] | None = None
        self._latched: tuple[str, int] | None = None
        self._plan_index = None
        self._reported: np.ndarray | None = None  # the latest flange pose read

    @classmethod
    def from_uri(cls, uri: DriverURI, *, world: str | None = None, setup: str | None = None, seed: int = 0,
                 kind: str | None = None, speed: float | None = None, fault: str | None = None, run: int = 0,
                 **overrides):
        """``sim://?world=PATH&setup=eye-to-hand&seed=3&speed_m_s=0.2&fault=protective-stop@3&settle_delay_s=0.1``,
        ``sim://?kind=ptu&speed_rad_s=0.3``; ``speed`` is the old name of both (m/s, or rad/s for kind=ptu)."""
        _check_location(uri)
        kind = kind or cls.KIND
        if kind not in KINDS:
            raise BadInputError(f"{uri.text}: kind={kind!r} is unknown: use arm or ptu (pan-tilt unit)")
        parse_fault(fault)
        own, other = ("speed_rad_s", "speed_m_s") if kind == "ptu" else ("speed_m_s", "speed_rad_s")
        if other in overrides:
            raise BadInputError(f"{uri.text}: {other} is the speed of the other kind: a kind={kind} device takes {own}")
        if speed is not None:
            if own in overrides:
                raise BadInputError(f"{uri.text}: speed and {own} are the same option ({own}, speed is its old name): "
                                    "give it once")
            overrides[own] = speed
        cell = get_cell(world, setup, seed, kind, run)
        device = SimulatedPanTilt if kind == "ptu" else SimulatedArm
        return device(cell, fault=fault, **overrides)

    def _move_parts(self, station: int) -> None:
        """The injected bump (once, at move K) and slip (every move from K on) of the target or camera."""
        bump, slip = self.bump, self.slip
        if bump is not None and max(bump[3], 0) == station:
            self.cell.move_part(*bump[:3])
        if slip is not None and station >= max(slip[3], 0):
            self.cell.move_part(*slip[:3])

    # ------------------------------------------------------------------ faults
    def clear_fault(self) -> None:
        """Clear a latched protective stop or disconnect (the pendant / reconnecting)."""
        self._latched = None

    def _message(self, name: str, station: int) -> str:
        if name == "protective-stop":
            return f"protective stop at station {station}: clear it on the pendant, then resume"
        return (f"connection to the controller lost at station {station}: check the network cable and the "
                "controller, then resume")

    def _poll(self) -> None:
        if self._pending is not None and self.clock.now() >= self._pending[2]:
            name, station, at_s = self._pending
            self._pending = None
            self.cell.halt(at_s)
            self._latched = (name, station)
            raise DriverOperationError(self._message(name, station))
        if self._latched is not None and self._latched[0] == "disconnect":
            raise DriverOperationError(self._message(*self._latched))

    def _refuse_if_latched(self) -> None:
        self._poll()
        if self._latched is not None:
            name, station = self._latched
            raise DriverOperationError(
                f"the protective stop of station {station} is still active: clear it on the pendant, "
                "then resume"
            )

    def check_plan(self, stations) -> list[str]:
        stations = list(stations)
        self._plan_index = iter(range(len(stations)))
        try:
            return super().check_plan(stations)
        finally:
            self._plan_index = None

    def _check_station(self, gripper2base: np.ndarray) -> str | None:
        index = next(self._plan_index) if self._plan_index is not None else self.station
        reason = self._station_problem(gripper2base)
        if reason:
            return reason
        if self.fault is not None and self.fault == ("unreachable", index):
            return f"station {index} is unreachable (injected fault unreachable@{index})"
        return None

    # ------------------------------------------------------------------ hooks
    def _move(self, gripper2base: np.ndarray, speed_m_s: float, accel_m_s2: float) -> None:
        self._refuse_if_latched()
        station = self.station
        self.station += 1
        self._move_parts(station)
        duration = self._start_move(gripper2base, speed_m_s)
        if self.fault is not None and self.fault[1] == station and self.fault[0] != "unreachable":
            self._pending = (self.fault[0], station, self.clock.now() + FAULT_AT_FRACTION * duration)

    def _read_pose(self) -> np.ndarray:
        self._poll()
        t = None
        if self.early_read_s > 0 and not self.cell.is_moving():
            # a pose stream that lags: once the move has ended, every read is the pose of early_read_s before
            t = max(self.cell.move_end_s - self.early_read_s, 0.0)
        self._reported = self.cell.reported_gripper2base(t) @ self.tcp  # the flange, or a TCP reported for it
        return self._reported

    def _is_moving(self) -> bool:
        self._poll()
        return self.cell.is_moving()

    def _stop(self) -> None:
        connected = self._latched is None or self._latched[0] != "disconnect"
        self.cell.halt()  # the controller stops the arm whether or not it hears us
        self._pending = None
        if not connected:
            raise DriverOperationError(self._message(*self._latched))

    # ------------------------------------------------------------------ backend specifics
    def _station_problem(self, gripper2base: np.ndarray) -> str | None:
        raise NotImplementedError

    def _start_move(self, gripper2base: np.ndarray, speed_m_s: float) -> float:
        raise NotImplementedError


class SimulatedArm(_SimulatedMotion):
    """A simulated 6-DOF arm in a :class:`SimulatedCell` (``sim://``).

    URI options (:attr:`OPTIONS`): ``world`` (path of a world file), ``setup``, ``seed``, ``kind``
    (``ptu`` opens a :class:`SimulatedPanTilt` instead), ``speed_m_s`` (default the world's
    ``robot.speed_m_s``; rotation at the arm's ``limits.max_angular_speed_rad_s``), ``fault``
    (``protective-stop@K``, ``disconnect@K``, ``unreachable@K``), ``settle_delay_s``, and the faults
    a verification must catch: ``bump=target:1mm,2mrad@6`` (the target or camera moved once, at move
    ``K``), ``slip=camera:0.5mrad`` (moved at every move), ``tcp_z_mm=100`` (a TCP that far along the
    flange's z reported instead of the flange), ``early_read_ms=50`` (after each move the poses read
    are those of 50 ms before it ended, still moving: a pose read before the arm settled), and
    ``joints=none`` (no joint angles reported, as in a log of poses alone: the arm's kinematic error
    is then robot noise no model removes). ``run=N`` opens the cell on another occasion: the same
    truth and arm error, fresh noise (:func:`get_cell`). The old names ``speed`` and
    ``settle_delay`` still work.

    Stations are checked against the world's robot model (``world.robot.reach``, the
    :class:`hecal.cell.reach.Reach` the planner and the plan check use): reach from the base origin,
    floor, workspace box, how far the tool z axis may point up, and a UR model's joint solution.
    """

    KIND = "arm"

    def __init__(self, cell: SimulatedCell | None = None, *, fault: str | None = None, **arm_options):
        cell = cell if cell is not None else get_cell()
        if cell.kind != "arm":
            raise BadInputError("SimulatedArm needs a cell with kind='arm' (use SimulatedPanTilt for a pan-tilt unit)")
        arm_options.setdefault("speed_m_s", cell.world.robot.speed_m_s)
        super().__init__(cell, fault=fault, **arm_options)
        self.arm_model = self.cell.world.robot.kinematics

    def _station_problem(self, gripper2base):
        return self.cell.world.robot.reach.problem(gripper2base)

    def _read_joints(self) -> np.ndarray | None:
        """The joints of the latest pose read, by the world's UR model's inverse kinematics nearest the
        encoder joints the cell tracks along the flange's path (from the start's, nearest
        :data:`hecal.fakes.ur_robot.HOME_Q`), as a controller reports both from one state; None when
        the world names no UR model or ``joints=none`` says the controller reports none."""
        if self.arm_model is None or not self.joints_reported:
            return None
        pose = self._reported if self._reported is not None else self._read_pose()
        flange = pose @ invert(self.tcp)  # the joints are the flange's, whatever TCP the poses are reported for
        # nearest the encoder joints the cell's arm error tracks along the flange's path: one branch for both
        return ARM_MODELS[self.arm_model].inverse(flange, np.eye(4), self.cell.encoder_joints_near())

    def _start_move(self, gripper2base, speed_m_s):
        return self.cell.start_move(gripper2base, speed_m_s, self.limits.max_angular_speed_rad_s)


class SimulatedPanTilt(_SimulatedMotion):
    """A simulated pan-tilt unit (``sim://?kind=ptu``): an arm with two joints.

    Its flange pose is ``gripper2base(pan, tilt)`` (:class:`PanTiltKinematics`); stations must lie on
    that 2-DOF manifold (within :data:`PTU_MANIFOLD_TOLERANCE_M` / ``_RAD``) and within the joint
    limits. ``speed_rad_s`` is the joint speed (default the world's ``pan_tilt.speed_rad_s``, at
    most ``limits.max_angular_speed_rad_s``). Other options as :class:`SimulatedArm`.
    """

    KIND = "ptu"

    def __init__(self, cell: SimulatedCell | None = None, *, speed_rad_s: float | None = None,
                 fault: str | None = None, **arm_options):
        cell = cell if cell is not None else get_cell(kind="ptu")
        if cell.kind != "ptu":
            raise BadInputError("SimulatedPanTilt needs a cell with kind='ptu'")
        super().__init__(cell, fault=fault, **arm_options)
        self.joint_speed_rad_s = float(speed_rad_s if speed_rad_s is not None else cell.world.pan_tilt.speed_rad_s)
        cap = self.limits.max_angular_speed_rad_s
        if not math.isfinite(self.joint_speed_rad_s) or self.joint_speed_rad_s <= 0:
            raise BadInputError(f"joint speed {self.joint_speed_rad_s!r} rad/s must be a positive number")
        if self.joint_speed_rad_s > cap + 1e-12:
            raise BadInputError(
                f"joint speed {self.joint_speed_rad_s:g} rad/s is above the cap {cap:g} rad/s: lower it or raise "
                "the cap knowingly"
            )
        self.kinematics = cell.kinematics
        self.pan_tilt = self.kinematics

    def pan_tilt_pose(self, pan_rad: float, tilt_rad: float) -> np.ndarray:
        """The station ``gripper2base`` ``(4, 4)`` of joint angles ``(pan, tilt)`` (rad)."""
        return self.kinematics.gripper2base(pan_rad, tilt_rad)

    def joints_of(self, gripper2base) -> np.ndarray:
        """Joint angles ``(2,)`` (rad) of a station on the manifold (see :meth:`check_station`)."""
        return self.kinematics.joints(check_transform(gripper2base, "station"))[0]

    def _station_problem(self, gripper2base):
        return self.kinematics.station_problem(gripper2base)

    def _read_joints(self) -> np.ndarray:
        if self._reported is None:
            self._read_pose()
        return self.cell.reported_joints.copy()

    def _start_move(self, gripper2base, speed_m_s):
        return self.cell.start_joint_move(self.kinematics.joints(gripper2base)[0], self.joint_speed_rad_s)


def pan_tilt_pose(pan_rad: float, tilt_rad: float, model: PanTiltModel | None = None) -> np.ndarray:
    """``gripper2base`` ``(4, 4)`` of a pan-tilt unit at ``(pan, tilt)`` (rad); default: the
    shipped world's unit."""
    return PanTiltKinematics(model or load_world().pan_tilt).gripper2base(pan_rad, tilt_rad)


class SimulatedCamera(Camera):
    """The camera of a :class:`SimulatedCell` (``sim://``).

    URI options: ``world``, ``setup``, ``seed``, ``kind`` (the same values as the arm's give the
    same cell). Frames are exposed at ``k / camera.frame_rate_hz`` of simulated time; :meth:`grab`
    returns the latest one (rendered once, then kept), whose noise is seeded by ``(seed, k)``, so a
    frame is the same bytes for the same seed and index.

    ``follow=HOST`` (a fake UR controller) or ``follow=ptu://PORT`` (a fake pan-tilt unit in this
    process) opens a camera on that device's true flange instead (:mod:`hecal.fakes.follow`); with
    it, ``bump=camera:1mm,2mrad`` (or ``target:``) moves that part of the cell when the camera
    opens, as the arm's ``bump`` does on the simulated cell. ``run=N``: the cell on another occasion
    (:func:`get_cell`).
    """

    OPTIONS = {"world": str, "setup": str, "seed": int, "kind": str, "follow": str, "run": int, "bump": str}
    IDENTITY_OPTIONS = ("world", "setup", "seed", "kind", "follow")

    def __init__(self, cell: SimulatedCell | None = None, **camera_options):
        cell = cell if cell is not None else get_cell()
        camera_options.pop("clock", None)
        super().__init__(clock=cell.clock, **camera_options)
        self.cell = cell
        self.world = cell.world
        self.frames_rendered = 0
        self._last: tuple[int, Frame] | None = None

    @classmethod
    def from_uri(cls, uri: DriverURI, *, world: str | None = None, setup: str | None = None, seed: int = 0,
                 kind: str = "arm", follow: str | None = None, run: int = 0, bump: str | None = None, **overrides):
        _check_location(uri)
        if kind not in KINDS:
            raise BadInputError(f"{uri.text}: kind={kind!r} is unknown: use arm or ptu (pan-tilt unit)")
        moved = parse_bump(bump)
        if moved is not None and (not follow or moved[3] != AT_ONCE):
            raise BadInputError(f"{uri.text}: a camera's bump= is for a camera following a fake device (follow=), "
                                "without @K: the part is moved when the camera opens; on the simulated cell give "
                                "bump= to the sim:// arm")
        if follow:
            from hecal.fakes.follow import following_camera

            cell = get_cell(world, setup, seed, kind, run)
            if moved is not None:
                cell.move_part(*moved[:3])
            return following_camera(cell, follow, **overrides)
        return cls(get_cell(world, setup, seed, kind, run), **overrides)

    def _intrinsics(self) -> CameraIntrinsics:
        return self.cell.intrinsics

    def grab(self, after_s: float | None = None) -> Frame:
        """As :meth:`Camera.grab`, with the same waits on the simulated clock, but a frame exposed
        before ``after_s`` is not rendered only to be dropped."""
        if after_s is not None:
            start = self.clock.now()
            while (self.cell.frame_time(self.cell.frame_index()) < after_s
                   and self.clock.now() - start <= self.timeout_s):
                self.clock.sleep(0.005)
        return super().grab(after_s)

    def _grab(self) -> Frame:
        index = self.cell.frame_index()
        if self._last is None or self._last[0] != index:
            image = self.cell.render(index)
            self.frames_rendered += 1
            self._last = (index, Frame(image, self.cell.frame_time(index)))
        index, frame = self._last
        return Frame(frame.image.copy(), frame.timestamp_s)
