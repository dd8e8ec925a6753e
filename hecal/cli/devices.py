"""``hecal devices [--ur HOST ...] [--json]``: what hardware this machine sees, in one table.

One row per device that a registered backend's ``discover()`` sees
(:func:`hecal.acquisition.devices.discover_devices`): for the built-in drivers, OAK cameras
(depthai's device scan), serial ports (candidates for ``ptu://``), UVC cameras (``/dev/video*``)
and, for each ``--ur HOST``, the controller's ports, robot mode, safety status and remote control
(:func:`hecal.drivers.ur.probe_controller`, every check with a timeout); a driver another package
adds through the ``hecal.drivers`` entry points lists its devices too. A missing SDK is a row
saying which extra to install, not an error.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from typing import Annotated

import typer

from hecal.cli._app import app, renamed
from hecal.cli._output import dumps_json, handle_errors, print_table, stdout_console


@dataclass
class DeviceRow:
    """One line of the table: ``kind`` (oak, serial, uvc, ur, ...), the URI to use, its state, what to do."""

    kind: str
    uri: str
    state: str
    detail: str = ""


def run_devices(ur_hosts=(), timeout_s: float = 2.0) -> list[DeviceRow]:
    """Every device row, by scheme (OAK, serial, UVC, and any plugin's), then each UR host checked."""
    from hecal.acquisition.devices import discover_devices

    os.environ.setdefault("DEPTHAI_LEVEL", "error")  # depthai warns at import that it sees no USB in containers
    locations = {"ur": list(ur_hosts)} if ur_hosts else {}
    return [DeviceRow(found.kind, found.uri, found.status, found.description)
            for found in discover_devices(locations, timeout_s)]


@app.command("devices")
@handle_errors
def devices_command(
    ur: Annotated[list[str] | None, typer.Option("--ur", help="Check a UR controller at this address (repeatable).",
                                                  )] = None,
    timeout: Annotated[
        float, typer.Option(*renamed("--timeout-s", old=("--timeout",)),
                            help="How long to wait for each UR port and answer (s).", show_default=True)
    ] = 2.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the rows as JSON.")] = False,
) -> None:
    """List OAK cameras, serial ports and UVC cameras, and check UR controllers, in one table (exit 1 if a
    UR controller is not ready)."""
    from rich.table import Table
    from rich.text import Text

    from hecal.acquisition.devices import NOT_READY

    rows = run_devices(ur or [], timeout)
    console = stdout_console()
    if as_json:
        console.print(dumps_json({"devices": [asdict(r) for r in rows]}), markup=False, highlight=False)
    else:
        table = Table(title="devices")
        for column in ("kind", "uri", "state", "detail"):
            table.add_column(column, overflow="fold")
        for row in rows:
            table.add_row(*(Text(v) for v in (row.kind, row.uri, row.state, row.detail)),
                          style="red" if row.state == NOT_READY else None)
        print_table(console, table)
    if any(row.state == NOT_READY for row in rows):
        raise typer.Exit(1)
