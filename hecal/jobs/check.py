"""``hecal check``: is a stored calibration still valid on its cell?

:func:`run_check` reads a stored result (``DIR/result.json``, or a result file and the session
folder it was solved from), chooses K of the session's stations that tell a camera move from a
board move (:func:`hecal.calibration.drift.choose_stations`), drives the cell back to them, measures
the target at each, and runs the revisit test (:func:`hecal.calibration.drift.drift_test`). The
answer is appended to ``DIR/checks.jsonl`` (one JSON line per check: time, figures, verdict, what
moved); the check's own frames and records are a session folder of their own,
``DIR/checks/check-<UTC time>/``.

Consent and safety as ``hecal handeye``: the stations are checked on the controller before the
first motion (:meth:`~hecal.acquisition.devices.Arm.check_plan`), the arm moves without a question
only when the opened driver is the simulator, moves are capped by the driver's limits, and any
error or Ctrl-C stops the arm (:func:`hecal.acquisition.acquire.acquire`).
"""

from __future__ import annotations

import hashlib
import shlex
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from urllib.parse import urlencode

import numpy as np

from hecal.acquisition.acquire import StationOutcome, acquire
from hecal.acquisition.checks import CHECKS_DIR, append_check, checks_so_far
from hecal.acquisition.devices import open_arm, open_camera, parse_uri, same_device
from hecal.acquisition.session import SESSION_FILE, Session, is_session, utc_now
from hecal.calibration.drift import (
    FAIL,
    choose_stations,
    drift_test,
    predicted_target2cam,
    probe_test,
    revisit_noise,
)
from hecal.calibration.noise_choice import PoseNoise
from hecal.calibration.solvers.ml import refine_ml
from hecal.calibration.verify import reprojection_px
from hecal.errors import BadInputError, BadInputFileError, HecalError
from hecal.fileio import read_json_file
from hecal.geometry.motions import SETUPS, robot_side
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import (
    check_transform,
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    transform_from_pose_vector,
)
from hecal.jobs.handeye import MOVE_QUESTION, PROBE_QUESTION, _ask, _check_frame_size, refuse_real_devices
from hecal.jobs.locate import LOCATED, check_start, load_session_plan
from hecal.planning.plans import Plan, plan_from_dict
from hecal.planning.probe import (
    PROBE_CAP_ROTATION_RAD,
    PROBE_CAP_TRANSLATION_M,
    check_bounds,
    rotation_probe,
    translation_probe,
)
from hecal.planning.views import pattern_corners
from hecal.vision.pose import QualityThresholds
from hecal.vision.targets import load_target

#: Stations a check revisits by default.
DEFAULT_STATIONS = 4


@dataclass
class StoredResult:
    """A stored result and the session it was solved from (:func:`stored_result`).

    Attributes:
        path: the result file; session_dir: the session folder; data: the result as read.
        setup, x, y: its setup, X and far side ``(4, 4)``; noise: its noise model (the robot part
            is used); digest: the first 12 hex digits of the file's SHA-256 (which result a check tested).
    """

    path: Path
    session_dir: Path
    data: dict
    setup: str
    x: np.ndarray
    y: np.ndarray
    noise: NoiseModel | None
    digest: str


