"""``hecal plan``: plan stations, check a plan, show it, export it for the robot.

* ``hecal plan [--stations N] [--distance-m M] [--setup ...] [--device arm|pan-tilt] [--cell WORLD] -o PLAN.yaml``
  plans stations for a cell (default: the simulated dry-run world, ``hecal.cell.world.load_world()``)
  and prints the predicted accuracy, with a line at each stage of the planning as it goes;
  ``--accuracy 0.5mrad,0.5mm`` instead of ``--stations`` plans the fewest stations (6 to 40) whose
  predicted bound meets both;
* ``hecal plan check PLAN.yaml``: schema, reach, visibility, motion analysis, one line per problem;
* ``hecal plan show PLAN.yaml``: a table of the stations and a PNG of them around the target;
* ``hecal plan export PLAN.yaml --format csv|json|urscript``.

:func:`run_plan`, :func:`run_check`, :func:`run_export` are the plain functions behind them.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hecal.cli._app import ForceOption, Setup, SetupOption, Typer, app, renamed
from hecal.cli._cell import (
    GuessOption,
    IntrinsicsOption,
    LiveCameraOption,
    LiveRobotOption,
    MaxTravelOption,
    ProbeMaxDegOption,
    ProbeMaxMmOption,
    TargetOption,
    asker,
    from_command_line,
    max_view_angle_option,
    parse_pose_option,
    region_of,
    station_printer,
    stops_kept,
)
from hecal.cli._output import handle_errors, print_table, print_warning, stdout_console
from hecal.cli._quantities import ROTATION, TRANSLATION, quantity
from hecal.errors import BadInputError, BadInputFileError
from hecal.geometry.setups import EYE_IN_HAND

if TYPE_CHECKING:
    from hecal.planning.plans import Plan


class Device(str, Enum):
    arm = "arm"
    pan_tilt = "pan-tilt"


class ExportFormat(str, Enum):
    csv = "csv"
    json = "json"
    urscript = "urscript"


plan_app = Typer(
    help="Plan stations (hecal plan -o PLAN.yaml), check, show and export a plan.",
    invoke_without_command=True,
    no_args_is_help=False,
)
app.add_typer(plan_app, name="plan")


def parse_accuracy(text: str) -> tuple[float, float]:
    """``(rotation_rad, translation_m)`` of ``--accuracy`` text such as ``0.5mrad,0.5mm`` (units
    required, either order, both positive; :mod:`hecal.cli._quantities`)."""
    values: dict[str, float] = {}
    parts = [quantity(part) for part in str(text).split(",")]
    for number, kind, value in parts if len(parts) == 2 and None not in parts else []:
        if kind is None or kind in values or not number > 0:
            break
        values[kind] = value
    if len(values) != 2:
        raise BadInputError(f"--accuracy {text!r}: expected ROTATION,TRANSLATION with units, e.g. 0.5mrad,0.5mm "
                            "(units: mrad, rad, urad or deg; mm, m, cm or um)")
    return values[ROTATION], values[TRANSLATION]


def _world(cell):
    from hecal.cell.world import load_world

    return load_world(None if cell is None else cell)


def run_plan(
    output,
    stations: int = 12,
    distance_m: float = 0.4,
    setup: str = EYE_IN_HAND,
    device: str = "arm",
    cell=None,
    min_distance_m: float | None = None,
    max_distance_m: float | None = None,
    max_view_angle_deg: float | None = None,
    min_view_angle_deg: float | None = None,
    margin_px: float = 20.0,
    trials: int = 100,
    seed: int = 0,
    accuracy: tuple[float, float] | None = None,
    on_progress: Callable[[str], None] | None = None,
    max_stations: int | None = None,
    force: bool = False,
) -> Plan:
    """Plan ``stations`` stations for the cell ``cell`` (a world file; default the dry-run world),
    write them to ``output`` and return the plan (see :mod:`hecal.planning.optimiser`).

    ``accuracy`` ``(rotation_rad, translation_m)``: instead of ``stations``, the fewest stations
    (6 to ``max_stations``, default 40) whose predicted bound meets both
    (:func:`hecal.planning.optimiser.plan_for_accuracy`). ``on_progress`` gets a line at each stage.
    An existing ``output`` is replaced only with ``force`` (checked before anything is planned).
    """
    from hecal.cell.pantilt import PanTiltKinematics
    from hecal.fileio import check_output_path
    from hecal.planning.optimiser import (
        TRAVEL_JOINT_SPEED_RAD_S,
        Constraints,
        PlanRequest,
    )
    from hecal.planning.plans import make_plan, pan_tilt_constraints, save_plan
    from hecal.planning.views import PAN_TILT

    if not math.isfinite(distance_m) or distance_m <= 0:
        raise BadInputError(f"--distance-m {distance_m:g} must be a positive number")
    check_output_path(output, force, inputs=[cell])
    world = _world(cell)
    kind = "ptu" if device == PAN_TILT else "arm"
    x, y = world.geometry(setup, kind)
    overrides = {
        "margin_px": margin_px,
        "min_distance_m": min_distance_m if min_distance_m is not None else min(0.25, 0.75 * distance_m),
        "max_distance_m": max_distance_m if max_distance_m is not None else max(0.8, 1.5 * distance_m),
    }
    if kind == "ptu":  # the views are fixed by the unit's mounting: only the limits the user gives
        constraints = pan_tilt_constraints(world.pan_tilt, distance_m, math.radians(min_view_angle_deg or 0.0),
                                           math.radians(max_view_angle_deg or 75.0), **overrides)
        kinematics, joint_speed = PanTiltKinematics(world.pan_tilt), world.pan_tilt.speed_rad_s
    else:
        if max_view_angle_deg is not None:
            overrides["max_view_angle_rad"] = math.radians(max_view_angle_deg)
        if min_view_angle_deg is not None:
            overrides["min_view_angle_rad"] = math.radians(min_view_angle_deg)
        constraints = Constraints.for_robot(world.robot, **overrides)
        kinematics, joint_speed = None, TRAVEL_JOINT_SPEED_RAD_S
    request = PlanRequest(
        stations,
        setup,
        x,
        y,
        world.target,
        world.intrinsics(),
        constraints=constraints,
        distance_m=distance_m,
        device=device,
        pan_tilt=kinematics,
        travel_joint_speed_rad_s=joint_speed,
    )
    plan = make_plan(request, monte_carlo_trials=trials, seed=seed, cell=world.source or "default world",
                     on_progress=on_progress, accuracy=accuracy, max_stations=max_stations)
    save_plan(output, plan)
    return plan


def probe_folder(output, probe_out=None) -> Path:
    """The session folder of a live plan's probe: ``probe_out``, else ``PLAN-probe`` beside ``output``."""
    return Path(probe_out) if probe_out is not None else Path(output).with_name(f"{Path(output).stem}-probe")


