"""Mission validation: every problem is a MissionError naming its place, all are listed.

Also: JSON / YAML round trips, `mrplan export` re-loaded, the leaf shorthand, inline
coordinates, `by` keyed by robot id, and the criteria override.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mission.errors import MissionError
from mission.io import dump_mission, load_mission, parse_mission, read_mission_data
from mission.plan import export_mission
from mission.problem import Problem, compile_mission

DATA = Path(__file__).resolve().parents[1] / "data"
SRC = "tiny.yaml"

#: A small valid mission: a mobile UGV and a speed-0 arm at ws, two AND tasks of two actions.
BASE: dict[str, Any] = {
    "name": "tiny",
    "robots": [
        {"id": "ugv-1", "type": "ugv", "start": "depot", "speed_mps": 0.5, "power_w": 30},
        {"id": "arm-1", "type": "arm", "start": "ws", "speed_mps": 0, "power_w": 100},
    ],
    "locations": {"depot": [0, 0], "ws": [2, 0]},
    "tree": {"id": "mission", "q": "AND", "children": [
        {"id": "T1", "q": "AND", "children": [{"action": "a1"}, {"action": "b1"}]},
        {"id": "T2", "q": "AND", "children": [{"action": "a2"}, {"action": "b2"}]},
    ]},
    "actions": [
        {"id": "a1", "at": "depot", "to": "ws", "by": {"ugv": {"duration_s": 4, "cost_kj": 0.1}}},
        {"id": "b1", "at": "ws", "by": {"arm": {"duration_s": 3, "cost_kj": 0.2}}},
        {"id": "a2", "at": "ws", "by": {"ugv": {"duration_s": 2}, "arm": {"duration_s": 5}}},
        {"id": "b2", "at": "depot", "by": {"ugv": {"duration_s": 1}}},
    ],
    "precedence": [["a1", "b1"]],
}


def mission(**changes: Any) -> dict[str, Any]:
    m = copy.deepcopy(BASE)
    m.update(copy.deepcopy(changes))
    return m


def issues_of(m: Any, source: str = SRC) -> list[str]:
    """The problems compile_mission reports, as strings; fails if it accepts the mission."""
    with pytest.raises(MissionError) as info:
        compile_mission(m, source)
    err = info.value
    texts = [str(i) for i in err.issues]
    # the exception's message lists every issue too
    for t in texts:
        assert t in str(err)
    assert texts, "a MissionError with no issue"
    return texts


def one_issue(m: Any, *needles: str) -> str:
    """The single issue reported, which must name the file and every needle."""
    texts = issues_of(m)
    assert len(texts) == 1, texts
    text = texts[0]
    assert text.startswith(SRC), text
    for n in needles:
        assert n in text, (n, text)
    return text


def find(texts: list[str], *needles: str) -> str:
    hits = [t for t in texts if all(n in t for n in needles)]
    assert hits, f"no issue names {needles}: {texts}"
    return hits[0]


def test_base_mission_is_valid() -> None:
    p = compile_mission(BASE, SRC)
    assert p.action_ids == ["a1", "b1", "a2", "b2"]
    assert p.robot_ids == ["ugv-1", "arm-1"]


# --------------------------------------------------------------------------- unknown ids


def test_unknown_location() -> None:
    m = mission()
    m["actions"][1]["at"] = "nowhere"
    one_issue(m, "actions[1](b1).at", "'nowhere'")


def test_unknown_location_of_robot_start_and_end() -> None:
    m = mission()
    m["robots"][0]["start"] = "garage"
    m["robots"][0]["end"] = "shed"
    texts = issues_of(m)
    find(texts, "robots[0](ugv-1).start", "'garage'")
    find(texts, "robots[0](ugv-1).end", "'shed'")


def test_unknown_action_in_tree() -> None:
    m = mission()
    m["tree"]["children"][1]["children"].append({"action": "ghost"})
    one_issue(m, "tree.children[1].children[2]", "'ghost'")


@pytest.mark.parametrize("pair, name", [(["a1", "nope"], "nope"), (["nope", "a1"], "nope")])
def test_unknown_precedence_endpoint(pair: list[str], name: str) -> None:
    m = mission()
    m["precedence"].append(pair)
    one_issue(m, "precedence[1]", repr(name))


def test_unknown_q() -> None:
    m = mission()
    m["tree"]["children"][0]["q"] = "NAND"
    text = one_issue(m, "T1", "'NAND'")
    assert "AND" in text and "XOR" in text  # names what is known


# --------------------------------------------------------------------------- duplicates


def test_duplicate_robot_id() -> None:
    m = mission()
    m["robots"].append(dict(m["robots"][0]))
    one_issue(m, "robots[2](ugv-1)", "duplicate robot id 'ugv-1'")


def test_duplicate_action_id() -> None:
    m = mission()
    m["actions"].append(dict(m["actions"][3]))
    one_issue(m, "actions[4](b2)", "duplicate action id 'b2'")


def test_duplicate_task_id() -> None:
    m = mission()
    m["tree"]["children"][1]["id"] = "T1"
    one_issue(m, "tree.children[1](T1)", "duplicate task id 'T1'")


def test_task_id_equal_to_an_action_id() -> None:
    m = mission()
    m["tree"]["children"][1]["id"] = "a1"
    one_issue(m, "tree.children[1](a1)", "'a1'", "action id")


def test_action_twice_in_the_tree() -> None:
    m = mission()
    m["tree"]["children"][1]["children"].append({"action": "a1"})
    one_issue(m, "tree.children[1].children[2]", "'a1'", "more than once")


def test_action_not_in_the_tree() -> None:
    m = mission()
    m["actions"].append({"id": "lonely", "at": "ws", "by": {"ugv": {"duration_s": 1}}})
    one_issue(m, "lonely", "not in the tree")


# --------------------------------------------------------------------------- capability


def test_action_nobody_present_can_do_in_an_and_tree() -> None:
    m = mission()
    m["actions"][1]["by"] = {"drone": {"duration_s": 1}}
    texts = issues_of(m)
    text = find(texts, "b1", "no robot present can do it")
    assert "drone" in text  # says who could
    assert text.startswith(SRC)


def test_speed_zero_robot_that_would_have_to_move_to_an_action() -> None:
    m = mission()
    m["actions"][1]["at"] = "depot"  # only arm-1 (speed 0, at ws) is listed for b1
    # arm-1 cannot reach the depot: it is not able to do b1, and nobody else is (issue 11)
    texts = issues_of(m)
    text = find(texts, "b1", "no robot present can do it")
    assert "arm-1 has speed 0 at ws and cannot reach depot" in text
    find(texts, "cannot complete")


def test_speed_zero_robot_moved_by_an_action() -> None:
    m = mission()
    m["actions"][2]["to"] = "depot"  # arm-1 is listed for a2, and a2 would move it
    # arm-1 is simply not able to do a2; the UGV is (issue 11: no longer an error)
    p = compile_mission(m, SRC)
    a2 = p.action_index["a2"]
    assert not p.capable[a2, p.robot_index["arm-1"]]
    assert math.isnan(p.duration[a2, p.robot_index["arm-1"]])
    assert p.capable[a2, p.robot_index["ugv-1"]]
    assert p.warnings == []


def test_speed_zero_robot_with_an_end_elsewhere() -> None:
    m = mission()
    m["robots"][1]["end"] = "depot"
    one_issue(m, "robots[1](arm-1).end", "speed 0")


def test_tree_the_robots_present_cannot_complete() -> None:
    m = mission()
    # T2 becomes an XOR whose two branches nobody present can do
    m["tree"]["children"][1]["q"] = "XOR"
    m["actions"][2]["by"] = {"drone": {"duration_s": 1}}
    m["actions"][3]["by"] = {}
    texts = issues_of(m)
    find(texts, "a2", "no robot present")
    find(texts, "b2", "no robot present")
    find(texts, "cannot complete")


def test_xor_with_one_doable_branch_is_fine() -> None:
    m = mission()
    m["tree"]["children"][1]["q"] = "XOR"
    m["actions"][3]["by"] = {"drone": {"duration_s": 1}}
    p = compile_mission(m, SRC)
    assert p.impossible == [p.action_index["b2"]]


# --------------------------------------------------------------------------- precedence


def test_precedence_self_loop() -> None:
    m = mission()
    m["precedence"].append(["b2", "b2"])
    one_issue(m, "precedence[1]", "'b2'")


def test_precedence_task_containing_the_other_side() -> None:
    m = mission()
    m["precedence"].append(["T1", "a1"])
    one_issue(m, "precedence[1]", "'a1'")


def test_precedence_cycle_of_three_actions() -> None:
    m = mission()
    m["precedence"] += [["b1", "a2"], ["a2", "b2"], ["b2", "b1"]]
    text = one_issue(m, "cycle", "b1", "a2", "b2")
    assert "a1" not in text.split("(from")[0]  # a1 -> b1 is not on the cycle


def test_cycle_that_appears_only_after_task_constraints_are_expanded() -> None:
    m = mission()
    m["precedence"] = [["T1", "T2"], ["a2", "a1"]]  # a1 in T1 before a2 in T2; a2 before a1
    text = one_issue(m, "cycle", "a1", "a2")
    cycle = text.split("(from")[0]
    assert "b1" not in cycle and "b2" not in cycle


def test_two_separate_cycles_are_both_reported() -> None:
    m = mission()
    m["precedence"] = [["a1", "b1"], ["b1", "a1"], ["a2", "b2"], ["b2", "a2"]]
    texts = issues_of(m)
    find(texts, "cycle", "a1", "b1")
    find(texts, "cycle", "a2", "b2")
    assert len(texts) == 2


# --------------------------------------------------------------------------- numbers


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), -1.0])
def test_bad_duration(bad: float) -> None:
    m = mission()
    m["actions"][0]["by"]["ugv"]["duration_s"] = bad
    one_issue(m, "actions[0](a1).by.ugv.duration_s")


def test_negative_speed_and_cost_and_nan_coordinate() -> None:
    m = mission()
    m["robots"][0]["speed_mps"] = -0.5
    m["actions"][2]["by"]["ugv"]["cost_kj"] = -3
    m["locations"]["ws"] = [float("nan"), 0]
    texts = issues_of(m)
    find(texts, "robots[0](ugv-1).speed_mps")
    find(texts, "actions[2](a2).by.ugv.cost_kj")
    find(texts, "locations.ws")
    # a union type may explain the bad point more than once; every other problem is one issue
    assert len([t for t in texts if "locations.ws" not in t]) == 2, texts


def test_bad_numbers_file_lists_them_all() -> None:
    path = DATA / "bad_numbers.json"
    with pytest.raises(MissionError) as info:
        load_mission(path)
    texts = [str(i) for i in info.value.issues]
    assert all(str(path) in t for t in texts), texts
    find(texts, "robots[0](r1).speed_mps")
    find(texts, "actions[0](a).by.ugv.duration_s", "finite")
    find(texts, "actions[1](b).by.ugv.duration_s", "finite")
    find(texts, "actions[2](c).by.ugv.cost_kj")
    assert len(texts) == 4


def test_structural_errors_name_their_field() -> None:
    m = mission()
    del m["robots"][0]["start"]
    m["tree"]["children"][0] = {"id": "T1", "q": "AND"}  # no children
    m["actions"][1] = {"id": "b1", "by": {}}  # no `at`
    texts = issues_of(m)
    find(texts, "robots[0](ugv-1).start")
    find(texts, "tree.children[0]")
    find(texts, "actions[1](b1).at")


def test_not_a_mapping() -> None:
    with pytest.raises(MissionError, match="mapping"):
        parse_mission([1, 2, 3], "list.yaml")


# --------------------------------------------------------------------------- all at once


def test_several_whole_mission_problems_are_all_listed() -> None:
    m = mission()
    m["robots"].append(dict(m["robots"][0]))  # duplicate robot
    m["actions"][3]["at"] = "attic"  # unknown location
    m["tree"]["children"][0]["children"].append("ghost")  # unknown action in tree
    m["tree"]["children"][1]["q"] = "MAYBE"  # unknown q
    m["precedence"] += [["b2", "b2"], ["a1", "zz"]]  # self-loop, unknown endpoint
    m["precedence"] += [["a2", "b2"], ["b2", "a2"]]  # cycle
    texts = issues_of(m)
    find(texts, "robots[2](ugv-1)", "duplicate")
    find(texts, "actions[3](b2).at", "attic")
    find(texts, "'ghost'")
    find(texts, "'MAYBE'")
    find(texts, "precedence[1]", "'b2'")
    find(texts, "precedence[2]", "'zz'")
    find(texts, "cycle", "a2", "b2")
    assert len(texts) == 7, texts


def test_bad_file_lists_every_problem() -> None:
    path = DATA / "bad_many.yaml"
    with pytest.raises(MissionError) as info:
        compile_mission(read_mission_data(path), str(path))
    texts = [str(i) for i in info.value.issues]
    assert all(t.startswith(str(path)) for t in texts)
    find(texts, "robots[1](r1)", "duplicate")
    find(texts, "robots[1](r1).start", "'nowhere'")
    find(texts, "actions[3](c)", "duplicate")
    find(texts, "actions[1](b).at", "'attic'")
    find(texts, "'ghost'")
    find(texts, "precedence[0]", "'a'")
    find(texts, "precedence[1]", "'zz'")
    assert len(texts) == 7


# --------------------------------------------------------------------------- files


def test_malformed_yaml_names_file_and_line() -> None:
    path = DATA / "malformed.yaml"
    with pytest.raises(MissionError) as info:
        load_mission(path)
    (issue,) = info.value.issues
    # the unclosed flow mapping opens on line 3; YAML notices it on line 4
    assert str(issue).startswith(f"{path}:4:"), str(issue)
    assert "YAML" in str(issue)


def test_malformed_json_names_file_and_line() -> None:
    path = DATA / "malformed.json"
    with pytest.raises(MissionError) as info:
        load_mission(path)
    (issue,) = info.value.issues
    assert str(issue).startswith(f"{path}:3:"), str(issue)
    assert "JSON" in str(issue)


def test_missing_file() -> None:
    with pytest.raises(MissionError) as info:
        load_mission(DATA / "does-not-exist.yaml")
    assert "does-not-exist.yaml" in str(info.value)


# --------------------------------------------------------------------------- conveniences


def test_leaf_shorthand_inline_locations_and_robot_id_override() -> None:
    p = compile_mission(load_mission(DATA / "tiny.yaml"), "tiny.yaml")
    # leaf shorthand: `weld`, `weld-mobile` and `scan` are bare strings in the file
    assert set(p.action_ids) == {"move-1", "weld", "weld-mobile", "scan"}
    process = p.nodes[p.node_index["process"]]
    assert [p.nodes[c].id for c in process.children] == ["weld", "weld-mobile"]
    # inline [x, y]: ugv-2 starts at (1, 1), scan is at (2, 2)
    r2 = p.robot_index["ugv-2"]
    assert tuple(p.loc_xy[p.start[r2]]) == (1.0, 1.0)
    scan = p.action_index["scan"]
    assert tuple(p.loc_xy[p.at[scan]]) == (2.0, 2.0)
    assert p.to[scan] == p.at[scan]
    # `by` keyed by robot id overrides the type's entry for that robot only
    mv = p.action_index["move-1"]
    r1 = p.robot_index["ugv-1"]
    assert (p.duration[mv, r1], p.cost[mv, r1]) == (4.0, 0.12)
    assert (p.duration[mv, r2], p.cost[mv, r2]) == (6.0, 0.3)
    arm = p.robot_index["arm-1"]
    assert not p.capable[mv, arm] and math.isnan(p.duration[mv, arm])
    # task-level precedence: move-1 before both actions of `process`
    assert sorted(p.action_ids[int(b)] for b in p.succs(mv)) == ["weld", "weld-mobile"]


def test_same_inline_point_is_one_location() -> None:
    m = mission()
    m["actions"][3]["at"] = [5, 5]
    m["actions"][0]["to"] = [5, 5]
    p = compile_mission(m, SRC)
    assert p.at[3] == p.to[0]


def test_criteria_override() -> None:
    m = mission(criteria={"makespan": 0.2, "cost": 0.8})
    assert compile_mission(m, SRC).criteria == pytest.approx((0.0, 0.2, 0.8))
    p = compile_mission(m, SRC, criteria_override={"makespan": 1, "cost": 0})
    assert p.criteria == pytest.approx((0.0, 1.0, 0.0))
    # a partial override keeps the other weights, then all are normalised
    p = compile_mission(m, SRC, criteria_override={"makespan": 0.8})
    assert p.criteria == pytest.approx((0.0, 0.5, 0.5))


def test_criteria_all_zero_in_the_file() -> None:
    one_issue(mission(criteria={"makespan": 0, "cost": 0}), "criteria")


def test_cli_criteria_parser() -> None:
    from mission.criteria import parse_criteria

    assert parse_criteria("makespan=1,cost=0") == {"makespan": 1.0, "cost": 0.0}
    assert parse_criteria(None) is None
    with pytest.raises(MissionError) as info:
        parse_criteria("speed=1,cost=x,makespan=-1")
    texts = [str(i) for i in info.value.issues]
    assert len(texts) == 3
    find(texts, "speed=1")
    find(texts, "cost=x")
    find(texts, "makespan=-1")


# --------------------------------------------------------------------------- round trips


def assert_same_arrays(a: Problem, b: Problem) -> None:
    assert a.action_ids == b.action_ids
    assert a.robot_ids == b.robot_ids
    assert a.robot_types == b.robot_types
    for name in ("duration", "cost", "quality", "capable", "speed", "power", "loc_xy",
                 "pred_ptr", "pred_idx", "succ_ptr", "succ_idx", "leaf_of"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    # places by coordinates (inline points get names in an export)
    for name in ("at", "to", "start"):
        np.testing.assert_array_equal(a.loc_xy[getattr(a, name)], b.loc_xy[getattr(b, name)],
                                      err_msg=name)
    np.testing.assert_array_equal(a.end >= 0, b.end >= 0)
    np.testing.assert_array_equal(a.loc_xy[a.end[a.end >= 0]], b.loc_xy[b.end[b.end >= 0]])
    assert a.criteria == pytest.approx(b.criteria)
    assert [(n.id, n.qaf.name if n.qaf else None, n.children, n.action) for n in a.nodes] == \
        [(n.id, n.qaf.name if n.qaf else None, n.children, n.action) for n in b.nodes]
    assert a.impossible == b.impossible


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_dump_and_load_round_trip(tmp_path: Path, suffix: str) -> None:
    mf = load_mission(DATA / "tiny.yaml")
    path = tmp_path / f"again{suffix}"
    text = dump_mission(mf, path)
    assert path.read_text(encoding="utf-8") == text
    if suffix == ".json":
        json.loads(text)
    again = load_mission(path)
    assert again.model_dump(mode="json") == mf.model_dump(mode="json")
    assert_same_arrays(compile_mission(mf, "a"), compile_mission(again, "b"))


def test_dump_of_a_dict_without_path_is_json() -> None:
    text = dump_mission(BASE)
    assert json.loads(text) == json.loads(json.dumps(BASE))


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_export_reloaded_compiles_to_the_same_arrays(tmp_path: Path, suffix: str) -> None:
    original = compile_mission(load_mission(DATA / "tiny.yaml"), "tiny.yaml")
    exported = export_mission(original)
    # expanded: `by` keyed by robot id only, every location named, action-level precedence
    robot_ids = set(original.robot_ids)
    for a in exported["actions"]:
        assert set(a["by"]) <= robot_ids
        for key in ("at", "to"):
            if key in a:
                assert a[key] in exported["locations"]
    for r in exported["robots"]:
        assert r["start"] in exported["locations"]
    action_ids = set(original.action_ids)
    assert all(a in action_ids and b in action_ids for a, b in exported["precedence"])
    path = tmp_path / f"export{suffix}"
    dump_mission(exported, path)
    again = compile_mission(load_mission(path), str(path))
    assert_same_arrays(original, again)
    # exporting the export changes nothing
    assert export_mission(again) == json.loads(json.dumps(exported))


def test_greenhouse_export_round_trip() -> None:
    from scenarios.greenhouse import build_greenhouse

    for setup in (1, 4):
        original = compile_mission(build_greenhouse(setup), f"greenhouse-{setup}")
        exported = json.loads(json.dumps(export_mission(original)))
        assert_same_arrays(original, compile_mission(exported, "export"))


@pytest.mark.parametrize("override, field", [
    ({"makespan": 0}, "criteria"),  # with the file's cost 0: all zero
    ({"makespan": -1}, "makespan"),
    ({"cost": float("nan")}, "cost"),
])
def test_bad_criteria_override_is_a_mission_error(override: dict[str, float], field: str) -> None:
    m = mission(criteria={"makespan": 0.5, "cost": 0})
    with pytest.raises(MissionError) as info:
        compile_mission(m, SRC, criteria_override=override)
    assert field in str(info.value)


def test_bad_criteria_override_is_listed_with_the_other_problems() -> None:
    m = mission()
    m["actions"][1]["at"] = "nowhere"
    with pytest.raises(MissionError) as info:
        compile_mission(m, SRC, criteria_override={"makespan": -1})
    texts = [str(i) for i in info.value.issues]
    find(texts, "'nowhere'")
    find(texts, "makespan")


def test_export_names_inline_points_without_clashing_with_file_names() -> None:
    m = mission()
    # the file names a location "loc3"; the inline point [1, 1] is compiled as place 3
    m["locations"]["loc3"] = [9, 9]
    m["robots"][0]["start"] = [1, 1]
    m["actions"][3]["at"] = "loc3"
    original = compile_mission(m, SRC)
    assert original.loc_names[3].startswith("@")
    exported = export_mission(original)
    assert exported["locations"]["loc3"] == [9.0, 9.0]
    assert len(exported["locations"]) == len(original.loc_names)
    assert_same_arrays(original, compile_mission(exported, "export"))
