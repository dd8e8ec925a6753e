"""Dry-runs with the simulated arm's kinematic error: the error of X against N, as ``hecal handeye
--dry-run`` gives it, and without and with ``--arm-error joint-offsets``.

For N = 6, 12, 24, 48 and seeds 1..SEEDS, one ``run_handeye(dry_run=True)`` each: its own answer is
the default (``--arm-error auto``: the arm error used where held-out prediction says it helps, the
camera's noise measured, the pixel refinement). The same session is then solved again by
:func:`hecal.jobs.handeye.solve_session` with ``none`` and with ``joint-offsets``, on the same
stations. Printed per N: the RMS over the seeds of the rotation (mrad) and translation (mm) error,
with its standard error, and the ratio of ``none`` to ``joint-offsets``.

The reference is the *identifiable* X (:meth:`hecal.cell.ur_kinematics.KinematicError.last_link_error`
composed with the simulated cam2gripper): the last link's errors (joint 6's zero, d6, alpha6) turn and
shift the flange by one constant transform whatever the joints, so the camera really sits at that X in
the flange frame the controller reports, and no hand-eye calibration can tell the two apart. The error
against the simulated mechanical truth is printed too. The *camera floor* is what the camera alone
allows: ``ml`` on the arm's true flange poses (the kinematic error known exactly) with the camera's
measured pose covariances, against the truth.

Run: ``python benchmarks/arm_error.py [--seeds 8] [--first-seed 1] [--sizes 6 12 24 48] [--jobs 2] [--save FILE.npz]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from hecal.acquisition.session import Session
from hecal.calibration.noise_choice import PoseNoise
from hecal.calibration.pipeline import calibrate
from hecal.fakes.cell import SimulatedCell, reset_cells
from hecal.geometry.se3 import transform_distance
from hecal.jobs.handeye import run_handeye, solve_session

SIZES = (6, 12, 24, 48)
MODES = ("default", "none", "joint-offsets")


def errors(n: int, seed: int) -> np.ndarray:
    """``(4, 2)`` rad / m: [default, none, joint-offsets] against the identifiable X, then the camera
    floor against the truth; and ``(3, 2)`` the three against the simulated truth, stacked: ``(7, 2)``."""
    cell = SimulatedCell(seed=seed)
    truth = cell.truth()[0]
    identifiable = cell.arm_error.last_link_error() @ truth
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "session"
        reset_cells()
        run_handeye(folder, stations=n, dry_run=True, seed=seed)
        answers = [np.asarray(json.loads((folder / "result.json").read_text())["transform"], dtype=float)]
        for mode in MODES[1:]:
            copy = Path(tmp) / mode
            shutil.copytree(folder, copy)
            answers.append(np.asarray(solve_session(copy, arm_error=mode).result["transform"], dtype=float))
        with Session.open(folder, readonly=True) as session:
            pairs, joints, setup = session.pose_pairs(), session.joints_rad(), session.metadata["setup"]
            pose_noise = PoseNoise.from_detections(session.detections(), session.intrinsics())
    true_flange = np.stack([cell.arm_error.true_flange(q) for q in joints])
    floor = calibrate(true_flange, pairs.target2cam, setup, pose_noise=pose_noise).transform
    rows = [transform_distance(x, identifiable) for x in answers] + [transform_distance(floor, truth)]
    rows += [transform_distance(x, truth) for x in answers]
    return np.array(rows, dtype=float)


def rms_with_error(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RMS over axis 0 and its standard error (first order: ``std(e^2) / (2 rms sqrt(k))``)."""
    squares = values**2
    rms = np.sqrt(squares.mean(axis=0))
    return rms, squares.std(axis=0) / (2 * np.maximum(rms, 1e-300) * np.sqrt(len(values)))


def cell_text(rms: np.ndarray, se: np.ndarray) -> str:
    return f"{rms[0] * 1e3:.3f}±{se[0] * 1e3:.3f} / {rms[1] * 1e3:.3f}±{se[1] * 1e3:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=1, help="seeds first..first + seeds - 1")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="station counts N")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (one dry-run each)")
    parser.add_argument("--save", help="also write every seed's errors (N, seed, row, rad / m) to this .npz")
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    sizes = args.sizes
    print(f"RMS error of X over seeds {seeds[0]}..{seeds[-1]}, mrad / mm (± its standard error)")
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        runs = {n: pool.map(errors, [n] * len(seeds), seeds) for n in sizes}
        table = {n: np.stack(list(runs[n])) for n in sizes}
    if args.save:
        np.savez(args.save, **{f"n{n}": table[n] for n in sizes})
    print("\nagainst the identifiable X (the X the stations can tell):")
    print(f"{'N':>3} | {'default (auto)':^27} | {'none':^27} | {'joint-offsets':^27} | {'none / joint-offsets':^15}"
          f" | {'camera floor':^27}")
    for n in sizes:
        rms, se = rms_with_error(table[n])
        ratio = rms[1] / rms[2]
        print(f"{n:>3} | " + " | ".join(cell_text(rms[k], se[k]) for k in range(3))
              + f" | {ratio[0]:>5.2f}x / {ratio[1]:.2f}x  | {cell_text(rms[3], se[3])}")
    print("\nagainst the simulated truth (the mechanical cam2gripper; the last link's error is in every answer):")
    print(f"{'N':>3} | {'default (auto)':^27} | {'none':^27} | {'joint-offsets':^27} | {'none / joint-offsets':^15}")
    for n in sizes:
        rms, se = rms_with_error(table[n][:, 4:])
        ratio = rms[1] / rms[2]
        print(f"{n:>3} | " + " | ".join(cell_text(rms[k], se[k]) for k in range(3))
              + f" | {ratio[0]:>5.2f}x / {ratio[1]:.2f}x")


if __name__ == "__main__":
    main()
