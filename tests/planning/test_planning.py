"""The station planner: constraints kept, the bound improved, plan files, checks, exports, the CLI."""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
from dataclasses import replace

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from hecal.calibration.solvers.ml import cramer_rao_bound
from hecal.cell.pantilt import PanTiltKinematics
from hecal.cell.world import load_world
from hecal.cli import app
from hecal.errors import BadInputError, BadInputFileError, DegenerateMotionError
from hecal.fakes import cell as sim
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import (
    invert,
    pose_vector_from_transform,
    rotation_angle,
    transform_distance,
    transform_from_pose_vector,
)
from hecal.jobs.handeye import run_handeye
from hecal.planning.optimiser import (
    Constraints,
    PlannerNoise,
    PlanRequest,
    move_costs,
    order_stations,
    path_cost,
    plan_stations,
    predicted_covariance,
)
from hecal.planning.plans import (
    Plan,
    anchored_on_estimate,
    anchored_to_world,
    check_plan,
    default_plan,
    export_plan,
    load_plan,
    make_plan,
    read_csv_export,
    save_plan,
)
from hecal.planning.views import target_in_view, view_geometry

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}
WORLD = load_world()


pytestmark = pytest.mark.usefixtures("fresh_cells")  # tests/conftest.py: every test on new simulated cells


def _arm_request(n=6, setup="eye-in-hand", **constraints):
    x, y = WORLD.geometry(setup)
    return PlanRequest(n, setup, x, y, WORLD.target, WORLD.intrinsics(),
                       constraints=Constraints.for_robot(WORLD.robot, **constraints))


def _ptu_request(n=6, setup="eye-in-hand", **constraints):
    x, y = WORLD.geometry(setup, "ptu")
    c = Constraints.for_pan_tilt(WORLD.pan_tilt, **{"min_view_angle_rad": 0.0, "max_view_angle_rad": math.radians(75),
                                                     "min_separation_rad": math.radians(3), "min_spacing_m": 0.0,
                                                     **constraints})
    return PlanRequest(n, setup, x, y, WORLD.target, WORLD.intrinsics(), constraints=c, device="pan-tilt",
                       pan_tilt=PanTiltKinematics(WORLD.pan_tilt), travel_joint_speed_rad_s=WORLD.pan_tilt.speed_rad_s)


def _assert_keeps_constraints(planned, request):
    """Every constraint the plan claims, recomputed here from the stations alone."""
    c, intr = request.constraints, WORLD.intrinsics()
    for k, (g, view) in enumerate(zip(planned.gripper2base, planned.cam2target)):
        assert target_in_view(WORLD.target, invert(view), intr.camera_matrix, intr.dist_coeffs, intr.image_size,
                              c.margin_px), k
        p = view[:3, 3]
        distance = np.linalg.norm(p)
        assert c.min_distance_m <= distance <= c.max_distance_m, (k, distance)
        angle = math.acos(-p[2] / distance)  # the camera looks at the target from its -z side
        assert c.min_view_angle_rad - 1e-9 <= angle <= c.max_view_angle_rad + 1e-9, (k, math.degrees(angle))
        if request.device == "arm":
            assert WORLD.robot.reach.problem(g) is None, k
            assert g[2, 3] >= WORLD.robot.floor_z_m
            assert np.all(g[:3, 3] >= WORLD.robot.workspace_min_m) and np.all(g[:3, 3] <= WORLD.robot.workspace_max_m)
    rot = planned.cam2target[:, :3, :3]
    i, j = np.triu_indices(len(rot), 1)
    assert rotation_angle(np.swapaxes(rot[i], 1, 2) @ rot[j]).min() >= c.min_separation_rad - 1e-6
    centres = planned.cam2target[:, :3, 3]
    assert np.linalg.norm(centres[i] - centres[j], axis=1).min() >= c.min_spacing_m - 1e-6


def test_shipped_example_plans_load_and_pass_the_check_on_the_default_world():
    from hecal.plans import PLANS_DIR, plan_path

    names = sorted(p.name for p in PLANS_DIR.glob("*.yaml"))
    assert {"eye-in-hand-12.yaml", "eye-to-hand-12.yaml", "pan-tilt-eye-in-hand-8.yaml"} <= set(names)
    for name in names:
        plan = load_plan(plan_path(name))
        report = check_plan(plan, WORLD)
        assert report.ok, (name, report.problems)
        assert plan.predicted["verdict"] == "unique" and plan.predicted["monte_carlo"]["trials"] >= 100


# ------------------------------------------------------------------------------------------ the planner
@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_arm_plans_keep_every_constraint_and_beat_the_starting_ring(setup):
    request = _arm_request(8, setup)
    planned = plan_stations(request)
    _assert_keeps_constraints(planned, request)
    assert planned.analysis.verdict == "unique"
    start = np.trace(planned.start_covariance[:3, :3]) + np.trace(planned.start_covariance[3:6, 3:6])
    final = np.trace(planned.covariance[:3, :3]) + np.trace(planned.covariance[3:6, 3:6])
    assert final < 0.8 * start  # measured: 0.4-0.5 of the ring's
    # the simulated arm accepts every station
    arm = sim.SimulatedArm(sim.get_cell(setup=setup))
    assert arm.check_plan(planned.gripper2base) == []
    # ordered for short travel: no worse than the order the optimiser left them in
    assert planned.travel["time_s"] <= planned.travel["unordered_time_s"] + 1e-9
    # pairs: every station takes part
    assert set(planned.pairs.ravel()) == set(range(8))


