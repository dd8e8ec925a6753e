"""``hecal handeye --manual``: stations taken where a person moves the arm; hecal commands no motion.

The person moves the arm by hand (the arm's teach mode, freedrive, where the driver has one and the
user says yes on a real arm) or from the pendant. hecal watches the camera and the flange pose
(:func:`hecal.jobs.view.look`); a station is taken when the flange has been still for ``still_s``
(within :data:`STILL_M`, :data:`STILL_RAD`), the board is seen whole and usable (the start-view
check of :func:`hecal.vision.frames.start_view_verdict`, the quality thresholds), and the view
differs from every station taken (:data:`MIN_GAP_M` or :data:`MIN_GAP_RAD`). Each station is
told with a terminal bell and a line (and a beep on the live page), then:

* Chen's analysis of the stations so far (:func:`hecal.calibration.analysis.analyze`): whether
  they determine X yet, and if not, why;
* the predicted accuracy so far, the planner's bound of these stations
  (:func:`hecal.planning.guidance.predicted_bound`) under the hand-eye estimate (Tsai & Lenz's
  solve of the stations once they determine X; before that a guess);
* the next best view (:func:`hecal.planning.guidance.next_view`, checked on the arm), in words
  (:func:`hecal.planning.guidance.instruction`), and on the live page as a picture: the outline
  where the board will appear in the image from there.

It ends when ``accuracy`` is met (the bound within both figures and X determined), or at
``stations``, and then solves the session as ``hecal handeye`` does. The session folder is the
same format (``plan: moved by hand`` in ``session.yaml``), so ``hecal handeye --resume``, ``hecal
solve``, ``hecal report`` and ``hecal check`` take it.

Frames and units: ``gripper2base`` (4, 4) m in the robot base frame, ``target2cam`` (4, 4) m;
times in seconds.
"""

from __future__ import annotations

import math
import shlex
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hecal.acquisition.acquire import record_station
from hecal.acquisition.devices import open_arm, open_camera
from hecal.acquisition.session import Session
from hecal.calibration.analysis import analyze
from hecal.errors import BadInputError, HecalError
from hecal.geometry.motions import EYE_IN_HAND, check_setup
from hecal.geometry.se3 import invert, transform_distance
from hecal.jobs.handeye import (
    HandeyeRun,
    _camera_warnings,
    _check_frame_size,
    _from_session,
    _intrinsics_dict,
    check_method,
    session_method,
    solve_session,
)
from hecal.jobs.locate import MANUAL
from hecal.jobs.view import VIEW_RATE_HZ, look, resolve_target_and_intrinsics, show
from hecal.outputs.live import LivePage
from hecal.planning.guidance import camera_motion, instruction, next_view, predicted_bound
from hecal.planning.optimiser import MAX_STATIONS
from hecal.planning.views import pattern_corners, project_camera_points
from hecal.vision.detect import TargetDetector
from hecal.vision.pose import QualityThresholds

#: The flange counts as still when every pose read over ``still_s`` is within these of the last (m, rad).
STILL_M, STILL_RAD = 1e-3, 2e-3
DEFAULT_STILL_S = 1.0
#: The most stations a session taken by hand holds when no number is given.
DEFAULT_STATIONS = 12
#: A station is taken only where the view differs from every station taken by one of these (m, rad).
MIN_GAP_M, MIN_GAP_RAD = 0.02, math.radians(4.0)
TEACH_QUESTION = ("Put the arm in teach mode (freedrive) so that it can be moved by hand? hecal itself commands "
                  "no motion")
BELL = "\a"


def _estimate(g: np.ndarray, c: np.ndarray, setup: str, guess):
    """``(X, Y, analysis)``: Tsai & Lenz's X and Y of the stations ``(N, 4, 4)`` when they determine
    X, else the guess (``guess``, or the camera at the flange) and the Y it gives at station 0."""
    from hecal.calibration.pipeline import calibrate

    analysis = analyze(g, c, setup) if len(g) >= 2 else None
    if analysis is not None and analysis.determined and len(g) >= 3:
        try:
            result = calibrate(g, c, setup=setup, method="tsai", reject_outliers=False)
            return result.transform, result.fixed, analysis
        except HecalError:
            pass
    x = np.eye(4) if guess is None else guess
    return x, g[0] @ x @ c[0], analysis  # target2base = gripper2base @ cam2gripper @ target2cam


