"""Station plans shipped with hecal as YAML data files (installed as ``hecal.plans``)."""

from __future__ import annotations

from pathlib import Path

PLANS_DIR = Path(__file__).resolve().parent


def plan_path(name: str) -> Path:
    """Path of the shipped plan ``name`` (with or without ``.yaml``)."""
    return PLANS_DIR / (name if name.endswith(".yaml") else f"{name}.yaml")
