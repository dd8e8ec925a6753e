"""The file rule at the command line: no command writes over a file it reads, into a folder it reads, or
over an existing file without --force; a session folder's result.json is replaced only with --force, and
a session is read without a lock; a picture that is not a PNG and a stdout that cannot be written are
one-line errors."""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from test_cli import assert_one_line_error, cli
from test_cli_bad_files import ROBOT_CSV, SPEC, _absolute_plan

import hecal.plans
from hecal.acquisition import session as session_module

PLANS = Path(hecal.plans.__file__).parent
INTRINSICS = ("camera_matrix: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\ndist_coeffs: [0, 0, 0, 0, 0]\n"
              "image_width: 640\nimage_height: 480\n")
QUICK_VERIFY = ("--bootstrap", "0", "--folds", "0", "--no-leave-one-out")
SIM = "sim://?setup=eye-in-hand"

#: Every command that writes a named file: its arguments ("OUT" is the output, "{name}" an input of
#: the ``inputs`` fixture), the output's suffix, the inputs it reads, and whether --force then writes
#: (False: the run itself needs more than these inputs; the refusals come first all the same).
COMMANDS = {
    "simulate -o": (("simulate", "-n", "6", "-o", "OUT"), ".csv", (), True),
    "solve POSES -o": (("solve", "{poses}", "-o", "OUT"), ".json", ("poses",), True),
    "solve SESSION -o": (("solve", "{session}", "-o", "OUT"), ".json", ("session",), True),
    "solve --images -o": (("solve", "--images", "{images}", "--poses", "{robot}", "--target", "{spec}",
                           "--intrinsics", "{intrinsics}", "-o", "OUT"), ".json",
                          ("images", "robot", "spec", "intrinsics"), False),
    "verify POSES -o": (("verify", "{poses}", *QUICK_VERIFY, "-o", "OUT"), ".json", ("poses",), True),
    "verify SESSION -o": (("verify", "{session}", *QUICK_VERIFY, "-o", "OUT"), ".yaml", ("session",), True),
    "report -o": (("report", "{session}", "-o", "OUT"), ".html", ("session",), True),
    "plan -o": (("plan", "-n", "6", "--trials", "0", "--cell", "{world}", "-o", "OUT"), ".yaml", ("world",), True),
    "plan --robot -o": (("plan", "--robot", SIM, "--camera", SIM, "--target", "{spec}", "--intrinsics",
                         "{intrinsics}", "-o", "OUT"), ".yaml", ("spec", "intrinsics"), False),
    "plan show --png": (("plan", "show", "{plan}", "--png", "OUT"), ".png", ("plan",), True),
    "plan export -o": (("plan", "export", "{absolute}", "-f", "urscript", "--cell", "{world}", "-o", "OUT"),
                       ".script", ("absolute", "world"), True),
    "plan export --session -o": (("plan", "export", "{plan}", "-f", "json", "--session", "{session}", "-o", "OUT"),
                                 ".json", ("plan", "session"), False),
    "target new -o": (("target", "new", "chessboard", "-o", "OUT"), ".yaml", (), True),
    "target show -o": (("target", "show", "{spec}", "-o", "OUT"), ".png", ("spec",), True),
    "target print -o": (("target", "print", "{spec}", "-o", "OUT"), ".svg", ("spec",), True),
}
#: The commands that read a session folder.
ON_A_SESSION = [name for name, (_, _, inputs, _) in COMMANDS.items() if "session" in inputs]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    from hecal.jobs.handeye import run_handeye

    folder = tmp_path_factory.mktemp("inputs")
    files = {"spec": folder / "spec.yaml", "robot": folder / "robot.csv", "intrinsics": folder / "cam.yaml",
             "world": folder / "world.yaml", "plan": folder / "plan.yaml", "poses": folder / "poses.csv",
             "images": folder / "imgs"}
    files["spec"].write_text(SPEC, encoding="utf-8")
    files["robot"].write_text(ROBOT_CSV, encoding="utf-8")
    files["intrinsics"].write_text(INTRINSICS, encoding="utf-8")
    files["world"].write_text("schema_version: 1\n", encoding="utf-8")
    files["plan"].write_bytes((PLANS / "eye-in-hand-12.yaml").read_bytes())
    files["images"].mkdir()
    (files["images"] / "a.png").write_bytes(b"not looked at")
    assert cli("simulate", "-n", "8", "-o", files["poses"]).exit_code == 0
    files["absolute"] = _absolute_plan(folder)
    files["session"] = run_handeye(folder / "session", stations=6, dry_run=True).session_dir
    return files


