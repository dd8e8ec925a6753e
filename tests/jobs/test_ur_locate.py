"""hecal handeye from where the arm stands (hecal.jobs.locate) on the real client path: the installed
command, the ur:// driver and ur_rtde against the fake UR controller (its own process, its arm
standing at each random world's start pose), and a simulated camera on the fake arm's true flange
that takes the same world (``sim://?follow=HOST&world=W.yaml``). No plan, no guess.

On a random cell (tests/_cells.py, :data:`CELL`), eye-in-hand and eye-to-hand: exit 0, the answer within 1 mrad /
1 mm of the world's truth, and every target the controller was ever sent (``ur.sim("targets")``)
inside its bounds: the probe's 13 stations (the start, 6 translations, 6 turns) within 10 deg and
30 mm of the start, the plan's within its box of +-0.3 m about the start flange position. A start
that sees only part of the board, sees it too far away or edge-on is refused in one line before anything moves.

A cell costs about 22 s of wall time on its own here (2 cores): the fake's motion is a small part
of it (about 3 s at :data:`TIME_SCALE`), the rest is the rendering, the settling reads, the
probe's estimate, the planning and the final solve. Much of it is waiting, so the two cells run
at the same time (:data:`WORKERS`), each with its own controller and command. The suite runs one
cell per setup; ``python benchmarks/locate.py --paths ur`` runs the same job and prints the same
figures on 8 cells per setup.
"""

import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import yaml
from _cells import random_world, write_world  # noqa: E402

from hecal.acquisition.devices import open_camera
from hecal.cell.world import load_world
from hecal.errors import BadInputError, DriverInitError
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import (
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    transform_distance,
    transform_from_pose_vector,
)
from hecal.jobs.locate import DEFAULT_MAX_TRAVEL_M, PLAN_FILE
from hecal.planning.plans import plan_from_dict
from hecal.planning.probe import PROBE_CAP_ROTATION_RAD, PROBE_CAP_TRANSLATION_M
from hecal.planning.views import pattern_corners

HECAL = [str(Path(sys.executable).parent / "hecal")]  # the installed command, as a user runs it
#: The random cell (tests/_cells.py seed) of each setup the suite runs.
CELL = 0
SETUPS = ("eye-in-hand", "eye-to-hand")
WORKERS = max(1, min(2, os.cpu_count() or 1))
TIME_SCALE = 10.0
ARM_OPTIONS = "?speed_m_s=0.25&accel_m_s2=0.5&settle_delay_s=0.05"
PROBE_STATIONS = 13  # the start, 6 translations, 6 turns
#: What a commanded target may differ from the world's start by: the driver plans from the pose the
#: controller reports there (its encoders' noise, a few microns and microradians).
READ_SLACK = 1e-4


def _target_file(world_path: Path) -> Path:
    path = world_path.with_name(world_path.stem + "-target.yaml")
    path.write_text(yaml.safe_dump(load_world(world_path).target.to_dict(), sort_keys=False), encoding="utf-8")
    return path


def _handeye(ur, world_path: Path, out: Path, setup: str) -> subprocess.CompletedProcess:
    command = HECAL + ["handeye", "--robot", ur.uri + ARM_OPTIONS, "--camera", f"sim://?follow={ur.host}&world={world_path}",
                       "--target", str(_target_file(world_path)), "--setup", setup, "--yes", "-o", str(out)]
    return subprocess.run(command, capture_output=True, text=True, timeout=300)


def _flange_poses(targets: list) -> np.ndarray:
    assert all(t["flange_pose"] is not None for t in targets), targets
    return transform_from_pose_vector(np.array([t["flange_pose"] for t in targets], dtype=float))