def stored_result(source, session_dir=None) -> StoredResult:
    """The result ``source`` names: a session folder (its ``result.json``) or a result file, in a
    session folder or with ``session_dir``; one line naming the file and what to do when it is not one."""
    source = Path(source)
    if not source.exists():
        raise BadInputFileError(f"{source}: no such session folder or result file: check the path")
    path = source / "result.json" if source.is_dir() else source
    if session_dir is None:
        session_dir = source if source.is_dir() else source.parent
    session_dir = Path(session_dir)
    if not is_session(session_dir):
        where = ("is not a hecal session folder" if source.is_dir() or session_dir != source.parent
                 else "is not in a hecal session folder")
        raise BadInputFileError(f"{source if source.is_dir() else path} {where}: a check revisits the stations of "
                                "the session that made the result: give that folder (hecal check DIR), or the "
                                "result with --session DIR")
    if not path.is_file():
        raise BadInputFileError(f"{path} not found: solve the session first "
                                f"(hecal solve {shlex.quote(str(session_dir))})")
    advice = f": solve the session again (hecal solve {shlex.quote(str(session_dir))} --force)"
    data = read_json_file(path, "a hecal result (JSON)", advice[2:], advice=advice)
    try:
        setup = data["setup"]
        if setup not in SETUPS:
            raise ValueError(f"setup {setup!r}")
        x = check_transform(data["transform"], "transform")
        y = check_transform(data["fixed_transform"]["transform"], "fixed_transform")
        noise = data.get("noise")
        noise = None if noise is None else NoiseModel(float(noise["robot_rotation_rad"]),
                                                      float(noise["robot_translation_m"]), 0.0, 0.0)
    except (KeyError, TypeError, ValueError, IndexError, HecalError) as exc:
        raise BadInputFileError(f"{path} is not a hecal result with a transform, its far side and a setup ({exc})"
                                f"{advice}") from None
    return StoredResult(path, session_dir, data, setup, x, y, noise, hashlib.sha256(path.read_bytes()).hexdigest()[:12])


@dataclass
class Recorded:
    """The session's stations the result used, as a check revisits them.

    Attributes:
        names: station names; commanded: ``(N, 4, 4)`` the flange pose each was commanded to (the
            plan's; the recorded pose where the session holds no plan); gripper2base, target2cam:
            ``(N, 4, 4)`` as recorded; camera_covariance: ``(N, 6, 6)`` their measured PnP covariance;
            pan_tilt: the session was recorded on a pan-tilt unit (two joints).
    """

    names: list
    commanded: np.ndarray
    gripper2base: np.ndarray
    target2cam: np.ndarray
    camera_covariance: np.ndarray
    pan_tilt: bool = False


def _session_plan(session: Session) -> Plan | None:
    meta = session.metadata
    if meta.get("plan") == LOCATED:
        return load_session_plan(session)
    if isinstance(meta.get("plan_document"), dict):
        return plan_from_dict(meta["plan_document"], f"{session.directory / SESSION_FILE}: plan_document")
    if isinstance(meta.get("plan"), list):
        poses = transform_from_pose_vector(np.asarray(meta["plan"], dtype=float))
        return Plan(poses, np.full_like(poses, np.nan), meta.get("setup", "eye-in-hand"))
    return None


def recorded_stations(session: Session, stored: StoredResult) -> Recorded:
    """The stations of ``session`` that ``stored`` used (all ok ones when it names none)."""
    pairs = session.pose_pairs()
    records = session.ok_records()
    camera = session.intrinsics()
    if camera is None:
        raise BadInputFileError(f"{session.directory / SESSION_FILE} holds no intrinsics: a check measures the "
                                "target in pixels; record the session with hecal handeye")
    used = [str(s) for s in stored.data.get("stations_used") or pairs.station_names]
    keep = [k for k, name in enumerate(pairs.station_names) if name in used]
    if not keep:
        raise BadInputFileError(f"{stored.path}: none of its stations is in {session.directory}: is it that "
                                "session's result?")
    plan = _session_plan(session)
    commanded = pairs.gripper2base.copy()
    if plan is not None:
        for k, record in enumerate(records):
            index = int(record["index"])
            if 0 <= index < len(plan.gripper2base):
                commanded[k] = plan.gripper2base[index]
    detections = session.detections()
    noise = PoseNoise.from_detections([detections[k] for k in keep], camera)
    joints = session.joints_rad()
    pan_tilt = bool(joints) and all(q is not None and len(q) == 2 for q in joints)
    return Recorded([pairs.station_names[k] for k in keep], commanded[keep], pairs.gripper2base[keep],
                    pairs.target2cam[keep], noise.covariance, pan_tilt)


