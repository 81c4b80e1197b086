"""``solve_cbm(problem, stop, seed)``: stage 1, then a coalition of CBM agents in one process.

What ``solve(problem, "cbm", ...)`` (:mod:`agents.search.solve`) runs.

The agents share one thread: a round is as many cycles as there are agents, and the
messages are exchanged by direct calls after every round; the receivers re-evaluate every
solution. Sharing one core, n agents hold one agent's population between them
(``population // n`` each, at least ``MIN_POPULATION``): with a whole population each,
every population turns over n times slower and the coalition ended worse than one of its
agents at the same time (docs/search.md).

By default the agents take turns, one cycle each per round. With ``race=True`` (an option,
off: docs/search.md, "The walk", has why) the agents' walks (``CBMConfig.walk``) race for
the cycles: after ``WARMUP`` rounds in turn, the walk whose current solution is the best
gets the next cycle as long as it is not *stalled* (``STALL`` of its cycles without a new
best of its own walk), so that at a short budget the coalition walks about as deep as one
agent; stalled walks give their time to the others, and when all are stalled they take
turns again; every agent keeps ``MIN_SHARE`` of the cycles, so that the walks stay apart.
Elite exchange and imitation are as before. The rule reads cycle counts and scores, never a
clock: with a seed and an iteration limit (no time limit) the same plan comes out every run.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from agents.search.greedy import first_plan
from mission.decompose import Alternative, Decomposition, decompose
from mission.problem import Problem
from mission.result import Result, SolveStatus
from mission.schedule import OK, Evaluator

from .cbm import CBMAgent, CBMConfig, makespan_weighted
from .fitness import Archive
from .merge import merge_plans, pick_plan
from .stop import StoppingCriterion, deadline_of, start_clock

log = logging.getLogger(__name__)

#: the least population an agent of a coalition in one process keeps
MIN_POPULATION = 10
#: the racing rule (:meth:`Coalition.next_agent`): rounds in turn at the start, the least
#: share of the cycles every agent keeps, the cycles without a new best of its own after
#: which a walk is stalled
WARMUP = 5
MIN_SHARE = 0.05
STALL = 60


#: from this many agents on, where the makespan counts, the last agent searches its
#: population without the walk (``agent_configs``)
MIXED_FROM = 3


def agent_configs(problem: Problem, config: CBMConfig, n_agents: int) -> list[CBMConfig]:
    """Each agent's configuration: the same for all, except that where the makespan counts
    (the greenhouse, the job shops) on missions below ``GRANULAR_FROM`` actions, a coalition
    of ``MIXED_FROM`` or more keeps its last agent on the population search (no walk): one
    trajectory misses the branch mixes a diverse population recombines (greenhouse setup 5
    at 15 CPU-s, seeds 1-5: all walks 0.6111, one agent without 0.6039; docs/search.md).
    With travel only (Cordeau's) every agent walks: there the walk is what pays."""
    from .granular import GRANULAR_FROM

    if (n_agents < MIXED_FROM or not config.walk or not makespan_weighted(problem)
            or problem.n_actions >= GRANULAR_FROM):
        return [config] * n_agents
    return [config] * (n_agents - 1) + [replace(config, walk=False)]


class Coalition:
    """N agents in one process; what the distributed runtime does over Zenoh, by calls."""

    def __init__(
        self,
        problem: Problem,
        decomposition: Decomposition,
        n_agents: int,
        seed: int,
        config: CBMConfig | None = None,
        split: bool = True,
        race: bool = False,
    ) -> None:
        if n_agents < 1:
            raise ValueError("a coalition needs at least one agent")
        self.problem = problem
        self.decomposition = decomposition
        seqs = np.random.SeedSequence(seed).spawn(n_agents)
        config = config or CBMConfig()
        if split and n_agents > 1:
            # agents taking turns on one core hold one agent's population between them
            config = replace(config, population=max(MIN_POPULATION,
                                                    config.population // n_agents))
        configs = agent_configs(problem, config, n_agents)
        self.agents = [
            CBMAgent(f"agent-{i}", problem, decomposition, np.random.default_rng(s), configs[i],
                     alternative_offset=i)
            for i, s in enumerate(seqs)
        ]
        self.messages = 0
        #: whether the walks race for the cycles (off: they take turns; module docstring)
        self.race = race
        #: the racing rule's state: cycles given to each agent, the best score each agent's
        #: own walk reached, and the agent's cycles when that last improved
        n = len(self.agents)
        self.turns = [0] * n
        self.walk_best = [math.inf] * n
        self.gain_turn = [0] * n

    def next_agent(self) -> int:
        """The agent that runs the next cycle: in turn, or with ``race`` (module docstring) in
        the first ``WARMUP`` rounds each in turn; then an agent below ``MIN_SHARE`` of the cycles
        so far; else, of the walks that are not stalled, the one whose current solution is
        the best; when all are stalled, the one that had the fewest cycles. Deterministic:
        it reads cycle counts and scores, never a clock."""
        n = len(self.agents)
        if n == 1:
            return 0
        total = sum(self.turns)
        if not self.race or not self.agents[0].config.walk or total < WARMUP * n:
            return total % n
        lag = min(range(n), key=lambda i: (self.turns[i] - MIN_SHARE * total, i))
        if self.turns[lag] < MIN_SHARE * total:
            return lag
        return min(range(n), key=self._merit)

    def stalled(self, i: int) -> bool:
        """Whether agent ``i``'s walk has had ``STALL`` cycles without a new best of its own."""
        return self.turns[i] - self.gain_turn[i] >= STALL

    def _merit(self, i: int) -> tuple[bool, float, int]:
        if self.stalled(i):
            return (True, float(self.turns[i]), i)
        cur = self.agents[i].walk.cur
        return (False, cur[1] if cur is not None else self.agents[i].best_score, i)

    def note_cycle(self, i: int) -> None:
        """Count agent ``i``'s cycle, and whether its walk reached a best of its own."""
        self.turns[i] += 1
        cur = self.agents[i].walk.cur
        score = cur[1] if cur is not None else self.agents[i].best_score
        if score < self.walk_best[i] - 1e-12 * abs(score):
            self.walk_best[i] = score
            self.gain_turn[i] = self.turns[i]

    def exchange(self) -> None:
        for agent in self.agents:
            out, agent.outbox = agent.outbox, []
            for msg in out:
                for other in self.agents:
                    if other is not agent:
                        other.receive(msg)
                        self.messages += 1

    @property
    def best_score(self) -> float:
        return min(a.best_score for a in self.agents)

    def archive(self) -> Archive:
        """The agents' archives merged, in their order (their own plans: not checked)."""
        return merge_plans(((a.name, [(e.routes, e.makespan, e.cost)
                                      for e in a.archive.entries]) for a in self.agents),
                           None).archive

    def evaluations(self) -> int:
        return sum(a.ctx.evaluator.evaluations for a in self.agents)


def solve_cbm(
    problem: Problem,
    stop: StoppingCriterion,
    seed: int = 1,
    agents: int = 3,
    config: CBMConfig | None = None,
    mu: int = 10,
    k: int = 5,
    decomposition: Decomposition | None = None,
    on_progress: Callable[[float, float, float], None] | None = None,
) -> Result:
    """Plan ``problem``: stage 1 (mu, k), then the coalition until ``stop`` says so.

    ``stop`` is asked once per operator application (iteration) with the coalition's best;
    a time limit in it counts from this call (stage 1 and seeding included), and the
    agents' intensification stops at it. The greedy build of each root alternative is made
    once and seeds every agent.
    """
    t0 = time.perf_counter()
    start_clock(stop, t0)
    dec = decomposition or decompose(problem, mu=mu, k=k)
    if not dec.alternatives:
        return Result(problem, "cbm", SolveStatus.INFEASIBLE, None, stats={"wall_s": 0.0}, seed=seed)
    coal = Coalition(problem, dec, agents, seed, config)
    history: list[tuple[float, float, float]] = []
    best_seen = math.inf

    def note(mk: float, c: float) -> None:
        history.append((time.perf_counter() - t0, mk, c))
        if on_progress is not None:
            on_progress(*history[-1])

    seeds, first = greedy_seeds(problem, dec, coal.agents[0].ctx.evaluator)
    if first is not None:  # the first plan is known now, before the populations are filled
        best_seen = coal.agents[0].ctx.score(*first)
        note(*first)
    for a in coal.agents:
        a.initialise(seeds)

    def note_best() -> None:
        nonlocal best_seen
        if coal.best_score < best_seen - 1e-12 or not history:
            best_seen = coal.best_score
            a = min(coal.agents, key=lambda x: x.best_score)
            if a.best is not None:
                note(a.best[1], a.best[2])

    note_best()
    done = False
    rounds = 0
    while not done:
        rounds += 1
        done = coalition_round(coal, stop, deadline_of(stop))
        note_best()
    return _result(problem, dec, coal, seed, time.perf_counter() - t0, history, rounds)


def greedy_seeds(problem: Problem, dec: Decomposition, ev: Evaluator
                 ) -> tuple[list[list[list[int]]], tuple[float, float] | None]:
    """The greedy build of each alternative (made once, given to every agent) and the best
    one's (makespan, cost), if any."""
    seeds = [r for r in (first_plan(problem, alt.actions, ev) for alt in dec.alternatives)
             if r is not None]
    best, first = math.inf, None
    for routes in seeds:
        st, mk, c = ev.evaluate(routes)
        if st == OK and ev.score(mk, c) < best - 1e-12:
            best, first = ev.score(mk, c), (mk, c)
    return seeds, first


def coalition_round(coal: Coalition, stop: StoppingCriterion, deadline: float | None) -> bool:
    """One round: as many cycles as there are agents, each given to the agent the racing
    rule picks (:meth:`Coalition.next_agent`), then the exchange; whether ``stop`` said so
    (it is asked once per operator application)."""
    for _ in range(len(coal.agents)):
        i = coal.next_agent()
        agent = coal.agents[i]
        rep = agent.run_cycle(deadline)
        coal.note_cycle(i)
        for _ in range(max(rep.iterations, 1)):
            if stop(coal.best_score):
                coal.exchange()
                return True
    coal.exchange()
    return False


def _result(
    problem: Problem, dec: Decomposition, coal: Coalition, seed: int, wall: float,
    history: list[tuple[float, float, float]], rounds: int,
) -> Result:
    ev = Evaluator(problem)
    archive = coal.archive()
    picked = pick_plan(archive, ev)
    stats = {
        "agents": len(coal.agents),
        "evaluations": coal.evaluations(),
        "iterations": sum(a.iterations for a in coal.agents),
        "cycles": sum(a.cycles for a in coal.agents),
        "rounds": rounds,
        "messages": coal.messages,
        "wall_s": round(wall, 3),
        "stage1_s": round(dec.elapsed_s, 4),
        "weights": {a.name: a.weights_table() for a in coal.agents},
    }
    if picked is None:
        return Result(problem, "cbm", SolveStatus.INFEASIBLE, None, stats=stats, seed=seed)
    entry, sched = picked
    actions = sorted(a for r in entry.routes for a in r)
    alt = matching_alternative(dec, actions)
    return Result(problem, "cbm", SolveStatus.FEASIBLE, sched, alt, archive.front(), stats, seed, history)


def matching_alternative(dec: Decomposition, actions: list[int]) -> Alternative | None:
    """Stage 1's alternative made of exactly ``actions`` (the plan's branches), if any."""
    for alt in dec.alternatives:
        if alt.actions == actions:
            return alt
    return None

