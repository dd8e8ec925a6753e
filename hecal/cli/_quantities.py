"""Numbers with their units in an option's value: ``--accuracy 0.5mrad,0.5mm``, ``--sigma
1.5mrad,0.13mm,1.5mrad,0.08mm``, ``--guess 50mm,-20mm,40mm,0deg,0deg,90deg``.

The convention of every option that takes several quantities in one value: each number carries
its unit, rotations in rad, mrad, urad or deg and translations in m, cm, mm or um; they are read
into radians and metres. Light to import (every ``--help`` imports it): ``re`` and ``math`` only.
"""

from __future__ import annotations

import math
import re

#: Rotation units (to rad) and translation units (to m) a quantity may carry.
ROTATION_UNITS = {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "deg": math.pi / 180}
TRANSLATION_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6}
ROTATION, TRANSLATION = "rotation", "translation"
#: The units, as the one-line errors name them.
UNITS_TEXT = "rotations in mrad, rad, urad or deg; translations in mm, m, cm or um"

_QUANTITY = re.compile(r"\s*([-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?)\s*([a-z]*)\s*")


def quantity(text: str) -> tuple[float, str | None, float] | None:
    """``(number, kind, value_si)`` of one part such as ``-20mm`` (``kind`` :data:`ROTATION` or
    :data:`TRANSLATION`); a bare number gives ``(number, None, number)``; anything else (an unknown
    unit, not a finite number) None."""
    match = _QUANTITY.fullmatch(text.lower())
    if match is None or not math.isfinite(float(match.group(1))):
        return None
    number, unit = float(match.group(1)), match.group(2)
    if not unit:
        return number, None, number
    if unit in ROTATION_UNITS:
        return number, ROTATION, number * ROTATION_UNITS[unit]
    if unit in TRANSLATION_UNITS:
        return number, TRANSLATION, number * TRANSLATION_UNITS[unit]
    return None


def quantities(text: str, kinds: tuple[str, ...], bare_scale: tuple[float, ...]) -> list[float] | None:
    """The SI values of ``text``, one comma-separated part per entry of ``kinds``, each part with a
    unit of its kind; or, with no unit anywhere, the bare numbers times ``bare_scale`` (the units
    these options took before they carried their own). None when the text is neither."""
    parts = [quantity(part) for part in str(text).split(",")]
    if len(parts) != len(kinds) or any(part is None for part in parts):
        return None
    if all(kind is None for _, kind, _ in parts):
        return [number * scale for (number, _, _), scale in zip(parts, bare_scale)]
    if [kind for _, kind, _ in parts] != list(kinds):
        return None
    return [value for _, _, value in parts]
