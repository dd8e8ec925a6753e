"""Where to move the camera next, when a person moves the arm: the next best view and the words for it.

:func:`next_view` picks, among views of the board like the planner's (Tsai & Lenz's ring of tilts
about in-plane axes through the board's centre, at several rolls and distances:
:func:`hecal.planning.optimiser.arm_views`), the one that most lowers the planner's objective,
``trace(C_X,rot) + trace(C_X,trans)`` (rad^2 + m^2), of the Cramer-Rao bound of the stations
taken so far plus that view (:func:`hecal.planning.optimiser.station_information`: the
information is a sum over stations, so each candidate adds its own term). A candidate must keep
the whole board in the image with the planner's margin, stay within the distance and view-angle
ranges, and differ from every station taken by the planner's separation or spacing. Before the
stations determine X, a weak prior (:data:`PRIOR_SIGMA_RAD`, :data:`PRIOR_SIGMA_M`) stands in for
the missing directions, so the first views still go where they add most.

:func:`camera_motion` turns the view now and the next one into a move of the camera a person can
follow while watching the live page, and :func:`instruction` into plain words ("move the camera
10 cm to the left and 3 cm up, keep the board in the middle of the image (turning the camera about
25 deg), and roll it 90 deg clockwise"): a translation along the camera's present axes (x right,
y down, z forward), the smallest turn that points it at the board's centre again (every candidate
view is aimed there), and a roll about its optical axis, rounded to whole cm and degrees.
:func:`apply_motion` is what a person following the words does.

Frames: ``cam2target`` (4, 4) m (docs/conventions.md; the camera looks at the target from its
-z side); ``hand_eye`` X and ``fixed`` Y of the setup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hecal.geometry.motions import flange_poses
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, rotation_angle
from hecal.planning.optimiser import (
    AIM_SCALE_M,
    Constraints,
    PlannerNoise,
    arm_views,
    bound_of,
    indexed_station_problems,
    station_information,
)
from hecal.planning.views import pattern_corners, view_geometry

#: The prior that stands in for what the stations taken cannot yet tell (1 sigma: rad, m).
PRIOR_SIGMA_RAD, PRIOR_SIGMA_M = 1.0, 1.0
#: Candidate views: tilts from face-on (rad, within the constraints' view angles), azimuths of the
#: tilt axis, rolls about the optical axis (rad) and distances relative to the stations' median.
CANDIDATE_TILTS_RAD = tuple(math.radians(a) for a in (12.0, 22.0, 32.0, 40.0))
CANDIDATE_AZIMUTHS = 12
CANDIDATE_ROLLS_RAD = tuple(math.radians(a) for a in (0.0, 90.0, -90.0, 180.0))
CANDIDATE_DISTANCES = (0.85, 1.0, 1.15)
#: The planner's constraints on a view for a hand-moved arm (its default ranges, the view angle as
#: a located plan's): the reach is the arm's own check, on the chosen view.
HAND_CONSTRAINTS = Constraints(min_view_angle_rad=math.radians(10.0), max_view_angle_rad=math.radians(40.0))


@dataclass
class NextView:
    """The view to go to next.

    Attributes:
        cam2target: ``(4, 4)`` the view; gripper2base: ``(4, 4)`` the flange pose that gives it
            under the hand-eye estimate.
        bound_rad, bound_m: the predicted RMS error of X (rotation, translation) once it is taken.
    """

    cam2target: np.ndarray
    gripper2base: np.ndarray
    bound_rad: float
    bound_m: float


def _prior() -> np.ndarray:
    sigma = np.array([PRIOR_SIGMA_RAD] * 3 + [PRIOR_SIGMA_M] * 3)
    return np.diag(1.0 / np.tile(sigma, 2) ** 2)


def candidate_views(target, distance_m: float) -> np.ndarray:
    """``(K, 4, 4)`` ``cam2target`` candidates aimed at the board's centre (see the module docstring)."""
    centre = pattern_corners(target).mean(axis=0)
    params = []
    for tilt in CANDIDATE_TILTS_RAD:
        for k in range(CANDIDATE_AZIMUTHS):
            azimuth = 2 * math.pi * k / CANDIDATE_AZIMUTHS
            for roll in CANDIDATE_ROLLS_RAD:
                for scale in CANDIDATE_DISTANCES:
                    params.append([tilt * math.cos(azimuth), tilt * math.sin(azimuth), math.log(scale), roll,
                                   centre[0] / AIM_SCALE_M, centre[1] / AIM_SCALE_M])
    return arm_views(np.array(params), distance_m)


