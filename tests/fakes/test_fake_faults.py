"""One fault grammar for the fakes (hecal.fakes.faults): NAME@K, or NAME alone where a fake allows it."""

import pytest

from hecal.errors import BadInputError
from hecal.fakes import ptu, ur_controller
from hecal.fakes.faults import AT_ONCE, parse_fault

CELL = ("protective-stop", "disconnect", "unreachable")


def test_name_at_index_with_case_and_spaces_ignored():
    assert parse_fault("Protective-Stop @ 3", CELL) == ("protective-stop", 3)
    assert parse_fault(None, CELL) is None and parse_fault("", CELL) is None
    assert parse_fault("silence", ptu.FAULTS, index="MOVE", index_required=False) == ("silence", AT_ONCE)


@pytest.mark.parametrize("text, says", [
    ("explode@2", "fault 'explode@2' is not NAME@STATION: NAME must be one of protective-stop, disconnect, "
                  "unreachable (e.g. protective-stop@3)"),
    ("protective-stop", "fault 'protective-stop' is not NAME@STATION: "),
    ("disconnect@x", "fault 'disconnect@x' is not NAME@STATION: "),
])
def test_a_bad_fault_is_one_line_listing_the_names(text, says):
    with pytest.raises(BadInputError) as caught:
        parse_fault(text, CELL)
    assert str(caught.value).startswith(says)


def test_the_fakes_share_it():
    assert ptu.parse_fault("garbage@3") == ("garbage", 3) and ptu.parse_fault("silence") == ("silence", -1)
    with pytest.raises(BadInputError, match="is not NAME@MOVE or NAME: NAME must be one of garbage, silence"):
        ptu.FakePTU(fault="meltdown")
    assert ur_controller.parse_faults(["freeze", "disconnect@2"]) == ({2: "disconnect"}, ["freeze"])
