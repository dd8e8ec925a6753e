"""Dry-runs with the simulated arm's kinematic error: the error of X against N, with and without
``--arm-error joint-offsets``.

For N = 6, 12, 24, 48 and seeds 1..SEEDS, one ``run_handeye(dry_run=True)`` each; the session's
pose pairs and joints are then solved by ``ml`` without and with the arm error, in the same process
on the same stations, and the RMS over seeds of the rotation (mrad) and translation (mm) error
against the simulated truth is printed with their ratio.

Run: ``python benchmarks/arm_error.py [SEEDS]``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from hecal.acquisition.session import Session
from hecal.calibration.pipeline import calibrate
from hecal.cell.ur_kinematics import ARM_MODELS
from hecal.fakes.cell import reset_cells
from hecal.geometry.se3 import transform_distance
from hecal.jobs.handeye import run_handeye


def errors(n: int, seed: int) -> np.ndarray:
    """``(2, 2)``: rotation (rad) and translation (m) error of X without and with the arm error."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "s"
        reset_cells()
        run_handeye(folder, stations=n, dry_run=True, seed=seed)
        with Session.open(folder, readonly=True) as session:
            pairs, joints, meta = session.pose_pairs(), session.joints_rad(), session.metadata
    truth = np.asarray(meta["truth"]["transform"], dtype=float)
    out = []
    for mode in ("none", "joint-offsets"):
        result = calibrate(pairs.gripper2base, pairs.target2cam, meta["setup"], joints_rad=joints,
                           arm_kinematics=ARM_MODELS["ur5e"], arm_error=mode)
        out.append([float(v) for v in transform_distance(result.transform, truth)])
    return np.array(out)


def main() -> None:
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print(f"{'N':>3} {'plain mrad':>10} {'plain mm':>9} {'arm mrad':>9} {'arm mm':>7} {'rot x':>6} {'trans x':>7}")
    for n in (6, 12, 24, 48):
        runs = np.stack([errors(n, seed) for seed in range(1, seeds + 1)])
        rms = np.sqrt(np.mean(runs**2, axis=0))
        print(f"{n:>3} {rms[0, 0] * 1e3:>10.3f} {rms[0, 1] * 1e3:>9.3f} {rms[1, 0] * 1e3:>9.3f} "
              f"{rms[1, 1] * 1e3:>7.3f} "
              f"{rms[0, 0] / rms[1, 0]:>6.2f} {rms[0, 1] / rms[1, 1]:>7.2f}", flush=True)


if __name__ == "__main__":
    main()
