"""The checks of a session folder: ``DIR/checks.jsonl``, one JSON line per ``hecal check`` of its
result (time, figures, verdict, what moved), and ``DIR/checks/``, each check's own session folder
(its frames and station records). Appended by :mod:`hecal.jobs.check`, read by the report."""

from __future__ import annotations

import json
import os
from pathlib import Path

from hecal.errors import BadInputFileError
from hecal.fileio import jsonable

#: The file in the session folder that every check appends one line to.
CHECKS_FILE = "checks.jsonl"
#: The folder in the session folder that holds each check's own frames and records.
CHECKS_DIR = "checks"


def checks_so_far(session_dir) -> int:
    """How many lines ``session_dir/checks.jsonl`` holds (0 without the file)."""
    path = Path(session_dir) / CHECKS_FILE
    if not path.is_file():
        return 0
    with open(path, "rb") as handle:
        return sum(1 for line in handle if line.strip())


def append_check(session_dir: Path, entry: dict) -> Path:
    """Append ``entry`` as one line to ``session_dir/checks.jsonl``, flushed and fsync'ed."""
    path = Path(session_dir) / CHECKS_FILE
    line = json.dumps(jsonable(entry), sort_keys=False) + "\n"
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot append the check ({exc.strerror or exc}); its frames are in "
                                f"{session_dir / CHECKS_DIR}") from None
    try:
        os.write(fd, line.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)
    return path


def read_checks(session_dir) -> tuple[list[dict], list[str]]:
    """The checks of ``session_dir/checks.jsonl`` in file order, and one line per line that is not one
    (skipped); both empty when there is no such file."""
    path = Path(session_dir) / CHECKS_FILE
    if not path.is_file():
        return [], []
    checks, problems = [], []
    text = path.read_text(encoding="utf-8", errors="replace")
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except ValueError:
            entry = None
        if not isinstance(entry, dict) or "verdict" not in entry or "time_utc" not in entry:
            problems.append(f"{path}, line {number}: not a check, skipped")
            continue
        checks.append(entry)
    return checks, problems
