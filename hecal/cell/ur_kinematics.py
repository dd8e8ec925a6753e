"""Universal Robots arm kinematics: forward and closed-form inverse, for planning and the fake controller.

Standard Denavit-Hartenberg parameters as Universal Robots publishes them (:data:`ARM_MODELS`); joint
angles ``q`` (6,) in rad, poses ``flange2base`` (4, 4) in m (the flange in the robot base frame, the
UR convention: z up, the base at the floor of its mounting). The inverse is the closed form for the
UR's geometry (Hawkins, "Analytic inverse kinematics for the Universal Robots UR-5/UR-10 arms",
2013): up to 8 solutions, each checked by the forward kinematics.
"""

from __future__ import annotations

import math

import numpy as np

from hecal.geometry.se3 import invert

#: UR5e Denavit-Hartenberg parameters (m, rad), as Universal Robots publishes them.
UR5E_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
UR5E_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
UR5E_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])
#: Joint limits (rad): +-360 degrees on every joint, the controller's default.
JOINT_LIMIT_RAD = 2 * math.pi


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """One Denavit-Hartenberg link: ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` (4, 4)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])


class URKinematics:
    """Forward and inverse kinematics of a UR arm with DH parameters ``a``, ``d``, ``alpha`` (6,)."""

    def __init__(self, a=UR5E_A, d=UR5E_D, alpha=UR5E_ALPHA):
        self.a, self.d, self.alpha = (np.asarray(v, dtype=float) for v in (a, d, alpha))

    def flange(self, q) -> np.ndarray:
        """``flange2base`` (4, 4) of joints ``q`` (6,) rad."""
        out = np.eye(4)
        for k in range(6):
            out = out @ _dh(q[k], self.d[k], self.a[k], self.alpha[k])
        return out

    def inverse(self, tcp2base: np.ndarray, tcp2flange: np.ndarray, qnear) -> np.ndarray | None:
        """Joints (6,) rad putting the TCP at ``tcp2base`` nearest ``qnear``, or None when out of reach."""
        qnear = np.asarray(qnear, dtype=float)
        solutions = [self._nearest_branch(q, qnear) for q in self.solutions(tcp2base @ invert(tcp2flange))]
        if not solutions:
            return None
        return min(solutions, key=lambda q: float(np.abs(q - qnear).max()))

    def solutions(self, flange2base: np.ndarray) -> list[np.ndarray]:
        """Every joint solution (up to 8) of a flange pose: the closed form for the UR's geometry
        (a spherical-offset wrist: shoulder from the wrist centre, then wrist 2, wrist 3, the planar
        elbow, wrist 1), as in Hawkins, "Analytic inverse kinematics for the Universal Robots" (2013)."""
        a, d = self.a, self.d
        goal = np.asarray(flange2base, dtype=float)
        wrist = goal @ np.array([0.0, 0.0, -d[5], 1.0])
        radius = math.hypot(wrist[0], wrist[1])
        if radius < abs(d[3]):
            return []
        out = []
        goal_inverse = invert(goal)
        for shoulder in (1, -1):
            q1 = math.atan2(wrist[1], wrist[0]) + shoulder * math.acos(d[3] / radius) + math.pi / 2
            s1, c1 = math.sin(q1), math.cos(q1)
            c5 = (goal[0, 3] * s1 - goal[1, 3] * c1 - d[3]) / d[5]
            if abs(c5) > 1:
                continue
            for wrist_sign in (1, -1):
                q5 = wrist_sign * math.acos(c5)
                s5 = math.sin(q5)
                if abs(s5) < 1e-9:
                    q6 = 0.0  # wrist singularity: q4 and q6 turn about one axis, any split serves
                else:
                    q6 = math.atan2((-goal_inverse[1, 0] * s1 + goal_inverse[1, 1] * c1) / s5,
                                    (goal_inverse[0, 0] * s1 - goal_inverse[0, 1] * c1) / s5)
                link14 = invert(self._link(0, q1)) @ goal @ invert(self._link(4, q5) @ self._link(5, q6))
                reach = math.hypot(link14[0, 3], link14[1, 3])
                c3 = (reach**2 - a[1] ** 2 - a[2] ** 2) / (2 * a[1] * a[2])
                if abs(c3) > 1:
                    continue
                for elbow in (1, -1):
                    q3 = elbow * math.acos(c3)
                    q2 = math.atan2(-link14[1, 3], -link14[0, 3]) - math.asin(-a[2] * math.sin(q3) / reach)
                    link34 = invert(self._link(1, q2) @ self._link(2, q3)) @ link14
                    q4 = math.atan2(link34[1, 0], link34[0, 0])
                    q = np.array([q1, q2, q3, q4, q5, q6])
                    if np.abs(self.flange(q) - goal).max() < 1e-9:
                        out.append(q)
        return out

    def _link(self, k: int, theta: float) -> np.ndarray:
        return _dh(theta, self.d[k], self.a[k], self.alpha[k])

    @staticmethod
    def _nearest_branch(q, qnear) -> np.ndarray:
        """``q`` with each joint moved by whole turns to the value nearest ``qnear`` within the
        joint limits (+-2 pi)."""
        q, qnear = np.asarray(q, dtype=float), np.asarray(qnear, dtype=float)
        turns = q[:, None] + 2 * math.pi * np.array([-2.0, -1.0, 0.0, 1.0, 2.0])[None, :]
        distance = np.where(np.abs(turns) <= JOINT_LIMIT_RAD, np.abs(turns - qnear[:, None]), np.inf)
        return turns[np.arange(6), distance.argmin(axis=1)]


#: UR arm models by name: their kinematics (nominal DH parameters).
ARM_MODELS = {
    "ur3e": URKinematics([0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0], [0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921]),
    "ur5e": URKinematics(),
    "ur10e": URKinematics([0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0], [0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655]),
    "ur16e": URKinematics([0.0, -0.4784, -0.36, 0.0, 0.0, 0.0], [0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655]),
}


def joint_solution_problem(model: str, flange2base: np.ndarray) -> str | None:
    """Why a UR ``model`` arm has no joint solution for its flange at ``flange2base`` (4, 4), or None.

    This is the kinematic part of an arm's reach; :class:`hecal.cell.reach.Reach` composes it with
    the cell's limits (reach, workspace, floor, wrist)."""
    kinematics = ARM_MODELS[model]
    if kinematics.solutions(flange2base):
        return None
    wrist = np.asarray(flange2base, dtype=float) @ np.array([0.0, 0.0, -kinematics.d[5], 1.0])
    radial = math.hypot(wrist[0], wrist[1])
    if radial < abs(kinematics.d[3]):
        return (f"the {model.upper()}'s wrist would be {radial * 1e3:.0f} mm from the base axis, inside the "
                f"shoulder's {abs(kinematics.d[3]) * 1e3:.0f} mm cylinder: no joint solution")
    return f"out of the {model.upper()}'s reach: no joint solution for this flange pose"