def test_an_eye_to_hand_plan_spreads_its_distances_so_a_scale_error_cannot_hide_in_x():
    from hecal.planning import optimiser

    request = _arm_request(12, "eye-to-hand")
    planned = plan_stations(request)
    distance, _ = view_geometry(planned.cam2target)
    # with the camera's scale held as known, the board sat at one distance (0.36-0.38 m): a focal length
    # or square size 2 % off then moved X by 7 mm along the optical axis and the scale check read 1.0045
    assert distance.max() > 1.5 * distance.min(), distance
    problem = optimiser._Problem(request)
    information = problem.information(planned.gripper2base, planned.cam2target)
    scale_std = np.sqrt(np.linalg.inv(information)[-1, -1])
    assert scale_std < 0.3 * optimiser.SCALE_PRIOR_RELATIVE  # the stations, not the prior, hold it (0.22x)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_pan_tilt_plans_lie_on_the_unit_and_say_what_two_joints_cannot_do(setup):
    request = _ptu_request(6, setup)
    planned = plan_stations(request)
    _assert_keeps_constraints(planned, request)
    unit = sim.SimulatedPanTilt(sim.get_cell(setup=setup, kind="ptu"))
    assert unit.check_plan(planned.gripper2base) == []
    kin = PanTiltKinematics(WORLD.pan_tilt)
    for joints, g in zip(planned.joints_rad, planned.gripper2base):
        np.testing.assert_allclose(kin.gripper2base(*joints), g, atol=1e-9)
    assert planned.analysis.verdict == "unique"
    # both joints change between the stations, so the screw axes are neither parallel nor coaxial
    assert np.ptp(planned.joints_rad[:, 0]) > math.radians(5) and np.ptp(planned.joints_rad[:, 1]) > math.radians(5)
    assert planned.analysis.axis_separation_rad > math.radians(20)
    text = " ".join(planned.notes)
    assert "zero offset" in text and ("cam2gripper" if setup == "eye-in-hand" else "cam2base") in text
    assert "roll the camera" in text


def test_the_planner_uses_the_cells_kinematics_and_the_visions_camera():
    import cv2

    from hecal.planning.views import project_camera_points
    from hecal.vision.intrinsics import CameraIntrinsics

    # one pan-tilt forward kinematics, vectorised: a batch is the stations one by one
    kin = PanTiltKinematics(WORLD.pan_tilt)
    joints = np.random.default_rng(2).uniform(-0.5, 0.5, (7, 2))
    batch = kin.gripper2base(joints[:, 0], joints[:, 1])
    assert batch.shape == (7, 4, 4) and kin.gripper2base(0.1, 0.2).shape == (4, 4)
    for j, g in zip(joints, batch):
        np.testing.assert_allclose(kin.gripper2base(*j), g, atol=1e-15)
    # the planner's numpy projection is OpenCV's, for the world's camera and a rational lens
    world = WORLD.intrinsics()
    rational = CameraIntrinsics(world.camera_matrix, [-0.2, 0.05, 1e-3, -2e-3, 0.01, 0.1, -0.02, 0.03],
                                world.image_size)
    points = np.random.default_rng(3).uniform([-0.2, -0.15, 0.3], [0.2, 0.15, 0.8], (50, 3))
    for intrinsics in (world, rational):
        expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), intrinsics.camera_matrix,
                                        intrinsics.dist_coeffs)
        np.testing.assert_allclose(project_camera_points(intrinsics, points), expected.reshape(-1, 2), atol=1e-6)
    # a plan's made_for camera is the CameraIntrinsics it was made with
    plan = make_plan(_arm_request(5), optimise=False)
    camera = plan.camera()
    assert isinstance(camera, CameraIntrinsics) and camera.image_size == world.image_size
    np.testing.assert_array_equal(camera.camera_matrix, world.camera_matrix)


def test_pan_tilt_unit_with_one_usable_joint_is_refused_with_the_reason():
    # the tilt joint pinned at the angle that sees the target: only pan motions, all about one line
    request = _ptu_request(4, "eye-in-hand", tilt_limits_rad=(0.5930, 0.5931), min_separation_rad=0.0)
    with pytest.raises(DegenerateMotionError) as raised:
        plan_stations(request)
    message = str(raised.value)
    assert message.startswith("the planned stations cannot determine the answer: ") and "\n" not in message
    assert raised.value.analysis.verdict in ("undetermined", "translation-free")


