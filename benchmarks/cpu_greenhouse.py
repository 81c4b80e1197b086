"""The greenhouse setups at a budget of process CPU, several seeds, one run after another:
``python -m benchmarks.cpu_greenhouse --out RUNS.json [--cpu 30] [--marks 5 15 30]
[--setups 1 2 3 4 5] [--seeds 1 2 3 4 5] [--agents 3] [--config walk=False ...]``.

The setting of the bench's ``cbm_quality`` (``build_greenhouse(N)`` with the workspace's
holders, ``solve(problem, stop, seed, agents)``), stopped by ``MaxCpuTime`` instead of wall
time, so that runs on a shared machine compare (docs/search.md, "The greenhouse setups").
Prints and appends to ``--out`` one JSON line per run: the best plan's makespan, cost and
score at each CPU mark (from ``on_progress``) and at the end. ``--config`` sets
``CBMConfig`` fields (values as Python literals).
"""

from __future__ import annotations

import argparse
import ast
import json
import time
from typing import Any

from agents.search import solve
from agents.search.cbm import CBMConfig
from agents.search.stop import MaxCpuTime
from mission.problem import compile_mission
from mission.schedule import Evaluator
from scenarios.greenhouse import build_greenhouse


def run_one(setup: int, seed: int, agents: int, cpu: float, marks: list[float],
            config: CBMConfig | None) -> dict[str, Any]:
    problem = compile_mission(build_greenhouse(setup, holders=True))
    ev = Evaluator(problem)
    progress: list[tuple[float, float, float]] = []
    stop = MaxCpuTime(cpu)
    options: dict[str, Any] = {} if config is None else {"config": config}
    res = solve(problem, stop=stop, seed=seed, agents=agents,
                on_progress=lambda t, mk, c: progress.append((time.process_time(), mk, c)),
                **options)
    assert stop.t0 is not None
    out: dict[str, Any] = {"setup": setup, "seed": seed, "agents": agents, "cpu": cpu, "at": {}}
    for m in marks:
        best = None
        for p, mk, c in progress:
            if p <= stop.t0 + m + 1e-9 and (best is None or ev.score(mk, c) < best[2] - 1e-15):
                best = (mk, c, ev.score(mk, c))
        out["at"][f"{m:g}"] = None if best is None else {
            "makespan": round(best[0], 3), "cost": round(best[1], 4), "score": best[2]}
    out["end"] = {"makespan": round(res.makespan, 3), "cost": round(res.cost, 4),
                  "score": ev.score(res.makespan, res.cost)}
    out["cpu_used"] = round(time.process_time() - stop.t0, 2)
    out["evaluations"] = res.stats.get("evaluations")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--cpu", type=float, default=30.0)
    ap.add_argument("--marks", type=float, nargs="+", default=[5.0, 15.0, 30.0])
    ap.add_argument("--setups", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--config", nargs="*", default=[])
    args = ap.parse_args()
    fields = {k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in args.config)}
    config = CBMConfig(**fields) if fields else None
    from agents.runtime import warm_all

    warm_all()  # every kernel compiled before the first clock starts
    with open(args.out, "a") as f:
        for setup in args.setups:
            for seed in args.seeds:
                rec = run_one(setup, seed, args.agents, args.cpu, args.marks, config)
                rec["config"] = args.config
                line = json.dumps(rec)
                print(line, flush=True)
                f.write(line + "\n")
                f.flush()


if __name__ == "__main__":
    main()
