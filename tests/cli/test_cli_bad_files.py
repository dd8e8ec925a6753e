"""Users' files at the command line (issue 13): non-UTF-8 and oversized inputs, targets too large to
allocate, outputs that would replace an input or an existing file, export of a plan the check refuses,
hand-edited plans, piped tables, and each command taking what its siblings take."""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_cli import PLAIN_ENV, assert_one_line_error, cli
from typer.testing import CliRunner

import hecal.plans
from hecal.cli import app

PLANS = Path(hecal.plans.__file__).parent


def _absolute_plan(folder: Path) -> Path:
    """The shipped eye-in-hand plan anchored where the default world puts the board, written as
    flange poses (schema 2): what ``plan export`` writes without an anchor."""
    from hecal.cell.world import load_world
    from hecal.planning.plans import anchored_to_world, load_plan, save_plan

    path = folder / "absolute-12.yaml"
    if not path.exists():
        save_plan(path, anchored_to_world(load_plan(PLANS / "eye-in-hand-12.yaml"), load_world()), relative=False)
    return path
SPEC = "type: charuco\ncolumns: 5\nrows: 7\nsquare_size_m: 0.03\nmarker_size_m: 0.022\n"
ROBOT_CSV = (
    "image,gripper2base_x_m,gripper2base_y_m,gripper2base_z_m,gripper2base_rx_rad,gripper2base_ry_rad,"
    "gripper2base_rz_rad\na.png,0,0,0,0,0,0\nb.png,0,0,0.1,0,0,0\nc.png,0,0.1,0,0,0,0\n"
)
NOT_TEXT = "is not a UTF-8 text file (binary, or UTF-16)"


def utf16_file(path: Path, text: str = SPEC, bom: bool = False) -> Path:
    path.write_bytes(text.encode("utf-16" if bom else "utf-16-le"))
    return path


# ------------------------------------------------------------------------------ row 1: one reader


@pytest.mark.parametrize("bom", [True, False])
def test_utf16_target_cell_and_world_files_give_one_line(tmp_path, bom):
    bad = utf16_file(tmp_path / "bad.yaml", bom=bom)
    (tmp_path / "imgs").mkdir()
    robot = tmp_path / "robot.csv"
    robot.write_text(ROBOT_CSV, encoding="utf-8")
    plan = tmp_path / "plan.yaml"
    commands = [
        ("target", "show", bad),
        ("target", "print", bad, "-o", tmp_path / "t.pdf"),
        ("solve", "--images", tmp_path / "imgs", "--poses", robot, "--target", bad),
        ("handeye", "--dry-run", "--target", bad, "-o", tmp_path / "s1"),
        ("handeye", "--dry-run", "--cell", bad, "-o", tmp_path / "s2"),
        ("plan", "--cell", bad, "-o", plan),
        ("plan", "check", "--cell", bad, plan),
        ("solve", bad, "--format", "csv"),
    ]
    for command in commands:
        line = assert_one_line_error(cli(*command), 2, says=[str(bad), NOT_TEXT])
        assert "saved as UTF-8" in line
    assert not plan.exists() and not (tmp_path / "t.pdf").exists()


# ------------------------------------------------------------------------------ rows 2 and 3: sizes


@pytest.mark.parametrize("body", [
    "type: chessboard\ncolumns: 10000\nrows: 10000\nsquare_size_m: 0.01\n",
    "type: circles\ncolumns: 10000\nrows: 10000\nsquare_size_m: 0.01\ncircle_diameter_m: 0.005\n",
    "type: chessboard\ncolumns: 150\nrows: 150\nsquare_size_m: 0.05\n",  # few enough squares, 7.5 m wide
])
def test_a_huge_target_is_refused_from_its_spec(tmp_path, body):
    spec = tmp_path / "huge.yaml"
    spec.write_text(body, encoding="utf-8")
    for command in (("target", "show", spec), ("target", "print", spec, "-o", tmp_path / "t.pdf"),
                    ("target", "show", spec, "-o", tmp_path / "p.png")):
        assert_one_line_error(cli(*command), 2, says=[str(spec), "more than"])
    assert_one_line_error(cli("target", "new", "chessboard", "--columns", "10000", "-o", tmp_path / "n.yaml"), 2,
                          says="target columns = 10000 is more than 200")
    assert not (tmp_path / "n.yaml").exists()


