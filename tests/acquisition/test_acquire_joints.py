"""The arm's joint angles recorded at every station, next to its flange pose, and read back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hecal.acquisition.acquire import acquire
from hecal.acquisition.devices import Arm, open_arm, open_camera
from hecal.acquisition.session import STATIONS_FILE, Session, station_record
from hecal.cell.ur_kinematics import ARM_MODELS
from hecal.errors import BadInputError, BadInputFileError, DriverOperationError
from hecal.fakes import cell as sim
from hecal.geometry.se3 import make_transform, matrix_from_rotvec


class _NoJoints(sim.SimulatedArm):
    """A driver that cannot read joints: the base class's hook."""

    def _read_joints(self):
        return Arm._read_joints(self)


def _run(tmp_path, arm, camera, stations):
    with Session.create(tmp_path / "s", {"setup": "eye-in-hand"}) as session:
        outcomes = acquire(arm, camera, np.stack(stations), session, arm.cell.target)
    assert all(o.ok for o in outcomes), [o.reason for o in outcomes]
    with Session.open(tmp_path / "s", readonly=True) as session:
        return session.pose_pairs(), session.joints_rad(), session.ok_records()


@pytest.fixture
def cell_arm():
    sim.reset_cells()
    yield open_arm("sim://?seed=4"), open_camera("sim://?seed=4")
    sim.reset_cells()


def test_the_simulated_arm_records_the_joints_of_the_pose_it_reports(tmp_path, cell_arm):
    arm, camera = cell_arm
    home = arm.cell.home
    turned = home @ make_transform(matrix_from_rotvec([0.0, 0.0, 0.08]), [0.01, 0.0, 0.0])
    pairs, joints, records = _run(tmp_path, arm, camera, [home, turned])
    ur5e = ARM_MODELS[arm.arm_model]
    assert len(joints) == 2
    for q, g, record in zip(joints, pairs.gripper2base, records, strict=True):
        assert q.shape == (6,) and list(record).index("joints_rad") == list(record).index("gripper2base") + 2
        np.testing.assert_allclose(ur5e.flange(q), g, atol=1e-9)  # the joints of exactly the pose recorded
    # nearest the previous station's joints: one branch, small joint changes for a small move
    assert np.abs(joints[1] - joints[0]).max() < 0.3


def test_a_driver_that_cannot_read_joints_records_none_not_zeros(tmp_path, cell_arm):
    _, camera = cell_arm
    arm = _NoJoints(sim.get_cell(seed=4))
    assert arm.read_joints() is None
    _, joints, records = _run(tmp_path, arm, camera, [arm.cell.home])
    assert joints == [None] and records[0]["joints_rad"] is None
    line = json.loads((tmp_path / "s" / STATIONS_FILE).read_text().splitlines()[0])
    assert line["joints_rad"] is None


def test_the_simulated_pan_tilt_unit_records_its_two_joints(tmp_path):
    sim.reset_cells()
    try:
        arm, camera = open_arm("sim://?kind=ptu&seed=2"), open_camera("sim://?kind=ptu&seed=2")
        pan, tilt = arm.joints_of(arm.cell.home)
        stations = [arm.pan_tilt_pose(pan, tilt), arm.pan_tilt_pose(pan + 0.03, tilt - 0.02)]
        pairs, joints, _ = _run(tmp_path, arm, camera, stations)
    finally:
        sim.reset_cells()
    for q, g in zip(joints, pairs.gripper2base, strict=True):
        assert q.shape == (2,)
        np.testing.assert_allclose(arm.pan_tilt_pose(*q), g, atol=1e-12)
    # what the unit reports: the commanded joints, off by its zero offsets and noise (well under 0.01 rad)
    np.testing.assert_allclose(joints[1], [pan + 0.03, tilt - 0.02], atol=0.01)


def test_garbage_joints_are_refused_in_one_line(tmp_path, cell_arm):
    arm, _ = cell_arm

    class Garbage(sim.SimulatedArm):
        def _read_joints(self):
            return [0.1, float("nan")]

    with pytest.raises(DriverOperationError, match="joint angles reported by the arm"):
        Garbage(arm.cell).read_joints()
    with pytest.raises(BadInputError, match="station 0: joints_rad must be a list of finite angles"):
        station_record(0, reason="x", joints_rad=["a"])
    # a hand-edited file with bad joints: one line naming the file and line, when the joints are read
    with Session.create(tmp_path / "s", {"setup": "eye-in-hand"}) as session:
        session.append_station({"index": 0, "status": "ok", "gripper2base": np.eye(4).tolist(),
                                "target2cam": np.eye(4).tolist(), "joints_rad": [0.1, None]})
    with Session.open(tmp_path / "s", readonly=True) as session:
        with pytest.raises(BadInputFileError, match=r"stations.jsonl, line 1: station 0: joints_rad"):
            session.joints_rad()


def test_the_simulated_arms_error_is_its_kinematics_at_the_recorded_joints(tmp_path, cell_arm):
    arm, camera = cell_arm
    cell, robot = arm.cell, arm.cell.world.robot
    home = cell.home
    stations = [home @ make_transform(matrix_from_rotvec(w), v) for w, v in
                (([0, 0, 0], [0, 0, 0]), ([0, 0.25, 0], [0.05, 0, 0]), ([0.25, 0, 0.3], [0, 0.04, 0.02]))]
    pairs, joints, _ = _run(tmp_path, arm, camera, stations)
    error = cell.arm_error
    shifts = []
    for q, reported, station in zip(joints, pairs.gripper2base, stations, strict=True):
        # the flange really is where the true kinematics put it at the encoders' joints: only the
        # repeatability, encoder noise and settle tolerance (tens of micrometres) are left
        true = error.true_flange(q)
        assert np.linalg.norm(true[:3, 3] - station[:3, 3]) < 1e-4
        shift = np.linalg.norm(reported[:3, 3] - station[:3, 3])
        assert shift > 3 * robot.repeatability_m  # the kinematic error, well above the other errors
        shifts.append(reported[:3, 3] - station[:3, 3])
    # the error depends on the joints: not one fixed offset for every station
    assert np.linalg.norm(shifts[1] - shifts[2]) > 3 * robot.repeatability_m


def test_the_kinematic_error_has_the_worlds_rms_for_every_seed():
    for seed in (0, 1, 2):
        cell = sim.SimulatedCell(seed=seed)
        joints = cell._view_joints(ARM_MODELS["ur5e"], cell._accuracy.joints, np.random.default_rng(99))
        omega, v = cell.arm_error.flange_errors(joints)
        robot = cell.world.robot
        assert np.sqrt(np.mean(np.sum(v**2, axis=1))) == pytest.approx(robot.accuracy_m, rel=0.2)
        assert np.sqrt(np.mean(np.sum(omega**2, axis=1))) == pytest.approx(robot.accuracy_rad, rel=0.2)
        assert np.abs(cell.arm_error.offsets).max() > 0  # joint zero offsets, not only a pose error
