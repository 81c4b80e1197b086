"""CBM runs at a budget of process CPU time, one after another:
``python -m benchmarks.cpu_runs MISSION... [--cpu S] [--agents N...] [--seeds S...]``.

Each run is ``solve(load(mission), "cbm", stop=MaxCpuTime(S), seed, agents=N)`` (the CPU
clock starts at the first operator application, so stage 1 and the populations' greedy
builds are not counted). Prints one line per run: travel (``cost_kj``), makespan, the best
at 10 / 30 s of CPU when the run is longer, and the run's CPU seconds. On a shared machine
CPU time compares searches fairly where wall time does not (docs/search.md).
"""

from __future__ import annotations

import argparse
import json
import time

from agents.search.solve import solve
from agents.search.stop import MaxCpuTime
from scenarios import load


class _CpuTrace:
    """A MaxCpuTime that also notes the best score at the given CPU marks."""

    def __init__(self, seconds: float, marks: tuple[float, ...]) -> None:
        self.stop = MaxCpuTime(seconds)
        self.marks = [m for m in marks if m < seconds]
        self.at: dict[float, float] = {}

    def __call__(self, best_score: float) -> bool:
        done = self.stop(best_score)
        assert self.stop.t0 is not None
        used = time.process_time() - self.stop.t0
        for m in self.marks:
            if m not in self.at and used >= m:
                self.at[m] = best_score
        return done


def run_one(mission: str, seconds: float, agents: int, seed: int) -> dict[str, object]:
    problem = load(mission)
    t0 = time.process_time()
    stop = _CpuTrace(seconds, (10.0, 30.0))
    res = solve(problem, "cbm", stop=stop, seed=seed, agents=agents)
    plan = res.plan()
    return {
        "mission": mission, "agents": agents, "seed": seed, "cpu_budget_s": seconds,
        "travel": round(float(plan["cost_kj"]), 2), "makespan": round(float(plan["makespan_s"]), 1),
        "at": {f"{m:g}": round(s / 1000.0, 2) for m, s in stop.at.items()},
        "cpu_s": round(time.process_time() - t0, 1),
        "evaluations": res.stats.get("evaluations"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="+")
    ap.add_argument("--cpu", type=float, default=60.0, help="CPU seconds of search per run")
    ap.add_argument("--agents", type=int, nargs="+", default=[3, 1])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    args = ap.parse_args()
    for mission in args.missions:
        for seed in args.seeds:
            for n in args.agents:
                print(json.dumps(run_one(mission, args.cpu, n, seed)), flush=True)


if __name__ == "__main__":
    main()
