"""Where the CBM spends its effort: ``python -m benchmarks.probe_coalition MISSION [options]``.

MISSION is a scenario name or ``gen:PLANTS:ROBOTS`` (the scaling bench's generated
greenhouse, ``generate_greenhouse(PLANTS, ceil(PLANTS / 4), team(ROBOTS), seed=1)``); with
``--cpu S`` the budget is S seconds of this process's CPU (``MaxCpuTime``) from the first
operator application instead of ``--iterations``, and the best is reported at CPU marks
with the share of the first plan's gap to the score bound closed (as ``bench_scale``).

Runs a coalition (the same loop as ``solve_cbm``) at a fixed budget of operator
applications and prints, per operator: applications, wins (a local search that improved
its current solution; a diversification whose cycle improved the agent's best), process
CPU seconds and schedule evaluations; and over the run: each agent's best, the
population's distinct objective values and its mean broken-pairs distance, the messages,
elites adopted and imitations. The operators are wrapped here, so the product's hot path
carries no timing. Written for docs/search.md ("Why the coalition fell behind").
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from agents.search.cbm import CBMAgent, CBMConfig
from agents.search.coalition import Coalition, coalition_round, greedy_seeds
from agents.search.operators import Routes, freeze
from agents.search.registry import Operator
from agents.search.stop import MaxCpuTime, MaxIterations
from mission.decompose import decompose
from scenarios import load


class _Timed:
    """An operator's function with CPU time and evaluations counted around each call."""

    def __init__(self, op: Operator, agent: CBMAgent, table: dict[str, list[float]]) -> None:
        self.op, self.agent = op, agent
        self.row = table.setdefault(op.name, [0.0, 0.0, 0.0])

    def __call__(self, *args: Any) -> Any:
        ev = self.agent.ctx.evaluator
        e0, t0 = ev.evaluations, time.process_time()
        out = self.op.fn(*args)
        dt = time.process_time() - t0
        self.row[0] += dt
        self.row[1] += ev.evaluations - e0
        self.row[2] = max(self.row[2], dt)  # the longest call
        return out


def broken_pairs(a: Routes, b: Routes) -> float:
    """Share of actions whose successor (or robot end) differs between two genotypes."""
    def succ(routes: Routes) -> dict[int, tuple[int, int]]:
        out: dict[int, tuple[int, int]] = {}
        for r, route in enumerate(routes):
            for k, x in enumerate(route):
                out[x] = (r, route[k + 1]) if k + 1 < len(route) else (r, -1)
        return out

    sa, sb = succ(a), succ(b)
    if not sa:
        return 0.0
    return sum(1 for x, s in sa.items() if sb.get(x) != s) / len(sa)


def diversity(agent: CBMAgent, sample: int = 20) -> tuple[int, float]:
    """Distinct (makespan, cost) values in the population, mean broken-pairs distance."""
    distinct = len({(round(m, 6), round(c, 6)) for m, c in agent.objs})
    pop = agent.population[:sample]
    pairs = list(itertools.combinations(range(len(pop)), 2))
    mean = float(np.mean([broken_pairs(pop[i], pop[j]) for i, j in pairs])) if pairs else 0.0
    return distinct, mean


def load_problem(mission: str) -> Any:
    """A scenario by name, or ``gen:PLANTS:ROBOTS``: the scaling bench's greenhouse."""
    if not mission.startswith("gen:"):
        return load(mission)
    from benchmarks.child import team
    from scenarios.greenhouse import generate_greenhouse

    _, plants, robots = mission.split(":")
    n = int(plants)
    return load(generate_greenhouse(n, math.ceil(n / 4), team(int(robots)), 1))


def score_bound(problem: Any, routes: Routes, ev: Any) -> float:
    """The bench's score bound for the plan's actions (makespan and cost bounds)."""
    from mission.bounds import cost_lower_bound, lower_bound

    acts = [a for r in routes for a in r]
    return float(ev.score(lower_bound(problem, acts).value, cost_lower_bound(problem, acts)))


