"""How often ``hecal check`` cries wolf, how often it catches a bump, and whether it names the part
that moved: checks of dry-run calibrations on the simulated cell, as ``hecal check DIR --dry-run``
runs them.

One calibration (``hecal handeye --dry-run``, 12 stations) per seed group; each check of it
revisits ``--stations`` of its stations on the same cell on another occasion (``sim://?run=N``: the
same truth and arm error, fresh noise), so only the check's stations are simulated again. Classes:

* ``none``: nothing moved (false alarms: the share that FAILs);
* ``camera`` / ``target`` bumps of 0.5, 1 and 2 mm and of 1 and 2 mrad (``sim://?bump=camera:1mm``, from
  the check's first move): detections (the share that FAILs) and, of those, the share that names the
  part that moved (the camera for a camera bump, the board for a target bump).

Run: ``python benchmarks/check.py [--runs 200] [--bump-runs 50] [--seeds 10] [--stations 4]
[--setup eye-in-hand] [--jobs 2] [--from-here]``. Goals: at most 1 % false alarms, at least 95 %
detection at 1 mm and at 2 mrad, the right part named in at least 90 % of detections.
``--from-here`` checks with a probe from where the arm stands instead (the start of the cell), which
tests the camera alone.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

SIZES = ("0.5mm", "1mm", "2mm", "1mrad", "2mrad")
PARTS = {"camera": "camera", "target": "board"}  # the bump's part -> the part the check should name


def seed_group(seed: int, setup: str, stations: int, runs: int, bump_runs: int, from_here: bool = False) -> list[dict]:
    """Calibrate on ``seed`` once, then ``runs`` checks with nothing moved and ``bump_runs`` per bump."""
    from hecal.fakes.cell import reset_cells
    from hecal.jobs.check import run_check
    from hecal.jobs.handeye import run_handeye

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "s"
        reset_cells()
        run_handeye(folder, setup=setup, stations=12, dry_run=True, seed=seed)
        classes = [("none", None)] * runs + [(f"{part}:{size}", part) for part in PARTS for size in SIZES
                                             for _ in range(bump_runs)]
        for occasion, (kind, part) in enumerate(classes, 1):
            bump = "" if part is None else f"&bump={kind}"
            reset_cells()  # each check opens a cell of its own occasion; the earlier ones are not needed
            started = time.perf_counter()
            run = run_check(folder, robot=f"sim://?setup={setup}&seed={seed}&run={occasion}{bump}",
                            stations=stations, dry_run=True, from_here=from_here)
            rows.append({"kind": kind, "expected": None if part is None else PARTS[part],
                         "verdict": run.entry["verdict"], "moved": run.entry.get("moved"),
                         "separable": run.entry.get("separable"), "ratio": run.entry.get("statistic", 0)
                         / max(run.entry.get("dof", 1), 1), "seconds": time.perf_counter() - started})
    return rows


def _pct(k: int, n: int) -> str:
    return f"{k} of {n} ({100.0 * k / n:.1f} %)" if n else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200, help="checks with nothing moved, over all seeds")
    parser.add_argument("--bump-runs", type=int, default=50, help="checks per bump (part and size), over all seeds")
    parser.add_argument("--seeds", type=int, default=10, help="calibrated sessions the checks are spread over")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--stations", type=int, default=4)
    parser.add_argument("--setup", default="eye-in-hand", choices=("eye-in-hand", "eye-to-hand"))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--from-here", action="store_true",
                        help="a probe from where the arm stands instead of the session's stations")
    args = parser.parse_args()
    seeds = [args.first_seed + k for k in range(args.seeds)]

    def share(total: int, k: int) -> int:  # seed k's part of total, so the parts add up to it
        return total // len(seeds) + (1 if k < total % len(seeds) else 0)

    started = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(seed_group, seed, args.setup, args.stations, share(args.runs, k),
                               share(args.bump_runs, k), args.from_here) for k, seed in enumerate(seeds)]
        for future in as_completed(futures):
            rows.extend(future.result())
    wall = time.perf_counter() - started
    by_kind = defaultdict(list)
    for row in rows:
        by_kind[row["kind"]].append(row)
    none = by_kind["none"]
    alarms = sum(r["verdict"] == "FAIL" for r in none)
    how = "a probe from where the arm stands (--from-here)" if args.from_here else f"{args.stations} stations revisited"
    print(f"hecal check, {args.setup}, {how}, {len(seeds)} calibrated sessions "
          f"(seeds {seeds[0]}-{seeds[-1]}), {len(rows)} checks in {wall:.0f} s with {args.jobs} jobs "
          f"({sum(r['seconds'] for r in rows) / max(len(rows), 1):.2f} s per check)")
    ratios = sorted(r["ratio"] for r in none)
    if ratios:
        print(f"nothing moved: false alarms {_pct(alarms, len(none))}; chi-square / dof median "
              f"{ratios[len(ratios) // 2]:.2f}, max {ratios[-1]:.2f}")
    print(f"{'bump':<18} {'detected':>22} {'right part named':>26} {'named other':>12} {'arm':>5} {'either':>7}")
    for part in PARTS:
        for size in SIZES:
            group = by_kind[f"{part}:{size}"]
            caught = [r for r in group if r["verdict"] == "FAIL"]
            right = sum(r["moved"] == r["expected"] for r in caught)
            other = sum(r["moved"] in PARTS.values() and r["moved"] != r["expected"] for r in caught)
            arm = sum(r["moved"] == "arm" for r in caught)
            either = sum(r["moved"] == "camera or board" for r in caught)
            print(f"{part + ':' + size:<18} {_pct(len(caught), len(group)):>22} {_pct(right, len(caught)):>26} "
                  f"{other:>12} {arm:>5} {either:>7}")


if __name__ == "__main__":
    main()
