"""``solve_cpsat``: hint, build, solve, and the best plan with CP-SAT's bound as a Result."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from mission.problem import Problem
from mission.result import Result, SolveStatus
from mission.schedule import Evaluator, Schedule

from .backend import LARGE_ARCS, cp, require
from .build import build_model
from .model import CpsatModel

log = logging.getLogger(__name__)


class Progress(cp.CpSolverSolutionCallback if cp is not None else object):  # type: ignore[misc]
    """Decodes every solution into the true plan; keeps the best and the quality trace."""

    def __init__(self, cm: CpsatModel, ev: Evaluator, t0: float) -> None:
        super().__init__()
        self.cm = cm
        self.ev = ev
        self.t0 = t0
        self.history: list[tuple[float, float, float]] = []
        self.best: tuple[float, Schedule, str] | None = None
        self.solutions = 0
        self.lock = threading.Lock()

    def offer(self, values: np.ndarray, t: float, count: bool = True) -> None:
        with self.lock:
            self.solutions += int(count)
            cand = decode(self.cm, self.ev, values)
            if cand is None:
                return
            score, sched, how = cand
            if self.best is None or score < self.best[0] - 1e-12:
                self.best = (score, sched, how)
                self.history.append((t, sched.makespan, sched.cost))

    def on_solution_callback(self) -> None:
        self.offer(np.asarray(self.response_proto.solution, np.int64),
                   time.perf_counter() - self.t0)


def decode(cm: CpsatModel, ev: Evaluator, values: np.ndarray) -> tuple[float, Schedule, str] | None:
    """The better of the builder's plan for the solution's order and the solver's own times."""
    routes = cm.routes_from(values)
    built = ev.schedule(routes)
    own = cm.times_schedule(values, routes)
    options = [(cm.objective_of(own.makespan, own.cost), 1, own, "solver_times")]
    if built.feasible:
        options.append((cm.objective_of(built.makespan, built.cost), 0, built, "builder"))
    score, _, sched, how = min(options, key=lambda o: (o[0], o[1]))
    return score, sched, how


def solve_cpsat(
    problem: Problem,
    time_limit: float = 30.0,
    seed: int = 1,
    workers: int = 2,
    hint_routes: Sequence[Sequence[int]] | None = None,
    log_progress: bool = False,
    time_unit_s: float = 0.01,
    max_arcs: int = 300_000,
    use_hint: bool = True,
    parameters: dict[str, Any] | None = None,
    fallback_to_hint: bool = True,
    **model_options: Any,
) -> Result:
    """Solve ``problem`` with CP-SAT in ``time_limit`` seconds of wall time (the greedy hint
    and the model building included); see the package doc for the model.

    ``hint_routes`` (one action list per robot) replaces the greedy hint; ``use_hint=False``
    gives none. ``parameters`` sets further CP-SAT parameters by name
    (``{"linearization_level": 2}``); ``model_options`` go to :func:`build_model`. When CP-SAT
    finds no solution in time (a large mission, a loaded machine), the hint's own plan is
    returned with ``stats["decode"] == "hint"``, unless ``fallback_to_hint=False``.

    ``status`` is "optimal" when CP-SAT proved it on an unpruned model, "feasible" when there
    is a plan, "infeasible" when CP-SAT proved there is none, else "unknown" (schedule None).
    ``stats`` holds ``wall_s``, ``cpsat_status``, ``branches``,
    ``conflicts``, the bound (``bound_makespan_s`` for makespan-only criteria, else
    ``bound_objective`` in the scalarised units of ``objective``, plus ``bound_cost_kj`` for
    cost-only criteria) and ``gap`` = (objective - bound) / objective.
    """
    require()
    assert cp is not None
    t0 = time.perf_counter()
    ev = Evaluator(problem)
    hint_routes, hint_sched, hint_src = _hint(problem, ev, hint_routes, use_hint)
    cm = build_model(problem, hint_routes if use_hint else None, time_unit_s=time_unit_s,
                     max_arcs=max_arcs, **model_options)
    build_s = time.perf_counter() - t0
    solver = _solver(cm, max(0.05, float(time_limit) - build_s), workers, seed, parameters,
                     log_progress)
    cb = Progress(cm, ev, t0)
    status = solver.solve(cm.model, cb)
    wall = time.perf_counter() - t0
    stats = _stats(cm, solver, status, cb, wall, build_s, hint_src, hint_sched)
    if status not in (cp.OPTIMAL, cp.FEASIBLE):
        stats["evaluations"] = ev.evaluations
        return _without_solution(problem, cm, status, stats, seed, cb, wall, hint_sched,
                                 fallback_to_hint)
    cb.offer(np.asarray(solver.response_proto.solution, np.int64), wall, count=False)
    assert cb.best is not None
    best, sched, how = cb.best
    stats["decode"] = how
    stats["evaluations"] = ev.evaluations
    stats["objective"] = float(best)
    _bound(cm, solver, best, stats)
    if not cb.history or cb.history[-1][1:] != (sched.makespan, sched.cost):
        cb.history.append((wall, sched.makespan, sched.cost))
    res_status = (SolveStatus.OPTIMAL if status == cp.OPTIMAL and not cm.pruned
                  else SolveStatus.FEASIBLE)
    return Result(problem, "cpsat", res_status, sched, None, [(sched.makespan, sched.cost)],
                  stats, seed, cb.history)


