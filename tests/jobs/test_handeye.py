"""The main job end to end on the simulated cell: dry-runs, faults, resume, kill, the README command."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from hecal.acquisition.session import Session
from hecal.cli import app
from hecal.fakes import cell as sim
from hecal.jobs.handeye import run_handeye, solve_session

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}
README = Path(__file__).resolve().parents[2] / "README.md"


pytestmark = pytest.mark.usefixtures("fresh_cells")  # tests/conftest.py: every test on new simulated cells


def _bounds(result):
    """4 sigma of the reported uncertainty, plus the world's systematic robot error floor."""
    std_rot = np.linalg.norm(result["std_rotation_rad"])
    std_trans = np.linalg.norm(result["std_translation_m"])
    return 4 * std_rot * 1e3 + 0.5, 4 * std_trans * 1e3 + 0.3


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_dry_run_recovers_the_simulated_truth_and_the_folder_reproduces_it(tmp_path, setup):
    run = run_handeye(tmp_path / "s", setup=setup, stations=12, dry_run=True, seed=1)
    result = run.result
    assert result["frames"] == ("cam2gripper" if setup == "eye-in-hand" else "cam2base")
    assert result["analysis"]["verdict"] == "unique"
    assert len(result["stations_used"]) >= 10
    rot_bound, trans_bound = _bounds(result)
    # the simulated robot: 0.5 mm / 0.5 mrad absolute accuracy per pose, 0.03 mm repeatability; image
    # noise on 1280x800 frames; 12 stations: the error is a few tenths of a mrad and of a mm
    assert result["error"]["rotation_mrad"] < min(rot_bound, 3.0)
    assert result["error"]["translation_mm"] < min(trans_bound, 2.0)
    v = result["verification"]
    assert 0 < v["rms_rotation_mrad"] < 10 and 0 < v["rms_translation_mm"] < 5
    assert not any("do not fit together" in w for w in result["warnings"])  # no convention error diagnosed
    # the camera's noise from each frame's pose covariance, against the splits, ranked in pixels
    choice = result["noise_choice"]
    assert choice["camera_noise_measured"] is True and choice["by"] == "leave-one-out prediction, reprojection px"
    assert choice["candidates"][0]["name"] == "camera measured, robot estimated"
    on_disk = json.loads((tmp_path / "s" / "result.json").read_text())
    assert on_disk["schema_version"] == 1 and on_disk["truth"]["frames"] == result["frames"]
    # the folder alone reproduces the result
    again = solve_session(tmp_path / "s").result
    np.testing.assert_allclose(again["transform"], result["transform"], atol=1e-9)


def test_cli_dry_run_prints_the_result_and_hecal_solve_dir_agrees(tmp_path):
    out = CliRunner().invoke(app, ["handeye", "--dry-run", "--out", str(tmp_path / "s"), "--stations", "10"], env=ENV)
    assert out.exit_code == 0, out.output
    for text in ("cam2gripper", "quaternion", "translation (mm)", "noise model", "verification", "dry-run error",
                 "motions: unique"):
        assert text in out.output
    solved = CliRunner().invoke(app, ["solve", str(tmp_path / "s"), "--json", "-o", str(tmp_path / "again.json")],
                                env=ENV)
    assert solved.exit_code == 0, solved.output
    data = json.loads(solved.stdout)
    written = json.loads((tmp_path / "s" / "result.json").read_text())
    np.testing.assert_allclose(data["transform"], written["transform"], atol=1e-9)


def test_protective_stop_keeps_finished_stations_and_resume_finishes(tmp_path):
    faulty = "sim://?setup=eye-in-hand&seed=2&fault=protective-stop@4"
    out = CliRunner().invoke(app, ["handeye", "--dry-run", "--robot", faulty, "--out", str(tmp_path / "s"),
                                   "--stations", "9", "--seed", "2"], env=ENV)
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert out.exit_code != 0
    assert lines[-1].startswith("error: ") and "protective stop" in lines[-1]
    assert lines[-1].endswith(f"carry on with hecal handeye --resume --output {tmp_path / 's'}")
    assert "Traceback" not in out.output
    with Session.open(tmp_path / "s", readonly=True) as session:
        assert session.finished_indices() == {0, 1, 2, 3}
        assert len(list((tmp_path / "s" / "frames").glob("*.png"))) == 4
    sim.reset_cells()
    # the session recorded the faulty URI; the operator "cleared the stop", so name the arm again
    resumed = CliRunner().invoke(app, ["handeye", "--resume", "--out", str(tmp_path / "s"),
                                       "--robot", "sim://?setup=eye-in-hand&seed=2"], env=ENV)
    assert resumed.exit_code == 0, resumed.output
    with Session.open(tmp_path / "s", readonly=True) as session:
        assert session.finished_indices() == set(range(9))
        indices = [r["index"] for r in session.records if r["status"] == "ok"]
        assert sorted(indices) == list(range(9))  # no station taken twice
        assert any(r["status"] != "ok" for r in session.records)  # station 4's interrupted attempt is kept
    result = json.loads((tmp_path / "s" / "result.json").read_text())
    assert result["stations_failed"] == {}  # redone after the resume: not a failure
    assert not any("station 4" in w for w in result.get("warnings", []))


