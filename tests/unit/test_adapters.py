"""Job-shop, flexible job-shop and C-MDVRP adapters: parsing, shapes, valid greedy plans."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from validator import check_plan

from agents.search.greedy import solve_greedy
from agents.search.solve import solve
from agents.search.stop import MaxIterations
from mission.errors import MissionError
from mission.plan import export_mission
from mission.problem import compile_mission
from scenarios import cmdvrp as vrp
from scenarios import jobshop as js
from scenarios import resolve

DATA = Path(__file__).resolve().parents[1] / "data"
MK = [f"mk{i:02d}" for i in range(1, 11)]
CLASSIC = ["ft06", "la01", "ft10"]
CORDEAU = ["p01", "p02", "p03", "p04", "p05"]


def greedy_plan(mission: dict[str, Any], source: str = "") -> tuple[Any, dict[str, Any]]:
    problem = compile_mission(mission, source)
    result = solve_greedy(problem)
    assert result.feasible, source
    plan = result.plan()
    problems = check_plan(export_mission(problem), plan)
    assert problems == [], f"{source}: {problems[:5]}"
    return problem, plan


def leaves(node: dict[str, Any]) -> list[str]:
    if "action" in node:
        return [node["action"]]
    return [a for c in node["children"] for a in leaves(c)]


# ------------------------------------------------------------------ job shops: parsing


def test_tiny_fjsp_parses_one_based_and_shifts_machines() -> None:
    inst = js.parse_fjsp((DATA / "tiny_fjsp.txt").read_text(), "tiny")
    assert (inst.n_jobs, inst.n_operations, inst.n_machines) == (2, 4, 2)
    # the file numbers machines 1..2 (no machine 0): shifted to 0..1
    assert inst.jobs[0] == [[(0, 3), (1, 5)], [(1, 4)]]
    assert inst.jobs[1] == [[(0, 2)], [(0, 6), (1, 1)]]
    # a file with a machine 0 is read as 0-based
    assert js.parse_fjsp("1 2\n1 2 0 3 1 4\n").jobs == [[[(0, 3), (1, 4)]]]


def test_tiny_fjsp_explicit_base_is_checked() -> None:
    with pytest.raises(ValueError, match="machine 2 outside 0..1"):
        js.parse_fjsp((DATA / "tiny_fjsp.txt").read_text(), "t", base=0)


def test_tiny_fjsp_mission_and_plans() -> None:
    m = js.load_fjsp(DATA / "tiny_fjsp.txt")
    assert [r["id"] for r in m["robots"]] == ["m0", "m1"]
    assert all(r["speed_mps"] == 0 and r["start"] == "shop" for r in m["robots"])
    assert m["criteria"] == {"makespan": 1, "cost": 0}
    by = {a["id"]: a["by"] for a in m["actions"]}
    assert by["j0.o0"] == {"m0": {"duration_s": 3, "cost_kj": 0},
                           "m1": {"duration_s": 5, "cost_kj": 0}}
    assert by["j1.o0"] == {"m0": {"duration_s": 2, "cost_kj": 0}}
    assert m["precedence"] == [["j0.o0", "j0.o1"], ["j1.o0", "j1.o1"]]
    assert [c["id"] for c in m["tree"]["children"]] == ["j0", "j1"]
    problem, plan = greedy_plan(m, "tiny")
    assert plan["makespan_s"] >= 8  # the optimum, worked out by hand
    best = solve(problem, stop=MaxIterations(300), seed=1, agents=1)
    assert best.makespan == pytest.approx(8)
    assert check_plan(export_mission(problem), best.plan()) == []


def test_tiny_jobshop_skips_orlib_header() -> None:
    inst = js.parse_jobshop((DATA / "tiny_jobshop.txt").read_text(), "tiny")
    assert (inst.n_jobs, inst.n_operations, inst.n_machines) == (3, 6, 2)
    assert inst.jobs[1] == [[(1, 4)], [(0, 1)]]
    m, opt = js.load_jobshop(DATA / "tiny_jobshop.txt")
    assert opt is None and "best_known" not in m
    # every operation has exactly one machine
    assert all(len(a["by"]) == 1 for a in m["actions"])
    _, plan = greedy_plan(m, "tiny-jobshop")
    # lower bound: machine 0's work (3 + 1 + 2), job 2's chain (2 + 3), job 0's (3 + 2)
    assert plan["makespan_s"] >= 6


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("2 2\n1 1 0 3\n", "2 jobs announced, 1 job lines"),
        ("1 2\n2 1 0 3\n", "operation 1 is missing"),
        ("1 2\n1 2 0 3\n", "fewer than 2 machines"),
        ("1 2\n1 1 0 3 7\n", "numbers left"),
        ("1 2\n1 1 0 x\n", "'x' is not a number"),
        ("1 2\n1 1 0 -3\n", "negative duration"),
        ("1 2\n1 0\n", "has no machine"),
    ],
)
def test_bad_fjsp_text_is_refused_with_its_place(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        js.parse_fjsp(text, "bad")


def test_bad_jobshop_text_is_refused() -> None:
    with pytest.raises(ValueError, match="expected 4 numbers"):
        js.parse_jobshop("1 2\n0 3 1\n", "bad")
    with pytest.raises(ValueError, match="no `jobs machines` header"):
        js.parse_jobshop("hello\n", "bad")
    with pytest.raises(ValueError, match="not a shipped instance"):
        js.load_jobshop("ft99")


# ------------------------------------------------------------------ job shops: shipped data


def test_mk01_shape() -> None:
    m = js.load_fjsp("mk01")
    assert len(m["robots"]) == 6
    assert len(m["tree"]["children"]) == 10
    assert len(m["actions"]) == 55
    assert len(m["precedence"]) == 55 - 10
    assert m["best_known"] == {"makespan_s": 40}
    assert set(leaves(m["tree"])) == {a["id"] for a in m["actions"]}
    # job 0, operation 0 of mk01: machines 0 (5) and 2 (4), as in the file (0-based copy)
    first = next(a for a in m["actions"] if a["id"] == "j0.o0")
    assert {k: v["duration_s"] for k, v in first["by"].items()} == {"m0": 5, "m2": 4}


def test_best_known_values() -> None:
    assert [js.best_known(n) for n in CLASSIC] == [55, 666, 930]
    assert [js.best_known(n) for n in MK] == [40, 26, 204, 60, 172, 57, 139, 523, 307, 195]
    assert js.best_known("nope") is None
    assert vrp.best_known("p01") == 576.87
    assert vrp.best_known("p02") == 473.53
    assert vrp.best_known("p99") is None


def test_capacitated_cmdvrp_respects_vehicle_capacity() -> None:
    from validator import check_plan

    from agents.search.greedy import solve_greedy
    from mission.plan import export_mission
    from mission.problem import compile_mission
    from scenarios import resolve

    mission, _ = resolve("cmdvrp:p01:closed:cap")
    assert all(r["payload"] == 80 for r in mission["robots"])
    assert "enforced" in mission["notes"]
    p = compile_mission(mission)
    plan = solve_greedy(p).plan()
    assert max(plan["resources"]["peak_load"].values()) <= 80
    assert check_plan(export_mission(p), plan) == []


def test_classic_shapes() -> None:
    for name, (n, mach) in {"ft06": (6, 6), "la01": (10, 5), "ft10": (10, 10)}.items():
        m, opt = js.load_jobshop(name)
        assert opt == js.best_known(name)
        assert len(m["robots"]) == mach
        assert len(m["actions"]) == n * mach


def test_ft06_greedy_is_valid_and_not_below_the_optimum() -> None:
    m, opt = js.load_jobshop("ft06")
    assert opt == 55
    _, plan = greedy_plan(m, "ft06")
    assert plan["makespan_s"] >= 55 - 1e-9


@pytest.mark.parametrize("name", CLASSIC + MK)
def test_every_shop_mission_has_a_valid_greedy_plan(name: str) -> None:
    m = js.load_jobshop(name)[0] if name in CLASSIC else js.load_fjsp(name)
    _, plan = greedy_plan(m, name)
    best = js.best_known(name)
    assert best is not None and plan["makespan_s"] >= best - 1e-9
    assert plan["cost_kj"] == 0


# ------------------------------------------------------------------ C-MDVRP


def test_tiny_cordeau_parses() -> None:
    inst = vrp.parse_cordeau((DATA / "tiny_cmdvrp").read_text(), "tiny")
    assert inst.vehicles_per_depot == 2
    assert inst.depots == [(0, 0), (10, 0)]
    assert inst.limits == [(0, 10), (0, 10)]
    assert [c.id for c in inst.customers] == [1, 2, 3, 4]
    assert inst.customers[0].service == 1 and inst.customers[1].demand == 5
    assert inst.customers[2].depots == [1]  # mask 2: the second depot only
    assert inst.customers[0].depots == [0, 1]


def test_tiny_precedence_parses() -> None:
    assert vrp.parse_precedence((DATA / "tiny_precedence.txt").read_text()) == [(1, 2), (4, 3)]
    with pytest.raises(ValueError, match="offsets are not supported"):
        vrp.parse_precedence("1 2 5 0\n")
    with pytest.raises(ValueError, match="expected `pred succ"):
        vrp.parse_precedence("1 2 3\n")


def test_tiny_cmdvrp_mission() -> None:
    m = vrp.load_cmdvrp(DATA / "tiny_cmdvrp", DATA / "tiny_precedence.txt", closed=True)
    assert [r["id"] for r in m["robots"]] == ["d1-v1", "d1-v2", "d2-v1", "d2-v2"]
    assert all(r["speed_mps"] == 1 and r["power_w"] == 1000 for r in m["robots"])
    assert [r["end"] for r in m["robots"]] == [r["start"] for r in m["robots"]]
    assert m["locations"]["depot-2"] == [10, 0] and m["locations"]["c4"] == [10, 3]
    acts = {a["id"]: a for a in m["actions"]}
    assert acts["c1"]["by"] == {"vehicle": {"duration_s": 1, "cost_kj": 0}}
    assert set(acts["c3"]["by"]) == {"d2-v1", "d2-v2"}
    assert acts["c2"]["meta"]["demand"] == 5
    assert m["precedence"] == [["c1", "c2"], ["c4", "c3"]]
    assert "uncapacitated" in m["notes"]
    assert m["criteria"] == {"makespan": 0, "cost": 1}
    _, plan = greedy_plan(m, "tiny-cmdvrp")
    # c3 is served from depot 2
    assert any(e["action"] == "c3" for r in ("d2-v1", "d2-v2") for e in plan["schedules"][r])
    check_cost_is_distance(m, plan)

    open_m = vrp.load_cmdvrp(DATA / "tiny_cmdvrp", closed=False)
    assert all("end" not in r for r in open_m["robots"]) and open_m["precedence"] == []
    _, plan = greedy_plan(open_m, "tiny-open")
    check_cost_is_distance(open_m, plan)


def check_cost_is_distance(m: dict[str, Any], plan: dict[str, Any]) -> None:
    """The plan's cost (kJ) is the total route length, and its makespan the longest route."""
    locs = m["locations"]
    acts = {a["id"]: a for a in m["actions"]}
    total = 0.0
    longest = 0.0
    for r in m["robots"]:
        here = locs[r["start"]]
        t = 0.0
        for e in plan["schedules"].get(r["id"], []):
            there = locs[acts[e["action"]]["at"]]
            total += math.dist(here, there)
            here = there
            t = e["finish_s"]
        if "end" in r:
            back = math.dist(here, locs[r["end"]])
            total += back
            t += back
        longest = max(longest, t)
    assert plan["cost_kj"] == pytest.approx(total)
    assert plan["makespan_s"] == pytest.approx(longest)


