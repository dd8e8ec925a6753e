"""Where the real datasets the tests use live: ``tests/data/`` in this repository.

Each dataset folder carries a SOURCE.md (origin, licence, commit, what was changed) and the
upstream licence. A missing dataset is an error, not a skip: the tests must see real data.
"""

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"

for _name in ("moveit-eye-to-hand", "rosi-charuco-eye-to-hand"):
    if not (DATA / _name / "SOURCE.md").is_file():
        raise RuntimeError(f"test dataset {DATA / _name} is missing: restore tests/data/ from the repository")