def test_a_large_preview_is_refused_before_it_is_drawn(tmp_path):
    spec = tmp_path / "big.yaml"
    spec.write_text("type: chessboard\ncolumns: 150\nrows: 151\nsquare_size_m: 0.03\n", encoding="utf-8")
    assert_one_line_error(cli("target", "show", spec, "-o", tmp_path / "p.png", "--pixels-per-mm", "2"), 2,
                          says="too large: use fewer pixels per mm")
    assert not (tmp_path / "p.png").exists()


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))  # an unbounded reader fails, not the machine


def test_solve_refuses_an_endless_or_huge_input_early(tmp_path):
    run = subprocess.run([sys.executable, "-m", "hecal", "solve", "/dev/zero"], capture_output=True, text=True,
                         timeout=300, preexec_fn=_limit_memory, env={**os.environ, "NO_COLOR": "1"})
    assert run.returncode == 2, run.stderr
    assert run.stdout == "" and run.stderr.strip() == f"error: /dev/zero {NOT_TEXT}: give a pose file, saved as UTF-8"
    huge = tmp_path / "huge.csv"
    with open(huge, "wb") as f:
        f.truncate(200 * 2**20)
    assert_one_line_error(cli("solve", huge), 2, says=[str(huge), "is larger than 64 MiB"])


# ------------------------------------------------------------------------------ row 4: outputs


def test_solve_never_writes_over_its_input(tmp_path):
    poses = tmp_path / "X.csv"
    assert cli("simulate", "-o", poses).exit_code == 0
    recorded = poses.read_bytes()
    for args in (("-o", poses), ("-o", poses, "--force"), ("-o", tmp_path / "." / "X.csv", "--force")):
        assert_one_line_error(cli("solve", poses, *args), 2, says="is an input of this command")
    assert poses.read_bytes() == recorded
    # every command that writes, against an existing file and each of its inputs: test_cli_outputs.py


# ------------------------------------------------------------------------------ row 6: export is checked


def _edited_plan(tmp_path, edit) -> Path:
    data = yaml.safe_load(_absolute_plan(tmp_path).read_text(encoding="utf-8"))
    for k, station in enumerate(data["stations"]):
        edit(k, station["gripper2base_m_rad"])
    path = tmp_path / "edited.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _far(k, pose):
    if k == 3:
        pose[:3] = [10000.0, 0.0, 0.3]


def _mm(k, pose):
    pose[:3] = [v * 1e3 for v in pose[:3]]


def _below_floor(k, pose):
    if k == 5:
        pose[2] = -0.5


def _identical(k, pose):
    pose[:] = [0.4, 0.1, 0.3, 3.1, 0.0, 0.0]


@pytest.mark.parametrize("edit", [_far, _mm, _below_floor, _identical])
@pytest.mark.parametrize("fmt", ["urscript", "csv", "json"])
def test_export_refuses_what_the_plan_check_refuses(tmp_path, edit, fmt):
    plan = _edited_plan(tmp_path, edit)
    assert cli("plan", "check", plan).exit_code == 2
    out = tmp_path / "out.txt"
    line = assert_one_line_error(cli("plan", "export", plan, "-f", fmt, "-o", out), 2,
                                 says=[str(plan), "the plan check refuses it", f"hecal plan check {plan}"])
    assert not out.exists(), line
    assert_one_line_error(cli("plan", "export", plan, "-f", fmt), 2)  # nothing on stdout either


def test_export_of_a_plan_that_passes_the_check(tmp_path):
    out = cli("plan", "export", _absolute_plan(tmp_path), "-f", "urscript")
    assert out.exit_code == 0 and out.output.count("movel(") == 12


# ------------------------------------------------------------------------------ row 12: edited plans


def _nudge(k, pose):
    if k == 2:
        pose[0] += 0.05


def test_plan_show_of_an_edited_plan_recomputes_the_prediction_and_says_it_is_stale(tmp_path):
    plan = _edited_plan(tmp_path, _nudge)
    out = cli("plan", "show", plan, "--png", tmp_path / "p.png")
    assert out.exit_code == 0, out.output
    stored = yaml.safe_load(plan.read_text(encoding="utf-8"))["predicted"]
    assert f"stale: {plan} was edited after it was planned" in out.output
    assert f"{stored['bound_rotation_rad'] * 1e3:.3f} mrad, {stored['bound_translation_m'] * 1e3:.3f} mm, verdict" \
        in out.output
    shown = [line for line in out.output.splitlines() if line.startswith("predicted accuracy")]
    assert len(shown) == 1 and "0.149 mrad" in shown[0] and "starting ring" not in shown[0]
    assert "Monte Carlo (" not in out.output and "travel:" not in out.output  # for other stations: not shown


