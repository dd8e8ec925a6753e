"""``hecal solve``: the hand-eye transform from a pose-pair file.

:func:`run_solve` is the plain function behind the command; it returns the
:class:`~hecal.calibrate.CalibrationResult`. Python users call it (or :func:`hecal.calibrate`)
directly::

    from hecal.cli.solve import run_solve
    result = run_solve("poses.csv", setup="eye-to-hand")
    cam2base = result.transform
"""

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from hecal.calibrate import CalibrationResult, calibrate
from hecal.cli._app import (
    FormatOption,
    JsonOption,
    Method,
    PoseFormat,
    PosesArgument,
    Setup,
    SetupOption,
    Units,
    UnitsOption,
    app,
)
from hecal.cli._output import (
    dumps_json,
    handle_errors,
    print_warning,
    stdout_console,
    write_data_file,
)
from hecal.cli._poses import load_poses
from hecal.errors import BadInputError, HecalError
from hecal.motions import EYE_IN_HAND, EYE_TO_HAND
from hecal.noise import NoiseModel
from hecal.posefiles import PosePairs
from hecal.se3 import rotvec_from_matrix

#: What the solved transform is, per frames name.
DESCRIPTIONS = {
    "cam2gripper": "the camera pose in the flange frame (maps camera points into the gripper frame)",
    "cam2base": "the camera pose in the robot base frame (maps camera points into the base frame)",
}
#: The other setup must fit this many times better before ``solve`` suggests it.
SETUP_HINT_RATIO = 5.0
#: ... and the asked setup must fit worse than this (median station residual, m).
SETUP_HINT_FLOOR_M = 1e-3


def run_solve(poses, format: str = "auto", units: str = "m", setup: str = EYE_IN_HAND,
              method: str = "ml", keep_outliers: bool = False, sigma=None) -> CalibrationResult:
    """Load pose pairs and solve AX = XB (what ``hecal solve`` prints).

    Args:
        poses: a pose file or directory (see :mod:`hecal.posefiles`), or :class:`PosePairs`.
        format, units: how to read the file (``load_pose_pairs``).
        setup: ``"eye-in-hand"`` (solves ``cam2gripper``) or ``"eye-to-hand"`` (``cam2base``).
        method: one of :data:`hecal.METHODS`.
        keep_outliers: solve on every station, even those that break the screw invariants.
        sigma: optional noise model for :func:`hecal.calibrate`.

    Raises:
        BadInputFileError, BadInputError: unreadable or implausible poses.
        DegenerateMotionError: the motions cannot determine the transform.
    """
    pairs = load_poses(poses, format, units)
    return calibrate(
        pairs.gripper2base, pairs.target2cam, setup=setup, method=method, sigma=sigma,
        reject_outliers=not keep_outliers, station_names=pairs.station_names,
    )


def parse_sigma(text: str | None) -> NoiseModel | None:
    """``--sigma`` ``"r_mrad,t_mm,r_mrad,t_mm"`` (robot, then camera) as a NoiseModel in SI units."""
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4:
        raise BadInputError(
            f"--sigma {text!r}: give four numbers, robot rotation (mrad), robot translation (mm), "
            "camera rotation (mrad), camera translation (mm), e.g. --sigma 1.5,0.13,1.5,0.08"
        )
    return NoiseModel(values[0] * 1e-3, values[1] * 1e-3, values[2] * 1e-3, values[3] * 1e-3)


def setup_hint(pairs: PosePairs, setup: str) -> str | None:
    """A hint when the poses fit the other setup far better (a wrong ``--setup``), else None.

    Both setups have the same rotation angles, so only the fit tells them apart: the median
    station residual of a quick closed-form solve (Tsai-Lenz) under each setup.
    """
    other = EYE_TO_HAND if setup == EYE_IN_HAND else EYE_IN_HAND
    residual = {}
    for name in (setup, other):
        try:
            quick = calibrate(pairs.gripper2base, pairs.target2cam, setup=name, method="tsai",
                              reject_outliers=False)
        except HecalError:
            return None
        residual[name] = float(np.median(quick.residual_translation_m))
    if residual[setup] > SETUP_HINT_FLOOR_M and residual[other] * SETUP_HINT_RATIO < residual[setup]:
        return (
            f"these poses fit {other} far better than {setup} (median station residual "
            f"{residual[other] * 1e3:.1f} mm against {residual[setup] * 1e3:.1f} mm): "
            f"did you mean --setup {other}?"
        )
    return None


def _vector(values, digits: int) -> str:
    return "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ")"


