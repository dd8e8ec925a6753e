"""Hand-eye solvers behind :func:`hecal.calibrate`.

Closed forms take the robot-side poses ``M`` and ``target2cam`` (``(N, 4, 4)``, see
:mod:`hecal.geometry.motions`) and return ``(X, pairs)``; ``ml`` refines the best closed form.
"""

from __future__ import annotations

from hecal.calibration.options import METHODS
from hecal.calibration.solvers.chen import solve_chen
from hecal.calibration.solvers.opencv import OPENCV_METHODS, solve_opencv
from hecal.calibration.solvers.tsai import solve_tsai

CLOSED_FORMS = {"tsai": solve_tsai, "chen": solve_chen}

__all__ = ["CLOSED_FORMS", "METHODS", "OPENCV_METHODS", "solve_closed_form", "solve_opencv"]


def solve_closed_form(method: str, robot_poses, target2cam):
    """Dispatch a closed-form method by name; returns ``(X, pairs)``."""
    if method in CLOSED_FORMS:
        return CLOSED_FORMS[method](robot_poses, target2cam)
    return solve_opencv(robot_poses, target2cam, method)