def predicted_bound(gripper2base, cam2target, hand_eye, fixed, setup,
                    noise: PlannerNoise = PlannerNoise()) -> tuple[float, float]:
    """The planner's predicted RMS error of X ``(rad, m)`` of the stations ``(N, 4, 4)`` taken,
    under the hand-eye estimate (:func:`hecal.planning.optimiser.predicted_covariance`'s bound)."""
    info = station_information(gripper2base, cam2target, hand_eye, fixed, setup, noise).sum(axis=0)
    return bound_of(np.linalg.pinv(info))


def next_view(gripper2base, cam2target, hand_eye, fixed, setup, target, camera,
              constraints: Constraints = HAND_CONSTRAINTS, noise: PlannerNoise = PlannerNoise(),
              refused=None) -> list[NextView]:
    """The candidate views after the stations taken (``(N, 4, 4)`` flange poses and views), best
    first (see the module docstring); views whose flange pose ``refused(gripper2base)`` says is
    out of reach are not listed (it is asked best first, until one passes). Empty when no view
    keeps the board in the image."""
    gripper2base, cam2target = np.asarray(gripper2base, float), np.asarray(cam2target, float)
    distance = float(np.median(view_geometry(cam2target)[0]))
    views = candidate_views(target, distance)
    flanges = flange_poses(views, hand_eye, fixed, setup)
    alone = Constraints(**{**constraints.__dict__, "min_separation_rad": 0.0, "min_spacing_m": 0.0})
    bad = {where[0] for where, _ in indexed_station_problems(flanges, views, target, camera, alone)}
    turn = rotation_angle(np.swapaxes(views[:, None, :3, :3], -1, -2) @ cam2target[None, :, :3, :3])
    gap = np.linalg.norm(views[:, None, :3, 3] - cam2target[None, :, :3, 3], axis=-1)
    near = np.any((turn < constraints.min_separation_rad) & (gap < constraints.min_spacing_m), axis=1)
    keep = [k for k in range(len(views)) if k not in bad and not near[k]]
    if not keep:
        return []
    base = station_information(gripper2base, cam2target, hand_eye, fixed, setup, noise).sum(axis=0) + _prior()
    extra = station_information(flanges[keep], views[keep], hand_eye, fixed, setup, noise)
    covariances = np.linalg.inv(base[None] + extra)
    cost = np.trace(covariances[:, :3, :3], axis1=1, axis2=2) + np.trace(covariances[:, 3:6, 3:6], axis1=1, axis2=2)
    ranked = []
    for order in np.argsort(cost):
        k = keep[order]
        if refused is not None and refused(flanges[k]):
            continue
        ranked.append(NextView(views[k], flanges[k], *bound_of(covariances[order])))
        if refused is not None:
            break  # the arm was asked about this one: it is the answer
    return ranked


@dataclass
class CameraMotion:
    """A move of the camera to a view aimed at the board's centre, in the camera's present axes:
    ``translation_m`` ``(3,)`` (x right, y down, z forward); then ``aim_rad``, the smallest turn
    that points its optical axis at the board's centre again; then ``roll_rad`` about that axis
    (positive: x towards y, clockwise seen from behind the camera)."""

    translation_m: np.ndarray
    aim_rad: float
    roll_rad: float


def camera_motion(target2cam_now: np.ndarray, cam2target_next: np.ndarray) -> CameraMotion:
    """The move from the view now (``target2cam`` as measured, (4, 4)) to ``cam2target_next`` (a
    view whose optical axis passes through the board's centre, as every candidate's does)."""
    now2next = np.asarray(target2cam_now, float) @ np.asarray(cam2target_next, float)
    rotation = now2next[:3, :3]
    z_next = rotation[:, 2]
    axis = np.cross([0.0, 0.0, 1.0], z_next)
    aim = math.atan2(float(np.linalg.norm(axis)), float(z_next[2]))
    aim_turn = matrix_from_rotvec(axis / np.linalg.norm(axis) * aim) if np.linalg.norm(axis) > 1e-12 else np.eye(3)
    roll = aim_turn.T @ rotation  # a turn about z alone
    return CameraMotion(now2next[:3, 3].copy(), aim, math.atan2(float(roll[1, 0]), float(roll[0, 0])))


