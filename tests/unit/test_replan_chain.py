"""The replan's one chain (``agents.search.replan.plan_chain``) without a process or a
solver: planners tried in order (the team's, the broker's CBM, the greedy build), a plan
with nothing or nothing feasible passed over, a plan that breaks a rule recorded and passed
over, the last planner's answer final."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from agents.search import replan as rp
from agents.search.replan import RevisionRejected, own_planners, plan_chain


def _merge(calls: list[str]):  # type: ignore[no-untyped-def]
    def merged(problem, rem, result, used, seed, revision, mission_id):  # type: ignore[no-untyped-def]
        calls.append(f"merge {used}")
        if result is BREAKS:
            raise RevisionRejected([], used)
        return f"plan of {used}", SimpleNamespace(solver=used)
    return merged


def _planner(name: str, answer: Any, calls: list[str]):  # type: ignore[no-untyped-def]
    def plan(rest):  # type: ignore[no-untyped-def]
        calls.append(f"plan {name}")
        return answer
    return name, plan


FEASIBLE = SimpleNamespace(feasible=True)
INFEASIBLE = SimpleNamespace(feasible=False)
#: a feasible plan that breaks a rule once merged
BREAKS = SimpleNamespace(feasible=True)


def test_the_first_planner_with_a_valid_plan_is_used(monkeypatch):
    calls: list[str] = []
    told: list[str] = []
    monkeypatch.setattr(rp, "merged_plan", _merge(calls))
    rem = SimpleNamespace(rest="rest")
    chain = [_planner("cbm-team", None, calls), _planner("cbm", FEASIBLE, calls),
             _planner("greedy", FEASIBLE, calls)]
    plan, info = plan_chain("problem", rem, chain, seed=1, before=told.append)  # type: ignore[arg-type]
    assert (plan, info.solver) == ("plan of cbm", "cbm")
    assert calls == ["plan cbm-team", "plan cbm", "merge cbm"] and told == ["cbm-team", "cbm"]


def test_a_plan_that_breaks_a_rule_is_recorded_and_the_next_tried(monkeypatch):
    calls: list[str] = []
    rejected: list[dict[str, Any]] = []
    monkeypatch.setattr(rp, "merged_plan", _merge(calls))
    chain = [_planner("cbm-team", BREAKS, calls), _planner("cbm", INFEASIBLE, calls),
             _planner("greedy", FEASIBLE, calls)]
    _, info = plan_chain("problem", SimpleNamespace(rest="rest"), chain, seed=1,  # type: ignore[arg-type]
                         rejected=rejected)
    assert info.solver == "greedy"
    assert calls == ["plan cbm-team", "merge cbm-team", "plan cbm", "plan greedy",
                     "merge greedy"]
    assert [r["solver"] for r in rejected] == ["cbm-team"]


def test_the_last_planner_is_final(monkeypatch):
    calls: list[str] = []
    rejected: list[dict[str, Any]] = []
    monkeypatch.setattr(rp, "merged_plan", _merge(calls))
    chain = [_planner("cbm", BREAKS, calls), _planner("greedy", BREAKS, calls)]
    with pytest.raises(RevisionRejected):
        plan_chain("problem", SimpleNamespace(rest="rest"), chain, seed=1,  # type: ignore[arg-type]
                   rejected=rejected)
    assert [r["solver"] for r in rejected] == ["cbm", "greedy"]


def test_nothing_left_is_merged_without_a_planner(monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(rp, "merged_plan", _merge(calls))
    _, info = plan_chain("problem", SimpleNamespace(rest=None),  # type: ignore[arg-type]
                         [_planner("cbm", FEASIBLE, calls)], seed=1)
    assert info.solver == "none" and calls == ["merge none"]


def test_own_planners_the_cbm_then_the_greedy_build():
    assert [n for n, _ in own_planners("cbm", None, 1)] == ["cbm", "greedy"]
    assert [n for n, _ in own_planners("cbm", None, 1, fallback=False)] == ["cbm"]
    assert [n for n, _ in own_planners("greedy", None, 1)] == ["greedy"]
    with pytest.raises(ValueError, match="'cbm' or 'greedy'"):
        own_planners("exact", None, 1)
