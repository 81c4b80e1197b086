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


#: the mission GOOD is a plan of: ugv-1 can do "a", mm-1 "b"
MISSION: dict[str, Any] = {
    "name": "m",
    "robots": [{"id": "ugv-1", "type": "ugv", "start": "p", "speed_mps": 1.0, "power_w": 1.0},
               {"id": "mm-1", "type": "mm", "start": "p", "speed_mps": 1.0, "power_w": 1.0}],
    "locations": {"p": [0, 0]},
    "tree": {"id": "root", "q": "AND", "children": [{"action": "a"}, {"action": "b"}]},
    "actions": [{"id": "a", "at": "p", "by": {"ugv": {"duration_s": 2.5, "cost_kj": 1.0}}},
                {"id": "b", "at": "p", "by": {"mm": {"duration_s": 1.0, "cost_kj": 1.0}}}],
}


def _robot(with_mission: bool = True) -> SimpleNamespace:
    from mission.problem import compile_mission

    problem = compile_mission(copy.deepcopy(MISSION), "test") if with_mission else None
    return SimpleNamespace(rid="ugv-1", plan=None, plan_revision=-1, own_schedule=[],
                           ignored=0, state_lock=threading.Lock(), problem=problem)


def test_the_robot_keeps_a_plan_and_refuses_a_malformed_one_after_it() -> None:
    r = _robot()
    keep_plan(r, GOOD, 1)  # type: ignore[arg-type]
    assert r.plan_revision == 1 and [e["action"] for e in r.own_schedule] == ["a"]
    keep_plan(r, _with("notalist"), 2)  # type: ignore[arg-type]
    assert r.plan_revision == 1 and r.ignored == 1 and r.plan.schedules["ugv-1"][0].action == "a"


def _entry(action: str, start: float = 0.0, finish: float = 1.0) -> dict[str, Any]:
    return {"action": action, "start_s": start, "finish_s": finish}


#: plans shaped like plans that are not plans of the mission in force, and what is named
NOT_OF_THE_MISSION: list[tuple[dict[str, Any], str]] = [
    (dict(GOOD, mission="other"), "mission"),
    (_with([_entry("zz")]), "'zz' is not an action of the mission"),
    (_with([_entry("b")]), "ugv-1 cannot do 'b'"),
    (_with([_entry("a"), _entry("a", 2, 3)]), "'a' is in the plan twice"),
    (_with([_entry("a", -5.0, 1.0)]), "before the plan's start"),
    (dict(GOOD, schedules={**GOOD["schedules"], "rogue-9": [_entry("a")]}),
     "schedules.rogue-9: not a robot of the mission"),
    (dict(GOOD, makespan_s=math.inf), "makespan_s"),
    (dict(GOOD, cost_kj=-1.0), "cost_kj"),
]


@pytest.mark.parametrize("plan, named", NOT_OF_THE_MISSION)
def test_a_replanned_plan_not_of_the_mission_is_not_kept(plan: dict[str, Any],
                                                          named: str) -> None:
    """The first plan is kept; a later revision (a replan) that is not a plan of the mission
    in force is not, and the problem is named."""
    from mission.plan import plan_problems

    r = _robot()
    keep_plan(r, GOOD, 0)  # type: ignore[arg-type]
    keep_plan(r, dict(plan, revision=1), 1)  # type: ignore[arg-type]
    assert r.plan_revision == 0 and r.ignored == 1
    assert [e["action"] for e in r.own_schedule] == ["a"]
    problems = [str(i) for i in plan_problems(r.problem, Plan.from_json(plan))]
    assert any(named in p for p in problems), problems


def test_a_lost_robots_empty_row_and_a_valid_replan_are_kept() -> None:
    r = _robot()
    keep_plan(r, dict(GOOD, schedules={**GOOD["schedules"], "gone-1": []}), 0)  # type: ignore[arg-type]
    assert r.plan_revision == 0
    replan = _with([_entry("a", 0, 2.5), ])
    replan["schedules"]["mm-1"] = [_entry("b", 3.0, 4.0)]
    keep_plan(r, dict(replan, revision=1), 1)  # type: ignore[arg-type]
    assert r.plan_revision == 1 and r.ignored == 0


