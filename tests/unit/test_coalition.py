"""The coalition against one of its agents, at the same budget of operator applications.

Deterministic: seeds and an iteration limit (no clock), so load cannot make it flake.
Measured on Cordeau's p01 (capacitated, closed, travel only) at 800 applications, seeds
1-6 (docs/search.md): one agent 663.9 on average (seed spread about 1.5 %); three agents
each holding the whole population 672.9 (+1.4 %, the coalition worse than one of its
agents, the issue's finding); three agents sharing one population's worth 647.2 (-2.5 %).
The test allows the coalition +1 % over seeds 1-3, where the old coalition was +2.8 %.

That holds for the population search (``walk=False``). With the walk (simulated annealing
on each agent's current solution, the default since 2026-12-19) both are far better.
Measured at 800 applications over seeds 1-40 (docs/search.md, "The walk"): one agent
613.7, three agents 620.7 (+1.1 %; with the walks racing for the cycles, ``race=True``,
614.5, +0.1 %); the per-seed ratio three / one has a standard deviation of 3.9 %, so a mean
of 8 seeds has about 1.4 %, and seeds 1-3 alone (+3.2 %, one agent lucky there) say little.
The test takes seeds 1-8 (three / one 0.996; more seeds would pass 15 s) and allows the
coalition +2.5 %: the 40-seed mean (+1.1 %) and one standard deviation of an 8-seed mean.
The walk was also tested to beat the population search by 3 % at the same budget, for one
agent and for three. Since the routing fast path (issue 26: the population filled by O(1)
best insertion and the granular local search), p01 is at the ceiling before either search
starts: seeds 1-3 at 800 applications, one agent 578.79 with the walk and 578.59 without,
three agents 576.87 and 580.22 (at 200 applications: one agent 578.79 both, the fill's
best; three 577.26 and 580.78). So the test now holds both within 1 % of the best known
(576.87) and the walk not worse than the population search by more than 0.5 %. At the
ceiling the seeds spread under 1 % (576.87-580.78), not the 3.9 % the 8 seeds were for:
seeds 1-3 for the walk too (the module took 150 s of the suite with 8).
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.search.cbm import CBMConfig
from agents.search.coalition import STALL, Coalition
from agents.search.solve import solve
from agents.search.stop import MaxIterations
from mission.decompose import decompose
from scenarios import load

BUDGET = 800
SEEDS = (1, 2, 3)
#: the default config's seeds (module docstring: 1-8 before the routing fast path)
WALK_SEEDS = SEEDS


@pytest.fixture(scope="module")
def p01():
    return load("cmdvrp:p01:closed:cap")


def travel(problem, agents: int, seed: int, walk: bool = True) -> float:
    r = solve(problem, "cbm", MaxIterations(BUDGET), seed=seed, agents=agents,
              config=CBMConfig(walk=walk))
    assert r.schedule is not None and r.schedule.feasible
    return float(r.schedule.cost)


@pytest.fixture(scope="module")
def walks(p01):
    """The default config's travel per seed, for one agent and for three."""
    return {n: [travel(p01, n, s) for s in WALK_SEEDS] for n in (1, 3)}


@pytest.fixture(scope="module")
def runs(p01, walks):
    """Mean travel over SEEDS, by (agents, walk)."""
    out = {(n, False): np.mean([travel(p01, n, s, walk=False) for s in SEEDS]) for n in (1, 3)}
    out.update({(n, True): np.mean([walks[n][WALK_SEEDS.index(s)] for s in SEEDS])
                for n in (1, 3)})
    return out


def test_three_agents_are_not_worse_than_one_at_the_same_budget(runs):
    one, three = runs[1, False], runs[3, False]
    assert three <= one * 1.01, (one, three)


def test_three_walks_are_not_worse_than_one_at_the_same_budget(walks):
    # the default config (the walk on): margin +2.5 % (module docstring)
    one, three = np.mean(walks[1]), np.mean(walks[3])
    assert three <= one * 1.025, (one, three, walks)


def test_the_walk_is_not_worse_than_the_population_search_at_the_same_budget(runs):
    # 800 applications, seeds 1-3: before the fast path one agent 663.9 -> 599.6, three
    # 647.2 -> 618.7; with it 578.59 -> 578.79, 580.22 -> 576.87 (module docstring)
    for n in (1, 3):
        assert runs[n, True] <= runs[n, False] * 1.005, (n, runs)
        assert runs[n, True] <= 576.87 * 1.01, (n, runs)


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


def test_the_walks_race_for_the_cycles(p01):
    dec = decompose(p01, mu=2, k=1)
    coal = Coalition(p01, dec, 3, 1, race=True)
    assert coal.next_agent() == 0  # in turn at the start
    for agent, score in zip(coal.agents, (3.0, 1.0, 2.0)):
        agent.walk.cur = ((), score, (0.0, score))
    coal.turns, coal.gain_turn = [100, 100, 100], [100, 100, 100]
    assert coal.next_agent() == 1  # the leading walk
    coal.gain_turn[1] = 100 - STALL
    assert coal.next_agent() == 2  # a stalled leader gives way to the next walk
    coal.gain_turn = [100 - STALL] * 3
    coal.turns = [101, 100, 102]
    assert coal.next_agent() == 1  # all stalled: the fewest cycles
    coal.turns, coal.gain_turn = [200, 200, 10], [200, 200, 10]
    assert coal.next_agent() == 2  # below its least share (5 % of 410)
    for off in (Coalition(p01, dec, 3, 1, config=CBMConfig(walk=False), race=True),
                Coalition(p01, dec, 3, 1)):  # no walks, or no race: in turn
        off.turns, off.gain_turn = [101, 100, 100], [101, 100, 100]
        for agent, score in zip(off.agents, (3.0, 1.0, 2.0)):
            agent.walk.cur = ((), score, (0.0, score))
        assert off.next_agent() == 1


def test_where_the_makespan_counts_one_agent_keeps_the_population_search(p01):
    """``agent_configs``: a coalition of three on the greenhouse (makespan weighted) keeps its
    last agent without the walk; on Cordeau's (travel only) and below three agents every
    agent walks."""
    from agents.search.coalition import agent_configs
    from mission.problem import compile_mission
    from scenarios.greenhouse import build_greenhouse

    gh = compile_mission(build_greenhouse(5))
    walks = [c.walk for c in agent_configs(gh, CBMConfig(), 3)]
    assert walks == [True, True, False]
    assert [c.walk for c in agent_configs(gh, CBMConfig(), 2)] == [True, True]
    assert [c.walk for c in agent_configs(p01, CBMConfig(), 3)] == [True, True, True]
    assert not any(c.walk for c in agent_configs(gh, CBMConfig(walk=False), 3))
    coal = Coalition(gh, decompose(gh, mu=10, k=5), 3, seed=1)
    assert [a.config.walk for a in coal.agents] == [True, True, False]
    # the learned start where the makespan counts, the walk alone on travel only
    assert all(a.config.walk_learned for a in coal.agents)
    travel_only = Coalition(p01, decompose(p01, mu=10, k=5), 3, seed=1)
    assert not any(a.config.walk_learned for a in travel_only.agents)