def _hint(
    problem: Problem, ev: Evaluator, hint_routes: Sequence[Sequence[int]] | None, use_hint: bool
) -> tuple[Sequence[Sequence[int]] | None, Schedule | None, str | None]:
    """(routes, their plan, "greedy"/"given") of the hint; a hint that is no valid plan is
    dropped with a warning."""
    hint_src = None
    if use_hint and hint_routes is None:
        from agents.search.greedy import solve_greedy

        g = solve_greedy(problem)
        if g.schedule is not None:
            hint_routes, hint_src = g.schedule.routes, "greedy"
    elif use_hint:
        hint_src = "given"
    hint_sched: Schedule | None = None
    if use_hint and hint_routes is not None:
        hint_sched = ev.schedule(hint_routes)
        if not hint_sched.feasible:
            log.warning("cpsat: the hint is not a valid plan (%s); ignored", hint_sched.reason)
            hint_routes, hint_sched, hint_src = None, None, None
    return hint_routes, hint_sched, hint_src


def _solver(cm: CpsatModel, seconds: float, workers: int, seed: int,
            parameters: dict[str, Any] | None, log_progress: bool) -> Any:
    assert cp is not None
    solver = cp.CpSolver()
    prm = solver.parameters
    prm.max_time_in_seconds = seconds
    prm.num_workers = max(1, int(workers))
    prm.random_seed = int(seed)
    if cm.n_arcs > LARGE_ARCS:
        # a large model: CP-SAT's full presolve alone takes most of a run (a generated
        # greenhouse of 50 plants: 24 s; 200 plants and 12 robots: 45 s, on 2 busy cores), so
        # it presolves once, without probing or symmetries (50 plants: first plan at 4 s)
        prm.max_presolve_iterations = 1
        prm.cp_model_probing_level = 0
        prm.symmetry_level = 0
    for key, value in (parameters or {}).items():
        setattr(prm, key, value)
    if log_progress:
        prm.log_search_progress = True
        prm.log_to_stdout = False
        solver.log_callback = lambda line: log.info("cpsat: %s", line)
    return solver


def _stats(cm: CpsatModel, solver: Any, status: Any, cb: Progress, wall: float, build_s: float,
           hint_src: str | None, hint_sched: Schedule | None) -> dict[str, Any]:
    stats: dict[str, Any] = {
        "agents": 1,
        "wall_s": round(wall, 3),
        "build_s": round(build_s, 3),
        "cpsat_status": solver.status_name(status),
        "branches": int(solver.num_branches),
        "conflicts": int(solver.num_conflicts),
        "solutions": cb.solutions,
        "workers": int(solver.parameters.num_workers),
        "objective_mode": cm.mode,
        "time_unit_s": cm.unit,
        "variables": len(cm.model.proto.variables),
        "constraints": len(cm.model.proto.constraints),
        "arcs": cm.n_arcs,
        "pruned": cm.pruned,
        "capacities": dict(cm.capacity_kind),
        "hint": hint_src,
    }
    if hint_sched is not None:
        stats["hint_makespan_s"] = float(hint_sched.makespan)
        stats["hint_cost_kj"] = float(hint_sched.cost)
    return stats


def _without_solution(problem: Problem, cm: CpsatModel, status: Any, stats: dict[str, Any],
                      seed: int, cb: Progress, wall: float, hint_sched: Schedule | None,
                      fallback_to_hint: bool) -> Result:
    """No solution of CP-SAT's own: the hint's plan if there is one, else none."""
    assert cp is not None
    if status == cp.INFEASIBLE and hint_sched is not None:
        log.error("cpsat: the model rejects a valid plan (a bug in the model)")
    if hint_sched is None or not fallback_to_hint:
        res_status = (SolveStatus.INFEASIBLE if status == cp.INFEASIBLE and not cm.pruned
                      else SolveStatus.UNKNOWN)
        return Result(problem, "cpsat", res_status, None, stats=stats, seed=seed,
                      history=cb.history)
    # no solution of its own in time: hand back the plan it started from
    stats["decode"] = "hint"
    stats["objective"] = float(cm.objective_of(hint_sched.makespan, hint_sched.cost))
    cb.history.append((wall, hint_sched.makespan, hint_sched.cost))
    return Result(problem, "cpsat", SolveStatus.FEASIBLE, hint_sched, None,
                  [(hint_sched.makespan, hint_sched.cost)], stats, seed, cb.history)


def _bound(cm: CpsatModel, solver: Any, best: float, stats: dict[str, Any]) -> None:
    """The model's objective and, on an unpruned model, the bound lowered by the rounding
    slack (a valid bound of the true problem) and the gap."""
    raw_bound = float(solver.best_objective_bound)
    raw_obj = float(solver.objective_value)
    if cm.mode == "makespan":
        stats["model_makespan_s"] = raw_obj * cm.unit
        stats["bound_slack_s"] = float(cm.bound_slack_units * cm.unit)
    else:
        stats["model_objective"] = float((raw_obj + cm.obj_offset) / cm.obj_scale)
        stats["bound_slack"] = float(cm.bound_slack_units / cm.obj_scale)
    if cm.pruned:
        return
    if cm.mode == "makespan":
        b = max(0.0, (raw_bound - cm.bound_slack_units) * cm.unit)
        stats["bound_makespan_s"] = float(b)
    else:
        b = max(0.0, (raw_bound + cm.obj_offset - cm.bound_slack_units) / cm.obj_scale)
        stats["bound_objective"] = float(b)
        if cm.mode == "cost":
            stats["bound_cost_kj"] = float(b)
    stats["gap"] = float((best - b) / best) if best > 0 else 0.0