def run_live_plan(output, robot: str, camera: str, target=None, setup: str = EYE_IN_HAND, stations: int = 12,
                  accuracy: tuple[float, float] | None = None, intrinsics=None, guess=None, region=None,
                  probe_out=None, confirm=None, on_station=None, on_step=None, force: bool = False):
    """Plan on a live cell from where the arm stands: only the probe moves (after ``confirm``).

    The probe is recorded as a session in ``probe_out`` (default: ``PLAN-probe`` beside the plan
    file), with the plan made for this cell (``plan.json``), so ``hecal handeye --resume`` there
    carries on into the calibration; the plan is written to ``output`` relative to the target
    (schema 3), so it also runs on another cell; an existing ``output`` only with ``force``
    (checked before anything moves). Returns the run (:class:`hecal.jobs.handeye.HandeyeRun`,
    ``run.plan`` the plan).
    """
    from hecal.fileio import check_output_path
    from hecal.jobs.handeye import run_handeye
    from hecal.planning.plans import save_plan

    output = check_output_path(output, force, inputs=[target, intrinsics])
    probe_out = probe_folder(output, probe_out)
    run = run_handeye(probe_out, robot=robot, camera=camera, setup=setup, stations=stations, accuracy=accuracy,
                      target=target, intrinsics=intrinsics, guess=guess, region=region, confirm=confirm,
                      on_station=on_station, on_step=on_step, plan_only=True)
    save_plan(output, run.plan)
    return run