def test_p01_shape_and_precedence() -> None:
    m = vrp.load_cmdvrp("p01", vrp.shipped_precedence("p01"))
    assert len(m["actions"]) == 50
    assert len([k for k in m["locations"] if k.startswith("depot-")]) == 4
    assert len(m["robots"]) == 16
    assert all(r["end"] == r["start"] and r["meta"]["capacity"] == 80 for r in m["robots"])
    assert m["precedence"] == [["c12", "c33"], ["c21", "c13"], ["c15", "c17"]]
    assert m["best_known"]["cost_kj"] == 576.87
    problem = compile_mission(m, "p01+prec")
    a, b = problem.action_index["c12"], problem.action_index["c33"]
    assert a in set(problem.preds(b).tolist())
    _, plan = greedy_plan(m, "p01+prec")
    check_cost_is_distance(m, plan)
    fin = {e["action"]: e for s in plan["schedules"].values() for e in s}
    for x, y in m["precedence"]:
        assert fin[x]["finish_s"] <= fin[y]["start_s"] + 1e-9


@pytest.mark.parametrize("name", CORDEAU)
@pytest.mark.parametrize("closed", [True, False])
def test_every_cordeau_mission_has_a_valid_greedy_plan(name: str, closed: bool) -> None:
    m = vrp.load_cmdvrp(name, closed=closed)
    _, plan = greedy_plan(m, f"{name} closed={closed}")
    check_cost_is_distance(m, plan)


