"""The command line starts at once: importing it and building its commands loads none of the numerics.

Each check runs in a fresh Python (this one has numpy loaded long ago); nothing here is timed
(``benchmarks/startup.py`` times it).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: What no ``--help`` and no ``hecal version`` may import.
HEAVY = ("numpy", "scipy", "cv2", "matplotlib", "reportlab")

#: Runs every ``--help`` of the app (hecal's, each command's and sub-command's) and ``hecal version`` in
#: one process, as ``hecal`` does from the command line, then prints the heavy modules it loaded.
EVERY_HELP = """
import json, sys
import typer.main
from hecal.cli import app, main

def paths(group, path):
    for name, command in sorted(getattr(group, "commands", {}).items()):
        yield [*path, name]
        yield from paths(command, [*path, name])

every = [[], *paths(typer.main.get_command(app), [])]
for argv in [[*path, "--help"] for path in every] + [["version"]]:
    try:
        main(argv)
    except SystemExit as exc:
        assert exc.code in (0, None), (argv, exc.code)
print(json.dumps({"commands": [" ".join(p) for p in every], "loaded": [m for m in HEAVY if m in sys.modules]}))
"""


def fresh(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", f"HEAVY = {HEAVY!r}\n{code}"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.parametrize("module", ["hecal", "hecal.cli"])
def test_importing_hecal_or_its_cli_loads_no_numerics(module):
    loaded = fresh(f"import sys, {module}\nprint([m for m in HEAVY + ('yaml',) if m in sys.modules])")
    assert loaded.strip() == "[]"


def test_every_help_and_version_load_no_numerics():
    report = json.loads(fresh(EVERY_HELP).splitlines()[-1])
    # the tree was walked: every command and the sub-commands of plan and target
    assert {"solve", "verify", "handeye", "version", "plan show", "target new"} <= set(report["commands"])
    assert report["loaded"] == []


@pytest.mark.parametrize("argv", [["plan", "check", "--help"], ["plan", "show", "--help"],
                                  ["plan", "export", "--help"], ["target", "new", "--help"]])
def test_a_sub_command_leaves_its_groups_options_unchecked_and_pydantic_unloaded(argv):
    # typer checks an option's value through pydantic (0.08 s to import); the group's options, at their
    # defaults when a sub-command comes first, are not checked
    code = f"""
import sys
from hecal.cli import main
try:
    main({argv!r})
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
print("pydantic" in sys.modules)
"""
    assert fresh(code).splitlines()[-1] == "False"


def test_the_dry_runs_modules_load_no_statistics_package():
    # scipy.stats takes 0.4 s to import; the chi-square tail comes from scipy.special, which the solvers load
    code = """
import sys
import hecal.jobs.handeye, hecal.calibration.verify, hecal.calibration.consistency, hecal.fakes.cell
import hecal.planning.optimiser
print("scipy.stats" in sys.modules)
"""
    assert fresh(code).splitlines()[-1] == "False"


def test_the_public_names_of_hecal_load_on_first_use():
    code = """
import sys
import hecal
assert "hecal.calibration.pipeline" not in sys.modules
from hecal.calibration.pipeline import CalibrationResult, calibrate
from hecal.calibration.analysis import MotionAnalysis, analyze
from hecal.geometry.noise import NoiseModel
assert hecal.calibrate is calibrate and hecal.analyze is analyze and hecal.NoiseModel is NoiseModel
assert hecal.CalibrationResult is CalibrationResult and hecal.MotionAnalysis is MotionAnalysis
assert set(hecal.__all__) <= set(dir(hecal))
try:
    hecal.no_such_name
except AttributeError as exc:
    assert "no_such_name" in str(exc)
else:
    raise AssertionError("hecal.no_such_name")
print("ok")
"""
    assert fresh(code).strip() == "ok"


def test_version_line_is_the_same_without_numpy_and_opencv_loaded():
    code = """
import sys
from hecal.cli.version import version_string
before = version_string()
assert "numpy" not in sys.modules and "cv2" not in sys.modules
import cv2, numpy
print(before == version_string(), before)
"""
    same, line = fresh(code).split(" ", 1)
    assert same == "True", line


def test_the_light_modules_hold_what_the_heavy_ones_use():
    from hecal.calibration import options
    from hecal.calibration.solvers import METHODS, OPENCV_METHODS
    from hecal.cli._app import Method

    assert tuple(OPENCV_METHODS) == options.OPENCV_METHOD_NAMES and METHODS == options.METHODS
    assert [m.value for m in Method] == list(METHODS)