def run_check(path, cell=None):
    """:func:`hecal.planning.plans.check_plan` against the cell ``cell`` (default: the dry-run world)."""
    from hecal.planning.plans import check_plan

    return check_plan(path, _world(cell))


def run_export(
    path, fmt: str, output=None, speed_m_s: float = 0.1, accel_m_s2: float = 0.3, pause_s: float = 1.0,
    session=None, force: bool = False, cell=None, tcp=None, on_note: Callable[[str], None] | None = None,
) -> str:
    """The plan in ``fmt``; written to ``output`` when given (never over the plan; over an existing
    file only with ``force``). A relative plan is anchored first (:func:`anchored_for_export`): by
    ``session``, a session folder recorded on the cell, else where ``cell`` puts the target, else on
    the estimate it carries (``on_note`` is told so). ``tcp`` (a ``(4, 4)`` flange-to-TCP transform):
    the URScript sets it; without it the program keeps the pendant's TCP.

    The plan is checked first, as ``hecal plan check`` does against ``cell`` (a world file; default
    the dry-run world): a plan the check refuses is never exported, so no motion program holds a
    station out of reach, below the floor, out of view or in a motion set that cannot determine X.
    """
    from hecal.fileio import check_output_path
    from hecal.planning.plans import export_plan, load_plan

    if output is not None:
        check_output_path(output, force, inputs=[path, cell, session])
    plan = anchored_for_export(load_plan(path), session, cell, path, on_note)
    refuse_unchecked(plan, path, cell)
    text = export_plan(plan, fmt, speed_m_s, accel_m_s2, pause_s, tcp)
    if output is not None:
        try:
            Path(output).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise BadInputFileError(f"{output}: cannot write it ({exc.strerror or exc})") from None
    return text


def anchored_for_export(plan: Plan, session=None, cell=None, path="PLAN",
                        on_note: Callable[[str], None] | None = None) -> Plan:
    """``plan`` with flange poses: a relative plan anchored on the start of ``session``
    (:func:`anchor_from_session`), else where the world file ``cell`` puts the target (eye-in-hand)
    or camera, else where the estimate the plan carries puts them, which ``on_note`` hears of."""
    from hecal.planning.plans import anchored_on_estimate, anchored_to_world

    if session is not None:
        return anchor_from_session(plan, session)
    if not plan.relative:
        return plan
    if cell is not None:
        return anchored_to_world(plan, _world(cell))
    if on_note is not None:
        what = "target" if plan.setup == EYE_IN_HAND else "camera"
        made = plan.made_for.get("cell", "the cell it was made for")
        on_note(f"{path} is relative to the target: anchored where its estimate puts the {what} ({made}); for "
                f"another cell give --session DIR (a session recorded there) or --cell WORLD")
    return anchored_on_estimate(plan)


def refuse_unchecked(plan: Plan, path, cell=None) -> None:
    """A one-line :class:`BadInputError` when :func:`check_plan` finds a problem in ``plan`` (read
    from ``path``) against the cell ``cell``, naming the first and the command that lists them all."""
    from hecal.planning.plans import check_plan

    if plan.relative:
        return  # nothing to check until anchored; export_plan says how to anchor it
    report = check_plan(plan, _world(cell))
    if report.problems:
        where = "" if cell is None else f" --cell {cell}"
        more = f" (and {len(report.problems) - 1} more)" if len(report.problems) > 1 else ""
        raise BadInputError(f"{path}: the plan check refuses it, so it is not exported: {report.problems[0]}{more}; "
                            f"see every problem with hecal plan check {path}{where}")