def run_manual(
    out_dir,
    *,
    robot: str | None = None,
    camera: str | None = None,
    setup: str | None = None,
    stations: int | None = None,
    accuracy: tuple[float, float] | None = None,
    method: str | None = None,
    target=None,
    intrinsics=None,
    guess=None,
    resume: bool = False,
    ask: Callable[[str], bool] | None = None,
    on_step: Callable[[str], None] | None = None,
    page: LivePage | None = None,
    still_s: float = DEFAULT_STILL_S,
    rate_hz: float = VIEW_RATE_HZ,
    thresholds: QualityThresholds = QualityThresholds(),
    force: bool = False,
    uri_sources: dict | None = None,
) -> HandeyeRun:
    """Take stations where the arm is moved by hand into ``out_dir``, then solve (see the module docstring).

    Args:
        stations: the most stations the session holds (3 to 200; default 12, on a resume the recorded
            number); with ``accuracy`` the run ends sooner once it is met.
        accuracy: ``(rotation_rad, translation_m)``: end when the predicted bound meets both.
        ask: ``ask(question) -> bool``, asked before teach mode is entered (a no: the arm is moved
            from its pendant instead), never skipped by a flag; the simulated arm, which no hand can
            move, is refused before anything is asked.
        page: a live page to show every frame, the next view and the progress on.
        still_s: how long the flange must be still before a station is taken (s).
    """
    step = on_step or (lambda line: None)
    if setup is not None:
        check_setup(setup)
    if method is not None:
        check_method(method)
    if stations is not None and not 3 <= stations <= MAX_STATIONS:
        raise BadInputError(f"--stations {stations}: give from 3 to {MAX_STATIONS} (the most stations to take by hand)")
    if not (math.isfinite(still_s) and 0.1 <= still_s <= 30):
        raise BadInputError(f"--still-s {still_s:g}: give how long the arm must be still before a station, 0.1 to 30 s")
    out_dir = Path(out_dir)
    recorded = {}
    if resume:
        robot, camera, _, target, intrinsics, setup, recorded = _from_session(
            out_dir, robot, camera, None, target, intrinsics, setup, force,
            {"robot": "--robot", "camera": "--camera"} | dict(uri_sources or {}))
        if recorded and recorded.get("plan") != MANUAL:
            raise BadInputError(f"the session in {out_dir} was not taken by hand: carry it on with hecal handeye "
                                f"--resume --output {shlex.quote(str(out_dir))} (without --manual)")
        if recorded:
            method = method or session_method(recorded, out_dir)
            stations = stations or int(recorded.get("stations", DEFAULT_STATIONS))  # a new --stations raises it
            if accuracy is None and recorded.get("accuracy") is not None:
                accuracy = tuple(float(v) for v in recorded["accuracy"])
    else:
        Session.check_new(out_dir)
    setup, stations = setup or EYE_IN_HAND, stations or DEFAULT_STATIONS
    if setup != EYE_IN_HAND:
        raise BadInputError("--manual guides an eye-in-hand cell (the camera on the flange, its moves told in the "
                            "camera's own directions); calibrate a fixed camera with a plan (hecal handeye --setup "
                            "eye-to-hand), or from recorded images (hecal solve --images)")
    if robot is None or camera is None:
        raise BadInputError("--manual needs --robot URI and --camera URI: the arm whose pose is read and the camera")
    with open_arm(robot) as arm, open_camera(camera) as cam:
        if arm.world is not None:
            raise BadInputError(f"{robot} is the simulated arm, which no hand can move: try --manual against the fake "
                                "UR controller (python -m hecal.fakes.ur_controller, see the guide), or a real arm")
        target, intrinsics = resolve_target_and_intrinsics(cam, target, intrinsics)
        _check_frame_size(cam, intrinsics)
        metadata = {
            "kind": "cell", "robot": robot, "camera": camera, "setup": setup, "method": method or "ml",
            "target": target.to_dict(), "intrinsics": _intrinsics_dict(intrinsics), "plan": MANUAL,
            "stations": stations, "thresholds": thresholds.to_dict(), **_camera_warnings(cam, step),
        }
        if accuracy is not None:
            metadata["accuracy"] = [float(v) for v in accuracy]
        teach = arm.can_teach and ask is not None and ask(TEACH_QUESTION)  # a real arm: only after a yes
        with Session.create(out_dir, metadata, resume=resume, force=force) as session:
            if teach:
                arm.set_teach_mode(True)
                step("teach mode: move the arm by hand; hecal commands no motion")
            else:
                step("move the arm from its pendant (or by hand): hecal commands no motion")
            try:
                taken = _take_stations(arm, cam, session, target, intrinsics, setup, stations, accuracy, guess,
                                       thresholds, step, page, still_s, rate_hz)
            finally:
                if teach:
                    try:
                        arm.set_teach_mode(False)
                    except HecalError as exc:  # the run's own error, if any, is the one to tell
                        step(f"warning: leaving teach mode failed ({exc}): end it on the pendant")
            step(f"solving and verifying on {len(session.pose_pairs())} stations taken by hand")
            run = solve_session(session, method)
    return HandeyeRun(run.result, out_dir, taken, list(session.warnings))


