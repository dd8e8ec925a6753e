"""Start-up time of the command line: ``hecal --help``, ``hecal version`` and every command's ``--help``.

Each command runs as a fresh process (the ``hecal`` script beside this Python, else ``python -m hecal``),
``--repeats`` times; the table gives the median wall time and its ratio to the baseline
``python -c "import typer, rich"`` (what any typer + rich CLI pays before its own code), measured
in the same rounds: each round runs the baseline and then every command once, so a load that comes
and goes on a shared machine weighs on all of them alike. ``import hecal`` and ``import hecal.cli``
are timed the same way, and so is a typer app of two empty commands (its ``--help`` and one command):
what typer itself adds to any command line before the commands' own work (its rich help, its checks
of option values). Run: ``python benchmarks/startup.py [--repeats R]``.

The children run with bytecode caching on whatever the environment says (``PYTHONDONTWRITEBYTECODE``
is dropped from theirs; ``--no-bytecode`` keeps it): an installed hecal has its ``.pyc`` files as the
installed typer and rich have theirs, while an editable one without them compiles its modules
from source at every start.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

BASELINE = "import typer, rich"
#: A typer app of two empty commands, run with the arguments after ``-c CODE``.
TWO_COMMANDS = (
    "import sys, typer\n"
    "app = typer.Typer(add_completion=False)\n"
    "app.command('one', help='One.')(lambda: None)\n"
    "app.command('two', help='Two.')(lambda: None)\n"
    "app(sys.argv[1:])\n"
)


def hecal_command() -> list[str]:
    """The installed ``hecal`` script of this Python's environment, else ``python -m hecal``."""
    script = Path(sys.executable).with_name("hecal")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which("hecal")
    return [found] if found else [sys.executable, "-m", "hecal"]


def command_paths() -> list[list[str]]:
    """Every command and sub-command of the app (``["plan", "show"]``, ...), listed from its click tree
    in a child process, so this one imports nothing of hecal."""
    lister = (
        "import typer.main\n"
        "from hecal.cli import app\n"
        "def walk(group, path):\n"
        "    for name, command in sorted(getattr(group, 'commands', {}).items()):\n"
        "        print(' '.join(path + [name]))\n"
        "        walk(command, path + [name])\n"
        "walk(typer.main.get_command(app), [])\n"
    )
    done = subprocess.run([sys.executable, "-c", lister], capture_output=True, text=True, check=True)
    return [line.split() for line in done.stdout.splitlines() if line.strip()]


def wall_time(args: list[str], env: dict[str, str] | None = None) -> float:
    """Seconds of one run of ``args`` as its own process (output discarded; a failure stops the benchmark)."""
    start = time.perf_counter()
    done = subprocess.run(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed (exit {done.returncode}): {done.stderr[-500:]}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="Runs of each command (the median is shown).")
    parser.add_argument("--no-bytecode", action="store_true",
                        help="Keep PYTHONDONTWRITEBYTECODE in the children's environment if it is set.")
    args = parser.parse_args()
    env = dict(os.environ)
    if not args.no_bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    hecal = hecal_command()
    rows = {f'python -c "{BASELINE}"': [sys.executable, "-c", BASELINE],
            'python -c "import hecal"': [sys.executable, "-c", "import hecal"],
            'python -c "import hecal.cli"': [sys.executable, "-c", "import hecal.cli"],
            "typer app of two commands: --help": [sys.executable, "-c", TWO_COMMANDS, "--help"],
            "typer app of two commands: one": [sys.executable, "-c", TWO_COMMANDS, "one"],
            "hecal --help": [*hecal, "--help"],
            "hecal version": [*hecal, "version"]}
    for path in command_paths():
        rows[f"hecal {' '.join(path)} --help"] = [*hecal, *path, "--help"]
    times: dict[str, list[float]] = {name: [] for name in rows}
    for command in rows.values():  # warm-up: the disk cache and the bytecode files
        wall_time(command, env)
    for _ in range(args.repeats):
        for name, command in rows.items():
            times[name].append(wall_time(command, env))

    load = " ".join(f"{v:.1f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load average {load}; python "
          f"{platform.python_version()}; {' '.join(hecal)}; median of {args.repeats} fresh processes; bytecode "
          f"{'off' if env.get('PYTHONDONTWRITEBYTECODE') else 'cached'}")
    baseline = statistics.median(times[next(iter(rows))])
    width = max(len(name) for name in rows)
    print(f"{'command':<{width}}  {'median s':>8}  {'x baseline':>10}")
    for name, values in times.items():
        median = statistics.median(values)
        print(f"{name:<{width}}  {median:8.3f}  {median / baseline:10.2f}")


if __name__ == "__main__":
    main()
