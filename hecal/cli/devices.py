"""``hecal devices [--ur HOST ...] [--json]``: what hardware this machine sees, in one table.

OAK cameras (depthai's device scan), serial ports (candidates for ``ptu://``), UVC cameras
(``/dev/video*``), and, for each ``--ur HOST``, the controller's ports, robot mode, safety status and
remote control from :func:`hecal.drivers.ur.probe_controller` (every check has a timeout). A missing
SDK is a row saying which extra to install, not an error.
"""

from __future__ import annotations

import glob
import importlib
import os
from dataclasses import asdict, dataclass
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from hecal.cli._app import app
from hecal.cli._output import dumps_json, handle_errors, stdout_console


@dataclass
class DeviceRow:
    """One line of the table: ``kind`` (oak, serial, uvc, ur), the URI to use, its state, what to do."""

    kind: str
    uri: str
    state: str
    detail: str = ""


def _sdk(kind: str, module: str, extra: str):
    os.environ.setdefault("DEPTHAI_LEVEL", "error")  # depthai warns at import that it sees no USB in containers
    try:
        return importlib.import_module(module), None
    except ImportError:
        return None, DeviceRow(kind, "-", "not checked", f"{module} is missing: pip install 'hecal[{extra}]'")


def oak_rows() -> list[DeviceRow]:
    dai, missing = _sdk("oak", "depthai", "oak")
    if missing:
        return [missing]
    rows = []
    for info in dai.Device.getAllAvailableDevices():
        state = info.state.name.removeprefix("X_LINK_").lower()
        rows.append(DeviceRow("oak", f"oak://{info.deviceId}", state, f"{info.name} ({info.protocol.name})"))
    return rows or [DeviceRow("oak", "-", "none found", "plug an OAK into a USB3 port (or check its PoE link)")]


def serial_rows() -> list[DeviceRow]:
    serial, missing = _sdk("serial", "serial.tools.list_ports", "ptu")
    if missing:
        return [missing]
    rows = [DeviceRow("serial", f"ptu://{port.device}?baud=9600", "present", port.description or "")
            for port in sorted(serial.comports(), key=lambda p: p.device)]
    return rows or [DeviceRow("serial", "-", "none found", "plug in the pan-tilt unit's USB-serial adapter")]


def uvc_rows() -> list[DeviceRow]:
    rows = []
    for path in sorted(glob.glob("/dev/video*")):
        index = path.removeprefix("/dev/video")
        if index.isdigit():
            rows.append(DeviceRow("uvc", f"uvc://{index}?intrinsics=FILE", "present", path))
    return rows


def ur_rows(hosts, timeout_s: float) -> list[DeviceRow]:
    if not hosts:
        return []
    from hecal.drivers.ur import probe_controller  # needs no ur_rtde: the probe is plain sockets

    rows = []
    for host in hosts:
        status = probe_controller(host, timeout_s)
        problem = status.problem()
        detail = ", ".join(part for part in (status.polyscope, status.robot_mode and f"robot {status.robot_mode}",
                                             status.safety and f"safety {status.safety}",
                                             status.remote_control and f"remote control {status.remote_control}")
                           if part)
        rows.append(DeviceRow("ur", f"ur://{host}", "ready" if problem is None else "not ready",
                              problem or detail))
    return rows


def run_devices(ur_hosts=(), timeout_s: float = 2.0) -> list[DeviceRow]:
    """Every device row: OAK, serial, UVC, then each UR host checked."""
    return oak_rows() + serial_rows() + uvc_rows() + ur_rows(list(ur_hosts), timeout_s)


@app.command("devices")
@handle_errors
def devices_command(
    ur: Annotated[list[str] | None, typer.Option("--ur", help="Check a UR controller at this address (repeatable).",
                                                  show_default=False)] = None,
    timeout: Annotated[float, typer.Option(help="Seconds to wait for each UR port and answer.")] = 2.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the rows as JSON.")] = False,
) -> None:
    """List OAK cameras, serial ports and UVC cameras, and check UR controllers, in one table (exit 1 if a
    UR controller is not ready)."""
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
                          style="red" if row.state == "not ready" else None)
        console.print(table)
    if any(row.state == "not ready" for row in rows):
        raise typer.Exit(1)
