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

from hecal.calibration.analysis import MotionAnalysis, analyze
from hecal.calibration.pipeline import CalibrationResult, calibrate
from hecal.calibration.solvers import METHODS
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
