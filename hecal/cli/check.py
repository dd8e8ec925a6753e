"""``hecal check``: is a stored calibration still valid? A few stations revisited, PASS or FAIL."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from hecal.cli._app import app
from hecal.cli._cell import (
    CameraOption,
    ProbeMaxDegOption,
    ProbeMaxMmOption,
    RobotOption,
    asker,
    from_command_line,
)
from hecal.cli._output import handle_errors, print_error, print_warning, stdout_console

#: The exit code of a check that FAILs (the calibration no longer holds); PASS exits 0.
FAIL_EXIT = 1


@contextmanager
def _arm_stopped_on_signals(session_dir: Path):
    """Ctrl-C (exit 130), SIGTERM (exit 143) and a device that stops mid-check (its own exit code): the
    arm is stopped on the way out (:func:`hecal.acquisition.acquire.acquire`), then one line says so;
    nothing is appended to ``checks.jsonl``. What the drivers print goes to the session's
    ``hecal.log``, as for ``hecal handeye``."""
    from hecal.cli._cell import Terminated, driver_output_logged, signals_unwind
    from hecal.errors import DriverOperationError

    with signals_unwind():
        try:
            with driver_output_logged(session_dir):
                yield
        except DriverOperationError as exc:  # the arm was stopped first (acquire)
            print_error(f"{exc}; the check was not finished and nothing was added to {session_dir / 'checks.jsonl'}: "
                        f"run it again once the cell is ready")
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt as exc:
            terminated = isinstance(exc, Terminated)
            what = "terminated (SIGTERM)" if terminated else "interrupted"
            print_error(f"{what}: the arm was stopped; the check was not finished and nothing was added to "
                        f"{session_dir / 'checks.jsonl'}")
            raise typer.Exit(143 if terminated else 130) from None


@app.command("check")
@handle_errors
def check_command(
    ctx: typer.Context,
    source: Annotated[Path, typer.Argument(help="A solved session folder, or its result file (JSON).",
                                           show_default=False)],
    dry_run: Annotated[bool, typer.Option("--dry-run", help="On the simulated cell (a session recorded by "
                                          "hecal handeye --dry-run).")] = False,
    robot: RobotOption = None,
    camera: CameraOption = None,
    stations: Annotated[int, typer.Option("--stations", "-n", help="Stations to revisit (3 or more tell a "
                                          "camera move from a board move).", show_default=True)] = 4,
    session: Annotated[Path | None, typer.Option("--session", help="The session folder a result file outside it "
                                                 "was solved from.")] = None,
    yes: Annotated[bool, typer.Option("--yes", help="Move the real arm without asking.")] = False,
    from_here: Annotated[bool, typer.Option("--from-here", help="Instead of the session's stations, a short probe "
                                            "from where the arm stands (tests the camera on the flange alone).")
                         ] = False,
    probe_max_deg: ProbeMaxDegOption = 10.0,
    probe_max_mm: ProbeMaxMmOption = 30.0,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Also write this check's answer (JSON) to "
                                                "this file; every check is appended to DIR/checks.jsonl.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace the -o file.")] = False,
    view: Annotated[bool, typer.Option("--view", help="Show each revisited station's frame and the check's lines on "
                                       "a local page (see hecal view).")] = False,
    port: Annotated[int, typer.Option("--port", help="With --view: the page's port on 127.0.0.1 (0: any free port).",
                                      show_default=True)] = 8765,
) -> None:
    """Is the calibration still valid? Revisit a few of its stations: PASS or FAIL, and what moved."""
    import math

    from rich.text import Text

    from hecal.acquisition.checks import CHECKS_FILE
    from hecal.errors import BadInputError, BadInputFileError
    from hecal.jobs.check import run_check, stored_result

    console = stdout_console()
    if from_here and from_command_line(ctx, "stations"):
        raise BadInputError("--stations chooses the session's stations to revisit: --from-here probes its own, "
                            "give one or the other")
    stored = stored_result(source, session)  # a bad source or output is one line before anything connects
    folder = stored.session_dir
    if output is not None:
        from hecal.fileio import check_output_path

        check_output_path(output, force, inputs=[folder, stored.path])
    sources = {role: ("HECAL_" + role.upper() if _from_environment(ctx, role) else f"--{role}")
               for role in ("robot", "camera")}
    from hecal.cli.handeye import station_page

    with _arm_stopped_on_signals(folder), station_page(console, view, port, "hecal check") as page:
        on_step, on_frame = console.print, None
        if page is not None:
            from hecal.jobs.view import show_station

            def on_step(line: str) -> None:
                console.print(line)
                page.say(line)

            def on_frame(outcome, check_dir) -> None:
                show_station(page, check_dir, outcome, None)

        run = run_check(source, robot=robot, camera=camera, stations=stations, dry_run=dry_run, session_dir=session,
                        confirm=asker(console, yes), on_station=_station_printer(console), on_step=on_step,
                        uri_sources=sources, from_here=from_here, probe_max_rad=math.radians(probe_max_deg),
                        probe_max_m=probe_max_mm * 1e-3, on_frame=on_frame)
        if page is not None:
            page.say(run.entry["line"])
    entry = run.entry
    for warning in entry.get("warnings", []):
        print_warning(warning, console)
    if run.test is not None:
        if run.test.separable:
            console.print(run.test.separation_line(), markup=False)
        else:
            print_warning(run.test.separation_line(), console)
    console.print(f"check appended to {folder / CHECKS_FILE} (frames in {run.folder})", markup=False)
    if output is not None:
        import json

        from hecal.fileio import jsonable

        try:
            output.write_text(json.dumps(jsonable(entry), indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise BadInputFileError(f"{output}: cannot write the check ({exc.strerror or exc}); it is in "
                                    f"{folder / CHECKS_FILE}") from None
        console.print(f"check written to {output}", markup=False)
    console.print(Text(entry["line"], style="bold green" if entry["verdict"] == "PASS" else "bold red"))
    if entry["verdict"] != "PASS":
        raise typer.Exit(FAIL_EXIT)


def _station_printer(console):
    """``on_station(outcome, name)``: one line per revisited station, named as in the session."""

    def on_station(outcome, name: str) -> None:
        where = f"station {name} ({outcome.index + 1}/{outcome.total})"
        if outcome.ok:
            console.print(f"  {where}: {outcome.features} features, PnP RMS {outcome.rms_px:.2f} px", markup=False)
        else:
            console.print(f"  {where} not measured: {outcome.reason}", markup=False)

    return on_station


def _from_environment(ctx: typer.Context, name: str) -> bool:
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "ENVIRONMENT"