def test_sigkill_mid_run_loses_at_most_the_station_in_progress(tmp_path):
    folder = tmp_path / "s"
    cmd = [sys.executable, "-m", "hecal", "handeye", "--dry-run", "--out", str(folder), "--stations", "12"]
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    stations = folder / "stations.jsonl"
    while time.time() < deadline:
        if stations.exists() and stations.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.05)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    with Session.open(folder) as session:  # repairs a torn line if the kill cut one
        done = session.finished_indices()
        assert len(done) >= 3
        frames = sorted(p.name for p in (folder / "frames").glob("*.png"))
        # every recorded station has its frame; at most one frame has no record (the one in progress)
        assert len(frames) - len(done) in (0, 1)
    # from the folder alone: the dry-run, its plan, target and intrinsics come from the session
    resume = [sys.executable, "-m", "hecal", "handeye", "--resume", "--out", str(folder)]
    resumed = subprocess.run(resume, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((folder / "result.json").read_text())["error"]["translation_mm"] < 2.0


@pytest.mark.parametrize("how", ["sigint", "sigterm"])
def test_a_stop_while_planning_says_nothing_was_recorded_and_no_session_started(tmp_path, how):
    folder = tmp_path / "s"
    cmd = [sys.executable, "-m", "hecal", "handeye", "--dry-run", "--out", str(folder), "--stations", "200"]
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = child.stdout.readline()  # 200 stations take the planner far longer than a signal takes
        assert first.startswith("planning 200 stations"), first
        child.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGINT)
        _, stderr = child.communicate(timeout=120)
    finally:
        child.kill()
    assert child.returncode == (143 if how == "sigterm" else 130)
    said = "terminated (SIGTERM)" if how == "sigterm" else "interrupted"
    assert stderr.strip() == (f"error: {said} before the first station: nothing was recorded and no session was "
                              f"started in {folder}")
    assert not folder.exists()


def test_resume_with_lost_records_or_frames_says_so_and_overwrites_nothing_without_force(tmp_path):
    folder = tmp_path / "s"
    run_handeye(folder, stations=6, dry_run=True)
    frames = {p.name: p.read_bytes() for p in (folder / "frames").glob("*.png")}
    (folder / "stations.jsonl").unlink()
    refused = CliRunner().invoke(app, ["handeye", "--resume", "--out", str(folder)], env=ENV)
    assert refused.exit_code == 2, refused.output
    error = refused.output.strip().splitlines()[-1]
    assert error.startswith("error: ") and "stations.jsonl is missing but frames/ holds 6 frame(s)" in error
    assert {p.name: p.read_bytes() for p in (folder / "frames").glob("*.png")} == frames  # nothing re-shot
    command = error.split("carry on with ")[1].split(" (")[0]
    assert command == f"hecal handeye --resume --output {folder} --force"
    sim.reset_cells()
    forced = CliRunner().invoke(app, command.split()[1:], env=ENV)  # the command as printed
    assert forced.exit_code == 0, forced.output
    assert "warning: " in forced.output and "resumed anyway" in forced.output
    kept = {p.name: p.read_bytes() for p in folder.glob("set-aside-*/*.png")}
    assert kept == frames  # the old frames are kept beside the new ones
    # a frame deleted afterwards: hecal solve DIR says so in its warnings
    (folder / "frames" / "station-0002.png").unlink()
    solved = CliRunner().invoke(app, ["solve", str(folder), "--json", "-o", str(tmp_path / "again.json")], env=ENV)
    assert solved.exit_code == 0, solved.output
    assert any("station 2's frame frames/station-0002.png is missing" in w
               for w in json.loads(solved.stdout)["warnings"])


def test_session_from_a_newer_hecal_is_refused(tmp_path):
    run_handeye(tmp_path / "s", stations=6, dry_run=True)
    meta = yaml.safe_load((tmp_path / "s" / "session.yaml").read_text())
    meta["schema_version"] = 99
    (tmp_path / "s" / "session.yaml").write_text(yaml.safe_dump(meta))
    out = CliRunner().invoke(app, ["solve", str(tmp_path / "s")], env=ENV)
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert out.exit_code == 2 and len(lines) == 1
    assert "upgrade hecal" in lines[0]


