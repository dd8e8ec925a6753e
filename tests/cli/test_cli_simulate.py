"""``hecal simulate``: a station file whose truth ``hecal solve`` recovers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hecal.calibration.posefiles import load_pose_pairs
from hecal.cli import app, run_simulate, run_solve
from hecal.geometry.se3 import transform_distance, transform_from_pose_vector

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}


def truth_from_comment(path, frames):
    for line in path.read_text().splitlines():
        if line.startswith(f"# truth {frames} "):
            return transform_from_pose_vector([float(v) for v in line.split(": ")[1].split(",")])
    raise AssertionError(f"no truth line for {frames} in {path}")


@pytest.mark.parametrize("setup,frames", [("eye-in-hand", "cam2gripper"), ("eye-to-hand", "cam2base")])
@pytest.mark.parametrize("layout", ["random", "ring"])
def test_noise_free_simulation_is_solved_exactly(tmp_path, setup, frames, layout):
    path = tmp_path / "st.csv"
    sim = run_simulate(path, stations=9, setup=setup, seed=3, layout=layout, noise_scale=0.0)
    truth = truth_from_comment(path, frames)
    assert np.allclose(truth, sim.truth, atol=1e-8)
    result = run_solve(path, setup=setup, method="tsai")
    rot, trans = transform_distance(result.transform, sim.truth)
    assert rot < 1e-9 and trans < 1e-9


def test_cli_simulate_then_solve_within_the_noise(tmp_path):
    path = tmp_path / "stations.csv"
    out = CliRunner().invoke(app, ["simulate", "-o", str(path), "--stations", "15", "--seed", "7"], env=ENV)
    assert out.exit_code == 0, out.output
    assert "true cam2gripper" in out.output and "hecal solve" in out.output
    assert len(load_pose_pairs(path)) == 15
    solved = CliRunner().invoke(app, ["solve", str(path), "--json"], env=ENV)
    assert solved.exit_code == 0, solved.output
    data = json.loads(solved.stdout)
    rot, trans = transform_distance(np.array(data["transform"]), truth_from_comment(path, "cam2gripper"))
    # Tsai & Lenz noise, 15 random stations: the ML error is a few mrad and well under 1 mm
    assert rot < 5e-3 and trans < 1e-3
    assert data["stations_rejected"] == {}


def test_same_seed_same_file(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    run_simulate(a, seed=5)
    run_simulate(b, seed=5)
    assert a.read_text() == b.read_text()


@pytest.mark.parametrize("args,says", [(["--stations", "2"], "at least 3"), (["--noise-scale", "-1"], ">= 0"),
                                       (["--stations", "100000000"], "at most 10000"),
                                       (["-n", "10001"], "at most 10000")])
def test_bad_arguments_are_one_line_errors(tmp_path, args, says):
    out = CliRunner().invoke(app, ["simulate", "-o", str(tmp_path / "x.csv"), *args], env=ENV)
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert out.exit_code == 2
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0]
    assert not (tmp_path / "x.csv").exists()


def test_a_large_station_set_says_so_before_it_is_made(tmp_path):
    out = CliRunner().invoke(app, ["simulate", "-o", str(tmp_path / "x.csv"), "-n", "1000"], env=ENV)
    assert out.exit_code == 0, out.output
    first, second = out.stdout.splitlines()[:2]
    assert first.startswith("simulating 1000 stations into") and second.startswith("wrote 1000 stations")
    small = CliRunner().invoke(app, ["simulate", "-o", str(tmp_path / "y.csv"), "-n", "999"], env=ENV)
    assert small.stdout.startswith("wrote 999 stations")


def test_sigma_option_is_used_and_checked(tmp_path):
    path = tmp_path / "st.csv"
    run_simulate(path, stations=10, seed=2)
    out = CliRunner().invoke(app, ["solve", str(path), "--json", "--sigma", "1.5,0.127,1.5,0.0762"], env=ENV)
    assert out.exit_code == 0, out.output
    noise = json.loads(out.stdout)["noise"]
    assert noise["estimated"] is False
    assert noise["robot_rotation_rad"] == pytest.approx(1.5e-3)
    assert noise["camera_translation_m"] == pytest.approx(0.0762e-3)
    bad = CliRunner().invoke(app, ["solve", str(path), "--sigma", "1.5,nope"], env=ENV)
    lines = [line for line in bad.output.splitlines() if line.strip()]
    assert bad.exit_code == 2 and len(lines) == 1 and "give four RMS values" in lines[0]


@pytest.mark.parametrize("sigma,says", [("1e6,1e6,1e6,1e6", "a robot rotation RMS of 1e+06 mrad is no arm's"),
                                        ("1.5,0.13,1.5,51", "a camera translation RMS of 51 mm"),
                                        ("1.5,-0.1,1.5,0.08", "a robot translation RMS of -0.1 mm"),
                                        ("0.2rad,0.13mm,1.5mrad,0.08mm", "a robot rotation RMS of 200 mrad")])
@pytest.mark.parametrize("command", ["solve", "verify"])
def test_an_absurd_sigma_is_refused_with_its_units_not_solved_into_a_motion_verdict(tmp_path, sigma, says, command):
    path = tmp_path / "st.csv"
    run_simulate(path, stations=12, seed=2)
    out = CliRunner().invoke(app, [command, str(path), "--sigma", sigma], env=ENV)
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert out.exit_code == 2 and len(lines) == 1, out.output
    assert lines[0].startswith(f"error: --sigma {sigma}: {says}") and "100 mrad (rotation) or 50 mm" in lines[0]
    assert "rotate about one axis" not in out.output


def test_a_sigma_at_the_limits_is_taken():
    from hecal.cli.solve import parse_sigma

    noise = parse_sigma("100,50,0,50")
    assert (noise.robot_rotation_rad, noise.robot_translation_m, noise.camera_rotation_rad) == (0.1, 0.05, 0.0)
