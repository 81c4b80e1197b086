"""Replanning after consensus: plan what is left at time ``t`` with the robots still alive.

What has finished by ``t`` is kept; so is what a live robot has started (it runs to its
planned finish). An action a dead robot had started is lost and planned again. The rest of
the mission becomes a smaller mission of its own (:func:`remaining_mission`):

- every live robot starts where its last kept action left it, free at ``t`` or when its
  running action ends (``available_s``);
- a remaining action whose kept predecessor finishes after ``t`` may not start before that
  finish (``earliest_s``); pairs among remaining actions stay;
- a location holds, at the start, the units that kept claims took and kept releases have
  not given back (``occupied``);
- the tree keeps every choice still open: a task none of whose actions is kept is planned
  afresh (a plant not yet started may switch branch); a branch of an XOR/OR that has kept
  actions must be completed, unless the live robots cannot complete it: then it is
  abandoned (its kept actions are reported, not counted) and the choice is open again.

:func:`merge` puts the kept entries and the new plan together into one plan of the contract.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

from .errors import Issue, MissionError
from .problem import Problem

_EPS = 1e-9


@dataclass
class Split:
    """The state of a plan at time ``at_s``."""

    at_s: float
    alive: list[str]
    #: robot id -> entries kept (finished, or started by a live robot)
    kept: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    #: action ids of those entries
    kept_actions: set[str] = field(default_factory=set)
    #: actions a dead robot had started but not finished (to be done again)
    lost: list[str] = field(default_factory=list)
    #: kept actions in branches the survivors cannot complete (done, but no longer counted)
    abandoned: list[str] = field(default_factory=list)


def split_plan(problem: Problem, plan: dict[str, Any], at_s: float, alive: list[str]) -> Split:
    unknown = [r for r in alive if r not in problem.robot_index]
    if unknown:
        raise MissionError([Issue("--alive", f"unknown robot {r!r}") for r in unknown])
    sp = Split(at_s, list(alive))
    for rid, entries in plan.get("schedules", {}).items():
        keep = []
        for e in entries:
            started = e["start_s"] <= at_s + _EPS
            finished = e["finish_s"] <= at_s + _EPS
            if finished or (started and rid in alive):
                keep.append(dict(e))
            elif started:
                sp.lost.append(e["action"])
        sp.kept[rid] = keep
        sp.kept_actions.update(e["action"] for e in keep)
    return sp


def remaining_mission(problem: Problem, plan: dict[str, Any], at_s: float,
                      alive: list[str]) -> tuple[dict[str, Any], Split]:
    """The mission left at ``at_s`` for the robots ``alive``, and the split it came from."""
    sp = split_plan(problem, plan, at_s, alive)
    mf = problem.mission
    data = mf.model_dump(mode="json", exclude_none=True)
    kept = sp.kept_actions
    able = {a.id for a in mf.actions
            if any(problem.capable[problem.action_index[a.id], problem.robot_index[r]]
                   for r in alive)}

    def can_finish(node: dict[str, Any]) -> bool:
        """Whether the survivors can complete what is left of this subtree."""
        if "action" in node:
            return node["action"] in kept or node["action"] in able
        kids = node["children"]
        q = node["q"].upper()
        oks = [can_finish(c) for c in kids]
        if q in ("AND", "SEQ"):
            return all(oks)
        return any(oks)

    def touched(node: dict[str, Any]) -> bool:
        if "action" in node:
            return node["action"] in kept
        return any(touched(c) for c in node["children"])

    def leaves(node: dict[str, Any]) -> list[str]:
        if "action" in node:
            return [node["action"]]
        return [a for c in node["children"] for a in leaves(c)]

    def prune(node: dict[str, Any]) -> dict[str, Any] | None:
        """What is left to do of a subtree; None when it is complete already."""
        if "action" in node:
            return None if node["action"] in kept else node
        q = node["q"].upper()
        kids = node["children"]
        if q in ("AND", "SEQ"):
            rest = [r for r in (prune(c) for c in kids) if r is not None]
            return None if not rest else {**node, "children": rest}
        # a choice: touched branches are committed unless the survivors cannot finish them
        committed = [c for c in kids if touched(c)]
        for c in committed:
            if not can_finish(c):
                sp.abandoned.extend(a for a in leaves(c) if a in kept)
        committed = [c for c in committed if can_finish(c)]
        if committed:
            rest = [r for r in (prune(c) for c in committed) if r is not None]
            if not rest:
                return None
            return {"id": node["id"], "q": "AND", "children": rest}
        return {**node, "children": [c for c in kids if not touched(c)] or kids}

    tree = prune(data["tree"])
    # abandoned actions are not counted: drop them from what is kept
    if sp.abandoned:
        gone = set(sp.abandoned)
        for rid in sp.kept:
            sp.kept[rid] = [e for e in sp.kept[rid] if e["action"] not in gone]
        sp.kept_actions -= gone
        kept = sp.kept_actions
        tree = prune(data["tree"])
    remaining = set(leaves(tree)) if tree is not None else set()

    finish = {e["action"]: e["finish_s"] for es in sp.kept.values() for e in es}
    # robots: where and when each live robot is free
    robots = []
    for r in data["robots"]:
        if r["id"] not in alive:
            continue
        r = dict(r)
        entries = sp.kept.get(r["id"], [])
        if entries:
            last = entries[-1]
            a = mf.actions[_pos(mf, last["action"])]
            r["start"] = a.to if a.to is not None else a.at
            if isinstance(r["start"], tuple):
                r["start"] = list(r["start"])
            r["available_s"] = max(at_s, float(last["finish_s"]))
        else:
            r["available_s"] = max(at_s, float(r.get("available_s", 0.0)))
        robots.append(r)
    # actions: remaining ones, not before their kept predecessors finish
    preds: dict[str, list[str]] = {}
    for a_idx in range(problem.n_actions):
        for b_idx in problem.succs(a_idx):
            preds.setdefault(problem.action_ids[int(b_idx)], []).append(problem.action_ids[a_idx])
    actions = []
    for entry in data["actions"]:
        if entry["id"] not in remaining:
            continue
        act = dict(entry)
        release = [finish[p] for p in preds.get(act["id"], []) if p in finish]
        act["earliest_s"] = max([at_s, float(act.get("earliest_s", 0.0)), *release])
        actions.append(act)
    prec = [[problem.action_ids[a_idx], problem.action_ids[int(b_idx)]]
            for a_idx in range(problem.n_actions) for b_idx in problem.succs(a_idx)
            if problem.action_ids[a_idx] in remaining
            and problem.action_ids[int(b_idx)] in remaining]
    # locations: what kept claims still hold
    locations = copy.deepcopy(data["locations"])
    held: dict[str, int] = {}
    for aid in kept:
        model = mf.actions[_pos(mf, aid)]
        for loc, n in model.claim.items():
            held[loc] = held.get(loc, 0) + n
        for loc, n in model.release.items():
            held[loc] = held.get(loc, 0) - n
    for loc, n in held.items():
        if n > 0 and isinstance(locations.get(loc), dict):
            locations[loc]["occupied"] = int(locations[loc].get("occupied", 0)) + n
    out = {**data, "robots": robots, "actions": actions, "precedence": prec,
           "locations": locations, "tree": tree}
    return out, sp


def merge(problem: Problem, sp: Split, new_plan: dict[str, Any] | None,
          revision: int) -> dict[str, Any]:
    """One plan: the kept entries, then each live robot's new entries."""
    schedules: dict[str, list[dict[str, Any]]] = {}
    for rid in problem.robot_ids:
        schedules[rid] = list(sp.kept.get(rid, []))
        if new_plan is not None:
            schedules[rid] += new_plan["schedules"].get(rid, [])
    entries = [e for es in schedules.values() for e in es]
    makespan = max((e["finish_s"] for e in entries), default=0.0)
    if new_plan is not None:
        makespan = max(makespan, float(new_plan["makespan_s"]))
    cost = sum(e["cost_kj"] for es in sp.kept.values() for e in es)
    if new_plan is not None:
        cost += float(new_plan["cost_kj"])
    base = dict(new_plan) if new_plan is not None else {}
    # the remaining mission's reports do not know the kept part
    for key in ("resources", "branches", "stage1"):
        base.pop(key, None)
    base.update({
        "mission": problem.name,
        "makespan_s": makespan,
        "cost_kj": cost,
        "actions": sorted(e["action"] for e in entries),
        "schedules": schedules,
        "revision": revision,
        "replan": {"at_s": sp.at_s, "alive": sp.alive, "kept": sorted(sp.kept_actions),
                   "lost": sp.lost, "abandoned": sp.abandoned},
    })
    base["pareto_front"] = [{"makespan_s": makespan, "cost_kj": cost}]
    return retotal(problem, base) if sp.abandoned else base


