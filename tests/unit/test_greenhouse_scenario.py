"""The greenhouse scenario (paper Section V) and the generator of greenhouses of any size."""

from __future__ import annotations

import copy
import json
import math
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest

import scenarios.greenhouse as gh
from scenarios.greenhouse import (
    ROBOT_TYPES,
    back_of_envelope,
    build_greenhouse,
    generate_greenhouse,
    load_greenhouse_data,
    robot_id,
)

SETUPS = [1, 2, 3, 4, 5]
ALL_TYPES = {"ugv": 1, "mobile_manipulator": 1, "stationary_manipulator": 1}


@pytest.fixture(scope="module")
def data() -> dict[str, Any]:
    return load_greenhouse_data()


@pytest.fixture(scope="module")
def missions(data: dict[str, Any]) -> dict[int, dict[str, Any]]:
    return {s: build_greenhouse(s, data) for s in SETUPS}


def walk(node: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(task ids, leaf action ids) of a tree, in depth-first order."""
    tasks: list[str] = []
    leaves: list[str] = []
    stack = [node]
    while stack:
        n = stack.pop()
        if "action" in n:
            leaves.append(n["action"])
        else:
            tasks.append(n["id"])
            stack.extend(reversed(n["children"]))
    return tasks, leaves


def check_structure(m: dict[str, Any]) -> None:
    """Ids unique, leaves and actions one-to-one, references resolve, precedence acyclic."""
    tasks, leaves = walk(m["tree"])
    actions = [a["id"] for a in m["actions"]]
    robots = [r["id"] for r in m["robots"]]
    assert len(set(actions)) == len(actions)
    assert len(set(tasks)) == len(tasks)
    assert len(set(robots)) == len(robots)
    assert not set(tasks) & set(actions)
    assert Counter(leaves) == Counter(actions)  # every action in the tree exactly once
    for a in m["actions"]:
        assert a["at"] in m["locations"], a
        assert a.get("to", a["at"]) in m["locations"], a
        assert a["by"] and set(a["by"]) <= set(ROBOT_TYPES)
        for e in a["by"].values():
            assert e["duration_s"] >= 0 and e["cost_kj"] >= 0
    for r in m["robots"]:
        assert r["start"] in m["locations"]
    known = set(actions) | set(tasks)
    succ: dict[str, list[str]] = defaultdict(list)
    for a, b in m["precedence"]:
        assert a in known and b in known and a != b
        succ[a].append(b)
    # acyclic (Kahn)
    indeg = Counter(b for _, b in m["precedence"])
    ready = [n for n in known if indeg[n] == 0]
    seen = 0
    while ready:
        n = ready.pop()
        seen += 1
        for b in succ[n]:
            indeg[b] -= 1
            if indeg[b] == 0:
                ready.append(b)
    assert seen == len(known)


# --- the paper's greenhouse -------------------------------------------------------------

def test_data_is_the_file_next_to_the_module(data: dict[str, Any]) -> None:
    path = Path(gh.__file__).parent / "greenhouse.json"
    assert data == json.loads(path.read_text(encoding="utf-8"))
    assert len(data["plants"]) == 20


@pytest.mark.parametrize("setup", SETUPS)
def test_every_setup_builds(missions: dict[int, dict[str, Any]], setup: int) -> None:
    m = missions[setup]
    assert m["name"] == "greenhouse"
    assert m["setup"] == setup
    check_structure(m)
    json.loads(json.dumps(m))  # plain JSON data


@pytest.mark.parametrize("bad", [0, 6, -1, "4", 4.0, True, None])
def test_unknown_setup_is_refused_by_name(bad: Any) -> None:
    with pytest.raises(ValueError, match=repr(bad).replace(".", r"\.")):
        build_greenhouse(bad)


@pytest.mark.parametrize("setup", SETUPS)
def test_robots_per_setup_match_the_json(
    data: dict[str, Any], missions: dict[int, dict[str, Any]], setup: int
) -> None:
    spec = next(s for s in data["setups"] if s["id"] == setup)
    robots = missions[setup]["robots"]
    assert Counter(r["type"] for r in robots) == Counter(spec["robots"])
    for r in robots:
        t = data["robot_types"][r["type"]]
        assert r["speed_mps"] == t["speed_mps"] and r["power_w"] == t["power_w"]
        assert missions[setup]["locations"][r["start"]] == data["start_xy"][r["type"]]
    per_type: dict[str, list[str]] = defaultdict(list)
    for r in robots:
        per_type[r["type"]].append(r["id"])
    for t, ids in per_type.items():
        assert ids == [robot_id(t, k) for k in range(1, len(ids) + 1)]


def test_robot_ids() -> None:
    assert robot_id("ugv", 2) == "ugv-2"
    assert robot_id("mobile_manipulator", 1) == "mm-1"
    assert robot_id("stationary_manipulator", 1) == "arm-1"
    assert [r["id"] for r in build_greenhouse(1)["robots"]] == ["ugv-1", "ugv-2", "arm-1"]
    with pytest.raises(ValueError):
        robot_id("drone", 1)
    with pytest.raises(ValueError):
        robot_id("ugv", 0)


def test_criteria(missions: dict[int, dict[str, Any]]) -> None:
    want = {1: 0.5, 2: 0.5, 3: 0.0, 4: 0.5, 5: 1.0}
    for s, w in want.items():
        assert missions[s]["criteria"] == {"makespan": w, "cost": 1.0 - w}


def test_actions_do_not_depend_on_the_setup(missions: dict[int, dict[str, Any]]) -> None:
    # every type's actions are there even where the type is absent: the planner prunes
    for s in SETUPS[1:]:
        assert missions[s]["actions"] == missions[1]["actions"]
        assert missions[s]["tree"] == missions[1]["tree"]
        assert missions[s]["precedence"] == missions[1]["precedence"]


def test_the_twenty_plants_and_their_groups(
    data: dict[str, Any], missions: dict[int, dict[str, Any]]
) -> None:
    m = missions[4]
    plants = m["tree"]["children"]
    assert m["tree"]["id"] == "mission" and m["tree"]["q"] == "AND"
    assert [p["id"] for p in plants] == [f"plant({p['id']})" for p in data["plants"]]
    groups: dict[str, list[str]] = defaultdict(list)
    for p in data["plants"]:
        x, g = p["id"], p["group"]
        groups[g].append(x)
        node = next(n for n in plants if n["id"] == f"plant({x})")
        assert node["q"] == "XOR"
        stationary, mobile = node["children"]
        assert stationary == {"id": f"stationary({x})", "q": "AND", "children": [
            {"action": a} for a in
            (f"o_{g}({x})", f"{g}_prep({x})", f"{g}({x})", f"{g}_ready({x})", f"i_{g}({x})")]}
        assert mobile == {"id": f"mobile({x})", "q": "AND", "children": [
            {"action": f"l_{g}({x})"}, {"action": f"r_{g}({x})"}]}
    assert sorted(groups) == ["A", "B", "C", "D", "E"]
    assert all(len(v) == 4 for v in groups.values())
    assert sorted(groups["B"]) == ["0.1.0", "3.1.0", "5.0.0", "7.0.1"]


def test_precedence_chain_and_batch_synchronisation(missions: dict[int, dict[str, Any]]) -> None:
    prec = {tuple(p) for p in missions[4]["precedence"]}
    assert len(prec) == len(missions[4]["precedence"]) == 20 * 4 + 5 * 4 * 3 * 2
    x = "0.1.0"
    for a, b in [(f"o_B({x})", f"B_prep({x})"), (f"B_prep({x})", f"B({x})"),
                 (f"B({x})", f"B_ready({x})"), (f"B_ready({x})", f"i_B({x})")]:
        assert (a, b) in prec
    group_b = ["0.1.0", "3.1.0", "5.0.0", "7.0.1"]
    for p in group_b:
        for q in group_b:
            if p != q:
                assert (f"B_prep({p})", f"B({q})") in prec
                assert (f"B({p})", f"B_ready({q})") in prec
    # nothing ties different groups together, nor the mobile branch to anything
    assert not any(a.startswith(("l_", "r_")) or b.startswith(("l_", "r_")) for a, b in prec)
    assert ("B_prep(0.1.0)", "C(0.1.1)") not in prec


def test_plant_0_1_0_by_hand(missions: dict[int, dict[str, Any]]) -> None:
    acts = {a["id"]: a for a in missions[4]["actions"]}
    # paper: left 5 x 10 s = 50 s, right 1 x 10 s = 10 s; Husky 400 W
    assert acts["l_B(0.1.0)"] == {"id": "l_B(0.1.0)", "at": "left_0.1.0", "quality": 1.0,
                                  "by": {"mobile_manipulator": {"duration_s": 50.0,
                                                                "cost_kj": 20.0}}}
    assert acts["r_B(0.1.0)"]["by"] == {"mobile_manipulator": {"duration_s": 10.0,
                                                               "cost_kj": 4.0}}
    assert acts["r_B(0.1.0)"]["at"] == "right_0.1.0"
    arm = "stationary_manipulator"
    assert acts["B(0.1.0)"]["by"] == {arm: {"duration_s": 60.0, "cost_kj": 0.0}}
    assert acts["B_prep(0.1.0)"]["by"] == {arm: {"duration_s": 10.0, "cost_kj": 0.0}}
    assert acts["B_ready(0.1.0)"]["by"] == {arm: {"duration_s": 10.0, "cost_kj": 0.0}}
    for a in ("B(0.1.0)", "B_prep(0.1.0)", "B_ready(0.1.0)"):
        assert acts[a]["at"] == "ws" and "to" not in acts[a]
    # UGV: 10 s handling + |(0.25, 1.5) - (-2, 2.75)| / 0.5 m/s = 10 + 2.5739 / 0.5 = 15.148 s
    carry = 10.0 + math.hypot(2.25, 1.25) / 0.5
    for a, at, to in (("o_B(0.1.0)", "slot_0.1.0", "ws"), ("i_B(0.1.0)", "ws", "slot_0.1.0")):
        e = acts[a]["by"]["ugv"]
        assert (acts[a]["at"], acts[a]["to"]) == (at, to)
        assert e["duration_s"] == pytest.approx(carry, abs=1e-3)
        assert e["duration_s"] == pytest.approx(15.148, abs=1e-9)
        assert e["cost_kj"] == pytest.approx(15.148 * 30 / 1000, abs=1e-9)
    locs = missions[4]["locations"]
    assert locs["slot_0.1.0"] == [0.25, 1.5]
    assert locs["left_0.1.0"] == [-0.4, 1.5] and locs["right_0.1.0"] == [1.4, 1.5]
    assert locs["ws"] == {"xy": [-2.0, 2.75], "capacity": 4}  # the workspace's four holders
    assert acts["o_B(0.1.0)"]["claim"] == {"ws": 1}
    assert acts["i_B(0.1.0)"]["release"] == {"ws": 1}


def test_without_holders_the_workspace_is_a_plain_point() -> None:
    m = build_greenhouse(4, holders=False)
    assert m["locations"]["ws"] == [-2.0, 2.75]
    assert not any("claim" in a or "release" in a for a in m["actions"])


def test_build_does_not_touch_the_data(data: dict[str, Any]) -> None:
    before = copy.deepcopy(data)
    build_greenhouse(4, data)
    assert data == before


def test_layout_constants_reproduce_the_real_greenhouse(data: dict[str, Any]) -> None:
    # the generator lays tables out with these; they must describe the real one
    tables = {t["id"]: t for t in data["tables"]}
    for p in data["plants"]:
        t = tables[p["table"]]
        assert p["id"] == f"{p['table']}.{p['row']}.{p['col']}"
        assert t["width_m"] == gh._TABLE_WIDTH and t["length_m"] == gh._TABLE_LENGTH
        y = t["y"] + gh._SLOT_Y0 + gh._SLOT_DY * p["row"]
        assert p["xy"] == pytest.approx([t["x"] + gh._SLOT_X0 + gh._SLOT_DX * p["col"], y])
        assert p["left_access_xy"] == pytest.approx([t["x"] + gh._LEFT_DX, y])
        assert p["right_access_xy"] == pytest.approx([t["x"] + gh._RIGHT_DX, y])
    assert sorted({t["x"] for t in tables.values()}) == [0.0, 2.5, 5.0, 7.5]
    assert sorted({t["y"] for t in tables.values()}) == [0.0, gh._TABLE_PITCH_Y]


def test_back_of_envelope(missions: dict[int, dict[str, Any]]) -> None:
    ops = 126  # sum of left_ops + right_ops over the 20 plants
    one = back_of_envelope(missions[1])
    assert one["plants"] == 20
    assert one["mobile"]["mm_work_s"] == ops * 10
    assert one["stationary"]["arm_work_s"] == ops * 10 + 20 * 20
    assert one["stationary"]["makespan_lb_s"] >= one["stationary"]["arm_work_s"]
    two = back_of_envelope(missions[2])
    assert two["mobile"]["makespan_lb_s"] >= ops * 10 / 2
    assert two["mobile"]["cost_lb_kj"] >= ops * 10 * 0.4


def test_parses_as_a_mission_file(missions: dict[int, dict[str, Any]]) -> None:
    try:
        from mission.io import parse_mission
    except Exception:  # the loader is another module's work; skip while it is not there
        pytest.skip("mission.io not importable")
    for m in missions.values():
        parse_mission(m, "greenhouse")
    parse_mission(generate_greenhouse(30, 8, ALL_TYPES, 3), "generated")


# --- the generator ----------------------------------------------------------------------

def test_generator_shape() -> None:
    m = generate_greenhouse(37, 10, {"ugv": 2, "mobile_manipulator": 1}, seed=7,
                            makespan_weight=0.25)
    check_structure(m)
    assert m["name"].startswith("greenhouse-gen-37p")
    assert "setup" not in m
    assert m["criteria"] == {"makespan": 0.25, "cost": 0.75}
    assert [r["id"] for r in m["robots"]] == ["ugv-1", "ugv-2", "mm-1"]
    plants = m["tree"]["children"]
    assert len(plants) == 37 and len(m["actions"]) == 37 * 7
    groups: Counter[str] = Counter()
    slots = set()
    for node in plants:
        x = node["id"][len("plant("):-1]
        o = node["children"][0]["children"][0]["action"]
        groups[o[2:o.index("(")]] += 1
        table, row, col = (int(v) for v in x.split("."))
        assert row in (0, 1) and col in (0, 1)
        slots.add(x)
    assert len(slots) == 37
    assert len(groups) == 10 and max(groups.values()) <= 4
    assert max(groups.values()) - min(groups.values()) <= 1
    acts = {a["id"]: a for a in m["actions"]}
    for a in acts.values():
        if a["id"].startswith(("l_", "r_")):
            ops = a["by"]["mobile_manipulator"]["duration_s"] / 10.0
            assert ops in (1, 2, 3, 4, 5)
    data = load_greenhouse_data()
    for r in m["robots"]:
        assert r["speed_mps"] == data["robot_types"][r["type"]]["speed_mps"]
        assert r["power_w"] == data["robot_types"][r["type"]]["power_w"]


def test_generator_like_the_real_one_at_20_plants() -> None:
    m = generate_greenhouse(20, 5, ALL_TYPES, seed=1)
    assert m["meta"]["generator"]["tables"] == 8 and m["meta"]["generator"]["grid"] == [4, 2]
    assert m["locations"]["ws"] == [-2.0, 2.75]
    data = load_greenhouse_data()
    for t in ROBOT_TYPES:
        assert m["locations"][gh.START_LOCATION[t]] == data["start_xy"][t]
    assert len(m["precedence"]) == 20 * 4 + 5 * 4 * 3 * 2


def test_generator_is_deterministic_per_seed() -> None:
    a = generate_greenhouse(50, 13, ALL_TYPES, seed=42)
    b = generate_greenhouse(50, 13, ALL_TYPES, seed=42)
    c = generate_greenhouse(50, 13, ALL_TYPES, seed=43)
    assert a == b
    strip = ("name", "meta")
    a2 = {k: v for k, v in a.items() if k not in strip}
    c2 = {k: v for k, v in c.items() if k not in strip}
    assert a2 != c2
    assert a["actions"] != c["actions"]


@pytest.mark.parametrize("plants,groups", [(1, 1), (4, 1), (5, 2), (1000, 250), (999, 400)])
def test_generator_group_sizes(plants: int, groups: int) -> None:
    m = generate_greenhouse(plants, groups, {"ugv": 1}, seed=0)
    count: Counter[str] = Counter()
    for node in m["tree"]["children"]:
        o = node["children"][0]["children"][0]["action"]
        count[o[2:o.index("(")]] += 1
    assert len(count) == groups and max(count.values()) <= 4
    assert sum(count.values()) == plants


@pytest.mark.parametrize("kwargs", [
    {"plants": 9, "groups": 2},  # 5 plants in a group > 4 holders
    {"plants": 3, "groups": 4},  # an empty group
    {"plants": 0, "groups": 1},
    {"plants": 4, "groups": 1, "robots": {"drone": 1}},
    {"plants": 4, "groups": 1, "robots": {"ugv": -1, "mobile_manipulator": 1}},
    {"plants": 4, "groups": 1, "robots": {}},
    {"plants": 4, "groups": 1, "makespan_weight": 1.5},
])
def test_generator_refuses_bad_input(kwargs: dict[str, Any]) -> None:
    args = {"robots": ALL_TYPES, "seed": 0, **kwargs}
    with pytest.raises(ValueError):
        generate_greenhouse(**args)


def test_generator_group_names_go_past_z() -> None:
    assert [gh._group_name(k) for k in (0, 25, 26, 27, 701, 702)] == [
        "A", "Z", "AA", "AB", "ZZ", "AAA"]
    m = generate_greenhouse(120, 30, ALL_TYPES, seed=5)
    check_structure(m)


def test_generator_1000_plants_is_fast() -> None:
    t0 = time.perf_counter()
    m = generate_greenhouse(1000, 250, {"ugv": 4, "mobile_manipulator": 4,
                                        "stationary_manipulator": 1}, seed=1)
    elapsed = time.perf_counter() - t0
    assert elapsed < 2.0, elapsed
    assert len(m["tree"]["children"]) == 1000 and len(m["actions"]) == 7000
    check_structure(m)
