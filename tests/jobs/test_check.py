"""``hecal check`` on a dry-run's session folder: nothing moved passes, a bumped camera or board fails
naming it, every check is a line of checks.jsonl and the report plots them, and bad inputs are one
line each. One session serves every test (copied where a test adds checks)."""

import json
import shutil

import numpy as np
import pytest
from test_cli import assert_one_line_error, cli

from hecal.acquisition.checks import CHECKS_FILE, read_checks
from hecal.acquisition.session import Session
from hecal.jobs.check import run_check
from hecal.jobs.handeye import run_handeye
from hecal.outputs.report import build_report

pytestmark = pytest.mark.usefixtures("fresh_cells")


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A dry-run session folder, solved (8 stations)."""
    from hecal.fakes.cell import reset_cells

    reset_cells()
    folder = tmp_path_factory.mktemp("check") / "session"
    run_handeye(folder, dry_run=True, stations=8)
    return folder


@pytest.fixture
def session(calibrated, tmp_path):
    """A copy of the calibrated session folder, for a test that adds checks to it."""
    copy = tmp_path / "session"
    shutil.copytree(calibrated, copy)
    return copy


def test_nothing_moved_passes_and_each_check_is_a_line_of_checks_jsonl(session):
    run = run_check(session, dry_run=True)
    assert run.entry["verdict"] == "PASS" and run.entry["moved"] is None
    assert run.entry["p_value"] >= run.entry["alpha"] and len(run.entry["stations"]) == 4
    assert run.entry["line"].startswith("PASS: 4 stations revisited")
    with Session.open(run.folder, readonly=True) as check:  # the check's own frames and records are kept
        assert len(check.ok_records()) == 4 and check.metadata["kind"] == "check"
    again = run_check(session, dry_run=True, stations=3)
    checks, problems = read_checks(session)
    assert problems == [] and [c["verdict"] for c in checks] == ["PASS", "PASS"]
    assert [len(c["stations"]) for c in checks] == [4, 3]
    assert checks[1]["line"] == again.entry["line"] and checks[0]["robot"].endswith("run=1")
    assert checks[1]["robot"].endswith("run=2")  # each check of a dry-run draws its own noise


def test_a_camera_bump_fails_naming_the_camera_and_its_size(session, tmp_path):
    answer = tmp_path / "answer.json"
    result = cli("check", session, "--dry-run", "--robot", "sim://?bump=camera:1mm,2mrad", "-o", answer)
    assert result.exit_code == 1, result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith("FAIL: 4 stations revisited") and "the camera moved on the flange (X changed)" in last
    entry = json.loads((session / CHECKS_FILE).read_text().splitlines()[-1])
    assert entry["moved"] == "camera" and "bump=camera" in entry["robot"]
    fit = entry["fits"]["camera"]
    assert fit["translation_mm"] == pytest.approx(1.0, abs=0.15) and fit["rotation_mrad"] == pytest.approx(2.0, abs=0.3)
    assert entry["rms_translation_mm"] > 3 * max(entry["allowed_translation_mm"])
    assert json.loads(answer.read_text()) == entry  # -o holds the same answer
    line = assert_one_line_error(cli("check", session, "--dry-run", "-o", answer), 2)
    assert "exists" in line and "--force" in line
    line = assert_one_line_error(cli("check", session, "--dry-run", "-o", session / "answer.json", "--force"), 2)
    assert "a folder this command reads" in line
    assert len((session / CHECKS_FILE).read_text().splitlines()) == 1  # the refused ones added nothing


def test_a_board_bump_fails_naming_the_board_and_the_report_plots_the_checks(session):
    run_check(session, dry_run=True)
    run = run_check(session, robot="sim://?bump=target:1mm")
    assert run.entry["verdict"] == "FAIL" and run.entry["moved"] == "board"
    assert "the board moved in the base (the far side changed) by" in run.entry["line"]
    assert run.entry["fits"]["board"]["translation_mm"] == pytest.approx(1.0, abs=0.15)
    report = build_report(session)
    assert report.png_paths["checks"] == session / "report-checks.png"
    page = report.html_path.read_text()
    assert 'id="checks"' in page and page.count("<td>PASS</td>") == 1 and page.count("<td>FAIL</td>") == 1


def test_from_here_a_bounded_probe_names_a_moved_camera(session):
    run = run_check(session, robot="sim://?bump=camera:3mm,5mrad", from_here=True)
    entry = run.entry
    assert entry["kind"] == "probe" and entry["verdict"] == "FAIL" and entry["moved"] == "camera"
    assert entry["fits"]["camera"]["translation_mm"] == pytest.approx(3.0, abs=0.4)
    assert entry["fits"]["camera"]["rotation_mrad"] == pytest.approx(5.0, abs=0.8)
    assert "a board move cannot be told from the arm's absolute error" in run.test.separation_line()
    with Session.open(run.folder, readonly=True) as probe:
        g = probe.pose_pairs().gripper2base
    assert len(g) == 13 and np.linalg.norm(g[:, :3, 3] - g[0, :3, 3], axis=1).max() < 0.031  # within 30 mm


def test_a_session_recorded_on_the_simulator_is_not_checked_on_another_cell(calibrated, tmp_path):
    line = assert_one_line_error(cli("check", calibrated, "--robot", "sim://?seed=5"), 2)
    assert "was recorded with the robot sim://" in line and "a check runs on the cell that made the result" in line
    line = assert_one_line_error(cli("check", calibrated, "--dry-run", "--robot", "ur://127.0.0.9"), 2)
    assert "drop --dry-run" in line
    assert not (calibrated / CHECKS_FILE).exists()


def test_a_stop_mid_check_stops_the_arm_and_adds_nothing(session):
    result = cli("check", session, "--dry-run", "--robot", "sim://?fault=protective-stop@1")
    assert result.exit_code == 1 and "Traceback" not in result.output
    line = result.output.strip().splitlines()[-1]
    assert line.startswith("error: protective stop at station 1") and "nothing was added" in line
    assert "run it again" in line and not (session / CHECKS_FILE).exists()


def test_bad_inputs_are_one_line_each(calibrated, tmp_path):
    unsolved = tmp_path / "unsolved"
    shutil.copytree(calibrated, unsolved)
    (unsolved / "result.json").unlink()
    assert "solve the session first" in assert_one_line_error(cli("check", unsolved, "--dry-run"), 2)
    (unsolved / "result.json").write_text("{not json")
    assert "result.json" in assert_one_line_error(cli("check", unsolved, "--dry-run"), 2)
    (unsolved / "result.json").write_text('{"transform": [[1, 0], [0, 1]], "setup": "eye-in-hand"}')
    line = assert_one_line_error(cli("check", unsolved, "--dry-run"), 2)
    assert "is not a hecal result" in line and "hecal solve" in line
    assert "no such session folder" in assert_one_line_error(cli("check", tmp_path / "nowhere", "--dry-run"), 2)
    assert "not a hecal session folder" in assert_one_line_error(cli("check", tmp_path, "--dry-run"), 2)
    outside = tmp_path / "result.json"
    shutil.copy(calibrated / "result.json", outside)
    assert "--session DIR" in assert_one_line_error(cli("check", outside, "--dry-run"), 2)
    assert "give 1 to 8" in assert_one_line_error(cli("check", calibrated, "--dry-run", "-n", "0"), 2)
    line = assert_one_line_error(cli("check", calibrated, "--dry-run", "--from-here", "-n", "3"), 2)
    assert "give one or the other" in line
    line = assert_one_line_error(cli("check", calibrated, "--dry-run", "--from-here", "--probe-max-mm", "50"), 2)
    assert "30 mm" in line
    assert not (calibrated / CHECKS_FILE).exists() and not (unsolved / CHECKS_FILE).exists()


def test_hecal_check_view_shows_each_revisited_station_and_the_verdict(session):
    from _live import follow_page

    run = follow_page(["check", str(session), "--dry-run", "--view", "--port", "0"], 120)
    statuses = run.statuses
    assert run.returncode == 0, run.stderr
    assert run.url is not None and len(statuses) == 4
    assert [s["panel"]["station"] for s in statuses] == [f"station {k} of 4" for k in range(1, 5)]
    assert statuses[-1]["seq"] == 4 and statuses[-1]["ready"]
    assert any(line.startswith("checking the 4 stations to revisit") for line in statuses[0]["lines"])
    assert statuses[0]["flange"] is not None
