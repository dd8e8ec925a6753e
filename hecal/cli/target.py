"""``hecal target new | show | print``: write a target spec, look at it, print it at exact scale.

The plain functions behind the commands are :func:`run_target_new`, :func:`run_target_show` and
:func:`run_target_print`. Lengths are millimetres at the command line and metres in the spec file
(``square_size_m``), as everywhere inside hecal.
"""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hecal.cli._app import ForceOption, JsonOption, Typer, app
from hecal.cli._output import dumps_json, handle_errors, print_warning, stdout_console
from hecal.errors import BadInputError, BadInputFileError
from hecal.vision.target_types import TARGET_TYPES

if TYPE_CHECKING:
    from hecal.outputs.printing import PrintedTarget
    from hecal.vision.targets import TargetSpec

target_app = Typer(
    name="target",
    help="Calibration targets: write a spec (new), look at it (show), print it at exact scale (print).",
    no_args_is_help=True,
)
app.add_typer(target_app, name="target")

TargetType = Enum("TargetType", [(t.replace("-", "_"), t) for t in TARGET_TYPES], type=str)


class Origin(str, Enum):
    corner = "corner"
    center = "center"


#: ``hecal target new`` defaults (mm) of the types but charuco (:func:`new_defaults`): each fits on A4 and
#: Letter with its scale bar.
NEW_DEFAULTS = {
    "chessboard": {"columns": 7, "rows": 10, "square_mm": 24.0},
    "circles": {"columns": 6, "rows": 8, "square_mm": 25.0, "circle_mm": 12.5},
    "asymmetric-circles": {"columns": 4, "rows": 11, "square_mm": 40.0, "circle_mm": 15.0},
    "aruco-grid": {"columns": 5, "rows": 7, "marker_mm": 25.0, "separation_mm": 5.0},
    "apriltag-grid": {"columns": 5, "rows": 7, "marker_mm": 25.0, "separation_mm": 5.0},
}
#: When only the square (or marker) is given, the marker, circle or gap follows it in these proportions.
_RATIOS = {"charuco": ("marker_mm", 0.75), "circles": ("circle_mm", 0.5), "asymmetric-circles": ("circle_mm", 0.375),
           "aruco-grid": ("separation_mm", 0.2), "apriltag-grid": ("separation_mm", 0.2)}

_COMMENTS = {
    "type": "charuco | chessboard | circles | asymmetric-circles | aruco-grid | apriltag-grid",
    "columns": {"charuco": "squares along x", "chessboard": "squares along x (inner corners: one fewer)",
                "circles": "circles along x", "asymmetric-circles": "circles in each row",
                "aruco-grid": "markers along x", "apriltag-grid": "markers along x"},
    "rows": {"charuco": "squares along y", "chessboard": "squares along y (inner corners: one fewer)",
             "circles": "circles along y", "asymmetric-circles": "rows, half the spacing apart",
             "aruco-grid": "markers along y", "apriltag-grid": "markers along y"},
    "square_size_m": {"charuco": "square side (metres)", "chessboard": "square side (metres)",
                      "circles": "centre spacing (metres)",
                      "asymmetric-circles": "centre spacing within a row (metres)"},
    "marker_size_m": {"charuco": "marker side, smaller than the square (metres)",
                      "aruco-grid": "marker side (metres)", "apriltag-grid": "marker side (metres)"},
    "marker_separation_m": "gap between markers (metres)",
    "circle_diameter_m": "circle diameter (metres)",
    "dictionary": "an OpenCV cv2.aruco DICT_* name",
    "legacy_pattern": "true only for boards made by OpenCV < 4.6 with an even number of rows",
    "origin": "corner: OpenCV's board frame; center: the pattern's centre",
    "margin_m": "white border around the pattern (metres)",
}


def _mm(name: str, value: float) -> float:
    """Metres from a CLI value in millimetres, refusing values that look like metres."""
    if not math.isfinite(value) or value <= 0:
        raise BadInputError(f"{name} {value:g} must be a positive length in millimetres")
    if value < 1.0:
        raise BadInputError(f"{name} {value:g} is less than a millimetre: give millimetres (e.g. {value * 1e3:g})")
    return round(value / 1e3, 9)


