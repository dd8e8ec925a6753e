"""``hecal verify``: prove a calibration by predicting camera poses at stations it did not see.

:func:`run_verify` is the plain function behind the command; it returns the
:class:`~hecal.calibration.verify.Verification`. It takes a session folder (``hecal handeye`` wrote it: setup,
detections and intrinsics come from the folder, and the held-out reprojection errors are added) or a
pose-pair file::

    from hecal.cli.verify import run_verify
    report = run_verify("pose_samples.json", setup="eye-to-hand")
    report.holdout.rms_translation_mm, report.leave_one_out.outliers
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hecal.calibration.options import BOOTSTRAP_RESAMPLES, DEFAULT_FOLDS
from hecal.cli._app import (
    FormatOption,
    JsonOption,
    Method,
    PoseFormat,
    Setup,
    SetupOption,
    Units,
    UnitsOption,
    app,
)
from hecal.cli._output import dumps_json, handle_errors, print_warning, stdout_console, write_data_file
from hecal.cli.solve import SIGMA_HELP, parse_sigma
from hecal.errors import BadInputError
from hecal.geometry.setups import EYE_IN_HAND

if TYPE_CHECKING:
    from rich.console import Console

    from hecal.calibration.verify import Verification


def run_verify(source, format: str = "auto", units: str = "m", setup: str = EYE_IN_HAND, method: str | None = None,
               sigma=None, folds: int | None = DEFAULT_FOLDS, leave_one_out: bool = True,
               bootstrap: int = BOOTSTRAP_RESAMPLES, seed: int = 0, force: bool = False) -> Verification:
    """Verify a session folder or a pose-pair file (what ``hecal verify`` prints).

    Args:
        source: a session folder, a pose file or directory (:mod:`hecal.calibration.posefiles`), or :class:`PosePairs`.
        format, units, setup: how to read a pose file (a session folder knows its own setup).
        method: the solver (default: the session's, else ``ml``); sigma: optional noise model.
        folds: k of the k-fold cross-validation (None: none); leave_one_out: run it too.
        bootstrap: resamples of the bootstrap check (0: none); seed: its seed.
        force: verify pose pairs that do not fit together (a convention or units error,
            :func:`~hecal.calibration.mismatch.diagnose_mismatch`) anyway, the diagnosis in the warnings.

    Raises:
        BadInputError: unreadable input, or too few stations for any hold-out (the message says
            how many are needed).
        InconsistentPosesError: pose pairs no noise explains, unless ``force``.
    """
    from hecal.acquisition.session import is_session
    from hecal.calibration.mismatch import diagnose_mismatch, require_consistent
    from hecal.calibration.verify import verify_pose_pairs
    from hecal.cli._poses import load_poses
    from hecal.jobs.verify_folder import verify_session

    options = {"folds": folds, "leave_one_out": leave_one_out, "bootstrap": bootstrap, "seed": seed}
    if isinstance(source, (str, Path)) and is_session(source):
        report = verify_session(source, method, sigma, **options)
    else:
        pairs = load_poses(source, format, units)
        diagnosis = []
        require_consistent(diagnose_mismatch(pairs.gripper2base, pairs.target2cam, setup), force, diagnosis, "verify")
        report = verify_pose_pairs(pairs, setup, method or "ml", sigma, **options)
        report.warnings[:0] = diagnosis
    if report.holdout is None:
        raise BadInputError(f"cannot verify: {report.skipped['holdout']}")
    return report


def _f(value, digits: int = 2) -> str:
    import numpy as np

    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _vector(values, digits: int = 3) -> str:
    return "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ")"


def _ratio_line(h) -> str:
    """hecal's and Tsai & Lenz's predictions, each over the measured hold-out RMS."""
    ours = h.ratios_to_measured(h.predicted_rms_rotation_mrad, h.predicted_rms_translation_mm)
    text = (f"predicted / measured: hecal (first order, the held-out camera pose) {_f(ours['rotation'])} rotation, "
            f"{_f(ours['translation'])} translation")
    if h.tsai_lenz is not None:
        tl = h.tsai_lenz.to_dict()
        theirs = h.ratios_to_measured(tl["rotation_mrad"], tl["translation_mm"])
        text += (f"; Tsai & Lenz eqs. 29, 31 (the error of X alone) {_f(tl['rotation_mrad'])} mrad, "
                 f"{_f(tl['translation_mm'])} mm: {_f(theirs['rotation'])} rotation, {_f(theirs['translation'])} "
                 "translation")
    return text


def render_verification(console: Console, report: Verification) -> None:
    """The people's view of a verification: hold-out, table against N, cross-validation, uncertainty."""
    import numpy as np
    from rich.table import Table
    from rich.text import Text

    from hecal.cli._output import print_table

    names = report.station_names
    h = report.holdout
    with_px = h.reprojection_rms_px is not None
    table = Table(title=f"hold-out: solved on {len(h.train)} stations ({report.method}, {report.setup}), camera pose "
                        f"predicted from the robot pose alone at {len(h.test)}", title_justify="left")
    for column in ("station", "rotation (mrad)", "predicted (mrad)", "translation (mm)", "predicted (mm)"):
        table.add_column(column, justify="right")
    if with_px:
        table.add_column("reprojection (px)", justify="right")
    for k, i in enumerate(h.test):
        row = [str(names[i]), _f(h.rotation_mrad[k]), _f(h.predicted_rotation_mrad[k]), _f(h.translation_mm[k]),
               _f(h.predicted_translation_mm[k])]
        if with_px:
            row.append(_f(h.reprojection_rms_px[k]))
        table.add_row(*row)
    print_table(console, table)
    line = (f"hold-out RMS {_f(h.rms_rotation_mrad)} mrad, {_f(h.rms_translation_mm)} mm (max "
            f"{_f(float(h.rotation_mrad.max()))} mrad, {_f(float(h.translation_mm.max()))} mm); predicted "
            f"{_f(h.predicted_rms_rotation_mrad)} mrad, {_f(h.predicted_rms_translation_mm)} mm")
    if with_px:
        line += f"; reprojection RMS {_f(h.rms_reprojection_px)} px"
    console.print(line)
    console.print(_ratio_line(h))
    if h.noise is not None:
        n = h.noise
        kind = "estimated on the training stations" if h.noise_estimated else "given"
        console.print(f"prediction from the noise model ({kind}, RMS): robot {n.robot_rotation_rad * 1e3:.3f} mrad, "
                      f"{n.robot_translation_m * 1e3:.3f} mm; camera {n.camera_rotation_rad * 1e3:.3f} mrad, "
                      f"{n.camera_translation_m * 1e3:.3f} mm")

    if report.against_n is not None:
        table = Table(title="against N: calibrate on N stations spread over the run, verify on the rest "
                            "(Tsai & Lenz 1989, Sec. IV-B); RMS (max) and predicted RMS", title_justify="left")
        columns = ["N", "verified", "rotation (mrad)", "predicted (mrad)", "translation (mm)", "predicted (mm)"]
        px = any(r.rms_reprojection_px is not None for r in report.against_n)
        for column in columns + (["reprojection (px)"] if px else []):
            table.add_column(column, justify="right")
        for r in report.against_n:
            row = [str(r.n_train), f"{r.n_test} x {r.subsets}",
                   f"{_f(r.rms_rotation_mrad)} ({_f(r.max_rotation_mrad)})", _f(r.predicted_rms_rotation_mrad),
                   f"{_f(r.rms_translation_mm)} ({_f(r.max_translation_mm)})", _f(r.predicted_rms_translation_mm)]
            if px:
                row.append(_f(r.rms_reprojection_px))
            table.add_row(*row)
        print_table(console, table)
    else:
        console.print(Text(f"against N: {report.skipped.get('against_n')}", style="yellow"))

    for label, cv, key in (("k-fold", report.k_fold, "k_fold"), ("leave-one-out", report.leave_one_out,
                                                                  "leave_one_out")):
        if cv is None:
            if report.skipped.get(key) not in (None, "not asked for"):
                console.print(Text(f"{label}: {report.skipped[key]}", style="yellow"))
            continue
        text = (f"{label} ({len(cv.folds)} folds): RMS {_f(cv.rms_rotation_mrad)} mrad, {_f(cv.rms_translation_mm)} mm "
                f"(max {_f(float(np.nanmax(cv.rotation_mrad)))} mrad, {_f(float(np.nanmax(cv.translation_mm)))} mm); "
                f"predicted {_f(cv.predicted_rms_rotation_mrad)} mrad, {_f(cv.predicted_rms_translation_mm)} mm")
        if cv.reprojection_rms_px is not None:
            text += f"; reprojection RMS {_f(cv.rms_reprojection_px)} px"
        console.print(text)
        for fold, reason in cv.failed.items():
            print_warning(f"{label} fold {fold} not solved: {reason}", console)
    if report.leave_one_out is not None:
        console.print("outlier stations: " + (", ".join(names[i] for i in report.outliers) or "none"))
    for name, reason in report.rejected.items():
        console.print(Text(f"left out by the solve: {name}: {reason}"))

    u = report.uncertainty
    if u is not None:
        console.print(f"uncertainty of {u.frames}, 1 sigma per axis (rotation about the camera x, y, z; translation "
                      f"along {u.parent} x, y, z):")
        if u.std_rotation_mrad is not None:
            console.print(f"  {u.source}: {_vector(u.std_rotation_mrad)} mrad, {_vector(u.std_translation_mm)} mm")
        if u.reference_std_rotation_mrad is not None:
            console.print(f"  pose-based ml covariance: {_vector(u.reference_std_rotation_mrad)} mrad, "
                          f"{_vector(u.reference_std_translation_mm)} mm")
        if u.bootstrap is not None:
            b = u.bootstrap
            console.print(f"  bootstrap over stations ({b.resamples} resamples, seed {b.seed}): "
                          f"{_vector(b.std_rotation_mrad)} mrad, {_vector(b.std_translation_mm)} mm")
    for warning in report.warnings:
        print_warning(warning, console)


@app.command("verify")
@handle_errors
def verify_command(
    source: Annotated[
        Path,
        typer.Argument(help="A session folder (hecal handeye), or a pose-pair file (hecal CSV, MoveIt JSON, OpenCV "
                       "FileStorage YAML/XML) or directory of per-station YAML files.", show_default=False),
    ],
    format: FormatOption = PoseFormat.auto,
    units: UnitsOption = Units.m,
    setup: SetupOption = Setup.eye_in_hand,
    method: Annotated[
        Method | None,
        typer.Option("--method", "-m", help="Solver.", show_default="the session's, else ml"),
    ] = None,
    json_output: JsonOption = False,
    output: Annotated[
        Path | None,
        typer.Option("--output", "-o", help="Also write the report (JSON; YAML if .yaml/.yml)."),
    ] = None,
    sigma: Annotated[
        str | None,
        typer.Option("--sigma", help=f"Noise model for the solve and the predicted error: {SIGMA_HELP}.",
                     show_default="estimated from the stations"),
    ] = None,
    folds: Annotated[int, typer.Option("--folds", "-k", help="k of the k-fold cross-validation (0: none).")] =
        DEFAULT_FOLDS,
    no_leave_one_out: Annotated[
        bool, typer.Option("--no-leave-one-out", help="Skip leave-one-out (and its outlier stations).")
    ] = False,
    bootstrap: Annotated[
        int, typer.Option("--bootstrap", help="Resamples of the bootstrap over stations (0: none).")
    ] = BOOTSTRAP_RESAMPLES,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the bootstrap (same seed, same numbers).")] = 0,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite the output file if it exists, and verify even poses that do "
                           "not fit together (a convention or units error is suspected); the diagnosis stays in the "
                           "warnings.")
    ] = False,
) -> None:
    """Verify a calibration: predict the camera pose at held-out stations from robot poses alone."""
    if folds < 0 or bootstrap < 0:
        raise BadInputError("--folds and --bootstrap must be >= 0")
    if output is not None:  # before the verification: no report is computed only to be refused
        from hecal.fileio import check_output_path

        check_output_path(output, force, inputs=[source])
    report = run_verify(source, format.value, units.value, setup.value, None if method is None else method.value,
                        parse_sigma(sigma), folds or None, not no_leave_one_out, bootstrap, seed, force)
    data = report.to_dict()
    if output is not None:
        write_data_file(output, data)
    if json_output:
        typer.echo(dumps_json(data))
        return
    console = stdout_console()
    render_verification(console, report)
    if output is not None:
        console.print(f"report written to {output}")
