"""A calibration from where the arm stands: check the start view, probe, plan for this cell.

The user has jogged the arm so that the camera sees the whole board (eye-in-hand), or so that the
fixed camera sees the board on the flange (eye-to-hand). Nothing about the cell is measured by
hand. From there:

1. :func:`check_start` reads the flange pose, grabs a frame and finds the target; a board that
   is cut, too far or seen edge-on is refused with one line saying what to do, before anything
   moves (:func:`hecal.vision.frames.start_view_problem`).
2. The probe (:mod:`hecal.planning.probe`): small pure translations of the flange give the
   camera's rotation R_X (``t_A = R_X t_B``), then small rotations about the located target give
   the rest; each stage is bounded (default 10 deg and 30 mm from the start), checked on the arm
   before it moves, and recorded in the session as ordinary stations (index 0 is the start).
   A guess of X (``--guess``, e.g. from CAD) replaces the translation stage.
3. :func:`plan_for_cell` plans from the probe's estimate of X and Y and the camera's intrinsics,
   within a box around the start (``max_travel_m``) and a view angle (``max_tilt_rad``), and
   every planned station is checked on the arm itself (the controller's inverse kinematics and
   safety limits on a UR); stations it refuses are left out, and a plan that no longer determines
   the answer is refused.

The session's station list is the probe's stations followed by the plan's; the plan is written to
the session folder (``plan.json``, the plan document) before its first motion, so ``--resume``
carries on from the folder alone.

Frames and units: docs/conventions.md (``gripper2base`` flange poses in the base frame, metres,
radians).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hecal.acquisition.acquire import StationOutcome, acquire
from hecal.acquisition.session import Session
from hecal.calibration.analysis import analyze
from hecal.errors import BadInputError, DegenerateMotionError
from hecal.geometry.motions import other_setup, robot_side
from hecal.geometry.se3 import check_transform, invert
from hecal.planning.optimiser import Constraints, PlanRequest, pan_tilt_limitations
from hecal.planning.plans import Plan, default_plan, make_plan, pan_tilt_constraints, plan_document, plan_from_dict
from hecal.planning.probe import (
    PROBE_CAP_ROTATION_RAD,
    PROBE_CAP_TRANSLATION_M,
    ProbeEstimate,
    check_bounds,
    check_probe_bounds,
    estimate_from_probe,
    rotation_from_translations,
    rotation_probe,
    translation_probe,
)
from hecal.planning.views import PAN_TILT, pattern_corners
from hecal.vision.detect import TargetDetector
from hecal.vision.frames import measure_frame, start_view_problem
from hecal.vision.pose import QualityThresholds

#: Where the plan of a located session is kept in its folder (the plan document, JSON).
PLAN_FILE = "plan.json"
#: The session metadata's ``plan`` for a session that locates from its start pose.
LOCATED = "located from the start pose"
#: ... and for a session whose stations were taken where a person moved the arm (:mod:`hecal.jobs.manual`).
MANUAL = "moved by hand"
#: Default bounds of the planned region: flange travel from the start (m), view angle (rad).
DEFAULT_MAX_TRAVEL_M = 0.3
DEFAULT_MAX_TILT_RAD = math.radians(40.0)


class StartViewError(BadInputError):
    """The frame at the start pose cannot start a calibration; nothing moved."""


@dataclass(frozen=True)
class Region:
    """Where the located plan may go (SI units).

    Attributes:
        max_travel_m: the flange stays within a box of this half-size around the start (base frame).
        max_tilt_rad: the largest view angle (line of sight against the board's normal).
        workspace_min_m, workspace_max_m: ``(3,)`` a cell file's workspace box (base frame), or None.
        floor_z_m: a cell file's floor height (base frame), or None.
        probe_rotation_rad, probe_translation_m: the probe's bounds from the start.
    """

    max_travel_m: float = DEFAULT_MAX_TRAVEL_M
    max_tilt_rad: float = DEFAULT_MAX_TILT_RAD
    workspace_min_m: tuple | None = None
    workspace_max_m: tuple | None = None
    floor_z_m: float | None = None
    probe_rotation_rad: float = PROBE_CAP_ROTATION_RAD
    probe_translation_m: float = PROBE_CAP_TRANSLATION_M

    def __post_init__(self):
        check_bounds(self.probe_rotation_rad, self.probe_translation_m)
        if not (math.isfinite(self.max_travel_m) and self.max_travel_m > 0):
            raise BadInputError(f"--max-travel-m {self.max_travel_m!r} must be a positive number of metres")
        if not (math.radians(15) <= self.max_tilt_rad < math.radians(85)):
            raise BadInputError(f"--max-view-angle-deg {math.degrees(self.max_tilt_rad):g} (max_tilt_deg in a cell "
                                "file) must be between 15 and 85 deg")

    def to_dict(self) -> dict:
        return {
            "max_travel_m": self.max_travel_m, "max_tilt_rad": self.max_tilt_rad,
            "workspace_min_m": None if self.workspace_min_m is None else list(self.workspace_min_m),
            "workspace_max_m": None if self.workspace_max_m is None else list(self.workspace_max_m),
            "floor_z_m": self.floor_z_m, "probe_rotation_rad": self.probe_rotation_rad,
            "probe_translation_m": self.probe_translation_m,
        }

    @classmethod
    def from_dict(cls, data: dict) -> Region:
        values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}
        return cls(**values)


def check_start(arm, camera, target, intrinsics, thresholds: QualityThresholds = QualityThresholds()):
    """The start: ``(gripper2base (4, 4), target2cam (4, 4))`` where the user jogged the arm.

    Raises:
        StartViewError: the board is not seen whole, is too far or is seen edge-on (one line
            saying what to do); nothing has moved.
    """
    start = check_transform(arm.read_pose(), "start pose")
    frame = camera.grab()
    measured = measure_frame("start", frame.image, TargetDetector(target), intrinsics, thresholds)
    problem = start_view_problem(measured, target, intrinsics)
    if problem is not None:
        raise StartViewError(f"{problem}; nothing moved")
    return start, measured.pose.target2cam


def measured_stations(session: Session, indices) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """``(gripper2base, target2cam, indices)`` of the ok stations among ``indices``, in order."""
    latest = session.latest()
    ok = [i for i in indices if latest.get(i, {}).get("status") == "ok"]
    g = np.array([latest[i]["gripper2base"] for i in ok], dtype=float).reshape(-1, 4, 4)
    c = np.array([latest[i]["target2cam"] for i in ok], dtype=float).reshape(-1, 4, 4)
    return g, c, ok


def _checked(arm, stations: np.ndarray, what: str) -> None:
    problems = arm.check_plan(stations)
    if problems:
        raise BadInputError(f"the {what} cannot be taken from this start, nothing moved: " + "; ".join(problems[:3])
                            + ": jog the arm to a start with more room around it")


def run_probe(
    arm,
    camera,
    session: Session,
    target,
    intrinsics,
    setup: str,
    start: np.ndarray,
    start_target2cam: np.ndarray,
    region: Region,
    *,
    guess=None,
    thresholds: QualityThresholds = QualityThresholds(),
    on_station: Callable[[StationOutcome], None] | None = None,
    step: Callable[[str], None] = lambda line: None,
) -> tuple[ProbeEstimate, np.ndarray]:
    """Take the probe into ``session`` (stations 0.., the start first) and estimate X and Y from it.

    Returns the estimate and the probe's stations ``(K, 4, 4)`` (commanded ``gripper2base``), in
    the session's order. Stations already in the session (a resumed run) are not taken again.
    """
    if arm.pan_tilt is not None:
        return _run_pan_tilt_probe(arm, camera, session, target, intrinsics, setup, start, region, guess,
                                   thresholds, on_station, step)
    centre = pattern_corners(target).mean(axis=0)
    stations = start[None].copy()
    if guess is None:
        stations = np.concatenate([stations, translation_probe(start, setup, region.probe_translation_m)])
        _checked(arm, stations, "probe")
        step(f"probe: {len(stations) - 1} translations of the flange, up to "
             f"{region.probe_translation_m * 1e3:.0f} mm from the start")
        acquire(arm, camera, stations, session, target, thresholds, on_station, intrinsics)
        g, c, ok = measured_stations(session, range(len(stations)))
        if len(ok) < 4 or ok[0] != 0:
            raise DegenerateMotionError(
                f"the probe saw the board at {len(ok)} of {len(stations)} translation stations: jog the arm so the "
                "board sits in the middle of the image, with room to move around it, and start again")
        rotation_x, _ = rotation_from_translations(g, c, setup)
    else:
        rotation_x = check_transform(guess, "--guess")[:3, :3]
    turns = rotation_probe(start, start_target2cam, rotation_x, setup, region.probe_rotation_rad,
                           region.probe_translation_m, target_centre_in_target=centre)
    stations = np.concatenate([stations, turns])
    _checked(arm, stations, "probe")
    step(f"probe: {len(turns)} turns about the board, up to {math.degrees(region.probe_rotation_rad):.0f} deg and "
         f"{region.probe_translation_m * 1e3:.0f} mm from the start")
    return _take_and_estimate(arm, camera, session, target, intrinsics, setup, stations, guess, thresholds,
                              on_station, "jog the arm")


def _take_and_estimate(arm, camera, session, target, intrinsics, setup, stations, guess, thresholds, on_station,
                       jog: str) -> tuple[ProbeEstimate, np.ndarray]:
    """Take the probe's last stage (checked already) and estimate X and Y from every probe station
    the session holds; ``jog`` is what the user moves to a clearer start (the arm, the unit)."""
    acquire(arm, camera, stations, session, target, thresholds, on_station, intrinsics)
    g, c, ok = measured_stations(session, range(len(stations)))
    if not ok or ok[0] != 0:
        raise DegenerateMotionError(f"the start station was not measured: {jog} to a clear view and start again")
    estimate = estimate_from_probe(g, c, setup, guess=guess)
    try:
        other = estimate_from_probe(g, c, other_setup(setup))
    except (DegenerateMotionError, BadInputError):
        other = None
    _check_fit(estimate, setup, other)
    return estimate, stations


def pan_tilt_probe(kinematics, start: np.ndarray, region: Region) -> np.ndarray:
    """A pan-tilt unit's probe ``(K, 4, 4)``: the start, then each joint alone and both together
    turned by up to the probe's rotation bound, within the joint limits.

    One joint alone turns about one axis (pan: the base's; tilt: the plate's at that pan), so its
    motions are coaxial; both together give the non-parallel axes that determine X (Chen 1991,
    Sec. 5). A combined turn rotates by about sqrt(2) times each joint's, so each joint then turns
    ``1 / sqrt(2)`` as far, and the bound holds.
    """
    joints, _, _ = kinematics.joints(start)
    pan0, tilt0 = (float(v) for v in joints)
    step = 0.98 * region.probe_rotation_rad
    offsets = [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)]
    offsets += [(a * step / math.sqrt(2), b * step / math.sqrt(2)) for a, b in ((1, 1), (-1, -1), (1, -1), (-1, 1))]
    (pan_lo, pan_hi), (tilt_lo, tilt_hi) = (limits for _, limits in kinematics.joint_limits)
    stations = [start]
    for d_pan, d_tilt in offsets:
        pan, tilt = pan0 + d_pan, tilt0 + d_tilt
        if pan_lo <= pan <= pan_hi and tilt_lo <= tilt <= tilt_hi:
            stations.append(kinematics.gripper2base(pan, tilt))
    stations = np.array(stations)
    return check_probe_bounds(start, stations, region.probe_rotation_rad, region.probe_translation_m)


def _run_pan_tilt_probe(arm, camera, session, target, intrinsics, setup, start, region, guess, thresholds,
                        on_station, step):
    """:func:`run_probe` for a pan-tilt unit: no translations (two joints cannot make one), turns of
    each joint and of both; says what two joints cannot determine."""
    for line in pan_tilt_limitations(setup):
        step(f"note: {line}")
    stations = pan_tilt_probe(arm.pan_tilt, start, region)
    _checked(arm, stations, "probe")
    step(f"probe: {len(stations) - 1} turns of the pan and tilt joints, up to "
         f"{math.degrees(region.probe_rotation_rad):.0f} deg from where the unit stands")
    return _take_and_estimate(arm, camera, session, target, intrinsics, setup, stations, guess, thresholds,
                              on_station, "turn the unit")


#: A probe whose stations miss one hand-eye transform by more than this RMS (rad, m) is refused.
PROBE_MAX_RESIDUAL_RAD = 5e-3
PROBE_MAX_RESIDUAL_M = 3e-3
#: ... or whose misfit is above these (rad, m) and this many times what the other setup leaves.
PROBE_SETUP_MIN_RAD = 1e-3
PROBE_SETUP_MIN_M = 0.5e-3
PROBE_SETUP_RATIO = 5.0


def _residual_rms(estimate: ProbeEstimate) -> tuple[float, float]:
    return (float(np.sqrt(np.mean(np.square(estimate.residual_rotation_rad)))),
            float(np.sqrt(np.mean(np.square(estimate.residual_translation_m)))))


def _check_fit(estimate: ProbeEstimate, setup: str, other: ProbeEstimate | None = None) -> None:
    """Refuse a probe that no single X explains (the wrong setup, square size or intrinsics), or
    that the other setup explains far better: a probe's small motions can leave the wrong setup's
    misfit under the limits (measured: 1.4 mm against 0.03 mm as the other setup, two stations of
    13 screened out as outliers)."""
    rot, trans = _residual_rms(estimate)
    better = None
    if other is not None:
        other_rot, other_trans = _residual_rms(other)
        if (trans > PROBE_SETUP_MIN_M and other_trans * PROBE_SETUP_RATIO < trans) or \
                (rot > PROBE_SETUP_MIN_RAD and other_rot * PROBE_SETUP_RATIO < rot):
            better = f"; as {other_setup(setup)}: {other_rot * 1e3:.1f} mrad, {other_trans * 1e3:.2f} mm"
    if rot > PROBE_MAX_RESIDUAL_RAD or trans > PROBE_MAX_RESIDUAL_M or better:
        raise BadInputError(
            f"the probe's stations do not fit one {estimate.frames} "
            f"(RMS {rot * 1e3:.1f} mrad, {trans * 1e3:.1f} mm off{better or ''}): "
            f"check --setup (is the cell {other_setup(setup)}?), the target spec's square size and the intrinsics; "
            "nothing more moved")


def _constraints(region: Region, start: np.ndarray, distance_m: float, arm_model: str | None) -> Constraints:
    """The planner's constraints for a located cell: the region around the start, the distance of
    the start view (the planner keeps the camera 0.8-1.3 times as far), and the arm's joint
    solutions when the driver knows its model (else the arm's own check decides)."""
    position = start[:3, 3]
    lo, hi = position - region.max_travel_m, position + region.max_travel_m
    if region.workspace_min_m is not None:
        lo = np.maximum(lo, region.workspace_min_m)
    if region.workspace_max_m is not None:
        hi = np.minimum(hi, region.workspace_max_m)
    if np.any(lo >= hi):
        raise BadInputError("the start lies outside the cell file's workspace box: jog the arm inside it")
    return Constraints(
        min_distance_m=0.8 * distance_m, max_distance_m=1.3 * distance_m,
        max_view_angle_rad=region.max_tilt_rad,
        workspace_min_m=tuple(float(v) for v in lo), workspace_max_m=tuple(float(v) for v in hi),
        floor_z_m=region.floor_z_m, floor_clearance_m=0.02 if region.floor_z_m is not None else 0.0,
        arm_kinematics=arm_model,
    )


def plan_for_cell(arm, estimate: ProbeEstimate, start: np.ndarray, start_target2cam: np.ndarray, n_stations: int,
                  target, intrinsics, setup: str, region: Region,
                  step: Callable[[str], None] = lambda line: None,
                  accuracy: tuple[float, float] | None = None) -> tuple[Plan, list[str]]:
    """A plan of up to ``n_stations`` for the located cell, every station checked on the arm.

    ``accuracy`` ``(rotation_rad, translation_m)``: instead of ``n_stations``, the fewest stations
    whose predicted bound meets both (:func:`hecal.planning.plans.make_plan`).

    Returns the plan and a warning per station the arm refused (left out). Raises
    :class:`DegenerateMotionError` when what is left cannot determine X.
    """
    how_many = (f"the fewest stations that meet {accuracy[0] * 1e3:.3g} mrad, {accuracy[1] * 1e3:.3g} mm"
                if accuracy is not None else f"{n_stations} stations")
    centre = pattern_corners(target).mean(axis=0)
    distance = float(np.linalg.norm(start_target2cam[:3, :3] @ centre + start_target2cam[:3, 3]))
    if arm.pan_tilt is not None:
        step(f"planning {how_many} for the pan-tilt unit (camera {distance:.2f} m from the board)")
        kinematics = arm.pan_tilt
        request = PlanRequest(n_stations, setup, estimate.hand_eye, estimate.fixed, target, intrinsics,
                              constraints=pan_tilt_constraints(kinematics.model, distance),
                              distance_m=distance, device=PAN_TILT, pan_tilt=kinematics)
        plan = make_plan(request, accuracy=accuracy, on_progress=step if accuracy is not None else None)
    else:
        step(f"planning {how_many} around the start (camera {distance:.2f} m from the board, flange "
             f"within {region.max_travel_m * 1e3:.0f} mm, views within {math.degrees(region.max_tilt_rad):.0f} deg)")
        plan = None
        for arm_model in dict.fromkeys([arm.arm_model, None]):  # the arm's joint solutions if known, else its check
            try:
                plan = default_plan(n_stations, setup, estimate.hand_eye, estimate.fixed, target, intrinsics,
                                    distance_m=distance, constraints=_constraints(region, start, distance, arm_model),
                                    accuracy=accuracy, on_progress=step if accuracy is not None else None)
                break
            except BadInputError as exc:
                if arm_model is None:
                    raise
                step(f"planning again without the {arm_model}'s joint model ({exc}); the arm checks every station")
    step(f"checking the plan's {len(plan)} stations on the arm before the first motion")
    return leave_out_refused(arm, plan)


def leave_out_refused(arm, plan: Plan) -> tuple[Plan, list[str]]:
    """The plan without the stations the arm refuses (its own check: a UR's inverse kinematics and
    safety limits), and a warning for each; refused when what is left cannot determine X.

    For plans made for this cell from estimates (located, or a plan re-anchored here): their
    stations come from a model of the arm that may not be this arm's, so a refused station is
    left out rather than ending the run.
    """
    problems = arm.check_plan(plan.gripper2base)
    warnings = []
    if problems:
        refused = sorted({int(p.split(":")[0].split()[-1]) for p in problems if p.startswith("station ")})
        keep = [k for k in range(len(plan)) if k not in refused]
        warnings = [f"planned {p}: left out" for p in problems]
        plan = subset_plan(plan, keep)
        if len(plan) < 3:
            raise DegenerateMotionError(f"the arm refuses {len(refused)} of the planned stations ({problems[0]}): "
                                        "jog the arm to a start with more room around it, or lower --max-travel-m")
    verdict = analyze(plan.gripper2base, invert(robot_side(plan.gripper2base, plan.setup)), plan.setup)
    if not verdict.determined:
        raise DegenerateMotionError(f"the plan for this cell cannot determine the answer: {verdict.message}", verdict)
    return plan, warnings


def subset_plan(plan: Plan, keep: list[int]) -> Plan:
    """The plan with only the stations ``keep`` (pairs dropped: the solver chooses its own)."""
    return Plan(
        plan.gripper2base[keep], plan.cam2target[keep], plan.setup, plan.device,
        None if plan.joints_rad is None else plan.joints_rad[keep], None,
        [plan.station_names[k] for k in keep], plan.made_for, plan.constraints, plan.predicted, plan.travel,
    )


def with_probe(plan: Plan, probe_stations: np.ndarray) -> Plan:
    """The session's whole station list: the probe's stations (named ``probe-NN``) then the plan's."""
    names = [f"probe-{k:02d}" for k in range(len(probe_stations))] + list(plan.station_names)
    g = np.concatenate([probe_stations, plan.gripper2base])
    views = np.concatenate([np.full_like(probe_stations, np.nan), plan.cam2target])
    return Plan(g, views, plan.setup, plan.device, None, None, names, plan.made_for, plan.constraints,
                plan.predicted, plan.travel)


def save_session_plan(session: Session, plan: Plan) -> None:
    session.write_result(plan_document(plan, relative=False), PLAN_FILE)


def load_session_plan(session: Session) -> Plan | None:
    """The located plan saved in the session folder, or None when the run stopped before planning."""
    path = session.directory / PLAN_FILE
    if not path.is_file():
        return None
    from hecal.fileio import read_json_file

    data = read_json_file(path, "a plan (JSON)", "run the session again", advice=": the session's plan is damaged")
    return plan_from_dict(data, str(path))