def render_result(console: Console, result: CalibrationResult, pairs: PosePairs) -> None:
    """The people's view of a result: transform, its parameterisations, residuals, verdict."""
    names = pairs.station_names
    x = result.transform
    console.print(Text.assemble((result.frames, "bold"), f": {DESCRIPTIONS.get(result.frames, '')}"))
    console.print(
        f"setup {result.setup}, method {result.method}, {len(result.stations_used)} of "
        f"{len(pairs)} stations used, from {pairs.source}"
    )
    matrix = Table(box=None, show_header=False, pad_edge=False, padding=(0, 1))
    for _ in range(4):
        matrix.add_column(justify="right")
    for row in x:
        matrix.add_row(*(f"{v:.6f}" for v in row))
    console.print("transform (4x4, row-major, translation column in m):")
    console.print(matrix)
    rotvec = rotvec_from_matrix(x[:3, :3])
    console.print(f"quaternion (x, y, z, w): {_vector(result.quaternion_xyzw, 6)}")
    console.print(f"translation (mm): {_vector(result.translation_m * 1e3, 2)}")
    console.print(
        f"rotation vector (deg): {_vector(np.degrees(rotvec), 3)}, "
        f"angle {np.degrees(np.linalg.norm(rotvec)):.3f} deg"
    )
    if result.covariance is not None:
        std = np.sqrt(np.clip(np.diag(result.covariance), 0.0, None))
        console.print(
            f"1-sigma uncertainty: rotation (mrad) {_vector(std[:3] * 1e3, 3)}, "
            f"translation (mm) {_vector(std[3:] * 1e3, 3)}"
        )
    if result.noise is not None:
        n = result.noise
        kind = "estimated" if result.noise_estimated else "given"
        console.print(
            f"noise ({kind}, RMS): robot {n.robot_rotation_rad * 1e3:.3f} mrad, "
            f"{n.robot_translation_m * 1e3:.3f} mm; camera {n.camera_rotation_rad * 1e3:.3f} mrad, "
            f"{n.camera_translation_m * 1e3:.3f} mm"
        )
    console.print(
        f"{result.fixed_frames} translation (mm): {_vector(result.fixed[:3, 3] * 1e3, 2)}"
    )

    table = Table(title="residuals: measured vs predicted target2cam",
                  title_justify="left")
    table.add_column("station")
    table.add_column("rotation (mrad)", justify="right")
    table.add_column("translation (mm)", justify="right")
    for i, r, t in zip(result.stations_used, result.residual_rotation_rad,
                       result.residual_translation_m, strict=True):
        table.add_row(str(names[i]), f"{r * 1e3:.3f}", f"{t * 1e3:.3f}")
    console.print(table)
    rms_r = np.sqrt(np.mean(result.residual_rotation_rad**2))
    rms_t = np.sqrt(np.mean(result.residual_translation_m**2))
    console.print(f"RMS residual: rotation {rms_r * 1e3:.3f} mrad, translation {rms_t * 1e3:.3f} mm")

    if result.stations_rejected:
        console.print(Text("rejected stations:", style="bold"))
        for i, reason in result.stations_rejected.items():
            console.print(Text(f"  {names[i]}: {reason}"))
    for warning in result.warnings:
        print_warning(warning, console)
    style = "green" if result.analysis.determined else "red"
    console.print(Text("verdict: ", style="bold") + Text(result.analysis.message, style=style))


@app.command("solve")
@handle_errors
def solve_command(
    poses: PosesArgument,
    format: FormatOption = PoseFormat.auto,
    units: UnitsOption = Units.m,
    setup: SetupOption = Setup.eye_in_hand,
    method: Annotated[
        Method,
        typer.Option("--method", "-m", help="Solver; ml refines the best closed form."),
    ] = Method("ml"),
    json_output: JsonOption = False,
    output: Annotated[
        Path | None,
        typer.Option("--output", "-o", help="Also write the result (JSON; YAML if .yaml/.yml).",
                     show_default=False),
    ] = None,
    keep_outliers: Annotated[
        bool,
        typer.Option("--keep-outliers", help="Solve on every station, even those that break "
                     "the screw invariants."),
    ] = False,
    sigma: Annotated[
        str | None,
        typer.Option("--sigma", help="Noise model for ml, four RMS values: robot rotation (mrad), "
                     "robot translation (mm), camera rotation (mrad), camera translation (mm), "
                     "e.g. 1.5,0.13,1.5,0.08; without it ml estimates the noise.",
                     show_default=False),
    ] = None,
) -> None:
    """Solve the hand-eye transform (AX = XB) from robot and target poses."""
    pairs = load_poses(poses, format.value, units.value)
    result = run_solve(pairs, setup=setup.value, method=method.value, keep_outliers=keep_outliers,
                       sigma=parse_sigma(sigma))
    data = result.to_dict(pairs.station_names)
    if output is not None:
        write_data_file(output, data)
    hint = setup_hint(pairs, setup.value)
    if json_output:
        typer.echo(dumps_json(data))
        if hint:
            print_warning(hint, label="hint")  # stderr: stdout stays one JSON object
        return
    console = stdout_console()
    render_result(console, result, pairs)
    if hint:
        print_warning(hint, console, label="hint")
    if output is not None:
        console.print(f"result written to {output}")
