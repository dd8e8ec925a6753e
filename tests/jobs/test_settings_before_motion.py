"""Every setting a run needs is checked before the first motion, and a resume takes what its session
recorded: the solver (a command line's -m wins over the recorded one), a cell file's values, the
station count, the camera's first frame against the intrinsics' image size, and a plan or a simulated
cell of the other setup. Each refusal is one line, and nothing moves or is recorded before it."""

from __future__ import annotations

import importlib.resources
import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from hecal.cli import app
from hecal.fakes import cell as sim
from hecal.vision.intrinsics import CameraIntrinsics, save_intrinsics

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None, "COLUMNS": "200"}
PLANS = importlib.resources.files("hecal.plans")
ARM = "sim://?setup=eye-in-hand&seed=0"

pytestmark = pytest.mark.usefixtures("fresh_cells")  # tests/conftest.py: every test on new simulated cells


def hecal(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=ENV)


def one_error_line(run, code: int = 2) -> str:
    lines = [line for line in run.output.splitlines() if line.strip()]
    assert run.exit_code == code and len(lines) == 1 and lines[0].startswith("error: "), run.output[-2000:]
    return lines[0]


def stopped_session(folder: Path) -> Path:
    """A 6-station dry-run stopped by a protective stop at station 3: stations 0 to 2 recorded."""
    run = hecal("handeye", "--dry-run", "--robot", f"{ARM}&fault=protective-stop@3", "-n", "6", "-o", folder)
    assert run.exit_code != 0 and "protective stop at station 3" in run.output, run.output[-2000:]
    sim.reset_cells()  # the operator cleared the stop
    return folder


def record(folder: Path, **changes) -> None:
    """Change what ``folder``'s session.yaml recorded."""
    path = folder / "session.yaml"
    meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    path.write_text(yaml.safe_dump({**meta, **changes}, sort_keys=False), encoding="utf-8")


def test_a_recorded_method_hecal_does_not_know_is_refused_before_the_resume_moves_and_m_wins(tmp_path):
    out = stopped_session(tmp_path / "s")
    record(out, method="bogus")
    before = (out / "stations.jsonl").read_bytes()
    line = one_error_line(hecal("handeye", "--resume", "-o", out))
    assert f"{out / 'session.yaml'}: the recorded method 'bogus' is unknown" in line and "-m METHOD" in line
    assert (out / "stations.jsonl").read_bytes() == before  # nothing moved
    resumed = hecal("handeye", "--resume", "-o", out, "--robot", ARM, "-m", "tsai")
    assert resumed.exit_code == 0, resumed.output[-2000:]
    assert json.loads((out / "result.json").read_text())["method"].startswith("tsai")
    # hecal solve reads the recorded method the same way, and -m given on the command line wins over it
    line = one_error_line(hecal("solve", out, "-o", tmp_path / "a.json"))
    assert "the recorded method 'bogus' is unknown" in line and "-m METHOD" in line
    record(out, method="tsai")
    for method in ("ml", "chen"):
        solved = hecal("solve", out, "-m", method, "-o", tmp_path / f"{method}.json")
        assert solved.exit_code == 0, solved.output[-2000:]
        assert json.loads((tmp_path / f"{method}.json").read_text())["method"].startswith(method)
    assert hecal("solve", out, "-o", tmp_path / "recorded.json").exit_code == 0
    assert json.loads((tmp_path / "recorded.json").read_text())["method"].startswith("tsai")


def test_a_plan_takes_its_setup_unless_the_cell_has_the_other_one(tmp_path):
    eye_to_hand = PLANS / "eye-to-hand-12.yaml"
    line = one_error_line(hecal("handeye", "--dry-run", "--setup", "eye-in-hand", "--plan", eye_to_hand,
                                "-o", tmp_path / "a"))
    assert "the plan is for an eye-to-hand cell but the cell is eye-in-hand" in line and line.endswith("nothing moved")
    eye_in_hand = PLANS / "eye-in-hand-12.yaml"
    line = one_error_line(hecal("handeye", "--dry-run", "--setup", "eye-to-hand", "--plan", eye_in_hand,
                                "-o", tmp_path / "b"))
    assert "the plan is for an eye-in-hand cell but the cell is eye-to-hand" in line
    # a simulated cell named with the other setup than the plan's: refused naming both, before it moves
    line = one_error_line(hecal("handeye", "--dry-run", "--robot", ARM, "--plan", eye_to_hand, "-o", tmp_path / "c"))
    assert f"the simulated robot {ARM} is an eye-in-hand cell but the run is eye-to-hand (from the plan)" in line
    assert line.endswith("nothing moved")
    line = one_error_line(hecal("handeye", "--dry-run", "--setup", "eye-to-hand", "--camera", "sim://?setup=eye-in-hand",
                                "-o", tmp_path / "d"))
    assert "the simulated camera sim://?setup=eye-in-hand is an eye-in-hand cell but the run is eye-to-hand" in line
    assert not any((tmp_path / name).exists() for name in "abcd")
    # without --setup the plan's setup is the run's: the simulated cell opens eye-to-hand and sees the board
    run = hecal("handeye", "--dry-run", "--plan", eye_to_hand, "-o", tmp_path / "e")
    assert run.exit_code == 0, run.output[-2000:]
    result = json.loads((tmp_path / "e" / "result.json").read_text())
    assert result["frames"] == "cam2base" and len(result["stations_used"]) == 12


