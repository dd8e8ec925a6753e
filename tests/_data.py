"""Where the real datasets the tests use live: ``tests/data/`` in this repository.

Each dataset folder carries a SOURCE.md (origin, licence, commit, what was changed) and the
upstream licence. A missing dataset is an error, not a skip: the tests must see real data.
"""

from pathlib import Path

import numpy as np
import yaml

DATA = Path(__file__).resolve().parent / "data"
MOVEIT = DATA / "moveit-eye-to-hand" / "pose_samples.json"
ROSI = DATA / "rosi-charuco-eye-to-hand"
#: The ChArUco board of the ROSI images (see its SOURCE.md).
ROSI_TARGET = {"type": "charuco", "columns": 5, "rows": 7, "square_size_m": 0.036195, "marker_size_m": 0.018256,
               "dictionary": "DICT_6X6_250"}

for _name in ("moveit-eye-to-hand", "rosi-charuco-eye-to-hand"):
    if not (DATA / _name / "SOURCE.md").is_file():
        raise RuntimeError(f"test dataset {DATA / _name} is missing: restore tests/data/ from the repository")


def rosi_robot_poses() -> tuple[list[str], np.ndarray]:
    """The ROSI set's image names and their flange poses ``(N, 4, 4)`` in the base (m), in the
    order of its ``cal_data_subset.yaml`` (poses given there as x, y, z and a quaternion xyzw)."""
    from hecal.geometry.se3 import make_transform, matrix_from_quaternion

    names, poses = [], []
    for entry in yaml.safe_load((ROSI / "cal_data_subset.yaml").read_text(encoding="utf-8"))["data"]:
        p = yaml.safe_load((ROSI / entry["pose"]).read_text(encoding="utf-8"))
        poses.append(make_transform(matrix_from_quaternion([p["qx"], p["qy"], p["qz"], p["qw"]], "xyzw"),
                                    [p["x"], p["y"], p["z"]]))
        names.append(entry["image"].split("/")[-1])
    return names, np.stack(poses)
