"""Acquisition: drive the arm through a plan and record every station as it is taken.

Per station: move -> settle -> grab the first frame after the settle -> read the flange pose and,
where the driver can, the joints -> detect -> write (frame PNG, then one flushed line of
``stations.jsonl``). A station that fails
(unreachable, target not found, bad quality) is recorded with its reason and skipped; anything
else (a protective stop, a lost connection, Ctrl-C) stops the arm first, and what is on disk is
complete up to the last finished station, so ``--resume`` can carry on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hecal.acquisition.devices import Arm, Camera
from hecal.acquisition.session import Session, station_record
from hecal.errors import DriverOperationError, StationUnreachableError
from hecal.vision.detect import TargetDetector
from hecal.vision.frames import measure_frame
from hecal.vision.pose import QualityThresholds
from hecal.vision.targets import TargetSpec


@dataclass
class StationOutcome:
    """What happened at one station (passed to the progress callback)."""

    index: int
    ok: bool
    reason: str | None
    rms_px: float | None
    features: int
    total: int = 0  # stations in the plan


def acquire(
    arm: Arm,
    camera: Camera,
    plan_stations: np.ndarray,
    session: Session,
    target: TargetSpec,
    thresholds: QualityThresholds = QualityThresholds(),
    on_station: Callable[[StationOutcome], None] | None = None,
    intrinsics=None,
) -> list[StationOutcome]:
    """Visit every station of the plan not yet recorded in ``session``; returns this run's outcomes.

    ``intrinsics`` (:class:`~hecal.vision.intrinsics.CameraIntrinsics`) default to the camera's own.
    """
    detector = TargetDetector(target)
    intrinsics = intrinsics if intrinsics is not None else camera.intrinsics()
    done = set(session.finished_indices())
    outcomes = []
    try:
        for index, station in enumerate(plan_stations):
            if index in done:
                continue
            outcome = _station(index, station, arm, camera, session, detector, intrinsics, thresholds)
            outcome.total = len(plan_stations)
            outcomes.append(outcome)
            if on_station is not None:
                on_station(outcome)
    except BaseException:
        arm.stop()
        raise
    return outcomes


def _station(index, station, arm, camera, session, detector, intrinsics, thresholds) -> StationOutcome:
    timings = {}
    started = time.perf_counter()
    arm.station_index = index  # the plan's numbering in the driver's messages, also after --resume
    try:
        arm.move_to(station)
    except StationUnreachableError as exc:  # refused before moving: skip it and carry on
        session.append_station(station_record(index, reason=str(exc)))
        return StationOutcome(index, False, str(exc), None, 0)
    except DriverOperationError as exc:
        # a stop or a lost connection: the arm is stopped (move_to does it); record the station
        # as interrupted so --resume redoes it, then give up
        session.append_station(station_record(index, reason=str(exc), final=False))
        raise
    timings["move_settle"] = time.perf_counter() - started
    settled_at = camera.clock.now()
    t = time.perf_counter()
    frame = camera.grab(after_s=settled_at)
    timings["grab"] = time.perf_counter() - t
    gripper2base = arm.read_pose()
    joints_rad = arm.read_joints()  # None when the driver cannot read joints
    return record_station(session, index, frame.image, gripper2base, joints_rad, detector, intrinsics, thresholds,
                          timings)


def record_station(session: Session, index: int, image, gripper2base, joints_rad, detector: TargetDetector,
                   intrinsics, thresholds: QualityThresholds, timings: dict | None = None,
                   measured=None) -> StationOutcome:
    """Write one station taken at ``gripper2base`` (4, 4) with ``joints_rad`` (or None) and the frame
    ``image``: the frame first, then its record (the target detected and judged now, or ``measured``
    already, a :class:`~hecal.vision.frames.FrameMeasurement` of this frame). What acquisition
    and the stations taken by hand (:mod:`hecal.jobs.manual`) both write."""
    timings = {} if timings is None else timings
    t = time.perf_counter()
    frame_path = session.save_frame(index, image)
    timings["write_frame"] = time.perf_counter() - t
    t = time.perf_counter()
    if measured is None:
        measured = measure_frame(str(index), image, detector, intrinsics, thresholds)
        timings["detect"] = time.perf_counter() - t
    detection, pose, reason = measured.detection, measured.pose, measured.rejected
    record = station_record(
        index,
        reason=reason,
        gripper2base=gripper2base,
        joints_rad=joints_rad,
        frame=frame_path,
        detection=detection,
        estimate=pose,
        timings_s=timings,
    )
    session.append_station(record)
    return StationOutcome(
        index, reason is None, reason, None if pose is None else pose.rms_px, 0 if detection is None else len(detection)
    )
