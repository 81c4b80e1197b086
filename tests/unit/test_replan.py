"""Replanning after consensus: keep what is done and running, plan the rest for survivors."""

from __future__ import annotations

import json

import pytest
from validator import check_plan

from agents.search.greedy import solve_greedy
from mission.plan import export_mission
from mission.problem import compile_mission
from mission.replan import merge, remaining_mission
from mrplan.cli import main
from scenarios.greenhouse import build_greenhouse


@pytest.fixture(scope="module")
def setup4():
    p = compile_mission(build_greenhouse(4))
    return p, solve_greedy(p).plan()


@pytest.mark.parametrize("at_s", [0.0, 300.0, 900.0])
def test_replan_without_the_mobile_manipulator(setup4, at_s):
    p, plan = setup4
    alive = ["ugv-1", "arm-1"]
    mission, split = remaining_mission(p, plan, at_s, alive)
    rest = compile_mission(mission)
    new = solve_greedy(rest).plan()
    merged = merge(p, split, new, revision=1)
    assert check_plan(export_mission(p), merged) == []
    # the dead robot does nothing after the failure, and what was done before stays
    assert all(e["start_s"] <= at_s for e in merged["schedules"]["mm-1"])
    for rid, entries in plan["schedules"].items():
        done = [e for e in entries if e["finish_s"] <= at_s]
        assert merged["schedules"][rid][: len(done)] == done
    # plants not reached by the mobile manipulator go through the stationary branch
    mobile_left = [a for a in merged["actions"] if a.startswith(("l_", "r_"))]
    assert all(a in split.kept_actions for a in mobile_left)
    assert merged["revision"] == 1 and merged["replan"]["alive"] == alive


def test_running_actions_of_live_robots_are_kept_and_delay_their_robot(setup4):
    p, plan = setup4
    entries = plan["schedules"]["arm-1"]
    mid = entries[len(entries) // 2]
    t = (mid["start_s"] + mid["finish_s"]) / 2
    mission, split = remaining_mission(p, plan, t, list(p.robot_ids))
    assert mid["action"] in split.kept_actions
    arm = next(r for r in mission["robots"] if r["id"] == "arm-1")
    assert arm["available_s"] == pytest.approx(mid["finish_s"])


def test_lost_actions_of_a_dead_robot_are_planned_again(setup4):
    p, plan = setup4
    e = plan["schedules"]["ugv-1"][3]
    t = (e["start_s"] + e["finish_s"]) / 2
    mission, split = remaining_mission(p, plan, t, ["arm-1", "mm-1"])
    assert split.lost == [e["action"]]
    # nobody else can carry plants: the plants not yet delivered go the mobile way
    new = solve_greedy(compile_mission(mission)).plan()
    merged = merge(p, split, new, revision=2)
    assert check_plan(export_mission(p), merged) == [] or split.abandoned


def test_replan_command(tmp_path, setup4):
    p, plan = setup4
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan))
    out = tmp_path / "new.json"
    rc = main(["replan", "greenhouse", "--setup", "4", "--plan", str(plan_path), "--at", "400",
               "--dead", "mm-1", "--solver", "greedy", "--out", str(out)])
    assert rc == 0
    new = json.loads(out.read_text())
    assert new["revision"] == 1
    assert check_plan(export_mission(p), new) == []
    bad = main(["replan", "greenhouse", "--plan", str(plan_path), "--at", "400",
                "--dead", "nobody"])
    assert bad == 2


def test_a_branch_the_survivors_cannot_finish_is_abandoned_and_the_plan_stays_valid():
    p = compile_mission(build_greenhouse(5))
    plan = solve_greedy(p).plan()
    mm = plan["schedules"]["mm-1"]
    # the mobile manipulator dies after one side of a plant and before the other
    done: dict[str, float] = {}
    t = None
    for e in mm:
        plant = e["action"][e["action"].index("("):]
        if plant in done and t is None:
            t = (done[plant] + e["start_s"]) / 2
        done.setdefault(plant, e["finish_s"])
    assert t is not None
    mission, split = remaining_mission(p, plan, t, ["ugv-1", "arm-1"])
    assert split.abandoned  # the half-tended plant
    merged = merge(p, split, solve_greedy(compile_mission(mission)).plan(), revision=1)
    assert check_plan(export_mission(p), merged) == []
    assert not set(split.abandoned) & set(merged["actions"])


# --------------------------------------------------------------------------- the pipeline


def test_the_pipeline_on_a_typed_plan(setup4):
    from agents.search.replan import replan
    from agents.search.stop import MaxIterations
    from mission.plan import Plan

    p, plan = setup4
    typed = Plan.from_json(plan)
    typed.revision = 2
    merged, info = replan(p, typed, 400.0, ["ugv-1", "arm-1"], stop=MaxIterations(30), seed=4,
                          agents=2)
    assert isinstance(merged, Plan)
    assert merged.revision == 3 == info.revision
    assert merged.mission_id == "greenhouse-4"
    assert merged.replan is not None and merged.replan.alive == ["ugv-1", "arm-1"]
    assert check_plan(export_mission(p), merged.to_json()) == []
    assert info.solver == "cbm" and info.makespan_s == merged.makespan_s
    d = info.as_dict()
    assert d["kept"] == len(info.split.kept_actions) and d["at_s"] == 400.0
    # the same seed gives the same plan
    again, _ = replan(p, plan, 400.0, ["ugv-1", "arm-1"], stop=MaxIterations(30), seed=4,
                      agents=2, revision=3)
    assert again.to_json()["schedules"] == merged.to_json()["schedules"]


def test_the_pipeline_with_nobody_left_fails_with_a_reason(setup4):
    from agents.search.replan import ReplanFailed, replan

    p, plan = setup4
    with pytest.raises(ReplanFailed, match="nobody is left"):
        replan(p, plan, 100.0, [], solver="greedy")
    # once everything is done, nobody needs to be alive
    done, info = replan(p, plan, 1e9, [], solver="greedy")
    assert info.solver == "none" and done.actions == plan["actions"]
    assert done.mission_id == plan["mission_id"] and done.criteria == plan["criteria"]


def test_replan_command_bad_plan_file_names_it(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    bad.write_text(json.dumps({"mission": "greenhouse", "schedules": {"ugv-1": [{}]}}))
    rc = main(["replan", "greenhouse", "--plan", str(bad), "--at", "1", "--solver", "greedy"])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"{bad}: makespan_s" in err and f"{bad}: schedules.ugv-1[0].action" in err
