"""One fault grammar for the fakes (hecal.fakes.faults): NAME@K, or NAME alone where a fake allows it."""

import pytest

from hecal.errors import BadInputError
from hecal.fakes import ptu, ur_controller
from hecal.fakes.faults import AT_ONCE, parse_fault

CELL = ("protective-stop", "disconnect", "unreachable")


def test_name_at_index_with_case_and_spaces_ignored():
    assert parse_fault("Protective-Stop @ 3", CELL) == ("protective-stop", 3)
    assert parse_fault(None, CELL) is None and parse_fault("", CELL) is None
    assert parse_fault("silence", ptu.FAULTS, index="MOVE", index_required=False) == ("silence", AT_ONCE)


@pytest.mark.parametrize("text, says", [
    ("explode@2", "fault 'explode@2' is not NAME@STATION: NAME must be one of protective-stop, disconnect, "
                  "unreachable (e.g. protective-stop@3)"),
    ("protective-stop", "fault 'protective-stop' is not NAME@STATION: "),
    ("disconnect@x", "fault 'disconnect@x' is not NAME@STATION: "),
])
def test_a_bad_fault_is_one_line_listing_the_names(text, says):
    with pytest.raises(BadInputError) as caught:
        parse_fault(text, CELL)
    assert str(caught.value).startswith(says)


def test_the_fakes_share_it():
    assert ptu.parse_fault("garbage@3") == ("garbage", 3) and ptu.parse_fault("silence") == ("silence", -1)
    with pytest.raises(BadInputError, match="is not NAME@MOVE or NAME: NAME must be one of garbage, silence"):
        ptu.FakePTU(fault="meltdown")
    assert ur_controller.parse_faults(["freeze", "disconnect@2"]) == ({2: "disconnect"}, ["freeze"])


def test_a_bump_or_a_slip_moves_the_target_or_camera_of_the_simulated_cell_at_its_move():
    import numpy as np

    from hecal.acquisition.devices import open_arm
    from hecal.fakes.cell import reset_cells
    from hecal.fakes.faults import parse_bump
    from hecal.geometry.se3 import transform_distance

    assert parse_bump("target:1mm,2mrad@6") == ("target", 0.001, 0.002, 6)
    assert parse_bump("camera:0.5mrad") == ("camera", 0.0, 0.0005, AT_ONCE)
    for bad in ("board:1mm", "target:1cm", "target:1mm,2mm", "target"):
        with pytest.raises(BadInputError, match="is not PART:SIZES"):
            parse_bump(bad)
    reset_cells()
    arm = open_arm("sim://?seed=9&bump=target:1mm,2mrad@1&slip=camera:0.5mrad@2&tcp_z_mm=100")
    start_x, start_y = arm.cell.truth()
    home = arm.read_pose()
    np.testing.assert_allclose(home[:3, 3] - arm.cell.reported_gripper2base(noise=False)[:3, 3],
                               home[:3, :3] @ [0, 0, 0.1], atol=1e-4)  # the TCP, not the flange
    moved = []
    for _ in range(4):
        arm._move(arm.cell.home, 0.1, 0.3)
        x, y = arm.cell.truth()
        moved.append((transform_distance(x, start_x), transform_distance(y, start_y)))
    assert moved[0][1][0] == 0 and abs(moved[1][1][0] - 0.002) < 1e-9 and abs(moved[1][1][1] - 0.001) < 1e-9
    assert [round(float(m[0][0]) / 0.0005) for m in moved] == [0, 0, 1, 2]  # the camera slips at each move from 2
    arm.close()
    reset_cells()


def test_early_reads_give_the_pose_of_before_the_move_ended_and_the_verdict_is_not_pass(tmp_path):
    import numpy as np

    from hecal.acquisition.devices import open_arm
    from hecal.fakes.cell import get_cell, reset_cells
    from hecal.geometry.se3 import transform_distance
    from hecal.jobs.handeye import run_handeye

    with pytest.raises(BadInputError, match="early_read_ms=-5: give the milliseconds"):
        open_arm("sim://?early_read_ms=-5")
    reset_cells()
    arm = open_arm("sim://?seed=3&early_read_ms=50")
    station = get_cell(None, None, 3).home.copy()
    station[:3, 3] += [0.05, 0.0, 0.0]
    arm.move_to(station)
    read = arm.read_pose()
    end = arm.cell.move_end_s
    np.testing.assert_allclose(read, arm.cell.reported_gripper2base(end - 0.05, noise=False), atol=1e-4)
    assert transform_distance(read, arm.cell.reported_gripper2base(noise=False))[1] > 1e-3  # still on its way
    arm.close()
    reset_cells()
    run = run_handeye(tmp_path / "s", robot="sim://?seed=3&early_read_ms=50", stations=12, dry_run=True, seed=3)
    verdict = run.result["verdict"]
    assert verdict["word"] != "PASS" and "poses read before the arm settled" in " ".join(verdict["reasons"])
    reset_cells()


def test_a_tcp_in_the_poses_is_told_from_the_joints_and_the_verdict_names_it(tmp_path):
    import numpy as np

    from hecal.fakes.cell import reset_cells
    from hecal.jobs.handeye import run_handeye, tcp_in_poses

    reset_cells()
    run = run_handeye(tmp_path / "s", robot="sim://?seed=2&tcp_z_mm=100", stations=12, dry_run=True, seed=2)
    reset_cells()
    tcp = run.result["tcp_in_poses"]
    assert tcp["arm_model"] == "ur5e"
    np.testing.assert_allclose(tcp["translation_mm"], [0, 0, 100], atol=0.5)
    np.testing.assert_allclose(tcp["rotation_deg"], [0, 0, 0], atol=0.05)
    verdict = run.result["verdict"]
    assert verdict["word"] == "CHECK" and "the recorded poses are not the flange's" in verdict["line"]
    # flange poses: nothing to tell
    from hecal.acquisition.session import Session

    clean = run_handeye(tmp_path / "c", robot="sim://?seed=2", stations=12, dry_run=True, seed=2)
    reset_cells()
    with Session.open(clean.session_dir, readonly=True) as session:
        assert tcp_in_poses(session.pose_pairs().gripper2base, session.joints_rad()) is None
    assert "tcp_in_poses" not in clean.result


def test_a_pose_only_arm_reports_no_joints_and_a_bad_value_is_one_line():
    from hecal.acquisition.devices import open_arm
    from hecal.fakes.cell import reset_cells

    reset_cells()
    with open_arm("sim://?seed=4&joints=none") as arm:
        assert arm.read_joints() is None and arm.read_pose().shape == (4, 4)
    with open_arm("sim://?seed=4") as arm:
        assert arm.read_joints().shape == (6,)
    with pytest.raises(BadInputError, match="joints='all': use reported"):
        open_arm("sim://?joints=all")
    reset_cells()
