"""hecal: hand-eye calibration for real robot cells.

Conventions: transforms are ``(4, 4)`` numpy arrays named ``src2dst`` (they map points from
frame ``src`` into ``dst``); stacks are ``(N, 4, 4)``; metres and radians inside.
"""

from hecal.analysis import MotionAnalysis, analyze
from hecal.calibrate import CalibrationResult, calibrate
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
from hecal.noise import NoiseModel
from hecal.solvers import METHODS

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
