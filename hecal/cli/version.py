"""``hecal version``."""

import platform

import cv2
import numpy as np
import typer

from hecal import __version__
from hecal.cli._app import app


def version_string() -> str:
    return (
        f"hecal {__version__} (python {platform.python_version()}, numpy {np.__version__}, "
        f"opencv {cv2.__version__})"
    )


@app.command("version")
def version_command() -> None:
    """Print the hecal version (and those of Python, numpy and OpenCV)."""
    typer.echo(version_string())