def test_bad_cordeau_text_is_refused() -> None:
    with pytest.raises(ValueError, match="only type 2"):
        vrp.parse_cordeau("1 1 1 1\n0 1\n1 0 0 0 0 1 1 1\n2 0 0 0 0 0 0\n")
    with pytest.raises(ValueError, match="expected 5 lines"):
        vrp.parse_cordeau("2 1 2 1\n0 1\n1 0 0 0 0 1 1 1\n")
    with pytest.raises(ValueError, match="not in the instance"):
        vrp.mdvrp_mission(vrp.parse_cordeau((DATA / "tiny_cmdvrp").read_text()), [(1, 9)])


# ------------------------------------------------------------------ scenario names


@pytest.mark.parametrize(
    ("name", "robots", "actions", "closed", "prec"),
    [
        ("jobshop:ft06", 6, 36, None, 30),
        ("fjsp:mk01", 6, 55, None, 45),
        ("cmdvrp:p01", 16, 50, False, 0),
        ("cmdvrp:p01+prec", 16, 50, False, 3),
        ("cmdvrp:p01:closed", 16, 50, True, 0),
        ("cmdvrp:p01+prec:closed", 16, 50, True, 3),
        ("cmdvrp:p02:open", 8, 50, False, 0),
    ],
)
def test_scenario_names_resolve(
    name: str, robots: int, actions: int, closed: bool | None, prec: int
) -> None:
    m, source = resolve(name)
    assert source == name
    assert (len(m["robots"]), len(m["actions"]), len(m["precedence"])) == (robots, actions, prec)
    if closed is not None:
        assert all(("end" in r) == closed for r in m["robots"])
    compile_mission(m, source)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("jobshop:ft99", "not a shipped instance"),
        ("fjsp:mk11", "not a shipped instance"),
        ("cmdvrp:p99", "not a shipped instance"),
        ("cmdvrp:p02+prec", "no precedence file"),
        ("jobshop:", "expected jobshop:NAME"),
    ],
)
def test_bad_scenario_names_are_mission_errors(name: str, message: str) -> None:
    with pytest.raises(MissionError, match=message):
        resolve(name)


def test_scenario_name_takes_a_file_path() -> None:
    m, _ = resolve(f"fjsp:{DATA / 'tiny_fjsp.txt'}")
    assert len(m["actions"]) == 4
    m, _ = resolve(f"cmdvrp:{DATA / 'tiny_cmdvrp'}:closed")
    assert all("end" in r for r in m["robots"])
