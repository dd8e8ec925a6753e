"""Shared by every test folder: tests/ mirrors the packages (geometry/, vision/, ..., drivers/,
fakes/), and the helpers beside this file (_data: the real datasets in tests/data; _cells: random
cells) and the test modules others import from are importable by their plain names."""

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
for folder in [HERE, *sorted(p for p in HERE.iterdir() if p.is_dir() and p.name not in ("data", "__pycache__"))]:
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))


@pytest.fixture
def fresh_cells():
    """New simulated cells before and after the test (``hecal.fakes.cell`` keeps one per URI);
    a module asks for it with ``pytestmark = pytest.mark.usefixtures("fresh_cells")``."""
    from hecal.fakes import cell as sim

    sim.reset_cells()
    yield
    sim.reset_cells()