def run(mission: str, agents: int, iterations: int, seed: int, every: int,
        config: CBMConfig, drop: tuple[str, ...] = (), split: bool = True,
        cpu: float | None = None, marks: tuple[float, ...] = (), whole: bool = False
        ) -> dict[str, Any]:
    problem = load_problem(mission)
    t0 = time.process_time()
    dec = decompose(problem, mu=10, k=5)
    coal = Coalition(problem, dec, agents, seed, config, split=split)
    times: dict[str, list[float]] = {}
    for a in coal.agents:
        a.ops = tuple(replace(op, fn=_Timed(op, a, times)) for op in a.ops)
        for j, op in enumerate(a.ops):
            if op.name in drop:  # an experiment: this operator forbidden
                a.allowed[:, j] = 0.0
                a._w[:, j] = 0.0
    ev = coal.agents[0].ctx.evaluator
    seeds, first = greedy_seeds(problem, dec, ev)
    for a in coal.agents:
        a.initialise(seeds)
    init_cpu = time.process_time() - t0
    first_score = ev.score(*first) if first is not None else math.inf
    # the bench's bound: of the best first plan's actions
    best_seed = min(seeds, key=lambda r: ev.score(*ev.evaluate(r)[1:])) if seeds else None
    bound = math.nan if best_seed is None else score_bound(problem, freeze(best_seed), ev)
    stop: Any = MaxIterations(iterations) if cpu is None else MaxCpuTime(cpu)
    trace: list[dict[str, Any]] = []
    at_marks: dict[str, float] = {}
    pending = sorted(marks)
    rounds = 0
    done = False
    longest = 0.0  # the longest round (one cycle of each agent), CPU seconds
    c_search = time.process_time()
    if isinstance(stop, MaxCpuTime):
        # the budget covers the first cycle too; ``whole``: stage 1 and the set-up too, as
        # the bench's time limit (the marks still count from the search's start)
        stop.t0 = t0 if whole else c_search
    while not done:
        rounds += 1
        c_round = time.process_time()
        done = coalition_round(coal, stop, None)  # no deadline: as the bench's plain stop
        longest = max(longest, time.process_time() - c_round)
        spent = time.process_time() - c_search
        while pending and (spent >= pending[0] or done):
            at_marks[f"{pending.pop(0):g}"] = round(coal.best_score, 5)
        if rounds % every == 0 or done:
            trace.append({
                "round": rounds, "cpu_s": round(time.process_time() - t0, 2),
                "iterations": sum(a.iterations for a in coal.agents),
                "best": [round(a.best_score, 4) for a in coal.agents],
                "diversity": [diversity(a) for a in coal.agents],
            })
    ops = coal.agents[0].ops
    per_op = {}
    for j, op in enumerate(ops):
        uses = int(sum(a.op_uses[:, j].sum() for a in coal.agents))
        wins = int(sum(a.op_wins[:, j].sum() for a in coal.agents))
        cpu_s, evals, call_max = times.get(op.name, [0.0, 0.0, 0.0])
        if uses:
            per_op[op.name] = {"uses": uses, "wins": wins, "cpu_s": round(cpu_s, 2),
                               "evaluations": int(evals), "max_call_s": round(call_max, 3)}
    gap = first_score - bound

    def closed(x: float) -> float | None:
        return round(100.0 * (first_score - x) / gap, 1) if gap > 0 else None

    return {
        "mission": mission, "agents": agents, "seed": seed, "iterations": iterations,
        "cpu_budget_s": cpu, "init_cpu_s": round(init_cpu, 2),
        "search_cpu_s": round(time.process_time() - c_search, 2),
        "cpu_s": round(time.process_time() - t0, 2),
        "first": round(first_score, 5), "score_bound": round(bound, 5),
        "best": round(coal.best_score, 5), "gap_closed_pct": closed(coal.best_score),
        "at_cpu_s": at_marks, "closed_at_cpu_s": {k: closed(v) for k, v in at_marks.items()},
        "rounds": rounds, "longest_round_cpu_s": round(longest, 2),
        "cycles": sum(a.cycles for a in coal.agents), "messages": coal.messages,
        "adopted": sum(a.adopted for a in coal.agents),
        "imitations": sum(a.imitations for a in coal.agents),
        "restarts": sum(a.restarts for a in coal.agents),
        "operators": per_op, "trace": trace,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission")
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every", type=int, default=20, help="rounds between trace rows")
    ap.add_argument("--population", type=int, default=CBMConfig.population)
    ap.add_argument("--drop", default="", help="operators to forbid, comma-separated")
    ap.add_argument("--no-split", action="store_true", help="every agent the whole population")
    ap.add_argument("--cpu", type=float, default=None,
                    help="budget in CPU seconds of the search (instead of --iterations)")
    ap.add_argument("--whole", action="store_true",
                    help="the --cpu budget covers stage 1 and the set-up too (as the bench)")
    ap.add_argument("--marks", default="10,30,60", help="CPU seconds to report the best at")
    ap.add_argument("--json", action="store_true", help="the whole record as JSON")
    args = ap.parse_args()
    drop = tuple(x for x in args.drop.split(",") if x)
    rec = run(args.mission, args.agents, args.iterations, args.seed, args.every,
              CBMConfig(population=args.population), drop,
              not args.no_split, args.cpu,
              tuple(float(x) for x in args.marks.split(",") if x), args.whole)
    if args.json:
        print(json.dumps(rec))
        return
    head = {k: v for k, v in rec.items() if k not in ("operators", "trace")}
    print(json.dumps(head))
    print(f"{'operator':26s} {'uses':>6s} {'wins':>6s} {'win%':>6s} {'cpu s':>7s} "
          f"{'max s':>6s} {'evals':>10s}")
    for name, row in rec["operators"].items():
        rate = 100.0 * row["wins"] / max(row["uses"], 1)
        print(f"{name:26s} {row['uses']:6d} {row['wins']:6d} {rate:6.1f} {row['cpu_s']:7.2f} "
              f"{row['max_call_s']:6.2f} {row['evaluations']:10d}")
    for t in rec["trace"]:
        print(t)


if __name__ == "__main__":
    main()
