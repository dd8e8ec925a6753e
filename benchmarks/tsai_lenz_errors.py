"""Tsai & Lenz's predicted errors of X (eqs. 29 and 31) against a Monte Carlo run on their setup.

Tsai & Lenz's simulation (Sec. IV-A: |T_c| = 6.65 in, their noise, a 30 deg ring of N stations):
for each N, ``--trials`` noisy station sets are solved with Tsai's method and with hecal's default
(``ml``); the RMS error of X against the truth is the baseline, measured in the same process on
the same inputs. Printed: the formulas' prediction and its ratio to each solver's RMS error
(eq. 31 is a bound, so its ratio is above 1), and hecal's own first-order figure for X (the
Cramer-Rao bound of the noise model) beside them.

Run: ``python benchmarks/tsai_lenz_errors.py [--trials T]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from hecal import calibrate  # noqa: E402
from hecal.calibration.tsai_lenz_errors import predict_tsai_lenz  # noqa: E402
from hecal.calibration.uncertainty import xy_covariance  # noqa: E402
from hecal.fakes.synthetic import tsai_lenz_ring  # noqa: E402
from hecal.geometry.noise import TSAI_LENZ_NOISE  # noqa: E402
from hecal.geometry.se3 import transform_distance  # noqa: E402

TILT = np.radians(30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=300)
    args = parser.parse_args()
    print(f"Tsai & Lenz's ring, 30 deg, their noise, {args.trials} trials per N; errors of X, RMS (mrad / mm)\n")
    print("| N | eqs. 29 / 31 | hecal first order (CRB) | tsai MC | ratio | ml MC | ratio |")
    print("|---|---|---|---|---|---|---|")
    for n in (3, 5, 9, 15, 25):
        rng = np.random.default_rng(n)
        errors = {"tsai": [], "ml": []}
        for _ in range(args.trials):
            s = tsai_lenz_ring(n, TILT, TSAI_LENZ_NOISE, rng)
            for method, out in errors.items():
                result = calibrate(s.gripper2base, s.target2cam, method=method, sigma=TSAI_LENZ_NOISE,
                                   reject_outliers=False)
                out.append(transform_distance(result.transform, s.truth))
        clean = tsai_lenz_ring(n, TILT)
        tl = predict_tsai_lenz(clean.gripper2base, clean.target2cam, "eye-in-hand", TSAI_LENZ_NOISE)
        crb = xy_covariance(clean.gripper2base, clean.target2cam, clean.truth, clean.fixed, "eye-in-hand",
                            TSAI_LENZ_NOISE)
        ours = np.sqrt(np.trace(crb[:3, :3])), np.sqrt(np.trace(crb[3:6, 3:6]))
        row = [f"{n}", f"{tl.rotation_rad * 1e3:.3f} / {tl.translation_m * 1e3:.3f}",
               f"{ours[0] * 1e3:.3f} / {ours[1] * 1e3:.3f}"]
        for method in ("tsai", "ml"):
            e = np.asarray(errors[method])
            rot, trans = np.sqrt(np.mean(e[:, 0] ** 2)), np.sqrt(np.mean(e[:, 1] ** 2))
            row += [f"{rot * 1e3:.3f} / {trans * 1e3:.3f}",
                    f"{tl.rotation_rad / rot:.2f} / {tl.translation_m / trans:.2f}"]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
