"""``hecal view``: the camera's live frame, its detected features and the start-view check, on a
local page, while the user jogs the arm to a good start. Nothing moves: the arm, if given, is only
read (its flange pose is shown). :func:`show_station` puts each station of a running ``hecal
handeye`` on the same page (``--view``), from what the session folder recorded.

:func:`look` grabs one frame and says what hecal sees in it (the start-view check of
:func:`hecal.vision.frames.start_view_verdict`); :func:`watch` does that over and over into a
:class:`hecal.outputs.live.LivePage`; :func:`run_view` opens the devices, serves the page
(:class:`hecal.outputs.live.LiveServer`) and watches until stopped.

Frames and units: ``gripper2base`` (4, 4) m in the robot base frame; times in seconds.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hecal.acquisition.devices import open_arm, open_camera
from hecal.errors import BadInputError
from hecal.outputs.live import LivePage, LiveServer
from hecal.vision.detect import TargetDetector
from hecal.vision.frames import FrameMeasurement, measure_frame, start_view_verdict
from hecal.vision.intrinsics import CameraIntrinsics, load_intrinsics
from hecal.vision.pose import QualityThresholds
from hecal.vision.targets import load_target

#: How often the view grabs and measures a frame (Hz), at most.
VIEW_RATE_HZ = 10.0


@dataclass
class Look:
    """One frame and what hecal sees in it.

    Attributes:
        image: the frame as the camera gave it; timestamp_s: its time on the camera's clock.
        measured: the target found in it (or why not); ready, verdict: the start-view check.
        gripper2base: ``(4, 4)`` the flange pose read just after the frame, or None (no arm).
    """

    image: np.ndarray
    timestamp_s: float
    measured: FrameMeasurement
    ready: bool
    verdict: str
    gripper2base: np.ndarray | None = None


def look(camera, detector: TargetDetector, intrinsics: CameraIntrinsics,
         thresholds: QualityThresholds = QualityThresholds(), arm=None) -> Look:
    """Grab the first frame exposed from now on, measure it, and read the flange pose (with ``arm``)."""
    # a frame exposed after now, never the one shown last (a simulated camera's clock then moves on a frame)
    frame = camera.grab(after_s=camera.clock.now() + 1e-6)
    measured = measure_frame("live", frame.image, detector, intrinsics, thresholds)
    ready, verdict = start_view_verdict(measured, detector.target, intrinsics)
    pose = arm.read_pose() if arm is not None else None
    return Look(frame.image, frame.timestamp_s, measured, ready, verdict, pose)


def show(page: LivePage, seen: Look, total: int, outline: np.ndarray | None = None) -> int:
    """Publish ``seen`` on the page (``total``: the target's feature count; ``outline`` ``(4, 2)``
    px: where the board should appear, drawn over the frame); returns its frame number."""
    detection = seen.measured.detection
    return page.show_frame(seen.image, None if detection is None else detection.image_points, seen.ready,
                           seen.verdict, total, seen.gripper2base, outline)


def watch(camera, target, intrinsics: CameraIntrinsics, page: LivePage, *, arm=None,
          thresholds: QualityThresholds = QualityThresholds(), rate_hz: float = VIEW_RATE_HZ,
          stop: threading.Event | None = None, duration_s: float | None = None,
          on_look: Callable[[Look], None] | None = None) -> int:
    """Look and show at up to ``rate_hz`` until ``stop`` is set or ``duration_s`` (wall clock) has
    passed; returns the number of frames shown."""
    detector = TargetDetector(target)
    period = 1.0 / rate_hz
    started = time.monotonic()
    shown = 0
    while not (stop is not None and stop.is_set()):
        t = time.monotonic()
        if duration_s is not None and t - started >= duration_s:
            break
        seen = look(camera, detector, intrinsics, thresholds, arm)
        show(page, seen, target.feature_count)
        shown += 1
        if on_look is not None:
            on_look(seen)
        rest = period - (time.monotonic() - t)
        if rest > 0:
            if stop is not None:
                stop.wait(rest)
            else:
                time.sleep(rest)
    return shown


@dataclass
class ViewRun:
    """What :func:`run_view` did: ``frames`` shown in ``seconds`` (wall clock), the last verdict."""

    frames: int
    seconds: float
    ready: bool
    verdict: str

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def resolve_target_and_intrinsics(camera, target, intrinsics):
    """The target spec (given, or a simulated camera's world's) and the intrinsics (a file given,
    or the camera's own), refused in one line when there is no target."""
    if target is not None:
        target = load_target(target)
    elif camera.world is not None:
        target = camera.world.target
    else:
        raise BadInputError("give --target SPEC.yaml: the target the camera is to find")
    if intrinsics is None:
        intrinsics = camera.intrinsics()
    elif not isinstance(intrinsics, CameraIntrinsics):
        intrinsics = load_intrinsics(intrinsics)
    return target, intrinsics


def run_view(camera: str, *, target=None, robot: str | None = None, intrinsics=None, port: int = 0,
             duration_s: float | None = None, stop: threading.Event | None = None,
             on_serving: Callable[[str], None] | None = None,
             thresholds: QualityThresholds = QualityThresholds()) -> ViewRun:
    """Serve the live view of ``camera`` (a URI) on 127.0.0.1:``port`` until ``stop``, ``duration_s``
    or Ctrl-C; ``on_serving(url)`` is called once the page is up. ``robot`` (a URI) is only read."""
    if duration_s is not None and not duration_s > 0:
        raise BadInputError(f"--duration-s {duration_s:g}: give a positive number of seconds")
    page = LivePage("hecal view")
    with open_camera(camera) as cam, (open_arm(robot) if robot else nullcontext()) as arm:
        target, intrinsics = resolve_target_and_intrinsics(cam, target, intrinsics)
        page.say(f"camera {camera}" + (f", arm {robot} (read only: nothing moves)" if robot else ""))
        with LiveServer(page, port) as server:
            if on_serving is not None:
                on_serving(server.url)
            started = time.monotonic()
            try:
                watch(cam, target, intrinsics, page, arm=arm, thresholds=thresholds, stop=stop,
                      duration_s=duration_s)
            except KeyboardInterrupt:
                pass  # Ctrl-C ends the view; nothing moved, nothing to save
            seconds = time.monotonic() - started
    status = page.status()
    return ViewRun(status["seq"], seconds, status["ready"], status["verdict"])


def show_station(page: LivePage, session_dir, outcome, target) -> None:
    """Show the station ``outcome`` (a :class:`~hecal.acquisition.acquire.StationOutcome`) just
    recorded in the session folder ``session_dir`` on the page: its frame with its features, the
    progress and why a station was skipped. Nothing is shown for a station without a frame (refused
    before it moved)."""
    import cv2

    from hecal.acquisition.session import Session

    with Session.open(session_dir, readonly=True) as session:
        record = session.latest().get(outcome.index)
    where = f"station {outcome.index + 1} of {outcome.total}"
    page.update(station=where)
    line = (f"{where}: {outcome.features} features, PnP RMS {outcome.rms_px:.2f} px" if outcome.ok
            else f"{where} skipped: {outcome.reason}")
    page.say(line)
    if record is None or not record.get("frame"):
        return
    image = cv2.imread(str(Path(session_dir) / record["frame"]), cv2.IMREAD_UNCHANGED)
    if image is None:
        return
    points = (record.get("detection") or {}).get("image_points_px")
    gripper2base = record.get("gripper2base")
    page.show_frame(image, None if points is None else np.asarray(points, dtype=float), outcome.ok, line,
                    target.feature_count if target is not None else 0,
                    None if gripper2base is None else np.asarray(gripper2base, dtype=float))
