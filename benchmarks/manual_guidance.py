"""Stations taken by hand: how many a person needs to reach a predicted accuracy when following
hecal's next views (``hecal handeye --manual``), against a person who wanders to random views.

Geometry only (no images): the default world's eye-in-hand cell, the start view head-on at 0.42 m
as the fake controller starts. The guided person goes where :func:`hecal.planning.guidance.next_view`
says, through the words (:func:`~hecal.planning.guidance.instruction`, read back with
:func:`~hecal.planning.guidance.parse_instruction` and done with 1 cm and 2 deg of error); the
planner works with a hand-eye guess (the camera at the flange) until three stations determine X
and with the truth after (the solve's estimate is within a few mrad of it). The wanderer goes to
a random view of the whole board: tilted 5 to 40 deg, any roll, 0.3 to 0.55 m away. Both stop
when the planner's bound of their stations (:func:`~hecal.planning.guidance.predicted_bound`) meets
the goal, or at ``--max-stations``.

Run: ``python benchmarks/manual_guidance.py [--seeds 20] [--goals 0.5,0.4 0.4,0.35 0.3,0.25]``
(goals in mrad,mm). Prints, per goal, the stations each needed (median, range, and how often the
wanderer did not meet it).
"""

from __future__ import annotations

import argparse
import math
import statistics

import numpy as np

from hecal.calibration.analysis import analyze
from hecal.fakes.cell import SimulatedCell
from hecal.geometry.se3 import invert
from hecal.planning.guidance import (
    apply_motion,
    camera_motion,
    instruction,
    next_view,
    parse_instruction,
    predicted_bound,
)
from hecal.planning.optimiser import Constraints, arm_views, station_problems
from hecal.planning.views import pattern_corners

SETUP = "eye-in-hand"


def _bound(cell, views, goal):
    x, y = cell.truth()
    g = np.stack([y @ v @ invert(x) for v in views])
    if len(g) < 3 or not analyze(g, invert(np.stack(views)), SETUP).determined:
        return None
    return predicted_bound(g, np.stack(views), x, y, SETUP)


def _met(bound, goal) -> bool:
    return bound is not None and bound[0] <= goal[0] and bound[1] <= goal[1]


def _random_view(cell, rng, centre):
    constraints = Constraints(min_view_angle_rad=0.0, max_view_angle_rad=math.radians(40))
    x, y = cell.truth()
    while True:
        tilt, azimuth = math.radians(rng.uniform(5, 40)), rng.uniform(0, 2 * math.pi)
        params = [tilt * math.cos(azimuth), tilt * math.sin(azimuth), 0.0, rng.uniform(-math.pi, math.pi),
                  centre[0] / 0.1, centre[1] / 0.1]
        view = arm_views(np.array([params]), rng.uniform(0.3, 0.55))
        if not station_problems(y @ view @ invert(x), view, cell.target, cell.intrinsics, constraints):
            return view[0]


def guided(cell, goal, rng, max_stations: int) -> int | None:
    x, y = cell.truth()
    centre = pattern_corners(cell.target).mean(axis=0)
    views = [invert(cell.true_target2cam())]
    while len(views) < max_stations:
        if _met(_bound(cell, views, goal), goal):
            return len(views)
        g = np.stack([y @ v @ invert(x) for v in views])
        known = len(views) >= 3 and analyze(g, invert(np.stack(views)), SETUP).determined
        guess_x = x if known else np.eye(4)
        guess_y = y if known else g[0] @ guess_x @ invert(views[0])
        best = next_view(g, np.stack(views), guess_x, guess_y, SETUP, cell.target, cell.intrinsics)
        if not best:
            views.append(_random_view(cell, rng, centre))
            continue
        motion = parse_instruction(instruction(camera_motion(invert(views[-1]), best[0].cam2target)))
        motion.translation_m = motion.translation_m + rng.normal(0, 0.01 / math.sqrt(3), 3)
        motion.roll_rad += rng.normal(0, math.radians(2))
        views.append(apply_motion(views[-1], motion, centre + rng.normal(0, 0.005, 3)))
    return len(views) if _met(_bound(cell, views, goal), goal) else None


def wandering(cell, goal, rng, max_stations: int) -> int | None:
    centre = pattern_corners(cell.target).mean(axis=0)
    views = [invert(cell.true_target2cam())]
    while len(views) < max_stations:
        if _met(_bound(cell, views, goal), goal):
            return len(views)
        views.append(_random_view(cell, rng, centre))
    return len(views) if _met(_bound(cell, views, goal), goal) else None


def _summary(counts: list, max_stations: int) -> str:
    met = [c for c in counts if c is not None]
    if not met:
        return f"never within {max_stations}"
    missed = len(counts) - len(met)
    return (f"median {statistics.median(met):g} ({min(met)}-{max(met)})"
            + (f", {missed} of {len(counts)} not within {max_stations}" if missed else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--goals", nargs="+", default=["0.5,0.4", "0.4,0.35", "0.3,0.25"])
    parser.add_argument("--max-stations", type=int, default=30)
    args = parser.parse_args()
    cell = SimulatedCell(setup=SETUP)
    print(f"{'goal (mrad, mm)':>16}  {'guided':<28}  wandering")
    for text in args.goals:
        goal = tuple(float(v) * 1e-3 for v in text.split(","))
        g = [guided(cell, goal, np.random.default_rng([seed, 1]), args.max_stations) for seed in range(args.seeds)]
        w = [wandering(cell, goal, np.random.default_rng([seed, 2]), args.max_stations) for seed in range(args.seeds)]
        print(f"{text:>16}  {_summary(g, args.max_stations):<28}  {_summary(w, args.max_stations)}")


if __name__ == "__main__":
    main()
