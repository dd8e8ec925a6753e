"""Speed of one hand-eye solve against OpenCV's calibrateHandEye, in the same process.

Prints, for N = 12, 100, 1000 stations (noisy random eye-in-hand stations), the median wall
time of: each solver alone (closed forms, ml), the whole ``hecal.calibrate`` call (validation and
motion analysis included), and OpenCV's TSAI and PARK, with the ratio to OpenCV's TSAI.
Run: ``python benchmarks/speed.py [--repeats R]``.

BLAS is pinned to one thread (before numpy loads): these problems are small, and on a loaded
2-core machine OpenBLAS's threads made the same ml solve vary from 21 to 96 ms.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import hecal  # noqa: E402
from hecal.calibration.analysis import analyze  # noqa: E402
from hecal.calibration.solvers import solve_closed_form  # noqa: E402
from hecal.calibration.solvers.ml import refine_ml  # noqa: E402
from hecal.fakes.synthetic import random_stations  # noqa: E402
from hecal.geometry.noise import TSAI_LENZ_NOISE  # noqa: E402


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    print(f"{'N':>5} {'what':<28} {'median ms':>10} {'x OpenCV TSAI':>14}")
    for n in (12, 100, 1000):
        s = random_stations(n, noise=TSAI_LENZ_NOISE, rng=n)
        g, c = s.gripper2base, s.target2cam
        repeats = args.repeats if n < 1000 else max(3, args.repeats // 3)
        x0, _ = solve_closed_form("tsai", g, c)
        rows = {
            "opencv TSAI (cv2)": lambda: solve_closed_form("opencv-tsai", g, c),
            "opencv PARK (cv2)": lambda: solve_closed_form("park", g, c),
            "tsai solver": lambda: solve_closed_form("tsai", g, c),
            "chen solver": lambda: solve_closed_form("chen", g, c),
            "ml refinement (from tsai)": lambda: refine_ml(g, c, "eye-in-hand", x0),
            "ml refinement, sigma given": lambda: refine_ml(
                g, c, "eye-in-hand", x0, TSAI_LENZ_NOISE
            ),
            "motion analysis": lambda: analyze(g, c),
            "calibrate(method='tsai')": lambda: hecal.calibrate(g, c, method="tsai"),
            "calibrate(method='ml')": lambda: hecal.calibrate(g, c),
        }
        base = None
        for name, fn in rows.items():
            t = median_time(fn, repeats)
            base = base or t
            print(f"{n:>5} {name:<28} {t * 1e3:>10.2f} {t / base:>14.2f}")


if __name__ == "__main__":
    main()
