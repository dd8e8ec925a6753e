"""``hecal analyze``: can these stations determine the hand-eye transform? (Chen 1991, Sec. 5)

:func:`run_analyze` is the plain function behind the command; it returns the
:class:`~hecal.calibration.analysis.MotionAnalysis`. The command exits 0 when the verdict is ``unique`` and
3 (:class:`~hecal.errors.DegenerateMotionError`'s code) otherwise, after printing the analysis.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from hecal.cli._app import (
    FormatOption,
    JsonOption,
    PoseFormat,
    PosesArgument,
    Setup,
    SetupOption,
    Units,
    UnitsOption,
    app,
)
from hecal.cli._output import dumps_json, handle_errors, print_warning, stdout_console
from hecal.errors import DegenerateMotionError
from hecal.geometry.setups import EYE_IN_HAND

if TYPE_CHECKING:
    from rich.console import Console

    from hecal.calibration.analysis import MotionAnalysis
    from hecal.calibration.posefiles import PosePairs


def run_analyze(poses, format: str = "auto", units: str = "m", setup: str = EYE_IN_HAND,
                sigma=None) -> MotionAnalysis:
    """Load pose pairs and run the motion analysis only (what ``hecal analyze`` prints).

    Args:
        poses: a session folder (``hecal handeye`` wrote it; it knows its own setup), a pose file or
            directory (see :mod:`hecal.calibration.posefiles`), or :class:`PosePairs`.
        format, units: how to read the file (``load_pose_pairs``).
        setup: ``"eye-in-hand"`` or ``"eye-to-hand"`` (a session folder's own setup wins).
        sigma: optional noise model (:class:`hecal.NoiseModel`).

    Raises:
        BadInputFileError, BadInputError: unreadable or implausible poses, too few stations.
    """
    from hecal.calibration.analysis import analyze
    from hecal.calibration.pipeline import check_stations

    pairs, setup = analysis_input(poses, format, units, setup)
    check_stations(pairs.gripper2base, pairs.target2cam)
    return analyze(pairs.gripper2base, pairs.target2cam, setup, sigma, pairs.station_names)


def analysis_input(poses, format: str = "auto", units: str = "m", setup: str = EYE_IN_HAND) -> tuple[PosePairs, str]:
    """The pose pairs to analyse and their setup: a session folder's ok stations and its own setup
    (read-only, as ``hecal solve DIR`` and ``hecal verify DIR`` take it), else the pose file's with ``setup``."""
    from hecal.acquisition.session import Session, is_session
    from hecal.cli._poses import load_poses

    if isinstance(poses, (str, Path)) and is_session(poses):
        with Session.open(poses, readonly=True) as session:
            return session.pose_pairs(), session.metadata.get("setup", setup)
    return load_poses(poses, format, units), setup


def analysis_dict(analysis: MotionAnalysis, pairs: PosePairs) -> dict:
    """``analysis.to_dict()`` with stations named, plus the setup and the source file."""
    names = pairs.station_names
    data = analysis.to_dict()
    data["setup"] = analysis.setup
    data["source"] = pairs.source
    data["stations"] = list(names)
    if analysis.determining_pair is not None:
        data["determining_pair"] = [[names[int(i)], names[int(j)]]
                                    for i, j in analysis.determining_pair]
    data["outliers"] = {names[i]: reason for i, reason in analysis.outliers.items()}
    return data


def render_analysis(console: Console, analysis: MotionAnalysis, pairs: PosePairs) -> None:
    import numpy as np
    from rich.text import Text

    names = pairs.station_names
    style = "green" if analysis.determined else "red"
    console.print(Text("verdict: ", style="bold") + Text(analysis.verdict, style=f"bold {style}"))
    console.print(Text(analysis.message, style=style))
    counts = ", ".join(f"{kind} {count}" for kind, count in analysis.counts().items())
    console.print(
        f"{len(pairs)} stations from {pairs.source} ({analysis.setup}): "
        f"{len(analysis.pairs)} motions analysed ({counts or 'none'}), robot side in the "
        f"{analysis.frame} frame"
    )
    line = f"axis separation: {np.degrees(analysis.axis_separation_rad):.2f} deg"
    if analysis.determining_pair is not None:
        (a, b), (c, d) = analysis.determining_pair
        if (a, b) != (c, d):
            line += f" (motions {names[a]}->{names[b]} and {names[c]}->{names[d]})"
    console.print(line)
    if analysis.free_direction is not None:
        v = np.where(np.abs(analysis.free_direction) < 5e-4, 0.0, analysis.free_direction)
        console.print(
            f"free direction of the translation ({analysis.frame} frame): "
            f"({v[0]:.3f}, {v[1]:.3f}, {v[2]:.3f})"
        )
    console.print(
        f"screw-invariant noise: rotation {analysis.noise_rotation_rad * 1e3:.3f} mrad, "
        f"translation {analysis.noise_translation_m * 1e3:.3f} mm"
    )
    if analysis.outliers:
        console.print(Text("outlier stations:", style="bold"))
        for i, reason in analysis.outliers.items():
            console.print(Text(f"  {names[i]}: {reason}"))
    else:
        console.print("outlier stations: none")
    for warning in analysis.warnings:
        print_warning(warning, console)


@app.command("analyze")
@handle_errors
def analyze_command(
    poses: PosesArgument,
    format: FormatOption = PoseFormat.auto,
    units: UnitsOption = Units.m,
    setup: SetupOption = Setup.eye_in_hand,
    json_output: JsonOption = False,
) -> None:
    """Check whether the motions determine the transform (exit 3 if not), without solving."""
    pairs, setup_name = analysis_input(poses, format.value, units.value, setup.value)
    analysis = run_analyze(pairs, setup=setup_name)
    if json_output:
        typer.echo(dumps_json(analysis_dict(analysis, pairs)))
    else:
        render_analysis(stdout_console(), analysis, pairs)
    if not analysis.determined:
        raise typer.Exit(DegenerateMotionError.exit_code)