def contents(inputs: dict[str, Path]) -> dict[Path, bytes]:
    """Every file the inputs hold, with its bytes (a folder's files too)."""
    out = {}
    for path in inputs.values():
        for file in ([path] if path.is_file() else sorted(path.rglob("*"))):
            if file.is_file():
                out[file] = file.read_bytes()
    return out


def command_line(name: str, inputs: dict[str, Path], output) -> list:
    args = COMMANDS[name][0]
    return [output if a == "OUT" else inputs[a[1:-1]] if a.startswith("{") else a for a in args]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_that_writes_needs_force_to_replace_an_existing_file(name, inputs, tmp_path):
    _, suffix, _, runs = COMMANDS[name]
    output = tmp_path / f"out{suffix}"
    output.write_text("kept\n", encoding="utf-8")  # the file the user has there now
    before = contents(inputs)
    assert_one_line_error(cli(*command_line(name, inputs, output)), 2, says=[str(output), "exists", "--force"])
    assert output.read_text(encoding="utf-8") == "kept\n"
    link = tmp_path / f"link{suffix}"  # a link to nothing is a file there too: not followed without --force
    link.symlink_to(tmp_path / "nowhere")
    assert_one_line_error(cli(*command_line(name, inputs, link)), 2, says=[str(link), "exists", "--force"])
    assert not (tmp_path / "nowhere").exists()
    if runs:
        forced = cli(*command_line(name, inputs, output), "--force")
        assert forced.exit_code == 0, forced.output
        assert output.read_bytes() != b"kept\n"
    assert contents(inputs) == before


@pytest.mark.parametrize("name, given", [(name, given) for name, (_, _, reads, _) in COMMANDS.items()
                                         for given in reads])
def test_no_command_writes_over_one_of_its_inputs_even_with_force(name, given, inputs, tmp_path):
    before = contents(inputs)
    path = inputs[given]
    for output in (path, tmp_path / ".." / tmp_path.name / "link"):
        if output != path:
            output.symlink_to(path)  # another name for the input
        line = assert_one_line_error(cli(*command_line(name, inputs, output), "--force"), 2, says=str(output))
        assert "is an input of this command: write the output to another file" in line
    assert contents(inputs) == before


@pytest.mark.parametrize("name", ON_A_SESSION)
@pytest.mark.parametrize("inside", ["stations.jsonl", "session.yaml", "result.json", "frames/station-0001.png",
                                    "new.json"])
def test_no_command_writes_into_the_session_folder_it_reads(name, inside, inputs):
    before = contents(inputs)
    output = inputs["session"] / inside
    line = assert_one_line_error(cli(*command_line(name, inputs, output), "--force"), 2, says=str(output))
    assert f"is inside {inputs['session']}, a folder this command reads: write the output outside" in line
    assert contents(inputs) == before
    assert not output.exists() or inside != "new.json"


def test_the_default_outputs_need_force_to_replace_a_file_too(inputs, tmp_path):
    session = Path(shutil.copytree(inputs["session"], tmp_path / "s"))
    plan = tmp_path / "plan.yaml"
    plan.write_bytes(inputs["plan"].read_bytes())
    for command, output in ((("report", session), session / "report.html"),
                            (("plan", "show", plan), tmp_path / "plan.png")):
        assert cli(*command).exit_code == 0
        output.write_text("kept\n", encoding="utf-8")
        assert_one_line_error(cli(*command), 2, says=[str(output), "exists", "--force"])
        assert output.read_text(encoding="utf-8") == "kept\n"
        assert cli(*command, "--force").exit_code == 0 and output.read_bytes() != b"kept\n"
    (session / "report.html").unlink()  # the plots beside it are the report's outputs too
    plot = session / "report-layout.png"
    before = plot.read_bytes()
    assert_one_line_error(cli("report", session), 2, says=[str(session / "report-"), "exists", "--force"])
    assert plot.read_bytes() == before and not (session / "report.html").exists()


def test_a_verify_report_never_replaces_the_session_it_verified(inputs, tmp_path):
    session = Path(shutil.copytree(inputs["session"], tmp_path / "s"))
    for output in (session, session / "stations.jsonl"):
        assert_one_line_error(cli("verify", session, *QUICK_VERIFY, "-o", output, "--force"), 2, says=str(output))
    solved = cli("solve", session, "-o", tmp_path / "again.json")  # the session is whole
    assert solved.exit_code == 0, solved.output


# ------------------------------------------------------------------------------ a session's result


def result_of(folder: Path) -> dict:
    return json.loads((folder / "result.json").read_text(encoding="utf-8"))


