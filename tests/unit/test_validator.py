"""Tests of the independent plan validator (tests/validator.py).

A tiny hand-made mission with a hand-computed valid plan, and one mutated plan per
validity rule of the contract.

Mission (metres, seconds, W, kJ):

    depot (0, 0)      ws (4, 0)      field (4, 3)  (scan-a gives it inline)

    ugv-1: type ugv, start depot, end depot, 0.5 m/s, 30 W
    arm-1: type arm, start ws, 0 m/s (never moves), 100 W

    mission AND
      fetch                      depot -> ws, ugv-1: 8 s, 0.2 kJ
      process XOR
        by-arm AND: weld         ws, arm-1: 10 s, 1.0 kJ
        by-ugv AND: weld-mobile  ws, ugv-1: 30 s, 0.5 kJ
      check OR
        check-a AND: scan-a      field, type ugv / arm-1: 5 s, 0.1 kJ
                     photo-a     field, ugv-1: 2 s, 0.05 kJ (type ugv says 99 s: id wins)
        scan-b                   ws, arm-1: 4 s, 0.4 kJ; ugv-1: 6 s, 0.2 kJ
    precedence: fetch before weld (across robots)

Valid plan (fetch, weld, scan-a, photo-a):

    ugv-1: fetch   0-8   travel 0                    cost 0.2
           scan-a  14-19 travel 3 m / 0.5 = 6 s      cost 0.1 + 6*30/1000 = 0.28
           photo-a 19-21 travel 0                    cost 0.05
           back to depot: 5 m -> 10 s (done at 31),  cost 0.3
    arm-1: weld    8-18  travel 0 (waits for fetch)  cost 1.0
    makespan 31, cost 0.2 + 0.28 + 0.05 + 0.3 + 1.0 = 1.83
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

try:
    from validator import assert_valid_plan, check_plan
except ImportError:  # tests/ imported as a package
    from tests.validator import assert_valid_plan, check_plan


def est(d: float, c: float) -> dict:
    return {"duration_s": d, "cost_kj": c}


MISSION: dict = {
    "name": "tiny-validator",
    "robots": [
        {"id": "ugv-1", "type": "ugv", "start": "depot", "end": "depot",
         "speed_mps": 0.5, "power_w": 30},
        {"id": "arm-1", "type": "arm", "start": "ws", "speed_mps": 0, "power_w": 100},
    ],
    "locations": {"depot": [0, 0], "ws": [4, 0], "field": [4, 3]},
    "tree": {
        "id": "mission", "q": "AND", "children": [
            {"action": "fetch"},
            {"id": "process", "q": "XOR", "children": [
                {"id": "by-arm", "q": "AND", "children": [{"action": "weld"}]},
                {"id": "by-ugv", "q": "AND", "children": [{"action": "weld-mobile"}]},
            ]},
            {"id": "check", "q": "OR", "children": [
                {"id": "check-a", "q": "AND",
                 "children": [{"action": "scan-a"}, {"action": "photo-a"}]},
                {"action": "scan-b"},
            ]},
        ],
    },
    "actions": [
        {"id": "fetch", "at": "depot", "to": "ws", "quality": 1, "by": {"ugv-1": est(8, 0.2)}},
        {"id": "weld", "at": "ws", "quality": 1, "by": {"arm-1": est(10, 1.0)}},
        {"id": "weld-mobile", "at": "ws", "quality": 1, "by": {"ugv-1": est(30, 0.5)}},
        {"id": "scan-a", "at": [4, 3], "quality": 1,
         "by": {"ugv": est(5, 0.1), "arm-1": est(5, 0.1)}},
        {"id": "photo-a", "at": "field", "quality": 1,
         "by": {"ugv": est(99, 9.0), "ugv-1": est(2, 0.05)}},
        {"id": "scan-b", "at": "ws", "quality": 1,
         "by": {"arm-1": est(4, 0.4), "ugv-1": est(6, 0.2)}},
    ],
    "criteria": {"makespan": 0.5, "cost": 0.5},
    "precedence": [["fetch", "weld"]],
}


def entry(action: str, start: float, finish: float, travel: float, cost: float) -> dict:
    return {"action": action, "start_s": start, "finish_s": finish,
            "travel_s": travel, "cost_kj": cost}


PLAN: dict = {
    "mission": "tiny-validator", "seed": 1,
    "criteria": {"makespan": 0.5, "cost": 0.5},
    "makespan_s": 31.0,
    "cost_kj": 1.83,
    "actions": ["fetch", "weld", "scan-a", "photo-a"],
    "schedules": {
        "ugv-1": [
            entry("fetch", 0, 8, 0, 0.2),
            entry("scan-a", 14, 19, 6, 0.28),
            entry("photo-a", 19, 21, 0, 0.05),
        ],
        "arm-1": [entry("weld", 8, 18, 0, 1.0)],
    },
}


@pytest.fixture
def mission() -> dict:
    return copy.deepcopy(MISSION)


@pytest.fixture
def plan() -> dict:
    return copy.deepcopy(PLAN)


def ugv(plan: dict) -> list[dict]:
    return plan["schedules"]["ugv-1"]


def arm(plan: dict) -> list[dict]:
    return plan["schedules"]["arm-1"]


def find(plan: dict, robot: str, action: str) -> dict:
    return next(e for e in plan["schedules"][robot] if e["action"] == action)


def only(problems: list[str], *needles: str) -> str:
    """Exactly one violation, containing every needle."""
    assert len(problems) == 1, problems
    for n in needles:
        assert n in problems[0], problems
    return problems[0]


def some(problems: list[str], *needles: str) -> str:
    """At least one violation containing every needle."""
    for p in problems:
        if all(n in p for n in needles):
            return p
    raise AssertionError(f"no violation mentions {needles}: {problems}")


# ---- the valid plan -----------------------------------------------------------------


def test_valid_plan_passes(mission, plan):
    assert check_plan(mission, plan) == []
    assert_valid_plan(mission, plan)


def test_valid_plan_passes_after_json_round_trip(mission, plan):
    m = json.loads(json.dumps(mission))
    p = json.loads(json.dumps(plan))
    assert check_plan(m, p) == []


def test_mission_with_dict_robots_and_actions_and_travel_key(mission, plan):
    mission["robots"] = {r["id"]: r for r in mission["robots"]}
    mission["actions"] = {a["id"]: {k: v for k, v in a.items() if k != "id"}
                          for a in mission["actions"]}
    mission["travel"] = {"model": "grid"}  # ignored: euclidean only
    mission["robots"]["ugv-1"]["end"] = [0, 0]  # inline end
    assert check_plan(mission, plan) == []


def test_other_complete_or_branch_is_also_valid(mission, plan):
    # check satisfied by scan-b on the arm instead of check-a.
    plan["actions"] = ["fetch", "weld", "scan-b"]
    plan["schedules"]["ugv-1"] = [entry("fetch", 0, 8, 0, 0.2)]
    arm(plan).append(entry("scan-b", 18, 22, 0, 0.4))
    # ugv: ws -> depot, 4 m -> 8 s, done at 16, cost 0.24
    plan["makespan_s"] = 22.0
    plan["cost_kj"] = 0.2 + 0.24 + 1.0 + 0.4
    assert check_plan(mission, plan) == []
    # both OR branches complete is fine too.
    plan["actions"] += ["scan-a", "photo-a"]
    plan["schedules"]["ugv-1"] = copy.deepcopy(PLAN["schedules"]["ugv-1"])
    plan["makespan_s"] = 31.0
    plan["cost_kj"] = 1.83 + 0.4
    assert check_plan(mission, plan) == []


def test_tolerance(mission, plan):
    plan["makespan_s"] = 31.0 + 1e-9
    ugv(plan)[1]["travel_s"] = 6.0 - 1e-9
    assert check_plan(mission, plan) == []
    plan["makespan_s"] = 31.001
    assert check_plan(mission, plan) != []
    assert check_plan(mission, plan, tol=1e-3) == []


# ---- one mutation per rule -------------------------------------------------------------


def test_duplicate_action(mission, plan):
    # scan-b scheduled on both robots (everything else consistent)
    arm(plan).append(entry("scan-b", 18, 22, 0, 0.4))
    ugv(plan).append(entry("scan-b", 27, 33, 6, 0.38))  # field -> ws: 6 s
    plan["actions"].append("scan-b")
    plan["makespan_s"] = 41.0  # ws -> depot 8 s
    plan["cost_kj"] = 0.2 + 0.28 + 0.05 + 0.38 + 0.24 + 1.0 + 0.4
    only(check_plan(mission, plan), "'scan-b'", "scheduled 2 times", "robot 'arm-1' entry 1",
         "robot 'ugv-1' entry 3")


def test_duplicate_in_actions_list(mission, plan):
    plan["actions"].append("weld")
    only(check_plan(mission, plan), "'weld'", "2 times")


def test_missing_action_not_scheduled(mission, plan):
    del ugv(plan)[2]  # photo-a listed but not scheduled
    plan["makespan_s"] = 29.0
    plan["cost_kj"] = 1.78
    only(check_plan(mission, plan), "'photo-a'", "not scheduled")


def test_scheduled_action_not_listed(mission, plan):
    plan["actions"].remove("scan-a")
    only(check_plan(mission, plan), "'scan-a'", "not in plan 'actions'")


def test_wrong_robot(mission, plan):
    # weld moved to the ugv, which cannot do it
    plan["schedules"]["arm-1"] = []
    plan["schedules"]["ugv-1"] = [
        entry("fetch", 0, 8, 0, 0.2),
        entry("weld", 8, 18, 0, 1.0),
        entry("scan-a", 24, 29, 6, 0.28),
        entry("photo-a", 29, 31, 0, 0.05),
    ]
    plan["makespan_s"] = 41.0
    only(check_plan(mission, plan), "robot 'ugv-1' entry 1 (action 'weld')", "not able")


def test_id_key_wins_over_type_key(mission, plan):
    # photo-a: "ugv" says 99 s, "ugv-1" says 2 s; the id key applies to ugv-1.
    assert check_plan(mission, plan) == []
    photo = next(a for a in mission["actions"] if a["id"] == "photo-a")
    assert photo["by"]["ugv"]["duration_s"] == 99


def test_type_key_applies_when_no_id_key(mission, plan):
    photo = next(a for a in mission["actions"] if a["id"] == "photo-a")
    del photo["by"]["ugv-1"]  # now only the type estimate (99 s, 9 kJ) applies
    problems = check_plan(mission, plan)
    some(problems, "robot 'ugv-1' entry 2 (action 'photo-a')", "duration", "99")
    some(problems, "robot 'ugv-1' entry 2 (action 'photo-a')", "cost_kj", "9")


def test_both_xor_branches(mission, plan):
    ugv(plan).append(entry("weld-mobile", 27, 57, 6, 0.68))
    plan["actions"].append("weld-mobile")
    plan["makespan_s"] = 65.0
    plan["cost_kj"] = 0.2 + 0.28 + 0.05 + 0.68 + 0.24 + 1.0
    only(check_plan(mission, plan), "XOR node 'process'", "2 branches", "'by-arm'", "'by-ugv'")


def test_xor_with_no_branch(mission, plan):
    plan["actions"].remove("weld")
    plan["schedules"]["arm-1"] = []
    plan["makespan_s"] = 31.0
    plan["cost_kj"] = 0.83
    only(check_plan(mission, plan), "XOR node 'process'", "no chosen branch")


def test_incomplete_or_child(mission, plan):
    # scan-a without photo-a: check-a is touched but incomplete (scan-b completes check)
    plan["actions"] = ["fetch", "weld", "scan-a", "scan-b"]
    del ugv(plan)[2]
    arm(plan).append(entry("scan-b", 18, 22, 0, 0.4))
    plan["makespan_s"] = 29.0
    plan["cost_kj"] = 0.2 + 0.28 + 0.3 + 1.0 + 0.4
    problems = check_plan(mission, plan)
    some(problems, "OR node 'check'", "'check-a'", "incomplete", "'scan-a'")
    some(problems, "'photo-a'", "required but not chosen")
    assert all("tree:" in p for p in problems), problems


def test_missing_action_from_plan_entirely(mission, plan):
    plan["actions"].remove("fetch")
    del ugv(plan)[0]
    ugv(plan)[0].update(start_s=10, finish_s=15, travel_s=10, cost_kj=0.4)  # depot -> field
    ugv(plan)[1].update(start_s=15, finish_s=17)
    plan["makespan_s"] = 27.0
    plan["cost_kj"] = 0.4 + 0.05 + 0.3 + 1.0
    only(check_plan(mission, plan), "'fetch'", "required but not chosen")


def test_action_outside_tree(mission, plan):
    mission["actions"].append(
        {"id": "extra", "at": "ws", "quality": 1, "by": {"arm": est(1, 0.1)}})
    arm(plan).append(entry("extra", 18, 19, 0, 0.1))
    plan["actions"].append("extra")
    plan["cost_kj"] = 1.93
    only(check_plan(mission, plan), "'extra'", "not in the task tree")


def test_unknown_action_and_robot(mission, plan):
    plan["schedules"]["ghost"] = [entry("nope", 0, 1, 0, 0)]
    plan["actions"].append("nope")
    problems = check_plan(mission, plan)
    some(problems, "'ghost'", "not a robot")
    some(problems, "'nope'", "unknown action")


def test_overlap(mission, plan):
    find(plan, "ugv-1", "photo-a").update(start_s=18, finish_s=20)
    plan["makespan_s"] = 30.0
    only(check_plan(mission, plan), "robot 'ugv-1' entry 2 (action 'photo-a')", "overlaps",
         "'scan-a'")


def test_out_of_start_order(mission, plan):
    s = ugv(plan)
    s[1], s[2] = s[2], s[1]
    problems = check_plan(mission, plan)
    some(problems, "robot 'ugv-1' entry 2", "start order")


def test_wrong_travel(mission, plan):
    find(plan, "ugv-1", "scan-a")["travel_s"] = 5.0
    only(check_plan(mission, plan), "robot 'ugv-1' entry 1 (action 'scan-a')", "travel_s 5",
         "6")


def test_travel_from_start(mission, plan):
    # arm's first entry: from its start (ws) to weld at ws -> 0; claiming 2 s is wrong
    arm(plan)[0]["travel_s"] = 2.0
    only(check_plan(mission, plan), "robot 'arm-1' entry 0 (action 'weld')", "travel_s 2")


def test_travel_gap_too_short(mission, plan):
    find(plan, "ugv-1", "scan-a").update(start_s=12, finish_s=17)
    find(plan, "ugv-1", "photo-a").update(start_s=17, finish_s=19)
    plan["makespan_s"] = 29.0
    only(check_plan(mission, plan), "robot 'ugv-1' entry 1 (action 'scan-a')",
         "does not fit", "14", "12")


def test_first_travel_must_fit_after_time_zero(mission, plan):
    # ugv starting with scan-a: depot -> field is 5 m = 10 s, start 5 is too early
    plan["actions"] = ["fetch", "weld", "scan-a", "photo-a"]
    plan["schedules"]["ugv-1"] = [
        entry("scan-a", 5, 10, 10, 0.4),
        entry("photo-a", 10, 12, 0, 0.05),
        entry("fetch", 22, 30, 10, 0.5),  # field -> depot 5 m = 10 s
    ]
    arm(plan)[0].update(start_s=30, finish_s=40)
    plan["makespan_s"] = 40.0  # ugv back at depot at 30 + 8 = 38; arm done at 40
    plan["cost_kj"] = 0.4 + 0.05 + 0.5 + 0.24 + 1.0
    only(check_plan(mission, plan), "robot 'ugv-1' entry 0 (action 'scan-a')", "does not fit")


def test_wrong_duration(mission, plan):
    find(plan, "ugv-1", "photo-a")["finish_s"] = 22
    plan["makespan_s"] = 32.0
    only(check_plan(mission, plan), "robot 'ugv-1' entry 2 (action 'photo-a')", "duration",
         "2")


def test_wrong_entry_cost(mission, plan):
    find(plan, "ugv-1", "scan-a")["cost_kj"] = 0.1  # forgot the travel cost
    plan["cost_kj"] = 1.65
    only(check_plan(mission, plan), "robot 'ugv-1' entry 1 (action 'scan-a')", "cost_kj 0.1",
         "0.28")


def test_precedence_violated(mission, plan):
    arm(plan)[0].update(start_s=6, finish_s=16)
    only(check_plan(mission, plan), "precedence [fetch, weld]", "'fetch'", "8", "'weld'", "6")


def test_precedence_between_tasks(mission, plan):
    mission["precedence"] = [["fetch", "process"]]  # task expands to weld, weld-mobile
    assert check_plan(mission, plan) == []
    mission["precedence"] = [["check-a", "weld"]]  # scan-a/photo-a finish after weld starts
    problems = check_plan(mission, plan)
    assert len(problems) == 2, problems
    some(problems, "precedence [check-a, weld]", "'scan-a'")
    some(problems, "precedence [check-a, weld]", "'photo-a'")


def test_precedence_with_unchosen_side_is_vacuous(mission, plan):
    mission["precedence"] = [["weld-mobile", "fetch"], ["scan-b", "fetch"]]
    assert check_plan(mission, plan) == []


def test_self_loop_precedence_reported(mission, plan):
    mission["precedence"] = [["fetch", "fetch"]]
    only(check_plan(mission, plan), "mission:", "self-loop")


def test_wrong_makespan(mission, plan):
    plan["makespan_s"] = 30.0
    only(check_plan(mission, plan), "makespan_s 30", "31")


def test_wrong_cost(mission, plan):
    plan["cost_kj"] = 1.5
    only(check_plan(mission, plan), "plan: cost_kj 1.5", "1.83")


def test_end_travel_forgotten(mission, plan):
    plan["makespan_s"] = 21.0
    plan["cost_kj"] = 1.53
    problems = check_plan(mission, plan)
    assert len(problems) == 2, problems
    some(problems, "makespan_s 21", "31", "end")
    some(problems, "cost_kj 1.53", "1.83", "end")


def test_end_travel_without_entries(mission, plan):
    # a robot with an end but no entries (absent from schedules) still travels start -> end
    mission["robots"].append({"id": "ugv-2", "type": "ugv", "start": [40, 0], "end": "depot",
                              "speed_mps": 0.5, "power_w": 30})
    problems = check_plan(mission, plan)
    assert len(problems) == 2, problems
    some(problems, "makespan_s 31", "80", "'ugv-2'")  # 40 m at 0.5 m/s
    some(problems, "cost_kj 1.83", "4.23")  # + 80 s x 30 W
    plan["makespan_s"] = 80.0
    plan["cost_kj"] = 4.23
    assert check_plan(mission, plan) == []
    plan["schedules"]["ugv-2"] = []
    assert check_plan(mission, plan) == []


def test_speed_zero_robot_moving(mission, plan):
    # scan-a (at field) moved to the arm, which cannot leave ws
    plan["schedules"]["ugv-1"] = [
        entry("fetch", 0, 8, 0, 0.2),
        entry("photo-a", 14, 16, 6, 0.23),
    ]
    arm(plan).append(entry("scan-a", 18, 23, 0, 0.1))
    plan["makespan_s"] = 26.0
    plan["cost_kj"] = 0.2 + 0.23 + 0.3 + 1.0 + 0.1
    only(check_plan(mission, plan), "robot 'arm-1' entry 1 (action 'scan-a')", "speed 0",
         "3 m")


def test_speed_zero_robot_cannot_reach_end(mission, plan):
    mission["robots"][1]["end"] = "depot"
    some(check_plan(mission, plan), "robot 'arm-1'", "speed 0", "end")


# ---- numbers and keys -------------------------------------------------------------------


def test_missing_plan_keys_reported_not_raised(mission):
    problems = check_plan(mission, {})
    for key in ("makespan_s", "cost_kj", "actions", "schedules"):
        some(problems, f"missing required key '{key}'")
    assert check_plan(mission, "not a plan") != []


def test_missing_entry_key(mission, plan):
    del ugv(plan)[1]["travel_s"]
    only(check_plan(mission, plan), "robot 'ugv-1' entry 1 (action 'scan-a')",
         "missing 'travel_s'")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, "31", None, True])
def test_non_finite_or_negative_makespan(mission, plan, bad):
    plan["makespan_s"] = bad
    some(check_plan(mission, plan), "plan", "makespan_s")


def test_negative_start(mission, plan):
    arm(plan)[0].update(start_s=-1.0, finish_s=9.0)
    problems = check_plan(mission, plan)
    some(problems, "robot 'arm-1' entry 0 (action 'weld')", "negative")


def test_nan_entry_number(mission, plan):
    ugv(plan)[2]["cost_kj"] = math.nan
    some(check_plan(mission, plan), "robot 'ugv-1' entry 2", "not finite")


def test_assert_valid_plan_lists_problems(mission, plan):
    plan["makespan_s"] = 1.0
    plan["cost_kj"] = 1.0
    with pytest.raises(AssertionError, match="2 violation"):
        assert_valid_plan(mission, plan)


# ---- resources: location capacity and robot payload (issue 6) ---------------------------
#
# A workspace `ws` with one holder; two robots, both starting at ws (no travel, power 0).
# put-N claims the holder when it starts, take-N gives it back when it finishes; put-N
# before take-N. A plan that overlaps the two pairs overfills ws; one whose second claim
# starts exactly when the first release finishes is valid.


def res_mission() -> dict:
    def act(aid: str, **extra) -> dict:
        return {"id": aid, "at": "ws", "quality": 1, "by": {"ugv": est(2, 0.1)}, **extra}

    return {
        "name": "tiny-resources",
        "robots": [
            {"id": "r1", "type": "ugv", "start": "ws", "speed_mps": 1, "power_w": 0},
            {"id": "r2", "type": "ugv", "start": "ws", "speed_mps": 1, "power_w": 0},
        ],
        "locations": {"ws": {"xy": [2, 0], "capacity": 1}, "dock": [0, 0]},
        "tree": {"id": "root", "q": "AND", "children": [
            {"action": "put-1"}, {"action": "take-1"}, {"action": "put-2"}, {"action": "take-2"},
        ]},
        "actions": [
            act("put-1", claim={"ws": 1}), act("take-1", release={"ws": 1}),
            act("put-2", claim={"ws": 1}), act("take-2", release={"ws": 1}),
        ],
        "precedence": [["put-1", "take-1"], ["put-2", "take-2"]],
    }


def res_plan(second_start: float) -> dict:
    s = second_start
    return {
        "mission": "tiny-resources",
        "makespan_s": max(4.0, s + 4), "cost_kj": 0.4,
        "actions": ["put-1", "take-1", "put-2", "take-2"],
        "schedules": {
            "r1": [entry("put-1", 0, 2, 0, 0.1), entry("take-1", 2, 4, 0, 0.1)],
            "r2": [entry("put-2", s, s + 2, 0, 0.1), entry("take-2", s + 2, s + 4, 0, 0.1)],
        },
    }


def test_capacity_overlap_fails_naming_location_and_time():
    # r2 claims ws at t=1 while r1 holds it from 0 to 4
    msg = only(check_plan(res_mission(), res_plan(1.0)), "location 'ws'", "t=1", "'put-2'",
               "capacity 1")
    assert "occupancy 2" in msg


def test_capacity_claim_exactly_at_release_passes():
    # take-1 finishes at 4 and put-2 starts at 4: the release comes first
    assert check_plan(res_mission(), res_plan(4.0)) == []
    # within the tolerance it is the same instant
    assert check_plan(res_mission(), res_plan(4.0 - 1e-9)) == []
    # but clearly before it overfills ws
    only(check_plan(res_mission(), res_plan(3.5)), "location 'ws'", "t=3.5")


def test_capacity_two_holders_allow_the_overlap():
    m = res_mission()
    m["locations"]["ws"]["capacity"] = 2
    assert check_plan(m, res_plan(1.0)) == []


def test_capacity_without_the_rule_the_overlap_is_fine():
    # the same mission without claims/releases: the overlapping plan is valid
    m = res_mission()
    m["locations"]["ws"] = [2, 0]
    for a in m["actions"]:
        a.pop("claim", None)
        a.pop("release", None)
    assert check_plan(m, res_plan(1.0)) == []


def test_capacity_counts_only_chosen_actions():
    # an extra claim on ws by an action that is not chosen does not count
    m = res_mission()
    m["tree"]["children"].append({"id": "opt", "q": "OR", "children": [
        {"action": "noop"}, {"action": "hog"}]})
    m["actions"] += [
        {"id": "noop", "at": "dock", "quality": 1, "by": {"ugv": est(1, 0.0)}},
        {"id": "hog", "at": "ws", "quality": 1, "by": {"ugv": est(1, 0.0)}, "claim": {"ws": 1}},
    ]
    p = res_plan(4.0)
    p["actions"].append("noop")
    p["schedules"]["r1"].append(entry("noop", 6, 7, 2, 0.0))  # ws -> dock 2 m at 1 m/s
    p["makespan_s"] = 8.0
    assert check_plan(m, p) == []


def test_capacity_location_given_as_object_everywhere():
    m = res_mission()
    m["robots"][0]["start"] = {"xy": [2, 0]}  # inline point written as an object
    m["locations"]["dock"] = {"xy": [0, 0]}  # no capacity: no limit
    assert check_plan(m, res_plan(4.0)) == []


def test_claim_on_location_without_capacity_is_a_mission_error():
    m = res_mission()
    m["actions"][0]["claim"] = {"dock": 1}
    some(check_plan(m, res_plan(4.0)), "mission:", "'put-1'", "'dock'", "no capacity")
    m = res_mission()
    m["actions"][1]["release"] = {"nowhere": 1}
    some(check_plan(m, res_plan(4.0)), "mission:", "'take-1'", "unknown location 'nowhere'")


@pytest.mark.parametrize("bad", [-1, 1.5, "4", True])
def test_bad_capacity_is_a_mission_error(bad):
    m = res_mission()
    m["locations"]["ws"]["capacity"] = bad
    some(check_plan(m, res_plan(4.0)), "mission:", "location 'ws'", "capacity")


def test_resources_report_correct_passes():
    p = res_plan(4.0)
    p["resources"] = {"peak_occupancy": {"ws": 1}, "capacity": {"ws": 1},
                      "peak_load": {"r1": 0.0, "r2": 0.0}, "payload": {}}
    assert check_plan(res_mission(), p) == []


def test_resources_wrong_peak_occupancy_fails():
    p = res_plan(4.0)
    p["resources"] = {"peak_occupancy": {"ws": 0}, "capacity": {"ws": 1}}
    only(check_plan(res_mission(), p), "peak_occupancy['ws']", "0", "true peak", "1")
    # claiming more than the capacity is wrong twice: not the true peak, and over the limit
    p["resources"]["peak_occupancy"]["ws"] = 2
    problems = check_plan(res_mission(), p)
    assert len(problems) == 2, problems
    some(problems, "peak_occupancy['ws'] is 2", "true peak")
    some(problems, "peak_occupancy['ws'] 2", "exceeds the capacity 1")


def test_resources_true_peak_reported_over_the_overlap():
    # the overlapping plan reporting its true peak 2: the overflow is said once (timeline)
    p = res_plan(1.0)
    p["resources"] = {"peak_occupancy": {"ws": 2}, "capacity": {"ws": 1}}
    only(check_plan(res_mission(), p), "location 'ws'", "t=1")
    # hiding it behind a peak of 1 is a second violation
    p["resources"]["peak_occupancy"]["ws"] = 1
    problems = check_plan(res_mission(), p)
    assert len(problems) == 2, problems
    some(problems, "peak_occupancy['ws'] is 1", "true peak", "2")


def test_resources_missing_entry_and_wrong_capacity():
    p = res_plan(4.0)
    p["resources"] = {"peak_occupancy": {}, "capacity": {"ws": 4}}
    problems = check_plan(res_mission(), p)
    assert len(problems) == 2, problems
    some(problems, "peak_occupancy has no entry", "'ws'")
    some(problems, "capacity['ws'] is 4", "mission's capacity", "1")
    p["resources"] = "lots"
    only(check_plan(res_mission(), p), "'resources'", "not an object")


# Payload: pick-a and pick-b each pick up 3, drop-a / drop-b put 3 down; payload 5.


def load_mission() -> dict:
    def act(aid: str, load: float) -> dict:
        return {"id": aid, "at": "ws", "quality": 1, "by": {"ugv": est(1, 0.0)}, "load": load}

    m = res_mission()
    m["name"] = "tiny-payload"
    for r in m["robots"]:
        r["payload"] = 5
    m["actions"] = [act("pick-a", 3), act("pick-b", 3), act("drop-a", -3), act("drop-b", -3)]
    m["tree"] = {"id": "root", "q": "AND", "children": [
        {"action": a["id"]} for a in m["actions"]]}
    m["precedence"] = [["pick-a", "drop-a"], ["pick-b", "drop-b"]]
    return m


def load_plan(split: bool) -> dict:
    if split:
        sched = {"r1": [entry("pick-a", 0, 1, 0, 0), entry("drop-a", 1, 2, 0, 0)],
                 "r2": [entry("pick-b", 0, 1, 0, 0), entry("drop-b", 1, 2, 0, 0)]}
        mk = 2.0
    else:
        sched = {"r1": [entry("pick-a", 0, 1, 0, 0), entry("pick-b", 1, 2, 0, 0),
                        entry("drop-a", 2, 3, 0, 0), entry("drop-b", 3, 4, 0, 0)]}
        mk = 4.0
    return {"mission": "tiny-payload", "makespan_s": mk, "cost_kj": 0.0,
            "actions": ["pick-a", "pick-b", "drop-a", "drop-b"], "schedules": sched}


def test_payload_two_pickups_on_one_robot_fail():
    only(check_plan(load_mission(), load_plan(split=False)),
         "robot 'r1' entry 1 (action 'pick-b')", "running load to 6", "payload 5")


def test_payload_split_over_two_robots_passes():
    assert check_plan(load_mission(), load_plan(split=True)) == []


def test_payload_one_robot_in_sequence_passes():
    p = load_plan(split=False)
    p["schedules"]["r1"] = [entry("pick-a", 0, 1, 0, 0), entry("drop-a", 1, 2, 0, 0),
                            entry("pick-b", 2, 3, 0, 0), entry("drop-b", 3, 4, 0, 0)]
    assert check_plan(load_mission(), p) == []


def test_payload_absent_means_no_limit():
    m = load_mission()
    for r in m["robots"]:
        del r["payload"]
    assert check_plan(m, load_plan(split=False)) == []


def test_load_below_zero_fails():
    p = load_plan(split=True)
    p["schedules"]["r1"] = [entry("drop-a", 0, 1, 0, 0), entry("pick-a", 1, 2, 0, 0)]
    m = load_mission()
    m["precedence"] = [["pick-b", "drop-b"]]  # drop-a before pick-a is allowed here
    only(check_plan(m, p), "robot 'r1' entry 0 (action 'drop-a')", "below 0")


def test_resources_peak_load():
    p = load_plan(split=True)
    p["resources"] = {"peak_load": {"r1": 3.0, "r2": 3.0}, "payload": {"r1": 5.0, "r2": 5.0}}
    assert check_plan(load_mission(), p) == []
    p["resources"]["peak_load"]["r2"] = 6.0
    problems = check_plan(load_mission(), p)
    assert len(problems) == 2, problems
    some(problems, "peak_load['r2'] is 6", "true peak load", "3")
    some(problems, "peak_load['r2'] 6", "exceeds the payload 5")
    del p["resources"]["peak_load"]["r2"]
    only(check_plan(load_mission(), p), "peak_load has no entry for robot 'r2'")


def test_greenhouse_export_and_plan_with_holders(tmp_path):
    """`mrplan export` / `mrplan plan` of greenhouse setup 4 (its workspace has holders):
    valid, resources reported; the same plan breaks a tighter workspace."""
    root = Path(__file__).resolve().parents[2]
    exe = Path(sys.executable).parent / "mrplan"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "mrplan"]
    e, p = tmp_path / "e4.json", tmp_path / "p4.json"
    for argv in (["export", "greenhouse", "--setup", "4", "--out", str(e)],
                 ["plan", "greenhouse", "--setup", "4", "--iterations", "300", "--out", str(p)]):
        done = subprocess.run([*cmd, *argv], cwd=root, capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, done.stderr
    mission, plan = json.loads(e.read_text()), json.loads(p.read_text())
    caps = {n: v["capacity"] for n, v in mission["locations"].items()
            if isinstance(v, dict) and v.get("capacity") is not None}
    assert caps, "the greenhouse workspace should have a capacity"
    assert any("claim" in a for a in mission["actions"])
    assert check_plan(mission, plan) == []
    peaks = plan["resources"]["peak_occupancy"]
    assert set(peaks) == set(caps)
    loc = next(n for n in caps if peaks[n] > 0)
    tight = copy.deepcopy(mission)
    tight["locations"][loc]["capacity"] = peaks[loc] - 1
    problems = check_plan(tight, plan)
    some(problems, f"location {loc!r}", "exceeds its capacity")
    some(problems, f"resources.capacity[{loc!r}]")
    wrong = copy.deepcopy(plan)
    wrong["resources"]["peak_occupancy"][loc] = peaks[loc] + 1
    some(check_plan(mission, wrong), f"peak_occupancy[{loc!r}]", "true peak")