def _cell_run(folder: Path, setup: str, seed: int) -> dict:
    """One random cell, its own fake controller (the arm at the world's start) and command."""
    folder.mkdir(parents=True)
    world_path = write_world(folder / "w.yaml", random_world(seed, setup))
    began = time.perf_counter()
    with FakeURController(world=world_path, seed=seed, time_scale=TIME_SCALE) as ur:
        run = _handeye(ur, world_path, folder / "s", setup)
        targets = ur.sim("targets")["targets"]
    return {"run": run, "targets": targets, "world": world_path, "out": folder / "s",
            "wall_s": time.perf_counter() - began}


@pytest.fixture(scope="module")
def cell_runs(request, tmp_path_factory):
    """The run of every selected cell, all started at once on :data:`WORKERS` threads:
    ``(setup, seed) -> Future``."""
    root = tmp_path_factory.mktemp("ur-locate")
    selected = [(item.callspec.params["setup"], item.callspec.params["seed"]) for item in request.session.items
                if getattr(item, "originalname", "") == "test_a_random_cell_calibrates_from_where_the_arm_stands"
                and item.path == request.path]  # test_locate.py has a test of the same name
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        yield {(setup, seed): pool.submit(_cell_run, root / f"{setup}-{seed}", setup, seed)
               for setup, seed in sorted(selected, key=lambda cell: (cell[1], cell[0]))}


@pytest.mark.parametrize("seed", [CELL])
@pytest.mark.parametrize("setup", SETUPS)
def test_a_random_cell_calibrates_from_where_the_arm_stands(cell_runs, setup, seed):
    cell = cell_runs[setup, seed].result()
    run, targets, out = cell["run"], cell["targets"], cell["out"]
    world = load_world(cell["world"])
    assert run.returncode == 0, run.stdout[-2500:] + run.stderr[-2500:]
    result = json.loads((out / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), world.geometry(setup)[0])
    print(f"{setup} cell {seed}: {rotation * 1e3:.2f} mrad, {translation * 1e3:.2f} mm, {len(targets)} targets, "
          f"{cell['wall_s']:.1f} s")
    assert rotation < 1e-3 and translation < 1e-3, f"{rotation * 1e3:.2f} mrad, {translation * 1e3:.2f} mm"

    # the controller was sent exactly the session's stations (probe, then plan), one motion each
    plan = plan_from_dict(json.loads((out / PLAN_FILE).read_text()), PLAN_FILE)
    commanded = _flange_poses(targets)
    assert len(commanded) == len(plan) > PROBE_STATIONS
    rot, trans = transform_distance(commanded, plan.gripper2base)
    assert np.all(rot < 1e-6) and np.all(trans < 1e-6)
    assert {t["command"] for t in targets} <= {"moveL", "moveJ"}

    start = world.robot.start_gripper2base
    rot, trans = transform_distance(commanded[:PROBE_STATIONS], start[None])
    assert np.all(rot <= PROBE_CAP_ROTATION_RAD + READ_SLACK), np.degrees(rot)
    assert np.all(trans <= PROBE_CAP_TRANSLATION_M + READ_SLACK), trans
    assert trans[0] < READ_SLACK and rot[0] < READ_SLACK  # the first target is the start itself
    offset = np.abs(commanded[PROBE_STATIONS:, :3, 3] - start[:3, 3])
    assert np.all(offset <= DEFAULT_MAX_TRAVEL_M + READ_SLACK), offset.max()


#: A board 75 x 60 mm: 0.6 m away it covers 1 % of the image.
SMALL_BOARD = {"type": "charuco", "columns": 5, "rows": 4, "square_size_m": 0.015, "marker_size_m": 0.011,
               "dictionary": "DICT_5X5_100", "origin": "center"}


def _world_with_start(tmp_path, view: np.ndarray, target: dict | None = None) -> Path:
    """The default world (with ``target`` when given) and the arm where the camera sees the board
    from ``view`` (cam2target)."""
    default = load_world()
    start = default.target2base @ view @ invert(default.cam2gripper)
    return write_world(tmp_path / "w.yaml", {"schema_version": 1, "setup": "eye-in-hand", "robot": {
        "start_gripper2base": pose_vector_from_transform(start).tolist()}} | ({"target": target} if target else {}))


