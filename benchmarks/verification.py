"""Verification against N (Tsai & Lenz 1989, Sec. IV-B) on a dry-run, on real data and on the paper's setup.

Prints, as Markdown tables:

1. a 24-station dry-run (eye-in-hand, simulated UR-class arm, rendered 1280x800 frames): the table
   against N (calibrate on N = 4, 6, ... 12 stations spread over the run, verify on the rest),
   k-fold and leave-one-out, the held-out reprojection error, the uncertainty, and the error
   against the simulated truth;
2. MoveIt Calibration's 50 real eye-to-hand pose pairs (``tests/data/moveit-eye-to-hand``): the same figures;
3. Tsai & Lenz's simulation setup (Sec. IV-A noise, 30 deg ring of 2N stations, solve on every
   other station, verify on the rest), mean over trials, beside the paper's table ends.

Run: ``python benchmarks/verification.py [--trials T] [--bootstrap B]``. BLAS is pinned to one
thread before numpy loads (small problems; on a loaded 2-core machine OpenBLAS's threads made the
same verification 3-4x slower).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from hecal.calibration.posefiles import load_pose_pairs  # noqa: E402
from hecal.calibration.verify import Verification, verify_holdout, verify_pose_pairs  # noqa: E402
from hecal.fakes import cell  # noqa: E402
from hecal.fakes.synthetic import tsai_lenz_ring  # noqa: E402
from hecal.geometry.noise import TSAI_LENZ_NOISE  # noqa: E402
from hecal.jobs.handeye import run_handeye  # noqa: E402
from hecal.jobs.verify_folder import verify_session  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
MOVEIT = REPO / "tests" / "data" / "moveit-eye-to-hand" / "pose_samples.json"
MIL_MM = 0.0254
#: Tsai & Lenz's verification table (1989, Sec. IV-B), its ends: N -> (rotation mrad, translation mil).
PAPER = {4: (4.568, 23.238), 12: (2.782, 12.516)}


def _f(value, digits=2) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def print_report(title: str, report: Verification, seconds: float) -> None:
    print(f"\n### {title}\n")
    px = report.holdout.reprojection_rms_px is not None
    head = "| N | verified | rotation RMS (mrad) | max | predicted | translation RMS (mm) | max | predicted |"
    print(head + (" reprojection RMS (px) |" if px else ""))
    print("|---" * (8 + px) + "|")
    for r in report.against_n:
        line = (f"| {r.n_train} | {r.n_test} x {r.subsets} | {_f(r.rms_rotation_mrad)} | {_f(r.max_rotation_mrad)} | "
                f"{_f(r.predicted_rms_rotation_mrad)} | {_f(r.rms_translation_mm)} | {_f(r.max_translation_mm)} | "
                f"{_f(r.predicted_rms_translation_mm)} |")
        print(line + (f" {_f(r.rms_reprojection_px)} |" if px else ""))
    print()
    print("| check | rotation RMS (mrad) | predicted | translation RMS (mm) | predicted |"
          + (" reprojection RMS (px) |" if px else ""))
    print("|---" * (5 + px) + "|")
    h = report.holdout
    rows = [(f"hold-out ({len(h.train)} solve, {len(h.test)} predicted)", h.rms_rotation_mrad,
             h.predicted_rms_rotation_mrad, h.rms_translation_mm, h.predicted_rms_translation_mm,
             h.rms_reprojection_px)]
    for cv in (report.k_fold, report.leave_one_out):
        if cv is not None:
            rows.append((f"{cv.kind} ({len(cv.folds)} folds)", cv.rms_rotation_mrad, cv.predicted_rms_rotation_mrad,
                         cv.rms_translation_mm, cv.predicted_rms_translation_mm, cv.rms_reprojection_px))
    for name, r, pr, t, pt, p in rows:
        print(f"| {name} | {_f(r)} | {_f(pr)} | {_f(t)} | {_f(pt)} |" + (f" {_f(p)} |" if px else ""))
    u = report.uncertainty
    print()
    print(f"uncertainty of {u.frames} (1 sigma; rotation about camera x, y, z in mrad; translation along "
          f"{u.parent} x, y, z in mm):")
    print(f"- {u.source}: ({', '.join(_f(v, 3) for v in u.std_rotation_mrad)}) mrad, "
          f"({', '.join(_f(v, 3) for v in u.std_translation_mm)}) mm")
    if u.reference_std_rotation_mrad is not None:
        print(f"- pose-based ml covariance: ({', '.join(_f(v, 3) for v in u.reference_std_rotation_mrad)}) mrad, "
              f"({', '.join(_f(v, 3) for v in u.reference_std_translation_mm)}) mm")
    if u.bootstrap is not None:
        b = u.bootstrap
        print(f"- bootstrap ({b.resamples} resamples, seed {b.seed}): "
              f"({', '.join(_f(v, 3) for v in b.std_rotation_mrad)}) mrad, "
              f"({', '.join(_f(v, 3) for v in b.std_translation_mm)}) mm")
    print(f"- outlier stations: {', '.join(report.station_names[i] for i in report.outliers) or 'none'}; "
          f"rejected by the solve: {', '.join(report.rejected) or 'none'}; warnings: {len(report.warnings)}")
    for w in report.warnings:
        print(f"  - {w}")
    print(f"- verification wall time: {seconds:.2f} s")


def dry_run(bootstrap: int) -> None:
    cell.reset_cells()
    with tempfile.TemporaryDirectory() as tmp:
        run = run_handeye(Path(tmp) / "s", stations=24, dry_run=True, seed=2)
        start = time.perf_counter()
        report = verify_session(Path(tmp) / "s", bootstrap=bootstrap)
        seconds = time.perf_counter() - start
    print_report("24-station dry-run (eye-in-hand, seed 2)", report, seconds)
    e = run.result["error"]
    print(f"- error of the shipped result against the simulated truth: {e['rotation_mrad']:.3f} mrad, "
          f"{e['translation_mm']:.3f} mm")


def moveit(bootstrap: int) -> None:
    pairs = load_pose_pairs(MOVEIT)
    start = time.perf_counter()
    report = verify_pose_pairs(pairs, "eye-to-hand", bootstrap=bootstrap)
    print_report("MoveIt Calibration, 50 real eye-to-hand pose pairs", report, time.perf_counter() - start)


def tsai_lenz(trials: int) -> None:
    print("\n### Tsai & Lenz's simulation (Sec. IV-A noise, 30 deg ring of 2N stations, "
          f"solve on N, verify on N), mean of {trials} trials\n")
    print("| N | rotation RMS (mrad) | predicted | paper (mrad) | translation RMS (mm) | predicted | paper (mm) |")
    print("|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for n in range(4, 13, 2):
        values = []
        for _ in range(trials):
            s = tsai_lenz_ring(2 * n, np.radians(30), TSAI_LENZ_NOISE, rng)
            h = verify_holdout(s.gripper2base, s.target2cam, sigma=TSAI_LENZ_NOISE, train=list(range(0, 2 * n, 2)),
                               test=list(range(1, 2 * n, 2)))
            values.append([h.rms_rotation_mrad, h.predicted_rms_rotation_mrad, h.rms_translation_mm,
                           h.predicted_rms_translation_mm])
        r, pr, t, pt = np.mean(values, axis=0)
        paper = PAPER.get(n)
        print(f"| {n} | {r:.2f} | {pr:.2f} | {'-' if paper is None else paper[0]} | {t:.3f} | {pt:.3f} | "
              f"{'-' if paper is None else f'{paper[1] * MIL_MM:.3f}'} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100, help="trials per row of the Tsai & Lenz simulation")
    parser.add_argument("--bootstrap", type=int, default=200, help="bootstrap resamples")
    args = parser.parse_args()
    dry_run(args.bootstrap)
    moveit(args.bootstrap)
    tsai_lenz(args.trials)


if __name__ == "__main__":
    main()