def test_no_plan_is_kept_before_a_mission() -> None:
    r = _robot(with_mission=False)
    keep_plan(r, GOOD, 0)  # type: ignore[arg-type]
    assert r.plan is None and r.ignored == 1


def test_a_robot_benched_at_consensus_keeps_a_revision_that_carries_the_whole_mission() -> None:
    """A robot restarted during planning is out of the consensus roster (no agent); when it
    is back, the broker's revision gives it work and carries the whole mission
    (``execution.mission``): the robot checks the plan against that, not against nothing
    (soak seed 357: every revision refused, 80 actions abandoned)."""
    roster = copy.deepcopy(MISSION)
    roster["robots"] = [x for x in roster["robots"] if x["id"] != "ugv-1"]
    r = _robot(with_mission=False)
    r.mid, r.amended = "m", None
    r.mission = SimpleNamespace(mission=roster, source="test", criteria_override=None)
    revision = dict(GOOD, revision=1, execution={"mission": copy.deepcopy(MISSION)})
    keep_plan(r, revision, 1)  # type: ignore[arg-type]
    assert r.plan_revision == 1 and r.ignored == 0
    assert [e["action"] for e in r.own_schedule] == ["a"]
    keep_plan(r, dict(GOOD, revision=2), 2)  # type: ignore[arg-type]  # no mission: no check
    assert r.plan_revision == 1 and r.ignored == 1


def test_a_roster_revision_after_consensus_is_the_mission_the_plans_are_checked_against(
        ) -> None:
    """Soak seed 10158 (load 60): ugv-1 rebuilt its agent for roster revision 1 (mm-1
    lost) for 64 s, the team agreed meanwhile on revision 2 (mm-1 back), and ugv-1, serving,
    refused every plan: mm-1 was no robot of its mission. A newer revision while serving is
    compiled and in force for the plans to come; an older one, or a garbled one, is not."""
    from agents.robot.phase import RobotPhase
    from agents.robot.receive import on_mission
    from mission.problem import compile_mission
    from transport.messages import mission_digest

    alone = copy.deepcopy(MISSION)
    alone["robots"] = alone["robots"][:1]
    alone["actions"] = alone["actions"][:1]
    alone["tree"] = {"id": "root", "q": "AND", "children": [{"action": "a"}]}
    r = _robot()
    r.problem = compile_mission(copy.deepcopy(alone), "test")
    r.mid, r.amended, r.stale, r.bad_missions = "m", None, 0, 0
    r.phase = RobotPhase.SERVING
    r.mission = SimpleNamespace(revision=1, digest="d1", mission=alone)
    both = dict(GOOD, schedules={"ugv-1": [_entry("a", 0, 2.5)], "mm-1": [_entry("b", 0, 1)]})
    keep_plan(r, both, 1)  # type: ignore[arg-type]
    assert r.plan_revision == -1 and r.ignored == 1  # mm-1 is no robot of revision 1

    def msg(revision: int, mission: dict[str, Any], digest: str | None = None) -> Any:
        return SimpleNamespace(sender="broker", revision=revision, mission=mission,
                               criteria_override=None, robots=["ugv-1", "mm-1"], source="m",
                               digest=digest or mission_digest(mission, None))

    on_mission(r, msg(2, copy.deepcopy(MISSION), digest="garbled"))  # type: ignore[arg-type]
    assert r.mission.revision == 1 and r.bad_missions == 1
    on_mission(r, msg(2, copy.deepcopy(MISSION)))  # type: ignore[arg-type]
    assert r.mission.revision == 2 and r.problem.robot_ids == ["ugv-1", "mm-1"]
    keep_plan(r, both, 2)  # type: ignore[arg-type]
    assert r.plan_revision == 2 and [e["action"] for e in r.own_schedule] == ["a"]
    on_mission(r, msg(1, copy.deepcopy(alone)))  # type: ignore[arg-type]
    assert r.mission.revision == 2 and r.stale == 1
