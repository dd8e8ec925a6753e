"""Loading pose pairs for the commands."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hecal.calibration.posefiles import PosePairs


def load_poses(poses, format: str = "auto", units: str = "m") -> PosePairs:
    """:class:`PosePairs` from a path (see :func:`hecal.calibration.posefiles.load_pose_pairs`), or as given.

    A hecal CSV names the unit in its header, so the reader itself refuses ``_m`` columns that
    hold millimetres, naming the ``_mm`` headers (``--units mm`` cannot fix them).
    """
    from hecal.calibration.posefiles import PosePairs, load_pose_pairs

    if isinstance(poses, PosePairs):
        return poses
    return load_pose_pairs(poses, format=format, units=units)
