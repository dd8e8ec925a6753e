"""The real-cell path without a robot: ``run_handeye`` through the ur:// driver and the real ur_rtde
client against the fake UR controller (its own process), the camera a simulated one riding on the
fake arm's true flange (``sim://?follow=HOST``), beside the dry-run of the same stations.

Prints, per run: wall time, time per station (move + settle, grab, detect), the error of the answer
against the simulated truth, and the hold-out verification (measured vs predicted). The fake's
motion runs ``TIME_SCALE`` times faster than the commanded 0.25 m/s, so the times are the driver's
and the client's overhead plus a scaled motion, not a real arm's.
Run: ``python benchmarks/real_cell.py``.
"""

from __future__ import annotations

import importlib.resources
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from hecal.fakes.cell import get_cell, reset_cells
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import transform_distance
from hecal.jobs.handeye import run_handeye
from hecal.planning.plans import load_plan

TIME_SCALE = 5.0


def ur5e_plan():
    """The shipped 12-station plan (planned for a UR5e: every station has a joint solution)."""
    return load_plan(str(importlib.resources.files("hecal.plans") / "eye-in-hand-12.yaml"))


def figures(folder: Path, total: float) -> dict:
    records = [json.loads(line) for line in (folder / "stations.jsonl").read_text().splitlines()]
    timings = [r.get("timings_s") or {} for r in records]
    result = json.loads((folder / "result.json").read_text())
    rotation, translation = transform_distance(np.asarray(result["transform"]), get_cell().truth("eye-in-hand")[0])
    verification = result["verification"]
    return {
        "stations": len(records), "total_s": total,
        "move_settle_s": float(np.mean([t.get("move_settle", 0.0) for t in timings])),
        "grab_s": float(np.mean([t.get("grab", 0.0) for t in timings])),
        "detect_s": float(np.mean([t.get("detect", 0.0) for t in timings])),
        "error_mrad": rotation * 1e3, "error_mm": translation * 1e3,
        "holdout_mrad": verification.get("rms_rotation_mrad"), "predicted_mrad": verification.get(
            "predicted_rms_rotation_mrad"),
        "holdout_mm": verification.get("rms_translation_mm"), "predicted_mm": verification.get(
            "predicted_rms_translation_mm"),
    }


def main() -> None:
    plan = ur5e_plan()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        reset_cells()
        start = time.perf_counter()
        run_handeye(Path(tmp) / "dry", dry_run=True, plan=plan)
        rows["dry-run (sim://)"] = figures(Path(tmp) / "dry", time.perf_counter() - start)
        with FakeURController(time_scale=TIME_SCALE) as ur:
            reset_cells()
            start = time.perf_counter()
            run_handeye(Path(tmp) / "ur", robot=ur.uri + "?speed=0.25&accel=0.5&settle_delay=0.05",
                        camera=f"sim://?follow={ur.host}", plan=plan, confirm=lambda plan, question=None: True)
            rows["ur:// + fake controller"] = figures(Path(tmp) / "ur", time.perf_counter() - start)
    print(f"{'run':26s} {'N':>3s} {'total s':>8s} {'move s':>7s} {'grab s':>7s} {'detect s':>8s} "
          f"{'err mrad':>8s} {'err mm':>7s} {'hold-out mrad (pred)':>21s} {'hold-out mm (pred)':>19s}")
    for name, r in rows.items():
        print(f"{name:26s} {r['stations']:3d} {r['total_s']:8.2f} {r['move_settle_s']:7.3f} {r['grab_s']:7.3f} "
              f"{r['detect_s']:8.3f} {r['error_mrad']:8.3f} {r['error_mm']:7.3f} "
              f"{r['holdout_mrad']:10.3f} ({r['predicted_mrad']:.3f}) "
              f"{r['holdout_mm']:10.3f} ({r['predicted_mm']:.3f})")
    print(f"(the fake arm moves {TIME_SCALE:g}x faster than commanded; the dry-run's arm runs on simulated time)")


if __name__ == "__main__":
    main()