def anchor_from_session(plan: Plan, directory) -> Plan:
    """``plan`` anchored to the cell of the session in ``directory``: its first measured station is
    the anchor (a flange pose and the target seen there), and its solved X, when it has one
    (result.json), replaces the plan's estimate."""
    import numpy as np

    from hecal.acquisition.session import Session
    from hecal.fileio import read_json_file
    from hecal.planning.plans import anchor_plan

    if not plan.relative:
        raise BadInputError("the plan holds flange poses already (schema version 2): export it without --session")
    with Session.open(directory, readonly=True) as session:
        pairs = session.pose_pairs()
        solved = session.directory / "result.json"
        result = read_json_file(solved, "a hecal result (JSON)", "solve the session again",
                                advice=": solve the session again") if solved.is_file() else None
        if session.metadata.get("setup") != plan.setup:
            raise BadInputError(f"{directory} is an {session.metadata.get('setup')} session and the plan is "
                                f"{plan.setup}: give a session of the same setup")
    x = np.asarray(result["transform"], dtype=float) if result and "transform" in result else None
    fixed = np.asarray(result["fixed_transform"]["transform"], dtype=float) if result and "fixed_transform" in result \
        else None
    return anchor_plan(plan, pairs.gripper2base[0], pairs.target2cam[0],
                       hand_eye=x if plan.setup == "eye-in-hand" else None,
                       fixed=fixed if plan.setup == "eye-to-hand" else None)


def _print_prediction(console, plan: Plan, predicted: dict | None = None, travel: bool = True) -> None:
    """The prediction (``predicted``, default the plan's own) and, with ``travel``, the travel time."""
    p = (plan.predicted if predicted is None else predicted) or {}
    if "bound_rotation_rad" in p:
        ring = (f" (starting ring: {p['start_ring_bound_rotation_rad'] * 1e3:.3f} mrad, "
                f"{p['start_ring_bound_translation_m'] * 1e3:.3f} mm)") if "start_ring_bound_rotation_rad" in p else ""
        arm = (f", the {p['arm_parameters_of'].upper()}'s kinematic parameters estimated with it"
               if p.get("arm_parameters_of") else "")
        console.print(
            f"predicted accuracy of {plan.made_for.get('frames', ['X'])[0]} (Cramer-Rao bound of the noise model"
            f"{arm}): {p['bound_rotation_rad'] * 1e3:.3f} mrad, {p['bound_translation_m'] * 1e3:.3f} mm{ring}"
        )
    mc = p.get("monte_carlo")
    if mc:
        console.print(
            f"Monte Carlo ({mc['trials']} noisy solves, method {mc['method']}): RMS "
            f"{mc['rms_rotation_rad'] * 1e3:.3f} mrad, {mc['rms_translation_m'] * 1e3:.3f} mm"
            + (f" ({mc['failed']} failed)" if mc["failed"] else "")
        )
    if "verdict" in p:
        console.print(f"motion analysis: {p['message']}")
    for line in p.get("cannot_determine", []):
        print_warning(line, console, label="two joints")
    if plan.travel and travel:
        t = plan.travel
        console.print(
            f"travel: {t['time_s']:.1f} s ({t['translation_m']:.2f} m, {math.degrees(t['rotation_rad']):.0f} deg)"
            + (f", {t['unordered_time_s']:.1f} s before ordering" if "unordered_time_s" in t else "")
        )


