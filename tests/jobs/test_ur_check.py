"""`hecal check` through ur:// as a user runs it: the real ur_rtde client against the fake UR controller,
a simulated camera riding on its true flange. Nothing moves without a yes; with one, the stations are
revisited and the answer is PASS, or FAIL naming the camera once the camera is bumped."""

import importlib.resources
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hecal.fakes.ur_controller import FakeURController
from hecal.jobs.locate import subset_plan
from hecal.planning.plans import load_plan, plan_document

HECAL = [str(Path(sys.executable).parent / "hecal")]  # the installed command, as a user runs it
ARM_OPTIONS = "?speed=0.25&accel=0.5&settle_delay=0.05"


def _hecal(*args, stdin=None):
    return subprocess.run(HECAL + [str(a) for a in args], capture_output=True, text=True, input=stdin, timeout=240)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A fake UR controller and a session calibrated on it (7 stations of the shipped plan)."""
    folder = tmp_path_factory.mktemp("ur-check")
    plan = load_plan(importlib.resources.files("hecal.plans") / "eye-in-hand-12.yaml")
    (folder / "plan.yaml").write_text(yaml.safe_dump(plan_document(subset_plan(plan, [0, 2, 4, 6, 8, 10, 11]))))
    with FakeURController(time_scale=10) as ur:
        run = _hecal("handeye", "--robot", ur.uri + ARM_OPTIONS, "--camera", f"sim://?follow={ur.host}",
                     "--plan", folder / "plan.yaml", "-o", folder / "session", "--yes")
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        yield ur, folder / "session"


def test_a_check_on_a_real_arm_asks_first_and_moves_nothing_without_a_yes(cell):
    ur, session = cell
    before = ur.sim("state")["moves_started"]
    refused = _hecal("check", session, stdin="n\n")
    assert refused.returncode == 4, refused.stdout[-2000:] + refused.stderr[-2000:]  # the user declined
    assert "Move the arm through them now?" in refused.stdout and "not moved" in refused.stdout + refused.stderr
    assert ur.sim("state")["moves_started"] == before and not (session / "checks.jsonl").exists()


def test_a_check_through_ur_passes_then_fails_naming_the_bumped_camera(cell):
    ur, session = cell
    before = ur.sim("state")["moves_started"]
    passed = _hecal("check", session, "--yes")
    assert passed.returncode == 0, passed.stdout[-2000:] + passed.stderr[-2000:]
    assert passed.stdout.strip().splitlines()[-1].startswith("PASS: 4 stations revisited")
    assert ur.sim("state")["moves_started"] == before + 4
    bumped = _hecal("check", session, "--camera", f"sim://?follow={ur.host}&bump=camera:1mm,2mrad", "--yes")
    assert bumped.returncode == 1, bumped.stdout[-2000:] + bumped.stderr[-2000:]
    assert "the camera moved on the flange (X changed)" in bumped.stdout.strip().splitlines()[-1]
    checks = [json.loads(line) for line in (session / "checks.jsonl").read_text().splitlines()]
    assert [c["verdict"] for c in checks] == ["PASS", "FAIL"] and checks[1]["moved"] == "camera"
    assert checks[0]["robot"].startswith(ur.uri) and "run=" not in checks[0]["robot"]  # a real cell: as recorded
