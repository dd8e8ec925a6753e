"""Users' files at the command line (issue 13): non-UTF-8 and oversized inputs, targets too large to
allocate, outputs that would replace an input or an existing file, export of a plan the check refuses,
hand-edited plans, piped tables, and each command taking what its siblings take."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_cli import assert_one_line_error, cli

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
        assert_one_line_error(cli(*command), 2, says=[str(spec), "check"])


def test_a_large_preview_is_refused_before_it_is_drawn(tmp_path):
    spec = tmp_path / "big.yaml"
    spec.write_text("type: chessboard\ncolumns: 150\nrows: 151\nsquare_size_m: 0.03\n", encoding="utf-8")
    assert_one_line_error(cli("target", "show", spec, "-o", tmp_path / "p.png", "--pixels-per-mm", "2"), 2,
                          says="too large: use fewer pixels per mm")
    assert not (tmp_path / "p.png").exists()


def test_solve_refuses_an_endless_or_huge_input_early(tmp_path):
    assert_one_line_error(cli("solve", "/dev/zero"), 2, says=["/dev/zero", NOT_TEXT])
    huge = tmp_path / "huge.csv"
    with open(huge, "wb") as f:
        f.truncate(200 * 2**20)
    assert_one_line_error(cli("solve", huge), 2, says=[str(huge), "is larger than 64 MiB"])
