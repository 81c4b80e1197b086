"""A plan from the broker is kept by a robot only if it is a plan (``Plan.from_json``, the
one check, in ``agents.robot.receive.keep_plan``): the malformed plan of issue 12 is refused
and the plan in force stays."""

from __future__ import annotations

import copy
import math
import threading
from types import SimpleNamespace
from typing import Any

import pytest

from agents.robot.receive import keep_plan
from mission.errors import MissionError
from mission.plan import Plan

GOOD: dict[str, Any] = {
    "mission": "m", "makespan_s": 2.5, "cost_kj": 1.0,
    "schedules": {"ugv-1": [{"action": "a", "start_s": 0, "finish_s": 2.5}], "mm-1": []},
}
BAD_ENTRIES: list[tuple[Any, str]] = [
    ("notalist", "schedules.ugv-1"),
    ([3], "schedules.ugv-1[0]"),
    ([{"action": 1, "start_s": 0, "finish_s": 1}], "action"),
    ([{"action": "a", "start_s": "0", "finish_s": 1}], "start_s"),
    ([{"action": "a", "start_s": True, "finish_s": 1}], "start_s"),
    ([{"action": "a", "start_s": 0, "finish_s": math.nan}], "finish_s"),
    ([{"action": "a", "start_s": 0, "finish_s": math.inf}], "finish_s"),
    ([{"action": "a", "start_s": 2, "finish_s": 1}], "before start_s"),
    ([{"action": "a", "start_s": 0}], "finish_s"),
]


def _with(entries: Any) -> dict[str, Any]:
    plan = copy.deepcopy(GOOD)
    plan["schedules"]["ugv-1"] = entries
    return plan


def test_a_plan_passes() -> None:
    assert Plan.from_json(GOOD).schedules["ugv-1"][0].finish_s == 2.5


@pytest.mark.parametrize("entries, where", BAD_ENTRIES)
def test_malformed_plans_are_named(entries: Any, where: str) -> None:
    with pytest.raises(MissionError) as err:
        Plan.from_json(_with(entries))
    assert where in str(err.value)


@pytest.mark.parametrize("plan", [{"schedules": []}, "plan", {}])
def test_not_plans_at_all(plan: Any) -> None:
    with pytest.raises(MissionError):
        Plan.from_json(plan)


def _robot() -> SimpleNamespace:
    return SimpleNamespace(rid="ugv-1", plan=None, plan_revision=-1, own_schedule=[],
                           ignored=0, state_lock=threading.Lock())


def test_the_robot_keeps_a_plan_and_refuses_a_malformed_one_after_it() -> None:
    r = _robot()
    keep_plan(r, GOOD, 1)  # type: ignore[arg-type]
    assert r.plan_revision == 1 and [e["action"] for e in r.own_schedule] == ["a"]
    keep_plan(r, _with("notalist"), 2)  # type: ignore[arg-type]
    assert r.plan_revision == 1 and r.ignored == 1 and r.plan.schedules["ugv-1"][0].action == "a"