def test_the_bound_is_the_cramer_rao_bound_of_the_noise_model():
    planned = plan_stations(_arm_request(5), optimise=False)
    x, y = WORLD.geometry("eye-in-hand")
    ours = predicted_covariance(planned.gripper2base, planned.cam2target, x, y, "eye-in-hand",
                                PlannerNoise(TSAI_LENZ_NOISE, reference_distance_m=None))
    theirs = cramer_rao_bound(planned.gripper2base, invert(planned.cam2target), x, y, "eye-in-hand", TSAI_LENZ_NOISE)
    np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-18)
    # with distance scaling, a camera farther than the reference is noisier: a larger bound
    far = predicted_covariance(planned.gripper2base, planned.cam2target, x, y, "eye-in-hand",
                               PlannerNoise(TSAI_LENZ_NOISE, reference_distance_m=0.1))
    assert np.trace(far[:6, :6]) > np.trace(ours[:6, :6])


def test_monte_carlo_agrees_with_the_bound():
    x, y = WORLD.geometry("eye-in-hand")
    # the Monte Carlo draws the noise model's independent station noise, without the arm's
    # parameters: the bound of that model (a plan for the parameters holds them too)
    plan = make_plan(replace(_arm_request(10), arm_parameters=False), monte_carlo_trials=60, seed=3)
    p = plan.predicted
    mc = p["monte_carlo"]
    assert mc["failed"] == 0 and mc["trials"] == 60
    # the ML solve is efficient: its RMS error is the bound within the sampling error of 60 trials
    assert 0.7 < mc["rms_rotation_rad"] / p["bound_rotation_rad"] < 1.3
    assert 0.7 < mc["rms_translation_m"] / p["bound_translation_m"] < 1.3
    assert p["bound_rotation_rad"] < p["start_ring_bound_rotation_rad"]


def test_travel_ordering_finds_the_short_path():
    rng = np.random.default_rng(0)
    xs = rng.permutation(np.linspace(0.0, 0.9, 10))
    g = np.stack([transform_from_pose_vector([x, 0.3, 0.4, 0, 0, 0]) for x in xs])
    costs = move_costs(g)
    path = order_stations(costs)
    assert sorted(path.tolist()) == list(range(10))
    np.testing.assert_allclose(path_cost(path, costs), 0.9 / 0.1)  # end to end at 0.1 m/s
    assert path_cost(np.arange(10), costs) > 2 * path_cost(path, costs)
    # 2-opt never loses to nearest neighbour on random stations
    g = transform_from_pose_vector(np.column_stack([rng.uniform(-0.5, 0.5, (15, 3)), rng.uniform(-1, 1, (15, 3))]))
    costs = move_costs(g)
    path = order_stations(costs)
    assert path_cost(path, costs) <= path_cost(np.arange(15), costs)


@pytest.mark.parametrize(("change", "message"), [
    ({"n_stations": 2}, "2 stations: a plan needs at least 3"),
    ({"n_stations": 100000}, "100000 stations: a plan needs at least 3 and at most 200"),
    ({"distance_m": 0.79, "constraints": Constraints.for_robot(WORLD.robot, min_distance_m=0.7, max_distance_m=0.8)},
     "--distance-m 0.79 is out of reach"),
])
def test_infeasible_requests_fail_with_one_line(change, message):
    request = _arm_request(6)
    for key, value in change.items():
        setattr(request, key, value)
    with pytest.raises(BadInputError) as raised:
        plan_stations(request)
    assert message in str(raised.value) and "\n" not in str(raised.value)


def test_a_target_that_cannot_fit_the_image_fails_with_one_line():
    from hecal.vision.targets import TargetSpec

    request = _arm_request(6)
    request.target = TargetSpec(type="charuco", columns=8, rows=6, square_size_m=0.2, marker_size_m=0.15,
                                dictionary="DICT_5X5_100", origin="center")
    with pytest.raises(BadInputError, match=r"does not fit the 1280x800 image .* at any distance up to 0.80 m"):
        plan_stations(request)


def test_default_plan_is_the_optimised_plan_and_fast():
    x, y = WORLD.geometry("eye-in-hand")
    start = time.perf_counter()
    plan = default_plan(12, "eye-in-hand", x, y, WORLD.target, WORLD.intrinsics())
    elapsed = time.perf_counter() - start
    assert elapsed < 6.0  # 10x the 0.6 s measured on a 2-core machine with a load of 6 (0.3-0.6 s quiet)
    ring = default_plan(12, "eye-in-hand", x, y, WORLD.target, WORLD.intrinsics(), optimise=False)
    assert plan.predicted["bound_rotation_rad"] < 0.8 * ring.predicted["bound_rotation_rad"]
    assert plan.predicted["bound_translation_m"] < 0.9 * ring.predicted["bound_translation_m"]
    with pytest.raises(BadInputError, match="at least 3"):
        default_plan(2, "eye-in-hand", x, y, WORLD.target, WORLD.intrinsics())


