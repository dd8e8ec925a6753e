"""hecal: hand-eye calibration for real robot cells.

Conventions: transforms are ``(4, 4)`` numpy arrays named ``src2dst`` (they map points from
frame ``src`` into ``dst``); stacks are ``(N, 4, 4)``; metres and radians inside.
"""

import os as _os

# hecal's linear algebra is many small problems: OpenBLAS's thread pool only adds contention
# (the same ml solve measured 21 ms single-threaded and up to 10x slower threaded on a loaded
# 2-core machine). It takes effect when hecal is imported before numpy (the CLI); an explicit
# setting of the user's wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from typing import TYPE_CHECKING

from hecal.calibration.options import METHODS
from hecal.errors import (
    BadInputError,
    BadInputFileError,
    DegenerateMotionError,
    DriverInitError,
    DriverNotAvailableError,
    DriverOperationError,
    DriverTimeoutError,
    HecalError,
    SolverError,
    TargetNotFoundError,
)

if TYPE_CHECKING:
    from hecal.calibration.analysis import MotionAnalysis, analyze
    from hecal.calibration.pipeline import CalibrationResult, calibrate
    from hecal.geometry.noise import NoiseModel

__version__ = "0.1.0"

__all__ = [
    "METHODS",
    "BadInputError",
    "BadInputFileError",
    "CalibrationResult",
    "DegenerateMotionError",
    "DriverInitError",
    "DriverNotAvailableError",
    "DriverOperationError",
    "DriverTimeoutError",
    "HecalError",
    "MotionAnalysis",
    "NoiseModel",
    "SolverError",
    "TargetNotFoundError",
    "analyze",
    "calibrate",
]

#: The public names that need numpy (or more), by module: imported on first use (PEP 562), so
#: ``import hecal`` (and with it the command line) stays cheap.
_LAZY = {
    "CalibrationResult": "hecal.calibration.pipeline",
    "MotionAnalysis": "hecal.calibration.analysis",
    "NoiseModel": "hecal.geometry.noise",
    "analyze": "hecal.calibration.analysis",
    "calibrate": "hecal.calibration.pipeline",
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next look-up is a plain one
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
