"""``hecal version``.

The numpy and OpenCV versions come from the names of their installed distributions' ``.dist-info``
folders when the modules are not loaded yet: importing them only to print their version took most
of the command's time (and :mod:`importlib.metadata` alone a good part of what is left).
"""

import os
import platform
import re
import sys

import typer

from hecal import __version__
from hecal.cli._app import app

#: The wheels OpenCV's Python module ``cv2`` comes in; their version is ``cv2.__version__`` and a build number.
OPENCV_DISTRIBUTIONS = ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless",
                        "opencv-contrib-python")


def _normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def _installed(distribution: str) -> str | None:
    """The version of ``distribution`` on the first ``sys.path`` entry holding its ``NAME-VERSION.dist-info``
    folder (the wheel's layout; what :func:`importlib.metadata.version` reads there), or None."""
    wanted = _normalized(distribution)
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for name in names:
            if name.endswith(".dist-info"):
                found, _, version = name[: -len(".dist-info")].partition("-")
                if version and _normalized(found) == wanted:
                    return version
    return None


def numpy_version() -> str:
    """``numpy.__version__``, without importing numpy when it is installed as a distribution."""
    if "numpy" not in sys.modules:
        found = _installed("numpy")
        if found is not None:
            return found
    import numpy

    return numpy.__version__


def opencv_version() -> str:
    """``cv2.__version__`` (``4.10.0``: a wheel's ``4.10.0.84`` without its build number), without importing
    OpenCV when one of :data:`OPENCV_DISTRIBUTIONS` is installed."""
    if "cv2" not in sys.modules:
        for distribution in OPENCV_DISTRIBUTIONS:
            found = _installed(distribution)
            if found is not None:
                return ".".join(found.split(".")[:3])
    import cv2

    return cv2.__version__


def version_string() -> str:
    return (
        f"hecal {__version__} (python {platform.python_version()}, numpy {numpy_version()}, "
        f"opencv {opencv_version()})"
    )


@app.command("version")
def version_command() -> None:
    """Print the hecal version (and those of Python, numpy and OpenCV)."""
    typer.echo(version_string())
