"""`hecal devices`: OAK, serial and UVC listings, and UR controllers checked against the fake controller."""

import json
import sys
from pathlib import Path

from typer.testing import CliRunner

from hecal.acquisition import devices
from hecal.acquisition.devices import install_command, source_clone
from hecal.cli import app
from hecal.cli.devices import run_devices
from hecal.fakes.ur_controller import FakeURController


def test_a_ready_controller_and_one_in_local_control_are_told_apart():
    with FakeURController() as ready, FakeURController(remote_control=False) as local:
        rows = {r.uri: r for r in run_devices([ready.host, local.host], timeout_s=1.0) if r.kind == "ur"}
    assert rows[f"ur://{ready.host}"].state == "ready"
    assert "URSoftware 5.11" in rows[f"ur://{ready.host}"].detail
    assert "robot RUNNING" in rows[f"ur://{ready.host}"].detail
    assert rows[f"ur://{local.host}"].state == "not ready"
    assert "switch it to remote control" in rows[f"ur://{local.host}"].detail


def test_the_command_prints_every_kind_and_fails_for_an_unreachable_controller():
    result = CliRunner().invoke(app, ["devices", "--json", "--ur", "127.0.0.1", "--timeout", "0.5"])
    assert result.exit_code == 1
    rows = json.loads(result.stdout)["devices"]
    kinds = {r["kind"] for r in rows}
    assert {"oak", "serial", "ur"} <= kinds  # OAK and serial rows even when none are found
    (ur,) = [r for r in rows if r["kind"] == "ur"]
    assert ur["state"] == "not ready" and "refused the connection" in ur["detail"]


def test_a_controller_that_never_answers_is_reported_within_the_timeout():
    with FakeURController(silent=True) as silent:
        (row,) = [r for r in run_devices([silent.host], timeout_s=0.5) if r.kind == "ur"]
    assert row.state == "not ready" and "did not answer within 0.5 s" in row.detail


def test_a_bad_timeout_is_one_line():
    result = CliRunner().invoke(app, ["devices", "--ur", "127.0.0.1", "--timeout", "-1"])
    assert result.exit_code == 2
    assert "timeout -1 s must be in (0, 60]" in result.output


def test_a_missing_sdk_is_a_row_naming_the_extra(monkeypatch):
    # depthai and pyserial as if not installed: the driver modules fail to import for real
    for sdk in ("depthai", "serial"):
        monkeypatch.setitem(sys.modules, sdk, None)
    for driver in ("hecal.drivers.oak", "hecal.drivers.ptu.arm"):
        monkeypatch.delitem(sys.modules, driver, raising=False)
    result = CliRunner().invoke(app, ["devices"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert install_command("oak") in result.output and install_command("ptu") in result.output
    rows = {r.kind: r for r in run_devices()}
    assert rows["oak"].state == rows["ptu"].state == "not checked"
    assert rows["oak"].detail == f"the oak:// camera driver needs depthai: {install_command('oak')}"


def test_the_install_command_fits_how_hecal_was_installed(tmp_path, monkeypatch):
    root = Path(__file__).resolve().parents[2]  # these tests run on a clone, installed editable
    assert source_clone() == root
    monkeypatch.chdir(root)
    assert install_command("ur") == "pip install -e '.[ur]'"
    monkeypatch.chdir(tmp_path)
    assert install_command("ur") == f"pip install -e '{root}[ur]'"
    # a wheel's install: the package among the installed ones, no pyproject.toml of hecal above it
    wheel = tmp_path / "site-packages" / "hecal"
    wheel.mkdir(parents=True)
    assert source_clone(wheel) is None
    (tmp_path / "site-packages" / "pyproject.toml").write_text('[project]\nname = "other"\n')
    assert source_clone(wheel) is None
    assert install_command("ur", clone=None) == "pip install 'hecal[ur]'"
    monkeypatch.setattr(devices, "source_clone", lambda: None)
    for sdk in ("depthai",):
        monkeypatch.setitem(sys.modules, sdk, None)
    monkeypatch.delitem(sys.modules, "hecal.drivers.oak", raising=False)
    rows = {r.kind: r for r in run_devices()}
    assert rows["oak"].detail == "the oak:// camera driver needs depthai: pip install 'hecal[oak]'"


def test_registers_another_client_holds_are_one_row_saying_which_and_what_to_do():
    with FakeURController(held_registers="lower") as held:
        result = CliRunner().invoke(app, ["devices", "--json", "--ur", held.host, "--timeout", "1"])
    assert result.exit_code == 1
    (ur,) = [r for r in json.loads(result.stdout)["devices"] if r["kind"] == "ur"]
    assert ur["state"] == "not ready" and "input_int_register_0..7" in ur["detail"]
    assert f"use ur://{held.host}?registers=upper" in ur["detail"] and "\n" not in ur["detail"]
