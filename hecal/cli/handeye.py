"""``hecal handeye``: the whole job on a cell, or on the simulated one with ``--dry-run``."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from hecal.acquisition.session import SESSION_FILE
from hecal.cli._app import Method, Setup, SetupOption, app
from hecal.cli._output import handle_errors, print_error, print_warning, stdout_console
from hecal.errors import BadInputError, DriverOperationError
from hecal.geometry.se3 import pose_vector_from_transform, transform_from_pose_vector
from hecal.jobs.handeye import MOVE_QUESTION, load_cell_file, run_handeye
from hecal.jobs.locate import DEFAULT_MAX_TILT_RAD, DEFAULT_MAX_TRAVEL_M, Region


def render_run(console, result: dict, session_dir) -> None:
    """The people's summary of a hand-eye run (result.json has everything)."""
    x = np.asarray(result["transform"])
    console.print(
        f"[bold]{result['frames']}[/bold] ({result['setup']}, method {result['method']}, "
        f"{len(result['stations_used'])} stations used)"
    )
    table = Table(box=None, show_header=False, pad_edge=False)
    for _ in range(4):
        table.add_column(justify="right")
    for row in x:
        table.add_row(*(f"{v:.6f}" for v in row))
    console.print(table)
    q = result["quaternion_xyzw"]
    t = np.asarray(result["translation_m"]) * 1e3
    console.print(f"quaternion (x, y, z, w): ({q[0]:.6f}, {q[1]:.6f}, {q[2]:.6f}, {q[3]:.6f})")
    console.print(f"translation (mm): ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f})")
    v = result.get("verification", {})
    if "rms_rotation_mrad" in v:
        console.print(
            f"verification: solved on {len(v['stations_solved_on'])} stations, predicted the camera pose at "
            f"{len(v['stations_predicted'])} held-out ones: RMS {v['rms_rotation_mrad']:.2f} mrad, "
            f"{v['rms_translation_mm']:.2f} mm "
            f"(max {v['max_rotation_mrad']:.2f} mrad, {v['max_translation_mm']:.2f} mm)"
        )
    elif "error" in v:
        print_warning(f"verification: {v['error']}", console)
    if "error" in result:
        e = result["error"]
        console.print(
            f"dry-run error against the simulated truth: {e['rotation_mrad']:.3f} mrad, {e['translation_mm']:.3f} mm"
        )
    for k, reason in result.get("stations_failed", {}).items():
        print_warning(f"station {k} skipped: {reason}", console)
    for warning in result.get("warnings", []):
        print_warning(warning, console)
    console.print(f"verdict: {result['analysis']['message']}")
    console.print(f"result written to {Path(session_dir) / 'result.json'}")


