"""The hecal command line: solve and analyze on every format, real data, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from _data import DATA
from typer.testing import CliRunner

import hecal
from hecal.calibration.pipeline import CalibrationResult
from hecal.calibration.posefiles import load_pose_pairs, write_opencv_yaml, write_pose_csv
from hecal.cli import app, main, run_analyze, run_solve
from hecal.errors import DegenerateMotionError
from hecal.fakes.synthetic import random_stations
from hecal.geometry.se3 import (
    invert,
    make_transform,
    matrix_from_rotvec,
    pose_vector_from_transform,
    transform_distance,
)

MOVEIT = DATA / "moveit-eye-to-hand" / "pose_samples.json"
#: The MoveIt unit test's answer (SOURCE.md): cam2base.
MOVEIT_CAM2BASE = np.array([
    [0.305190, 0.765867, -0.565956, 0.659],
    [0.952260, -0.240573, 0.187953, -0.249],
    [0.007793, -0.596299, -0.802725, 0.830],
    [0.0, 0.0, 0.0, 1.0],
])
SETUPS = ("eye-in-hand", "eye-to-hand")
FORMATS = ("csv", "json", "opencv-yaml", "pose-yaml")
#: No colour codes whatever the environment of the test run says.
PLAIN_ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=PLAIN_ENV)


def assert_one_line_error(result, code=2, says=()):
    """Exactly one non-empty line, ``error: ...``, no traceback, the expected exit code."""
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == code, result.output
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ")
    assert "Traceback" not in result.output
    assert result.stdout == ""
    for text in ([says] if isinstance(says, str) else says):
        assert text in lines[0]
    return lines[0]


def assert_recovers(transform, truth, tol=1e-9):
    rotation, translation = transform_distance(np.asarray(transform), truth)
    assert rotation < tol and translation < tol, (rotation, translation)


# ------------------------------------------------------------------------------ writing files


def write_json(path, g, c, names=None):
    if names is None:
        data = [[a.tolist(), b.tolist()] for a, b in zip(g, c, strict=True)]
    else:
        data = [{"station": n, "gripper2base": a.tolist(), "target2cam": b.tolist()}
                for n, a, b in zip(names, g, c, strict=True)]
    Path(path).write_text(json.dumps(data))
    return path


def write_pose_dir(directory, g, c, names):
    directory.mkdir()
    for name, a, b in zip(names, g, c, strict=True):
        data = {"gripper2base": pose_vector_from_transform(a).tolist(),
                "target2cam": pose_vector_from_transform(b).tolist()}
        (directory / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return directory


def write_poses(tmp_path, fmt, g, c, names=None):
    """Write stations in format ``fmt``; return the path."""
    names = names or [f"st{i + 1}" for i in range(len(g))]
    if fmt == "csv":
        return write_pose_csv(tmp_path / "poses.csv", g, c, names)
    if fmt == "json":
        return write_json(tmp_path / "poses.json", g, c, names)
    if fmt == "opencv-yaml":
        return write_opencv_yaml(tmp_path / "poses.yaml", g, c, names)
    return write_pose_dir(tmp_path / "poses", g, c, names)


@pytest.fixture(params=SETUPS)
def setup(request):
    return request.param


def stations(setup="eye-in-hand", n=9, seed=21):
    return random_stations(n, setup=setup, rng=seed)


def degenerate_stations(n=6):
    """Eye-in-hand stations whose flange only turns about one fixed line (the base z axis)."""
    truth = stations().truth
    target2base = make_transform(matrix_from_rotvec([0, 0, 0.3]), [0.5, 0.1, 0.0])
    angles = np.linspace(0.0, 1.5, n)
    g = make_transform(matrix_from_rotvec(np.outer(angles, [0, 0, 1])), np.tile([0.3, 0.1, 0.4], (n, 1)))
    c = invert(truth) @ invert(g) @ target2base
    return g, c


# ------------------------------------------------------------------------------------ solve


@pytest.mark.parametrize("fmt", FORMATS)
def test_solve_recovers_truth_from_every_format(tmp_path, fmt, setup):
    st = stations(setup)
    path = write_poses(tmp_path, fmt, st.gripper2base, st.target2cam)
    result = cli("solve", path, "--setup", setup, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)  # exactly one JSON object on stdout
    assert data["frames"] == ("cam2gripper" if setup == "eye-in-hand" else "cam2base")
    assert data["setup"] == setup and data["method"] == "ml"
    assert_recovers(data["transform"], st.truth)
    assert data["stations_used"] == [f"st{i + 1}" for i in range(9)]
    assert data["stations_rejected"] == {}
    assert data["analysis"]["verdict"] == "unique"
    np.testing.assert_allclose(data["translation_m"], st.truth[:3, 3], atol=1e-9)
    assert [r["station"] for r in data["residuals"]] == data["stations_used"]


def test_solve_explicit_format(tmp_path):
    st = stations()
    path = write_pose_csv(tmp_path / "poses.txt", st.gripper2base, st.target2cam)
    result = cli("solve", path, "--format", "csv", "--json")
    assert result.exit_code == 0, result.output
    assert_recovers(json.loads(result.stdout)["transform"], st.truth)


@pytest.mark.parametrize("method", hecal.METHODS)
def test_solve_every_method(tmp_path, method):
    st = stations("eye-to-hand")
    path = write_pose_csv(tmp_path / "poses.csv", st.gripper2base, st.target2cam)
    result = cli("solve", path, "--setup", "eye-to-hand", "--method", method, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["method"] == method
    assert_recovers(data["transform"], st.truth)


def test_run_solve_is_the_plain_function(tmp_path, setup):
    st = stations(setup)
    path = write_pose_csv(tmp_path / "poses.csv", st.gripper2base, st.target2cam)
    result = run_solve(path, setup=setup, method="tsai")
    assert isinstance(result, CalibrationResult)
    assert_recovers(result.transform, st.truth)
    # PosePairs are accepted as they are.
    again = run_solve(load_pose_pairs(path), setup=setup)
    assert_recovers(again.transform, st.truth)


def test_solve_text_output(tmp_path):
    st = stations("eye-to-hand")
    path = write_poses(tmp_path, "csv", st.gripper2base, st.target2cam)
    result = cli("solve", path, "--setup", "eye-to-hand")
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert out.startswith("cam2base: the camera pose in the robot base frame")
    assert "transform (4x4" in out
    t_mm = st.truth[:3, 3] * 1e3
    assert "translation (mm): (" + ", ".join(f"{v:.2f}" for v in t_mm) + ")" in out
    assert "quaternion (x, y, z, w):" in out and "rotation vector (deg):" in out
    for i in range(9):
        assert f"st{i + 1} " in out
    assert "rotation (mrad)" in out and "translation (mm)" in out
    assert "verdict: unique: motions st" in out
    assert "hint:" not in out and "warning:" not in out
    assert result.stderr == ""


def test_solve_writes_json_and_yaml_files(tmp_path):
    st = stations()
    path = write_pose_csv(tmp_path / "poses.csv", st.gripper2base, st.target2cam)
    shown = cli("solve", path, "--json", "-o", tmp_path / "result.json")
    assert shown.exit_code == 0, shown.output
    printed = json.loads(shown.stdout)
    assert json.loads((tmp_path / "result.json").read_text()) == printed
    text = cli("solve", path, "--output", tmp_path / "result.yaml")
    assert text.exit_code == 0, text.output
    assert f"result written to {tmp_path / 'result.yaml'}" in text.stdout
    stored = yaml.safe_load((tmp_path / "result.yaml").read_text())
    assert stored["frames"] == "cam2gripper"
    np.testing.assert_allclose(stored["transform"], printed["transform"], atol=1e-12)


def test_solve_cannot_write_output(tmp_path):
    st = stations()
    path = write_pose_csv(tmp_path / "poses.csv", st.gripper2base, st.target2cam)
    result = cli("solve", path, "-o", tmp_path / "no" / "such" / "dir.json")
    assert_one_line_error(result, 2, "cannot write it")


def test_outlier_rejected_unless_kept(tmp_path):
    st = stations(n=12, seed=7)
    g = st.gripper2base.copy()
    g[4, :3, 3] += [0.03, 0.0, 0.0]  # station st5 read before the arm settled
    path = write_poses(tmp_path, "csv", g, st.target2cam)
    data = json.loads(cli("solve", path, "--json").stdout)
    assert list(data["stations_rejected"]) == ["st5"]
    assert "st5" not in data["stations_used"]
    assert_recovers(data["transform"], st.truth, tol=1e-6)
    kept = json.loads(cli("solve", path, "--json", "--keep-outliers").stdout)
    assert kept["stations_rejected"] == {} and "st5" in kept["stations_used"]
    assert transform_distance(np.array(kept["transform"]), st.truth)[1] > 1e-4
    text = cli("solve", path).stdout
    assert "rejected stations:" in text and "st5: station st5 breaks the screw invariants" in text
    assert "warning: stations st5 break the screw invariants" in text


def test_moveit_real_data_eye_to_hand():
    result = cli("solve", MOVEIT, "--setup", "eye-to-hand", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["frames"] == "cam2base"
    rotation, translation = transform_distance(np.array(data["transform"]), MOVEIT_CAM2BASE)
    assert translation < 0.011 and rotation < 0.02
    assert len(data["stations_used"]) == 50
    assert result.stderr == ""  # no hint: eye-to-hand is the right setup


def test_wrong_setup_is_refused_naming_the_setup_and_force_keeps_it_in_the_warnings():
    line = assert_one_line_error(cli("solve", MOVEIT, "--setup", "eye-in-hand"), 2,
                                 ("do not fit together as eye-in-hand", "did you mean --setup eye-to-hand?",
                                  "pass --force to solve anyway"))
    assert "cam2target" in line  # or one side inverted: the same fit
    assert_one_line_error(cli("solve", MOVEIT, "--setup", "eye-in-hand", "--json"), 2)
    forced = cli("solve", MOVEIT, "--setup", "eye-in-hand", "--json", "--force")
    assert forced.exit_code == 0, forced.output
    warnings = json.loads(forced.stdout)["warnings"]  # the diagnosis is in the JSON, not only on stderr
    assert any("did you mean --setup eye-to-hand?" in w for w in warnings)
    text = cli("solve", MOVEIT, "--setup", "eye-in-hand", "--force")
    assert text.exit_code == 0 and "warning: these poses do not fit together" in text.stdout


def test_inverted_or_zero_target_poses_are_refused_naming_the_fix(tmp_path):
    pairs = load_pose_pairs(MOVEIT)
    inverted = write_pose_csv(tmp_path / "inverted.csv", pairs.gripper2base, invert(pairs.target2cam))
    assert_one_line_error(cli("solve", inverted, "--setup", "eye-to-hand"), 2,
                          ("one side is inverted: cam2target given as target2cam", "--force"))
    zero = pairs.target2cam.copy()
    zero[:, :3, 3] = 0.0
    no_position = write_pose_csv(tmp_path / "zero.csv", pairs.gripper2base, zero)
    assert_one_line_error(cli("solve", no_position, "--setup", "eye-to-hand", "--json"), 2,
                          "every target2cam translation is zero")
    forced = json.loads(cli("solve", no_position, "--setup", "eye-to-hand", "--json", "--force").stdout)
    assert any("every target2cam translation is zero" in w for w in forced["warnings"])


def test_degenerate_motions_that_break_the_invariants_are_a_mismatch_not_a_verdict(tmp_path):
    # screws about one line (degenerate), with the camera side 1000 times too short
    n = 8
    rotations = matrix_from_rotvec(np.outer(np.linspace(0.0, 1.5, n), [0, 0, 1]))
    g = make_transform(rotations, np.column_stack([np.full(n, 0.3), np.full(n, 0.1), np.linspace(0.2, 0.6, n)]))
    c = invert(stations().truth) @ invert(g) @ make_transform(matrix_from_rotvec([0, 0, 0.3]), [0.5, 0.1, 0.0])
    assert_one_line_error(cli("solve", write_pose_csv(tmp_path / "screws.csv", g, c)), 3, "undetermined")
    c[:, :3, 3] *= 1e-3
    path = write_pose_csv(tmp_path / "short.csv", g, c)
    assert_one_line_error(cli("solve", path), 2, ("motions break Chen's invariants",
                                                  "target2cam translations look 1000 times too short"))
    assert_one_line_error(cli("solve", path, "--force"), 3, "undetermined")


def test_solve_degenerate_is_exit_3(tmp_path):
    g, c = degenerate_stations()
    path = write_pose_csv(tmp_path / "one_axis.csv", g, c)
    line = assert_one_line_error(cli("solve", path), DegenerateMotionError.exit_code)
    assert "undetermined" in line and "one axis line" in line
    assert_one_line_error(cli("solve", path, "--json"), 3)


# ---------------------------------------------------------------------------------- analyze


def test_analyze_unique(tmp_path, setup):
    st = stations(setup)
    path = write_poses(tmp_path, "json", st.gripper2base, st.target2cam)
    result = cli("analyze", path, "--setup", setup)
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert out.startswith("verdict: unique")
    assert "36 motions analysed (screw 36)" in out
    assert "axis separation:" in out and " deg (motions st" in out
    assert "outlier stations: none" in out
    data = json.loads(cli("analyze", path, "--setup", setup, "--json").stdout)
    assert data["verdict"] == "unique" and data["setup"] == setup
    assert data["motion_kinds"] == {"screw": 36}
    assert [len(pair) for pair in data["determining_pair"]] == [2, 2]  # two motions, each a station pair
    assert all(name.startswith("st") for pair in data["determining_pair"] for name in pair)
    assert run_analyze(path, setup=setup).determined


def test_analyze_degenerate_prints_and_exits_3(tmp_path):
    g, c = degenerate_stations()
    path = write_pose_csv(tmp_path / "one_axis.csv", g, c)
    result = cli("analyze", path)
    assert result.exit_code == 3
    assert result.stdout.startswith("verdict: undetermined")
    assert "add stations rotated about gripper x or y" in result.stdout
    data = cli("analyze", path, "--json")
    assert data.exit_code == 3
    assert json.loads(data.stdout)["verdict"] == "undetermined"
    analysis = run_analyze(path)
    assert not analysis.determined and analysis.verdict == "undetermined"


def test_analyze_parallel_axes_is_translation_free(tmp_path):
    truth = stations().truth
    target2base = make_transform(matrix_from_rotvec([0, 0, 0.3]), [0.5, 0.1, 0.0])
    angles = np.linspace(0.0, 1.5, 6)
    # Turns about parallel vertical lines at different places: R_X fixed, t_X free along z.
    lines = np.c_[np.linspace(0.0, 0.2, 6), np.zeros(6), np.full(6, 0.4)]
    g = make_transform(matrix_from_rotvec(np.outer(angles, [0, 0, 1])), lines)
    path = write_pose_csv(tmp_path / "parallel.csv", g, invert(truth) @ invert(g) @ target2base)
    result = cli("analyze", path)
    assert result.exit_code == 3
    assert result.stdout.startswith("verdict: translation-free")
    assert "free direction of the translation (gripper frame): (0.000, 0.000, " in result.stdout
    data = json.loads(cli("analyze", path, "--json").stdout)
    assert abs(abs(data["free_direction"][2]) - 1.0) < 1e-6


def test_analyze_names_outliers(tmp_path):
    st = stations(n=12, seed=7)
    g = st.gripper2base.copy()
    g[4, :3, 3] += [0.03, 0.0, 0.0]
    path = write_poses(tmp_path, "csv", g, st.target2cam)
    out = cli("analyze", path).stdout
    assert "outlier stations:" in out and "st5: station st5 breaks" in out
    data = json.loads(cli("analyze", path, "--json").stdout)
    assert list(data["outliers"]) == ["st5"]


# ------------------------------------------------------------------------------- bad input


def _bad_columns(tmp_path):
    st = stations()
    path = write_pose_csv(tmp_path / "cols.csv", st.gripper2base, st.target2cam)
    path.write_text(path.read_text().replace("target2cam_rz_rad", "target2cam_rz"))
    return path, ("cols.csv, line 1", "unknown columns target2cam_rz",
                  "missing columns target2cam_rz_rad")


def _nan_cell(tmp_path):
    st = stations()
    path = write_pose_csv(tmp_path / "nan.csv", st.gripper2base, st.target2cam)
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[5] = "nan"
    lines[3] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return path, ("nan.csv, line 4, column gripper2base_ry_rad", "not a finite number")


def _not_orthonormal(tmp_path):
    st = stations()
    g = st.gripper2base.tolist()
    g[2][0][1] += 0.2
    path = write_json(tmp_path / "skewed.json", np.array(g), st.target2cam)
    return path, ("skewed.json, entry 2", "gripper2base of station 2", "not orthonormal")


def _millimetres_json(tmp_path):
    st = stations()
    g, c = st.gripper2base.copy(), st.target2cam.copy()
    g[:, :3, 3] *= 1000
    c[:, :3, 3] *= 1000
    return write_json(tmp_path / "mm.json", g, c), ("millimetres", "--units mm")


def _millimetres_csv(tmp_path):
    st = stations()
    g, c = st.gripper2base.copy(), st.target2cam.copy()
    g[:, :3, 3] *= 1000
    c[:, :3, 3] *= 1000
    return write_pose_csv(tmp_path / "mm.csv", g, c), ("mm.csv", "millimetres", "_mm")


def _two_stations(tmp_path):
    st = stations(n=2)
    return write_pose_csv(tmp_path / "two.csv", st.gripper2base, st.target2cam), (
        "2 station(s) given", "at least 3")


def _empty(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    return tmp_path / "empty.csv", ("empty.csv is empty",)


def _missing(tmp_path):
    return tmp_path / "missing.json", ("missing.json: no such file or directory",)


def _garbage_json(tmp_path):
    (tmp_path / "garbage.json").write_text('[{"gripper2base": [[1, 0, 0, 0], oops')
    return tmp_path / "garbage.json", ("garbage.json, line 1: not valid JSON",)


def _empty_dir(tmp_path):
    (tmp_path / "nothing").mkdir()
    return tmp_path / "nothing", ("no .yaml or .yml files",)


BAD_INPUTS = [_bad_columns, _nan_cell, _not_orthonormal, _millimetres_json, _millimetres_csv,
              _two_stations, _empty, _missing, _garbage_json, _empty_dir]


@pytest.mark.parametrize("command", ["solve", "analyze"])
@pytest.mark.parametrize("make", BAD_INPUTS, ids=lambda f: f.__name__.strip("_"))
def test_bad_input_is_one_line(tmp_path, make, command):
    path, says = make(tmp_path)
    assert_one_line_error(cli(command, path), 2, says)
    assert_one_line_error(cli(command, path, "--json"), 2, says)


def test_units_mm_fixes_a_millimetre_file(tmp_path):
    path, _ = _millimetres_json(tmp_path)
    result = cli("solve", path, "--units", "mm", "--json")
    assert result.exit_code == 0, result.output
    assert_recovers(json.loads(result.stdout)["transform"], stations().truth)


def test_usage_errors_are_not_tracebacks(tmp_path):
    st = stations()
    path = write_pose_csv(tmp_path / "poses.csv", st.gripper2base, st.target2cam)
    for args in (["--method", "magic"], ["--units", "km"], ["--setup", "eye-on-hand"]):
        result = cli("solve", path, *args)
        assert result.exit_code == 2
        assert "Traceback" not in result.output and args[1] in result.output


# --------------------------------------------------------------------- main, python -m hecal


def test_version():
    result = cli("version")
    assert result.exit_code == 0
    assert result.stdout.startswith(f"hecal {hecal.__version__} (python ")


def test_main_exits_with_the_error_code(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["solve", str(tmp_path / "missing.csv")])
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.strip().splitlines() == [
        f"error: {tmp_path / 'missing.csv'}: no such file or directory: check the path"
    ]


def _run(*args):
    env = {k: v for k, v in os.environ.items() if k not in PLAIN_ENV}
    return subprocess.run([sys.executable, "-m", "hecal", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=120)


def test_python_m_hecal_solves(tmp_path):
    st = stations("eye-to-hand")
    path = write_opencv_yaml(tmp_path / "poses.yml", st.gripper2base, st.target2cam)
    done = _run("solve", path, "--setup", "eye-to-hand", "--json")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert_recovers(json.loads(done.stdout)["transform"], st.truth)


def test_python_m_hecal_errors_are_one_line(tmp_path):
    done = _run("solve", tmp_path / "missing.csv")
    assert done.returncode == 2
    assert done.stdout == ""
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in done.stderr
    g, c = degenerate_stations()
    degenerate = _run("solve", write_pose_csv(tmp_path / "one_axis.csv", g, c))
    assert degenerate.returncode == 3
    lines = [line for line in degenerate.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: undetermined")
    version = _run("version")
    assert version.returncode == 0 and version.stdout.startswith("hecal ")


def _terminal(columns: int, *args) -> str:
    """What ``hecal ARGS`` shows in a terminal ``columns`` wide, without its colour codes."""
    import re

    env = {**PLAIN_ENV, "COLUMNS": str(columns), "TTY_COMPATIBLE": "1", "NO_COLOR": "1"}
    out = CliRunner().invoke(app, [str(a) for a in args], env=env)
    assert out.exit_code == 0, out.output
    return re.sub(r"\x1b\[[0-9;]*m", "", out.stdout)


@pytest.mark.parametrize("command", ["solve", "verify"])
def test_a_40_column_terminal_cuts_no_number_or_header(tmp_path, command):
    import re

    poses = tmp_path / "poses.csv"
    assert cli("simulate", "-o", poses).exit_code == 0
    narrow, wide = _terminal(40, command, poses), _terminal(200, command, poses)
    assert "…" not in narrow
    numbers = re.compile(r"-?\d+\.\d+")
    assert set(numbers.findall(wide)) <= set(numbers.findall(narrow))
    for header in ("rotation (mrad)", "translation (mm)") + (("predicted (mrad)",) if command == "verify" else ()):
        assert header in narrow
    if command == "solve":  # the matrix rows stay rows, each number whole
        data = json.loads(cli("solve", poses, "--json").stdout)
        for row in data["transform"]:
            assert re.search(r"\s+".join(re.escape(f"{v:.6f}") for v in row), narrow)

