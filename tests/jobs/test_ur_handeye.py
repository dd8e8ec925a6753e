"""`hecal handeye --robot ur://... --camera ...` end to end: the real ur_rtde client against the fake
UR controller, a simulated camera riding on its true flange, the command run as a user runs it."""

import importlib.resources
import json
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hecal.acquisition.session import Session
from hecal.cell.ur_kinematics import ARM_MODELS
from hecal.fakes.cell import get_cell
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import transform_distance

HECAL = [str(Path(sys.executable).parent / "hecal")]  # the installed command, as a user runs it
ARM_OPTIONS = "?speed=0.25&accel=0.5&settle_delay=0.05"


@pytest.fixture(scope="module")
def reachable_plan():
    """The shipped 12-station plan: planned for a UR5e, so the controller's IK takes every station."""
    return importlib.resources.files("hecal.plans") / "eye-in-hand-12.yaml"


def _handeye(ur, plan, out, *extra, stdin=None):
    command = HECAL + ["handeye", "--robot", ur.uri + ARM_OPTIONS, "--camera", f"sim://?follow={ur.host}",
                       "--plan", str(plan), "-o", str(out), *extra]
    return subprocess.run(command, capture_output=True, text=True, input=stdin, timeout=240)


def test_the_whole_job_on_the_fake_ur_controller(reachable_plan, tmp_path):
    out = tmp_path / "session"
    with FakeURController(time_scale=5) as ur:
        run = _handeye(ur, reachable_plan, out, "--yes")
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        assert ur.sim("state")["moves_started"] == 12
    result = json.loads((out / "result.json").read_text())
    truth = get_cell().truth("eye-in-hand")[0]
    rotation, translation = transform_distance(np.asarray(result["transform"]), truth)
    assert rotation < 3e-3 and translation < 1.5e-3  # the fake arm is off by ~0.2 mm; the answer holds
    assert len(result["stations_used"]) == 12
    assert result["verification"]["rms_rotation_mrad"] < 3 * result["verification"]["predicted_rms_rotation_mrad"]
    assert "motions: unique" in run.stdout
    # every station holds the six joints getActualQ gave with its flange pose (UR5e nominal kinematics)
    with Session.open(out, readonly=True) as session:
        pairs, joints = session.pose_pairs(), session.joints_rad()
    assert len(joints) == 12
    for q, g in zip(joints, pairs.gripper2base, strict=True):
        assert transform_distance(ARM_MODELS["ur5e"].flange(q), g)[1] < 5e-5


def test_without_consent_the_arm_does_not_move(reachable_plan, tmp_path):
    with FakeURController(time_scale=5) as ur:
        run = _handeye(ur, reachable_plan, tmp_path / "session", stdin="n\n")
        assert run.returncode == 4  # the exit code of "the user declined"
        assert "not moved" in run.stdout + run.stderr
        assert ur.sim("state")["moves_started"] == 0


def _unlock_protective_stop(ur) -> None:
    """The operator clears the stop on the pendant (the dashboard's "unlock protective stop")."""
    with socket.create_connection((ur.host, 29999), timeout=5) as dashboard:
        reader = dashboard.makefile("rb")
        reader.readline()
        dashboard.sendall(b"unlock protective stop\n")
        assert b"releasing" in reader.readline()


def _stop_line(run) -> str:
    lines = [line for line in (run.stdout + run.stderr).splitlines() if "protective stop" in line]
    assert lines, run.stdout[-2000:] + run.stderr[-2000:]
    return lines[0]


def _printed_resume_command(line: str) -> list:
    """The command after "carry on with" in an error line, as argv (the installed hecal)."""
    assert "carry on with hecal handeye --resume --output " in line, line
    argv = shlex.split(line.split("carry on with ", 1)[1])
    assert argv[:4] == ["hecal", "handeye", "--resume", "--output"] and len(argv) == 5, argv
    return HECAL + argv[1:]