def test_unreachable_station_is_refused_before_anything_moves(tmp_path):
    faulty = "sim://?setup=eye-in-hand&seed=0&fault=unreachable@2"
    out = CliRunner().invoke(app, ["handeye", "--dry-run", "--robot", faulty, "--out", str(tmp_path / "s")], env=ENV)
    assert out.exit_code == 2
    assert "cannot be reached, nothing moved" in out.output and "station 2" in out.output
    assert not (tmp_path / "s" / "stations.jsonl").exists()


_NUMBER = re.compile(r"-?\d+\.\d+|-?\d+")


def _same_up_to_rounding(expected: str, line: str) -> bool:
    """Whether ``line`` reads as ``expected``: the same words and whole numbers (counts, station
    indices), each decimal within 3 units of the last digit ``expected`` prints or 3 % of it."""
    if _NUMBER.sub("#", expected) != _NUMBER.sub("#", line):
        return False
    for a, b in zip(_NUMBER.findall(expected), _NUMBER.findall(line), strict=True):
        if "." not in a:
            if a != b:
                return False
            continue
        if abs(float(a) - float(b)) > max(3 * 10.0 ** -len(a.split(".")[1]), 0.03 * abs(float(a))):
            return False
    return True


def test_the_readme_main_job_command_runs(tmp_path):
    """The README's first command ends with the dry-run: run exactly that part, in a fresh folder."""
    text = README.read_text()
    block = re.search(r"```bash\n(.*?)\n```", text, re.S).group(1)
    command = block.split("&&")[-1].strip()
    assert command.startswith("hecal handeye --dry-run")
    args = command.split()[1:]
    done = subprocess.run([sys.executable, "-m", "hecal", *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=180)
    assert done.returncode == 0, done.stderr
    assert "motions: unique" in done.stdout
    # a consistent simulated cell: no warning, and the last line is the verdict with the next commands
    assert "warning" not in done.stdout + done.stderr, done.stdout[-3000:]
    last = done.stdout.strip().splitlines()[-1]
    assert last.startswith("PASS: held-out stations ") and "scale camera/robot" in last, last
    assert last.endswith("next: hecal report hecal-session, hecal forms hecal-session")
    assert (tmp_path / "hecal-session" / "result.json").exists()
    # what the README says the user should see is what the run prints (lines it cuts end in "..."):
    # the words alike, each figure within a few units of its last digit or 3 % (another CPU's rounding)
    shown = re.search(r"## What you should see.*?```text\n(.*?)\n```", text, re.S).group(1).splitlines()
    printed = done.stdout.strip().splitlines()[-len(shown):]
    for expected, line in zip(shown, printed, strict=True):
        if expected.endswith("..."):
            expected, line = expected.removesuffix("..."), line[:len(expected) - 3]
        assert _same_up_to_rounding(expected, line), (expected, line)
    # a line per step and per station as it happens, in the order the job runs
    lines = done.stdout.splitlines()
    steps = [next(i for i, line in enumerate(lines) if line.startswith(start))
             for start in ("planning 12 stations", "checking the plan's 12 stations", "acquiring 12 of 12 stations",
                           "solving and verifying")]
    assert steps == sorted(steps)
    stations = [line.strip() for line in lines[steps[2] + 1:steps[3]]]
    assert [line.split(":")[0] for line in stations] == [f"station {k} ({k + 1}/12)" for k in range(12)]
    assert all("features, PnP RMS" in line for line in stations)


def test_the_simulator_moves_without_a_question_and_is_recorded_as_such(tmp_path):
    """Whether hecal asks is a property of the opened arm driver: ``sim://`` named as a cell (no
    --dry-run, no --yes) runs from where the arm stands without a question (the questions on a real
    arm: tests/jobs/test_consent.py and test_ur_handeye.py)."""
    uri = "sim://?setup=eye-in-hand&seed=5"
    out = tmp_path / "s"
    run = CliRunner().invoke(app, ["handeye", "--robot", uri, "--camera", uri, "--out", str(out), "--stations", "8"],
                             input="", env=ENV)
    assert run.exit_code == 0, run.output
    assert "Move the arm through them now?" not in run.output and "Probe:" not in run.output
    assert (out / "plan.json").is_file()
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the stations, drawn before they move
    assert f"the plan's stations around the board: {out / 'plan.png'}" in run.output
    with Session.open(out, readonly=True) as session:
        indices = [r["index"] for r in session.records if r["status"] == "ok"]
    assert sorted(indices) == list(range(len(indices))) and len(indices) >= 13 + 6  # the probe, then the plan
    result = json.loads((out / "result.json").read_text())
    assert "truth" not in result  # not a dry-run


def test_cell_file_and_plan_file(tmp_path):
    from hecal.acquisition.devices import open_arm
    from hecal.planning.plans import default_plan, load_plan, save_plan

    arm = open_arm("sim://?setup=eye-to-hand&seed=6")
    x, y = arm.cell.truth("eye-to-hand")
    plan = default_plan(7, "eye-to-hand", x, y, arm.cell.target, arm.cell.intrinsics)
    arm.close()
    save_plan(tmp_path / "plan.yaml", plan)
    loaded = load_plan(tmp_path / "plan.yaml")  # relative to the target: anchored at the start of the run
    assert loaded.relative and loaded.setup == "eye-to-hand"
    np.testing.assert_allclose(loaded.cam2target, plan.cam2target, atol=1e-7)
    (tmp_path / "cell.yaml").write_text(
        "robot: sim://?setup=eye-to-hand&seed=6\ncamera: sim://?setup=eye-to-hand&seed=6\n"
        "plan: plan.yaml\nout: session\n"
    )
    sim.reset_cells()
    out = CliRunner().invoke(app, ["handeye", "--cell", str(tmp_path / "cell.yaml"), "--yes"], env=ENV)
    assert out.exit_code == 0, out.output
    result = json.loads((tmp_path / "session" / "result.json").read_text())
    assert result["frames"] == "cam2base" and len(result["stations_used"]) >= 6
    bad = tmp_path / "bad.yaml"
    bad.write_text("robots: sim://\n")
    wrong = CliRunner().invoke(app, ["handeye", "--cell", str(bad)], env=ENV)
    assert wrong.exit_code == 2 and "unknown key(s) robots" in wrong.output


def test_a_camera_that_cannot_lock_its_focus_is_recorded_in_the_session_and_the_result(tmp_path, monkeypatch):
    warning = "uvc://0: autofocus could not be turned off (...): the intrinsics cannot be trusted across stations"
    monkeypatch.setattr(sim.SimulatedCamera, "warnings", (warning,))
    steps = []
    run = run_handeye(tmp_path / "s", stations=6, dry_run=True, on_step=steps.append)
    assert f"warning: {warning}" in steps
    with Session.open(tmp_path / "s", readonly=True) as session:
        assert session.metadata["camera_warnings"] == [warning]
    assert run.result["intrinsics_trusted_across_stations"] is False
    assert f"camera: {warning}" in run.result["warnings"]
    assert solve_session(tmp_path / "s").result["intrinsics_trusted_across_stations"] is False  # from the folder


def test_dry_run_with_accuracy_takes_the_fewest_stations_that_meet_it(tmp_path):
    run = CliRunner().invoke(app, ["handeye", "--dry-run", "--accuracy", "0.5mrad,0.4mm", "-o", str(tmp_path / "s")],
                             env=ENV)
    assert run.exit_code == 0, run.output[-2000:]
    fewest = re.search(r"^(\d+) stations is the fewest that meets 0.5 mrad, 0.4 mm$", run.output, re.M)
    assert fewest, run.output[-2000:]
    with Session.open(tmp_path / "s", readonly=True) as session:
        planned = session.metadata["plan_document"]
    assert len(planned["stations"]) == int(fewest.group(1)) < 12
    predicted = planned["predicted"]
    assert predicted["bound_rotation_rad"] <= 0.5e-3 and predicted["bound_translation_m"] <= 0.4e-3


def test_a_second_dry_run_without_o_writes_a_new_folder_named_in_its_first_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    earlier = tmp_path / "hecal-session"
    earlier.mkdir()
    (earlier / "session.yaml").write_text("schema_version: 1\n")  # what the first run left
    before = sorted(p.name for p in earlier.iterdir())
    out = CliRunner().invoke(app, ["handeye", "--dry-run", "-n", "6"], env=ENV)
    assert out.exit_code == 0, out.output
    first = out.output.splitlines()[0]
    assert first.startswith("session folder: hecal-session-2 (hecal-session holds an earlier session")
    assert "hecal handeye --resume --output hecal-session;" in first
    assert (tmp_path / "hecal-session-2" / "result.json").is_file()
    assert out.output.splitlines()[-2] == f"result written to {Path('hecal-session-2') / 'result.json'}"
    assert sorted(p.name for p in earlier.iterdir()) == before  # the earlier folder is left as it was


def test_a_named_folder_that_holds_a_session_is_refused_before_the_planning(tmp_path):
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / "session.yaml").write_text("schema_version: 1\n")
    out = CliRunner().invoke(app, ["handeye", "--dry-run", "-o", str(folder)], env=ENV)
    assert out.exit_code == 2
    assert out.output.splitlines() == [f"error: {folder} already holds a hecal session: carry on with hecal handeye "
                                       f"--resume --output {folder}, or give a new folder"]
    assert sorted(p.name for p in folder.iterdir()) == ["session.yaml"]
