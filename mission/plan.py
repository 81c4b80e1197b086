"""Plans in the contract's JSON, and the expanded mission for `mrplan export`."""

from __future__ import annotations

from typing import Any

import numpy as np

from .decompose import Alternative
from .problem import Problem
from .schedule import Schedule


def mission_id(problem: Problem, override: str | None = None) -> str:
    """The contract's mission id: the name, with ``-N`` for a scenario's setup N."""
    if override:
        return override
    setup = problem.mission.setup
    return f"{problem.name}-{setup}" if setup is not None else problem.name


def criteria_dict(problem: Problem) -> dict[str, float]:
    q, m, c = problem.criteria
    out = {"makespan": m, "cost": c}
    if q:
        out["quality"] = q
    return out


def chosen_branches(problem: Problem, actions: list[int]) -> dict[str, list[str]]:
    """For every XOR/OR-like task, the children that the chosen actions go through."""
    chosen = set(actions)
    out: dict[str, list[str]] = {}
    for node in problem.nodes:
        if node.qaf is None or node.qaf.min_children(len(node.children)) == len(node.children):
            continue
        used = [problem.nodes[c].id for c in node.children
                if chosen.intersection(problem.nodes[c].actions)]
        out[node.id] = used
    return out


def plan_dict(
    problem: Problem,
    schedule: Schedule,
    *,
    seed: int | None = None,
    solver: str = "cbm",
    pareto_front: list[tuple[float, float]] | None = None,
    stats: dict[str, Any] | None = None,
    mission_id_override: str | None = None,
    alternative: Alternative | None = None,
) -> dict[str, Any]:
    if not schedule.feasible:
        raise ValueError(f"cannot write an infeasible schedule: {schedule.reason}")
    actions = [a for r in schedule.routes for a in r]
    schedules: dict[str, list[dict[str, Any]]] = {}
    for r, rid in enumerate(problem.robot_ids):
        schedules[rid] = [
            {
                "action": problem.action_ids[e.action],
                "start_s": round(e.start, 9),
                "finish_s": round(e.finish, 9),
                "travel_s": round(e.travel, 9),
                "cost_kj": round(e.cost, 9),
            }
            for e in schedule.entries(r)
        ]
    front = pareto_front if pareto_front is not None else [(schedule.makespan, schedule.cost)]
    plan: dict[str, Any] = {
        "mission": problem.name,
        "mission_id": mission_id(problem, mission_id_override),
        "setup": problem.mission.setup,
        "seed": seed,
        "solver": solver,
        "status": "ok",
        "criteria": criteria_dict(problem),
        "makespan_s": schedule.makespan,
        "cost_kj": schedule.cost,
        "actions": sorted(problem.action_ids[a] for a in actions),
        "schedules": schedules,
        "branches": chosen_branches(problem, actions),
        "pareto_front": [{"makespan_s": m, "cost_kj": c} for m, c in sorted(front)],
        "stats": dict(stats or {}),
    }
    if problem.has_resources or (problem.payload.size and np.isfinite(problem.payload).any()):
        plan["resources"] = {
            "peak_occupancy": {n: int(v) for n, v in zip(problem.res_names,
                                                          schedule.peak_occupancy.tolist())},
            "capacity": {n: int(c) for n, c in zip(problem.res_names, problem.res_cap.tolist())},
            "peak_load": {rid: float(v) for rid, v in zip(problem.robot_ids,
                                                          schedule.peak_load.tolist())},
            "payload": {rid: float(v) for rid, v in zip(problem.robot_ids,
                                                        problem.payload.tolist())
                        if np.isfinite(v)},
        }
    if alternative is not None:
        plan["stage1"] = alternative.describe(problem)
    return plan


def export_mission(problem: Problem) -> dict[str, Any]:
    """The mission expanded: `by` per robot id, every location named, action-level precedence."""
    mf = problem.mission
    names = problem.loc_names
    # the file's own names come first; inline [x, y] points after them get a fresh name
    n_named = len(mf.locations)
    taken = set(names[:n_named])
    out_names: list[str] = []
    for i, n in enumerate(names):
        if i >= n_named:
            n = f"loc{i}"
            while n in taken:
                n += "_"
            taken.add(n)
        out_names.append(n)

    def name(i: int) -> str:
        return out_names[i]

    actions = []
    for k, aid in enumerate(problem.action_ids):
        a = next(x for x in mf.actions if x.id == aid)
        by = {}
        for r, rid in enumerate(problem.robot_ids):
            if problem.capable[k, r]:
                by[rid] = {
                    "duration_s": float(problem.duration[k, r]),
                    "cost_kj": float(problem.cost[k, r]),
                }
                if problem.quality[k, r] != a.quality:
                    by[rid]["quality"] = float(problem.quality[k, r])
        entry: dict[str, Any] = {"id": aid, "at": name(int(problem.at[k]))}
        if problem.to[k] != problem.at[k]:
            entry["to"] = name(int(problem.to[k]))
        entry["quality"] = a.quality
        entry["by"] = by
        for field_name, ptr, res, amt in (
            ("claim", problem.claim_ptr, problem.claim_res, problem.claim_amt),
            ("release", problem.release_ptr, problem.release_res, problem.release_amt),
        ):
            items = {problem.res_names[int(res[e])]: int(amt[e]) for e in range(ptr[k], ptr[k + 1])}
            if items:
                entry[field_name] = items
        if problem.load.size and problem.load[k] != 0:
            entry["load"] = float(problem.load[k])
        if problem.earliest.size and problem.earliest[k] > 0:
            entry["earliest_s"] = float(problem.earliest[k])
        actions.append(entry)

    def tree(i: int) -> dict[str, Any]:
        node = problem.nodes[i]
        if node.is_leaf:
            return {"action": node.id}
        assert node.qaf is not None
        return {"id": node.id, "q": node.qaf.name, "children": [tree(c) for c in node.children]}

    robots = []
    for r, rob in enumerate(mf.robots):
        entry = {"id": rob.id, "type": rob.type, "start": name(int(problem.start[r])),
                 "speed_mps": rob.speed_mps, "power_w": rob.power_w}
        if problem.end[r] >= 0:
            entry["end"] = name(int(problem.end[r]))
        if rob.payload is not None:
            entry["payload"] = rob.payload
        if rob.available_s > 0:
            entry["available_s"] = rob.available_s
        robots.append(entry)
    prec = [
        [problem.action_ids[a], problem.action_ids[int(b)]]
        for a in range(problem.n_actions)
        for b in problem.succs(a)
    ]
    q, m, c = problem.criteria
    out: dict[str, Any] = {
        "name": mf.name,
        "robots": robots,
        "locations": {n: _place(n, x, y, problem) for n, (x, y) in
                      zip(out_names, problem.loc_xy.tolist())},
        "tree": tree(problem.root),
        "actions": actions,
        "criteria": {"makespan": m, "cost": c, "quality": q},
        "precedence": prec,
    }
    if mf.setup is not None:
        out["setup"] = mf.setup
    if problem.dist.size:
        out["travel"] = {"distances": {
            name(i): {name(j): float(problem.dist[i, j]) for j in range(len(names)) if i != j}
            for i in range(len(names))
        }, "symmetric": False}
    return out


def _place(name: str, x: float, y: float, problem: Problem) -> Any:
    if name in problem.res_names:
        i = problem.res_names.index(name)
        out: dict[str, Any] = {"xy": [float(x), float(y)], "capacity": int(problem.res_cap[i])}
        if problem.res_init.size and problem.res_init[i] > 0:
            out["occupied"] = int(problem.res_init[i])
        return out
    return [float(x), float(y)]