def merged_uri(given: str | None, recorded: str | None) -> str | None:
    """The URI a check opens: the recorded one, with the options of ``given`` where it names the same
    scheme and place (``sim://?bump=camera:1mm`` on a session recorded with ``sim://?seed=3`` is
    ``sim://?seed=3&bump=camera:1mm``); ``given`` itself otherwise."""
    if given is None or recorded is None:
        return given or recorded
    a, b = parse_uri(recorded), parse_uri(given)
    if (a.scheme, a.location) != (b.scheme, b.location):
        return given
    options = {**a.options, **b.options}
    return f"{a.scheme}://{a.location}" + (f"?{urlencode(options, safe=':,@/')}" if options else "")


def _with_option(uri: str, name: str, value) -> str:
    parsed = parse_uri(uri)
    if name in parsed.options:
        return uri
    return uri + ("&" if "?" in uri else "?") + f"{name}={value}"


@dataclass
class CheckRun:
    """What :func:`run_check` did: the test (None when no station was measured), the line appended to
    ``checks.jsonl`` (as a dict), the check's folder and each station's outcome."""

    test: object
    entry: dict
    folder: Path
    outcomes: list


def probe_stations(start, start_target2cam, stored: StoredResult, target, max_rotation_rad: float,
                   max_translation_m: float) -> np.ndarray:
    """``(K, 4, 4)`` the probe of ``--from-here``: the start, the flange translated along the base axes
    and turned about the board's centre (:func:`hecal.planning.probe.translation_probe`,
    :func:`~hecal.planning.probe.rotation_probe`, with the stored X's rotation), every station within
    the bounds of the start (capped at 10 deg, 30 mm)."""
    shifts = translation_probe(start, stored.setup, max_translation_m)
    turns = rotation_probe(start, start_target2cam, stored.x[:3, :3], stored.setup, max_rotation_rad,
                           max_translation_m, target_centre_in_target=pattern_corners(target).mean(axis=0))
    return np.concatenate([np.asarray(start, dtype=float)[None], shifts, turns])


