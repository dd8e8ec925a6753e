"""The file rule at the command line: a session folder's result.json is replaced only with --force, and a
session is read without a lock."""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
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
