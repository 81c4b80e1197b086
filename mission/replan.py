"""Replanning after consensus: plan what is left at time ``t`` with the robots still alive.

What has finished by ``t`` is kept; so is what a live robot has started (it runs to its
planned finish). An action a dead robot had started is lost and planned again. The rest of
the mission becomes a smaller mission of its own (:func:`remaining_mission`):

- every live robot starts where its last kept action left it, free at ``t`` or when its
  running action ends (``available_s``);
- a remaining action whose kept predecessor finishes after ``t`` may not start before that
  finish (``earliest_s``); pairs among remaining actions stay;
- an action not kept that must finish before a kept one (a batch's member not yet in the
  workspace while the batch has run) can no longer be done legally: it makes its branch
  impossible, and the tree's choice goes to another branch; a task left with no way
  (a child of an AND that cannot be finished) is left out and reported in
  ``Split.impossible`` with why (the kept successors named); the rest is planned;
- a location holds, at the start, the units that kept claims took and kept releases have
  not given back (``occupied``); a kept release still running (or frozen) counts as given
  back, so nothing left claims units there before it ends (``earliest_s``);
- the tree keeps every choice still open: a task none of whose actions is kept is planned
  afresh (a plant not yet started may switch branch); a branch of an XOR/OR that has kept
  actions must be completed, unless the live robots cannot complete it: then it is
  abandoned (its kept actions are reported, not counted) and the choice is open again;
- what is done stays done, counted or not (``Split.history``: an abandoned branch's done
  actions, and those an earlier revision dropped): it is never done again, and what had to
  finish before it can no longer be done legally.

:func:`merge` puts the kept entries and the new plan together into one plan of the contract.
Everything here works on :class:`~mission.plan.Plan` objects. (Transition: a plan given as a
JSON dict, as ``agents/broker.py`` still does, gets its merged plan back as a dict too.)
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, overload

from .errors import Issue, MissionError
from .plan import FrontPoint, Plan, ReplanRecord, ScheduledAction
from .problem import Problem

_EPS = 1e-9


@dataclass
class Split:
    """The state of a plan at time ``at_s``."""

    at_s: float
    alive: list[str]
    #: robot id -> entries kept (finished, or started by a live robot)
    kept: dict[str, list[ScheduledAction]] = field(default_factory=dict)
    #: action ids of those entries
    kept_actions: set[str] = field(default_factory=set)
    #: actions a dead robot had started but not finished (to be done again)
    lost: list[str] = field(default_factory=list)
    #: kept actions in branches the survivors cannot complete (done, but no longer counted)
    abandoned: list[str] = field(default_factory=list)
    #: tasks nobody can do legally any more: {"task", "why", "kept_successors",
    #: "no_robot"}: the kept actions that must come after, the actions no robot alive can
    #: do (a robot that comes back may: the next revision plans the task again)
    impossible: list[dict[str, Any]] = field(default_factory=list)
    #: kept action -> "done", "running" or "committed" (frozen, not started)
    status: dict[str, str] = field(default_factory=dict)
    #: actions done but not counted: in a branch given up, by this split or an earlier
    #: revision (``Execution.history``). They happened: they are never done again, and an
    #: action that had to finish before one of them can no longer be done legally
    history: set[str] = field(default_factory=set)
    #: the plan split (its mission id, seed, criteria... carry over when nothing is left)
    plan: Plan | None = None
    #: transition: the plan came as a JSON dict, and merge answers with one
    as_json: bool = False


def split_plan(problem: Problem, plan: Plan | Mapping[str, Any], at_s: float,
               alive: list[str], frozen: set[str] | frozenset[str] = frozenset(),
               history: set[str] | frozenset[str] = frozenset()) -> Split:
    """``frozen``: actions of live robots kept though not started yet (a repair's frozen
    horizon, ``mission.horizon``), at their times in ``plan``; ``history``: actions done
    that ``plan`` no longer has (see :attr:`Split.history`)."""
    unknown = [r for r in alive if r not in problem.robot_index]
    if unknown:
        raise MissionError([Issue("--alive", f"unknown robot {r!r}") for r in unknown])
    typed = Plan.from_json(plan)
    sp = Split(at_s, list(alive), plan=typed, as_json=not isinstance(plan, Plan))
    for rid, entries in typed.schedules.items():
        keep = []
        for e in entries:
            started = e.start_s <= at_s + _EPS
            finished = e.finish_s <= at_s + _EPS
            if finished or ((started or e.action in frozen) and rid in alive):
                keep.append(e.model_copy())
                sp.status[e.action] = "done" if finished else \
                    "running" if started else "committed"
            elif started:
                sp.lost.append(e.action)
        sp.kept[rid] = keep
        sp.kept_actions.update(e.action for e in keep)
    planned = {e.action for _, e in typed.entries()}
    sp.history = {a for a in history if a in problem.action_index and a not in planned}
    return sp


def remaining_mission(problem: Problem, plan: Plan | Mapping[str, Any], at_s: float,
                      alive: list[str], frozen: set[str] | frozenset[str] = frozenset(),
                      history: set[str] | frozenset[str] = frozenset()
                      ) -> tuple[dict[str, Any], Split]:
    """The mission left at ``at_s`` for the robots ``alive`` (a mission dict, ``tree`` None
    when nothing is left), and the split it came from (``frozen``, ``history``: see
    :func:`split_plan`)."""
    sp = split_plan(problem, plan, at_s, alive, frozen, history)
    data = problem.mission.model_dump(mode="json", exclude_none=True)
    tree = _tree_left(problem, sp, data["tree"])
    remaining = set(_leaves(tree)) if tree is not None else set()
    out = {**data,
           "robots": _robots_left(problem, sp, data["robots"]),
           "actions": _actions_left(problem, sp, data["actions"], remaining),
           "precedence": _precedence_left(problem, remaining),
           "locations": _locations_left(problem, sp, data["locations"]),
           "tree": tree}
    return out, sp


# --------------------------------------------------------------------------- the tree


def _leaves(node: dict[str, Any] | None) -> list[str]:
    if node is None:
        return []
    if "action" in node:
        return [node["action"]]
    return [a for c in node["children"] for a in _leaves(c)]


class _Pruner:
    """What is left of the task tree, given the actions kept and those the survivors can do
    (``able``: a robot alive can do it and no kept action must come after it, ``blocked``)."""

    def __init__(self, kept: set[str], able: set[str], blocked: dict[str, list[str]],
                 status: dict[str, str], history: set[str] | None = None) -> None:
        self.kept = kept
        self.history = history or set()
        self.able = able
        self.blocked = blocked
        self.status = status
        self.abandoned: list[str] = []
        self.impossible: list[dict[str, Any]] = []

    def can_finish(self, node: dict[str, Any]) -> bool:
        """Whether the survivors can complete what is left of this subtree."""
        if "action" in node:
            return node["action"] in self.kept or node["action"] in self.able
        oks = [self.can_finish(c) for c in node["children"]]
        return all(oks) if node["q"].upper() in ("AND", "SEQ") else any(oks)

    def touched(self, node: dict[str, Any]) -> bool:
        if "action" in node:
            return node["action"] in self.kept
        return any(self.touched(c) for c in node["children"])

    def why_not(self, node: dict[str, Any]) -> str:
        """Why the survivors cannot complete this subtree (it cannot be)."""
        if "action" in node:
            a = node["action"]
            after = self.blocked.get(a)
            if after:
                return f"{a} must finish before {_few(after, self.status)}"
            if a in self.history:
                return f"{a} was done in a branch given up (it is not done twice)"
            return f"no robot alive can do {a}"
        bad = [c for c in node["children"] if not self.can_finish(c)]
        if node["q"].upper() in ("AND", "SEQ"):
            return self.why_not(bad[0])
        return "; ".join(f"{_name(c)}: {self.why_not(c)}" for c in bad)

    def root(self, tree: dict[str, Any]) -> dict[str, Any] | None:
        if "action" in tree or tree["q"].upper() not in ("AND", "SEQ"):
            if not self.can_finish(tree):
                self._impossible(tree)
                return None
        return self.prune(tree)

    def _impossible(self, node: dict[str, Any]) -> None:
        leaves = _leaves(node)
        self.impossible.append({
            "task": _name(node), "why": self.why_not(node),
            "kept_successors": sorted({k for a in leaves for k in self.blocked.get(a, [])}),
            "no_robot": sorted(a for a in leaves if a not in self.kept and a not in self.able
                               and a not in self.blocked and a not in self.history)})

    def prune(self, node: dict[str, Any]) -> dict[str, Any] | None:
        """What is left to do of a subtree (it can be finished); None when it is complete
        already. A child of an AND it cannot finish is impossible: left out, and said why."""
        if "action" in node:
            return None if node["action"] in self.kept else node
        kids = node["children"]
        if node["q"].upper() in ("AND", "SEQ"):
            rest = []
            for c in kids:
                if not self.can_finish(c):
                    self._impossible(c)
                    continue
                r = self.prune(c)
                if r is not None:
                    rest.append(r)
            return None if not rest else {**node, "children": rest}
        # a choice: touched branches are committed unless the survivors cannot finish them
        committed = [c for c in kids if self.touched(c)]
        for c in committed:
            if not self.can_finish(c):
                self.abandoned.extend(a for a in _leaves(c) if a in self.kept)
        committed = [c for c in committed if self.can_finish(c)]
        if committed:
            rest = [r for r in (self.prune(c) for c in committed) if r is not None]
            if not rest:
                return None
            return {"id": node["id"], "q": "AND", "children": rest}
        # the choice open again: the branches the survivors can still finish
        open_ = [self.prune(c) for c in kids if not self.touched(c) and self.can_finish(c)]
        return {**node, "children": [c for c in open_ if c is not None]}


def _name(node: dict[str, Any]) -> str:
    return str(node["action"]) if "action" in node else str(node["id"])


def _few(actions: list[str], status: dict[str, str], limit: int = 3) -> str:
    """``a (done), b (running)``, at most ``limit`` named."""
    named = ", ".join(f"{a} ({status.get(a, 'kept')})" for a in actions[:limit])
    return named + (f" and {len(actions) - limit} more" if len(actions) > limit else "")


def _blocked(problem: Problem, kept: set[str]) -> dict[str, list[str]]:
    """Action not kept -> its kept successors: it can no longer be done legally (it would
    finish after an action that has started or is committed to)."""
    ids = problem.action_ids
    out: dict[str, list[str]] = {}
    for a in range(problem.n_actions):
        if ids[a] in kept:
            continue
        after = sorted(ids[int(b)] for b in problem.succs(a) if ids[int(b)] in kept)
        if after:
            out[ids[a]] = after
    return out


def _tree_left(problem: Problem, sp: Split, tree: dict[str, Any]) -> dict[str, Any] | None:
    """The tree still to do; abandoned actions are dropped from what ``sp`` keeps, tasks
    that can no longer be done go to ``sp.impossible``."""
    capable = {a.id for a in problem.mission.actions
               if any(problem.capable[problem.action_index[a.id], problem.robot_index[r]]
                      for r in sp.alive)}
    while True:
        # what is done stays done, counted or not: what had to come before it cannot be
        # done any more (a batch that has run with an abandoned plant in it)
        blocked = _blocked(problem, sp.kept_actions | sp.history)
        status = {**{h: "done, not counted" for h in sp.history}, **sp.status}
        pruner = _Pruner(sp.kept_actions, capable - set(blocked) - sp.history, blocked,
                         status, sp.history)
        left = pruner.root(tree)
        if not pruner.abandoned:
            break
        # abandoned actions are not counted: drop them from what is kept, and prune again
        # (what waited on them may be done again); those done join the history
        gone = set(pruner.abandoned)
        sp.history |= {a for a in gone if sp.status.get(a) == "done"}
        sp.abandoned.extend(pruner.abandoned)
        for rid in sp.kept:
            sp.kept[rid] = [e for e in sp.kept[rid] if e.action not in gone]
        sp.kept_actions -= gone
    sp.impossible = pruner.impossible
    return left


# --------------------------------------------------------------------------- the rest


def _robots_left(problem: Problem, sp: Split, robots: list[dict[str, Any]]
                 ) -> list[dict[str, Any]]:
    """The live robots, each where and when it is free."""
    mf = problem.mission
    out = []
    for r in robots:
        if r["id"] not in sp.alive:
            continue
        r = dict(r)
        before = float(r.get("available_s", 0.0))
        entries = sp.kept.get(r["id"], [])
        if entries:
            last = entries[-1]
            a = mf.actions[problem.action_index[last.action]]
            start = a.to if a.to is not None else a.at
            r["start"] = list(start) if isinstance(start, tuple) else start
            r["available_s"] = max(sp.at_s, float(last.finish_s))
        else:
            r["available_s"] = max(sp.at_s, float(r.get("available_s", 0.0)))
        if r.get("max_busy_s") is not None:  # the working time already spent is gone
            spent = r["available_s"] - before
            r["max_busy_s"] = max(0.0, float(r["max_busy_s"]) - spent)
        out.append(r)
    return out


def _actions_left(problem: Problem, sp: Split, actions: list[dict[str, Any]],
                  remaining: set[str]) -> list[dict[str, Any]]:
    """The remaining actions, none before its kept predecessors finish."""
    finish = {e.action: e.finish_s for es in sp.kept.values() for e in es}
    preds: dict[str, list[str]] = {}
    for a_idx in range(problem.n_actions):
        for b_idx in problem.succs(a_idx):
            preds.setdefault(problem.action_ids[int(b_idx)], []).append(problem.action_ids[a_idx])
    given = _given_back(problem, sp)
    out = []
    for entry in actions:
        if entry["id"] not in remaining:
            continue
        act = dict(entry)
        release = [finish[p] for p in preds.get(act["id"], []) if p in finish]
        a = problem.action_index[act["id"]]
        room = [given[int(problem.claim_res[k])] for k in
                range(int(problem.claim_ptr[a]), int(problem.claim_ptr[a + 1]))
                if int(problem.claim_res[k]) in given]
        act["earliest_s"] = max([sp.at_s, float(act.get("earliest_s", 0.0)), *release, *room])
        out.append(act)
    return out


def _given_back(problem: Problem, sp: Split) -> dict[int, float]:
    """Place (resource index) -> when the last kept action that releases units there and
    has not finished by ``sp.at_s`` gives them back. The remaining mission counts a kept
    release as given back from the start (``_locations_left``), so nothing left may claim
    that place before then."""
    out: dict[int, float] = {}
    for es in sp.kept.values():
        for e in es:
            a = problem.action_index.get(e.action)
            if a is None or e.finish_s <= sp.at_s + _EPS:
                continue
            for k in range(int(problem.release_ptr[a]), int(problem.release_ptr[a + 1])):
                if int(problem.release_amt[k]) > 0:
                    res = int(problem.release_res[k])
                    out[res] = max(out.get(res, 0.0), float(e.finish_s))
    return out


def _precedence_left(problem: Problem, remaining: set[str]) -> list[list[str]]:
    ids = problem.action_ids
    return [[ids[a], ids[int(b)]] for a in range(problem.n_actions) for b in problem.succs(a)
            if ids[a] in remaining and ids[int(b)] in remaining]


def _locations_left(problem: Problem, sp: Split, locations: dict[str, Any]) -> dict[str, Any]:
    """The locations, each holding what kept claims took and kept releases did not return."""
    mf = problem.mission
    out = copy.deepcopy(locations)
    held: dict[str, int] = {}
    for aid in sp.kept_actions:
        model = mf.actions[problem.action_index[aid]]
        for loc, n in model.claim.items():
            held[loc] = held.get(loc, 0) + n
        for loc, n in model.release.items():
            held[loc] = held.get(loc, 0) - n
    for loc, n in held.items():
        if n > 0 and isinstance(out.get(loc), dict):
            out[loc]["occupied"] = int(out[loc].get("occupied", 0)) + n
    return out


# --------------------------------------------------------------------------- merging


@overload
def merge(problem: Problem, sp: Split, new_plan: Plan | None,  # type: ignore[overload-overlap]
          revision: int) -> Plan: ...
@overload
def merge(problem: Problem, sp: Split, new_plan: Mapping[str, Any] | None,
          revision: int) -> dict[str, Any]: ...
def merge(problem: Problem, sp: Split, new_plan: Plan | Mapping[str, Any] | None,
          revision: int) -> Plan | dict[str, Any]:
    """One plan: the kept entries, then each live robot's new entries. Without a new plan
    (nothing was left), the mission id, seed, criteria... are the split plan's."""
    new = None if new_plan is None else Plan.from_json(new_plan)
    schedules: dict[str, list[ScheduledAction]] = {}
    for rid in problem.robot_ids:
        schedules[rid] = list(sp.kept.get(rid, []))
        if new is not None:
            schedules[rid] += new.schedules.get(rid, [])
    entries = [e for es in schedules.values() for e in es]
    makespan = max((e.finish_s for e in entries), default=0.0)
    cost = sum(e.cost_kj for es in sp.kept.values() for e in es)
    if new is not None:
        makespan = max(makespan, float(new.makespan_s))
        cost += float(new.cost_kj)
    base = new if new is not None else sp.plan
    # the remaining mission's reports do not know the kept part
    out = (base or Plan(mission=problem.name, makespan_s=0.0, cost_kj=0.0, schedules={})
           ).model_copy(update={"branches": None, "resources": None, "stage1": None})
    out.mission = problem.name
    out.makespan_s, out.cost_kj = makespan, cost
    out.actions = sorted(e.action for e in entries)
    out.schedules = schedules
    out.revision = revision
    out.replan = ReplanRecord(at_s=sp.at_s, alive=sp.alive, kept=sorted(sp.kept_actions),
                              lost=sp.lost, abandoned=sp.abandoned, impossible=sp.impossible)
    out.pareto_front = [FrontPoint(makespan_s=makespan, cost_kj=cost)]
    if sp.abandoned:
        out = retotal(problem, out)
    return out.to_json() if sp.as_json else out


