"""A live run's stderr and log records go to its session's hecal.log (hecal.cli._cell.driver_output_logged)."""

from __future__ import annotations

import logging
import os

from hecal.acquisition.session import Session
from hecal.cli._cell import LOG_FILE, driver_output_logged


def _driver_chatter() -> None:
    os.write(2, b"RTDEControlInterface: Robot is disconnected, reconnecting...\n")  # as C++ writes it
    os.write(1, b"Reconnecting...\n")
    logging.getLogger("hecal.acquisition.devices").error("stopping the arm failed: %s", "Connection refused")


def test_a_sessions_run_keeps_what_the_drivers_said_in_its_log_and_off_stderr(tmp_path, capfd):
    folder = tmp_path / "s"
    with driver_output_logged(folder):
        Session.create(folder, {"setup": "eye-in-hand"}).close()
        _driver_chatter()
    assert capfd.readouterr() == ("", "")
    log = (folder / LOG_FILE).read_text(encoding="utf-8")
    assert "Robot is disconnected, reconnecting..." in log and "Reconnecting...\n" in log
    assert "ERROR hecal.acquisition.devices: stopping the arm failed: Connection refused" in log
    with driver_output_logged(folder):
        os.write(2, b"second run\n")
    after = (folder / LOG_FILE).read_text(encoding="utf-8")
    assert after.startswith(log) and "second run" in after[len(log):]  # appended, one part per run


def test_without_a_session_what_the_drivers_said_goes_back_to_stderr(tmp_path, capfd):
    with driver_output_logged(tmp_path / "never-made"):
        _driver_chatter()
    err = capfd.readouterr().err
    assert "Robot is disconnected, reconnecting..." in err and "stopping the arm failed" in err
    assert not (tmp_path / "never-made").exists()
