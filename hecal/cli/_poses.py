"""Loading pose pairs for the commands, with the checks every command shares."""

import numpy as np

from hecal.calibration.pipeline import MAX_PLAUSIBLE_TRANSLATION_M
from hecal.calibration.posefiles import PosePairs, load_pose_pairs
from hecal.errors import BadInputFileError


def load_poses(poses, format: str = "auto", units: str = "m") -> PosePairs:
    """:class:`PosePairs` from a path (see :func:`hecal.calibration.posefiles.load_pose_pairs`), or as given.

    A hecal CSV names the unit in its header, so ``--units mm`` cannot fix one whose ``_m``
    columns hold millimetres: say so here, before the solver's generic advice.
    """
    if isinstance(poses, PosePairs):
        return poses
    pairs = load_pose_pairs(poses, format=format, units=units)
    if pairs.format == "csv":
        largest = float(
            max(np.max(np.abs(stack[:, :3, 3])) for stack in (pairs.gripper2base, pairs.target2cam))
        )
        if largest > MAX_PLAUSIBLE_TRANSLATION_M:
            raise BadInputFileError(
                f"{pairs.source}: translations reach {largest:g} m, which is not metres for a "
                "robot cell: if the file holds millimetres, name its translation columns _mm "
                "(gripper2base_x_mm, ...) instead of _m"
            )
    return pairs
