"""The typed plan (mission.plan.Plan): the contract's JSON in, the same JSON out, a schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.search.greedy import solve_greedy
from agents.search.solve import solve
from agents.search.stop import MaxIterations
from mission.errors import MissionError
from mission.plan import Plan, ScheduledAction, Stats, build_plan, plan_dict
from mission.problem import compile_mission
from scenarios import resolve

SHIPPED = (
    [("greenhouse", s) for s in range(1, 6)]
    + [(f"jobshop:{n}", None) for n in ("ft06", "ft10", "la01")]
    + [(f"fjsp:mk{i:02d}", None) for i in range(1, 11)]
    + [(f"cmdvrp:p0{i}", None) for i in range(1, 6)]
    + [("cmdvrp:p01+prec", None), ("cmdvrp:p01:closed", None),
       (str(Path(__file__).parents[1] / "data" / "tiny.yaml"), None)]
)


def _json_plan(name: str, setup: int | None) -> dict:
    data, source = resolve(name, setup)
    result = solve_greedy(compile_mission(data, source))
    assert result.feasible
    plan = result.plan()
    # as written to a file: json text, read back
    return json.loads(json.dumps(plan if isinstance(plan, dict) else plan.to_json(), indent=1))


@pytest.mark.parametrize(("name", "setup"), SHIPPED)
def test_every_shipped_scenario_round_trips_and_validates(name, setup):
    written = _json_plan(name, setup)
    plan = Plan.model_validate(written)
    assert plan.to_json() == written
    assert json.loads(plan.dumps()) == written
    # every key written is a property of the schema, every required one is written
    schema = Plan.model_json_schema()
    assert set(written) <= set(schema["properties"])
    assert set(schema["required"]) <= set(written)


def test_text_is_byte_identical_to_the_dict_json():
    written = _json_plan("greenhouse", 4)
    assert Plan.model_validate(written).dumps() == json.dumps(written, indent=1)


def test_cbm_plan_keeps_the_solver_stats():
    data, source = resolve("greenhouse", 5)
    problem = compile_mission(data, source)
    result = solve(problem, stop=MaxIterations(50), seed=3, agents=2)
    written = result.plan() if isinstance(result.plan(), dict) else result.plan().to_json()
    written = json.loads(json.dumps(written))
    plan = Plan.model_validate(written)
    assert plan.stats.agents == 2 and plan.stats.model_extra is not None
    assert "weights" in plan.stats.model_extra and "rounds" in plan.stats.model_extra
    assert plan.dumps() == json.dumps(written, indent=1)  # the solver's key order too


def test_optional_parts_are_left_out_until_set():
    data, source = resolve(str(Path(__file__).parents[1] / "data" / "tiny.yaml"))
    problem = compile_mission(data, source)
    sched = solve_greedy(problem).schedule
    assert sched is not None
    plan = build_plan(problem, sched, seed=1, solver="greedy")
    out = plan.to_json()
    for key in ("revision", "roster", "history", "replan", "started_at"):
        assert key not in out
    assert out["setup"] is None and out["seed"] == 1  # always written, null or not
    assert out == plan_dict(problem, sched, seed=1, solver="greedy")
    result = solve_greedy(problem)
    typed = Plan.from_json(result.plan())  # a dict today, a Plan after the switch
    assert typed.stage1 is not None and typed.stage1.node == problem.nodes[problem.root].id
    plan.revision = 0
    plan.roster = list(problem.robot_ids)
    out = plan.to_json()
    assert out["revision"] == 0 and out["roster"] == list(problem.robot_ids)
    # unset common stats are not written; set ones are, None included
    assert Stats(agents=1).model_dump() == {"agents": 1}
    assert Stats.model_validate({"stage1_s": None, "x": 2}).model_dump() == \
        {"stage1_s": None, "x": 2}


def test_typed_access():
    plan = Plan.model_validate(_json_plan("greenhouse", 4))
    rid, entry = next(plan.entries())
    assert isinstance(entry, ScheduledAction) and rid in plan.schedules
    assert entry.finish_s >= entry.start_s
    assert plan.summary().startswith("greenhouse-4: makespan ")


def test_bad_plans_name_the_field(tmp_path):
    written = _json_plan("greenhouse", 4)
    rid = next(iter(written["schedules"]))
    written["schedules"][rid][1]["start_s"] = "soon"
    del written["makespan_s"]
    with pytest.raises(MissionError) as err:
        Plan.from_json(written, "p.json")
    text = str(err.value)
    assert f"p.json: schedules.{rid}[1](" in text and ").start_s: " in text
    assert "p.json: makespan_s: Field required" in text
    with pytest.raises(MissionError, match="a plan is a JSON object"):
        Plan.from_json([1, 2], "p.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(MissionError, match="not valid JSON"):
        Plan.read(bad)
    with pytest.raises(MissionError, match="cannot read"):
        Plan.read(tmp_path / "missing.json")


def test_result_gives_the_typed_plan_and_its_json():
    data, source = resolve("greenhouse", 2)
    result = solve_greedy(compile_mission(data, source))
    typed = result.to_plan("gh")
    assert isinstance(typed, Plan) and typed.mission_id == "gh"
    as_json = result.plan("gh")
    as_json["stats"].pop("wall_s"), as_json["stats"].pop("stage1_s")
    again = typed.to_json()
    again["stats"].pop("wall_s"), again["stats"].pop("stage1_s")
    assert again == as_json


def test_one_summary_for_plans_and_their_json():
    from agents.report import summary_line

    written = _json_plan("greenhouse", 4)
    line = summary_line(written)
    assert line == summary_line(Plan.from_json(written)) == Plan.from_json(written).summary()
    assert line.startswith("greenhouse-4: makespan ") and "ugv-1: " in line


def test_the_execution_part_is_typed_written_as_given_and_read_as_the_robots_read_it():
    """``Plan.execution`` (``--execute``): the protocol's fields typed, a bad value None
    (the plan taken, as the robots always took it), the report's other fields kept, only
    the fields set written, in their order; the mission clock from it."""
    from mission.clock import MissionClock
    from mission.plan import PlanExecution

    base = _json_plan("greenhouse", 1)
    data = {**base, "started_at": 1000.0, "execution": {
        "early": 0.2, "speedup": 4, "preds": {"b": ["a"]}, "executed": {"r": []}}}
    plan = Plan.model_validate(data)
    assert isinstance(plan.execution, PlanExecution)
    assert plan.execution.speedup == 4.0 and plan.execution.early_or() == 0.2
    assert plan.execution.preds == {"b": ["a"]}
    assert plan.to_json()["execution"] == data["execution"]  # as given, in its order
    assert list(plan.to_json()["execution"]) == ["early", "speedup", "preds", "executed"]
    assert plan.clock() == MissionClock(1000.0, 4.0)
    assert plan.clock().at(1010.0) == 40.0 and plan.clock().at(900.0) == 0.0
    assert plan.clock().since(999.0) == -4.0
    for bad in (0, -1, True, "4", float("inf"), float("nan"), None):
        p = Plan.model_validate({**data, "execution": {"speedup": bad, "early": 1.5,
                                                        "preds": {"b": "a", "c": ["a", 3]}}})
        assert p.execution is not None and p.execution.speedup is None
        assert p.clock(2.0).speedup == 2.0 and p.execution.early_or() == 0.1
        assert p.execution.preds == {"c": ["a"]}
    assert Plan.model_validate({**base, "execution": 5}).execution is None
    assert "execution" not in Plan.model_validate(base).to_json()
    later = plan.with_execution(speedup=2.0, complete=True)
    assert later.to_json()["execution"] == {**data["execution"], "speedup": 2.0,
                                            "complete": True}
    assert plan.execution.speedup == 4.0  # a copy