class _Guide:
    """What is known after the stations so far: the estimate, Chen's verdict, the bound, the next view."""

    def __init__(self, setup: str, target, intrinsics, guess, arm):
        self.setup, self.target, self.intrinsics, self.guess, self.arm = setup, target, intrinsics, guess, arm
        self.bound: tuple[float, float] | None = None
        self.analysis = None
        self.next = None

    def update(self, session: Session) -> None:
        pairs = session.pose_pairs() if session.ok_records() else None
        if pairs is None or len(pairs) == 0:
            self.next = None
            return
        g, c = pairs.gripper2base, pairs.target2cam
        x, y, self.analysis = _estimate(g, c, self.setup, self.guess)
        determined = self.analysis is not None and self.analysis.determined and len(g) >= 3
        self.bound = predicted_bound(g, invert(c), x, y, self.setup) if determined else None
        views = next_view(g, invert(c), x, y, self.setup, self.target, self.intrinsics,
                          refused=lambda flange: self.arm.check_station(flange) is not None)
        self.next = views[0] if views else None

    def met(self, accuracy) -> bool:
        return accuracy is not None and self.bound is not None and \
            self.bound[0] <= accuracy[0] and self.bound[1] <= accuracy[1]

    def bound_text(self, accuracy) -> str:
        goal = "" if accuracy is None else f" (goal {accuracy[0] * 1e3:.3g} mrad, {accuracy[1] * 1e3:.3g} mm)"
        if self.bound is None:
            return "not yet: the stations do not determine X" + goal
        return f"{self.bound[0] * 1e3:.2f} mrad, {self.bound[1] * 1e3:.2f} mm{goal}"


def _still(history: deque, still_s: float) -> bool:
    """Whether the poses read over the last ``still_s`` all lie within the stillness tolerance of the last."""
    if len(history) < 2 or history[-1][0] - history[0][0] < still_s:
        return False
    last = history[-1][1]
    recent = np.stack([pose for t, pose in history if history[-1][0] - t <= still_s])
    rotation, translation = transform_distance(recent, last[None])
    return bool(rotation.max() <= STILL_RAD and translation.max() <= STILL_M)


def _take_stations(arm, cam, session: Session, target, intrinsics, setup, stations, accuracy, guess, thresholds,
                   step, page, still_s, rate_hz) -> list:
    detector = TargetDetector(target)
    guide = _Guide(setup, target, intrinsics, guess, arm)
    finished = sorted(session.finished_indices())
    index = finished[-1] + 1 if finished else 0
    outcomes = []
    tell_next = False  # a resumed run tells the next view from where the camera is, once it sees the board
    if session.ok_records():
        guide.update(session)
        step(f"{len(session.ok_records())} station(s) taken already; predicted accuracy so far: "
             f"{guide.bound_text(accuracy)}")
        tell_next = guide.next is not None
    else:
        step("move the arm to where the camera sees the whole board, and hold it still")
    history: deque = deque()
    told = None
    period = 1.0 / rate_hz
    while len(session.ok_records()) < stations and not guide.met(accuracy):
        started = time.monotonic()
        seen = look(cam, detector, intrinsics, thresholds, arm)
        history.append((started, seen.gripper2base))
        while history and started - history[0][0] > 2 * still_s:
            history.popleft()
        if page is not None:
            show(page, seen, target.feature_count, _outline(guide, target, intrinsics))
            _show_next(page, guide, seen, len(session.ok_records()), stations, accuracy)
        if tell_next and seen.measured.pose is not None:
            step(f"next: {instruction(camera_motion(seen.measured.pose.target2cam, guide.next.cam2target))} (then "
                 "hold still)")
            tell_next = False
        why = _why_not_take(seen, session, history, still_s)
        if why is None:
            joints = arm.read_joints()
            outcome = record_station(session, index, seen.image, seen.gripper2base, joints, detector, intrinsics,
                                     thresholds, measured=seen.measured)
            outcome.total = stations
            outcomes.append(outcome)
            index += 1
            history.clear()
            taken = len(session.ok_records())
            line = (f"{BELL}station {taken} taken ({outcome.features} features, PnP RMS {outcome.rms_px:.2f} px)")
            step(line)
            if page is not None:
                page.say(line.lstrip(BELL), beep=True)
            guide.update(session)
            if page is not None:
                _show_next(page, guide, seen, taken, stations, accuracy)
            for text in _after_station(guide, seen, accuracy, last=taken >= stations):
                step(text)
                if page is not None:
                    page.say(text)
            told = None
        elif why != told and why.startswith("the arm is still"):
            step(why)  # once per reason: a person holding still learns why nothing is taken
            told = why
        rest = period - (time.monotonic() - started)
        if rest > 0:
            time.sleep(rest)
    if guide.met(accuracy):
        step(f"the predicted accuracy {guide.bound_text(None)} meets the goal "
             f"{accuracy[0] * 1e3:.3g} mrad, {accuracy[1] * 1e3:.3g} mm")
    elif accuracy is not None:
        more = min(MAX_STATIONS, stations + 6)
        step(f"warning: {stations} stations taken, and the predicted accuracy {guide.bound_text(accuracy)} does not "
             f"meet the goal yet: take more with hecal handeye --resume --output {shlex.quote(str(session.directory))} "
             f"--stations {more}, or accept it")
    return outcomes