def test_solve_of_a_solved_session_keeps_its_result_unless_forced(inputs, tmp_path):
    session = Path(shutil.copytree(inputs["session"], tmp_path / "s"))
    recorded = {name: (session / name).read_bytes() for name in ("result.json", "result.yaml")}
    assert "truth" in result_of(session) and "error" in result_of(session)  # the dry-run's
    for args in ((), ("-m", "tsai")):
        line = assert_one_line_error(cli("solve", session, *args), 2, says=str(session / "result.json"))
        assert "exists: write this solve elsewhere with -o FILE or pass --force to overwrite it" in line
    other = tmp_path / "tsai.json"
    solved = cli("solve", session, "-m", "tsai", "-o", other)
    assert solved.exit_code == 0, solved.output
    assert f"result written to {other}; the session's {session / 'result.json'} is unchanged" in solved.output
    assert json.loads(other.read_text(encoding="utf-8"))["method"].startswith("tsai")
    assert {name: (session / name).read_bytes() for name in recorded} == recorded
    assert sorted(p.name for p in session.iterdir()) == ["frames", "result.json", "result.yaml", "session.yaml",
                                                         "stations.jsonl"]  # nothing else written there
    forced = cli("solve", session, "-m", "tsai", "--force")
    assert forced.exit_code == 0, forced.output
    assert f"result written to {session / 'result.json'}, replacing the session's earlier result" in forced.output
    again = result_of(session)
    assert again["method"].startswith("tsai") and "truth" in again and "error" in again  # truth from the folder
    (session / "result.json").unlink()
    (session / "result.yaml").unlink()
    first = cli("solve", session)  # a session not solved yet: its result goes in
    assert first.exit_code == 0, first.output
    assert f"result written to {session / 'result.json'}\n" in first.output
    assert result_of(session)["method"].startswith("ml")


def read_only(folder: Path, monkeypatch) -> None:
    """``folder`` as on a read-only medium: no write permission, and (as root ignores permissions) every
    file the session module opens for writing in it refused as the file system would."""

    class ReadOnlyOs:
        def __getattr__(self, name):
            return getattr(os, name)

        @staticmethod
        def open(path, flags, *args, **kwargs):
            if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) and Path(path).resolve().is_relative_to(folder.resolve()):
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
            return os.open(path, flags, *args, **kwargs)

    monkeypatch.setattr(session_module, "os", ReadOnlyOs())
    for path in [folder, *folder.rglob("*")]:
        path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def test_a_read_only_session_is_solved_and_verified_with_the_result_elsewhere(inputs, tmp_path, monkeypatch):
    session = Path(shutil.copytree(inputs["session"], tmp_path / "s"))
    (session / "result.json").unlink()
    (session / "result.yaml").unlink()
    read_only(session, monkeypatch)
    before = contents({"session": session})
    try:
        solved = cli("solve", session, "-o", tmp_path / "result.json")
        assert solved.exit_code == 0, solved.output
        assert json.loads((tmp_path / "result.json").read_text(encoding="utf-8"))["frames"] == "cam2gripper"
        verified = cli("verify", session, *QUICK_VERIFY)
        assert verified.exit_code == 0, verified.output
        assert_one_line_error(cli("solve", session), 2, says=[str(session), "-o FILE"])  # into it: what to do
        assert contents({"session": session}) == before and not (session / ".lock").exists()
    finally:
        for path in [session, *session.rglob("*")]:
            path.chmod(path.stat().st_mode | stat.S_IWUSR)


# ------------------------------------------------------------------------------ one-line errors


def test_plan_show_of_a_picture_that_is_not_a_png_is_one_line(inputs, tmp_path):
    line = assert_one_line_error(cli("plan", "show", inputs["plan"], "--png", tmp_path / "out.txt"), 2)
    assert line == f"error: {tmp_path / 'out.txt'}: the picture is a PNG: give a file name ending .png"
    assert not (tmp_path / "out.txt").exists()
    before = inputs["plan"].read_bytes()
    assert_one_line_error(cli("plan", "show", inputs["plan"], "--png", inputs["plan"]), 2, says="is an input")
    assert inputs["plan"].read_bytes() == before


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("json_output", [False, True])
def test_a_stdout_that_cannot_be_written_is_one_line(inputs, json_output):
    command = [sys.executable, "-m", "hecal", "solve", str(inputs["poses"]), *(["--json"] if json_output else [])]
    with open("/dev/full", "w") as full:
        run = subprocess.run(command, stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == ("error: cannot write the output to stdout (No space left on device): free space "
                                  "where it goes, or send it elsewhere")
