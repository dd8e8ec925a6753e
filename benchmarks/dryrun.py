"""Dry-run wall time: the whole main job on the simulated cell, split into its phases.

For 12 and 30 stations at 1280x800 (the default world), prints the total wall time of
``run_handeye(dry_run=True)`` and its split: render (the simulated camera's grab), detect (target
detection + PnP + quality), write (PNG frames and the flushed station lines), move (the simulated
arm: no real sleeping, so only its bookkeeping), solve (calibration, pixel refinement, hold-out
verification, result.json; timed again on the finished folder, the same work as the run's own; its
process CPU time beside it, which another job on the machine changes less than the wall time), and
the rest of the run's time (planning, opening drivers, the session, and the run's own solve).
Run: ``python benchmarks/dryrun.py``. Target: 12 stations in under 10 s on this 2-core machine.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from hecal.fakes.cell import reset_cells
from hecal.jobs.handeye import run_handeye, solve_session


def run(n: int) -> dict:
    reset_cells()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "s"
        start = time.perf_counter()
        run_handeye(folder, stations=n, dry_run=True)
        total = time.perf_counter() - start
        records = [json.loads(line) for line in (folder / "stations.jsonl").read_text().splitlines()]
        phase = {"move": 0.0, "render": 0.0, "write": 0.0, "detect": 0.0}
        for r in records:
            t = r.get("timings_s") or {}
            phase["move"] += t.get("move_settle", 0.0)
            phase["render"] += t.get("grab", 0.0)
            phase["write"] += t.get("write_frame", 0.0)
            phase["detect"] += t.get("detect", 0.0)
        start, cpu = time.perf_counter(), time.process_time()
        solve_session(folder)
        phase["solve"] = time.perf_counter() - start
        phase["solve cpu"] = time.process_time() - cpu
        phase["rest"] = total - sum(v for k, v in phase.items() if k not in ("solve", "solve cpu"))
        return {"total": total, **phase}


def main() -> None:
    columns = ("render", "detect", "write", "move", "solve", "solve cpu", "rest")
    print(f"{'stations':>8} {'total s':>8} " + " ".join(f"{k:>9}" for k in columns))
    for n in (12, 30):
        r = run(n)
        print(f"{n:>8} {r['total']:>8.2f} " + " ".join(f"{r[k]:>9.2f}" for k in columns))


if __name__ == "__main__":
    main()
