"""Where the shared real datasets are (read in place, never copied into the project).

``HECAL_SHARED_DATA`` if set, else ``../shared/data`` next to the repository, else
``/work/shared/data``. A missing dataset is an error, not a skip: the tests must see real data.
"""

import os
from pathlib import Path

_CANDIDATES = [
    os.environ.get("HECAL_SHARED_DATA"),
    Path(__file__).resolve().parents[2] / "shared" / "data",
    "/work/shared/data",
]


def _find() -> Path:
    for candidate in _CANDIDATES:
        if candidate and Path(candidate, "moveit-eye-to-hand").is_dir():
            return Path(candidate)
    raise RuntimeError(
        "the shared datasets are missing: set HECAL_SHARED_DATA to the folder that holds "
        "moveit-eye-to-hand/ and rosi-charuco-eye-to-hand/"
    )


SHARED_DATA = _find()
