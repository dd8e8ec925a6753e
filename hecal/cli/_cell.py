"""What ``hecal handeye`` and ``hecal plan`` share on a live cell: the pose option, the region the
located plan may use, the consent question with its table of stations, the progress lines, and
the one line (with the command that carries on) when a run stops."""

from __future__ import annotations

import os
import shlex
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hecal.cli._app import renamed
from hecal.cli._output import print_error, print_table
from hecal.cli._quantities import ROTATION, TRANSLATION, quantities
from hecal.errors import BadInputError, DriverOperationError

if TYPE_CHECKING:
    import numpy as np

    from hecal.jobs.locate import Region

RobotOption = Annotated[
    str | None, typer.Option("--robot", envvar="HECAL_ROBOT", help="Arm URI, e.g. ur://192.168.1.10")
]
CameraOption = Annotated[str | None, typer.Option("--camera", envvar="HECAL_CAMERA", help="Camera URI, e.g. oak://")]
#: ``hecal plan`` plans for the simulated world unless the command line names a live cell.
LiveRobotOption = Annotated[
    str | None, typer.Option("--robot", help="Arm URI: plan on this live cell from where the arm stands.",
                             )
]
LiveCameraOption = Annotated[
    str | None, typer.Option("--camera", help="Camera URI of the live cell.")
]
TargetOption = Annotated[Path | None, typer.Option("--target", help="Target spec YAML.")]
IntrinsicsOption = Annotated[
    Path | None, typer.Option("--intrinsics", help="Intrinsics file overriding the camera's.")
]
GuessOption = Annotated[
    str | None,
    typer.Option("--guess", help="Rough X (cam2gripper, or cam2base eye-to-hand, e.g. from CAD) as x,y,z,rx,ry,rz, "
                 "each number with its unit, e.g. 50mm,-20mm,40mm,0deg,0deg,90deg (a rotation vector; without "
                 "units: m and rad): replaces the probe's translations."),
]
MaxTravelOption = Annotated[
    float | None, typer.Option("--max-travel-m", help="On a live cell without --plan: how far (m) the planned "
                               "flange may go from the start, per axis.", show_default="the cell file's, else 0.3")
]


def max_view_angle_option(where: str, default: str):
    """The annotation of ``--max-view-angle-deg`` (``--max-tilt-deg`` and ``--max-view-angle`` its old
    spellings): what it is, then ``where`` it applies in the command, and its ``default`` there."""
    return Annotated[
        float | None,
        typer.Option(*renamed("--max-view-angle-deg", old=("--max-view-angle", "--max-tilt-deg")),
                     help="The largest view angle of a planned station: deg between the line of sight and the "
                     f"target's normal (0: face-on). {where}", show_default=default),
    ]


#: ``hecal handeye``'s: the located plan's only (a dry-run plans with the world's limits).
MaxViewAngleOption = max_view_angle_option(
    "On a live cell without --plan, the located plan's, 15 to 85 (cell file key max_tilt_deg).",
    "the cell file's, else 40")
ProbeMaxDegOption = Annotated[
    float, typer.Option("--probe-max-deg", help="The probe's largest rotation from the start (deg, at most 10).",
                        show_default=True)
]
ProbeMaxMmOption = Annotated[
    float, typer.Option("--probe-max-mm", help="The probe's largest flange travel from the start (mm, at most 30).",
                        show_default=True)
]
AccuracyOption = Annotated[
    str | None,
    typer.Option("--accuracy", help="Plan the fewest stations (6 to 40) whose predicted accuracy meets both, "
                 "e.g. 0.5mrad,0.5mm (units required); instead of --stations."),
]


