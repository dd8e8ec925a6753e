"""The simulated arm inside the fake UR controller: UR5e kinematics, motion over time, safety state.

Frames and units: poses are UR pose vectors ``[x, y, z, rx, ry, rz]`` (m, rotation vector in rad) of
the TCP in the robot base frame; joint angles ``q`` (6,) in rad. The arm has a *true* geometry (the
nominal UR5e Denavit-Hartenberg parameters perturbed by a seeded, fixed error of about
``accuracy_m``) and the controller computes poses with the *nominal* one, so a reported pose differs
from the true flange pose by a smooth, systematic error, as on a real arm; the joint encoders add a
small independent error per read. The truth is what a simulated camera riding on the flange sees.

Motion is interpolated in joint space (a quintic time law) from the current joints to the target's,
at the speed and acceleration the command asked for, divided by ``time_scale`` (tests run faster
than life). Everything here is guarded by one lock; the servers in
:mod:`hecal.fakes.ur_controller` call it from their threads.

The arm starts at :data:`HOME_Q`, or at the joints that put its flange at a given start pose (a
world's ``robot.start_gripper2base``: :func:`start_joints`, the controller's nominal inverse
kinematics, the solution nearest :data:`HOME_Q`). Every motion command is recorded in
:attr:`SimulatedUR.targets`, so a test can check where the controller was ever told to go.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from hecal.cell.ur_kinematics import (
    JOINT_LIMIT_RAD,
    KinematicError,
    URKinematics,
    joint_solution_problem,
)
from hecal.drivers.ur.protocol import (
    ROBOT_BIT_POWER_ON,
    ROBOT_BIT_PROGRAM_RUNNING,
    ROBOT_MODE_IDLE,
    ROBOT_MODE_POWER_OFF,
    ROBOT_MODE_RUNNING,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SAFETY_BIT_EMERGENCY_STOP,
    SAFETY_BIT_NORMAL,
    SAFETY_BIT_PROTECTIVE_STOP,
    SAFETY_BIT_ROBOT_EMERGENCY_STOP,
    SAFETY_NORMAL,
    SAFETY_PROTECTIVE_STOP,
    SAFETY_ROBOT_EMERGENCY_STOP,
)
from hecal.errors import BadInputError
from hecal.geometry.se3 import (
    check_transform,
    invert,
    pose_vector_from_transform,
    rotvec_from_matrix,
    transform_from_pose_vector,
)

#: The joints the fake starts at: the wrist over the table, tool pointing down.
HOME_Q = np.array([0.0, -1.75, 1.9, -1.72, -1.5708, 0.0])
#: The fake's safety planes: the box the TCP must stay in (base frame, m).
SAFETY_BOX_M = ((-0.9, -0.9, 0.02), (0.9, 0.9, 1.2))


def start_joints(flange2base, safety_box_m=SAFETY_BOX_M, kinematics: URKinematics | None = None) -> np.ndarray:
    """The joints (6,) rad at which the fake's (nominal UR5e) flange is at ``flange2base`` (4, 4), m:
    the inverse-kinematics solution nearest :data:`HOME_Q`.

    Raises:
        BadInputError: no solution within the joint limits, or the flange outside the safety box
            (one line saying why).
    """
    kinematics = kinematics or URKinematics()
    flange2base = check_transform(flange2base, "the start pose")
    where = "[" + ", ".join(f"{v * 1e3:.0f}" for v in flange2base[:3, 3]) + "] mm"
    box = np.asarray(safety_box_m, dtype=float)
    position = flange2base[:3, 3]
    if np.any(position < box[0]) or np.any(position > box[1]):
        problem = (f"outside the fake's safety box [{', '.join(f'{v:g}' for v in box[0])}].."
                   f"[{', '.join(f'{v:g}' for v in box[1])}] m")
    else:
        q = kinematics.inverse(flange2base, np.eye(4), HOME_Q)
        if q is not None and np.abs(q).max() <= JOINT_LIMIT_RAD:
            return q
        problem = joint_solution_problem("ur5e", flange2base) or "no joint solution within the joint limits"
    raise BadInputError(f"the fake UR5e cannot start with its flange at {where}: {problem}: "
                        "give a start_gripper2base within its reach")


class SimulatedUR:
    """The state of the fake controller's arm: joints over time, TCP, safety, program and registers.

    Args:
        accuracy_m: RMS of the error in each true DH length (m).
        accuracy_rad: RMS of the error in each true DH angle and joint zero (rad); default
            ``accuracy_m / 0.5 m``. :func:`hecal.cell.ur_kinematics.dh_errors_for` gives the two for a
            flange accuracy. The error is a :class:`~hecal.cell.ur_kinematics.KinematicError` (``error``),
            the one the simulated cell's arm has too.
        encoder_noise_rad: RMS of the independent error of each joint read (rad); it is the noise of
            ``actual_TCP_pose`` (a few um at the TCP).
        speed_noise_m_s: RMS of the noise on each axis of ``actual_TCP_speed`` (m/s): an e-Series at
            rest reports a few 1e-4 m/s.
        overshoot: each stop overshoots: the joints pass the target by this fraction of the move
            (at most :data:`MAX_OVERSHOOT_RAD` per joint) and ring back, damped, with time
            constant :data:`RING_TAU_S` and frequency :data:`RING_HZ` (both sped up by ``time_scale``).
        time_scale: motion runs this many times faster than the commanded speed would take.
        safety_box_m: ``(min xyz, max xyz)`` the TCP must stay in (the fake's safety planes), base frame.
        start_gripper2base: ``(4, 4)`` the flange pose to start at (m), or None for :data:`HOME_Q`;
            one the fake cannot reach is a :class:`~hecal.errors.BadInputError`.

    Attributes:
        targets: every motion command received, in order: a dict with ``command`` (moveJ, moveL,
            ...), ``flange_pose`` (where it sends the flange, ``[x, y, z, rx, ry, rz]`` m and rad,
            nominal kinematics), ``tcp_pose``, ``q`` (the joints, or None when the target has no
            inverse kinematics), ``speed``, ``acceleration``, ``async``, ``t`` (controller time,
            s) and ``duration_s`` (wall time of the motion, None when it never started).
    """

    def __init__(self, *, seed: int = 0, accuracy_m: float = 2e-4, accuracy_rad: float | None = None,
                 encoder_noise_rad: float = 5e-6, time_scale: float = 1.0, safety_box_m=SAFETY_BOX_M,
                 start_gripper2base=None, speed_noise_m_s: float = 3e-4, overshoot: float = 1e-3):
        rng = np.random.default_rng(seed)
        accuracy_rad = accuracy_m / 0.5 if accuracy_rad is None else accuracy_rad
        self.nominal = URKinematics()
        self.error = KinematicError.draw(rng, self.nominal, accuracy_m, accuracy_rad)
        self.true, self.true_offsets = self.error.true, self.error.offsets
        self.encoder_noise_rad = float(encoder_noise_rad)
        self.speed_noise_m_s, self.overshoot = float(speed_noise_m_s), float(overshoot)
        self.time_scale = float(time_scale)
        self.safety_box = np.asarray(safety_box_m, dtype=float)
        home = HOME_Q.copy() if start_gripper2base is None else start_joints(start_gripper2base, self.safety_box,
                                                                             self.nominal)
        self._rng = np.random.default_rng([seed, 1])
        self.lock = threading.RLock()
        self.start_time = time.monotonic()
        self.tcp_offset = np.zeros(6)
        self.robot_mode = ROBOT_MODE_RUNNING
        self.safety_mode = SAFETY_NORMAL
        self.program_running = False
        self.remote_control = True
        self.moves_started = 0
        self.teach_mode = False  # freedrive: a hand (the simulator port's "hand") may move the arm
        self.hand_moves = 0  # moves made by hand in teach mode (not commanded: not in moves_started)
        self.last_move: dict | None = None  # what the last move command asked for (speed, acceleration)
        self.targets: list[dict] = []
        # motion: joints q(t) from _q0 at _t0 to _q1 at _t0 + _duration
        self._q0 = home.copy()
        self._q1 = home.copy()
        self._t0 = self.start_time
        self._duration = 0.0
        self.async_running = False
        self.on_move_started = None  # callback(index, duration_s), set by the controller for faults

    # ------------------------------------------------------------------ time and joints
    def now(self) -> float:
        return time.monotonic()

    def elapsed(self) -> float:
        """Controller time (s) since the fake started: RTDE's ``timestamp``."""
        return self.now() - self.start_time

    def _progress(self, t: float) -> float:
        if self._duration <= 0:
            return 1.0
        s = min(max((t - self._t0) / self._duration, 0.0), 1.0)
        return s**3 * (10 - 15 * s + 6 * s * s)  # quintic: zero speed and acceleration at both ends

    def _ring(self) -> tuple[np.ndarray, float, float]:
        """The overshoot after a stop: amplitude per joint (rad), time constant (s), frequency (Hz)."""
        amplitude = np.clip((self._q1 - self._q0) * self.overshoot, -MAX_OVERSHOOT_RAD, MAX_OVERSHOOT_RAD)
        return amplitude, RING_TAU_S / self.time_scale, RING_HZ * self.time_scale

    def q(self, t: float | None = None) -> np.ndarray:
        """The true joints (6,) rad at time ``t`` (monotonic; default now): the planned motion, then
        the overshoot ringing down around the target."""
        with self.lock:
            t = self.now() if t is None else t
            s = self._progress(t)
            q = self._q0 + s * (self._q1 - self._q0)
            after = t - (self._t0 + self._duration)
            if self._duration > 0 and after > 0:
                amplitude, tau, hz = self._ring()
                q = q + amplitude * math.exp(-after / tau) * math.sin(2 * math.pi * hz * after)
            return q

    def qd(self) -> np.ndarray:
        with self.lock:
            t = self.now()
            return (self.q(t + 1e-3) - self.q(t - 1e-3)) / 2e-3

    def tcp_speed(self) -> list:
        """``actual_TCP_speed``: the TCP's linear and angular velocity (m/s, rad/s), nominal
        kinematics, with the noise an e-Series reports on the linear part."""
        with self.lock:
            t, h = self.now(), 1e-3
            before, after = (self.nominal.flange(self.q(t + d)) @ self.tcp2flange() for d in (-h, h))
        linear = (after[:3, 3] - before[:3, 3]) / (2 * h) + self._rng.normal(0, self.speed_noise_m_s, 3)
        angular = rotvec_from_matrix(after[:3, :3] @ before[:3, :3].T) / (2 * h)
        return [float(v) for v in (*linear, *angular)]

    def trajectory_done(self) -> bool:
        """The planned motion is over (the controller's move command is done; the overshoot may still ring)."""
        with self.lock:
            return self._duration <= 0 or self.now() >= self._t0 + self._duration

    def is_moving(self) -> bool:
        """The arm really moves: the planned motion, or an overshoot still above :data:`RING_END_M` at the TCP."""
        with self.lock:
            if self._duration <= 0:
                return False
            amplitude, tau, _ = self._ring()
            peak_m = float(np.abs(amplitude).max()) * REACH_M
            ring_s = tau * math.log(peak_m / RING_END_M) if peak_m > RING_END_M else 0.0
            return self.now() < self._t0 + self._duration + ring_s

    def measured_q(self) -> np.ndarray:
        """What the encoders report: the true joints plus read noise (rad)."""
        return self.q() + self._rng.normal(0, self.encoder_noise_rad, 6)

    # ------------------------------------------------------------------ poses
    def tcp2flange(self) -> np.ndarray:
        return transform_from_pose_vector(self.tcp_offset)

    def reported_tcp_pose(self, q=None) -> np.ndarray:
        """``actual_TCP_pose``: the controller's nominal kinematics of the measured joints (UR pose)."""
        q = self.measured_q() if q is None else q
        return pose_vector_from_transform(self.nominal.flange(q) @ self.tcp2flange())

    def target_tcp_pose(self) -> np.ndarray:
        with self.lock:
            return pose_vector_from_transform(self.nominal.flange(self._q1) @ self.tcp2flange())

    def true_flange(self, t: float | None = None) -> np.ndarray:
        """The flange pose ``flange2base`` (4, 4) of the true arm: what a camera on it really sees."""
        return self.error.true_flange(self.q(t))

    def inverse(self, pose, qnear=None) -> np.ndarray | None:
        qnear = self.q() if qnear is None or not np.any(qnear) else np.asarray(qnear, dtype=float)
        q = self.nominal.inverse(transform_from_pose_vector(pose), self.tcp2flange(), qnear)
        if q is not None and np.abs(q).max() > JOINT_LIMIT_RAD:
            return None
        return q

    def forward(self, q, tcp=None) -> np.ndarray:
        tcp2flange = self.tcp2flange() if tcp is None or not np.any(tcp) else transform_from_pose_vector(tcp)
        return pose_vector_from_transform(self.nominal.flange(np.asarray(q, dtype=float)) @ tcp2flange)

    def pose_within_limits(self, pose) -> bool:
        """The fake's safety limits: TCP inside the safety box and the pose reachable."""
        pose = np.asarray(pose, dtype=float)
        if not np.all(np.isfinite(pose)):
            return False
        inside = np.all(pose[:3] >= self.safety_box[0]) and np.all(pose[:3] <= self.safety_box[1])
        return bool(inside and self.inverse(pose) is not None)

    def joints_within_limits(self, q) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(np.isfinite(q)) and np.abs(q).max() <= JOINT_LIMIT_RAD
                    and self.pose_within_limits(self.forward(q)))

    # ------------------------------------------------------------------ motion
    def record_target(self, command: str, values, *, joints: bool, speed: float, acceleration: float,
                      asynchronous: bool) -> dict:
        """Record motion command ``command`` as it arrives, before anything checks it: ``values`` are
        the target joints (``joints=True``, rad) or the target TCP pose (UR pose vector). Returns the
        entry of :attr:`targets`, which the caller completes (``q``, ``duration_s``)."""
        with self.lock:
            values = np.asarray(values, dtype=float)
            entry = {"command": command, "flange_pose": None, "tcp_pose": None, "q": None, "speed": float(speed),
                     "acceleration": float(acceleration), "async": bool(asynchronous), "t": self.elapsed(),
                     "duration_s": None}
            if np.all(np.isfinite(values)):
                tcp2base = self.nominal.flange(values) @ self.tcp2flange() if joints else transform_from_pose_vector(
                    values)
                entry["tcp_pose"] = pose_vector_from_transform(tcp2base).tolist()
                entry["flange_pose"] = pose_vector_from_transform(tcp2base @ invert(self.tcp2flange())).tolist()
                entry["q"] = values.tolist() if joints else None
            else:
                entry["values"] = [float(v) for v in values]
            self.targets.append(entry)
            return entry

    @property
    def stopped_by_safety(self) -> bool:
        return self.safety_mode != SAFETY_NORMAL

    def start_joint_move(self, q_target, joint_speed: float, joint_accel: float, tool_distance_m: float = 0.0,
                         tool_speed: float = 0.0, tool_accel: float = 0.0) -> float:
        """Start moving to ``q_target``; return the duration (s). Refused (ValueError) under a stop."""
        with self.lock:
            if self.stopped_by_safety or self.robot_mode != ROBOT_MODE_RUNNING:
                raise ValueError("the robot is stopped")
            t = self.now()
            q_now = self.q(t)
            q_target = np.asarray(q_target, dtype=float)
            span = float(np.abs(q_target - q_now).max())
            durations = [0.0]
            if joint_speed > 0:
                durations.append(_move_time(span, joint_speed, joint_accel))
            if tool_speed > 0:
                durations.append(_move_time(tool_distance_m, tool_speed, tool_accel))
            duration = max(durations) / self.time_scale
            self._q0, self._q1, self._t0, self._duration = q_now, q_target, t, duration
            index = self.moves_started
            self.moves_started += 1
            callback = self.on_move_started
        if callback is not None:
            callback(index, duration)
        return duration

    def hand_move(self, q_target, joint_speed: float = 0.8, joint_accel: float = 1.6) -> float:
        """A person pushes the arm in teach mode to ``q_target`` (6,) rad; return the duration (s).
        Refused (ValueError) when the arm is not in teach mode or is stopped. Not a commanded move:
        :attr:`moves_started` and :attr:`targets` do not count it, :attr:`hand_moves` does."""
        with self.lock:
            if not self.teach_mode:
                raise ValueError("the arm is not in teach mode: it holds its position against the hand")
            if self.stopped_by_safety or self.robot_mode != ROBOT_MODE_RUNNING:
                raise ValueError("the robot is stopped")
            t = self.now()
            q_now = self.q(t)
            q_target = np.asarray(q_target, dtype=float)
            duration = _move_time(float(np.abs(q_target - q_now).max()), joint_speed, joint_accel) / self.time_scale
            self._q0, self._q1, self._t0, self._duration = q_now, q_target, t, duration
            self.hand_moves += 1
        return duration

    def halt(self) -> None:
        """Stop where the arm is now (the fake decelerates instantly)."""
        with self.lock:
            q_now = self.q()
            self._q0, self._q1, self._duration = q_now, q_now, 0.0
            self.async_running = False

    def protective_stop(self) -> None:
        with self.lock:
            self.halt()
            self.safety_mode = SAFETY_PROTECTIVE_STOP
            self.program_running = False

    def emergency_stop(self) -> None:
        with self.lock:
            self.halt()
            self.safety_mode = SAFETY_ROBOT_EMERGENCY_STOP
            self.robot_mode = ROBOT_MODE_POWER_OFF
            self.program_running = False

    def unlock_protective_stop(self) -> bool:
        with self.lock:
            if self.safety_mode != SAFETY_PROTECTIVE_STOP:
                return False
            self.safety_mode = SAFETY_NORMAL
            return True

    # ------------------------------------------------------------------ RTDE bit fields
    def robot_status_bits(self) -> int:
        """Bit 0 power on, bit 1 program running."""
        with self.lock:
            return (int(self.robot_mode >= ROBOT_MODE_IDLE) << ROBOT_BIT_POWER_ON) | (
                int(self.program_running) << ROBOT_BIT_PROGRAM_RUNNING)

    def safety_status_bits(self) -> int:
        """Bit 0 normal, bit 2 protective stopped, bit 6 robot emergency stopped, bit 7 emergency stopped."""
        with self.lock:
            if self.safety_mode == SAFETY_NORMAL:
                return 1 << SAFETY_BIT_NORMAL
            if self.safety_mode == SAFETY_PROTECTIVE_STOP:
                return 1 << SAFETY_BIT_PROTECTIVE_STOP
            return (1 << SAFETY_BIT_ROBOT_EMERGENCY_STOP) | (1 << SAFETY_BIT_EMERGENCY_STOP)

    def runtime_state(self) -> int:
        with self.lock:
            return RUNTIME_PLAYING if self.program_running else RUNTIME_STOPPED


#: The overshoot of a stop: at most this much per joint (rad), ringing down with this time constant
#: (s) at this frequency (Hz), before ``time_scale``; it counts as over below RING_END_M at the TCP,
#: taken REACH_M from the joints (m).
MAX_OVERSHOOT_RAD, RING_TAU_S, RING_HZ = 4e-4, 0.08, 4.0
RING_END_M, REACH_M = 1e-6, 0.8


def _move_time(distance: float, speed: float, accel: float) -> float:
    """Time (s) of a trapezoidal move over ``distance`` at ``speed`` and ``accel``."""
    if distance <= 0:
        return 0.0
    accel = accel if accel > 0 else speed * 4
    ramp = speed / accel
    if distance < speed * ramp:
        return 2 * math.sqrt(distance / accel)
    return distance / speed + ramp
