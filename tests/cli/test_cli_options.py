"""Every command's options follow one convention: units in the names of quantities, -o/--output on
whatever writes, defaults shown as [default: ...], the old spellings still accepted but not shown."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import typer
import yaml
from typer.core import TyperGroup, TyperOption
from typer.testing import CliRunner

from hecal.calibration.options import ARM_ERROR_MODES, ARM_MODEL_NAMES
from hecal.cli import app
from hecal.cli._app import HIDDEN_ALIASES
from hecal.cli._cell import parse_pose_option
from hecal.cli.solve import parse_sigma
from hecal.errors import BadInputError

ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None, "COLUMNS": "200"}
#: A unit written as a word of an option's help: ``(m)``, ``(deg, at most 10)``, ``(m/s, capped)``.
UNIT_WORD = re.compile(r"(?<![\w'])(m|mm|cm|deg|rad|mrad|s|px|Hz|m/s|m/s\^2)(?![\w/^])")
#: An option name that ends in its unit.
UNIT_NAME = re.compile(r"-(m|mm|cm|deg|rad|mrad|s|px|hz|m-s|m-s2|per-mm)$")
#: Options whose value carries its own units (each number with its unit), so their names do not.
UNITS_IN_VALUE = {"--accuracy", "--sigma", "--guess", "--tcp"}
#: --page takes a paper's name (A4, Letter) or WIDTHxHEIGHT in mm: a size, not one quantity.
NOT_A_QUANTITY = {"--page"}
#: The commands that write nothing (they print); every other one has -o/--output.
PRINT_ONLY = {"analyze", "devices", "forms", "version", "plan check", "view"}  # view: a page, no file


def commands():
    """``(name, click command)`` of every command of hecal, and of every group that runs itself
    (``plan``, with its options); not of those that only hold commands (``target``)."""
    found = []

    def walk(command, path):
        if path and any(isinstance(p, TyperOption) and "--help" not in p.opts for p in command.params):
            found.append((" ".join(path), command))
        elif path and not isinstance(command, TyperGroup):
            found.append((" ".join(path), command))
        if isinstance(command, TyperGroup):
            for name, sub in command.commands.items():
                walk(sub, [*path, name])

    walk(typer.main.get_command(app), [])
    return found


def options():
    """``(command name, option)`` of every option but --help."""
    return [(name, p) for name, c in commands() for p in c.params
            if isinstance(p, TyperOption) and "--help" not in p.opts]


def shown_name(option) -> str:
    """The long name the help shows: the first one that is not an old spelling."""
    return next(o for o in option.opts if o.startswith("--") and o not in HIDDEN_ALIASES)


def test_the_walk_sees_every_command():
    names = {name for name, _ in commands()}
    assert {"handeye", "plan", "plan export", "plan show", "solve", "verify", "target new", "devices"} <= names
    assert len(options()) > 100


def test_every_option_whose_help_names_a_unit_has_the_unit_in_its_name():
    wrong = []
    for command, option in options():
        name = shown_name(option)
        if name in UNITS_IN_VALUE | NOT_A_QUANTITY:
            continue
        if UNIT_WORD.search(option.help or "") and not UNIT_NAME.search(name):
            wrong.append(f"{command} {name}: {option.help}")
    assert wrong == []


def test_the_options_that_carry_their_units_say_so():
    seen = set()
    for command, option in options():
        name = shown_name(option)
        if name in UNITS_IN_VALUE:
            seen.add(name)
            assert "with its unit" in option.help or "units required" in option.help, (command, name)
    assert seen == UNITS_IN_VALUE


def test_every_command_that_writes_has_o_output():
    missing = [name for name, command in commands()
               if name not in PRINT_ONLY and not any(isinstance(p, TyperOption) and p.opts[:2] == ["--output", "-o"]
                                                     for p in command.params)]
    assert missing == []
    assert {name for name, _ in commands()} >= PRINT_ONLY


def test_defaults_are_shown_one_way():
    for command, option in options():
        assert option.show_default is not False, (command, option.opts)
        assert not re.search(r"\(default\b|default:", option.help or ""), (command, option.opts, option.help)


def test_no_old_spelling_is_a_shown_name_or_in_any_help():
    assert {"--distance", "--margin", "--out", "--png", "--timeout", "--max-tilt-deg"} <= HIDDEN_ALIASES
    for command, option in options():
        assert option.opts[0] not in HIDDEN_ALIASES, (command, option.opts)
    runner = CliRunner()
    for name, _ in commands():
        text = runner.invoke(app, [*name.split(), "--help"], env=ENV).output
        for old in HIDDEN_ALIASES:
            assert not re.search(rf"(?<![\w-]){re.escape(old)}(?![\w-])", text), (name, old)
    plan_help = runner.invoke(app, ["plan", "--help"], env=ENV).output
    assert "--distance-m" in plan_help and "--max-view-angle-deg" in plan_help and "--margin-px" in plan_help


def test_the_choices_are_listed():
    text = CliRunner().invoke(app, ["solve", "--help"], env=ENV).output
    assert "<auto|joint-offsets|none>" in text and "<ur3e|ur5e|ur10e|ur16e>" in text
    assert sorted(ARM_ERROR_MODES) == ["auto", "joint-offsets", "none"]
    from hecal.cell.ur_kinematics import ARM_MODELS

    assert tuple(ARM_MODELS) == ARM_MODEL_NAMES


def parsed(command: str, args: list[str]) -> dict:
    """The parameters ``hecal COMMAND ARGS`` would run with, parsed only."""
    group = typer.main.get_command(app)
    *path, last = command.split()
    for name in path:
        group = group.commands[name]
    target = group.commands[last] if last in getattr(group, "commands", {}) else group
    with target.make_context(last, list(args), resilient_parsing=True) as ctx:
        return dict(ctx.params)


@pytest.mark.parametrize(("command", "old", "new"), [
    ("plan", ["--distance", "0.45", "--min-distance", "0.3", "--max-distance", "0.7", "--margin", "25"],
     ["--distance-m", "0.45", "--min-distance-m", "0.3", "--max-distance-m", "0.7", "--margin-px", "25"]),
    ("plan", ["--max-view-angle", "40"], ["--max-view-angle-deg", "40"]),
    ("plan", ["--max-tilt-deg", "40"], ["--max-view-angle-deg", "40"]),
    ("handeye", ["--max-tilt-deg", "30"], ["--max-view-angle-deg", "30"]),
    ("handeye", ["--out", "s"], ["--output", "s"]),
    ("report", ["DIR", "--out", "r.html"], ["DIR", "--output", "r.html"]),
    ("plan show", ["p.yaml", "--png", "p.png"], ["p.yaml", "-o", "p.png"]),
    ("plan export", ["p.yaml", "--speed", "0.2", "--accel", "0.4", "--pause", "1.5"],
     ["p.yaml", "--speed-m-s", "0.2", "--accel-m-s2", "0.4", "--pause-s", "1.5"]),
    ("devices", ["--timeout", "0.5"], ["--timeout-s", "0.5"]),
])
def test_an_old_spelling_sets_what_the_new_one_does(command, old, new):
    old_params, new_params = parsed(command, old), parsed(command, new)
    assert old_params == new_params
    defaults = parsed(command, old[:1] if old[0] in ("DIR", "p.yaml") else [])
    assert old_params != defaults  # the option was read, not ignored


def test_the_old_plan_spellings_still_plan(tmp_path):
    out = CliRunner().invoke(app, ["plan", "-n", "6", "--trials", "0", "-o", str(tmp_path / "p.yaml"), "--distance",
                                   "0.45", "--min-distance", "0.3", "--max-distance", "0.7", "--margin", "25",
                                   "--max-view-angle", "40"], env=ENV)
    assert out.exit_code == 0, out.output
    constraints = yaml.safe_load((tmp_path / "p.yaml").read_text())["constraints"]
    assert constraints["margin_px"] == 25 and constraints["min_distance_m"] == 0.3
    assert constraints["max_distance_m"] == 0.7
    assert constraints["max_view_angle_rad"] == pytest.approx(np.radians(40))


def test_the_old_timeout_and_tilt_spellings_still_reach_their_checks(tmp_path):
    runner = CliRunner()
    for flag in ("--timeout", "--timeout-s"):
        result = runner.invoke(app, ["devices", "--ur", "127.0.0.1", flag, "-1"])
        assert result.exit_code == 2 and "timeout -1 s must be in (0, 60]" in result.output
    for flag in ("--max-tilt-deg", "--max-view-angle-deg"):
        result = runner.invoke(app, ["handeye", "--dry-run", "-o", str(tmp_path / "s"), flag, "90"], env=ENV)
        assert result.exit_code == 2 and "error: --max-view-angle-deg 90" in result.output, result.output
        assert not (tmp_path / "s").exists()


def test_sigma_takes_numbers_with_their_units_and_bare_ones_as_before():
    with_units = parse_sigma("1.5mrad,0.13mm,0.09deg,80um")
    assert with_units.robot_rotation_rad == pytest.approx(1.5e-3)
    assert with_units.robot_translation_m == pytest.approx(0.13e-3)
    assert with_units.camera_rotation_rad == pytest.approx(np.radians(0.09))
    assert with_units.camera_translation_m == pytest.approx(80e-6)
    assert parse_sigma("1.5,0.13,1.5,0.08") == parse_sigma("1.5mrad,0.13mm,1.5mrad,0.08mm")
    for bad in ("1.5mm,0.13mm,1.5mrad,0.08mm", "1.5mrad,0.13,1.5mrad,0.08mm", "1.5mrad,0.13mm", "nan,1,1,1"):
        with pytest.raises(BadInputError, match="each number with its unit"):
            parse_sigma(bad)
    with pytest.raises(BadInputError, match="a robot rotation RMS of -1 mrad is no arm's or camera's noise"):
        parse_sigma("-1,1,1,1")


def test_guess_takes_numbers_with_their_units_and_bare_ones_as_before():
    with_units = parse_pose_option("50mm,-2cm,0.04m,0deg,0deg,90deg", "--guess")
    bare = parse_pose_option("0.05,-0.02,0.04,0,0,1.5707963", "--guess")
    np.testing.assert_allclose(with_units, bare, atol=1e-7)
    np.testing.assert_allclose(with_units[:3, 3], [0.05, -0.02, 0.04])
    for bad in ("50mm,-20mm,40mm,0mm,0deg,90deg", "50mm,-20mm,40mm", "50,-20mm,40mm,0,0,1"):
        with pytest.raises(BadInputError, match="each number with its unit"):
            parse_pose_option(bad, "--guess")
    with pytest.raises(BadInputError, match="give metres, not mm"):
        parse_pose_option("50,-20,40,0,0,1.57", "--guess")


#: Options of other programs that hecal's messages name: ros2's static_transform_publisher, v4l2-ctl, cp.
FOREIGN = {"--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw", "--frame-id", "--child-frame-id", "--list-ctrls",
           "--list-formats-ext", "--remove-destination"}


def test_printed_commands_use_the_shown_names():
    """Every ``--name`` in a message hecal prints (a string with a space: not an option's declaration)
    is an option some command shows."""
    shown = {o for _, option in options() for o in option.opts if o not in HIDDEN_ALIASES}
    root = Path(__file__).resolve().parents[2]
    sources = [*root.joinpath("hecal").rglob("*.py"), *root.joinpath("drivers").rglob("*.py")]
    printed = set()
    for path in sources:
        for string in re.findall(r"f?\"(?:[^\"\\\n]|\\.)*\"", path.read_text(encoding="utf-8")):
            if " " in string:
                printed.update(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", string))
    unknown = printed - shown - FOREIGN - {"--help"}
    assert unknown == set(), unknown