def new_defaults(target_type: str) -> dict:
    """What ``hecal target new TYPE`` writes when given no sizes: counts, sizes in mm, and the
    dictionary, origin and margin where they differ from the spec's own defaults. The charuco board is
    the default world's (``hecal/cell/world.yaml``), the one the simulated camera sees and hecal plans
    for, so that the printed board is the one the dry-run used; 240 x 180 mm, it prints on A3."""
    if target_type not in TARGET_TYPES:
        raise BadInputError(f"target type {target_type!r} is unknown: use one of {', '.join(TARGET_TYPES)}")
    if target_type != "charuco":
        return dict(NEW_DEFAULTS[target_type])
    from hecal.cell.world import default_world_dict

    board = default_world_dict()["target"]
    return {"columns": board["columns"], "rows": board["rows"], "square_mm": round(board["square_size_m"] * 1e3, 6),
            "marker_mm": round(board["marker_size_m"] * 1e3, 6), "dictionary": board["dictionary"],
            "origin": board["origin"], "margin_mm": round(board["margin_m"] * 1e3, 6)}


def new_spec(target_type: str, columns: int | None = None, rows: int | None = None, square_mm: float | None = None,
             marker_mm: float | None = None, separation_mm: float | None = None, circle_mm: float | None = None,
             dictionary: str | None = None, legacy_pattern: bool = False, origin: str | None = None,
             margin_mm: float | None = None) -> TargetSpec:
    """A valid :class:`TargetSpec` of ``target_type`` from millimetre sizes, defaults filled in
    (:func:`new_defaults`; origin ``corner`` and a 10 mm margin where the type has none of its own)."""
    from hecal.vision.targets import TargetSpec

    defaults = new_defaults(target_type)
    given = {"columns": columns, "rows": rows, "square_mm": square_mm, "marker_mm": marker_mm,
             "separation_mm": separation_mm, "circle_mm": circle_mm}
    values = {k: v for k, v in defaults.items() if k in given}
    applies = set(values)
    origin = origin or defaults.get("origin", "corner")
    margin_mm = defaults.get("margin_mm", 10.0) if margin_mm is None else margin_mm
    if target_type in _RATIOS:
        follower, ratio = _RATIOS[target_type]
        leader = "marker_mm" if target_type in ("aruco-grid", "apriltag-grid") else "square_mm"
        if given[leader] is not None and given[follower] is None:
            values[follower] = round(given[leader] * ratio, 2)
    values.update({k: v for k, v in given.items() if v is not None})
    fields = {"type": target_type, "columns": values["columns"], "rows": values["rows"]}
    options = {"square_mm": ("--square-mm", "square_size_m"), "marker_mm": ("--marker-mm", "marker_size_m"),
               "separation_mm": ("--separation-mm", "marker_separation_m"),
               "circle_mm": ("--circle-mm", "circle_diameter_m")}
    for key, (option, field) in options.items():
        if key in applies:
            fields[field] = _mm(option, values[key])
        elif given[key] is not None:
            raise BadInputError(f"{option} does not apply to a {target_type} target")
    if target_type == "charuco" and fields["marker_size_m"] >= fields["square_size_m"]:
        raise BadInputError(f"--marker-mm {values['marker_mm']:g} must be smaller than --square-mm "
                            f"{values['square_mm']:g}: the marker sits inside a white square")
    if target_type in ("charuco", "aruco-grid", "apriltag-grid"):  # name it in the file, to be edited
        fields["dictionary"] = dictionary or defaults.get("dictionary") or (
            "DICT_APRILTAG_36h11" if target_type == "apriltag-grid" else "DICT_6X6_250")
    elif dictionary is not None:
        raise BadInputError(f"--dictionary does not apply to a {target_type} target")
    if legacy_pattern:
        if target_type != "charuco":
            raise BadInputError("--legacy-pattern applies to charuco targets only")
        fields["legacy_pattern"] = True
    if not math.isfinite(margin_mm) or margin_mm < 0:
        raise BadInputError(f"--margin-mm {margin_mm:g} must be >= 0 millimetres")
    fields["origin"] = origin
    fields["margin_m"] = round(margin_mm / 1e3, 9)
    return TargetSpec(**fields)


def spec_file_text(spec: TargetSpec) -> str:
    """A commented YAML spec a user can edit (metres), loading back to ``spec``."""
    import yaml

    lines = [
        "# hecal calibration target: edit the numbers, then check it with",
        "#   hecal target show THIS_FILE      and print it with      hecal target print THIS_FILE -o target.pdf",
        "# All lengths are metres (36 mm is 0.036).",
    ]
    data = spec.to_dict()
    if spec.type != "charuco":
        data.pop("legacy_pattern", None)
    if spec.type in ("aruco-grid", "apriltag-grid"):
        data.pop("square_size_m", None)  # a marker grid has no squares
    for key, value in data.items():
        entry = yaml.safe_dump({key: value}, default_flow_style=False).strip()
        comment = _COMMENTS.get(key, "")
        if isinstance(comment, dict):
            comment = comment.get(spec.type, "")
        lines.append(f"{entry:<32}# {comment}" if comment else entry)
    return "\n".join(lines) + "\n"


