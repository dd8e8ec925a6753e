"""Console output shared by the commands: one-line errors, JSON, result files.

Light to import (``hecal version`` and every ``--help`` import it): rich's console, PyYAML and numpy
only when something is printed or written.
"""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from hecal.errors import BadInputFileError, HecalError, one_line

if TYPE_CHECKING:
    from rich.console import Console

#: The width of the output when stdout is not a terminal (a pipe, a file): wide enough that no table
#: cell is cut to ``…``; rich's default there is 80 columns (or $COLUMNS), which truncates numbers.
PIPED_WIDTH = 1000


def stdout_console() -> Console:
    """A console on the current ``sys.stdout`` (so test runners that swap it capture the output);
    piped, it is :data:`PIPED_WIDTH` wide, so tables are as wide as their contents."""
    from rich.console import Console

    console = Console(highlight=False, soft_wrap=True)
    if not console.is_terminal:
        console.width = PIPED_WIDTH
    return console


def print_table(console: Console, table) -> None:
    """Print a rich ``table`` as a table when the console is wide enough for every cell, else as
    :func:`stacked_lines`: a cell is never cut to ``…`` (a 40-column terminal)."""
    from rich.measure import Measurement
    from rich.text import Text

    if Measurement.get(console, console.options.update_width(PIPED_WIDTH), table).maximum <= console.width:
        console.print(table)
        return
    for line in stacked_lines(table):
        console.print(Text(line))


def stacked_lines(table) -> list[str]:
    """A rich ``table`` as plain lines for a narrow console: its title, then per row its first cell
    and one ``header: value`` line for each other cell (a table without a header, a matrix: each
    row's cells on one line, right-aligned in columns one space apart)."""
    from rich.text import Text

    def plain(cell) -> str:
        return cell.plain if isinstance(cell, Text) else str(cell)

    columns = [[plain(cell) for cell in column.cells] for column in table.columns]
    headers = [plain(column.header) for column in table.columns]
    widths = [max(map(len, cells), default=0) for cells in columns]
    lines = [plain(table.title)] if table.title else []
    for cells in zip(*columns):
        if not table.show_header:
            lines.append(" ".join(cell.rjust(width) for cell, width in zip(cells, widths)))
            continue
        lines.append(f"{headers[0]} {cells[0]}:" if headers[0] else f"{cells[0]}:")
        lines.extend(f"  {header}: {cell}" for header, cell in zip(headers[1:], cells[1:]) if cell)
    return lines


def print_error(error: BaseException) -> None:
    """``error: <message>`` as one red line on stderr, never wrapped."""
    from rich.console import Console
    from rich.text import Text

    console = Console(stderr=True, highlight=False, soft_wrap=True)
    message = one_line(error)
    console.print(Text("error: ", style="bold red") + Text(message))


def print_warning(message: str, console: Console | None = None, label: str = "warning") -> None:
    from rich.console import Console
    from rich.text import Text

    console = console or Console(stderr=True, highlight=False, soft_wrap=True)
    console.print(Text(f"{label}: ", style="bold yellow") + Text(one_line(message), style="yellow"))


def handle_errors(command):
    """Turn a :class:`HecalError` raised by ``command`` into one line and its exit code, and so an
    output that cannot be written to stdout (a full disk, ``> /dev/full``): exit 2, files already
    written are kept."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except HecalError as error:
            print_error(error)
            raise typer.Exit(error.exit_code) from None
        except OSError as error:
            if not _writing_stdout(error):
                raise
            print_error(f"cannot write the output to stdout ({error.strerror or error}): free space where it goes, "
                        "or send it elsewhere")
            raise typer.Exit(BadInputFileError.exit_code) from None

    return wrapper


def _writing_stdout(error: OSError) -> bool:
    """True when ``error`` came from writing to stdout: the innermost frame of its traceback (rich's
    or click's write) holds stdout, or a console on it. Then stdout is pointed at the null device,
    so the flush at exit does not fail again."""
    tb = error.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    stdout = sys.stdout
    streams = {id(stdout), id(getattr(stdout, "buffer", stdout))}

    def on_stdout(value) -> bool:
        try:
            return any(id(v) in streams for v in (value, getattr(value, "file", None), getattr(value, "buffer", None)))
        except Exception:  # an attribute that cannot be read is not a stream
            return False

    if tb is None or not any(on_stdout(v) for v in tb.tb_frame.f_locals.values()):
        return False
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, stdout.fileno())
        os.close(null)
    except (OSError, ValueError, AttributeError):
        pass  # a test runner's stdout has no descriptor: nothing flushes it at exit
    return True


def dumps_json(data: dict) -> str:
    from hecal.fileio import jsonable

    return json.dumps(jsonable(data), indent=2, allow_nan=False)


def write_data_file(path: Path, data: dict) -> Path:
    """Write ``data`` as YAML if ``path`` ends ``.yaml`` / ``.yml``, else as JSON."""
    import yaml

    from hecal.fileio import jsonable

    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        text = yaml.safe_dump(jsonable(data), sort_keys=False)
    else:
        text = dumps_json(data) + "\n"
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return path
