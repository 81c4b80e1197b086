"""Random genotypes of realistic plans and the numba compile-time probe, for the schedule
builder's throughput section (``benchmarks.run``, ``schedule_builder``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from typing import Any

import numpy as np

from .common import ROOT


def random_action_set(problem: Any, rng: np.random.Generator) -> list[int]:
    """A random valid choice of the tree: every task takes a random allowed number of its
    doable children (XOR: one at random), leaves give their action."""
    nodes = problem.nodes
    doable = [False] * len(nodes)
    for node in reversed(nodes):  # children follow their parent in build order
        if node.is_leaf:
            doable[node.index] = bool(problem.capable[node.action].any())
        else:
            n = len(node.children)
            k = sum(doable[c] for c in node.children)
            doable[node.index] = k >= node.qaf.min_children(n) and node.qaf.max_children(n) >= 1
    out: list[int] = []
    stack = [problem.root]
    while stack:
        node = nodes[stack.pop()]
        if node.is_leaf:
            out.append(node.action)
            continue
        n = len(node.children)
        ok = [c for c in node.children if doable[c]]
        lo, hi = node.qaf.min_children(n), min(node.qaf.max_children(n), len(ok))
        take = int(rng.integers(max(lo, 1), hi + 1)) if hi > max(lo, 1) else max(lo, 1)
        if take >= len(ok):
            stack.extend(ok)
        else:
            stack.extend(int(c) for c in rng.choice(ok, size=take, replace=False))
    return out


def random_order(problem: Any, actions: Sequence[int], rng: np.random.Generator) -> list[int]:
    """A random topological order of ``actions`` under the precedence: the planner's own
    (``agents.search.greedy.topological_order`` with an rng, which with location capacities
    places what releases an open claim before new claims)."""
    from agents.search.greedy import topological_order

    return list(topological_order(problem, actions, rng=rng))


def random_genotype(problem: Any, actions: Sequence[int], rng: np.random.Generator
                    ) -> list[list[int]]:
    """Routes of ``actions``: a random capable robot each, every route following one random
    topological order of the precedence (so robot orders and precedence cannot cycle)."""
    routes: list[list[int]] = [[] for _ in problem.robot_ids]
    for a in random_order(problem, actions, rng):
        robots = problem.capable_robots(a)
        routes[int(robots[rng.integers(len(robots))])].append(a)
    return routes


def valid_pool(problem: Any, ev: Any, n: int, rng: np.random.Generator
               ) -> tuple[list[list[list[int]]], float]:
    """``n`` random genotypes that evaluate OK (random branches, robots and order; a draw
    that still fails, e.g. on a location capacity, is redrawn); and the share of draws kept."""
    from mission.schedule import OK

    pool: list[list[list[int]]] = []
    draws = 0
    while len(pool) < n and draws < 50 * n:
        g = random_genotype(problem, random_action_set(problem, rng), rng)
        draws += 1
        if ev.evaluate(g)[0] == OK:
            pool.append(g)
    if not pool:
        raise RuntimeError(f"no valid random genotype in {draws} draws")
    return pool, len(pool) / draws


def perturbed(problem: Any, routes: Sequence[Sequence[int]], rng: np.random.Generator,
              moves: int) -> list[list[int]]:
    """``routes`` after ``moves`` random moves (an action to a random position of a random
    capable robot), as a search operator would propose them; may deadlock."""
    out = [list(r) for r in routes]
    for _ in range(moves):
        nonempty = [i for i, r in enumerate(out) if r]
        r = nonempty[int(rng.integers(len(nonempty)))]
        a = out[r].pop(int(rng.integers(len(out[r]))))
        robots = problem.capable_robots(a)
        t = int(robots[rng.integers(len(robots))])
        out[t].insert(int(rng.integers(len(out[t]) + 1)), a)
    return out


_COMPILE_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
from mission.problem import compile_mission
from mission.schedule import Evaluator
from scenarios.greenhouse import build_greenhouse
t1 = time.perf_counter()
p = compile_mission(build_greenhouse(4))
ev = Evaluator(p)
a = next(a for a in range(p.n_actions)
         if p.pred_ptr[a] == p.pred_ptr[a + 1] and p.capable[a].any())
routes = [[] for _ in p.robot_ids]
t2 = time.perf_counter(); ev.evaluate(routes); t3 = time.perf_counter()
ev.best_insertion(routes, a); t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "evaluate_first_s": t3 - t2,
                  "best_insertion_first_s": t4 - t3}))
"""


def compile_times() -> dict[str, Any]:
    """First-call times of the kernels in fresh processes: with an empty numba cache (the
    one-off compile) and again with that cache filled (what every later start pays)."""
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="mrplan-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1")
        # the cached probe runs twice and keeps the faster: if mission/schedule/ changed
        # under us between the probes, numba recompiles once and the second run is cached
        for label in ("cold", "cached", "cached"):
            proc = subprocess.run([sys.executable, "-c", _COMPILE_SCRIPT], cwd=ROOT, env=env,
                                  capture_output=True, text=True, timeout=600, check=False)
            if proc.returncode != 0:
                raise RuntimeError(f"compile-time probe failed: {proc.stderr.strip()[-800:]}")
            got = json.loads(proc.stdout.strip().splitlines()[-1])
            if label not in out or got["evaluate_first_s"] < out[label]["evaluate_first_s"]:
                out[label] = got
    return out
