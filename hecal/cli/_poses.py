"""Loading pose pairs for the commands."""

from hecal.calibration.posefiles import PosePairs, load_pose_pairs


def load_poses(poses, format: str = "auto", units: str = "m") -> PosePairs:
    """:class:`PosePairs` from a path (see :func:`hecal.calibration.posefiles.load_pose_pairs`), or as given.

    A hecal CSV names the unit in its header, so the reader itself refuses ``_m`` columns that
    hold millimetres, naming the ``_mm`` headers (``--units mm`` cannot fix them).
    """
    if isinstance(poses, PosePairs):
        return poses
    return load_pose_pairs(poses, format=format, units=units)