@pytest.mark.parametrize(("text", "says"), [
    ("method: bogus\n", "method 'bogus' is unknown: use one of ml, tsai"),
    ('stations: "twelve"\n', "stations must be a whole number of stations from 3 to 200"),
    ("stations: 100000\n", "stations must be a whole number of stations from 3 to 200"),
    ("setup: eye-on-hand\n", "setup must be one of eye-in-hand, eye-to-hand"),
])
def test_a_cell_files_bad_setting_is_one_line_before_anything_is_planned(tmp_path, text, says):
    cell = tmp_path / "cell.yaml"
    cell.write_text(text, encoding="utf-8")
    line = one_error_line(hecal("handeye", "--dry-run", "--cell", cell, "-o", tmp_path / "s"))
    assert line.startswith(f"error: {cell}: {says}"), line
    assert not (tmp_path / "s").exists()


def test_a_station_count_no_plan_has_is_one_line_before_anything_is_planned(tmp_path):
    line = one_error_line(hecal("handeye", "--dry-run", "-n", "100000", "-o", tmp_path / "s"))
    assert line.startswith("error: 100000 stations: a plan needs at least 3 and at most 200"), line
    assert not (tmp_path / "s").exists()


def test_intrinsics_for_another_image_size_are_refused_on_the_first_frame_before_anything_moves(tmp_path):
    intrinsics = tmp_path / "cam-1080p.yaml"  # the simulated camera delivers 1280x800 frames
    save_intrinsics(intrinsics, CameraIntrinsics([[1400, 0, 960], [0, 1400, 540], [0, 0, 1]], [0] * 5, (1920, 1080)))
    line = one_error_line(hecal("handeye", "--dry-run", "--intrinsics", intrinsics, "-o", tmp_path / "s"))
    assert "image is 1280x800 px but the intrinsics are for 1920x1080" in line and line.endswith("nothing moved")
    assert not (tmp_path / "s").exists()


def test_a_resume_refuses_what_its_session_recorded_and_uses_the_method(tmp_path):
    out = stopped_session(tmp_path / "s")
    before = (out / "stations.jsonl").read_bytes()
    for given, says in ((("-n", "9"), "--stations is recorded in the session"),
                        (("--seed", "3"), "--seed is recorded in the session"),
                        (("--accuracy", "0.5mrad,0.5mm"), "--accuracy is recorded in the session"),
                        (("--setup", "eye-to-hand"), f"the session in {out} was recorded eye-in-hand: its setup is "
                                                     "recorded")):
        line = one_error_line(hecal("handeye", "--resume", "-o", out, *given))
        assert says in line and "-o NEW_DIR" in line, line
    # a session holds one camera model: other intrinsics are refused, the recorded ones again are no change
    recorded = sim.get_cell(None, "eye-in-hand", 0).intrinsics
    longer = CameraIntrinsics(recorded.camera_matrix * [[1.01], [1.01], [1.0]], recorded.dist_coeffs,
                              recorded.image_size)
    save_intrinsics(tmp_path / "longer.yaml", longer)
    line = one_error_line(hecal("handeye", "--resume", "-o", out, "--intrinsics", tmp_path / "longer.yaml"))
    assert f"the session in {out} was recorded with other intrinsics than --intrinsics gives" in line, line
    assert "resume without --intrinsics" in line and "-o NEW_DIR" in line
    assert (out / "stations.jsonl").read_bytes() == before  # nothing moved
    save_intrinsics(tmp_path / "same.yaml", recorded)
    resumed = hecal("handeye", "--resume", "-o", out, "--robot", ARM, "--setup", "eye-in-hand", "-m", "chen",
                    "--intrinsics", tmp_path / "same.yaml")
    assert resumed.exit_code == 0, resumed.output[-2000:]  # the recorded setup again is no change
    assert json.loads((out / "result.json").read_text())["method"].startswith("chen")