@overload
def retotal(problem: Problem, plan: Plan) -> Plan: ...
@overload
def retotal(problem: Problem, plan: dict[str, Any]) -> dict[str, Any]: ...
def retotal(problem: Problem, plan: Plan | dict[str, Any]) -> Plan | dict[str, Any]:
    """Make a merged plan true to itself where abandoned entries were dropped: the next
    entry's travel is from the place before (never longer than the way through the dropped
    one, so it still fits), and makespan and cost follow. (A dict comes back as a dict.)"""
    if not isinstance(plan, Plan):
        out = retotal(problem, Plan.from_json(plan))
        plan.clear()
        plan.update(out.to_json())
        return plan
    makespan = 0.0
    total = 0.0
    for rid, entries in plan.schedules.items():
        if rid not in problem.robot_index:
            continue
        last, total = _retotal_robot(problem, problem.robot_index[rid], entries, total)
        makespan = max(makespan, last)
    plan.makespan_s = makespan
    plan.cost_kj = total
    plan.pareto_front = [FrontPoint(makespan_s=makespan, cost_kj=total)]
    return plan


def _retotal_robot(problem: Problem, r: int, entries: list[ScheduledAction], total: float
                   ) -> tuple[float, float]:
    """Travel and cost of one robot's entries made true (in place); its finish, and
    ``total`` with its cost added (in the order the sum always had)."""
    place = int(problem.start[r])
    last = 0.0
    for e in entries:
        a = problem.action_index.get(e.action)
        if a is None:
            continue
        tr = problem.travel_time(r, place, int(problem.at[a]))
        if math.isfinite(tr) and abs(tr - float(e.travel_s)) > 1e-7:
            e.travel_s = round(tr, 9)
            e.cost_kj = round(float(problem.cost[a, r]) + tr * float(problem.power[r])
                              / 1000.0, 9)
        total += float(e.cost_kj)
        last = max(last, float(e.finish_s))
        place = int(problem.to[a])
    if problem.end[r] >= 0:
        tr = problem.travel_time(r, place, int(problem.end[r]))
        if math.isfinite(tr):
            last += tr
            total += tr * float(problem.power[r]) / 1000.0
    return last, total
