"""Dry-runs with the simulated arm's kinematic error: the error of X against N, with and without
``--arm-error joint-offsets``.

For N = 6, 12, 24, 48 and seeds 1..SEEDS, one ``run_handeye(dry_run=True)`` each; the session's
pose pairs and joints are then solved by ``ml`` without and with the arm error, in the same process
on the same stations, and the RMS over seeds of the rotation (mrad) and translation (mm) error
against the simulated truth is printed with their ratio.

The last link's errors (joint 6's zero, d6, alpha6) turn and shift the flange by one fixed
transform whatever the joints (``Rz`` and ``Tz`` commute): no hand-eye calibration can tell it
from X. So the error is also given against the *identifiable* X, the simulated truth with that
transform folded in (``X_id = L6_nominal^-1 L6_true X``).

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
from hecal.fakes.cell import SimulatedCell, reset_cells
from hecal.geometry.dh import dh_links
from hecal.geometry.se3 import transform_distance
from hecal.jobs.handeye import run_handeye


def identifiable_truth(seed: int) -> np.ndarray:
    """``(4, 4)`` cam2gripper as far as the stations can tell it: the true X with the last link's
    (constant) error folded in, for the default world's cell of ``seed``."""
    cell = SimulatedCell(seed=seed)
    error, x = cell.arm_error, cell.truth()[0]
    nominal = dh_links(0.0, error.nominal.d[5], error.nominal.a[5], error.nominal.alpha[5])
    true = dh_links(error.offsets[5], error.true.d[5], error.true.a[5], error.true.alpha[5])
    return np.linalg.inv(nominal) @ true @ x


def errors(n: int, seed: int) -> np.ndarray:
    """``(2, 2, 2)``: [without, with the arm error] x [against the truth, against the identifiable
    truth] x [rotation (rad), translation (m)] error of X."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "s"
        reset_cells()
        run_handeye(folder, stations=n, dry_run=True, seed=seed)
        with Session.open(folder, readonly=True) as session:
            pairs, joints, meta = session.pose_pairs(), session.joints_rad(), session.metadata
    truths = (np.asarray(meta["truth"]["transform"], dtype=float), identifiable_truth(seed))
    out = []
    for mode in ("none", "joint-offsets"):
        result = calibrate(pairs.gripper2base, pairs.target2cam, meta["setup"], joints_rad=joints,
                           arm_kinematics=ARM_MODELS["ur5e"], arm_error=mode)
        out.append([[float(v) for v in transform_distance(result.transform, truth)] for truth in truths])
    return np.array(out)


def main() -> None:
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print(f"RMS error of X over seeds 1..{seeds}, mrad / mm: ml without and with --arm-error joint-offsets")
    print(f"{'N':>3} | {'against the simulated truth':^40} | {'against the identifiable truth':^40}")
    print(f"{'':>3} | {'plain':>13} {'arm error':>13} {'ratio':>11} | {'plain':>13} {'arm error':>13} {'ratio':>11}")
    for n in (6, 12, 24, 48):
        runs = np.stack([errors(n, seed) for seed in range(1, seeds + 1)])
        rms = np.sqrt(np.mean(runs**2, axis=0)) * 1e3
        cells = []
        for k in (0, 1):
            plain, arm = rms[0, k], rms[1, k]
            cells.append(f"{plain[0]:>6.3f}/{plain[1]:.3f} {arm[0]:>6.3f}/{arm[1]:.3f} "
                         f"{plain[0] / arm[0]:>5.2f}x/{plain[1] / arm[1]:.2f}x")
        print(f"{n:>3} | " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