def _why_not_take(seen, session: Session, history: deque, still_s: float) -> str | None:
    """None when the look is a station to take, else why not."""
    if not _still(history, still_s):
        return "moving"
    if not seen.ready:
        return f"the arm is still, but no station is taken: {seen.verdict}"
    if not seen.measured.usable:
        return f"the arm is still, but the view is not usable: {seen.measured.rejected}"
    view = invert(seen.measured.pose.target2cam)
    for record in session.ok_records():
        rotation, translation = transform_distance(invert(np.asarray(record["target2cam"], dtype=float)), view)
        if rotation < MIN_GAP_RAD and translation < MIN_GAP_M:
            return (f"the arm is still, but this view is the one of station {record['index']}: move on to a new view "
                    "of the board")
    return None


def _after_station(guide: _Guide, seen, accuracy, last: bool) -> list[str]:
    """What to tell after a station: Chen's verdict when X is not determined yet, the predicted
    accuracy, and (unless the run ends: the goal met, or the ``last`` station) the next view."""
    lines = []
    analysis = guide.analysis
    if analysis is not None and not analysis.determined:
        lines.append(f"the stations so far cannot determine X yet: {analysis.message}")
    lines.append(f"predicted accuracy so far: {guide.bound_text(accuracy)}")
    if guide.met(accuracy) or last:
        return lines
    if guide.next is None:
        lines.append("next: no planned view keeps the whole board in the image from here: move the camera to "
                     "another view of it, turned about another axis")
    else:
        motion = camera_motion(seen.measured.pose.target2cam, guide.next.cam2target)
        with_it = "" if guide.bound is None else (f"; predicted accuracy with it {guide.next.bound_rad * 1e3:.2f} "
                                                  f"mrad, {guide.next.bound_m * 1e3:.2f} mm")
        lines.append(f"next: {instruction(motion)} (then hold still{with_it})")
    return lines


def _outline(guide: _Guide, target, intrinsics) -> np.ndarray | None:
    """``(4, 2)`` px: the board's outer corners as the camera will see them from the next view (the
    picture of it on the page: move until the board fills the outline), or None."""
    if guide.next is None:
        return None
    target2cam = invert(guide.next.cam2target)
    corners = pattern_corners(target) @ target2cam[:3, :3].T + target2cam[:3, 3]
    return project_camera_points(intrinsics, corners)


def _show_next(page: LivePage, guide: _Guide, seen, taken: int, stations: int, accuracy) -> None:
    """The page's panel: stations taken, the predicted accuracy, the way to the next view from where the camera is."""
    way = None
    if guide.next is not None and seen.measured.pose is not None:
        way = instruction(camera_motion(seen.measured.pose.target2cam, guide.next.cam2target))
    elif guide.next is None and taken:
        way = "a new view of the board, turned about another axis"
    page.update(**{"stations taken": f"{taken} of at most {stations}",
                   "predicted accuracy": guide.bound_text(accuracy) if taken else None,
                   "next view": way})
