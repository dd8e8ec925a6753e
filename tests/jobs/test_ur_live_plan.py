"""``hecal plan --robot ur://... --camera ...`` on a live cell, through the ur:// driver and ur_rtde
against the fake UR controller: only the probe moves, and only after a yes; the plan it writes is
relative to the target, so it runs on another cell where the board lies 0.2 m away and turned
40 deg; and the probe's folder carries on into the calibration with ``hecal handeye --resume``."""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
from _cells import write_world  # noqa: E402
from test_ur_locate import ARM_OPTIONS, HECAL, PROBE_STATIONS, READ_SLACK, TIME_SCALE, _flange_poses, _target_file

from hecal.acquisition.session import Session
from hecal.cell.world import load_world
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import (
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    transform_distance,
)
from hecal.planning.plans import load_plan
from hecal.planning.probe import PROBE_CAP_ROTATION_RAD, PROBE_CAP_TRANSLATION_M
from hecal.planning.views import pattern_corners


def _run(*args, stdin=None) -> subprocess.CompletedProcess:
    return subprocess.run(HECAL + list(args), capture_output=True, text=True, input=stdin, timeout=300)


def _moved_board_world(path: Path) -> Path:
    """The default world with the board 0.2 m along y and turned 40 deg about its centre, and the
    arm standing where the camera sees it head-on from 0.42 m."""
    here = load_world()
    centre = make_transform(np.eye(3), pattern_corners(here.target).mean(axis=0))
    turn = make_transform(matrix_from_rotvec([0.0, 0.0, math.radians(40)]), [0.0, 0.0, 0.0])
    moved = make_transform(np.eye(3), [0.0, 0.2, 0.0]) @ here.target2base @ centre @ turn @ np.linalg.inv(centre)
    look = make_transform(np.eye(3), centre[:3, 3] - [0.0, 0.0, 0.42])
    start = moved @ look @ np.linalg.inv(here.cam2gripper)
    return write_world(path, {"schema_version": 1,
                              "eye_in_hand": {"target2base": pose_vector_from_transform(moved).tolist()},
                              "robot": {"start_gripper2base": pose_vector_from_transform(start).tolist()}})


def test_plan_on_a_live_cell_moves_only_the_probe_after_a_yes_and_the_plan_travels(tmp_path):
    target = _target_file(write_world(tmp_path / "default.yaml", {"schema_version": 1}))
    plan_file, probe = tmp_path / "here.yaml", tmp_path / "here-probe"
    with FakeURController(time_scale=TIME_SCALE) as ur:  # the default world; the arm sees the board
        live = ["plan", "--robot", ur.uri + ARM_OPTIONS, "--camera", f"sim://?follow={ur.host}",
                "--target", str(target), "-o", str(plan_file)]
        declined = _run(*live, stdin="n\n")
        assert declined.returncode == 4, declined.stdout[-2000:] + declined.stderr[-2000:]
        assert ur.sim("targets")["targets"] == [] and not probe.exists() and not plan_file.exists()

        planned = _run(*live, "--yes")
        assert planned.returncode == 0, planned.stdout[-2000:] + planned.stderr[-2000:]
        targets = ur.sim("targets")["targets"]
        host = ur.host
    start = _flange_poses(targets[:1])[0]  # station 0 of the probe is the start, where the arm stood
    # only the probe moved, each target within its bounds of the start
    assert len(targets) == PROBE_STATIONS
    rot, trans = transform_distance(_flange_poses(targets), start[None])
    assert np.all(rot <= PROBE_CAP_ROTATION_RAD + READ_SLACK) and np.all(trans <= PROBE_CAP_TRANSLATION_M + READ_SLACK)
    assert "nothing but the probe moved" in planned.stdout
    plan = load_plan(plan_file)
    assert plan.relative and plan.setup == "eye-in-hand" and 9 <= len(plan) <= 12
    with Session.open(probe, readonly=True) as session:
        assert session.finished_indices() == set(range(PROBE_STATIONS))
    # the printed commands work as printed: the plan on another cell, and the probe folder carried on
    commands = planned.stdout.split("calibrate with it here: ")[1]
    resume = commands.split(";")[0].split()
    assert resume == ["hecal", "handeye", "--resume", "--output", str(probe)]

    there = _moved_board_world(tmp_path / "there.yaml")
    with FakeURController(world=there, time_scale=TIME_SCALE) as ur:
        run = _run("handeye", "--robot", ur.uri + ARM_OPTIONS, "--camera", f"sim://?follow={ur.host}&world={there}",
                   "--target", str(target), "--plan", str(plan_file), "--yes", "-o", str(tmp_path / "there"))
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        moved_to = _flange_poses(ur.sim("targets")["targets"])
    truth = load_world(there).cam2gripper
    result = json.loads((tmp_path / "there" / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), truth)
    assert rotation < 1e-3 and translation < 1e-3
    # the stations went around the moved board: each camera view as planned, to the probe's accuracy
    board = load_world(there).target2base
    views = np.linalg.inv(board) @ moved_to @ truth
    kept = [k for k in range(len(plan)) if f"planned station {k}:" not in run.stdout]
    assert len(views) == len(kept)
    rot, trans = transform_distance(views, plan.cam2target[kept])
    assert np.all(rot < 0.02) and np.all(trans < 0.02), (rot, trans)

    # back on the first cell (its controller at the address the folder recorded): carry on from the probe
    with FakeURController(host=host, time_scale=TIME_SCALE) as ur:
        resumed = subprocess.run(resume + ["--yes"], capture_output=True, text=True, timeout=300)
        assert resumed.returncode == 0, resumed.stdout[-2000:] + resumed.stderr[-2000:]
        assert len(ur.sim("targets")["targets"]) == len(plan)  # the plan's stations only: the probe is done
    result = json.loads((probe / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), load_world().cam2gripper)
    assert rotation < 3e-3 and translation < 1.5e-3  # the world-less fake's arm: 0.4 mrad per DH angle off
    assert len(result["stations_used"]) + len(result.get("stations_failed", {})) == PROBE_STATIONS + len(plan)


def test_plan_on_a_live_cell_needs_both_devices_and_no_robot_moves_without_them(tmp_path):
    from typer.testing import CliRunner

    from hecal.cli import app

    run = CliRunner().invoke(app, ["plan", "--robot", "sim://", "-o", str(tmp_path / "p.yaml")])
    assert run.exit_code == 2
    assert "planning on a live cell needs both --robot URI and --camera URI" in run.output
    assert not (tmp_path / "p.yaml").exists() and not (tmp_path / "p-probe").exists()