def test_plan_show_of_an_unedited_plan_is_not_stale(tmp_path):
    out = cli("plan", "show", PLANS / "eye-in-hand-12.yaml", "--png", tmp_path / "p.png")
    assert out.exit_code == 0, out.output
    assert "stale" not in out.output
    assert "0.148 mrad, 0.089 mm (starting ring: 0.288 mrad" in out.output and "Monte Carlo (100" in out.output


def test_a_plan_edited_into_one_that_cannot_determine_x_is_stale(tmp_path):
    plan = _edited_plan(tmp_path, lambda k, pose: pose.__setitem__(slice(3, 6), [3.1, 0.0, 0.0]))
    out = cli("plan", "show", plan, "--png", tmp_path / "p.png")
    assert out.exit_code == 0, out.output
    assert "stale:" in out.output and "motion analysis: unique" not in out.output


# ------------------------------------------------------------------------------ row 13: piped tables


@pytest.mark.parametrize("columns", [None, "60"])
def test_piped_tables_keep_every_number_whole(tmp_path, columns):
    out = CliRunner().invoke(app, ["plan", "show", str(PLANS / "pan-tilt-eye-in-hand-8.yaml"), "--png",
                                   str(tmp_path / "p.png")], env={**PLAIN_ENV, "COLUMNS": columns})
    assert out.exit_code == 0, out.output
    assert "…" not in out.output
    data = yaml.safe_load((PLANS / "pan-tilt-eye-in-hand-8.yaml").read_text(encoding="utf-8"))
    pan, tilt = data["stations"][0]["joints_rad"]
    assert f"{math.degrees(pan):.1f}, {math.degrees(tilt):.1f}" in out.output
    assert "view angle (deg)" in out.output


# ------------------------------------------------------------------------------ row 14: siblings


@pytest.fixture(scope="module")
def solved_session(tmp_path_factory):
    from hecal.jobs.handeye import run_handeye

    return run_handeye(tmp_path_factory.mktemp("session") / "s", stations=6, dry_run=True).session_dir


def test_analyze_takes_a_session_folder_like_solve_and_verify(solved_session, tmp_path):
    out = cli("analyze", solved_session, "--json")
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data["verdict"] == "unique" and data["source"] == str(solved_session) and len(data["stations"]) == 6
    assert data["setup"] == "eye-in-hand"
    text = cli("analyze", solved_session, "--setup", "eye-to-hand")  # the folder knows its own setup
    assert text.exit_code == 0 and f"6 stations from {solved_session} (eye-in-hand)" in text.output


def test_forms_reads_the_file_solve_o_wrote(solved_session, tmp_path):
    from_folder = cli("forms", solved_session, "-f", "ros2")
    assert from_folder.exit_code == 0, from_folder.output
    for name in ("result.json", "result.yaml"):
        written = tmp_path / name
        assert cli("solve", solved_session, "-o", written).exit_code == 0
        from_file = cli("forms", written, "-f", "ros2")
        assert from_file.exit_code == 0, from_file.output
        assert from_file.output == from_folder.output
    poses = tmp_path / "poses.csv"
    assert cli("simulate", "-o", poses).exit_code == 0
    assert cli("solve", poses, "-o", tmp_path / "pose-result.json").exit_code == 0
    assert "static_transform_publisher" in cli("forms", tmp_path / "pose-result.json").output
    assert_one_line_error(cli("forms", poses), 2, says="give a solved session folder, or the result file that "
                                                       "hecal solve -o wrote")
    assert_one_line_error(cli("forms", tmp_path / "nothing"), 2, says="no such session folder or result file")


def test_devices_has_a_uvc_row_when_none_is_found(monkeypatch):
    import glob

    real_glob = glob.glob
    monkeypatch.setattr(glob, "glob", lambda pattern, **kw: [] if pattern.startswith("/dev/video")
                        else real_glob(pattern, **kw))
    out = cli("devices", "--json")
    assert out.exit_code == 0, out.output
    (uvc,) = [row for row in json.loads(out.stdout)["devices"] if row["kind"] == "uvc"]
    assert uvc["state"] == "none found" and "plug in a USB camera" in uvc["detail"]


