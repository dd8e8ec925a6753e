"""hecal.cell.reach: one reach model that the simulated arm, the plan check and the planner all use."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hecal.cell.pantilt import PanTiltKinematics
from hecal.cell.reach import Reach, joint_limit_margins, joint_limit_problems
from hecal.cell.ur_kinematics import ARM_MODELS, joint_solution_problem
from hecal.cell.world import load_world
from hecal.fakes import cell as sim
from hecal.geometry.se3 import make_transform, matrix_from_rotvec
from hecal.planning.optimiser import Constraints, station_problems
from hecal.planning.plans import Plan, check_plan

WORLD = load_world()


pytestmark = pytest.mark.usefixtures("fresh_cells")  # tests/conftest.py: every test on new simulated cells


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """Flange poses spread over and beyond the default arm's reach, floor, box and wrist limits."""
    rng = np.random.default_rng(seed)
    rotations = matrix_from_rotvec(rng.normal(size=(n, 3)) * 1.5)
    positions = rng.uniform([-1.0, -1.0, -0.2], [1.0, 1.0, 0.9], size=(n, 3))
    return make_transform(rotations, positions)


def test_the_simulated_arm_the_plan_check_and_the_planner_refuse_with_the_same_words():
    reach = WORLD.robot.reach
    assert reach.kinematics == WORLD.robot.kinematics and reach.reach_max_m == WORLD.robot.reach_max_m
    arm = sim.SimulatedArm(sim.get_cell())
    constraints = Constraints.for_robot(WORLD.robot)
    assert constraints.reach == reach  # the planner's constraints hold the same reach model
    poses = random_poses(200)
    refused = 0
    for g in poses:
        why = reach.problems(g)
        assert reach.problem(g) == (why[0] if why else None)
        assert arm.check_station(g) == reach.problem(g)
        planner = [line.removeprefix("station 0: ") for line in
                   station_problems(g[None], g[None], WORLD.target, WORLD.intrinsics(), constraints)]
        assert [line for line in planner if line in why] == why  # every reach reason, in the same words
        refused += bool(why)
    assert 20 < refused < 200
    # the plan check names the first reason of each refused station
    plan = Plan(poses[:20], np.full((20, 4, 4), np.nan), "eye-in-hand")
    problems = check_plan(plan, WORLD).problems
    for k, g in enumerate(poses[:20]):
        if (why := reach.problem(g)) is not None:
            assert f"station {k}: {why}" in problems


def test_every_limit_has_its_reason():
    reach = Reach(reach_min_m=0.2, reach_max_m=0.85, workspace_min_m=(-0.85, -0.85, -0.1),
                  workspace_max_m=(0.85, 0.85, 0.3), floor_z_m=0.05, floor_clearance_m=0.01,
                  max_flange_elevation_rad=math.radians(60), kinematics="ur5e")
    down = np.diag([1.0, -1.0, -1.0])
    assert reach.problems(make_transform(down, [0.4, 0.2, 0.25])) == []
    far = reach.problems(make_transform(down, [0.9, 0.2, 0.25]))
    assert far[0] == "the flange would be 0.955 m from the base origin, beyond the reach of 0.850 m"
    assert "outside the workspace box [-0.85, -0.85, -0.1] .. [0.85, 0.85, 0.3] m" in far[1]
    assert reach.problems(make_transform(down, [0.1, 0.1, 0.1]))[0].endswith(
        "inside the minimum reach 0.200 m (too close to the base)")
    assert reach.problem(make_transform(down, [0.4, 0.2, 0.055])) == (
        "the flange would be at z = 0.055 m, below the floor at z = 0.050 m plus 0.010 m clearance")
    up = make_transform(matrix_from_rotvec([0.0, -0.3, 0.0]), [0.4, 0.2, 0.25])
    assert reach.problem(up) == (
        "the tool z axis would point 73 deg above the horizontal, more than the wrist allows (60 deg)")
    near_axis = make_transform(down, [0.05, 0.02, 0.25])
    assert "no joint solution" in reach.problems(near_axis)[-1]
    assert reach.problems(near_axis)[-1] == joint_solution_problem("ur5e", near_axis)
    assert Reach().problems(make_transform(down, [5.0, 5.0, -5.0])) == []  # nothing limited


@pytest.mark.parametrize("kinematics", [None, "ur5e"])
def test_the_margins_are_the_same_limits(kinematics):
    reach = Reach.of(WORLD.robot, kinematics=kinematics)
    poses = random_poses(500, seed=1)
    inside = reach.margins(poses).min(axis=1) >= 0
    exact = np.array([not reach.problems(g) for g in poses])
    if kinematics is None:
        assert (inside == exact).all()
    else:  # the margin of the joint solution is its smooth part only: the wrist outside the shoulder cylinder
        assert not (exact & ~inside).any()
        d = ARM_MODELS[kinematics].d
        wrist = poses[:, :3, 3] - d[5] * poses[:, :3, 2]
        in_cylinder = np.hypot(wrist[:, 0], wrist[:, 1]) < abs(d[3])
        assert (inside == (np.array([not Reach.of(WORLD.robot, kinematics=None).problems(g) for g in poses])
                           & ~in_cylinder)).all()
    # buffers move every margin inwards
    assert (reach.margins(poses, 0.01, 0.01, 0.01) <= reach.margins(poses) + 1e-12).all()
    assert Reach().margins(poses).shape == (500, 0)


def test_joint_limits_of_the_unit_and_of_the_planner_are_one_check():
    unit = PanTiltKinematics(WORLD.pan_tilt)
    constraints = Constraints.for_pan_tilt(WORLD.pan_tilt)
    assert unit.joint_limits == constraints.joint_limits
    (pan_lo, pan_hi), (tilt_lo, tilt_hi) = WORLD.pan_tilt.pan_limits_rad, WORLD.pan_tilt.tilt_limits_rad
    for joints in ([0.1, 0.2], [pan_hi + 0.1, 0.2], [0.0, tilt_lo - 0.2], [pan_lo - 0.1, tilt_hi + 0.1]):
        why = joint_limit_problems(joints, unit.joint_limits)
        assert unit.limit_problem(joints) == (why[0] if why else None)
        g = unit.gripper2base(*joints)
        assert unit.station_problem(g) == unit.limit_problem(unit.joints(g)[0])
        margins = joint_limit_margins(np.array([joints]), unit.joint_limits)
        assert (margins.min() >= 0) == (not why)
    assert joint_limit_problems([9.0, 9.0], (("pan", None), ("tilt", None))) == []
    assert joint_limit_problems([0.0, 1.4], unit.joint_limits) == [
        f"tilt 80.2 deg is outside its joint limits [{math.degrees(tilt_lo):.1f}, {math.degrees(tilt_hi):.1f}] deg"]
