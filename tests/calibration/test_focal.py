"""The focal length refined from the robot's motions (hecal.calibration.focal, hecal solve --refine-intrinsics)."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys

import numpy as np
import pytest

from hecal.calibration.focal import with_focal_factor
from hecal.fakes import cell as sim
from hecal.jobs.handeye import run_handeye
from hecal.vision.intrinsics import save_intrinsics


def test_a_focal_factor_scales_fx_and_fy_and_keeps_the_principal_point_and_distortion():
    camera = sim.get_cell(None, "eye-in-hand", 0).intrinsics
    longer = with_focal_factor(camera, 1.01)
    k, k0 = np.asarray(longer.camera_matrix), np.asarray(camera.camera_matrix)
    assert k[0, 0] == pytest.approx(1.01 * k0[0, 0]) and k[1, 1] == pytest.approx(1.01 * k0[1, 1])
    assert (k[0, 2], k[1, 2]) == (k0[0, 2], k0[1, 2])
    np.testing.assert_array_equal(longer.dist_coeffs, camera.dist_coeffs)


def test_a_focal_length_one_percent_long_is_told_and_refined_from_the_robots_motions(tmp_path):
    sim.reset_cells()
    camera = sim.get_cell(None, "eye-in-hand", 1).intrinsics
    save_intrinsics(tmp_path / "long.yaml", with_focal_factor(camera, 1.01))
    run = run_handeye(tmp_path / "s", robot="sim://?setup=eye-in-hand&seed=1", stations=12, dry_run=True, seed=1,
                      intrinsics=tmp_path / "long.yaml")
    sim.reset_cells()
    verdict, scale = run.result["verdict"], run.result["scale"]
    assert verdict["word"] != "PASS" and scale["off"] and 1.008 < scale["scale"] < 1.012, scale  # fx, fy 1 % long
    assert re.search(r"focal length is about 1\.[01] % too long", scale["line"]), scale["line"]
    assert run.result["error"]["translation_mm"] > 1.0  # the answer is millimetres off
    # the verdict offers the refinement, as a command that runs as printed
    offered = next(c for c in verdict["line"].split("next: ")[1].split(", ") if "--refine-intrinsics" in c)
    done = subprocess.run([sys.executable, "-m", "hecal", *shlex.split(offered)[1:]], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    refined = json.loads((tmp_path / "s-refined.json").read_text())
    entry = refined["intrinsics_refined"]
    # the given focal length is 1.01 times the true one: the refinement divides it back, within 4 sigma
    assert abs(entry["factor"] - 1 / 1.01) < 4 * entry["std"] + 2e-4 and entry["std"] < 1e-3
    assert entry["held_out_reprojection_px"]["refined"] < entry["held_out_reprojection_px"]["recorded"]
    assert refined["error"]["translation_mm"] < 0.2 and not refined["scale"]["off"]
    assert f"focal length refined from the robot's motions: x{entry['factor']:.5f}" in done.stdout
    # the answer went to that file alone: the next command names it, not the folder's older result
    assert refined["verdict"]["line"].endswith(f"next: hecal forms {tmp_path / 's-refined.json'}")
    assert json.loads((tmp_path / "s" / "result.json").read_text())["method"] == run.result["method"]  # kept


def test_refine_intrinsics_needs_a_session_folder(tmp_path):
    from typer.testing import CliRunner

    from hecal.calibration.posefiles import write_pose_csv
    from hecal.cli import app
    from hecal.fakes.synthetic import random_stations

    s = random_stations(8, "eye-in-hand", rng=1)
    path = tmp_path / "poses.csv"
    write_pose_csv(path, s.gripper2base, s.target2cam)
    out = CliRunner().invoke(app, ["solve", str(path), "--refine-intrinsics"])
    assert out.exit_code == 2 and "--refine-intrinsics needs a session folder" in out.output


def test_an_eye_to_hand_session_is_refused_before_anything_is_solved():
    from hecal.calibration.focal import refine_focal
    from hecal.errors import BadInputError

    camera = sim.get_cell(None, "eye-to-hand", 0).intrinsics
    with pytest.raises(BadInputError, match="refines the focal length of an eye-in-hand session only"):
        refine_focal(np.tile(np.eye(4), (8, 1, 1)), [], camera, "eye-to-hand", np.eye(4), np.eye(4))


def test_a_tcp_turned_half_a_turn_is_told_from_noisy_poses():
    from hecal.cell.ur_kinematics import ARM_MODELS
    from hecal.geometry.se3 import make_transform, matrix_from_rotvec
    from hecal.jobs.handeye import tcp_in_poses

    rng = np.random.default_rng(5)
    joints = [rng.uniform(-1.5, 1.5, 6) for _ in range(10)]
    tcp = make_transform(matrix_from_rotvec([0.0, 0.0, np.pi]), [0.0, 0.0, 0.1])
    poses = []
    for q in joints:
        noise = make_transform(matrix_from_rotvec(rng.normal(scale=2e-4, size=3)), rng.normal(scale=5e-5, size=3))
        poses.append(ARM_MODELS["ur5e"].flange(q) @ tcp @ noise)
    found = tcp_in_poses(np.stack(poses), joints)
    assert found is not None and found["arm_model"] == "ur5e"
    np.testing.assert_allclose(found["translation_mm"], [0, 0, 100], atol=0.5)
    assert abs(abs(found["rotation_deg"][2]) - 180) < 0.1


def test_a_focal_test_explains_only_a_large_fall_at_another_focal_length():
    from hecal.calibration.focal import FocalTest

    assert FocalTest(0.990, (4e-3, 1e-5), (1e-4, 1e-4)).explains
    assert not FocalTest(0.990, (4e-3, 1e-5), (2e-3, 1e-5)).explains  # a fall, but not to a third
    assert not FocalTest(0.9995, (4e-3, 1e-5), (1e-4, 1e-5)).explains  # the given focal length, within 0.2 %
    line = FocalTest(0.990, (4e-3, 1e-5), (1e-4, 1e-4)).line()
    assert "x0.9900" in line and "about 1.0 % too long" in line and "--intrinsics" in line