# ------------------------------------------------------------------------------------------ files
def test_plan_files_round_trip_and_version_1_is_still_read(tmp_path):
    plan = make_plan(_ptu_request(5))
    path = save_plan(tmp_path / "p.yaml", plan)
    data = yaml.safe_load(path.read_text())
    assert data["schema_version"] == 2 and data["device"] == "pan-tilt"
    assert {"stations", "pairs", "made_for", "constraints", "predicted", "travel"} <= set(data)
    assert set(data["stations"][0]) == {"name", "gripper2base_m_rad", "joints_rad"}
    back = load_plan(path)
    np.testing.assert_allclose(back.gripper2base, plan.gripper2base, atol=1e-8)
    np.testing.assert_allclose(back.joints_rad, plan.joints_rad, atol=1e-8)
    np.testing.assert_allclose(back.cam2target, plan.cam2target, atol=1e-7)  # views from made_for
    assert back.pairs.tolist() == plan.pairs.tolist() and back.target() == WORLD.target
    # a version-1 file, as the first save_plan wrote it
    rows = pose_vector_from_transform(plan.gripper2base).round(9).tolist()
    (tmp_path / "v1.yaml").write_text(yaml.safe_dump({"schema_version": 1, "setup": "eye-to-hand",
                                                      "stations_gripper2base_m_rad": rows}))
    old = load_plan(tmp_path / "v1.yaml")
    assert old.setup == "eye-to-hand" and old.schema_version == 1 and old.device == "arm"
    np.testing.assert_allclose(old.gripper2base, plan.gripper2base, atol=1e-8)
    assert np.isnan(old.cam2target).all()


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d.update(schema_version=4), "plan schema 4 is newer than this hecal reads (3): upgrade hecal"),
    (lambda d: d.update(stations_to_visit=[]), "unknown key(s) stations_to_visit"),
    (lambda d: d["stations"][1].update(gripper2base_m_rad=[0.1, 0.2]),
     "station 1 gripper2base_m_rad must be a list of 6"),
    (lambda d: d.update(pairs=[[0, 9]]), "pairs must be a list of [i, j] station indices 0..4"),
    (lambda d: d.update(device="hexapod"), "device 'hexapod' is unknown"),
    (lambda d: d.update(stations=d["stations"][:2]), "2 station(s): a plan needs at least 3"),
])
def test_bad_plan_files_are_refused_with_the_key(tmp_path, edit, message):
    plan = make_plan(_arm_request(5), optimise=False)
    data = yaml.safe_load(save_plan(tmp_path / "p.yaml", plan, relative=False).read_text())  # an absolute file
    edit(data)
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(BadInputFileError) as raised:
        load_plan(tmp_path / "bad.yaml")
    assert message in str(raised.value) and str(tmp_path / "bad.yaml") in str(raised.value)


def test_check_reports_one_line_per_problem(tmp_path):
    plan = make_plan(_arm_request(6), optimise=False)
    assert check_plan(plan, WORLD).ok
    broken = Plan(plan.gripper2base.copy(), plan.cam2target, plan.setup, made_for=plan.made_for,
                  constraints=plan.constraints)
    broken.gripper2base[2, :3, 3] = [0.9, 0.6, 0.4]  # beyond the reach, and the camera looks elsewhere
    report = check_plan(broken, WORLD)
    assert any(p.startswith("station 2: the flange would be") and "beyond the reach" in p for p in report.problems)
    assert any(p.startswith("station 2: the whole target is not in the image") for p in report.problems)
    assert all(p.startswith("station 2") or p.startswith("motions") for p in report.problems)
    # motions that cannot determine X: every station turned about one axis
    g0 = plan.gripper2base[0]
    spin = np.stack([g0 @ transform_from_pose_vector([0, 0, 0, 0, 0, a]) for a in (0.0, 0.3, 0.6, 0.9)])
    degenerate = check_plan(Plan(spin, np.full((4, 4, 4), np.nan), "eye-in-hand"), WORLD)
    assert any(p.startswith("motions: ") for p in degenerate.problems)
    missing = tmp_path / "missing.yaml"
    assert check_plan(missing, WORLD).problems == [f"schema: {missing}: plan not found"]


def test_exports_parse_back(tmp_path):
    plan = make_plan(_arm_request(7))
    text = export_plan(plan, "csv")
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["x_m", "y_m", "z_m", "rx_rad", "ry_rad", "rz_rad"] and len(rows) == 8
    np.testing.assert_allclose(read_csv_export(text), plan.gripper2base, atol=1e-8)
    np.testing.assert_allclose(np.array(rows[1:], float), pose_vector_from_transform(plan.gripper2base), atol=1e-8)
    # JSON: the plan file's contents; load_plan reads it back
    data = json.loads(export_plan(plan, "json"))
    assert data["schema_version"] == 2 and len(data["stations"]) == 7
    (tmp_path / "p.json").write_text(json.dumps(data))
    back = load_plan(tmp_path / "p.json")
    np.testing.assert_allclose(back.gripper2base, plan.gripper2base, atol=1e-8)
    assert back.predicted["bound_rotation_rad"] == pytest.approx(plan.predicted["bound_rotation_rad"])