def from_command_line(ctx: typer.Context, name: str) -> bool:
    """Whether option ``name`` was given on the command line (so it overrides a cell file or a default
    that another option sets)."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def parse_pose_option(text: str, flag: str) -> np.ndarray:
    """``x,y,z,rx,ry,rz``, each number with its unit (:mod:`hecal.cli._quantities`; bare numbers: m and
    rad), as a ``(4, 4)`` transform; one line saying what to give otherwise."""
    import numpy as np

    from hecal.geometry.se3 import transform_from_pose_vector

    kinds = (TRANSLATION,) * 3 + (ROTATION,) * 3
    values = quantities(text, kinds, (1.0,) * 6)
    if values is None:
        raise BadInputError(f"{flag} {text!r}: give x,y,z,rx,ry,rz, a translation then a rotation vector, each number "
                            "with its unit, e.g. 50mm,-20mm,40mm,0deg,0deg,90deg (without units: m and rad)")
    if np.linalg.norm(values[:3]) > 2.0:
        raise BadInputError(f"{flag}: a translation of {np.linalg.norm(values[:3]):.1f} m: give metres, not mm")
    return transform_from_pose_vector(np.asarray(values))


def region_of(given: dict, max_travel_m: float | None, max_tilt_deg: float | None, probe_max_deg: float,
              probe_max_mm: float) -> Region:
    """The :class:`Region` of the flags (which win) and of a cell file's keys ``given``."""
    import numpy as np

    from hecal.jobs.locate import DEFAULT_MAX_TILT_RAD, DEFAULT_MAX_TRAVEL_M, Region

    return Region(
        max_travel_m=float(max_travel_m if max_travel_m is not None
                           else given.get("max_travel_m", DEFAULT_MAX_TRAVEL_M)),
        max_tilt_rad=np.radians(float(max_tilt_deg if max_tilt_deg is not None
                                      else given.get("max_tilt_deg", np.degrees(DEFAULT_MAX_TILT_RAD)))),
        workspace_min_m=tuple(given["workspace_min_m"]) if "workspace_min_m" in given else None,
        workspace_max_m=tuple(given["workspace_max_m"]) if "workspace_max_m" in given else None,
        floor_z_m=given.get("floor_z_m"),
        probe_rotation_rad=np.radians(probe_max_deg), probe_translation_m=probe_max_mm * 1e-3,
    )


def asker(console, yes: bool):
    """``confirm(plan, question)`` for the jobs: the stations as a table (flange poses in the base,
    mm and deg), then the question, answered by ``--yes`` or at the prompt (default no)."""
    import numpy as np
    from rich.table import Table

    from hecal.geometry.se3 import pose_vector_from_transform
    from hecal.jobs.handeye import MOVE_QUESTION


    def confirm(plan, question: str = MOVE_QUESTION) -> bool:
        what = f"plan: {len(plan)} stations" if question == MOVE_QUESTION else "probe: around the start"
        table = Table(title=f"{what} (flange pose in the base)", title_justify="left")
        for column in ("station", "x (mm)", "y (mm)", "z (mm)", "rx (deg)", "ry (deg)", "rz (deg)"):
            table.add_column(column, justify="right")
        for k, v in enumerate(pose_vector_from_transform(plan.gripper2base)):
            table.add_row(str(k), *(f"{a * 1e3:.1f}" for a in v[:3]), *(f"{np.degrees(a):.1f}" for a in v[3:]))
        print_table(console, table)
        return yes or typer.confirm(question, default=False)

    return confirm


def station_printer(console):
    """``on_station(outcome)``: one line per station, with the reason when it is skipped."""

    def on_station(outcome) -> None:
        where = f"station {outcome.index} ({outcome.index + 1}/{outcome.total})"
        if outcome.ok:
            console.print(f"  {where}: {outcome.features} features, PnP RMS {outcome.rms_px:.2f} px")
        else:
            console.print(f"  {where} skipped: {outcome.reason}")

    return on_station


def resume_command(out: Path) -> str:
    """The command that carries on the session in ``out``, as the user can paste it."""
    return f"hecal handeye --resume --output {shlex.quote(str(out))}"


#: A session's log: what the drivers (their C++ libraries too) and hecal's own log said during each run.
LOG_FILE = "hecal.log"


@contextmanager
def driver_output_logged(out: Path):
    """For the length of a run, what the drivers print and hecal's log records go to a temporary
    file; afterwards they are appended to ``out/hecal.log`` (:func:`keep_log`).

    The stdout and stderr file descriptors themselves are redirected, not ``sys.stdout`` and
    ``sys.stderr``: a driver's C++ library (ur_rtde) writes straight to them, a line for every
    reconnection attempt. hecal's own output goes on to the terminal (:func:`_python_stdout_kept`),
    and the run's one-line error is printed after the descriptors are restored."""
    import logging
    import tempfile

    descriptor, path = tempfile.mkstemp(prefix="hecal-", suffix=".log")
    os.close(descriptor)
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger = logging.getLogger("hecal")
    logger.addHandler(handler)
    _python_stdout_kept()
    restores = [_redirect_descriptor(fd, path) for fd in (1, 2)]
    try:
        yield
    finally:
        for restore in restores:
            restore()
        logger.removeHandler(handler)
        handler.close()
        keep_log(Path(path), Path(out))


