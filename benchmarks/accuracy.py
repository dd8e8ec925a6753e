"""Accuracy on Tsai & Lenz's simulation setup (1989, Sec. IV-A), against the Cramer-Rao bound.

For N = 3, 5, 11, 25 stations on the ring, tilted 15 and 30 degrees, camera 6.65 in from the
target, |T_cg| = 9.5 in, sigma_R = 1.5 mrad, sigma_Tg = 5 mil, sigma_Tc = 3 mil (RMS magnitudes),
every method solves the same noisy trials through ``hecal.calibrate``. Printed per method: RMS
rotation error (mrad) and translation error (mm) of X over the trials, and the ratio to the
Cramer-Rao bound of the noise model (computed here, from the noise-free stations).
``ml+sigma`` is the default method given the true noise model; ``ml`` estimates it from the data.
OpenCV's methods are called raw (``cv2.calibrateHandEye``), without hecal's check that refuses an
answer that does not close the station loops, so their own failures show in the table.
Run: ``python benchmarks/accuracy.py [--trials 300]``.
"""

from __future__ import annotations

import argparse

import numpy as np

import hecal
from hecal.calibration.solvers.ml import cramer_rao_bound
from hecal.calibration.solvers.opencv import OPENCV_METHODS, solve_opencv
from hecal.fakes.synthetic import tsai_lenz_ring
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import transform_distance

METHODS = ("ml+sigma", "ml", "tsai", "chen", "opencv-tsai", "park", "horaud", "andreff", "daniilidis")


def bound(n: int, tilt: float) -> tuple[float, float]:
    """RMS rotation (rad) and translation (m) error bound for X on the noise-free ring."""
    clean = tsai_lenz_ring(n, tilt)
    crb = cramer_rao_bound(
        clean.gripper2base, clean.target2cam, clean.truth, clean.fixed, "eye-in-hand", TSAI_LENZ_NOISE
    )
    return float(np.sqrt(np.trace(crb[:3, :3]))), float(np.sqrt(np.trace(crb[3:6, 3:6])))


def run(n: int, tilt_deg: float, trials: int, seed: int) -> dict:
    tilt = np.radians(tilt_deg)
    rng = np.random.default_rng(seed)
    errors = {m: [] for m in METHODS}
    failures = dict.fromkeys(METHODS, 0)
    rejected = 0
    for _ in range(trials):
        s = tsai_lenz_ring(n, tilt, TSAI_LENZ_NOISE, rng=rng)
        for m in METHODS:
            kwargs = {"method": "ml", "sigma": TSAI_LENZ_NOISE} if m == "ml+sigma" else {"method": m}
            try:
                if m in OPENCV_METHODS:
                    x, _ = solve_opencv(s.gripper2base, s.target2cam, m)
                else:
                    result = hecal.calibrate(s.gripper2base, s.target2cam, **kwargs)
                    rejected += len(result.stations_rejected) if m == "ml" else 0
                    x = result.transform
            except hecal.SolverError:
                failures[m] += 1
                continue
            errors[m].append(transform_distance(x, s.truth))
    rms = {m: np.sqrt(np.mean(np.square(e), axis=0)) if e else (np.nan, np.nan) for m, e in errors.items()}
    return {"rms": rms, "rejected": rejected, "failures": failures}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=300)
    parser.add_argument("--seed", type=int, default=1989)
    args = parser.parse_args()
    print(f"Tsai & Lenz ring, {args.trials} trials per row; errors are RMS over trials; x CRB = ratio to the bound")
    print(f"{'N':>3} {'tilt':>5} {'method':<12} {'rot mrad':>9} {'x CRB':>6} {'trans mm':>9} {'x CRB':>6}")
    for n in (3, 5, 11, 25):
        for tilt_deg in (15.0, 30.0):
            crb_rot, crb_trans = bound(n, np.radians(tilt_deg))
            out = run(n, tilt_deg, args.trials, args.seed + n + int(tilt_deg))
            print(f"{n:>3} {tilt_deg:>5.0f} {'CRB':<12} {crb_rot * 1e3:>9.3f} {'':>6} {crb_trans * 1e3:>9.3f}")
            for m, (rot, trans) in out["rms"].items():
                print(
                    f"{n:>3} {tilt_deg:>5.0f} {m:<12} {rot * 1e3:>9.3f} {rot / crb_rot:>6.3f} "
                    f"{trans * 1e3:>9.3f} {trans / crb_trans:>6.3f}"
                    + (f"  ({out['failures'][m]} trials failed)" if out["failures"][m] else "")
                )
            print(f"    stations rejected as outliers by the default method: {out['rejected']}")


if __name__ == "__main__":
    main()
