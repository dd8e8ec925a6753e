"""The fault strings the fakes share: ``NAME@K`` (strike at station or move ``K``) or ``NAME`` (at once).

One grammar for the simulated cell (``sim://?fault=protective-stop@3``), the fake pan-tilt unit
(``FakePTU(fault="silence@2")``) and the fake UR controller (``--fault freeze``): a name from the
fake's list, optionally ``@`` and a whole number, case and spaces ignored.
"""

from __future__ import annotations

import re

from hecal.errors import BadInputError

_FAULT = re.compile(r"^\s*([a-z][a-z-]*)\s*(?:@\s*(\d+))?\s*$")
#: The index :func:`parse_fault` gives a fault written without ``@K``: it is active from the start.
AT_ONCE = -1


def parse_fault(text: str | None, names, *, index: str = "STATION", index_required: bool = True
                ) -> tuple[str, int] | None:
    """``"protective-stop@3"`` -> ``("protective-stop", 3)``; ``"silence"`` -> ``("silence", AT_ONCE)``
    when ``index_required`` is false; None or ``""`` -> None.

    Args:
        names: the fault names this fake knows.
        index: what ``K`` counts, for the message (``STATION``, ``MOVE``).
        index_required: whether ``NAME`` alone (from the start) is refused.

    Raises:
        BadInputError: not ``NAME@K`` (or ``NAME``), or a name not in ``names``; the message lists them.
    """
    if text is None or text == "":
        return None
    names = tuple(names)
    match = _FAULT.match(str(text).lower())
    if not match or match.group(1) not in names or (index_required and match.group(2) is None):
        forms = f"NAME@{index}" + ("" if index_required else " or NAME")
        raise BadInputError(
            f"fault {text!r} is not {forms}: NAME must be one of {', '.join(names)} (e.g. {names[0]}@3)"
        )
    return match.group(1), int(match.group(2)) if match.group(2) is not None else AT_ONCE


_BUMP = re.compile(r"^\s*(target|camera)\s*:\s*([^@]+?)\s*(?:@\s*(\d+))?\s*$")
_SIZE = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(mm|mrad)\s*$")
#: The directions a bump moves and turns its part in (unit vectors in the part's own frame).
BUMP_AXIS = (0.6, -0.48, 0.64)


def parse_bump(text: str | None, *, what: str = "bump") -> tuple[str, float, float, int] | None:
    """``"target:1mm,2mrad@6"`` -> ``("target", 0.001, 0.002, 6)``: the part (``target`` or ``camera``)
    moved by a translation (m) and turned by a rotation (rad) from move ``K`` on (without ``@K``: from
    the start); either size may be left out. None or ``""`` -> None.

    Raises:
        BadInputError: any other form, in one line showing a valid one.
    """
    if text is None or text == "":
        return None
    match = _BUMP.match(str(text).lower())
    sizes = {"mm": 0.0, "mrad": 0.0}
    ok = match is not None
    for part in (match.group(2).split(",") if ok else []):
        size = _SIZE.match(part)
        if size is None or sizes[size.group(2)] != 0.0:
            ok = False
            break
        sizes[size.group(2)] = float(size.group(1)) * 1e-3
    if not ok:
        raise BadInputError(f"{what} {text!r} is not PART:SIZES[@MOVE]: PART is target or camera, SIZES a length in "
                            "mm and/or an angle in mrad (e.g. target:1mm,2mrad@6)")
    return match.group(1), sizes["mm"], sizes["mrad"], int(match.group(3)) if match.group(3) else AT_ONCE
