"""The coalition against one of its agents, at the same budget of operator applications.

Deterministic: seeds and an iteration limit (no clock), so load cannot make it flake.
Measured on Cordeau's p01 (capacitated, closed, travel only) at 800 applications, seeds
1-6 (docs/search.md): one agent 663.9 on average (seed spread about 1.5 %); three agents
each holding the whole population 672.9 (+1.4 %, the coalition worse than one of its
agents, the issue's finding); three agents sharing one population's worth 647.2 (-2.5 %).
The test allows the coalition +1 % over seeds 1-3, where the old coalition was +2.8 %.

That holds for the population search (``walk=False``). With the walk (simulated annealing
on each agent's current solution, the default since 2026-12-19) both are far better at 800
applications (one agent 599.6, three 618.7, mean of seeds 1-3), but three walks a third as
long each are behind one walk at short budgets; at 15 CPU-s the coalition is level (mean of
seeds 1-4: three 579.35, one 582.90; docs/search.md). What is tested of the walk: it beats
the population search at the same budget, for one agent and for three.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.search.cbm import CBMConfig
from agents.search.coalition import Coalition
from agents.search.solve import solve
from agents.search.stop import MaxIterations
from mission.decompose import decompose
from scenarios import load

BUDGET = 800
SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def p01():
    return load("cmdvrp:p01:closed:cap")


def travel(problem, agents: int, seed: int, walk: bool = True) -> float:
    r = solve(problem, "cbm", MaxIterations(BUDGET), seed=seed, agents=agents,
              config=CBMConfig(walk=walk))
    assert r.schedule is not None and r.schedule.feasible
    return float(r.schedule.cost)


@pytest.fixture(scope="module")
def runs(p01):
    return {(n, walk): np.mean([travel(p01, n, s, walk) for s in SEEDS])
            for n in (1, 3) for walk in (False, True)}


def test_three_agents_are_not_worse_than_one_at_the_same_budget(runs):
    one, three = runs[1, False], runs[3, False]
    assert three <= one * 1.01, (one, three)


def test_the_walk_beats_the_population_search_at_the_same_budget(runs):
    # 800 applications, seeds 1-3: one agent 663.9 -> 599.6, three 647.2 -> 618.7
    for n in (1, 3):
        assert runs[n, True] <= runs[n, False] * 0.97, (n, runs)


def test_agents_in_one_process_share_one_population(p01):
    dec = decompose(p01, mu=2, k=1)
    assert [a.config.population for a in Coalition(p01, dec, 1, 1).agents] == [50]
    assert [a.config.population for a in Coalition(p01, dec, 3, 1).agents] == [16] * 3
    assert [a.config.population for a in Coalition(p01, dec, 3, 1, split=False).agents] == [50] * 3


def test_imitation_happens_on_large_scores(p01):
    # p01's scores are about 6e5: an absolute tolerance of 1e-12 is below their float
    # spacing, and no agent ever imitated another there
    dec = decompose(p01, mu=2, k=1)
    coal = Coalition(p01, dec, 2, 1, split=False)
    for agent in coal.agents:
        agent.config.population = 4
        agent.initialise()
    b, a = sorted(coal.agents, key=lambda x: x.best_score)  # b the better: a imitates it
    j = int(np.flatnonzero(b.allowed[1])[0])
    b._w[1, j] += 10.0
    assert b.best_score > 1e5
    before = a.weights[1, j]
    a.receive(b.message())
    assert a.imitations == 1
    assert a.weights[1, j] > before
