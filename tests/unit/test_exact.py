"""The exact baseline (`agents.search.exact.solve_cpsat`, OR-Tools CP-SAT, the `exact` extra).

Tiny missions with optima worked out by hand: an XOR that the optimum resolves one way for
makespan and the other way for cost, a precedence across robots, a robot with an `end`, an OR,
a location capacity (paired holds and the reservoir fallback) and a payload. Every plan goes
through the independent validator. Greenhouse setup 5 in 10 s returns a valid plan. The tests
that need OR-Tools are skipped without it; `import agents.search.exact` works either way.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from validator import check_plan

import agents.search.exact as exact
from mission.plan import export_mission
from mission.problem import Problem, compile_mission
from mission.result import Result
from mission.schedule import Evaluator

SQ2 = math.sqrt(2.0)


@pytest.fixture
def ortools() -> Any:
    return pytest.importorskip("ortools")


def valid(problem: Problem, result: Result) -> None:
    assert result.feasible, result.status
    problems = check_plan(export_mission(problem), result.plan())
    assert problems == [], problems


def tiny(criteria: dict[str, float]) -> dict[str, Any]:
    """ugv-1 must come home; a1 (ugv) precedes a4 (arm); XOR: a2 (ugv, far, cheap) or a3
    (arm, at its start, long, dear)."""
    return {
        "name": "tiny-xor",
        "robots": [
            {"id": "ugv-1", "type": "ugv", "start": "depot", "end": "depot", "speed_mps": 1.0,
             "power_w": 100},
            {"id": "arm-1", "type": "arm", "start": "B", "speed_mps": 1.0, "power_w": 50},
        ],
        "locations": {"depot": [0, 0], "A": [2, 0], "B": [0, 2], "C": [4, 0]},
        "tree": {"id": "root", "q": "AND", "children": [
            {"action": "a1"},
            {"id": "choice", "q": "XOR", "children": [{"action": "a2"}, {"action": "a3"}]},
            {"action": "a4"},
        ]},
        "actions": [
            {"id": "a1", "at": "A", "by": {"ugv": {"duration_s": 3, "cost_kj": 0.3}}},
            {"id": "a2", "at": "C", "by": {"ugv": {"duration_s": 1, "cost_kj": 0.1}}},
            {"id": "a3", "at": "B", "by": {"arm": {"duration_s": 5, "cost_kj": 1.0}}},
            {"id": "a4", "at": "A", "by": {"arm": {"duration_s": 2, "cost_kj": 0.2}}},
        ],
        "criteria": criteria,
        "precedence": [["a1", "a4"]],
    }


# By hand. With a3: ugv depot->A (2 s), a1 [2, 5], back home by 7; the arm does a3 at B
# [0, 5], drives B->A (2 sqrt 2 s) and does a4 [5 + 2 sqrt 2, 7 + 2 sqrt 2] (a1 is done by
# then). Doing a4 first would put a3 after a drive back: longer. Cost: 0.3 + 1.0 + 0.2 kJ,
# ugv 4 s x 100 W, arm 2 sqrt 2 s x 50 W.
MK_A3 = 7 + 2 * SQ2
COST_A3 = 1.5 + 0.4 + 0.1 * SQ2
# With a2: the ugv drives depot->A->C->depot (2 + 2 + 4 s): a1 [2, 5], a2 [7, 8], home at 12
# (or C first: the same 8 s); the arm drives B->A and does a4 at [5, 7]. Cost 0.6 kJ of
# actions, ugv 8 s x 100 W, arm 2 sqrt 2 s x 50 W.
MK_A2 = 12.0
COST_A2 = 0.6 + 0.8 + 0.1 * SQ2


def test_import_works_and_solve_names_the_extra_without_ortools(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(exact, "_cp", None)
    assert not exact.available()
    with pytest.raises(ImportError, match=r"pip install 'mrplan\[exact\]'"):
        exact.solve_cpsat(compile_mission(tiny({"makespan": 1, "cost": 0})), time_limit=1)


@pytest.mark.parametrize("use_hint", [True, False])
def test_makespan_optimum_takes_the_arm_branch(ortools: Any, use_hint: bool) -> None:
    p = compile_mission(tiny({"makespan": 1, "cost": 0}))
    res = exact.solve_cpsat(p, time_limit=10, use_hint=use_hint)
    assert res.status == "optimal" and res.solver == "cpsat"
    valid(p, res)
    assert sorted(res.plan()["actions"]) == ["a1", "a3", "a4"]
    assert res.makespan == pytest.approx(MK_A3, abs=1e-9)
    assert res.cost == pytest.approx(COST_A3, abs=1e-9)
    st = res.stats
    assert st["cpsat_status"] == "OPTIMAL" and st["objective_mode"] == "makespan"
    assert st["objective"] == pytest.approx(MK_A3, abs=1e-9)
    # a valid bound: below the optimum by no more than the rounding slack
    assert MK_A3 - st["bound_slack_s"] - 1e-9 <= st["bound_makespan_s"] <= MK_A3 + 1e-9
    assert 0 <= st["gap"] <= st["bound_slack_s"] / MK_A3 + 1e-9
    for key in ("wall_s", "branches", "conflicts"):
        assert key in st


@pytest.mark.parametrize("use_hint", [True, False])
def test_cost_optimum_takes_the_ugv_branch(ortools: Any, use_hint: bool) -> None:
    p = compile_mission(tiny({"makespan": 0, "cost": 1}))
    res = exact.solve_cpsat(p, time_limit=10, use_hint=use_hint)
    assert res.status == "optimal"
    valid(p, res)
    assert sorted(res.plan()["actions"]) == ["a1", "a2", "a4"]
    assert res.cost == pytest.approx(COST_A2, abs=1e-9)
    st = res.stats
    assert st["objective_mode"] == "cost"
    assert st["objective"] == pytest.approx(COST_A2, abs=1e-9)
    assert COST_A2 - 1e-6 <= st["bound_cost_kj"] <= COST_A2 + 1e-9


def test_weighted_optimum_uses_the_evaluator_scalarisation(ortools: Any) -> None:
    p = compile_mission(tiny({"makespan": 0.5, "cost": 0.5}))
    # reference scales: mean work per robot (3 + 1 + 5 + 2) / 2 s, summed mean cost 1.6 kJ
    wm, wc = (0.5 + 1e-6) / 5.5, (0.5 + 1e-6) / 1.6
    assert Evaluator(p).weights == pytest.approx((wm, wc))
    f_a3, f_a2 = wm * MK_A3 + wc * COST_A3, wm * MK_A2 + wc * COST_A2
    assert f_a3 < f_a2  # 1.531 against 1.573
    res = exact.solve_cpsat(p, time_limit=10, use_hint=False)
    assert res.status == "optimal"
    valid(p, res)
    assert sorted(res.plan()["actions"]) == ["a1", "a3", "a4"]
    st = res.stats
    assert st["objective_mode"] == "weighted"
    assert st["objective"] == pytest.approx(f_a3, rel=1e-9)
    assert Evaluator(p).score(res.makespan, res.cost) == pytest.approx(f_a3, rel=1e-9)
    assert f_a3 - st["bound_slack"] - 1e-9 <= st["bound_objective"] <= f_a3 + 1e-9


def test_or_task_does_only_what_pays(ortools: Any) -> None:
    m = tiny({"makespan": 0, "cost": 1})
    m["tree"]["children"][1]["q"] = "OR"
    p = compile_mission(m)
    res = exact.solve_cpsat(p, time_limit=10)
    assert res.status == "optimal"
    valid(p, res)
    assert sorted(res.plan()["actions"]) == ["a1", "a2", "a4"]  # one child of the OR: a2
    assert res.cost == pytest.approx(COST_A2, abs=1e-9)


def test_pruned_model_never_claims_optimality(ortools: Any) -> None:
    p = compile_mission(tiny({"makespan": 1, "cost": 0}))
    res = exact.solve_cpsat(p, time_limit=5, max_arcs=1)
    assert res.stats["pruned"] and res.status == "feasible"
    assert "bound_makespan_s" not in res.stats
    valid(p, res)


def holders(paired: bool) -> dict[str, Any]:
    """Two robots at one place with a single holder: each puts (claims) then takes (releases)."""
    actions = []
    for k in (1, 2):
        actions += [
            {"id": f"put{k}", "at": "ws", "claim": {"ws": 1},
             "by": {f"r{k}": {"duration_s": 1, "cost_kj": 0}}},
            {"id": f"take{k}", "at": "ws", "release": {"ws": 1},
             "by": {f"r{k}": {"duration_s": 1, "cost_kj": 0}}},
        ]
    return {
        "name": "holders",
        "robots": [{"id": f"r{k}", "type": "arm", "start": "ws", "speed_mps": 0.0}
                   for k in (1, 2)],
        "locations": {"ws": {"xy": [0, 0], "capacity": 1}},
        "tree": {"id": "root", "q": "AND",
                 "children": [{"action": a["id"]} for a in actions]},
        "actions": actions,
        "criteria": {"makespan": 1, "cost": 0},
        "precedence": [["put1", "take1"], ["put2", "take2"]] if paired else [],
    }


def test_location_capacity_paired_holds(ortools: Any) -> None:
    # one holder: r2 can put only once r1 has taken (at 2): put2 [2, 3], take2 [3, 4]
    p = compile_mission(holders(paired=True))
    res = exact.solve_cpsat(p, time_limit=10, use_hint=False)
    assert res.stats["capacities"] == {"ws": "cumulative"}
    assert res.status == "optimal"
    valid(p, res)
    assert res.makespan == pytest.approx(4.0)


def test_location_capacity_reservoir(ortools: Any) -> None:
    # no precedence: taking first (occupancy below 0 is no violation) leaves room for both
    p = compile_mission(holders(paired=False))
    res = exact.solve_cpsat(p, time_limit=10, use_hint=False)
    assert res.stats["capacities"] == {"ws": "reservoir"}
    assert res.status == "optimal"
    valid(p, res)
    assert res.makespan == pytest.approx(2.0)


def test_payload_forces_pick_drop_alternation(ortools: Any) -> None:
    # on a line: picks at 1 and 2, drops at 3 and 4. Unbounded: 1,2,3,4 (4 s driving + 4 s
    # work = 8 s). Payload 1: pick, drop, pick, drop; best P1 D1 P2 D2 = 1 + 2 + 1 + 2 s of
    # driving + 4 s of work = 10 s.
    def mission(payload: float | None) -> dict[str, Any]:
        robot: dict[str, Any] = {"id": "v", "type": "v", "start": "o", "speed_mps": 1.0}
        if payload is not None:
            robot["payload"] = payload
        spots = {"p1": 1, "p2": 2, "d1": 3, "d2": 4}
        return {
            "name": "payload",
            "robots": [robot],
            "locations": {"o": [0, 0], **{k: [float(v), 0.0] for k, v in spots.items()}},
            "tree": {"id": "root", "q": "AND", "children": [{"action": k} for k in spots]},
            "actions": [{"id": k, "at": k, "load": 1.0 if k[0] == "p" else -1.0,
                         "by": {"v": {"duration_s": 1, "cost_kj": 0}}} for k in spots],
            "criteria": {"makespan": 1, "cost": 0},
        }

    for payload, best in ((None, 8.0), (1.0, 10.0)):
        p = compile_mission(mission(payload))
        res = exact.solve_cpsat(p, time_limit=10, use_hint=False)
        assert res.status == "optimal"
        valid(p, res)
        assert res.makespan == pytest.approx(best)


@pytest.mark.parametrize("setup", [1, 4])
def test_greenhouse_model_admits_the_greedy_plan(ortools: Any, setup: int) -> None:
    """The model is not over-constrained: fixed to the greedy plan, it has a solution."""
    from agents.search.greedy import solve_greedy
    from scenarios.greenhouse import build_greenhouse

    p = compile_mission(build_greenhouse(setup))
    greedy = solve_greedy(p)
    assert greedy.schedule is not None
    res = exact.solve_cpsat(p, time_limit=20, hint_routes=greedy.schedule.routes,
                            parameters={"fix_variables_to_their_hinted_value": True})
    assert res.feasible
    valid(p, res)
    assert res.makespan <= greedy.makespan + 1e-6
    assert res.cost == pytest.approx(greedy.cost, rel=1e-9)


def test_greenhouse_setup5_in_10s(ortools: Any) -> None:
    from scenarios.greenhouse import build_greenhouse

    p = compile_mission(build_greenhouse(5))
    res = exact.solve_cpsat(p, time_limit=10)
    assert res.status in ("feasible", "optimal")
    valid(p, res)
    st = res.stats
    assert st["wall_s"] < 15
    if st["decode"] == "hint":  # no solution of its own in time (CI under load): its start
        assert res.makespan == pytest.approx(st["hint_makespan_s"])
    else:
        assert st["bound_makespan_s"] <= res.makespan + 1e-9
    assert res.makespan <= st["hint_makespan_s"] + 1e-6  # never worse than its greedy start
    assert res.history and res.history[-1][1:] == (res.makespan, res.cost)


def test_cli_plan_with_cpsat(ortools: Any, tmp_path: Path) -> None:
    from mrplan.cli import main

    out = tmp_path / "plan.json"
    assert main(["plan", "greenhouse", "--setup", "2", "--solver", "cpsat", "--time-limit", "3",
                 "--out", str(out)]) == 0
    plan = json.loads(out.read_text())
    assert plan["solver"] == "cpsat" and plan["mission_id"] == "greenhouse-2"
    # in 3 s on a busy machine CP-SAT may still be presolving: then the greedy start comes back
    assert plan["stats"]["cpsat_status"] in ("OPTIMAL", "FEASIBLE", "UNKNOWN")
    assert plan["stats"]["decode"] in ("builder", "solver_times", "hint")
    from scenarios.greenhouse import build_greenhouse

    assert check_plan(export_mission(compile_mission(build_greenhouse(2))), plan) == []
