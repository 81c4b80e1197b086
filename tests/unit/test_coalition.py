"""The coalition against one of its agents, at the same budget of operator applications.

Deterministic: seeds and an iteration limit (no clock), so load cannot make it flake.
Measured on Cordeau's p01 (capacitated, closed, travel only) at 800 applications, seeds
1-6 (docs/search.md): one agent 663.9 on average (seed spread about 1.5 %); three agents
each holding the whole population 672.9 (+1.4 %, the coalition worse than one of its
agents, the issue's finding); three agents sharing one population's worth 647.2 (-2.5 %).
The test allows the coalition +1 % over seeds 1-3, where the old coalition was +2.8 %.
"""

from __future__ import annotations

import numpy as np
import pytest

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


def travel(problem, agents: int, seed: int) -> float:
    r = solve(problem, "cbm", MaxIterations(BUDGET), seed=seed, agents=agents)
    assert r.schedule is not None and r.schedule.feasible
    return float(r.schedule.cost)


def test_three_agents_are_not_worse_than_one_at_the_same_budget(p01):
    one = np.mean([travel(p01, 1, s) for s in SEEDS])
    three = np.mean([travel(p01, 3, s) for s in SEEDS])
    assert three <= one * 1.01, (one, three)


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
