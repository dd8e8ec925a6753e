"""The typer application and the option types its commands share.

Every command module registers its command here when it is imported, and ``hecal --help`` builds
every command's options: so the command modules import only light things at their top (typer,
pathlib, the plain values of :mod:`hecal.geometry.setups` and :mod:`hecal.calibration.options`) and
the numerics inside the functions that use them.
"""

from contextlib import contextmanager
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


#: The old spellings of renamed options (``--distance`` before ``--distance-m``, ``--out`` beside
#: ``--output``): they still work, and the help does not show them (:func:`renamed`).
HIDDEN_ALIASES: set[str] = set()


def renamed(*names: str, old: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The declarations of an option called ``names`` (the first one shown in the help, a short
    ``-x`` beside it) that also answers to its ``old`` spellings, which the help leaves out."""
    HIDDEN_ALIASES.update(old)
    return (*names, *old)


@contextmanager
def aliases_hidden(command):
    """Within the block, ``command``'s options list no name of :data:`HIDDEN_ALIASES` (their help
    is built from ``opts``); parsing is untouched, since it happens outside the block."""
    kept = [(param, param.opts) for param in command.params if set(param.opts) & HIDDEN_ALIASES]
    for param, opts in kept:
        param.opts = [name for name in opts if name not in HIDDEN_ALIASES]
    try:
        yield
    finally:
        for param, opts in kept:
            param.opts = opts


class Group(TyperGroup):
    """A typer group whose unset ``--help`` is ``False`` (:func:`_unset_is_false`) and whose help
    leaves out the old spellings of its options (:func:`aliases_hidden`)."""

    def get_help_option(self, ctx):
        return _unset_is_false(super().get_help_option(ctx))

    def format_help(self, ctx, formatter):
        with aliases_hidden(self):
            return super().format_help(ctx, formatter)

    def parse_args(self, ctx, args):
        """A subcommand given first (``hecal plan check ...``) leaves the group's own options at their
        defaults, set as they are: typer's check of each value imports pydantic (0.08 s of every
        ``hecal plan check|show|export`` start, ``--help`` too), and the group's callback does
        nothing when a subcommand follows."""
        if not args or args[0] not in self.commands or not hasattr(ctx, "_protected_args"):
            return super().parse_args(ctx, args)
        for param in self.get_params(ctx):
            if param.expose_value and param.name is not None:
                ctx.params.setdefault(param.name, param.get_default(ctx))
        ctx._protected_args, ctx.args = args[:1], args[1:]
        return ctx.args


class Command(TyperCommand):
    """A typer command whose unset ``--help`` is ``False`` (:func:`_unset_is_false`) and whose help
    leaves out the old spellings of its options (:func:`aliases_hidden`)."""

    def get_help_option(self, ctx):
        return _unset_is_false(super().get_help_option(ctx))

    def format_help(self, ctx, formatter):
        with aliases_hidden(self):
            return super().format_help(ctx, formatter)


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
