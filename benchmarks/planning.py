"""Planned stations against Tsai & Lenz's plain ring and easy_handeye's fixed pattern.

For N = 6, 12, 17 stations on the default simulated cell (eye-in-hand, UR-class arm, 1280x800
camera, ChArUco 8x6 30 mm), three station sets:

* ``planned``: :func:`hecal.planning.optimiser.plan_stations` (the optimised plan, the default of ``hecal plan``);
* ``tsai ring``: Tsai & Lenz's ring (Sec. IV-A): the view above the target tilted 30 degrees about
  in-plane axes through the target origin, 360/N degrees apart, no roll, pulled back until the
  whole target is in the image;
* ``easy_handeye``: its fixed pattern of 17 poses around a start pose (the cell's home, the camera
  0.42 m above the target): the start, then the flange turned +-25 and +-12.5 degrees about its x,
  y and z axes, then moved +-5 cm along x and y; N < 17 takes the first N.

Printed per set: how many views show the whole target, the predicted accuracy of cam2gripper (the
Cramer-Rao bound of the planner's noise model, and a Monte Carlo of the ML solve on noisy copies),
and, with ``--dry-runs K`` (default 2), the error against the truth of K whole simulated dry-runs
(rendered frames, detection, the systematic accuracy error of the arm) through ``run_handeye``.

First, planning time: :func:`hecal.planning.plans.default_plan` (eye-in-hand, the default world) at
N = 12, 30, 60 stations (``--timing-stations``), beside the previous planner, the optimiser module
of commit ``--previous`` (default :data:`PREVIOUS_PLANNER`, the last before issue 11's speed-up)
loaded from ``git show`` into a module of its own and run through the same ``default_plan``, with
the predicted bound of both. Without git (or with ``--previous none``) the previous planner's
figures measured on this 2-core machine are printed instead (:data:`PREVIOUS_FIGURES`).

Run: ``python benchmarks/planning.py [--trials 200] [--dry-runs 2] [--timing-stations 12,30,60]
[--previous REV|none] [--only timing|quality]``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

from hecal.cell.world import START_VIEW_DISTANCE_M, load_world
from hecal.errors import HecalError
from hecal.fakes.cell import reset_cells
from hecal.geometry.motions import flange_poses, views_of
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec
from hecal.jobs.handeye import run_handeye
from hecal.planning import plans
from hecal.planning.optimiser import (
    Constraints,
    PlannerNoise,
    PlanRequest,
    arm_views,
    bound_of,
    monte_carlo,
    plan_stations,
    predicted_covariance,
    ring_parameters,
)
from hecal.planning.plans import Plan, default_plan
from hecal.planning.views import target_in_view

SETUP = "eye-in-hand"
WORLD = load_world()
X, Y = WORLD.geometry(SETUP)
INTRINSICS = WORLD.intrinsics()
REPO = Path(__file__).resolve().parents[2]
#: The last commit of the optimiser before issue 11's speed-up (since: far station pairs, the box of
#: the parameters and each range's two ends in fewer SLSQP rows, the ring repaired one station at a
#: time, the constraints restored when SLSQP stops outside them).
PREVIOUS_PLANNER = "5e530d7774d5ad53eff289889aa0a47ebf67cd6d"
#: The previous planner's default_plan on this machine (2 shared cores), eye-in-hand, default world:
#: N -> (seconds, bound mrad, bound mm).
PREVIOUS_FIGURES = {12: (0.46, 0.2119, 0.1614), 30: (3.47, 0.1343, 0.1023), 60: (77.2, 0.0974, 0.0733)}


def in_view(views) -> int:
    return sum(target_in_view(WORLD.target, invert(v), INTRINSICS.camera_matrix, INTRINSICS.dist_coeffs,
                              INTRINSICS.image_size) for v in views)


def tsai_ring(n: int, tilt_deg: float = 30.0, distance_m: float = 0.4) -> np.ndarray:
    views = []
    for params in ring_parameters(n, (math.radians(tilt_deg),), (0.0,)):
        for scale in np.arange(1.0, 2.0, 0.02):
            p = params.copy()
            p[2] = math.log(scale)
            view = arm_views(p, distance_m)
            if in_view([view]):
                break
        views.append(view)
    return flange_poses(np.stack(views), X, Y, SETUP)


def easy_handeye(n: int) -> np.ndarray:
    start = flange_poses(make_transform(np.eye(3), [0.0, 0.0, -START_VIEW_DISTANCE_M]), X, Y, SETUP)
    poses = [start]
    for axis in np.eye(3):
        for angle in (25.0, -25.0, 12.5, -12.5):
            poses.append(start @ make_transform(matrix_from_rotvec(axis * math.radians(angle)), np.zeros(3)))
    for axis in np.eye(3)[:2]:
        for step in (0.05, -0.05):
            poses.append(start @ make_transform(np.eye(3), axis * step))
    return np.stack(poses[:n])


def planned(n: int) -> np.ndarray:
    request = PlanRequest(n, SETUP, X, Y, WORLD.target, INTRINSICS, constraints=Constraints.for_robot(WORLD.robot))
    return plan_stations(request).gripper2base


def dry_run_errors(gripper2base: np.ndarray, runs: int) -> tuple[float, float, str]:
    errors, notes = [], ""
    for seed in range(runs):
        reset_cells()
        with tempfile.TemporaryDirectory() as tmp:
            try:
                run = run_handeye(Path(tmp) / "s", setup=SETUP, dry_run=True, seed=seed,
                                  plan=Plan(gripper2base, views_of(gripper2base, X, Y, SETUP), SETUP))
            except HecalError as exc:
                notes = f"refused: {' '.join(str(exc).split())[:60]}"
                continue
            except Exception as exc:  # noqa: BLE001 - a benchmark reports a crash and goes on
                notes = f"seed {seed} crashed: {type(exc).__name__}: {' '.join(str(exc).split())[:50]}"
                continue
            e = run.result["error"]
            errors.append((e["rotation_mrad"], e["translation_mm"]))
            skipped = len(run.result.get("stations_failed", {}))
            if skipped:
                notes = f"{skipped} station(s) skipped"
    if not errors:
        return math.nan, math.nan, notes
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    return float(rms[0]), float(rms[1]), notes


def previous_optimiser(rev: str) -> types.ModuleType:
    """The optimiser module of commit ``rev``, loaded as a module of its own (``hecal_previous_optimiser``)."""
    text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:hecal/planning/optimiser.py"],
                          capture_output=True, text=True, check=True).stdout
    module = types.ModuleType("hecal_previous_optimiser")
    module.__file__ = f"{rev[:7]}:hecal/planning/optimiser.py"
    sys.modules[module.__name__] = module  # its dataclasses look their module up
    exec(compile(text, module.__file__, "exec"), module.__dict__)
    return module


@contextlib.contextmanager
def planner(module: types.ModuleType | None):
    """``default_plan`` with ``module``'s ``plan_stations`` (None: today's) inside the block."""
    if module is None:
        yield
        return
    today = plans.plan_stations
    plans.plan_stations = lambda request, optimise=True, on_progress=None: module.plan_stations(request, optimise)
    try:
        yield
    finally:
        plans.plan_stations = today


def timed_plan(n: int) -> tuple[float, float, float, int]:
    """Seconds, bound (mrad, mm) and optimiser iterations of ``default_plan(n)`` on the default world."""
    start = time.perf_counter()
    plan = default_plan(n, SETUP, X, Y, WORLD.target, INTRINSICS)
    elapsed = time.perf_counter() - start
    p = plan.predicted
    return elapsed, p["bound_rotation_rad"] * 1e3, p["bound_translation_m"] * 1e3, p["optimiser"]["iterations"]


def timing(stations, previous: str) -> None:
    module, note = None, f"previous planner: {previous[:7]}'s optimiser, run here"
    if previous != "none":
        try:
            module = previous_optimiser(previous)
        except (OSError, subprocess.CalledProcessError, SyntaxError, ImportError) as exc:
            note = f"previous planner not loadable ({type(exc).__name__}): its figures measured before the change"
    else:
        note = "previous planner: its figures measured before the change"
    print(f"planning time, default_plan, {SETUP}, default world ({note})")
    print(f"{'N':>3} {'previous s':>10} {'now s':>7} {'speed-up':>8}   {'previous bound':>22}   {'now bound':>22}"
          f"   {'change':>13}")
    for n in stations:
        with planner(module):
            before = timed_plan(n)[:3] if module is not None else PREVIOUS_FIGURES.get(n, (math.nan,) * 3)
        now = timed_plan(n)
        change = f"{(now[1] / before[1] - 1) * 100:+.1f}% / {(now[2] / before[2] - 1) * 100:+.1f}%"
        print(f"{n:>3} {before[0]:>10.2f} {now[0]:>7.2f} {before[0] / now[0]:>7.1f}x   "
              f"{before[1]:>8.4f} mrad {before[2]:>6.4f} mm   {now[1]:>8.4f} mrad {now[2]:>6.4f} mm   {change:>13}",
              flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200, help="Monte Carlo solves per set")
    parser.add_argument("--dry-runs", type=int, default=2, help="simulated dry-runs per set (0: none)")
    parser.add_argument("--timing-stations", default="12,30,60", help="station counts of the timing table")
    parser.add_argument("--previous", default=PREVIOUS_PLANNER,
                        help="commit of the previous planner (none: its recorded figures)")
    parser.add_argument("--only", choices=("timing", "quality"), help="print one table only")
    args = parser.parse_args()
    if args.only != "quality":
        timing([int(v) for v in args.timing_stations.split(",")], args.previous)
        print()
    if args.only == "timing":
        return
    noise = PlannerNoise()
    print(f"noise: {noise.to_dict()}")
    header = (f"{'N':>3} {'set':<13} {'in view':>7} {'CRB mrad':>9} {'CRB mm':>7} {'MC mrad':>8} {'MC mm':>6} "
              f"{'dry mrad':>9} {'dry mm':>7} {'plan s':>7}  notes")
    print(header)
    for n in (6, 12, 17):
        for name, make in (("planned", planned), ("tsai ring", tsai_ring), ("easy_handeye", easy_handeye)):
            start = time.perf_counter()
            g = make(n)
            elapsed = time.perf_counter() - start
            views = views_of(g, X, Y, SETUP)
            rot, trans = bound_of(predicted_covariance(g, views, X, Y, SETUP, noise))
            mc = monte_carlo(g, views, X, Y, SETUP, noise, args.trials, seed=n)
            dry = dry_run_errors(g, args.dry_runs) if args.dry_runs else (math.nan, math.nan, "")
            print(f"{n:>3} {name:<13} {in_view(views):>3}/{n:<3} {rot * 1e3:>9.3f} {trans * 1e3:>7.3f} "
                  f"{mc['rms_rotation_rad'] * 1e3:>8.3f} {mc['rms_translation_m'] * 1e3:>6.3f} {dry[0]:>9.3f} "
                  f"{dry[1]:>7.3f} {elapsed:>7.2f}  {dry[2]}", flush=True)


if __name__ == "__main__":
    main()