def retotal(problem: Problem, plan: dict[str, Any]) -> dict[str, Any]:
    """Make a merged plan true to itself where abandoned entries were dropped: the next
    entry's travel is from the place before (never longer than the way through the dropped
    one, so it still fits), and makespan and cost follow."""
    makespan = 0.0
    total = 0.0
    for rid, entries in plan.get("schedules", {}).items():
        if rid not in problem.robot_index:
            continue
        r = problem.robot_index[rid]
        place = int(problem.start[r])
        last = 0.0
        for e in entries:
            a = problem.action_index.get(e.get("action"))
            if a is None:
                continue
            tr = problem.travel_time(r, place, int(problem.at[a]))
            if math.isfinite(tr) and abs(tr - float(e.get("travel_s", tr))) > 1e-7:
                e["travel_s"] = round(tr, 9)
                e["cost_kj"] = round(float(problem.cost[a, r]) + tr * float(problem.power[r])
                                     / 1000.0, 9)
            total += float(e.get("cost_kj", 0.0))
            last = max(last, float(e["finish_s"]))
            place = int(problem.to[a])
        if problem.end[r] >= 0:
            tr = problem.travel_time(r, place, int(problem.end[r]))
            if math.isfinite(tr):
                last += tr
                total += tr * float(problem.power[r]) / 1000.0
        makespan = max(makespan, last)
    plan["makespan_s"] = makespan
    plan["cost_kj"] = total
    plan["pareto_front"] = [{"makespan_s": makespan, "cost_kj": total}]
    return plan


def _pos(mf: Any, aid: str) -> int:
    for i, a in enumerate(mf.actions):
        if a.id == aid:
            return i
    raise KeyError(aid)
