"""A plan from the broker is kept by a robot only if it is shaped like a plan
(agents.robot.receive.plan_problem): the malformed plan of issue 12 is refused."""

from __future__ import annotations

import math

import pytest

from agents.robot.receive import plan_problem

GOOD = {"schedules": {"ugv-1": [{"action": "a", "start_s": 0, "finish_s": 2.5}], "mm-1": []}}


def test_a_plan_passes() -> None:
    assert plan_problem(GOOD) is None


@pytest.mark.parametrize("plan, where", [
    ({"schedules": {"ugv-1": "notalist"}}, "schedules.ugv-1 is not a list"),
    ({}, "no schedules"),
    ("plan", "no schedules"),
    ({"schedules": []}, "no schedules"),
    ({"schedules": {"ugv-1": [3]}}, "schedules.ugv-1[0]"),
    ({"schedules": {"ugv-1": [{"action": 1, "start_s": 0, "finish_s": 1}]}}, "[0]"),
    ({"schedules": {"ugv-1": [{"action": "a", "start_s": "0", "finish_s": 1}]}}, "[0]"),
    ({"schedules": {"ugv-1": [{"action": "a", "start_s": True, "finish_s": 1}]}}, "[0]"),
    ({"schedules": {"ugv-1": [{"action": "a", "start_s": 0, "finish_s": math.nan}]}}, "[0]"),
    ({"schedules": {"ugv-1": [{"action": "a", "start_s": 2, "finish_s": 1}]}}, "[0]"),
    ({"schedules": {"ugv-1": [{"action": "a", "start_s": 0}]}}, "[0]"),
])
def test_malformed_plans_are_named(plan: object, where: str) -> None:
    why = plan_problem(plan)
    assert why is not None and where in why
