"""``hecal view --camera URI [--target SPEC] [--robot URI]``: the live frame, its detected features
and the start-view check in words, on a local page, while the arm is jogged to a good start."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hecal.cli._app import app
from hecal.cli._cell import CameraOption, IntrinsicsOption, TargetOption
from hecal.cli._output import handle_errors, stdout_console
from hecal.errors import BadInputError

#: The live page's port when none is given (``--port 0``: any free port).
DEFAULT_PORT = 8765
PortOption = Annotated[
    int, typer.Option("--port", help="Port of the page on 127.0.0.1 (0: any free port).", show_default=True)
]


@app.command("view")
@handle_errors
def view_command(
    camera: CameraOption = None,
    target: TargetOption = None,
    robot: Annotated[
        str | None, typer.Option("--robot", envvar="HECAL_ROBOT", help="Arm URI: its flange pose is shown (read "
                                 "only: nothing moves).")
    ] = None,
    intrinsics: IntrinsicsOption = None,
    port: PortOption = DEFAULT_PORT,
    duration_s: Annotated[
        float | None, typer.Option("--duration-s", help="Stop after this many seconds.", show_default="until Ctrl-C")
    ] = None,
) -> None:
    """Show the camera's live frame with the detected target and whether it can start a calibration, on
    a local web page; the arm is never moved."""
    from hecal.jobs.view import run_view

    console = stdout_console()
    if camera is None:
        raise BadInputError("give --camera URI (e.g. oak://, uvc://0, sim://)")

    def serving(url: str) -> None:
        console.print(f"live view: {url} (open it in a browser; Ctrl-C ends it)", markup=False)

    run = run_view(camera, target=Path(target) if target else None, robot=robot, intrinsics=intrinsics, port=port,
                   duration_s=duration_s, on_serving=serving)
    console.print(f"{run.frames} frames in {run.seconds:.1f} s ({run.frames_per_s:.1f} frames/s); last view: "
                  f"{run.verdict}", markup=False)