def apply_motion(cam2target_now: np.ndarray, motion: CameraMotion, aim_in_target: np.ndarray) -> np.ndarray:
    """The view ``cam2target`` (4, 4) that ``motion`` leads to from ``cam2target_now``, the camera
    re-aimed at ``aim_in_target`` ``(3,)`` (m) by the smallest turn: what a person following the
    words does (the inverse of :func:`camera_motion` for views aimed there)."""
    now = np.asarray(cam2target_now, float)
    position = now[:3, :3] @ motion.translation_m + now[:3, 3]
    z_now, z_next = now[:3, 2], np.asarray(aim_in_target, float) - position
    z_next = z_next / np.linalg.norm(z_next)
    axis = np.cross(z_now, z_next)
    angle = math.atan2(float(np.linalg.norm(axis)), float(z_now @ z_next))
    aim_turn = matrix_from_rotvec(axis / np.linalg.norm(axis) * angle) if np.linalg.norm(axis) > 1e-12 else np.eye(3)
    rotation = aim_turn @ now[:3, :3] @ matrix_from_rotvec([0.0, 0.0, motion.roll_rad])
    return make_transform(rotation, position)


#: Turns below this are left out of the words (rad); moves are said in whole cm, those that round to 0 left out.
SAY_MIN_RAD = math.radians(3.0)
_DIRECTIONS = (("to the right", "to the left"), ("down", "up"),
               ("forward (towards the board)", "back (away from the board)"))


def instruction(motion: CameraMotion) -> str:
    """The motion in words, e.g. ``move the camera 10 cm to the left and 3 cm up, keep the board in
    the middle of the image (turning the camera about 25 deg), and roll it 90 deg clockwise (seen
    from behind the camera)``; ``stay where you are`` when nothing is left to do."""
    moves = [f"{round(abs(v) * 100)} cm {words[0] if v > 0 else words[1]}"
             for v, words in zip(motion.translation_m, _DIRECTIONS, strict=True) if round(abs(v) * 100) >= 1]
    parts = []
    if moves:
        parts.append("move the camera " + _joined(moves))
    if abs(motion.aim_rad) >= SAY_MIN_RAD:
        parts.append(f"keep the board in the middle of the image (turning the camera about "
                     f"{math.degrees(motion.aim_rad):.0f} deg)" if moves else
                     f"turn the camera about {math.degrees(motion.aim_rad):.0f} deg to bring the board's centre to "
                     "the middle of the image")
    if abs(motion.roll_rad) >= SAY_MIN_RAD:
        parts.append(f"roll it {abs(math.degrees(motion.roll_rad)):.0f} deg "
                     f"{'clockwise' if motion.roll_rad > 0 else 'anticlockwise'} (seen from behind the camera)")
    if not parts:
        return "stay where you are: this is the view"
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + ", and " + parts[-1]


def parse_instruction(text: str) -> CameraMotion:
    """The motion :func:`instruction` put in words (as rounded there); the aim is the turn that
    re-points the camera, so it is not read back (:func:`apply_motion` re-aims)."""
    import re

    translation = np.zeros(3)
    for axis, words in enumerate(_DIRECTIONS):
        for sign, word in ((1.0, words[0]), (-1.0, words[1])):
            found = re.search(rf"(\d+) cm {re.escape(word)}", text)
            if found:
                translation[axis] = sign * float(found.group(1)) / 100
    roll = re.search(r"roll it (\d+) deg (clockwise|anticlockwise)", text)
    roll_rad = 0.0 if roll is None else math.radians(float(roll.group(1))) * (1 if roll.group(2) == "clockwise" else -1)
    return CameraMotion(translation, 0.0, roll_rad)


def _joined(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]
