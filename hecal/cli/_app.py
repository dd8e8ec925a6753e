"""The typer application and the option types its commands share.

Every command module registers its command here when it is imported, and ``hecal --help`` builds
every command's options: so the command modules import only light things at their top (typer,
pathlib, the plain values of :mod:`hecal.geometry.setups` and :mod:`hecal.calibration.options`) and
the numerics inside the functions that use them.
"""

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperCommand, TyperGroup

from hecal.calibration.options import METHODS


def _unset_is_false(help_option):
    """``--help`` not given reads ``False``, not ``None``: typer passes a plain bool flag through as it
    is, and runs anything else through its pydantic coercion, whose import took longer than the rest of
    ``hecal version`` (and of every ``hecal COMMAND --help``, for the unset ``--help`` of ``hecal``)."""
    if help_option is not None and help_option.default is None:
        help_option.default = False
    return help_option


class Group(TyperGroup):
    """A typer group whose unset ``--help`` is ``False`` (:func:`_unset_is_false`)."""

    def get_help_option(self, ctx):
        return _unset_is_false(super().get_help_option(ctx))


class Command(TyperCommand):
    """A typer command whose unset ``--help`` is ``False`` (:func:`_unset_is_false`)."""

    def get_help_option(self, ctx):
        return _unset_is_false(super().get_help_option(ctx))


class Typer(typer.Typer):
    """``typer.Typer`` making :class:`Group` groups and :class:`Command` commands."""

    def __init__(self, **kwargs):
        kwargs.setdefault("cls", Group)
        super().__init__(**kwargs)

    def command(self, name: str | None = None, **kwargs):
        kwargs.setdefault("cls", Command)
        return super().command(name, **kwargs)


app = Typer(
    name="hecal",
    help="Hand-eye calibration: solve AX = XB from robot and target poses, and check the motions.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


class PoseFormat(str, Enum):
    auto = "auto"
    csv = "csv"
    json = "json"
    opencv_yaml = "opencv-yaml"
    pose_yaml = "pose-yaml"


class Units(str, Enum):
    m = "m"
    mm = "mm"


class Setup(str, Enum):
    eye_in_hand = "eye-in-hand"
    eye_to_hand = "eye-to-hand"


Method = Enum("Method", [(m.replace("-", "_"), m) for m in METHODS], type=str)

PosesArgument = Annotated[
    Path,
    typer.Argument(
        help="A session folder (hecal handeye wrote it), a pose-pair file (hecal CSV, MoveIt JSON, OpenCV "
        "FileStorage YAML/XML) or a directory of per-station YAML files.",
        show_default=False,
    ),
]
FormatOption = Annotated[
    PoseFormat,
    typer.Option("--format", "-f", help="Pose file format; auto picks it from the name and content."),
]
UnitsOption = Annotated[
    Units,
    typer.Option(
        "--units",
        help="Unit of the translations in the file (CSV headers name their own unit).",
    ),
]
SetupOption = Annotated[
    Setup,
    typer.Option(
        "--setup",
        help="eye-in-hand: camera on the flange (solves cam2gripper); eye-to-hand: camera fixed "
        "in the cell, target on the flange (solves cam2base).",
    ),
]
JsonOption = Annotated[
    bool, typer.Option("--json", help="Print one JSON object (metres, radians) instead of text.")
]
ForceOption = Annotated[bool, typer.Option("--force", help="Overwrite the output file if it exists.")]