def run_target_new(target_type: str, output, force: bool = False, **sizes) -> TargetSpec:
    """Write a valid, commented spec of ``target_type`` to ``output`` (sizes in mm, see :func:`new_spec`)."""
    from hecal.fileio import check_output_path
    from hecal.vision.targets import TargetSpec

    spec = new_spec(target_type, **sizes)
    path = check_output_path(output, force)
    try:
        path.write_text(spec_file_text(spec), encoding="utf-8")
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    written = TargetSpec.load(path)
    if written != spec:  # the file must say what we mean
        raise BadInputFileError(f"{path}: the written spec does not read back as {spec.describe()}")
    return written


def rotation_ambiguity(spec: TargetSpec) -> str | None:
    """Why a detector cannot tell this pattern from itself turned 180 degrees, or None."""
    if spec.type == "chessboard" and (spec.columns + spec.rows) % 2 == 0:
        return ("the chessboard looks the same turned 180 degrees (columns and rows both even or both odd): "
                "its detections can flip the target frame between views; use one odd and one even count")
    if spec.type == "circles":
        return ("a symmetric circle grid looks the same turned 180 degrees: its detections can flip the target "
                "frame between views; prefer an asymmetric-circles or charuco target")
    if spec.type == "asymmetric-circles" and spec.rows % 2 == 0:
        return ("this asymmetric circle grid looks the same turned 180 degrees (an even number of rows): "
                "use an odd number of rows")
    return None


def target_summary(spec: TargetSpec) -> dict:
    """What ``hecal target show`` reports, as plain data (lengths in mm, named so)."""
    from hecal.outputs.printing import page_layout

    lo, hi = spec.pattern_bounds_opencv
    width, height = (float(v) * 1e3 for v in spec.pattern_size_m)
    try:
        layout = page_layout(spec, "auto")
        page = layout.label
    except BadInputError:  # auto always lays out; keep show alive whatever happens
        page = None
    return {
        "name": spec.name,
        "description": spec.describe(),
        "type": spec.type,
        "pattern_width_mm": width,
        "pattern_height_mm": height,
        "margin_mm": spec.margin_m * 1e3,
        "feature_count": spec.feature_count,
        "min_features": spec.min_features,
        "origin": spec.origin,
        "page": page,
        "warning": rotation_ambiguity(spec),
        "spec": spec.to_dict(),
    }


def run_target_show(spec, output=None, pixels_per_mm: float = 4.0, force: bool = False) -> dict:
    """Summarise the spec; with ``output``, also write a PNG preview (``texture``) there: never over the
    spec, and over an existing file only with ``force``."""
    from hecal.fileio import check_output_path
    from hecal.outputs.printing import preview_png
    from hecal.vision.targets import load_target

    if output is not None:
        check_output_path(output, force, inputs=[spec] if isinstance(spec, (str, Path)) else ())
    spec = load_target(spec)
    summary = target_summary(spec)
    if output is not None:
        path = preview_png(spec, output, pixels_per_mm)
        summary["preview"] = str(path)
        summary["preview_pixels_per_mm"] = pixels_per_mm
    return summary


def run_target_print(spec, output, page: str = "auto", force: bool = False) -> PrintedTarget:
    """Write the spec at exact scale to ``output`` (.svg or .pdf) on ``page``; never over the spec, and
    over an existing file only with ``force``."""
    from hecal.fileio import check_output_path
    from hecal.outputs.printing import print_target
    from hecal.vision.targets import load_target

    check_output_path(output, force, inputs=[spec] if isinstance(spec, (str, Path)) else ())
    return print_target(load_target(spec), output, page)


#: The default of ``hecal target new``'s sizes, as its help shows it.
BY_TYPE = "by type; charuco: the simulated cell's board"


def _by_type(kind: type, flag: str, help: str):
    """The annotation of a ``hecal target new`` option whose default depends on the target type
    (:func:`new_defaults`), which its help shows as :data:`BY_TYPE`."""
    return Annotated[kind | None, typer.Option(flag, help=help, show_default=BY_TYPE)]

SpecArgument = Annotated[Path, typer.Argument(help="Target spec (YAML, metres).")]