@plan_app.callback()
@handle_errors
def plan_command(
    ctx: typer.Context,
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="Plan YAML to write.")
    ] = None,
    stations: Annotated[
        int, typer.Option("--stations", "-n", help="Number of stations.")
    ] = 12,
    accuracy: Annotated[
        str | None,
        typer.Option(
            "--accuracy",
            help="Plan the fewest stations (6 to 40) whose predicted accuracy meets both targets, "
            "e.g. 0.5mrad,0.5mm (units required); instead of --stations.",
        ),
    ] = None,
    distance: Annotated[
        float, typer.Option(*renamed("--distance-m", old=("--distance",)), help="Camera-target distance to start "
                            "from (m).", show_default=True)
    ] = 0.4,
    setup: SetupOption = Setup.eye_in_hand,
    device: Annotated[Device, typer.Option("--device", help="arm (6 joints) or pan-tilt (2 joints).")] = Device.arm,
    cell: Annotated[
        Path | None,
        typer.Option(
            "--cell", help="World file of the cell.", show_default="the simulated dry-run world"
        ),
    ] = None,
    min_distance: Annotated[
        float | None, typer.Option(*renamed("--min-distance-m", old=("--min-distance",)),
                                   help="Closest camera-target distance (m).", show_default="0.75 x --distance-m, "
                                   "at most 0.25")
    ] = None,
    max_distance: Annotated[
        float | None, typer.Option(*renamed("--max-distance-m", old=("--max-distance",)),
                                   help="Farthest camera-target distance (m).",
                                   show_default="1.5 x --distance-m, at least 0.8")
    ] = None,
    max_view_angle: max_view_angle_option(
        "On the world file (--cell), the arm's or pan-tilt unit's limit; on a live cell (--robot), the located "
        "plan's, 15 to 85.", "45 for an arm, 75 for a pan-tilt unit, 40 on a live cell") = None,
    margin: Annotated[
        float, typer.Option(*renamed("--margin-px", old=("--margin",)),
                            help="Target corners this far inside the image (px).", show_default=True)
    ] = 20.0,
    trials: Annotated[int, typer.Option("--trials", help="Monte Carlo solves of the prediction (0: none).")] = 100,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the Monte Carlo.")] = 0,
    force: ForceOption = False,
    robot: LiveRobotOption = None,
    camera: LiveCameraOption = None,
    target_spec: TargetOption = None,
    intrinsics: IntrinsicsOption = None,
    guess: GuessOption = None,
    max_travel_m: MaxTravelOption = None,
    probe_max_deg: ProbeMaxDegOption = 10.0,
    probe_max_mm: ProbeMaxMmOption = 30.0,
    probe_out: Annotated[
        Path | None, typer.Option("--probe-out", help="With --robot: the session folder of the probe.",
                                  show_default="PLAN-probe beside the plan")
    ] = None,
    yes: Annotated[bool, typer.Option("--yes", help="With --robot: move the probe without asking.")] = False,
) -> None:
    """Plan stations for a cell and predict the accuracy before anything moves; with --robot and
    --camera, on the live cell from where the arm stands (only the probe moves, after a yes)."""
    if ctx.invoked_subcommand is not None:
        return
    if output is None:
        raise BadInputError("give -o PLAN.yaml (the plan file to write), or a command: check, show, export")
    if accuracy is not None and from_command_line(ctx, "stations"):
        raise BadInputError("give --stations N or --accuracy ROTATION,TRANSLATION, not both")
    if accuracy is None:
        from hecal.planning.optimiser import check_station_count

        check_station_count(stations)  # before the world is read or anything is planned
    target = parse_accuracy(accuracy) if accuracy is not None else None
    console = stdout_console()
    if robot is not None or camera is not None:
        _plan_live(console, output, robot, camera, target_spec, setup.value, stations, target, intrinsics, guess,
                   region_of({}, max_travel_m, max_view_angle, probe_max_deg, probe_max_mm), probe_out, yes, force)
        return
    plan = run_plan(
        output,
        stations,
        distance,
        setup.value,
        device.value,
        cell,
        min_distance,
        max_distance,
        max_view_angle,
        None,
        margin,
        trials,
        seed,
        accuracy=target,
        on_progress=lambda line: console.print(line, markup=False),
        force=force,
    )
    if target is not None:
        console.print(
            f"{len(plan)} stations: the fewest whose predicted accuracy meets {target[0] * 1e3:.3g} mrad, "
            f"{target[1] * 1e3:.3g} mm",
            markup=False,
        )
    console.print(f"wrote {len(plan)} stations ({plan.setup}, {plan.device}) to {output}")
    _print_prediction(console, plan)
    console.print(f"check it: hecal plan check {output}; show it: hecal plan show {output}")