def test_intrinsics_without_an_image_size_names_a_field_the_user_can_add(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC, encoding="utf-8")
    robot = tmp_path / "robot.csv"
    robot.write_text(ROBOT_CSV, encoding="utf-8")
    (tmp_path / "imgs").mkdir()
    intrinsics = tmp_path / "cam.yaml"
    body = "camera_matrix: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\ndist_coeffs: [0, 0, 0, 0, 0]\n"
    intrinsics.write_text(body, encoding="utf-8")
    command = ("solve", "--images", tmp_path / "imgs", "--poses", robot, "--target", spec, "--intrinsics", intrinsics)
    line = assert_one_line_error(cli(*command), 2, says=[str(intrinsics), "add image_width and image_height"])
    assert "pass native_size" not in line
    intrinsics.write_text(body + "image_width: 640\nimage_height: 480\n", encoding="utf-8")  # as the message says
    after = cli(*command)
    assert "image size" not in after.output and str(intrinsics) not in after.output


def test_solve_of_a_session_never_writes_over_what_it_recorded(solved_session):
    for name in ("session.yaml", "stations.jsonl"):
        recorded = (solved_session / name).read_bytes()
        assert_one_line_error(cli("solve", solved_session, "-o", solved_session / name, "--force"), 2,
                              says=f"is inside {solved_session}, a folder this command reads")
        assert (solved_session / name).read_bytes() == recorded


def test_a_session_file_saved_as_utf16_is_one_line_for_every_command_that_takes_a_folder(solved_session, tmp_path):
    import shutil

    copy = Path(shutil.copytree(solved_session, tmp_path / "copy"))
    text = (copy / "session.yaml").read_text(encoding="utf-8")
    utf16_file(copy / "session.yaml", text)  # an editor's "save as Unicode", without a BOM
    for command in ("solve", "verify", "analyze", "report"):
        assert_one_line_error(cli(command, copy), 2, says=[str(copy / "session.yaml"), NOT_TEXT])


# ------------------------------------------------------------------------------ a session's setup edited


def _flipped_session(solved_session, folder: Path) -> Path:
    """A copy of the eye-in-hand dry-run whose session.yaml now says eye-to-hand, without its result."""
    import shutil

    copy = folder / "flipped"
    shutil.copytree(solved_session, copy)
    meta = yaml.safe_load((copy / "session.yaml").read_text(encoding="utf-8"))
    assert meta["setup"] == "eye-in-hand"
    meta["setup"] = "eye-to-hand"
    (copy / "session.yaml").write_text(yaml.safe_dump(meta), encoding="utf-8")
    for name in ("result.json", "result.yaml"):
        (copy / name).unlink()
    return copy


def test_a_session_whose_setup_no_longer_fits_its_data_is_refused_as_a_pose_file_is(solved_session, tmp_path):
    copy = _flipped_session(solved_session, tmp_path)
    fix = f"did you mean setup: eye-in-hand in {copy / 'session.yaml'}?"
    assert_one_line_error(cli("solve", copy), 2, says=["do not fit together as eye-to-hand", fix,
                                                       f"hecal solve {copy} --force"])
    assert not (copy / "result.json").exists()
    assert_one_line_error(cli("solve", copy, "-o", tmp_path / "r.json"), 2, says=fix)
    assert not (tmp_path / "r.json").exists()


def test_a_session_without_its_session_yaml_is_named_so_on_resume_solve_and_verify(solved_session, tmp_path):
    import shutil

    copy = tmp_path / "headless"
    shutil.copytree(solved_session, copy)
    (copy / "session.yaml").unlink()
    says = [f"session.yaml is missing in {copy}", "put it back from a copy"]
    for command in (("handeye", "--resume", "-o", copy), ("solve", copy), ("solve", copy, "-o", tmp_path / "r.json"),
                    ("verify", copy)):
        line = assert_one_line_error(cli(*command), 2, says=says)
        assert "--robot" not in line and "gripper2base" not in line
    assert sorted(p.name for p in copy.iterdir()) == sorted(p.name for p in solved_session.iterdir()
                                                            if p.name != "session.yaml")
