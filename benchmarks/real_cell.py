"""The real-cell path without a robot: ``run_handeye`` through the ur:// driver and the real ur_rtde
client against the fake UR controller (its own process), the camera a simulated one riding on the
fake arm's true flange (``sim://?follow=HOST``), beside the dry-run of the same stations.

Rows: the dry-run of the shipped plan; the shipped plan through ``ur://`` and the fake controller;
and a calibration from a random start with no plan (``hecal.jobs.locate``: start view, probe, a plan
for that cell) against the fake controller, whose arm stands at the start of a random world
(tests/_cells.py, eye-in-hand and eye-to-hand, cell :data:`RANDOM_CELL`), the camera taking the
same world.

Prints, per run: stations, wall time, time in motion (the fake's own record of every motion it
was commanded, ``ur.sim("targets")``: wall time at ``TIME_SCALE``, and what it would be at the
commanded speed), time per station (move + settle, grab, detect), the error of the answer against
the simulated truth, and the hold-out verification (measured vs predicted). The fake's motion runs
``TIME_SCALE`` times faster than the commanded 0.25 m/s, so the times are the driver's and the
client's overhead plus a scaled motion, not a real arm's.
Run: ``python benchmarks/real_cell.py``.
"""

from __future__ import annotations

import importlib.resources
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from hecal.cell.world import load_world
from hecal.fakes.cell import get_cell, reset_cells
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import transform_distance
from hecal.jobs.handeye import run_handeye
from hecal.planning.plans import load_plan

TIME_SCALE = 5.0
ARM_OPTIONS = "?speed=0.25&accel=0.5&settle_delay=0.05"
#: The random cell (tests/_cells.py seed) of the rows calibrated from a random start.
RANDOM_CELL = 0


def _yes(plan, question=None) -> bool:
    return True


def ur5e_plan():
    """The shipped 12-station plan (planned for a UR5e: every station has a joint solution)."""
    return load_plan(str(importlib.resources.files("hecal.plans") / "eye-in-hand-12.yaml"))


def figures(folder: Path, total: float, truth: np.ndarray | None = None, targets: list | None = None) -> dict:
    """The row of one run in ``folder``: ``truth`` the true X (default: the shipped world's
    eye-in-hand one), ``targets`` the fake controller's record of its motions (None: a dry-run)."""
    records = [json.loads(line) for line in (folder / "stations.jsonl").read_text().splitlines()]
    timings = [r.get("timings_s") or {} for r in records]
    result = json.loads((folder / "result.json").read_text())
    truth = get_cell().truth("eye-in-hand")[0] if truth is None else truth
    rotation, translation = transform_distance(np.asarray(result["transform"]), truth)
    verification = result["verification"]
    motion = None if targets is None else float(sum(t["duration_s"] or 0.0 for t in targets))
    return {
        "stations": len(records), "total_s": total, "motion_s": motion,
        "move_settle_s": float(np.mean([t.get("move_settle", 0.0) for t in timings])),
        "grab_s": float(np.mean([t.get("grab", 0.0) for t in timings])),
        "detect_s": float(np.mean([t.get("detect", 0.0) for t in timings])),
        "error_mrad": rotation * 1e3, "error_mm": translation * 1e3,
        "holdout_mrad": verification.get("rms_rotation_mrad"), "predicted_mrad": verification.get(
            "predicted_rms_rotation_mrad"),
        "holdout_mm": verification.get("rms_translation_mm"), "predicted_mm": verification.get(
            "predicted_rms_translation_mm"),
    }


def random_start(folder: Path, setup: str, seed: int = RANDOM_CELL) -> dict:
    """A calibration with no plan from the start of random cell ``seed`` (tests/_cells.py), the fake
    controller's arm standing there and the camera taking the same world."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _cells import random_world, write_world

    folder.mkdir()
    world_path = write_world(folder / "world.yaml", random_world(seed, setup))
    world = load_world(world_path)
    target_path = folder / "target.yaml"
    target_path.write_text(yaml.safe_dump(world.target.to_dict(), sort_keys=False), encoding="utf-8")
    with FakeURController(world=world_path, seed=seed, time_scale=TIME_SCALE) as ur:
        reset_cells()
        start = time.perf_counter()
        run_handeye(folder / "session", robot=ur.uri + ARM_OPTIONS, camera=f"sim://?follow={ur.host}&world={world_path}",
                    target=target_path, setup=setup, confirm=_yes)
        total = time.perf_counter() - start
        targets = ur.sim("targets")["targets"]
    return figures(folder / "session", total, world.geometry(setup)[0], targets)


def main() -> None:
    plan = ur5e_plan()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        reset_cells()
        start = time.perf_counter()
        run_handeye(Path(tmp) / "dry", dry_run=True, plan=plan)
        rows["dry-run (sim://), shipped plan"] = figures(Path(tmp) / "dry", time.perf_counter() - start)
        with FakeURController(time_scale=TIME_SCALE) as ur:
            reset_cells()
            start = time.perf_counter()
            run_handeye(Path(tmp) / "ur", robot=ur.uri + ARM_OPTIONS, camera=f"sim://?follow={ur.host}", plan=plan,
                        confirm=_yes)
            total = time.perf_counter() - start
            rows["ur:// + fake, shipped plan"] = figures(Path(tmp) / "ur", total, targets=ur.sim("targets")["targets"])
        for setup in ("eye-in-hand", "eye-to-hand"):
            rows[f"ur:// + fake, random start, {setup}"] = random_start(Path(tmp) / f"random-{setup}", setup)
    print(f"{'run':40s} {'N':>3s} {'total s':>8s} {'motion s (1x)':>14s} {'move s':>7s} {'grab s':>7s} "
          f"{'detect s':>8s} {'err mrad':>8s} {'err mm':>7s} {'hold-out mrad (pred)':>21s} {'hold-out mm (pred)':>19s}")
    for name, r in rows.items():
        motion = "-" if r["motion_s"] is None else f"{r['motion_s']:.2f} ({r['motion_s'] * TIME_SCALE:.1f})"
        print(f"{name:40s} {r['stations']:3d} {r['total_s']:8.2f} {motion:>14s} {r['move_settle_s']:7.3f} "
              f"{r['grab_s']:7.3f} {r['detect_s']:8.3f} {r['error_mrad']:8.3f} {r['error_mm']:7.3f} "
              f"{r['holdout_mrad']:10.3f} ({r['predicted_mrad']:.3f}) "
              f"{r['holdout_mm']:10.3f} ({r['predicted_mm']:.3f})")
    print(f"(the fake arm moves {TIME_SCALE:g}x faster than commanded: motion s is its wall time in motion, (1x) at "
          "the commanded speed; move s, grab s, detect s are per station; the dry-run's arm runs on simulated time; "
          f"random start: no plan, random cell {RANDOM_CELL} of tests/_cells.py, the probe's 13 stations and the "
          "plan made for that cell; the shipped plan's fake arm is the default UR5e, off by 0.2 mm and 0.4 mrad "
          "per DH parameter, the random starts' fakes take their world's accuracy, 0.5 mm and 0.5 mrad RMS at "
          "the flange)")


if __name__ == "__main__":
    main()