def test_urscript_is_well_formed_and_visits_every_station():
    plan = make_plan(_arm_request(6), optimise=False)
    script = export_plan(plan, "urscript", speed_m_s=0.2, accel_m_s2=0.4, pause_s=1.5)
    statements = [line.strip() for line in script.splitlines() if line.strip() and not line.strip().startswith("#")]
    assert statements[0] == "def hecal_plan():" and statements[-2:] == ["end", "hecal_plan()"]
    number = r"-?\d+(\.\d+)?"
    grammar = [
        rf"movel\(pose_trans\(p\[{number}(, {number}){{5}}\], get_tcp_offset\(\)\), a={number}, v={number}\)",
        r'textmsg\("[^"]*"\)',
        rf"sleep\({number}\)",
    ]
    body = statements[1:-2]
    for line in body:
        assert any(re.fullmatch(g, line) for g in grammar), line
    moves = [line for line in body if line.startswith("movel")]
    assert len(moves) == 6
    for move, row in zip(moves, pose_vector_from_transform(plan.gripper2base)):
        values = [float(v) for v in re.search(r"p\[(.*?)\]", move).group(1).split(",")]
        np.testing.assert_allclose(values, row, atol=1e-6)
        assert move.endswith("a=0.4, v=0.2)")
    assert body.count("sleep(1.5)") == 6
    with pytest.raises(BadInputError, match="speed 0.5 is above the cap 0.25"):
        export_plan(plan, "urscript", speed_m_s=0.5)
    with pytest.raises(BadInputError, match="export format 'xml' is unknown"):
        export_plan(plan, "xml")


