"""hecal handeye from where the arm stands (hecal.jobs.locate), on random simulated cells: no plan,
no guess, no measured geometry; the answer within 1 mrad / 1 mm of the world's truth, every probe
station within its bounds, and bad start views refused before anything moves.

The suite runs one representative random cell per setup (:data:`CELL`); ``python
benchmarks/locate.py`` runs the same job and prints the same figures on 8 cells per setup."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from _cells import random_world, write_world  # noqa: E402
from typer.testing import CliRunner

from hecal.acquisition.session import Session
from hecal.cell.world import load_world
from hecal.cli import app
from hecal.fakes import cell as sim
from hecal.geometry.se3 import (
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    transform_distance,
)
from hecal.planning.views import pattern_corners

ENV = {"COLUMNS": "200"}
#: The random cell (tests/_cells.py seed) of each setup the suite runs.
CELL = 0


pytestmark = pytest.mark.usefixtures("fresh_cells")  # tests/conftest.py: every test on new simulated cells


def _run(world_path: Path, out: Path, *extra, stations: int = 12, setup: str = "eye-in-hand"):
    uri = f"sim://?world={world_path}"
    return CliRunner().invoke(app, ["handeye", "--robot", uri, "--camera", uri, "--out", str(out), "--setup", setup,
                                    "--stations", str(stations), "--yes", *extra], env=ENV)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_a_random_cell_calibrates_from_where_the_arm_stands(tmp_path, setup):
    world_path = write_world(tmp_path / "w.yaml", random_world(CELL, setup))
    world = load_world(world_path)
    out = tmp_path / "s"
    run = _run(world_path, out, setup=setup)
    assert run.exit_code == 0, f"cell {CELL}: {run.output[-1500:]}"
    truth = world.geometry(setup)[0]
    result = json.loads((out / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), truth)
    print(f"{setup} cell {CELL}: {rotation * 1e3:.2f} mrad, {translation * 1e3:.2f} mm")
    assert rotation < 1e-3 and translation < 1e-3, f"cell {CELL}: {rotation * 1e3:.2f} mrad, {translation * 1e3:.2f} mm"
    # the probe: 13 stations, each within 10 deg and 30 mm of the start, all in the final solve
    start = world.robot.start_gripper2base
    with Session.open(out, readonly=True) as session:
        probe = [r for r in session.records if r["index"] < 13]
    rot, trans = transform_distance(np.array([r["gripper2base"] for r in probe]), start[None])
    assert len(probe) == 13 and np.all(rot < math.radians(10) + 2e-3) and np.all(trans < 0.030 + 2e-3)
    assert set(range(13)) <= {int(s) for s in result["stations_used"]} | set(
        int(k) for k in result.get("stations_failed", {}))


def _world_with_start(tmp_path, view_cam2target) -> Path:
    """The default world with the arm standing where the camera sees the board from ``view_cam2target``."""
    default = load_world()
    start = default.target2base @ view_cam2target @ invert(default.cam2gripper)
    return write_world(tmp_path / "w.yaml", {"schema_version": 1, "robot": {
        "start_gripper2base": pose_vector_from_transform(start).tolist()}})


def _look(distance, tilt_rad=0.0, shift=(0.0, 0.0)):
    centre = pattern_corners(load_world().target).mean(axis=0) + [shift[0], shift[1], 0.0]
    tilt = matrix_from_rotvec([tilt_rad, 0.0, 0.0])
    return make_transform(tilt, centre - tilt[:, 2] * distance)


@pytest.mark.parametrize("view, expected", [
    (_look(0.4, 0.0, (0.2, 0.0)), "jog the arm until the camera sees the whole board: "),
    (_look(1.3), "the board is too far or too small in the image"),
    (_look(0.45, math.radians(64)), "the board is seen almost edge-on"),
])
def test_a_bad_start_is_refused_and_nothing_moves(tmp_path, view, expected):
    run = _run(_world_with_start(tmp_path, view), tmp_path / "s")
    assert run.exit_code == 2, run.output
    last = [line for line in run.output.splitlines() if line.strip()][-1]
    assert last.startswith(f"error: {expected}") and last.endswith("nothing moved"), last
    assert not (tmp_path / "s").exists()
    assert sim.get_cell(str(tmp_path / "w.yaml")).moves == 0


def test_the_wrong_setup_is_refused_after_the_probe(tmp_path):
    world_path = write_world(tmp_path / "w.yaml", random_world(0, "eye-to-hand"))
    run = _run(world_path, tmp_path / "s", setup="eye-in-hand")  # the cell is eye-to-hand
    assert run.exit_code == 2, run.output
    last = [line for line in run.output.splitlines() if line.strip()][-1]
    assert "do not fit one cam2gripper" in last and "is the cell eye-to-hand?" in last
    with Session.open(tmp_path / "s", readonly=True) as session:
        assert session.finished_indices() == set(range(13))  # the probe only: no plan station moved


def test_a_plan_travels_to_a_cell_where_the_board_lies_elsewhere(tmp_path):
    """A plan made for one cell, saved relative to the target, runs on another cell with the board
    0.2 m away and turned 40 deg: one detection at the start re-anchors it."""
    from hecal.planning.plans import default_plan, load_plan, save_plan

    here = load_world()
    plan = default_plan(12, "eye-in-hand", here.cam2gripper, here.target2base, here.target, here.intrinsics(),
                        robot=here.robot)
    save_plan(tmp_path / "p.yaml", plan)
    assert load_plan(tmp_path / "p.yaml").relative
    centre = pattern_corners(here.target).mean(axis=0)
    turn = make_transform(matrix_from_rotvec([0.0, 0.0, math.radians(40)]), [0.0, 0.0, 0.0])
    board = here.target2base @ make_transform(np.eye(3), centre)  # the board centre's frame in the base
    moved = make_transform(np.eye(3), [0.0, 0.2, 0.0]) @ board @ turn @ make_transform(np.eye(3), -centre)
    start = moved @ _look(0.42) @ invert(here.cam2gripper)
    world_path = write_world(tmp_path / "there.yaml", {
        "schema_version": 1, "eye_in_hand": {"target2base": pose_vector_from_transform(moved).tolist()},
        "robot": {"start_gripper2base": pose_vector_from_transform(start).tolist()}})
    run = _run(world_path, tmp_path / "s", "--plan", str(tmp_path / "p.yaml"))
    assert run.exit_code == 0, run.output[-2000:]
    assert "the plan is relative to it" in run.output
    result = json.loads((tmp_path / "s" / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), load_world(world_path).cam2gripper)
    assert rotation < 1e-3 and translation < 1e-3
    # the stations went around the moved board: each view as planned, to the accuracy of the plan's X
    with Session.open(tmp_path / "s", readonly=True) as session:
        flange = np.array([r["gripper2base"] for r in session.ok_records()])
    views = invert(moved) @ flange @ here.cam2gripper
    left_out = [int(k) for k in re.findall(r"warning: planned station (\d+): .*: left out", run.output)]
    kept = [k for k in range(12) if k not in left_out]
    assert len(views) == len(kept) >= 9
    rot, trans = transform_distance(views, plan.cam2target[kept])
    assert np.all(rot < 5e-3) and np.all(trans < 5e-3)


def test_accuracy_plans_the_fewest_stations_that_meet_it_from_where_the_arm_stands(tmp_path):
    world_path = write_world(tmp_path / "w.yaml", random_world(3, "eye-in-hand"))
    uri = f"sim://?world={world_path}"
    run = CliRunner().invoke(app, ["handeye", "--robot", uri, "--camera", uri, "--out", str(tmp_path / "s"),
                                   "--accuracy", "0.4mrad,0.3mm", "--yes"], env=ENV)
    assert run.exit_code == 0, run.output[-2000:]
    fewest = re.search(r"^(\d+) stations is the fewest that meets 0.4 mrad, 0.3 mm$", run.output, re.M)
    assert fewest, run.output[-2000:]
    n = int(fewest.group(1))
    assert re.search(rf"^{n - 1} stations: bound .*: misses 0.4 mrad, 0.3 mm$", run.output, re.M) or n == 6
    plan = json.loads((tmp_path / "s" / "plan.json").read_text())
    predicted = plan["predicted"]
    assert predicted["bound_rotation_rad"] <= 0.4e-3 and predicted["bound_translation_m"] <= 0.3e-3
    planned = [s for s in plan["stations"] if not s["name"].startswith("probe-")]
    left_out = len(re.findall(r"warning: planned station \d+: .*: left out", run.output))
    assert len(planned) == n - left_out
    with Session.open(tmp_path / "s", readonly=True) as session:
        assert session.metadata["accuracy"] == [0.4e-3, 0.3e-3]


@pytest.mark.parametrize("extra, expected", [
    (["--stations", "12"], "give --stations N or --accuracy ROTATION,TRANSLATION, not both"),
    (["--plan", "PLAN"], "--accuracy plans the stations: give it without --plan"),
    ([], "--accuracy '0.4': expected ROTATION,TRANSLATION with units"),
])
def test_accuracy_refuses_what_it_cannot_go_with(tmp_path, extra, expected):
    from hecal.plans import plan_path

    uri = "sim://"
    extra = [str(plan_path("eye-in-hand-12")) if a == "PLAN" else a for a in extra]
    accuracy = "0.4" if not extra else "0.4mrad,0.3mm"
    run = CliRunner().invoke(app, ["handeye", "--robot", uri, "--camera", uri, "--out", str(tmp_path / "s"),
                                   "--accuracy", accuracy, "--yes", *extra], env=ENV)
    assert run.exit_code == 2, run.output
    assert expected in run.output
    assert not (tmp_path / "s").exists()