def run_check(source, *, robot: str | None = None, camera: str | None = None, stations: int = DEFAULT_STATIONS,
              dry_run: bool = False, session_dir=None, confirm: Callable | None = None,
              on_station: Callable[[StationOutcome, str], None] | None = None,
              on_step: Callable[[str], None] | None = None, uri_sources: dict | None = None,
              from_here: bool = False, probe_max_rad: float = PROBE_CAP_ROTATION_RAD,
              probe_max_m: float = PROBE_CAP_TRANSLATION_M,
              on_frame: Callable[[StationOutcome, Path], None] | None = None) -> CheckRun:
    """Revisit ``stations`` stations of the session that made the result ``source`` and test it.

    Args:
        source: a session folder (its ``result.json``) or a result file (in the session folder, or
            with ``session_dir``).
        robot, camera: driver URIs; default the session's own. A URI of the same device adds its
            options to the recorded ones (``sim://?bump=camera:1mm``); another cell is refused.
        dry_run: the simulated cell; only for a session recorded on it. Each dry-run check is the
            cell on another occasion (``sim://?run=N``: fresh noise, the same truth).
        confirm: ``confirm(plan, question)`` before the first motion on a real arm (``hecal handeye``'s).
        on_station: ``on_station(outcome, name)`` after each station (its
            :class:`~hecal.acquisition.acquire.StationOutcome` and its name in the session);
            on_step: one line as each step starts.
        uri_sources: where ``robot`` and ``camera`` came from, for the refusals' lines.
        from_here: instead of the session's stations, a short probe from where the arm stands
            (:func:`probe_stations`, at most ``probe_max_rad`` and ``probe_max_m`` from the start,
            asked as ``hecal handeye``'s probe): it tests the camera on the flange alone
            (:func:`hecal.calibration.drift.probe_test`).
        on_frame: ``on_frame(outcome, folder)`` after each station is recorded in the check's own
            session ``folder`` (its frame there), e.g. to show it on the live page.

    Raises:
        BadInputError / BadInputFileError: a source that is not a stored result of a session, a
            device of another cell, a station count out of range, stations the arm cannot reach
            (nothing moved); UserDeclinedError: no consent (nothing moved); driver errors (the arm
            stopped).
    """
    step = on_step or (lambda line: None)
    sources = {"robot": "--robot", "camera": "--camera"} | dict(uri_sources or {})
    stored = stored_result(source, session_dir)
    folder = stored.session_dir
    if dry_run:
        refuse_real_devices(robot, camera, sources)
    with Session.open(folder, readonly=True) as session:
        meta = dict(session.metadata)
        if meta.get("setup") not in (None, stored.setup):
            raise BadInputFileError(f"{stored.path} is an {stored.setup} result but the session in {folder} was "
                                    f"recorded {meta['setup']}: give the result solved from that session")
        recorded = recorded_stations(session, stored)
        target = load_target(meta["target"])
        intrinsics = session.intrinsics()
    if from_here and recorded.pan_tilt:
        raise BadInputError("--from-here probes an arm's flange: on a pan-tilt unit check the session's stations "
                            "(without --from-here)")
    check_bounds(probe_max_rad, probe_max_m)  # one line before anything connects
    if isinstance(stations, bool) or not 1 <= int(stations) <= len(recorded.names):
        raise BadInputError(f"--stations {stations}: give 1 to {len(recorded.names)} (the stations the result used; "
                            f"{DEFAULT_STATIONS} tell a camera move from a board move)")
    simulated_session = meta.get("kind") == "dry-run"
    if dry_run and not simulated_session:
        raise BadInputError(f"the session in {folder} was recorded on a cell ({meta.get('robot')}), not on the "
                            "simulated one: check it there, without --dry-run")
    robot_uri = merged_uri(robot, meta.get("robot"))
    camera_uri = merged_uri(camera, meta.get("camera"))
    for role, kind, uri in (("robot", "arm", robot_uri), ("camera", "camera", camera_uri)):
        was = meta.get(role)
        if uri is None:
            raise BadInputError(f"the session in {folder} records no {role}: give --{role} URI")
        if was is not None and not same_device(uri, was, kind):
            raise BadInputError(f"the session in {folder} was recorded with the {role} {was}, not {uri}: a check "
                                f"runs on the cell that made the result; leave out {sources[role]} (the recorded "
                                "one is used), or give the same device")
    if simulated_session:  # each check of a dry-run is the cell on another occasion: its own noise
        occasion = parse_uri(robot_uri).options.get("run", checks_so_far(folder) + 1)
        robot_uri, camera_uri = _with_option(robot_uri, "run", occasion), _with_option(camera_uri, "run", occasion)
    stored_noise = stored.noise or refine_ml(recorded.gripper2base, recorded.target2cam, stored.setup,
                                             stored.x).noise
    noise, noise_source = revisit_noise(stored_noise, arm=not recorded.pan_tilt)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    check_dir = folder / CHECKS_DIR / f"check-{stamp}"
    with open_arm(robot_uri) as arm, open_camera(camera_uri) as cam:
        _check_frame_size(cam, intrinsics)
        if from_here:
            step("reading the start pose and looking for the board")
            here, here_view = check_start(arm, cam, target, intrinsics)
            poses = probe_stations(here, here_view, stored, target, probe_max_rad, probe_max_m)
            names = ["start"] + [f"probe-{k:02d}" for k in range(1, len(poses))]
            order = None
            question = PROBE_QUESTION.format(mm=probe_max_m * 1e3, deg=np.degrees(probe_max_rad))
            what = f"the probe's {len(poses)} stations around where the arm stands"
        else:
            order, _ = choose_stations(recorded.gripper2base, recorded.target2cam, stored.x, stored.y, stored.setup,
                                       noise, recorded.camera_covariance, int(stations), arm.read_pose())
            names = [recorded.names[k] for k in order]
            poses = recorded.commanded[order]
            question = MOVE_QUESTION
            what = f"the {len(order)} stations to revisit ({', '.join(names)})"
        plan = Plan(poses, np.full((len(poses), 4, 4), np.nan), stored.setup, names=names)
        step(f"checking {what} on the arm before the first motion")
        problems = arm.check_plan(plan.gripper2base)
        if problems:
            raise BadInputError(f"{len(problems)} station(s) of the check cannot be reached, nothing moved: "
                                + "; ".join(problems[:5]) + ("; jog the arm to a start with more room around it"
                                                             if from_here else ""))
        _ask(confirm, plan, question, arm)
        metadata = {"kind": "check", "robot": robot_uri, "camera": camera_uri, "setup": stored.setup,
                    "target": target.to_dict(), "intrinsics": meta["intrinsics"], "result": str(stored.path),
                    "result_sha256": stored.digest, "stations": names, "from_here": bool(from_here),
                    "plan": pose_vector_from_transform(plan.gripper2base).tolist()}
        step(f"{'probing' if from_here else 'revisiting'} {len(poses)} stations into {check_dir}")
        with Session.create(check_dir, metadata) as check:
            def told(outcome: StationOutcome) -> None:
                if on_frame is not None:
                    on_frame(outcome, check_dir)
                if on_station is not None:
                    on_station(outcome, names[outcome.index])

            outcomes = acquire(arm, cam, plan.gripper2base, check, target, QualityThresholds(), told, intrinsics)
            measured = [o.index for o in outcomes if o.ok]
            pairs = check.pose_pairs() if measured else None
            detections = check.detections() if measured else []
    entry = {"time_utc": utc_now(), "result": str(stored.path), "result_sha256": stored.digest,
             "robot": robot_uri, "camera": camera_uri, "folder": str(check_dir.relative_to(folder)),
             "robot_noise": {"rotation_rad": noise.robot_rotation_rad, "translation_m": noise.robot_translation_m,
                             "source": noise_source}}
    failed = {names[o.index]: o.reason for o in outcomes if not o.ok}
    test = None
    enough = len(measured) >= (3 if from_here else 1)
    if not enough:
        where = "probe" if from_here else "revisited"
        entry |= {"verdict": FAIL, "stations": names, "stations_failed": failed, "moved": None,
                  "line": f"{FAIL}: the target was measured at {len(measured)} of the {len(names)} {where} stations "
                          f"({'; '.join(f'{k}: {v}' for k, v in failed.items())}): the camera or the board moved "
                          "far, or the view is blocked"}
    else:
        covariance = PoseNoise.from_detections(detections, intrinsics).covariance
        seen = [names[k] for k in measured]
        if from_here:
            test = probe_test(stored.x, stored.y, stored.setup, pairs.gripper2base, pairs.target2cam, covariance,
                              noise, seen)
            offset = test.far_side_offset
            far = make_transform(stored.y[:3, :3] @ matrix_from_rotvec(offset[:3]), stored.y[:3, 3] + offset[3:])
            predicted = (invert(stored.x)[None] @ invert(robot_side(pairs.gripper2base, stored.setup)) @ far)
        else:
            revisited = [order[k] for k in measured]
            test = drift_test(stored.x, stored.y, stored.setup, recorded.gripper2base[revisited],
                              recorded.target2cam[revisited], recorded.camera_covariance[revisited],
                              pairs.gripper2base, pairs.target2cam, covariance, noise, seen)
            predicted = predicted_target2cam(recorded.gripper2base[revisited], recorded.target2cam[revisited],
                                             pairs.gripper2base, stored.x, stored.setup)
        test.reprojection_px = reprojection_px(predicted, detections, intrinsics)
        if failed:
            test.warnings.append("the target was not measured at station(s) "
                                 + "; ".join(f"{k}: {v}" for k, v in failed.items()))
        entry |= test.to_dict()
        if failed:
            entry["stations_failed"] = failed
    append_check(folder, entry)
    return CheckRun(test, entry, check_dir, outcomes)


