"""`hecal view`: the live page in headless Chromium against the simulated camera and an OAK replay:
the frame updates, and the verdict in words changes when the board leaves the view."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from hecal.cli import app
from hecal.fakes.cell import get_cell
from hecal.fakes.render import render_view
from hecal.geometry.se3 import make_transform, matrix_from_rotvec
from hecal.jobs.view import run_view

pytestmark = pytest.mark.usefixtures("fresh_cells")
CHROMIUM = Path("/usr/bin/chromium")
PLAIN_ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}


def page_dom(url: str, profile: Path, budget_ms: int = 2500, timeout_s: float = 90.0) -> str:
    """The page's DOM after its script ran for ``budget_ms`` of Chromium's virtual time."""
    assert CHROMIUM.exists(), "headless Chromium is needed: apt-get install -y chromium (.ci/run does it)"
    command = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}", "--dump-dom", url]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               env={**os.environ, "HOME": str(profile)}, start_new_session=True)
    try:
        out, _ = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        raise AssertionError(f"chromium did not dump the page in {timeout_s} s") from None
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)  # helpers it may have left behind
        except ProcessLookupError:
            pass
    return out.decode("utf-8", errors="replace")


def text_of(dom: str, element_id: str) -> str:
    match = re.search(rf'id="{element_id}"[^>]*>(.*?)</(?:div|span|ol)>', dom, re.S)
    assert match, f"no #{element_id} on the page"
    return re.sub(r"<[^>]+>", " ", match.group(1)).strip()


class Viewing:
    """``run_view`` in a thread; ``url`` once the page is served, ``stop()`` ends it."""

    def __init__(self, camera: str, **options):
        self.stop_event, self.served = threading.Event(), threading.Event()
        self.url, self.run, self.error = None, None, None

        def serving(url):
            self.url = url
            self.served.set()

        def body():
            try:
                self.run = run_view(camera, stop=self.stop_event, on_serving=serving, **options)
            except BaseException as exc:  # noqa: BLE001 - handed to the test
                self.error = exc
                self.served.set()

        self.thread = threading.Thread(target=body, daemon=True)
        self.thread.start()
        assert self.served.wait(60) and self.error is None, self.error

    def status(self) -> dict:
        with urllib.request.urlopen(self.url + "status.json", timeout=10) as answer:
            return json.loads(answer.read())

    def wait_for(self, predicate, deadline_s: float = 30.0) -> dict:
        end = time.monotonic() + deadline_s
        while True:
            status = self.status()
            if predicate(status) or time.monotonic() > end:
                return status
            time.sleep(0.05)

    def stop(self):
        self.stop_event.set()
        self.thread.join(30)
        assert self.error is None, self.error
        return self.run


def test_the_page_shows_the_live_simulated_frame_and_says_when_the_board_leaves_the_view(tmp_path):
    viewing = Viewing("sim://?seed=29", robot="sim://?seed=29", port=0)
    try:
        first = page_dom(viewing.url, tmp_path / "profile")
        verdict = text_of(first, "verdict")
        assert verdict.startswith("whole board seen, ") and verdict.endswith(": ready to start"), verdict
        assert 'class="ready"' in first
        shown = int(text_of(first, "shown"))
        assert shown >= 3  # the page fetched new frames, each one newer than the last
        assert int(text_of(first, "shown-seq")) >= shown
        assert text_of(first, "features") == "35 of 35"
        assert text_of(first, "flange").startswith("flange in the base: ")
        # the board is knocked half out of the view: the page names the edge that cuts it
        get_cell(None, None, 29).move_part("target", 1.0, 0.0)
        viewing.wait_for(lambda s: not s["ready"])
        second = page_dom(viewing.url, tmp_path / "profile2")
        verdict = text_of(second, "verdict")
        assert verdict.startswith("jog the arm until the camera sees the whole board: "), verdict
        assert re.search(r"\d+ of 35 inner corners seen, the top edge is cut$", verdict), verdict
        assert 'class="not-ready"' in second
        assert int(text_of(second, "shown-seq")) > int(text_of(first, "shown-seq"))
        # and right out of it
        get_cell(None, None, 29).move_part("target", 2.0, 0.0)
        status = viewing.wait_for(lambda s: "not found" in s["verdict"])
        assert "the target is not found in the start frame" in status["verdict"], status["verdict"]
        assert status["features"] == 0
    finally:
        run = viewing.stop()
    assert run.frames >= 5 and not run.ready


def test_a_frame_is_the_jpeg_of_the_camera_with_the_features_drawn_and_numbered():
    viewing = Viewing("sim://?seed=30", port=0)
    try:
        status = viewing.wait_for(lambda s: s["seq"] >= 2)
        with urllib.request.urlopen(viewing.url + f"frame.jpg?after={status['seq']}", timeout=10) as answer:
            seq, body = int(answer.headers["X-Frame-Seq"]), answer.read()
        assert seq > status["seq"]  # waited for a newer frame
        image = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (800, 1280, 3)
        green = np.all(np.abs(image.astype(int) - (60, 200, 60)) < 40, axis=2)
        assert green.sum() > 500  # the features are circled in green: the view is ready
        with pytest.raises(urllib.error.HTTPError) as missing:
            urllib.request.urlopen(viewing.url + "nothing", timeout=10)
        assert missing.value.code == 404
    finally:
        viewing.stop()


@pytest.fixture
def board_replay(tmp_path):
    """An OAK recording (MJPG video, depthai calibration JSON) of the simulated board: whole for
    its first half second, then slid to the left until its left edge leaves the image."""
    import depthai as dai

    world = get_cell().world
    size = (640, 400)
    camera_matrix = np.array([[560.0, 0.0, 319.5], [0.0, 560.0, 199.5], [0.0, 0.0, 1.0]])
    target = world.target
    centre = target.object_points.mean(axis=0)
    video = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, size)
    for k in range(20):
        shift = 0.0 if k < 10 else 0.2  # m to the left in the camera frame
        target2cam = make_transform(matrix_from_rotvec([0.15, -0.1, 0.0]), [-centre[0] - shift, -centre[1], 0.45])
        image = render_view(target, target2cam, camera_matrix, np.zeros(5), size, supersample=1,
                            noise_sigma=1.0, rng=np.random.default_rng(k), as_bgr=True)
        writer.write(image)
    writer.release()
    calibration = dai.CalibrationHandler()
    calibration.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, camera_matrix.tolist(), *size)
    calibration.setDistortionCoefficients(dai.CameraBoardSocket.CAM_A, [0.0] * 14)
    calibration.setLensPosition(dai.CameraBoardSocket.CAM_A, 135)
    path = tmp_path / "calib.json"
    assert calibration.eepromToJsonFile(path)
    return f"oak://?replay={video}&calibration={path}", target


def test_the_page_follows_an_oak_replay_in_and_out_of_a_good_view(board_replay, tmp_path):
    uri, target = board_replay
    viewing = Viewing(uri, target=target, port=0)
    try:
        viewing.wait_for(lambda s: s["seq"] >= 5)
        dom = page_dom(viewing.url, tmp_path / "profile", budget_ms=4000)
    finally:
        run = viewing.stop()
    history = text_of(dom, "history")
    assert "ready to start" in history  # the board whole, then cut by the left edge, and whole again
    assert "the left edge is cut" in history
    assert int(text_of(dom, "shown")) >= 5
    assert run.frames >= 5


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=PLAIN_ENV)


def test_hecal_view_prints_the_page_and_what_it_showed():
    run = cli("view", "--camera", "sim://?seed=31", "--port", "0", "--duration-s", "1")
    assert run.exit_code == 0, run.output
    lines = run.output.splitlines()
    assert re.fullmatch(r"live view: http://127\.0\.0\.1:\d+/ \(open it in a browser; Ctrl-C ends it\)", lines[0])
    assert re.fullmatch(r"\d+ frames in \d+\.\d s \(\d+\.\d frames/s\); last view: whole board seen, .*: ready to "
                        r"start", lines[-1]), lines[-1]


def test_hecal_view_refuses_bad_input_in_one_line(tmp_path):
    def one_line(run, says):
        lines = [line for line in run.output.splitlines() if line.strip()]
        assert run.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), run.output
        assert says in lines[0]

    one_line(cli("view"), "give --camera URI")
    one_line(cli("view", "--camera", "sim://", "--port", "70000"), "--port 70000")
    one_line(cli("view", "--camera", "sim://", "--duration-s", "0"), "positive number of seconds")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        one_line(cli("view", "--camera", "sim://", "--port", taken.getsockname()[1]), "--port 0 for any free one")
    one_line(cli("view", "--camera", "oak://?replay=missing.avi&calibration=missing.json"), "missing")


def test_hecal_handeye_view_shows_each_station_as_it_is_taken(tmp_path):
    from _live import follow_page

    run = follow_page(["handeye", "--dry-run", "-n", "6", "--view", "--port", "0", "-o", str(tmp_path / "session")],
                      180, first_frame=True)
    statuses, frames = run.statuses, run.frames
    assert run.returncode == 0, run.stderr
    assert run.url is not None and len(statuses) == 6
    assert [s["panel"]["station"] for s in statuses] == [f"station {k} of 6" for k in range(1, 7)]
    assert statuses[-1]["seq"] == 6 and statuses[-1]["ready"]
    assert statuses[-1]["verdict"].startswith("station 6 of 6: 35 features, PnP RMS ")
    assert any(line.startswith("planning 6 stations") for line in statuses[0]["lines"])
    assert statuses[0]["flange"] is not None
    image = cv2.imdecode(np.frombuffer(frames[0], np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (800, 1280, 3)
    assert np.all(np.abs(image.astype(int) - (60, 200, 60)) < 40, axis=2).sum() > 500  # its features drawn
