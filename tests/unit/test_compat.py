"""``mission.compat.StrEnum`` behaves as Python 3.11's ``enum.StrEnum`` under every supported
Python (the suite runs on 3.10, where it is the project's own, and on 3.11+), and the
project's string enums are built on it: members are their strings wherever they go (status
objects, progress messages, log lines, JSON)."""

from __future__ import annotations

import json
import sys

import pytest

from mission.compat import StrEnum


class Colour(StrEnum):
    RED = "red"
    DARK_GREEN = "dark-green"


def test_members_are_their_values_as_strings():
    assert Colour.RED == "red" and isinstance(Colour.RED, str)
    assert str(Colour.DARK_GREEN) == "dark-green"
    assert f"{Colour.RED}" == "red" and f"{Colour.RED:>5}" == "  red"
    assert "%s" % Colour.RED == "red"  # noqa: UP031 - as the log lines format it
    assert json.dumps({"c": Colour.RED}) == '{"c": "red"}'
    assert Colour("dark-green") is Colour.DARK_GREEN
    assert Colour.RED in ("red", "blue")
    assert {"red": 1}[Colour.RED] == 1


def test_the_standard_library_one_from_3_11():
    if sys.version_info < (3, 11):
        pytest.skip("Python 3.10: the project's own StrEnum")
    import enum

    assert StrEnum is enum.StrEnum


def test_the_projects_enums_are_str_enums():
    from agents.broker.state import Phase
    from agents.robot.phase import RobotPhase
    from mission.result import SolveStatus

    for enum_type in (Phase, RobotPhase, SolveStatus):
        assert issubclass(enum_type, StrEnum)
        for member in enum_type:
            assert str(member) == member.value == f"{member}"
            assert json.loads(json.dumps(member)) == member.value