def _python_stdout_kept() -> None:
    """When ``sys.stdout`` writes to descriptor 1, move it onto a copy of that descriptor (the same
    terminal or pipe, line-buffered), so hecal's output and questions are still shown while
    descriptor 1 itself is redirected."""
    stream = sys.stdout
    try:
        if stream.fileno() != 1:
            return  # a test runner's stream, or already moved by an earlier run
    except (AttributeError, OSError, ValueError):
        return
    stream.flush()
    sys.stdout = open(os.dup(1), "w", buffering=1, encoding=stream.encoding, errors=stream.errors)  # noqa: SIM115


def _redirect_descriptor(fd: int, path: str):
    """Point file descriptor ``fd`` at the end of ``path``; returns the function that points it back."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(fd)
    target = os.open(path, os.O_WRONLY | os.O_APPEND)
    os.dup2(target, fd)
    os.close(target)

    def restore() -> None:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass  # a full disk under stdout is told by the command's own error handling
        os.dup2(saved, fd)
        os.close(saved)

    return restore


def keep_log(captured: Path, out: Path) -> None:
    """Append what the run logged (``captured``, then removed) to the session's ``out/hecal.log``;
    with no session in ``out`` (the run stopped before one was made) it goes back to stderr."""
    from hecal.acquisition.session import SESSION_FILE, utc_now

    text = captured.read_text(encoding="utf-8", errors="replace")
    captured.unlink()
    if not text:
        return
    if not (out / SESSION_FILE).is_file():
        sys.stderr.write(text)
        return
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(out / LOG_FILE, flags, 0o644)
    except OSError:
        sys.stderr.write(text)  # nothing is lost: the lines are shown where they would have gone
        return
    with os.fdopen(fd, "a", encoding="utf-8") as log:
        log.write(f"--- {utc_now()}: hecal {shlex.join(sys.argv[1:])}\n{text}")


class Terminated(KeyboardInterrupt):
    """SIGTERM during a run: it unwinds like Ctrl-C, so every device stops on the way out."""


def _terminate(signum, frame):
    raise Terminated()


@contextmanager
def signals_unwind():
    """For the block, SIGINT raises KeyboardInterrupt and SIGTERM :class:`Terminated` (in the main
    thread, the only one that may set handlers), so every device stops on the way out; the handlers
    before it come back after it.

    SIGINT raises here even when the parent started hecal with it ignored (a background job of a
    shell: Python then keeps it ignored and the arm went on moving), and SIGTERM unwinds the same way
    instead of ending the process with the arm in motion."""
    main = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)} if main else {}
    if main:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def stops_kept(out: Path):
    """Ctrl-C (exit 130), SIGTERM (exit 143) and a device that stops mid-run (its own exit code)
    become one line that says the finished stations are kept in ``out`` and prints the command that
    carries on (the signals unwind as :func:`signals_unwind` says)."""
    from hecal.acquisition.session import SESSION_FILE

    with signals_unwind():
        try:
            with driver_output_logged(out):
                yield
        except KeyboardInterrupt as exc:
            terminated = isinstance(exc, Terminated)
            what = "terminated (SIGTERM)" if terminated else "interrupted"
            if (Path(out) / SESSION_FILE).is_file():
                print_error(f"{what}: the arm was stopped; the finished stations are saved in {out}: carry on with "
                            f"{resume_command(out)}")
            else:
                print_error(f"{what} before the first station: nothing was recorded and no session was started in "
                            f"{out}")
            raise typer.Exit(143 if terminated else 130) from None
        except DriverOperationError as exc:
            if not (Path(out) / SESSION_FILE).is_file():
                raise
            log = Path(out) / LOG_FILE
            logged = f" (the drivers' own messages are in {log})" if log.is_file() else ""
            print_error(f"{exc}; the finished stations are saved in {out}: carry on with {resume_command(out)}{logged}")
            raise typer.Exit(exc.exit_code) from None