# ------------------------------------------------------------------------------------------ the CLI
def test_cli_plan_check_show_export(tmp_path):
    runner = CliRunner()
    out = runner.invoke(app, ["plan", "-n", "6", "--trials", "10", "-o", str(tmp_path / "p.yaml")], env=ENV)
    assert out.exit_code == 0, out.output
    assert "wrote 6 stations (eye-in-hand, arm)" in out.output
    assert re.search(r"predicted accuracy of cam2gripper .*: \d\.\d{3} mrad, \d\.\d{3} mm", out.output)
    assert "Monte Carlo (10 noisy solves" in out.output and "travel:" in out.output
    checked = runner.invoke(app, ["plan", "check", str(tmp_path / "p.yaml")], env=ENV)
    assert checked.exit_code == 0 and ": OK (6 stations" in checked.output, checked.output
    shown = runner.invoke(app, ["plan", "show", str(tmp_path / "p.yaml"), "--png", str(tmp_path / "p.png")], env=ENV)
    assert shown.exit_code == 0, shown.output
    png = (tmp_path / "p.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert "s05" in shown.output
    # the plan is relative to the target: a robot program needs an anchor, a session on the cell
    assert yaml.safe_load((tmp_path / "p.yaml").read_text())["schema_version"] == 3
    session = run_handeye(tmp_path / "session", stations=6, dry_run=True).session_dir
    exported = runner.invoke(app, ["plan", "export", str(tmp_path / "p.yaml"), "--format", "csv",
                                   "--session", str(session)], env=ENV)
    assert exported.exit_code == 0 and exported.output.splitlines()[0] == "x_m,y_m,z_m,rx_rad,ry_rad,rz_rad"
    assert len(exported.output.splitlines()) == 7
    # anchored on the session's cell (the default world), the stations are where the world puts them
    rows = np.array([[float(v) for v in line.split(",")] for line in exported.output.splitlines()[1:]])
    placed = anchored_to_world(load_plan(tmp_path / "p.yaml"), WORLD)
    rot, trans = transform_distance(transform_from_pose_vector(rows), placed.gripper2base)
    assert np.all(rot < 5e-3) and np.all(trans < 3e-3)  # the session's solved X, not the plan's guess
    script = runner.invoke(app, ["plan", "export", str(tmp_path / "p.yaml"), "-f", "urscript", "-o",
                                 str(tmp_path / "p.script"), "--session", str(session)], env=ENV)
    assert script.exit_code == 0 and (tmp_path / "p.script").read_text().count("movel(") == 6
    # a plan file the arm cannot reach: one line per problem, exit 2
    save_plan(tmp_path / "p.yaml", placed, relative=False)
    data = yaml.safe_load((tmp_path / "p.yaml").read_text())
    data["stations"][3]["gripper2base_m_rad"][:3] = [1.2, 0.0, 0.3]
    (tmp_path / "far.yaml").write_text(yaml.safe_dump(data))
    far = runner.invoke(app, ["plan", "check", str(tmp_path / "far.yaml")], env=ENV)
    assert far.exit_code == 2
    lines = far.output.strip().splitlines()
    assert len(lines) >= 2 and lines[-1].endswith("problem(s)")
    assert all(line.startswith("station 3: ") for line in lines[:-1])
    assert "beyond the reach of 0.850 m" in far.output


def test_cli_export_anchors_a_relative_plan_on_its_estimate_or_on_the_cell(tmp_path):
    runner = CliRunner()
    path = tmp_path / "p.yaml"
    assert runner.invoke(app, ["plan", "-n", "6", "--trials", "0", "-o", str(path)], env=ENV).exit_code == 0
    plan = load_plan(path)
    assert plan.relative
    exported = runner.invoke(app, ["plan", "export", str(path), "-f", "csv"], env=ENV)
    assert exported.exit_code == 0, exported.output
    assert exported.stdout.splitlines()[0] == "x_m,y_m,z_m,rx_rad,ry_rad,rz_rad"
    assert "anchored where its estimate puts the target" in exported.stderr and "--session DIR" in exported.stderr
    flanges = read_csv_export(exported.stdout)
    np.testing.assert_allclose(flanges, anchored_on_estimate(plan).gripper2base, atol=1e-8)
    # the plan was made on the default world: its estimate puts the target where that world does
    np.testing.assert_allclose(flanges, anchored_to_world(plan, WORLD).gripper2base, atol=1e-6)
    # --cell: where that world puts the target, 40 mm nearer the base along its x; no note
    moved = tmp_path / "moved.yaml"
    target2base = WORLD.target2base.copy()
    target2base[0, 3] -= 0.04
    moved.write_text(yaml.safe_dump({"schema_version": 1, "eye_in_hand": {
        "cam2gripper": [float(v) for v in pose_vector_from_transform(WORLD.cam2gripper)],
        "target2base": [float(v) for v in pose_vector_from_transform(target2base)]}}))
    on_cell = runner.invoke(app, ["plan", "export", str(path), "-f", "csv", "--cell", str(moved)], env=ENV)
    assert on_cell.exit_code == 0, on_cell.output
    assert on_cell.stderr == ""
    np.testing.assert_allclose(read_csv_export(on_cell.stdout)[:, :3, 3] - flanges[:, :3, 3],
                               np.tile([-0.04, 0.0, 0.0], (6, 1)), atol=1e-8)


def test_cli_urscript_keeps_the_pendants_tcp_unless_tcp_is_given(tmp_path):
    path = tmp_path / "p.yaml"
    save_plan(path, make_plan(_arm_request(6), optimise=False), relative=False)
    runner = CliRunner()
    kept = runner.invoke(app, ["plan", "export", str(path), "-f", "urscript"], env=ENV)
    assert kept.exit_code == 0, kept.output
    assert "set_tcp" not in kept.stdout and "# TCP: the pendant's, kept" in kept.stdout
    assert kept.stdout.count("get_tcp_offset()") == 6
    given = runner.invoke(app, ["plan", "export", str(path), "-f", "urscript", "--tcp",
                                "0mm,0mm,150mm,0deg,0deg,90deg"], env=ENV)
    assert given.exit_code == 0, given.output
    statements = [line.strip() for line in given.stdout.splitlines() if line.strip().startswith("set_tcp")]
    assert statements == ["set_tcp(p[0.000000, 0.000000, 0.150000, 0.000000, 0.000000, 1.570796])"]
    # the flange goes to the same poses either way: only the TCP line differs
    moves = [line for line in kept.stdout.splitlines() if "movel" in line]
    assert moves == [line for line in given.stdout.splitlines() if "movel" in line]
    bad = runner.invoke(app, ["plan", "export", str(path), "-f", "urscript", "--tcp", "0,0,150"], env=ENV)
    assert bad.exit_code == 2 and "error: --tcp '0,0,150': give x,y,z,rx,ry,rz" in bad.output


def test_cli_pan_tilt_and_eye_to_hand(tmp_path):
    runner = CliRunner()
    out = runner.invoke(app, ["plan", "-n", "5", "--device", "pan-tilt", "--setup", "eye-to-hand", "--trials", "0",
                              "-o", str(tmp_path / "u.yaml")], env=ENV)
    assert out.exit_code == 0, out.output
    assert "two joints:" in out.output and "cam2base" in out.output
    assert runner.invoke(app, ["plan", "check", str(tmp_path / "u.yaml")], env=ENV).exit_code == 0
    refused = runner.invoke(app, ["plan", "export", str(tmp_path / "u.yaml"), "-f", "urscript"], env=ENV)
    assert refused.exit_code == 2 and "URScript is for a UR arm" in refused.output


@pytest.mark.parametrize(("args", "message"), [
    (["-n", "2"], "error: 2 stations: a plan needs at least 3"),
    (["-n", "100000"], "error: 100000 stations: a plan needs at least 3 and at most 200"),
    (["-n", "100000", "--robot", "sim://", "--camera", "sim://"], "error: 100000 stations: a plan needs at least 3 "
     "and at most 200"),
    (["--distance-m", "3.0", "--max-distance-m", "3.5", "--min-distance-m", "2.5"],
     "error: --distance-m 3 is out of reach"),
    (["--margin-px", "300"], "error: the target (240 x 180 mm) does not fit the 1280x800 image with a 300 px margin"),
    ([], "error: give -o PLAN.yaml"),
])
def test_cli_infeasible_requests_are_one_line(tmp_path, args, message):
    out = CliRunner().invoke(app, ["plan", *args, "--trials", "0"] + (["-o", str(tmp_path / "p.yaml")] if args else []),
                             env=ENV)
    assert out.exit_code == 2
    assert out.output.startswith(message), out.output
    assert len(out.output.strip().splitlines()) == 1
    assert not (tmp_path / "p.yaml").exists()


# ------------------------------------------------------------------------------------------ speed, progress, accuracy
def test_pair_rows_fold_far_pairs_below_their_minimum_with_the_right_jacobian():
    from hecal.geometry.motions import all_pairs
    from hecal.planning.optimiser import _pair_rows

    rng = np.random.default_rng(4)
    n, k, h = 7, 3, 1e-6
    pairs = all_pairs(n)
    near = rng.random(len(pairs)) < 0.3

    def margin(a, b):
        return np.sum((a - b) ** 2, axis=-1) - 0.5

    def rows(z):  # stations' "centres" are their parameters: (1 + k, n, 3) as the optimiser batches them
        p = z.reshape(n, k)
        steps = np.concatenate([np.zeros((1, k)), h * np.eye(k)])
        return _pair_rows(margin, p[None] + steps[:, None], pairs, near, h)

    z = rng.normal(size=n * k)
    values, jac = rows(z)
    p = z.reshape(n, k)
    exact = margin(p[pairs[:, 0]], p[pairs[:, 1]])
    own = int(near.sum())
    np.testing.assert_allclose(values[:own], exact[near])
    far = pairs[~near]
    for row, station in zip(values[own:], np.unique(far[:, 0])):  # one row per station, at most its minimum
        assert row <= exact[~near][far[:, 0] == station].min() + 1e-12
    numeric = np.stack([(rows(z + e)[0] - rows(z - e)[0]) / 2e-6 for e in 1e-6 * np.eye(n * k)], axis=1)
    np.testing.assert_allclose(jac, numeric, atol=1e-5)


def test_a_large_plan_keeps_every_constraint_where_the_optimiser_stopped_outside():
    # 30 eye-to-hand stations: SLSQP stops outside the constraints (the previous planner stepped back
    # towards the ring there, 0.191 mrad); the constraints are restored near where it stopped
    request = _arm_request(30, "eye-to-hand", min_distance_m=0.38)
    start = time.perf_counter()
    planned = plan_stations(request)
    elapsed = time.perf_counter() - start
    _assert_keeps_constraints(planned, request)
    assert elapsed < 30.0  # measured 1.4 s on a 2-core machine (the previous planner 4.1 s)
    assert np.sqrt(np.trace(planned.covariance[:3, :3])) < 0.8 * np.sqrt(np.trace(planned.start_covariance[:3, :3]))
    assert "stepped back" not in planned.optimiser["message"]
    assert sim.SimulatedArm(sim.get_cell(setup="eye-to-hand")).check_plan(planned.gripper2base) == []


def test_planning_reports_progress_lines(monkeypatch):
    from hecal.planning import optimiser

    lines = []
    monkeypatch.setattr(optimiser, "PROGRESS_INTERVAL_S", 0.0)  # every iteration and every trial
    plan = make_plan(_arm_request(6), monte_carlo_trials=3, on_progress=lines.append)
    assert re.fullmatch(r"planning 6 stations: start ring: bound \d\.\d{3} mrad, \d\.\d{3} mm", lines[0])
    assert lines[1] == "optimising the bound under the constraints (at most 100 iterations)"
    iterations = [line for line in lines if line.startswith("iteration ")]
    assert iterations and all(re.fullmatch(r"iteration \d+: bound \d\.\d{3} mrad, \d\.\d{3} mm", t) for t in iterations)
    done = next(line for line in lines if line.startswith("optimised in "))
    rot = plan.predicted["bound_rotation_rad"] * 1e3
    assert done.startswith(f"optimised in {plan.predicted['optimiser']['iterations']} iterations: bound {rot:.3f}")
    assert "ordering for short travel" in lines
    assert lines[-4:] == ["Monte Carlo: 3 noisy solves of the plan (ml)", "Monte Carlo: 0/3 solves",
                          "Monte Carlo: 1/3 solves", "Monte Carlo: 2/3 solves"]
    assert all("\n" not in line and len(line) < 100 for line in lines)
    # default_plan passes it on; the starting ring alone says so
    x, y = WORLD.geometry("eye-in-hand")
    ring = []
    default_plan(5, "eye-in-hand", x, y, WORLD.target, WORLD.intrinsics(), optimise=False, on_progress=ring.append)
    assert ring[0].startswith("planning 5 stations: start ring: bound ") and "ordering for short travel" in ring


def test_plan_for_accuracy_finds_the_fewest_stations_that_meet_both_targets():
    from hecal.planning.optimiser import bound_of, plan_for_accuracy

    request = replace(_arm_request(12, min_distance_m=0.38), arm_parameters=False)  # X's bound alone
    lines = []
    # between the 8- and 12-station bounds (0.279 / 0.231 mrad, 0.213 / 0.176 mm)
    planned = plan_for_accuracy(0.25e-3, 0.195e-3, request, on_progress=lines.append)
    n = len(planned.gripper2base)
    rot, trans = bound_of(planned.covariance)
    assert 8 < n < 12 and rot <= 0.25e-3 and trans <= 0.195e-3
    fewer = plan_stations(replace(_arm_request(n - 1, min_distance_m=0.38), arm_parameters=False))
    assert not (bound_of(fewer.covariance)[0] <= 0.25e-3 and bound_of(fewer.covariance)[1] <= 0.195e-3)
    tried = [int(m.group(1)) for m in map(re.compile(r"accuracy .*: trying (\d+) stations").fullmatch, lines) if m]
    assert tried[0] == 6 and len(tried) <= 4, tried  # the 1/sqrt(N) guess, then its neighbours
    assert lines[-1] == f"{n} stations is the fewest that meets 0.25 mrad, 0.195 mm"
    assert request.n_stations == 12  # the request is not changed
    # no count up to the cap meets it: what the cap reached, in one line
    with pytest.raises(BadInputError) as raised:
        plan_for_accuracy(0.1e-3, 0.1e-3, request, max_stations=8)
    message = str(raised.value)
    assert message.startswith("no plan of up to 8 stations meets 0.1 mrad, 0.1 mm: 8 stations reach 0.279")
    assert "\n" not in message
    for bad in (0.0, -1e-3, math.nan):
        with pytest.raises(BadInputError, match="accuracy .* must be a positive number"):
            plan_for_accuracy(bad, 1e-3, request)


@pytest.mark.parametrize(("text", "expected"), [
    ("0.5mrad,0.5mm", (0.5e-3, 0.5e-3)),
    ("0.3mrad,0.2mm", (0.3e-3, 0.2e-3)),
    (" 0.3 mrad , 0.2 mm ", (0.3e-3, 0.2e-3)),
    ("0.2mm,0.3mrad", (0.3e-3, 0.2e-3)),
    ("0.1deg,1e-4m", (math.radians(0.1), 1e-4)),
])
def test_accuracy_text_names_its_units(text, expected):
    from hecal.cli.plan import parse_accuracy

    assert parse_accuracy(text) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["0.5,0.5", "0.5mrad", "0.5mrad,0.5mm,1mm", "0.5mm,0.5mm", "0mrad,1mm",
                                  "-1mrad,1mm", "0.5 furlong,1mm", "", "mrad,mm"])