def _plan_live(console, output: Path, robot, camera, target_spec, setup, stations, accuracy, intrinsics, guess,
               region, probe_out, yes, force) -> None:
    if robot is None or camera is None:
        raise BadInputError("planning on a live cell needs both --robot URI and --camera URI")
    guess_x = parse_pose_option(guess, "--guess") if guess is not None else None
    with stops_kept(probe_folder(output, probe_out)):
        run = run_live_plan(output, robot, camera, target_spec, setup, stations, accuracy,
                            intrinsics, guess_x, region, probe_out, asker(console, yes), station_printer(console),
                            lambda line: console.print(line, markup=False), force)
    folder = shlex.quote(str(run.session_dir))
    kind = "relative to the target" if run.plan.travels else "flange poses of this unit"
    console.print(f"wrote {len(run.plan)} stations ({run.plan.setup}, {kind}) to {output}, made from "
                  f"the probe in {run.session_dir}; nothing but the probe moved", markup=False)
    _print_prediction(console, run.plan)
    console.print(f"calibrate with it here: hecal handeye --resume --output {folder}; on another cell: hecal handeye "
                  f"--robot URI --camera URI --target SPEC --plan {shlex.quote(str(output))}; a robot program: "
                  f"hecal plan export {shlex.quote(str(output))} --session {folder} -f urscript", markup=False)


@plan_app.command("check")
@handle_errors
def check_command(
    plan: Annotated[Path, typer.Argument(help="Plan YAML.")],
    cell: Annotated[
        Path | None,
        typer.Option("--cell", help="World file of the cell.", show_default="the dry-run world"),
    ] = None,
) -> None:
    """Check a plan: schema, reach, the target in view, the motions; one line per problem."""
    report = run_check(plan, cell)
    console = stdout_console()
    for line in report.problems:
        console.print(line, markup=False)
    if report.problems:
        console.print(f"{plan}: {len(report.problems)} problem(s)", markup=False)
        raise typer.Exit(2)
    console.print(f"{plan}: OK ({'; '.join(report.notes)})", markup=False)


