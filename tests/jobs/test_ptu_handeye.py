"""The whole job on a pan-tilt cell through the real ptu:// driver: pyserial to a fake unit on a pty,
a simulated camera on the unit's true plate (``sim://?kind=ptu&follow=ptu://PORT``)."""

import importlib.resources

import numpy as np
import pytest

from hecal.acquisition.devices import open_arm, open_camera
from hecal.acquisition.session import Session
from hecal.errors import DriverInitError, DriverOperationError
from hecal.fakes.cell import get_cell
from hecal.fakes.ptu import FakePTU
from hecal.geometry.se3 import transform_distance
from hecal.jobs.handeye import run_handeye

PLAN = str(importlib.resources.files("hecal.plans") / "pan-tilt-eye-in-hand-8.yaml")


def _run(unit, out, **options):
    return run_handeye(out, robot=unit.uri + "&settle_delay=0.05", camera=f"sim://?kind=ptu&follow=ptu://{unit.port}",
                       plan=PLAN, confirm=lambda plan, question=None: True, **options)


def test_the_whole_job_on_the_fake_pan_tilt_unit(tmp_path):
    with FakePTU(time_scale=5) as unit:
        run = _run(unit, tmp_path / "session")
        assert unit.moves >= 8
    truth = get_cell(kind="ptu").truth("eye-in-hand")[0]
    rotation, translation = transform_distance(np.asarray(run.result["transform"]), truth)
    assert rotation < 1e-3 and translation < 1e-3  # the fake unit's only error is its step size
    assert all(outcome.ok for outcome in run.outcomes) and len(run.outcomes) == 8
    assert not any("do not fit together" in w for w in run.result["warnings"])
    # a unit that turns the camera about a point cannot set a camera/robot scale: no check, no offer
    assert "scale" not in run.result and "--refine-intrinsics" not in run.result["verdict"]["line"]


def test_a_unit_that_starts_answering_garbage_stops_the_job_and_keeps_the_stations(tmp_path):
    with FakePTU(time_scale=5, fault="garbage@3") as unit:
        with pytest.raises(DriverOperationError, match="baud rate|garbage|does not answer"):
            _run(unit, tmp_path / "session")
    with Session.open(tmp_path / "session") as session:
        kept = [r["index"] for r in session.records if r.get("status") == "ok"]
    assert kept and kept == list(range(len(kept))) and len(kept) < 8


def test_a_camera_cannot_follow_a_unit_that_is_not_there():
    with pytest.raises(DriverInitError, match="no fake pan-tilt unit serves /dev/pts/999"):
        open_camera("sim://?kind=ptu&follow=ptu:///dev/pts/999")


def test_from_where_the_unit_stands_with_no_plan(tmp_path):
    """No plan: the job starts from the unit's current position, probes with turns of each joint
    and both (two joints make no translation), says what two joints cannot determine, plans for
    the unit and calibrates, all through the real ptu:// driver."""
    lines = []
    with FakePTU(time_scale=5) as unit:
        with open_arm(unit.uri + "&settle_delay=0.05") as ptu:  # the user turns the unit to look at the board
            ptu.move_to(get_cell(kind="ptu").home)
        run = run_handeye(tmp_path / "session", robot=unit.uri + "&settle_delay=0.05",
                          camera=f"sim://?kind=ptu&follow=ptu://{unit.port}", stations=8,
                          confirm=lambda plan, question=None: True, on_step=lines.append)
    truth = get_cell(kind="ptu").truth("eye-in-hand")[0]
    rotation, translation = transform_distance(np.asarray(run.result["transform"]), truth)
    assert rotation < 1.5e-3 and translation < 1e-3
    assert any(line.startswith("note: the tilt joint's zero offset") for line in lines)
    assert any(line.startswith("note: two joints cannot roll the camera") for line in lines)
    probe = next(line for line in lines if line.startswith("probe: ") and "turns of the pan and tilt" in line)
    assert "up to 10 deg" in probe
    with Session.open(tmp_path / "session", readonly=True) as session:
        flange = np.array([r["gripper2base"] for r in session.ok_records()])
    start = flange[0]
    rot, _ = transform_distance(flange[1:9], start[None])
    assert np.all(rot < np.radians(10) + 2e-3)  # the probe stayed within its bound
    assert len(flange) >= 9 + 6