def _look(distance_m: float, tilt_rad: float = 0.0, shift_m=(0.0, 0.0)) -> np.ndarray:
    """cam2target: the camera ``distance_m`` from a point ``shift_m`` beside the board's centre,
    tilted by ``tilt_rad`` about the board's x axis."""
    centre = pattern_corners(load_world().target).mean(axis=0) + [shift_m[0], shift_m[1], 0.0]
    tilt = matrix_from_rotvec([tilt_rad, 0.0, 0.0])
    return make_transform(tilt, centre - tilt[:, 2] * distance_m)


@pytest.mark.parametrize("view, target, expected", [
    (_look(0.4, 0.0, (0.2, 0.0)), None, "jog the arm until the camera sees the whole board: "),
    (make_transform(np.eye(3), [0.0, 0.0, -0.6]), SMALL_BOARD, "the board is too far or too small in the image"),
    (_look(0.45, math.radians(64)), None, "the board is seen almost edge-on"),
], ids=["cut", "too-small", "edge-on"])
def test_a_bad_start_is_refused_in_one_line_and_nothing_moves(tmp_path, view, target, expected):
    world_path = _world_with_start(tmp_path, view, target)
    with FakeURController(world=world_path, time_scale=TIME_SCALE) as ur:
        run = _handeye(ur, world_path, tmp_path / "s", "eye-in-hand")
        state, targets = ur.sim("state"), ur.sim("targets")["targets"]
    assert run.returncode == 2, run.stdout[-2000:] + run.stderr[-2000:]
    lines = [line for line in (run.stdout + run.stderr).splitlines() if line.strip()]
    assert lines[-1].startswith(f"error: {expected}"), lines[-1]
    assert lines[-1].endswith("nothing moved") and sum(line.startswith("error:") for line in lines) == 1
    assert targets == [] and state["moves_started"] == 0
    assert not (tmp_path / "s").exists()


def test_a_start_the_fake_cannot_reach_is_one_line_at_startup(tmp_path):
    world = random_world(0, "eye-in-hand")
    world["robot"]["start_gripper2base"] = [0.95, 0.0, 0.4, math.pi, 0.0, 0.0]  # 0.95 m out: beyond a UR5e
    world_path = write_world(tmp_path / "far.yaml", world)
    with pytest.raises(BadInputError, match=r"^.*far\.yaml: the fake UR5e cannot start with its flange at "
                                            r"\[950, 0, 400\] mm: .*: give a start_gripper2base within its reach$"):
        FakeURController(world=world_path).start()
    run = subprocess.run([sys.executable, "-m", "hecal.fakes.ur_controller", "--host", "127.0.0.3", "--world",
                          str(world_path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stdout.count("\n") == 1 and run.stdout.startswith("error: ") and "cannot start" in run.stdout


def test_the_arm_starts_at_the_world_start_and_the_camera_must_take_the_same_world(tmp_path):
    world_path = write_world(tmp_path / "w.yaml", random_world(1, "eye-to-hand"))
    start = load_world(world_path).robot.start_gripper2base
    with FakeURController(world=world_path, time_scale=TIME_SCALE) as ur:
        rot, trans = transform_distance(np.asarray(ur.sim("truth")["flange2base"]), start)
        assert rot < 5e-3 and trans < 2e-3  # the true arm, off its nominal geometry by the world's accuracy
        assert ur.sim("world")["source"] == str(world_path.resolve())
        with open_camera(f"sim://?follow={ur.host}&world={world_path}") as camera:
            assert camera.grab().image.shape[::-1] == tuple(camera.intrinsics().image_size)
        with pytest.raises(DriverInitError, match=r"the camera's world \(the shipped default world\) is not the fake "
                                                  r"controller's \(.*w\.yaml\): give the camera world="):
            open_camera(f"sim://?follow={ur.host}")
        assert ur.sim("targets")["targets"] == []