@target_app.command("new")
@handle_errors
def new_command(
    type: Annotated[TargetType, typer.Argument(help="Target type.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Spec file to write (YAML).")],
    columns: _by_type(int, "--columns", "Squares, circles or markers along x.") = None,
    rows: _by_type(int, "--rows", "Squares, circles or markers along y.") = None,
    square_mm: _by_type(float, "--square-mm", "Square side, or circle spacing (mm).") = None,
    marker_mm: _by_type(float, "--marker-mm", "Marker side (mm).") = None,
    separation_mm: _by_type(float, "--separation-mm", "Gap between grid markers (mm).") = None,
    circle_mm: _by_type(float, "--circle-mm", "Circle diameter (mm).") = None,
    dictionary: _by_type(str, "--dictionary", "cv2.aruco DICT_* name.") = None,
    legacy_pattern: Annotated[
        bool, typer.Option("--legacy-pattern", help="ChArUco layout of OpenCV < 4.6 (even rows).")] = False,
    origin: Annotated[
        Origin | None, typer.Option("--origin", help="Target frame origin.",
                                    show_default="center for charuco (the simulated cell's board), else corner")
    ] = None,
    margin_mm: Annotated[
        float | None, typer.Option("--margin-mm", help="White border (mm).", show_default="10")
    ] = None,
    force: ForceOption = False,
) -> None:
    """Write a valid target spec to edit (millimetres here, metres in the file)."""
    spec = run_target_new(type.value, output, force=force, columns=columns, rows=rows, square_mm=square_mm,
                          marker_mm=marker_mm, separation_mm=separation_mm, circle_mm=circle_mm,
                          dictionary=dictionary, legacy_pattern=legacy_pattern, origin=origin and origin.value,
                          margin_mm=margin_mm)
    console = stdout_console()
    width, height = (float(v) * 1e3 for v in spec.pattern_size_m)
    console.print(f"wrote {output}: {spec.describe()}, pattern {width:.2f} x {height:.2f} mm")
    console.print(f"check it: hecal target show {output} -o preview.png; print it: "
                  f"hecal target print {output} -o target.pdf")


@target_app.command("show")
@handle_errors
def show_command(
    spec: SpecArgument,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Write a PNG preview here.")] = None,
    pixels_per_mm: Annotated[float, typer.Option("--pixels-per-mm", help="Preview resolution.")] = 4.0,
    json_output: JsonOption = False,
    force: ForceOption = False,
) -> None:
    """Describe a target spec: what it is, its size in mm, its features; optionally a PNG preview."""
    summary = run_target_show(spec, output, pixels_per_mm, force)
    console = stdout_console()
    if json_output:
        console.print(dumps_json(summary), markup=False)
        return
    name = f"{summary['name']}: " if summary["name"] else ""
    console.print(f"{name}{summary['description']}", markup=False)
    margin = summary["margin_mm"]
    console.print(f"pattern: {summary['pattern_width_mm']:.2f} x {summary['pattern_height_mm']:.2f} mm "
                  f"({summary['pattern_width_mm'] + 2 * margin:.2f} x {summary['pattern_height_mm'] + 2 * margin:.2f}"
                  f" mm with its {margin:.2f} mm margin)")
    console.print(f"features: {summary['feature_count']} (a usable view needs >= {summary['min_features']})")
    frame = "OpenCV's board frame" if summary["origin"] == "corner" else "centred on the pattern"
    console.print(f"origin: {summary['origin']} ({frame}; x along the columns, y along the rows, z into the board)")
    if summary["page"]:
        console.print(f"page: {summary['page']} (hecal target print {spec} -o target.pdf)")
    if "preview" in summary:
        console.print(f"wrote preview {summary['preview']} ({pixels_per_mm:g} px/mm)")
    if summary["warning"]:
        print_warning(summary["warning"])


@target_app.command("print")
@handle_errors
def print_command(
    spec: SpecArgument,
    output: Annotated[Path, typer.Option("--output", "-o", help="File to write: .svg or .pdf.")],
    page: Annotated[
        str, typer.Option("--page", help="A4, A3, Letter, auto, or WIDTHxHEIGHT in mm (e.g. 600x800).")
    ] = "auto",
    force: ForceOption = False,
) -> None:
    """Write a printable target at exact scale (vector SVG or PDF) with a 100 mm scale bar."""
    printed = run_target_print(spec, output, page, force)
    for warning in printed.warnings:
        print_warning(warning)
    console = stdout_console()
    console.print(f"wrote {printed.path}: {printed.spec.describe()} on {printed.layout.label}", markup=False)
    console.print("print it at 100 % (actual size, no fit-to-page) and measure the scale bar: it must be 100 mm")
