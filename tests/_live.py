"""Following a command's live page while it runs: the page's status at each station it prints."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class FollowedRun:
    """A finished command, the page's ``status.json`` read as each ``  station`` line was printed,
    the first ``frame.jpg`` (when asked for) and the page's URL."""

    returncode: int
    stderr: str
    url: str | None
    statuses: list = field(default_factory=list)
    frames: list = field(default_factory=list)


def follow_page(arguments: list[str], timeout_s: float, first_frame: bool = False) -> FollowedRun:
    """Run ``hecal ARGUMENTS`` (which print ``live view: URL`` first) and read the page's status at
    every station line; each station is on the page before its line is printed. Killed after
    ``timeout_s``."""
    command = [str(Path(sys.executable).parent / "hecal"), *arguments]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    timer = threading.Timer(timeout_s, process.kill)
    timer.start()
    run = FollowedRun(0, "", None)
    try:
        for line in process.stdout:
            if line.startswith("live view: "):
                run.url = line.split()[2]
            elif line.startswith("  station ") and run.url:
                with urllib.request.urlopen(run.url + "status.json", timeout=10) as answer:
                    run.statuses.append(json.loads(answer.read()))
                if first_frame and not run.frames:
                    with urllib.request.urlopen(run.url + "frame.jpg", timeout=10) as answer:
                        run.frames.append(answer.read())
        process.wait(60)
    finally:
        timer.cancel()
    run.returncode, run.stderr = process.returncode, process.stderr.read()
    return run
