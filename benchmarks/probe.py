"""The probe's accuracy on random synthetic cells (hecal.planning.probe, issue 11).

The cells are those of tests/planning/test_probe.py (``Cell``: board anywhere at any yaw, camera bracket up
to 80 mm and 30 deg off its nominal mount, start pose 0.3-0.6 m from the board eye-in-hand,
0.5-1.0 m eye-to-hand; noise ``PROBE_NOISE``: robot 0.1 mm / 0.1 mrad, camera 0.1 mm / 0.5 mrad).
For each setup and seed: start -> translation probe -> R_X -> rotation probe -> estimate, and,
separately, the CAD-guess path (a guess 3 deg / 20 mm off, no translation stage).

Printed per setup: the error of R_X from the translations (deg), of the probe's X and Y (mrad,
mm), of the guess path's X, the largest view shift of the board centre (deg), the rotation probe's
angles (deg), stations screened out, and the time per estimate.
Run: ``python benchmarks/probe.py [--cells 40] [--noise-scale 1]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import time
from pathlib import Path

import numpy as np

from hecal.geometry.se3 import make_transform, rotation_distance, transform_distance
from hecal.planning.probe import PROBE_NOISE, estimate_from_probe, rotation_probe


def _test_module():
    path = Path(__file__).resolve().parents[2] / "tests" / "test_probe.py"
    spec = importlib.util.spec_from_file_location("_test_probe", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _stats(values, scale=1.0) -> str:
    v = np.asarray(values, float) * scale
    return f"median {np.median(v):6.2f}  p90 {np.quantile(v, 0.9):6.2f}  max {np.max(v):6.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=40, help="random cells per setup (seeds 0..N-1)")
    parser.add_argument("--noise-scale", type=float, default=1.0, help="multiply PROBE_NOISE by this")
    args = parser.parse_args()
    tp = _test_module()
    noise = PROBE_NOISE.scaled(args.noise_scale)
    for setup in ("eye-in-hand", "eye-to-hand"):
        rows = {k: [] for k in ("rx", "xr", "xt", "yr", "yt", "gr", "gt", "view", "roll", "tilt", "rejected", "time")}
        for seed in range(args.cells):
            cell = tp.Cell(setup, seed)
            measure = cell.measure

            def noisy(g, _measure=measure):
                return _measure(g, noise)

            cell.measure = noisy
            run = cell.run_probe()
            t0 = time.perf_counter()
            estimate = estimate_from_probe(run["g"], run["c"], setup)
            rows["time"].append(time.perf_counter() - t0)
            rows["rx"].append(rotation_distance(run["r_x"], cell.x[:3, :3]))
            xr, xt = transform_distance(estimate.hand_eye, cell.x)
            yr, yt = transform_distance(estimate.fixed, cell.fixed)
            rows["xr"].append(xr), rows["xt"].append(xt), rows["yr"].append(yr), rows["yt"].append(yt)
            rows["rejected"].append(len(estimate.stations_rejected))
            stations = np.concatenate([run["trans"], run["rot"]])
            centre = np.append(tp.BOARD_CENTRE, 1.0)
            seen = (cell.target2cam_true(stations) @ centre)[:, :3]
            start = (cell.target2cam_true(cell.start) @ centre)[:3]
            cosine = seen @ start / np.linalg.norm(seen, axis=1) / np.linalg.norm(start)
            rows["view"].append(np.max(np.arccos(np.clip(cosine, -1, 1))))
            angles = rotation_distance(run["rot"][:, :3, :3], cell.start[:3, :3][None])
            rows["roll"].append(angles[0]), rows["tilt"].append(np.min(angles[2:]))
            rng = np.random.default_rng(1000 + seed)
            guess = cell.x @ make_transform(
                tp._random_rotation(rng, math.radians(3)), tp._unit(rng.normal(size=3)) * 0.02)
            g0, c0 = cell.measure(cell.start)
            rot = rotation_probe(cell.start, c0[0], guess[:3, :3], setup, target_centre_in_target=tp.BOARD_CENTRE)
            g_r, c_r = cell.measure(rot)
            from_guess = estimate_from_probe(np.concatenate([g0, g_r]), np.concatenate([c0, c_r]), setup, guess=guess)
            gr, gt = transform_distance(from_guess.hand_eye, cell.x)
            rows["gr"].append(gr), rows["gt"].append(gt)
        print(f"{setup}, {args.cells} cells, noise x{args.noise_scale:g}")
        print(f"  R_X from translations (deg)    {_stats(rows['rx'], 180 / math.pi)}")
        print(f"  probe X rotation (mrad)        {_stats(rows['xr'], 1e3)}")
        print(f"  probe X translation (mm)       {_stats(rows['xt'], 1e3)}")
        print(f"  probe Y rotation (mrad)        {_stats(rows['yr'], 1e3)}")
        print(f"  probe Y translation (mm)       {_stats(rows['yt'], 1e3)}")
        print(f"  guess path X rotation (mrad)   {_stats(rows['gr'], 1e3)}")
        print(f"  guess path X translation (mm)  {_stats(rows['gt'], 1e3)}")
        print(f"  board centre view shift (deg)  {_stats(rows['view'], 180 / math.pi)}")
        print(f"  roll about line of sight (deg) {_stats(rows['roll'], 180 / math.pi)}")
        print(f"  smallest tilt (deg)            {_stats(rows['tilt'], 180 / math.pi)}")
        print(f"  stations screened out          {sum(rows['rejected'])} of {13 * args.cells}")
        print(f"  estimate time (ms)             {_stats(rows['time'], 1e3)}")


if __name__ == "__main__":
    main()
