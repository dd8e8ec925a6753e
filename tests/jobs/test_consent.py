"""Whether hecal asks before the arm moves depends on the opened arm driver being the simulator,
never on a flag or on what a session folder says: the real ur_rtde client against the fake UR
controller, which records every script it receives and every move it starts."""

import importlib.resources
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hecal.errors import UserDeclinedError
from hecal.fakes.ur_controller import FakeURController
from hecal.jobs.handeye import _ask
from hecal.planning.plans import Plan

HECAL = [str(Path(sys.executable).parent / "hecal")]  # the installed command, as a user runs it
PLAN = importlib.resources.files("hecal.plans") / "eye-in-hand-12.yaml"


def _hecal(*args, env=None, stdin=None) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if not k.startswith("HECAL_")} | (env or {})
    return subprocess.run(HECAL + list(args), capture_output=True, text=True, input=stdin, timeout=240,
                          env=environment)


def _one_error_line(run) -> str:
    lines = [line for line in (run.stdout + run.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), run.stdout + run.stderr
    return lines[0]


def _untouched(ur) -> None:
    """The fake received no control script (no connection drove it) and started no move."""
    state = ur.sim("state")
    assert state["moves_started"] == 0 and state["log"] == [], state["log"]


@pytest.fixture(scope="module")
def ur():
    with FakeURController(time_scale=5) as controller:
        yield controller


def test_a_dry_run_with_a_real_robot_is_refused_before_it_connects(ur, tmp_path):
    run = _hecal("handeye", "--dry-run", "--robot", ur.uri, "--plan", str(PLAN), "-o", str(tmp_path / "s"))
    assert run.returncode == 2
    line = _one_error_line(run)
    assert f"--robot gives the robot {ur.uri}" in line and "drop --dry-run" in line
    _untouched(ur)
    assert not (tmp_path / "s").exists()


def test_a_dry_run_with_hecal_robot_set_is_refused_naming_the_variable(ur, tmp_path):
    run = _hecal("handeye", "--dry-run", "-o", str(tmp_path / "s"), env={"HECAL_ROBOT": ur.uri})
    assert run.returncode == 2
    assert f"HECAL_ROBOT gives the robot {ur.uri}" in _one_error_line(run)
    _untouched(ur)


def test_a_dry_run_with_a_cell_file_naming_a_real_robot_is_refused(ur, tmp_path):
    cell = tmp_path / "cell.yaml"
    cell.write_text(f"robot: {ur.uri}\nout: session\n")
    run = _hecal("handeye", "--dry-run", "--cell", str(cell))
    assert run.returncode == 2
    assert f"the cell file's robot: gives the robot {ur.uri}" in _one_error_line(run)
    _untouched(ur)


def test_a_dry_run_with_a_real_camera_is_refused(tmp_path):
    run = _hecal("handeye", "--dry-run", "--camera", "oak://", "-o", str(tmp_path / "s"))
    assert run.returncode == 2
    assert "--camera gives the camera oak://" in _one_error_line(run)


def test_a_dry_run_folder_never_resumes_on_a_real_arm(ur, tmp_path):
    out = tmp_path / "s"
    stopped = _hecal("handeye", "--dry-run", "--robot", "sim://?setup=eye-in-hand&seed=0&fault=protective-stop@5",
                     "--plan", str(PLAN), "-o", str(out))
    assert stopped.returncode != 0 and "protective stop" in stopped.stdout + stopped.stderr
    before = (out / "stations.jsonl").read_bytes()
    resumed = _hecal("handeye", "--resume", "-o", str(out), "--robot", ur.uri, "--camera", f"sim://?follow={ur.host}",
                     "--yes")
    assert resumed.returncode == 2
    line = _one_error_line(resumed)
    assert "was recorded with the robot sim://" in line and f"not {ur.uri}" in line and "-o NEW_DIR" in line
    assert "resume without --robot" in line
    _untouched(ur)
    from_variable = _hecal("handeye", "--resume", "-o", str(out), "--yes", env={"HECAL_ROBOT": ur.uri})
    assert from_variable.returncode == 2
    line = _one_error_line(from_variable)
    assert f"not {ur.uri}" in line and "unset HECAL_ROBOT and resume" in line
    _untouched(ur)
    assert (out / "stations.jsonl").read_bytes() == before  # nothing recorded from another cell
    # nor with --dry-run added to a real robot's resume, whatever the folder says
    refused = _hecal("handeye", "--resume", "--dry-run", "-o", str(out), "--robot", ur.uri)
    assert refused.returncode == 2 and "drop --dry-run" in _one_error_line(refused)
    _untouched(ur)


def test_a_resume_refuses_another_camera_or_another_simulated_cell(tmp_path):
    out = tmp_path / "s"
    stopped = _hecal("handeye", "--dry-run", "--robot", "sim://?setup=eye-in-hand&seed=0&fault=protective-stop@3",
                     "--plan", str(PLAN), "-o", str(out))
    assert stopped.returncode != 0
    other_seed = _hecal("handeye", "--resume", "-o", str(out), "--robot", "sim://?setup=eye-in-hand&seed=4")
    assert other_seed.returncode == 2 and "was recorded with the robot" in _one_error_line(other_seed)
    other_camera = _hecal("handeye", "--resume", "-o", str(out), "--camera", "oak://1844301011B546F500")
    assert other_camera.returncode == 2 and "was recorded with the camera sim://" in _one_error_line(other_camera)
    recorded_options = _hecal("handeye", "--resume", "-o", str(out), "--seed", "3")
    assert recorded_options.returncode == 2 and "--seed is recorded" in _one_error_line(recorded_options)


class _Driver:
    def __init__(self, world):
        self.world = world


def test_the_question_is_skipped_for_the_simulator_alone():
    plan = Plan(np.eye(4)[None], np.full((1, 4, 4), np.nan), "eye-in-hand")
    asked = []

    def no(plan, question):
        asked.append(question)
        return False

    _ask(no, plan, "Move?", _Driver(world=object()))  # the simulator: no question, no refusal
    assert asked == []
    with pytest.raises(UserDeclinedError):
        _ask(no, plan, "Move?", _Driver(world=None))  # any other driver: asked, and a no stops the run
    assert asked == ["Move?"]
    with pytest.raises(UserDeclinedError):
        _ask(None, plan, "Move?", _Driver(world=None))  # no way to ask: nothing moves


def test_a_located_run_on_a_real_arm_asks_before_the_probe_before_the_plan_and_on_every_resume(tmp_path):
    out = tmp_path / "s"
    with FakeURController(time_scale=10) as ur:
        args = ["handeye", "--robot", ur.uri + "?speed_m_s=0.25&accel_m_s2=0.5&settle_delay_s=0.05",
                "--camera", f"sim://?follow={ur.host}", "--stations", "8", "-o", str(out)]
        refused = _hecal(*args, stdin="n\n")
        assert refused.returncode == 4, refused.stdout[-2000:] + refused.stderr[-2000:]  # "the user declined"
        assert "Probe: move the arm in small steps (at most 30 mm and 10 deg)" in refused.stdout
        assert "not confirmed" in refused.stdout + refused.stderr
        assert "Move the arm through them now?" not in refused.stdout
        assert ur.sim("state")["moves_started"] == 0 and not out.exists()  # nothing moved, nothing written
        probed = _hecal(*args, stdin="y\nn\n")
        assert probed.returncode == 4, probed.stdout[-2000:] + probed.stderr[-2000:]
        assert "Move the arm through them now?" in probed.stdout and (out / "plan.json").is_file()
        probe_moves = ur.sim("state")["moves_started"]
        assert 12 <= probe_moves <= 13  # only the probe moved (its first station is where the arm stands)
        resumed = _hecal("handeye", "--resume", "-o", str(out), stdin="n\n")
        assert resumed.returncode == 4 and "Move the arm through them now?" in resumed.stdout
        assert ur.sim("state")["moves_started"] == probe_moves  # a resume on a real arm asks again