def test_protective_stops_keep_the_stations_and_resume_finishes_the_job(reachable_plan, tmp_path):
    out = tmp_path / "session"
    # the fake counts moves from its start: move 4 is station 4, move 7 is the resumed run's station 6
    with FakeURController(time_scale=5, faults=["protective-stop@4", "protective-stop@7"]) as ur:
        run = _handeye(ur, reachable_plan, out, "--yes")
        assert run.returncode != 0
        line = _stop_line(run)
        assert "at station 4" in line and "clear it on the pendant" in line
        with Session.open(out) as session:
            assert [r["index"] for r in session.records if r.get("status") == "ok"] == [0, 1, 2, 3]
        assert not ur.sim("truth")["moving"]
        _unlock_protective_stop(ur)
        printed = _printed_resume_command(line)  # run as printed: robot, camera, plan and target from the folder
        declined = subprocess.run(printed, capture_output=True, text=True, input="n\n", timeout=240)
        assert declined.returncode == 4 and "not moved" in declined.stdout + declined.stderr
        assert ur.sim("state")["moves_started"] == 5  # a resume asks before it moves the arm, too
        again = subprocess.run(printed + ["--yes"], capture_output=True, text=True, timeout=240)
        assert again.returncode != 0
        assert "at station 6" in _stop_line(again)  # the plan's numbering after a resume too
        _unlock_protective_stop(ur)
        resumed = subprocess.run(_printed_resume_command(_stop_line(again)) + ["--yes"], capture_output=True,
                                 text=True, timeout=240)
        assert resumed.returncode == 0, resumed.stdout[-2000:] + resumed.stderr[-2000:]
        assert ur.sim("state")["moves_started"] == 5 + 3 + 6  # no finished station taken again
    result = json.loads((out / "result.json").read_text())
    assert len(result["stations_used"]) == 12


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell starts a background job


@pytest.mark.parametrize("how", ["sigint", "sigint-ignored-by-the-parent", "sigterm"])
def test_ctrl_c_in_the_command_stops_the_arm_and_keeps_the_finished_stations(reachable_plan, tmp_path, how):
    out = tmp_path / "session"
    with FakeURController(time_scale=2) as ur:
        command = HECAL + ["handeye", "--robot", ur.uri + ARM_OPTIONS, "--camera", f"sim://?follow={ur.host}",
                           "--plan", str(reachable_plan), "-o", str(out), "--yes"]
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                   preexec_fn=_ignore_sigint if how == "sigint-ignored-by-the-parent" else None)
        try:
            deadline = time.monotonic() + 120
            while ur.sim("state")["moves_started"] < 4 and time.monotonic() < deadline:
                time.sleep(0.05)
            while not ur.sim("truth")["moving"] and time.monotonic() < deadline:
                time.sleep(0.01)
            process.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGINT)  # while the arm moves
            stdout, stderr = process.communicate(timeout=60)
        finally:
            process.kill()
        time.sleep(0.2)
        assert ur.sim("truth")["moving"] is False
    assert process.returncode == (143 if how == "sigterm" else 130)
    said = "terminated (SIGTERM)" if how == "sigterm" else "interrupted"
    assert f"{said}: the arm was stopped" in stderr and "--resume" in stderr
    with Session.open(out) as session:
        kept = [r["index"] for r in session.records if r.get("status") == "ok"]
    assert kept == list(range(len(kept))) and 2 <= len(kept) < 12


def test_a_lost_connection_is_one_line_and_the_drivers_messages_go_to_the_sessions_log(reachable_plan, tmp_path):
    out = tmp_path / "session"
    with FakeURController(time_scale=5, faults=["disconnect@3"]) as ur:
        run = _handeye(ur, reachable_plan, out, "--yes")
    assert run.returncode != 0
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, run.stderr  # ur_rtde's own lines and the failed stops are not shown
    assert lines[0].startswith("error: connection to the UR controller") and "lost at station 3" in lines[0]
    assert f"carry on with hecal handeye --resume --output {out}" in lines[0] and f"{out / 'hecal.log'}" in lines[0]
    log = (out / "hecal.log").read_text(encoding="utf-8")
    assert "RTDEControlInterface" in log  # what the C++ library wrote to the process's stderr
    assert "Reconnecting..." in log and "Reconnecting..." not in run.stdout  # and to its stdout
    assert "  station 2 (3/12): " in run.stdout  # hecal's own output is still shown
    assert "ERROR hecal.acquisition.devices: stopping the arm failed" in log
    with Session.open(out, readonly=True) as session:
        assert [r["index"] for r in session.records if r.get("status") == "ok"] == [0, 1, 2]
