"""``hecal report SESSION_DIR -o report.html`` and ``hecal forms SESSION_DIR``.

Thin wrappers over :func:`hecal.outputs.report.build_report` and :func:`hecal.outputs.forms.forms_from_result`.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from hecal.cli._app import app, renamed
from hecal.cli._output import handle_errors, print_warning, stdout_console
from hecal.outputs.frames import DEFAULT_BASE_FRAME, DEFAULT_CAMERA_FRAME, DEFAULT_FLANGE_FRAME

SessionArgument = Annotated[
    Path, typer.Argument(help="A solved session folder (with result.json).")
]
ResultArgument = Annotated[
    Path, typer.Argument(help="A solved session folder (with result.json), or the file hecal solve -o wrote.",
                         show_default=False)
]
BaseFrameOption = Annotated[str, typer.Option("--base-frame", help="tf name of the robot base frame.")]
FlangeFrameOption = Annotated[str, typer.Option("--flange-frame", help="tf name of the flange (tool) frame.")]
CameraFrameOption = Annotated[str, typer.Option("--camera-frame", help="tf name of the camera's optical frame.")]


class Form(str, Enum):
    all = "all"
    ros2 = "ros2"
    ros1 = "ros1"
    easy_handeye = "easy-handeye"
    urdf = "urdf"
    ur = "ur"


def run_report(session_dir, out=None, base_frame: str = DEFAULT_BASE_FRAME, flange_frame: str = DEFAULT_FLANGE_FRAME,
               camera_frame: str = DEFAULT_CAMERA_FRAME, force: bool = False):
    """:func:`hecal.outputs.report.build_report` with the frame names as plain arguments; returns the Report.
    An existing page or plot is replaced only with ``force``."""
    from hecal.outputs.forms import FrameNames
    from hecal.outputs.report import build_report

    return build_report(session_dir, out, FrameNames(base_frame, flange_frame, camera_frame), force)


def run_forms(session_dir, form: str = "all", base_frame: str = DEFAULT_BASE_FRAME,
              flange_frame: str = DEFAULT_FLANGE_FRAME, camera_frame: str = DEFAULT_CAMERA_FRAME) -> str:
    """The ready-to-paste form(s) of a solved session's result, or of a result file ``hecal solve -o``
    wrote, as text (``form``: a :class:`Form` value)."""
    from hecal.outputs.forms import FrameNames, forms_from_result
    from hecal.outputs.report import load_result

    forms = forms_from_result(load_result(session_dir), FrameNames(base_frame, flange_frame, camera_frame))
    ur = "[" + ", ".join(f"{v:.3f}" for v in forms["ur_pendant_pose_mm_rad"][:3]) + ", " + ", ".join(
        f"{v:.6f}" for v in forms["ur_pendant_pose_mm_rad"][3:]) + "]"
    texts = {
        "ros2": forms["ros2_static_transform_publisher"] + "\n",
        "ros1": forms["ros1_static_transform_publisher"] + "\n",
        "easy-handeye": forms["easy_handeye_yaml"],
        "urdf": forms["urdf_joint"],
        "ur": f"# UR pendant [x, y, z (mm), rx, ry, rz (rad)]: {forms['ur_pendant']}\n{ur}\n"
              f"# URScript (m, rad)\n{forms['urscript_pose']}\n",
    }
    if form == "all":
        titles = {"ros2": "# ROS 2", "ros1": "# ROS 1", "easy-handeye": "# easy_handeye YAML", "urdf": "# URDF",
                  "ur": "# Universal Robots"}
        return "\n".join(f"{titles[k]}\n{v}" for k, v in texts.items())
    return texts[form]


@app.command("report")
@handle_errors
def report_command(
    session_dir: SessionArgument,
    out: Annotated[
        Path | None,
        typer.Option(*renamed("--output", "-o", old=("--out",)), help="HTML file to write; the plots go next to it "
                     "as PNG.", show_default="SESSION_DIR/report.html"),
    ] = None,
    base_frame: BaseFrameOption = DEFAULT_BASE_FRAME,
    flange_frame: FlangeFrameOption = DEFAULT_FLANGE_FRAME,
    camera_frame: CameraFrameOption = DEFAULT_CAMERA_FRAME,
    force: Annotated[bool, typer.Option("--force", help="Overwrite the report and its plots if they exist.")] = False,
) -> None:
    """Write one self-contained HTML report (plots, result, verdict, ready-to-paste forms, settings)."""
    console = stdout_console()
    report = run_report(session_dir, out, base_frame, flange_frame, camera_frame, force)
    for line in report.absent:
        print_warning(line, console, label="not plotted")
    console.print(f"report written to {report.html_path}")
    for path in report.png_paths.values():
        console.print(f"plot written to {path}")


@app.command("forms")
@handle_errors
def forms_command(
    session_dir: ResultArgument,
    form: Annotated[Form, typer.Option("--form", "-f", help="Which form to print.")] = Form.all,
    base_frame: BaseFrameOption = DEFAULT_BASE_FRAME,
    flange_frame: FlangeFrameOption = DEFAULT_FLANGE_FRAME,
    camera_frame: CameraFrameOption = DEFAULT_CAMERA_FRAME,
) -> None:
    """Print the result ready to paste: ROS 2 / ROS 1 tf publisher, easy_handeye YAML, URDF joint, UR pose."""
    typer.echo(run_forms(session_dir, form.value, base_frame, flange_frame, camera_frame), nl=False)