@plan_app.command("show")
@handle_errors
def show_command(
    plan: Annotated[Path, typer.Argument(help="Plan YAML.")],
    png: Annotated[
        Path | None,
        typer.Option(*renamed("--output", "-o", old=("--png",)), help="Picture to write (PNG).",
                     show_default="PLAN.png beside the plan"),
    ] = None,
    force: ForceOption = False,
) -> None:
    """Print the stations as a table and draw them around the target (PNG)."""
    import numpy as np
    from rich.table import Table

    from hecal.fileio import check_output_path
    from hecal.geometry.se3 import pose_vector_from_transform
    from hecal.planning.plans import current_prediction, load_plan, plan_figure, png_path

    picture = png_path(check_output_path(png or Path(plan).with_suffix(".png"), force, inputs=[plan]))
    loaded = load_plan(plan)
    console = stdout_console()
    frame = "camera pose in the target frame (the plan is relative to the target)" if loaded.relative \
        else "flange pose in the base"
    table = Table(title=f"{plan}: {len(loaded)} stations ({loaded.setup}, {loaded.device}), {frame}",
                  title_justify="left")
    columns = ["station", "name", "x (mm)", "y (mm)", "z (mm)", "rx (deg)", "ry (deg)", "rz (deg)"]
    views = np.all(np.isfinite(loaded.cam2target))
    if views:
        columns += ["distance (mm)", "view angle (deg)"]
    if loaded.joints_rad is not None:
        columns += ["joints (deg)"]
    for column in columns:
        table.add_column(column, justify="right")
    from hecal.planning.views import view_geometry

    distance, angle = view_geometry(loaded.cam2target) if views else (None, None)
    shown = loaded.cam2target if loaded.relative else loaded.gripper2base
    for k, (name, v) in enumerate(zip(loaded.station_names, pose_vector_from_transform(shown))):
        row = [str(k), str(name), *(f"{a * 1e3:.1f}" for a in v[:3]), *(f"{np.degrees(a):.1f}" for a in v[3:])]
        if views:
            row += [f"{distance[k] * 1e3:.0f}", f"{np.degrees(angle[k]):.1f}"]
        if loaded.joints_rad is not None:
            row += [", ".join(f"{np.degrees(j):.1f}" for j in loaded.joints_rad[k])]
        table.add_row(*row)
    print_table(console, table)
    prediction = current_prediction(loaded)
    stale = prediction is not None and prediction.stale
    _print_prediction(console, loaded, prediction.values if prediction else None, travel=not stale)
    if stale:
        old = prediction.stored
        print_warning(
            f"{plan} was edited after it was planned: its stored prediction ({old['bound_rotation_rad'] * 1e3:.3f} "
            f"mrad, {old['bound_translation_m'] * 1e3:.3f} mm, verdict {old.get('verdict')}, with its Monte Carlo and "
            "travel) was for other stations; the bound and motion analysis above are recomputed for the stations in "
            "the file; plan again (hecal plan -o PLAN.yaml) for a new Monte Carlo and travel time",
            console, label="stale")
    picture = plan_figure(loaded, picture)
    console.print(f"picture written to {picture}")


@plan_app.command("export")
@handle_errors
def export_command(
    plan: Annotated[Path, typer.Argument(help="Plan YAML.")],
    fmt: Annotated[ExportFormat, typer.Option("--format", "-f", help="csv, json or urscript.")] = ExportFormat.csv,
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="File to write.", show_default="stdout")
    ] = None,
    speed: Annotated[
        float, typer.Option(*renamed("--speed-m-s", old=("--speed",)), help="URScript movel speed (m/s, capped).",
                            show_default=True)
    ] = 0.1,
    accel: Annotated[
        float, typer.Option(*renamed("--accel-m-s2", old=("--accel",)),
                            help="URScript movel acceleration (m/s^2, capped).", show_default=True)
    ] = 0.3,
    pause: Annotated[
        float, typer.Option(*renamed("--pause-s", old=("--pause",)), help="URScript pause at each station (s).",
                            show_default=True)
    ] = 1.0,
    session: Annotated[
        Path | None, typer.Option("--session", help="A session folder recorded on the cell: anchors a plan that is "
                                  "relative to the target on its start.",
                                  show_default="--cell's target, else the plan's estimate")
    ] = None,
    tcp: Annotated[
        str | None, typer.Option("--tcp", help="URScript: set this TCP (flange to TCP) as x,y,z,rx,ry,rz, each number "
                                 "with its unit, e.g. 0mm,0mm,150mm,0deg,0deg,0deg (without units: m and rad).",
                                 show_default="the pendant's, kept")
    ] = None,
    cell: Annotated[
        Path | None,
        typer.Option("--cell", help="World file of the cell the plan is checked against first.",
                     show_default="the dry-run world"),
    ] = None,
    force: ForceOption = False,
) -> None:
    """Export a plan that passes the plan check: CSV of UR pose vectors, JSON, or a URScript program;
    a plan relative to the target is anchored on --session, --cell, or the estimate it carries."""
    tcp_pose = parse_pose_option(tcp, "--tcp") if tcp is not None else None
    text = run_export(plan, fmt.value, output, speed, accel, pause, session, force, cell, tcp_pose,
                      on_note=lambda line: print_warning(line, label="anchor"))
    if output is None:
        typer.echo(text, nl=False)
    else:
        stdout_console().print(f"wrote {fmt.value} to {output}", markup=False)
