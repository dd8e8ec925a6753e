"""``hecal handeye`` from where the arm stands (hecal.jobs.locate) on many random cells: no plan,
no guess, no measured geometry.

The cells are those of tests/_cells.py (the board anywhere within reach at any yaw, the camera's
bracket up to 80 mm and 30 deg off the default, a start from which the camera sees the whole
board), seeds ``0 .. --cells - 1`` per setup, on two paths:

* ``sim``: the simulated arm and camera (``sim://?world=W.yaml``) in this process, 12 plan stations,
  as tests/jobs/test_locate.py runs one of them;
* ``ur``: the installed command, the ur:// driver and ur_rtde against the fake UR controller (its
  own process, its arm at the world's start, motion at 10x), the camera on the fake arm's true
  flange (``sim://?follow=HOST&world=W.yaml``), as tests/jobs/test_ur_locate.py runs one of them;
  the cells run two at a time, each with its own controller.

Prints one row per cell: the exit code, the error of the answer against the world's truth (mrad,
mm; the suite's bound is 1 mrad / 1 mm), the probe's 13 stations' largest turn (deg) and shift
(mm) from the start (its bounds 10 deg / 30 mm), the plan's largest offset from the start flange
position (mm; ur path, its box 300 mm), the stations measured and the wall time; then, per path
and setup, the worst error and how many cells met the bound.
Run: ``python benchmarks/locate.py`` (``--cells 8 --paths sim,ur``; about 15 min on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import yaml
from typer.testing import CliRunner

from hecal.acquisition.session import Session
from hecal.cell.world import load_world
from hecal.cli import app
from hecal.fakes import cell as sim
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import transform_distance, transform_from_pose_vector

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _cells import random_world, write_world  # noqa: E402  (the repository's tests/_cells.py)

SETUPS = ("eye-in-hand", "eye-to-hand")
PROBE_STATIONS = 13
BOUND_RAD, BOUND_M = 1e-3, 1e-3
#: As tests/jobs/test_ur_locate.py runs the ur:// path.
TIME_SCALE = 10.0
ARM_OPTIONS = "?speed_m_s=0.25&accel_m_s2=0.5&settle_delay_s=0.05"
HECAL = [str(Path(sys.executable).parent / "hecal")]


def _figures(world_path: Path, out: Path, setup: str, exit_code: int, commanded, wall_s: float) -> dict:
    row = {"exit": exit_code, "wall_s": wall_s, "error_mrad": math.nan, "error_mm": math.nan,
           "probe_deg": math.nan, "probe_mm": math.nan, "plan_mm": math.nan, "stations": 0}
    if exit_code != 0 or not (out / "result.json").is_file():
        return row
    world = load_world(world_path)
    result = json.loads((out / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), world.geometry(setup)[0])
    start = world.robot.start_gripper2base
    if commanded is None:  # the sim path: the probe as the session recorded it
        with Session.open(out, readonly=True) as session:
            records = sorted(session.records, key=lambda r: r["index"])
        commanded = np.array([r["gripper2base"] for r in records])
    rot, trans = transform_distance(commanded[:PROBE_STATIONS], start[None])
    offset = np.abs(commanded[PROBE_STATIONS:, :3, 3] - start[:3, 3])
    row.update(error_mrad=rotation * 1e3, error_mm=translation * 1e3, probe_deg=float(np.degrees(rot.max())),
               probe_mm=float(trans.max() * 1e3), plan_mm=float(offset.max() * 1e3) if len(offset) else math.nan,
               stations=len(result["stations_used"]))
    return row


def sim_cell(root: Path, setup: str, seed: int) -> dict:
    folder = root / f"sim-{setup}-{seed}"
    folder.mkdir()
    sim.reset_cells()
    world_path = write_world(folder / "w.yaml", random_world(seed, setup))
    uri = f"sim://?world={world_path}"
    began = time.perf_counter()
    run = CliRunner().invoke(app, ["handeye", "--robot", uri, "--camera", uri, "--out", str(folder / "s"),
                                   "--setup", setup, "--stations", "12", "--yes"], env={"COLUMNS": "200"})
    wall = time.perf_counter() - began
    return _figures(world_path, folder / "s", setup, run.exit_code, None, wall)


def ur_cell(root: Path, setup: str, seed: int) -> dict:
    folder = root / f"ur-{setup}-{seed}"
    folder.mkdir()
    world_path = write_world(folder / "w.yaml", random_world(seed, setup))
    target = folder / "target.yaml"
    target.write_text(yaml.safe_dump(load_world(world_path).target.to_dict(), sort_keys=False), encoding="utf-8")
    began = time.perf_counter()
    with FakeURController(world=world_path, seed=seed, time_scale=TIME_SCALE) as ur:
        run = subprocess.run(HECAL + ["handeye", "--robot", ur.uri + ARM_OPTIONS, "--camera",
                                      f"sim://?follow={ur.host}&world={world_path}", "--target", str(target),
                                      "--setup", setup, "--yes", "-o", str(folder / "s")],
                             capture_output=True, text=True, timeout=600)
        targets = ur.sim("targets")["targets"]
    wall = time.perf_counter() - began
    commanded = transform_from_pose_vector(np.array([t["flange_pose"] for t in targets], dtype=float)) \
        if targets else np.zeros((0, 4, 4))
    return _figures(world_path, folder / "s", setup, run.returncode, commanded, wall)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", type=int, default=8, help="random cells per setup (seeds 0..N-1)")
    parser.add_argument("--paths", default="sim,ur", help="sim, ur or both (comma-separated)")
    parser.add_argument("--setups", default=",".join(SETUPS))
    args = parser.parse_args()
    paths, setups = args.paths.split(","), args.setups.split(",")
    cells = [(setup, seed) for seed in range(args.cells) for setup in setups]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if "sim" in paths:
            for setup, seed in cells:
                rows["sim", setup, seed] = sim_cell(root, setup, seed)
        if "ur" in paths:
            with ThreadPoolExecutor(max_workers=2) as pool:
                futures = {("ur", setup, seed): pool.submit(ur_cell, root, setup, seed) for setup, seed in cells}
                rows.update({key: future.result() for key, future in futures.items()})
    print(f"{'path':4s} {'setup':12s} {'cell':>4s} {'exit':>4s} {'err mrad':>8s} {'err mm':>7s} {'probe deg':>9s} "
          f"{'probe mm':>8s} {'plan mm':>7s} {'N':>3s} {'wall s':>7s}")
    for (path, setup, seed), r in sorted(rows.items()):
        print(f"{path:4s} {setup:12s} {seed:4d} {r['exit']:4d} {r['error_mrad']:8.3f} {r['error_mm']:7.3f} "
              f"{r['probe_deg']:9.2f} {r['probe_mm']:8.2f} {r['plan_mm']:7.1f} {r['stations']:3d} {r['wall_s']:7.1f}")
    print()
    for path in paths:
        for setup in setups:
            group = [r for (p, s, _), r in rows.items() if p == path and s == setup]
            met = sum(r["exit"] == 0 and r["error_mrad"] < BOUND_RAD * 1e3 and r["error_mm"] < BOUND_M * 1e3
                      for r in group)
            print(f"{path} {setup}: worst {max(r['error_mrad'] for r in group):.3f} mrad, "
                  f"{max(r['error_mm'] for r in group):.3f} mm; {met} of {len(group)} cells within "
                  f"{BOUND_RAD * 1e3:g} mrad / {BOUND_M * 1e3:g} mm")
    print("(probe bounds: 10 deg, 30 mm from the start; the ur path's plan box: 300 mm about the start flange "
          "position; wall s: the ur path's cells run two at a time)")


if __name__ == "__main__":
    main()
