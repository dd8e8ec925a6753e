"""How often the final verdict cries wolf, and how often it catches one: dry-runs of consistent
simulated cells and of cells with one fault each, as ``hecal handeye --dry-run`` runs them.

Per run: a seed, a station count (cycling through 8, 12, 20, 30) and a setup (eye-in-hand for
one round of the counts, eye-to-hand for the next, so every count runs with both); the verdict
word (PASS / CHECK / FAIL) of ``result.json``. Printed per
class: runs, the share that is not PASS (false alarms for the consistent cells, detections for the
faults), the share whose reasons name the right cause (the scale for intrinsics and target size,
the held-out prediction for the others), and for the consistent cells the coverage of the reported
uncertainty: how often the identifiable truth (``truth.identifiable_transform``) lies inside the
95 % ellipsoid of X's reported covariance (``covariance_6x6``; rotation and translation each a
3-dof chi-square on the Mahalanobis distance).

Fault classes (``sim://`` options and files, :mod:`hecal.fakes.cell`):

* ``bump``: the board moved by 1 mm and turned by 2 mrad at the middle station (``bump=target:...@K``);
* ``slip``: the camera slipping on its bracket by 0.5 mrad at every station (``slip=camera:0.5mrad``);
* ``tcp``: a 100 mm TCP reported instead of the flange (``tcp_z_mm=100``);
* ``focal``: intrinsics with the focal length 1 % too long (``--intrinsics``);
* ``distortion``: intrinsics with the distortion left out;
* ``square``: a target spec whose squares are 2 % larger than the rendered board (``--target``);
* ``early``: after each move the poses read are those of 50 ms before it ended (``early_read_ms=50``).

Run: ``python benchmarks/verification_roc.py [--runs 200] [--faults 200] [--jobs 2] [--first-seed 0]
[--log runs.jsonl]``. With ``--log`` every finished run is appended to that file as it ends, and
the runs already in it are not run again: a long sweep stopped halfway carries on where it was;
``--table-only`` prints the table of what the log holds and runs nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from scipy.stats import chi2

SIZES = (8, 12, 20, 30)
FAULTS = ("bump", "slip", "tcp", "focal", "distortion", "square", "early")
#: The words of a verdict reason that name the fault's cause (the distortion has none of its own:
#: no reason names the lens model, so its column is left empty).
CAUSE = {"focal": "focal length", "square": "squares", "bump": "the board or camera moved",
         "slip": "the board or camera moved", "tcp": "not the flange's", "early": "read before the arm settled"}


def _files(folder: Path, kind: str, setup: str, seed: int) -> dict:
    """The ``--intrinsics`` or ``--target`` file of a fault class (none for the others)."""
    import cv2
    import yaml

    from hecal.fakes.cell import get_cell

    cell = get_cell(None, setup, seed)
    if kind in ("focal", "distortion"):
        k = np.asarray(cell.intrinsics.camera_matrix, dtype=float)
        d = np.asarray(cell.intrinsics.dist_coeffs, dtype=float).reshape(1, -1)
        if kind == "focal":  # fx and fy 1 % too long, the principal point where it is
            k = k.copy()
            k[0, 0] *= 1.01
            k[1, 1] *= 1.01
        else:
            d = np.zeros_like(d)
        path = folder / "intrinsics.yaml"
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        storage.write("image_width", int(cell.intrinsics.image_size[0]))
        storage.write("image_height", int(cell.intrinsics.image_size[1]))
        storage.write("camera_matrix", k)
        storage.write("distortion_coefficients", d)
        storage.release()
        return {"intrinsics": path}
    if kind == "square":
        spec = cell.target.to_dict()
        for key in ("square_size_m", "marker_size_m"):
            if key in spec:
                spec[key] = spec[key] * 1.02
        path = folder / "target.yaml"
        path.write_text(yaml.safe_dump(spec))
        return {"target": path}
    return {}


def one_run(kind: str, seed: int, setup: str, n: int) -> dict:
    """One dry-run of class ``kind``: its verdict, reasons, and (consistent cells) the coverage test."""
    from hecal.fakes.cell import reset_cells
    from hecal.geometry.se3 import rotvec_from_matrix
    from hecal.jobs.handeye import run_handeye

    options = {"bump": f"&bump=target:1mm,2mrad@{n // 2}", "slip": "&slip=camera:0.5mrad", "tcp": "&tcp_z_mm=100",
               "early": "&early_read_ms=50"}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        files = _files(folder, kind, setup, seed)
        reset_cells()
        robot = f"sim://?setup={setup}&seed={seed}{options.get(kind, '')}"
        try:
            run_handeye(folder / "s", robot=robot, setup=setup, stations=n, dry_run=True, seed=seed, **files)
        except Exception as exc:  # noqa: BLE001 - a refusal counts as caught, with its reason
            return {"kind": kind, "word": "REFUSED", "reasons": [str(exc)], "covered": None}
        result = json.loads((folder / "s" / "result.json").read_text())
    covered = None
    if kind == "consistent" and result.get("std_rotation_rad") is not None:
        truth = np.asarray(result["truth"].get("identifiable_transform", result["truth"]["transform"]))
        x = np.asarray(result["transform"])
        rot = rotvec_from_matrix(truth[:3, :3].T @ x[:3, :3])
        trans = x[:3, 3] - truth[:3, 3]
        limit = chi2.ppf(0.95, 3)
        covariance = np.asarray(result["covariance_6x6"])
        covered = (bool(rot @ np.linalg.solve(covariance[:3, :3], rot) <= limit),
                   bool(trans @ np.linalg.solve(covariance[3:, 3:], trans) <= limit))
    return {"kind": kind, "word": result["verdict"]["word"], "reasons": result["verdict"]["reasons"],
            "covered": covered}


def _key(kind: str, seed: int, setup: str, n: int) -> str:
    return f"{kind}/{seed}/{setup}/{n}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24, help="consistent runs (the goal is measured on 200)")
    parser.add_argument("--faults", type=int, default=8, help="runs per fault class")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--log", type=Path, help="append each run here; runs already in it are not run again")
    parser.add_argument("--table-only", action="store_true",
                        help="run nothing: the table of the runs --log already holds (a sweep stopped early)")
    args = parser.parse_args()
    jobs = []
    for k in range(args.runs):
        # every size with both setups: the setup turns over once per round of the sizes
        setup = ("eye-in-hand", "eye-to-hand")[(k // len(SIZES)) % 2]
        jobs.append(("consistent", args.first_seed + k, setup, SIZES[k % len(SIZES)]))
    for kind in FAULTS:
        for k in range(args.faults):
            jobs.append((kind, args.first_seed + k, ("eye-in-hand", "eye-to-hand")[k % 2], 12))
    done = {}
    if args.log is not None and args.log.is_file():
        for line in args.log.read_text().splitlines():
            if line.strip():
                run = json.loads(line)
                done[run["key"]] = run
    # round robin over the classes: a sweep stopped early has measured every class alike
    jobs.sort(key=lambda job: (job[1] - args.first_seed) * (1 if job[0] == "consistent" else 200 / max(args.faults, 1)))
    wanted = {_key(*job): job for job in jobs}
    todo = [] if args.table_only else [job for key, job in wanted.items() if key not in done]
    print(f"{len(wanted)} runs, {sum(key in done for key in wanted)} already in the log", file=sys.stderr)
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = {pool.submit(one_run, *job): job for job in todo}
        for count, future in enumerate(as_completed(futures), 1):
            run = {"key": _key(*futures[future]), **future.result()}
            done[run["key"]] = run
            if args.log is not None:
                with args.log.open("a") as log:
                    log.write(json.dumps(run) + "\n")
            print(f"{count}/{len(todo)} {run['key']}: {run['word']}", file=sys.stderr)
    # the table of every run the log holds with --table-only (a sweep of another design too), else of this design's
    runs = list(done.values()) if args.table_only else [done[key] for key in wanted if key in done]
    print(f"{'class':<12}{'runs':>6}{'not PASS':>10}{'FAIL':>7}{'cause named':>13}  coverage (rotation, translation)")
    for kind in ("consistent", *FAULTS):
        mine = [r for r in runs if r["kind"] == kind]
        if not mine:
            continue
        alarms = [r for r in mine if r["word"] != "PASS"]
        fails = sum(r["word"] in ("FAIL", "REFUSED") for r in mine)
        cause = CAUSE.get(kind)
        named = sum(any(cause in reason for reason in r["reasons"]) for r in alarms) if cause else None
        coverage = ""
        covered = [r["covered"] for r in mine if r["covered"] is not None]
        if covered:
            coverage = f"  {np.mean([c[0] for c in covered]):.0%}, {np.mean([c[1] for c in covered]):.0%}"
        share = f"{named / len(alarms):.0%}" if named is not None and alarms else "-"
        print(f"{kind:<12}{len(mine):>6}{len(alarms) / len(mine):>10.0%}{fails / len(mine):>7.0%}"
              f"{share:>13}{coverage}")


if __name__ == "__main__":
    main()