@app.command("handeye")
@handle_errors
def handeye_command(
    ctx: typer.Context,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Simulated arm and camera on the default world.")] = False,
    robot: Annotated[
        str | None, typer.Option("--robot", envvar="HECAL_ROBOT", help="Arm URI, e.g. ur://192.168.1.10")
    ] = None,
    camera: Annotated[
        str | None, typer.Option("--camera", envvar="HECAL_CAMERA", help="Camera URI, e.g. oak://")
    ] = None,
    stations: Annotated[int, typer.Option("--stations", "-n", help="Stations in the default plan.")] = 12,
    setup: SetupOption = Setup.eye_in_hand,
    out: Annotated[Path, typer.Option("--out", "-o", help="Session folder to write.")] = Path("hecal-session"),
    resume: Annotated[bool, typer.Option("--resume", help="Carry on the session in --out.")] = False,
    force: Annotated[
        bool, typer.Option("--force", help="With --resume: carry on a session whose frames or records are damaged "
                           "(frames without a record are moved aside, never overwritten).")
    ] = False,
    method: Annotated[Method, typer.Option("--method", "-m", help="Solver.")] = Method("ml"),
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated cell (dry-run).")] = 0,
    yes: Annotated[bool, typer.Option("--yes", help="Move the real arm without asking.")] = False,
    plan: Annotated[
        Path | None, typer.Option("--plan", help="Plan YAML (stations to visit).", show_default=False)
    ] = None,
    target: Annotated[Path | None, typer.Option("--target", help="Target spec YAML.", show_default=False)] = None,
    intrinsics: Annotated[
        Path | None, typer.Option("--intrinsics", help="Intrinsics file overriding the camera's.", show_default=False)
    ] = None,
    cell: Annotated[
        Path | None,
        typer.Option("--cell", help="Cell YAML with robot, camera, setup, stations, plan, target, intrinsics, out, "
                     "workspace_min_m, workspace_max_m, floor_z_m (flags override it).", show_default=False),
    ] = None,
    guess: Annotated[
        str | None,
        typer.Option("--guess", help="Rough X as x,y,z,rx,ry,rz (m, rad; cam2gripper, or cam2base eye-to-hand, e.g. "
                     "from CAD): replaces the probe's translations.", show_default=False),
    ] = None,
    max_travel_m: Annotated[
        float | None, typer.Option("--max-travel-m", help="Without --plan: how far (m) the planned flange may go "
                                   "from the start, per axis.", show_default=False)
    ] = None,
    max_tilt_deg: Annotated[
        float | None, typer.Option("--max-tilt-deg", help="Without --plan: the largest view angle of a planned "
                                   "station (deg from face-on).", show_default=False)
    ] = None,
    probe_max_deg: Annotated[
        float, typer.Option("--probe-max-deg", help="The probe's largest rotation from the start (deg, at most 10).")
    ] = 10.0,
    probe_max_mm: Annotated[
        float, typer.Option("--probe-max-mm", help="The probe's largest flange travel from the start (mm, at most 30).")
    ] = 30.0,
) -> None:
    """Calibrate end to end: plan, move, capture, detect, solve, verify; --dry-run needs no hardware."""
    console = stdout_console()
    given = load_cell_file(cell) if cell is not None else {}
    explicit = {k for k in ("stations", "setup", "out", "method") if _from_command_line(ctx, k)}
    robot = robot or given.get("robot")
    camera = camera or given.get("camera")
    plan = plan or given.get("plan")
    target = target or given.get("target")
    intrinsics = intrinsics or given.get("intrinsics")
    stations = stations if "stations" in explicit else int(given.get("stations", stations))
    setup_name = setup.value if "setup" in explicit else given.get("setup", setup.value)
    out = out if "out" in explicit else Path(given.get("out", out))
    method_name = method.value if "method" in explicit else given.get("method", method.value)

    region = Region(
        max_travel_m=float(max_travel_m if max_travel_m is not None
                           else given.get("max_travel_m", DEFAULT_MAX_TRAVEL_M)),
        max_tilt_rad=np.radians(float(max_tilt_deg if max_tilt_deg is not None
                                      else given.get("max_tilt_deg", np.degrees(DEFAULT_MAX_TILT_RAD)))),
        workspace_min_m=tuple(given["workspace_min_m"]) if "workspace_min_m" in given else None,
        workspace_max_m=tuple(given["workspace_max_m"]) if "workspace_max_m" in given else None,
        floor_z_m=given.get("floor_z_m"),
        probe_rotation_rad=np.radians(probe_max_deg), probe_translation_m=probe_max_mm * 1e-3,
    )
    guess_x = parse_pose_option(guess, "--guess") if guess is not None else None

    def confirm(plan, question: str = MOVE_QUESTION) -> bool:
        what = f"plan: {len(plan)} stations" if question == MOVE_QUESTION else "probe: around the start"
        table = Table(title=f"{what} (flange pose in the base)", title_justify="left")
        for column in ("station", "x (mm)", "y (mm)", "z (mm)", "rx (deg)", "ry (deg)", "rz (deg)"):
            table.add_column(column, justify="right")
        for k, v in enumerate(pose_vector_from_transform(plan.gripper2base)):
            table.add_row(str(k), *(f"{a * 1e3:.1f}" for a in v[:3]), *(f"{np.degrees(a):.1f}" for a in v[3:]))
        console.print(table)
        return yes or typer.confirm(question, default=False)

    def on_step(line: str) -> None:
        console.print(line)

    def on_station(outcome) -> None:
        where = f"station {outcome.index} ({outcome.index + 1}/{outcome.total})"
        if outcome.ok:
            console.print(f"  {where}: {outcome.features} features, PnP RMS {outcome.rms_px:.2f} px")
        else:
            console.print(f"  {where} skipped: {outcome.reason}")

    try:
        run = run_handeye(
            out, robot=robot, camera=camera, setup=setup_name, stations=stations, dry_run=dry_run,
            resume=resume, method=method_name, seed=seed, confirm=confirm, on_station=on_station,
            on_step=on_step, plan=plan, target=target, intrinsics=intrinsics, guess=guess_x, region=region,
            force=force,
        )
    except KeyboardInterrupt:
        print_error(f"interrupted: the arm was stopped; the finished stations are saved in {out}: "
                    f"carry on with {resume_command(out)}")
        raise typer.Exit(130) from None
    except DriverOperationError as exc:
        if not (out / SESSION_FILE).is_file():
            raise
        print_error(f"{exc}; the finished stations are saved in {out}: carry on with {resume_command(out)}")
        raise typer.Exit(exc.exit_code) from None
    for warning in run.warnings:
        print_warning(warning, console)
    render_run(console, run.result, run.session_dir)


def parse_pose_option(text: str, flag: str) -> np.ndarray:
    """``x,y,z,rx,ry,rz`` (m, rad) as a ``(4, 4)`` transform; one line saying what to give otherwise."""
    try:
        values = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not np.all(np.isfinite(values)):
        raise BadInputError(f"{flag} {text!r}: give six numbers x,y,z,rx,ry,rz (metres, then a rotation vector in "
                            "radians), e.g. 0.05,-0.02,0.04,0,0,1.57")
    if np.linalg.norm(values[:3]) > 2.0:
        raise BadInputError(f"{flag}: a translation of {np.linalg.norm(values[:3]):.1f} m: give metres, not mm")
    return transform_from_pose_vector(np.asarray(values))


def resume_command(out: Path) -> str:
    """The command that carries on the session in ``out``, as the user can paste it."""
    return f"hecal handeye --resume --out {shlex.quote(str(out))}"


def _from_command_line(ctx: typer.Context, name: str) -> bool:
    """Whether option ``name`` was given on the command line (so it overrides the cell file)."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"