def test_bad_accuracy_text_is_one_line_with_the_form(text):
    from hecal.cli.plan import parse_accuracy

    with pytest.raises(BadInputError) as raised:
        parse_accuracy(text)
    assert "expected ROTATION,TRANSLATION with units, e.g. 0.5mrad,0.5mm" in str(raised.value)
    assert "\n" not in str(raised.value)


def test_cli_plan_prints_progress_and_plans_for_an_accuracy(tmp_path):
    runner = CliRunner()
    out = runner.invoke(app, ["plan", "--accuracy", "0.24mrad,0.2mm", "--trials", "5", "--min-distance", "0.38",
                              "-o", str(tmp_path / "a.yaml")], env=ENV)
    assert out.exit_code == 0, out.output
    lines = out.output.splitlines()
    assert lines[0] == "accuracy 0.24 mrad, 0.2 mm: trying 6 stations"
    assert lines[1].startswith("planning 6 stations: start ring: bound ")
    assert "ordering for short travel" in lines and "Monte Carlo: 5 noisy solves of the plan (ml)" in lines
    n = len(load_plan(tmp_path / "a.yaml"))
    assert f"{n} stations: the fewest whose predicted accuracy meets 0.24 mrad, 0.2 mm" in lines
    assert f"wrote {n} stations (eye-in-hand, arm)" in out.output
    data = yaml.safe_load((tmp_path / "a.yaml").read_text())
    assert data["predicted"]["bound_rotation_rad"] <= 0.24e-3 and data["predicted"]["bound_translation_m"] <= 0.2e-3
    # --stations prints the same lines as they come
    plain = runner.invoke(app, ["plan", "-n", "5", "--trials", "0", "-o", str(tmp_path / "p.yaml")], env=ENV)
    assert plain.exit_code == 0 and plain.output.startswith("planning 5 stations: start ring: bound ")


@pytest.mark.parametrize(("args", "message"), [
    (["--accuracy", "0.5,0.5"], "error: --accuracy '0.5,0.5': expected ROTATION,TRANSLATION with units"),
    (["--accuracy", "0.5mrad,0.5mm", "-n", "8"], "error: give --stations N or --accuracy ROTATION,TRANSLATION, not"),
    (["--accuracy", "0.01mrad,0.01mm"], "error: no plan of up to 40 stations meets 0.01 mrad, 0.01 mm: 40 stations"),
])
def test_cli_accuracy_errors_are_one_line(tmp_path, args, message):
    out = CliRunner().invoke(app, ["plan", *args, "--trials", "0", "-o", str(tmp_path / "p.yaml")], env=ENV)
    assert out.exit_code == 2
    error = [line for line in out.output.splitlines() if line.startswith("error: ")]
    assert len(error) == 1 and error[0].startswith(message), out.output
    assert not (tmp_path / "p.yaml").exists()
