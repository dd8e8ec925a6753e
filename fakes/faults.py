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
