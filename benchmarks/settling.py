"""Settling on the ur:// path against an e-Series' sensor noise and overshoot, beside a quiet fake.

The real ur_rtde client and the ``ur://`` driver against the fake UR controller (its own process),
in one process, on the same stations:

* ``quiet``: the fake without speed noise and overshoot (``--quiet-sensors``), the driver's
  thresholds measured from its reads;
* ``e-Series``: the fake with an e-Series' ``actual_TCP_speed`` noise and an overshoot at each stop,
  the driver's thresholds measured from its reads;
* ``e-Series, fixed``: the same fake with the old fixed thresholds (50 um, 0.1 mrad, 1e-4 m/s) and a
  settle timeout of :data:`FIXED_TIMEOUT_S` in place of 60 s.

Prints, per run: the measured read noise, the thresholds, the settle time per station (from the
end of the commanded motion to ``move_to`` returning, wall s) and its ratio to ``quiet``, and how
far the true flange moved after ``move_to`` returned (um: a premature settle shows here).
Run: ``python benchmarks/settling.py``.
"""

from __future__ import annotations

import time

import numpy as np

from hecal.acquisition.devices import open_arm
from hecal.errors import DriverTimeoutError
from hecal.fakes.ur_controller import FakeURController
from hecal.geometry.se3 import transform_distance, transform_from_pose_vector

STATIONS = [transform_from_pose_vector(p) for p in (
    [0.35, -0.20, 0.30, 2.9, 0.4, 0.1], [0.45, 0.05, 0.25, 2.6, -0.6, 0.3],
    [0.30, 0.20, 0.35, 3.0, 0.2, -0.5], [0.40, -0.05, 0.30, 2.8, 0.1, 0.2],
)]
OPTIONS = "?speed=0.25&accel=0.5&settle_delay=0"
TIME_SCALE = 2.0
FIXED_TIMEOUT_S = 5.0


def run(quiet: bool, fixed: bool) -> dict:
    with FakeURController(time_scale=TIME_SCALE, quiet_sensors=quiet) as ur, open_arm(ur.uri + OPTIONS) as arm:
        row = {"noise": dict(arm.noise), "thresholds": (arm.settle_tolerance_m, arm.settle_tolerance_rad,
                                                        arm.speed_threshold_m_s)}
        if fixed:
            arm.settle_tolerance_m, arm.settle_tolerance_rad, arm.speed_threshold_m_s = 5e-5, 1e-4, 1e-4
            arm.timeout_s = FIXED_TIMEOUT_S
        settles, drift = [], []
        for station in STATIONS:
            try:
                arm.move_to(station)
            except DriverTimeoutError:
                row["timed_out"] = True
                return row
            returned = time.monotonic()
            at_return = np.asarray(ur.sim("truth")["flange2base"])
            target = ur.sim("targets")["targets"][-1]
            settles.append(returned - (target["t"] + target["duration_s"]) - _controller_offset(ur))
            time.sleep(0.3)
            drift.append(transform_distance(at_return, np.asarray(ur.sim("truth")["flange2base"]))[1])
        row.update(settle_s=float(np.mean(settles)), drift_um=float(np.max(drift) * 1e6))
        return row


def _controller_offset(ur) -> float:
    """``time.monotonic()`` minus the controller's time (s): the fake's clock starts at its launch."""
    before = time.monotonic()
    t = ur.sim("truth")["t"]
    return 0.5 * (before + time.monotonic()) - t


def main() -> None:
    rows = {"quiet": run(True, False), "e-Series": run(False, False), "e-Series, fixed": run(False, True)}
    base = rows["quiet"]["settle_s"]
    print(f"settling over {len(STATIONS)} stations, motion {TIME_SCALE:g}x the commanded speed")
    print("| run | noise um / urad / mm/s (RMS) | thresholds um / urad / mm/s | settle s / station | ratio to quiet "
          "| moved after return um |")
    print("|---|---|---|---|---|---|")
    for name, row in rows.items():
        noise = row["noise"]
        thresholds = row["thresholds"] if not name.endswith("fixed") else (5e-5, 1e-4, 1e-4)
        cells = (f"{noise['translation_m'] * 1e6:.1f} / {noise['rotation_rad'] * 1e6:.1f} / "
                 f"{noise['speed_m_s'] * 1e3:.3f}",
                 f"{thresholds[0] * 1e6:.1f} / {thresholds[1] * 1e6:.1f} / {thresholds[2] * 1e3:.3f}")
        if row.get("timed_out"):
            print(f"| {name} | {cells[0]} | {cells[1]} | timed out ({FIXED_TIMEOUT_S:g} s) | - | - |")
        else:
            print(f"| {name} | {cells[0]} | {cells[1]} | {row['settle_s']:.3f} | {row['settle_s'] / base:.2f} | "
                  f"{row['drift_um']:.1f} |")


if __name__ == "__main__":
    main()
