"""Where a flange can go: an arm's reach model, and the joint limits of a unit with joints.

:class:`Reach` is the one reach model of an arm: the distance of the flange from the base origin,
a workspace box, a floor, how far the tool z axis may point up, and, for a Universal Robots arm,
a joint solution of the closed-form inverse (:func:`hecal.cell.ur_kinematics.joint_solution_problem`).
Every check of an arm station calls it: the simulated arm (``hecal.fakes.cell.SimulatedArm``), the
plan check (``hecal.planning.plans.check_plan``) and the planner's exact check
(``hecal.planning.optimiser.station_problems``), so a station refused by one is refused by all
with the same words.

* :meth:`Reach.problems` is every reason a flange pose ``(4, 4)`` is out, one line each;
  :meth:`Reach.problem` the first, or None.
* :meth:`Reach.margins` is the same limits vectorised over ``(K, 4, 4)`` poses as signed margins
  (>= 0 inside), for the planner's smooth constraints. There the UR joint-solution check is
  replaced by its smooth part: the wrist centre's distance from the shoulder cylinder around the
  base axis, where the closed form has no solution.

:func:`joint_limit_problems` and :func:`joint_limit_margins` do the same for joint limits (a
pan-tilt unit's pan and tilt). Lengths are metres, angles radians, frames as docs/conventions.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hecal.cell.ur_kinematics import ARM_MODELS, joint_solution_problem

#: Attributes a robot model (``hecal.cell.world.RobotModel``) gives :meth:`Reach.of`.
ROBOT_REACH_KEYS = ("reach_min_m", "reach_max_m", "workspace_min_m", "workspace_max_m", "floor_z_m",
                    "max_flange_elevation_rad")
#: Slack (rad) of the joint-limit check, for stations planned on the limit itself.
JOINT_LIMIT_SLACK_RAD = 1e-9


@dataclass(frozen=True)
class Reach:
    """Where an arm can put its flange (base frame; None: not limited).

    Attributes:
        reach_min_m, reach_max_m: flange distance from the base origin (m).
        workspace_min_m, workspace_max_m: ``(3,)`` the box the flange stays in (m); checked when
            both are given (margins: each side that is given).
        floor_z_m: the flange stays at or above this height (m), plus ``floor_clearance_m``.
        max_flange_elevation_rad: how far the tool z axis may point above the horizontal (rad).
        kinematics: a UR model of :data:`hecal.cell.ur_kinematics.ARM_MODELS`: the pose needs a
            joint solution.
    """

    reach_min_m: float | None = None
    reach_max_m: float | None = None
    workspace_min_m: tuple | None = None
    workspace_max_m: tuple | None = None
    floor_z_m: float | None = None
    floor_clearance_m: float = 0.0
    max_flange_elevation_rad: float | None = None
    kinematics: str | None = None

    @classmethod
    def of(cls, robot, **overrides) -> Reach:
        """The reach model of ``robot`` (a ``hecal.cell.world.RobotModel`` or any object with its
        :data:`ROBOT_REACH_KEYS` and ``kinematics``), with ``overrides``."""
        values = {name: getattr(robot, name) for name in ROBOT_REACH_KEYS}
        for name in ("workspace_min_m", "workspace_max_m"):
            values[name] = None if values[name] is None else tuple(float(v) for v in values[name])
        values["kinematics"] = getattr(robot, "kinematics", None)
        return cls(**{**values, **overrides})

    # ------------------------------------------------------------------ exact
    def problems(self, gripper2base: np.ndarray) -> list[str]:
        """Every reason the flange cannot go to ``gripper2base`` ``(4, 4)``, one line each (empty: it can)."""
        return list(self._reasons(np.asarray(gripper2base, dtype=float)))

    def problem(self, gripper2base: np.ndarray) -> str | None:
        """The first of :meth:`problems`, or None."""
        return next(self._reasons(np.asarray(gripper2base, dtype=float)), None)

    def _reasons(self, gripper2base: np.ndarray):
        p = gripper2base[:3, 3]
        distance = float(np.linalg.norm(p))
        if self.reach_max_m is not None and distance > self.reach_max_m:
            yield (f"the flange would be {distance:.3f} m from the base origin, beyond the reach of "
                   f"{self.reach_max_m:.3f} m")
        if self.reach_min_m is not None and distance < self.reach_min_m:
            yield (f"the flange would be {distance:.3f} m from the base origin, inside the minimum reach "
                   f"{self.reach_min_m:.3f} m (too close to the base)")
        if self.floor_z_m is not None and p[2] < self.floor_z_m + self.floor_clearance_m:
            yield (f"the flange would be at z = {p[2]:.3f} m, below the floor at z = {self.floor_z_m:.3f} m"
                   + (f" plus {self.floor_clearance_m:.3f} m clearance" if self.floor_clearance_m else ""))
        if self.workspace_min_m is not None and self.workspace_max_m is not None:
            lo, hi = np.asarray(self.workspace_min_m), np.asarray(self.workspace_max_m)
            if np.any(p < lo) or np.any(p > hi):
                where = ", ".join(f"{v:.3f}" for v in p)
                box = f"[{', '.join(f'{v:g}' for v in lo)}] .. [{', '.join(f'{v:g}' for v in hi)}]"
                yield f"the flange would be at ({where}) m, outside the workspace box {box} m"
        if self.max_flange_elevation_rad is not None:
            elevation = math.asin(float(np.clip(gripper2base[2, 2], -1.0, 1.0)))
            if elevation > self.max_flange_elevation_rad:
                yield (f"the tool z axis would point {math.degrees(elevation):.0f} deg above the horizontal, more "
                       f"than the wrist allows ({math.degrees(self.max_flange_elevation_rad):.0f} deg)")
        if self.kinematics is not None and (reason := joint_solution_problem(self.kinematics, gripper2base)):
            yield reason

    # ------------------------------------------------------------------ vectorised
    def margins(self, gripper2base: np.ndarray, buffer_m: float = 0.0, buffer_rad: float = 0.0,
                shoulder_buffer_m: float = 0.0) -> np.ndarray:
        """``(K, m)`` signed margins of ``(K, 4, 4)`` flange poses to every limit, >= 0 inside with
        ``buffer_m`` / ``buffer_rad`` to spare: metres, except the wrist limit (a sine). A UR's joint
        solution is the wrist centre outside the shoulder cylinder by ``shoulder_buffer_m``.
        ``m`` is 0 when nothing is limited."""
        p, out = gripper2base[:, :3, 3], []
        if self.reach_max_m is not None:
            out.append((self.reach_max_m - buffer_m - np.linalg.norm(p, axis=1))[:, None])
        if self.reach_min_m is not None:
            out.append((np.linalg.norm(p, axis=1) - self.reach_min_m - buffer_m)[:, None])
        if self.floor_z_m is not None:
            out.append((p[:, 2] - self.floor_z_m - self.floor_clearance_m - buffer_m)[:, None])
        if self.workspace_min_m is not None:
            out.append(p - np.asarray(self.workspace_min_m) - buffer_m)
        if self.workspace_max_m is not None:
            out.append(np.asarray(self.workspace_max_m) - buffer_m - p)
        if self.max_flange_elevation_rad is not None:
            out.append((math.sin(self.max_flange_elevation_rad - buffer_rad) - gripper2base[:, 2, 2])[:, None])
        if self.kinematics is not None:  # the UR wrist centre outside the shoulder's cylinder (no solution there)
            d = ARM_MODELS[self.kinematics].d
            wrist = p - d[5] * gripper2base[:, :3, 2]
            out.append((np.hypot(wrist[:, 0], wrist[:, 1]) - abs(d[3]) - shoulder_buffer_m)[:, None])
        return np.concatenate(out, axis=1) if out else np.zeros((len(gripper2base), 0))


# ============================================================================================ joints
def joint_limit_problems(joints, limits) -> list[str]:
    """One line per joint of ``joints`` ``(J,)`` (rad) outside its limits; ``limits`` is
    ``((name, (lo, hi) or None), ...)`` in the joints' order (rad)."""
    out = []
    for value, (name, bounds) in zip(joints, limits):
        if bounds is None:
            continue
        lo, hi = bounds
        if not lo - JOINT_LIMIT_SLACK_RAD <= value <= hi + JOINT_LIMIT_SLACK_RAD:
            out.append(f"{name} {math.degrees(value):.1f} deg is outside its joint limits "
                       f"[{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg")
    return out


def joint_limit_margins(joints: np.ndarray, limits, buffer_rad: float = 0.0) -> np.ndarray:
    """``(K, m)`` signed margins (rad) of ``(K, J)`` joint angles to their ``limits`` (as
    :func:`joint_limit_problems`), >= 0 inside with ``buffer_rad`` to spare."""
    out = []
    for k, (_, bounds) in enumerate(limits):
        if bounds is not None:
            out += [(joints[:, k] - bounds[0] - buffer_rad)[:, None], (bounds[1] - buffer_rad - joints[:, k])[:, None]]
    return np.concatenate(out, axis=1) if out else np.zeros((len(joints), 0))
