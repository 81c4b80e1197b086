"""The Coalition-Based Metaheuristic agent (Meignan et al. 2009, as the paper uses it).

An agent keeps a population and alternates two states. In *diversification* it picks a
crossover or mutation by roulette over its weight row W[D]; the offspring becomes the
current solution and the agent moves to *intensification*, where it applies local
searches picked by roulette over W[I] until ``intensify_fail`` of them in a row fail to
improve. That ends a *cycle*: the current solution enters the population (replacing the
worst by fitness if it is better), and every (state, operator) pair used in the cycle is
reinforced by sigma1 if the agent's own best improved and by sigma2 if the coalition's
best did. Operators that cannot apply to the problem are zeroed in W (forbidden moves).
When its best beats the coalition's, the agent shares elites and its weights; a receiver
re-evaluates every solution before believing it, and imitates the weights of a better
agent: W = (1 - rho) W + rho W_other.

Nothing here knows about the network: the distributed robots wrap this class.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from agents.search.greedy import first_plan, greedy_insertion, topological_order
from mission.check import valid_genotype
from mission.decompose import Decomposition
from mission.problem import Problem
from mission.schedule import OK, Evaluator

from .cbm_config import CBMConfig
from .fitness import Archive, fitness
from .operators import Context, Routes, freeze
from .registry import OPERATORS, Operator
from .routing import fast_arrays, fast_insertion

log = logging.getLogger(__name__)

DIVERSIFICATION, INTENSIFICATION = 0, 1
STATE_NAMES = ("diversification", "intensification")


#: weights by name, as agents share them: state (``STATE_NAMES``) -> operator -> weight
WeightTable = Mapping[str, Mapping[str, float]]


@dataclass
class Message:
    """What an agent shares: elite genotypes (with claimed objectives) and its weights, by
    state and operator name (:meth:`CBMAgent.named_weights`; a matrix in this agent's own
    operator order is taken too, from an agent of the same process)."""

    sender: str
    best_score: float
    elites: list[tuple[Routes, float, float]] = field(default_factory=list)
    weights: WeightTable | np.ndarray | None = None


@dataclass
class Walk:
    """The walk's current solution (routes, score, objectives), its cycles in the epoch, and
    the cycles since a best last improved."""

    cur: tuple[Routes, float, tuple[float, float]] | None = None
    walked: int = 0
    since_best: int = 0


@dataclass
class CycleReport:
    iterations: int
    improved_own: bool
    improved_coalition: bool
    best_score: float


def makespan_weighted(problem: Problem) -> bool:
    """Whether the mission's criteria weigh the makespan: where they do not (Cordeau's,
    travel only) the walk alone searches best (``walk_learned``, ``agent_configs``)."""
    return bool(problem.criteria[1] > 0)


class CBMAgent:
    def __init__(
        self,
        name: str,
        problem: Problem,
        decomposition: Decomposition,
        rng: np.random.Generator,
        config: CBMConfig | None = None,
        evaluator: Evaluator | None = None,
        alternative_offset: int = 0,
    ) -> None:
        self.name = name
        self.problem = problem
        self.decomposition = decomposition
        self.rng = rng
        self.config = config or CBMConfig()
        if self.config.walk_learned is None:
            self.config = replace(self.config, walk_learned=makespan_weighted(problem))
        self.ctx = Context.build(problem, evaluator, decomposition)
        self.ops = OPERATORS
        self.allowed = np.zeros((2, len(self.ops)))
        for j, op in enumerate(self.ops):
            if not op.applicable(self.ctx):
                continue
            row = INTENSIFICATION if op.kind == "intensification" else DIVERSIFICATION
            self.allowed[row, j] = 1.0
        #: learned, unnormalised: every allowed move starts at 1 and gains sigma on success
        self._w = self.allowed.copy()
        self.population: list[Routes] = []
        self.objs: list[tuple[float, float]] = []
        self._fit: np.ndarray | None = None
        self.archive = Archive(self.config.archive)
        self.best: tuple[Routes, float, float] | None = None
        self.best_score = math.inf
        self.coalition_best = math.inf
        self.iterations = 0
        self.cycles = 0
        self.outbox: list[Message] = []
        self.rejected = 0
        self.accepted = 0
        #: peers' valid plans whose claimed objectives were not their true ones
        self.lies = 0
        #: peers' elites that entered the population, imitations of a peer's weights, restarts
        self.adopted = 0
        self.imitations = 0
        self.restarts = 0
        self.op_uses = np.zeros((2, len(self.ops)), np.int64)
        self.op_wins = np.zeros((2, len(self.ops)), np.int64)
        self._alt_offset = alternative_offset
        self.initialised = False
        #: the walk (its own, or the one the agents of a coalition on one core share)
        self.walk = Walk()
        #: the two starts of a cycle (the walk's current, a tournament parent): learned
        #: weights, and how often each was taken
        self._start_w = np.ones(2)
        self.start_uses = [0, 0]
        self._from_walk = True

    # ------------------------------------------------------------------ set-up

    @property
    def weights(self) -> np.ndarray:
        """The weight matrix W (state x operator), each row normalised to sum 1."""
        return self._normalise(self._w)

    def _normalise(self, w: np.ndarray) -> np.ndarray:
        w = np.where(self.allowed > 0, np.maximum(w, 0.0), 0.0)
        s = w.sum(axis=1, keepdims=True)
        return np.divide(w, s, out=np.zeros_like(w), where=s > 0)

    def initialise(self, seeds: Sequence[Sequence[Sequence[int]]] = ()) -> None:
        """Population from greedy insertion of stage 1's alternatives, then randomised orders."""
        ev = self.ctx.evaluator
        alts = self.decomposition.alternatives
        for routes in seeds:
            self._consider(freeze(routes))
        # given seeds stand for the plain greedy builds of the alternatives
        k = len(alts) if seeds else 0
        attempts = 0
        fast = fast_arrays(self.ctx) is not None
        work = self.config.fresh_work
        fresh = max(4, work // max(self.problem.n_actions, 1)) if work > 0 else -1
        while len(self.population) < self.config.population and attempts < 4 * self.config.population:
            attempts += 1
            if not alts:
                break
            if fast and self.population and 0 <= fresh <= k - len(alts):
                self._fill_by_ruin()
                break
            alt = alts[(self._alt_offset + k) % len(alts)]
            k += 1
            if (k > len(alts) and self.population and self.problem.n_actions > self.config.big
                    and fast_arrays(self.ctx) is None):
                # a large mission: greedy builds are costly, vary the ones there are instead
                # (not on pure routing: the fast path's builds are cheap at any size)
                self._fill_by_mutation()
                break
            if k <= len(alts):
                order = None  # the plain greedy of each alternative first
            else:
                order = self._random_order(alt.actions)
            built = (first_plan(self.problem, alt.actions, ev) if order is None
                     else self._build(alt.actions, order))
            if built is not None:
                self._consider(freeze(built))
        self.initialised = True
        log.debug("%s: population %d, best %.4f", self.name, len(self.population), self.best_score)

    def _build(self, actions: Sequence[int], order: list[int]) -> Sequence[Sequence[int]] | None:
        """A build of ``actions`` in ``order``: on pure routing the fast path's insertion
        (each place in O(1)) and local search, else (or if it is stuck) the builder's best
        insertion, which schedules the whole plan per place."""
        fast = fast_insertion(self.ctx, order, self.rng)
        if fast is not None:
            return fast
        return greedy_insertion(self.problem, actions, self.ctx.evaluator, order=order)

    def _fill_by_mutation(self) -> None:
        """Fill the population with cheap variations (segment reversals) of its members."""
        from .operators import segment_reversal

        tries = 0
        size = min(self.config.population, self.config.big_fill or self.config.population)
        while len(self.population) < size and tries < 20 * self.config.population:
            tries += 1
            base = self.population[int(self.rng.integers(len(self.population)))]
            out = segment_reversal(base, self.ctx, self.rng)
            if out is not None:
                self._consider(out)

    def _fill_by_ruin(self) -> None:
        """Fill the population with ruins of its members (``ruin_recreate``), each
        descended by the routing fast path's local search."""
        names = [op.name for op in self.ops]
        if "ruin_recreate" not in names or "route_search" not in names:
            return
        ruin = self.ops[names.index("ruin_recreate")].fn
        search = self.ops[names.index("route_search")].fn
        tries = 0
        while len(self.population) < self.config.population and tries < 4 * self.config.population:
            tries += 1
            base = self.population[int(self.rng.integers(len(self.population)))]
            out = ruin(base, self.ctx, self.rng)
            if out is None:
                continue
            self._consider(search(out, self.ctx, self.rng) or out)

    def _random_order(self, actions: Sequence[int]) -> list[int]:
        """A random topological order: predecessors still come first."""
        return topological_order(self.problem, actions, rng=self.rng)

    # ------------------------------------------------------------------ population

    def _fitness(self) -> np.ndarray:
        if self._fit is None:
            self._fit = fitness(np.array(self.objs).reshape(-1, 2))
        return self._fit

    def _consider(self, routes: Routes, objs: tuple[float, float] | None = None) -> bool:
        """Evaluate (unless known) and offer a solution to population, archive and best."""
        if objs is None:
            st, mk, c = self.ctx.evaluate(routes)
            if st != OK:
                return False
        else:
            mk, c = objs
        self.archive.add(routes, mk, c)
        s = self.ctx.score(mk, c)
        improved = s < self.best_score - 1e-12
        if improved:
            self.best = (routes, mk, c)
            self.best_score = s
        if routes in self.population:
            return improved
        if len(self.population) < self.config.population:
            self.population.append(routes)
            self.objs.append((mk, c))
            self._fit = None
            return improved
        objs_all = np.array(self.objs + [(mk, c)])
        fit = fitness(objs_all)
        worst = int(np.argmax(fit))
        if worst < len(self.population):
            self.population[worst] = routes
            self.objs[worst] = (mk, c)
            self._fit = None
        return improved

    def _tournament(self) -> int:
        fit = self._fitness()
        cands = self.rng.integers(len(self.population), size=self.config.tournament)
        return int(min(cands, key=lambda i: fit[i]))

    # ------------------------------------------------------------------ search

    def _roulette(self, state: int) -> int:
        """Pick an operator with probability from W, mixed with a little of the uniform
        choice (``explore``) so that no allowed move is ever starved."""
        w = self.weights[state]
        allowed = self.allowed[state]
        if allowed.sum() <= 0:
            return -1
        eps = self.config.explore
        p = (1 - eps) * w + eps * allowed / allowed.sum()
        return int(self.rng.choice(len(p), p=p / p.sum()))

    def run_cycle(self, deadline: float | None = None) -> CycleReport:
        """One diversification step and the intensification that follows it; the
        intensification stops early at ``deadline`` (``time.perf_counter()`` seconds)."""
        if not self.initialised:
            self.initialise()
        if not self.population:
            return CycleReport(0, False, False, self.best_score)
        used: list[tuple[int, int]] = []
        own_before = self.best_score
        coalition_before = min(self.coalition_best, own_before)
        self._from_walk = self._pick_start()
        self.start_uses[0 if self._from_walk else 1] += 1
        current = self._diversify(used)
        st, mk, c = self.ctx.evaluate(current)
        objs = (mk, c)
        cur_score = self.ctx.score(mk, c) if st == OK else math.inf
        current, cur_score, objs = self._intensify(current, cur_score, objs, deadline, used)
        if math.isfinite(cur_score):
            self._consider(current, objs)
            self._accept(current, cur_score, objs)
        self.iterations += len(used)
        self.cycles += 1
        own = self.best_score < own_before - 1e-12
        coal = self.best_score < coalition_before - 1e-12
        self._reinforce(used, own, coal)
        if (own or coal) and self.config.walk and self.config.walk_learned:
            self._start_w[0 if self._from_walk else 1] += (
                self.config.sigma1 * own + self.config.sigma2 * coal)
        self._stagnation(own)
        return CycleReport(len(used), own, coal, self.best_score)

    # ------------------------------------------------------------------ the walk

    def _pick_start(self) -> bool:
        """Whether this cycle starts from the walk's current (else a tournament parent): by
        roulette over the two learned weights, with ``explore`` of the uniform choice."""
        if not self.config.walk:
            return False
        if not self.config.walk_learned:
            return True
        w = self._start_w / self._start_w.sum()
        p_walk = (1 - self.config.explore) * w[0] + self.config.explore / 2
        return bool(self.rng.random() < p_walk)

    def _parent(self) -> Routes:
        """Where a cycle starts: the walk's current solution, or a tournament's winner."""
        if self._from_walk:  # only ever True with the walk on (``_pick_start``)
            if self.walk.cur is None and self.best is not None:
                b = self.best
                self.walk.cur = (b[0], self.ctx.score(b[1], b[2]), (b[1], b[2]))
            if self.walk.cur is not None:
                return self.walk.cur[0]
        return self.population[self._tournament()]

    def temperature(self) -> float:
        """The walk's temperature now, relative to the best score."""
        c = self.config
        phase = (self.walk.walked % max(c.epoch, 1)) / max(c.epoch, 1)
        return c.t_start * (c.t_end / c.t_start) ** phase if c.t_start > 0 else 0.0

    def _accept(self, routes: Routes, score: float, objs: tuple[float, float]) -> None:
        """Simulated annealing on the walk's current solution (a cycle's result)."""
        if not self.config.walk:
            return
        self.walk.walked += 1
        cur = self.walk.cur
        t = self.temperature() * abs(self.best_score)
        if cur is None or score < cur[1] - t * math.log(1.0 - self.rng.random()):
            self.walk.cur = (routes, score, objs)

    def _stagnation(self, improved: bool) -> None:
        """After ``restart_after`` cycles without a better best, the walk goes on from a
        member of the population (a tournament's) ruined three times, heated again."""
        w = self.walk
        w.since_best = 0 if improved else w.since_best + 1
        if not self.config.walk or w.since_best < self.config.restart_after:
            return
        w.since_best = 0
        if not self.population:
            return
        i = self._tournament()
        routes, (mk, c) = self.population[i], self.objs[i]
        names = [op.name for op in self.ops]
        j = names.index("ruin_recreate") if "ruin_recreate" in names else -1
        if j >= 0 and self.allowed[DIVERSIFICATION, j]:
            for _ in range(3):
                out = self.ops[j].fn(routes, self.ctx, self.rng)
                if out is not None:
                    routes = out
            st, mk, c = self.ctx.evaluate(routes)
            if st != OK:
                return
            self._consider(routes, (mk, c))
        w.cur = (routes, self.ctx.score(mk, c), (mk, c))
        w.walked = 0
        self.restarts += 1

    def _diversify(self, used: list[tuple[int, int]]) -> Routes:
        """The diversification step: a crossover or mutation picked by roulette (a few tries:
        an operator may have nothing valid to offer); each try is appended to ``used``."""
        for _ in range(5):
            j = self._roulette(DIVERSIFICATION)
            if j < 0:
                break
            op = self.ops[j]
            used.append((DIVERSIFICATION, j))
            self.op_uses[DIVERSIFICATION, j] += 1
            if op.kind == "crossover":
                current = self._crossover(op)
            else:
                current = op.fn(self._parent(), self.ctx, self.rng)
            if current is not None:
                return current
        return self._parent()

    def _crossover(self, op: Operator) -> Routes | None:
        """Two parents by tournament; the best valid child is returned, the others offered."""
        if len(self.population) < 2:
            return None
        first = self._parent()
        kids = op.fn(first, self.population[self._tournament()], self.ctx, self.rng)
        if kids is None:
            return None
        scored = []
        for kid in kids:
            st, mk, c = self.ctx.evaluate(kid)
            if st == OK:
                scored.append((self.ctx.score(mk, c), kid, (mk, c)))
        if not scored:
            return None
        scored.sort(key=lambda x: x[0])
        for _, kid, objs in scored[1:]:
            self._consider(kid, objs)
        return scored[0][1]

    def _intensify(
        self, current: Routes, cur_score: float, objs: tuple[float, float],
        deadline: float | None, used: list[tuple[int, int]],
    ) -> tuple[Routes, float, tuple[float, float]]:
        """Local searches by roulette until ``intensify_fail`` in a row fail to improve (or
        ``deadline``); each application is appended to ``used``."""
        fails = 0
        while fails < self.config.intensify_fail:
            if deadline is not None and time.perf_counter() >= deadline:
                break
            j = self._roulette(INTENSIFICATION)
            if j < 0:
                break
            used.append((INTENSIFICATION, j))
            self.op_uses[INTENSIFICATION, j] += 1
            new = self.ops[j].fn(current, self.ctx, self.rng)
            if new is None:
                fails += 1
                continue
            st, mk2, c2 = self.ctx.evaluate(new)
            s2 = self.ctx.score(mk2, c2) if st == OK else math.inf
            if s2 < cur_score - 1e-12:
                current, cur_score, objs = new, s2, (mk2, c2)
                self.op_wins[INTENSIFICATION, j] += 1
                fails = 0
            else:
                fails += 1
        return current, cur_score, objs

    def _reinforce(self, used: list[tuple[int, int]], own: bool, coal: bool) -> None:
        """Reward every (state, operator) of the cycle; share when the coalition's best fell."""
        if own or coal:
            bonus = self.config.sigma1 * own + self.config.sigma2 * coal
            for s, j in set(used):
                self._w[s, j] += bonus
                if s == DIVERSIFICATION:
                    self.op_wins[s, j] += 1
        if coal:
            self.coalition_best = self.best_score
            self.outbox.append(self.message())

    # ------------------------------------------------------------------ sharing

    def elites(self, n: int | None = None) -> list[tuple[Routes, float, float]]:
        n = self.config.elite if n is None else n
        out: list[tuple[Routes, float, float]] = []
        if self.best is not None:
            out.append(self.best)
        fit = self._fitness()
        for i in np.argsort(fit, kind="stable"):
            if len(out) >= n:
                break
            r = self.population[int(i)]
            if all(r != e[0] for e in out):
                out.append((r, *self.objs[int(i)]))
        return out

    def message(self) -> Message:
        return Message(self.name, self.best_score, self.elites(), self.named_weights())

    def named_weights(self, w: np.ndarray | None = None) -> dict[str, dict[str, float]]:
        """The weights ``w`` (this agent's, normalised, by default) by name: per state, each
        operator allowed in it (what the elites message carries)."""
        w = self.weights if w is None else w
        return {STATE_NAMES[s]: {op.name: float(w[s, j]) for j, op in enumerate(self.ops)
                                 if self.allowed[s, j]}
                for s in (DIVERSIFICATION, INTENSIFICATION)}

    def weights_of(self, table: WeightTable) -> np.ndarray | None:
        """A peer's weights by name as this agent's matrix, or None unless they name exactly
        the operators allowed here in each state (another registry, a forged message)."""
        if set(table) != set(STATE_NAMES):
            return None
        out = np.zeros_like(self._w)
        for s, state in enumerate(STATE_NAMES):
            row = table[state]
            col = {op.name: j for j, op in enumerate(self.ops) if self.allowed[s, j]}
            if not isinstance(row, Mapping) or set(row) != set(col):
                return None
            for name, v in row.items():
                out[s, col[name]] = v
        return out

    def valid_genotype(self, routes: Any) -> Routes | None:
        """A peer's genotype, if it is well-formed and completes the tree; else None."""
        return valid_genotype(self.problem, routes)

    def receive(self, msg: Message) -> None:
        """Take a peer's elites (re-evaluated, never trusted) and imitate better weights."""
        peer_best = math.inf
        for item in msg.elites:
            routes = self.valid_genotype(item[0])
            if routes is None:
                self.rejected += 1
                continue
            st, mk, c = self.ctx.evaluate(routes)
            if st != OK:
                self.rejected += 1
                continue
            if not _claim_holds(item, mk, c):
                # a valid plan sent with objectives it does not have: a liar is not adopted
                self.lies += 1
                self.rejected += 1
                continue
            self.accepted += 1
            self._consider(routes, (mk, c))
            self.adopted += routes in self.population
            peer_best = min(peer_best, self.ctx.score(mk, c))
        self.coalition_best = min(self.coalition_best, peer_best)
        w = self.weights_of(msg.weights) if isinstance(msg.weights, Mapping) else msg.weights
        # imitate only an agent whose best, as re-evaluated here, beats ours: its claim is not
        # believed
        # (relative: an absolute 1e-12 is below the spacing of floats of large scores, and
        # imitation never happened on them)
        if w is not None and peer_best <= self.best_score * (1 + 1e-12) + 1e-12:
            w = np.asarray(w, float)
            if w.shape == self._w.shape and np.isfinite(w).all() and (w >= 0).all():
                self.imitations += 1
                mixed = (1 - self.config.rho) * self.weights + self.config.rho * self._normalise(w)
                # keep this agent's own scale of experience, take the other's proportions
                self._w = self._normalise(mixed) * self._w.sum(axis=1, keepdims=True)

    def weights_table(self) -> dict[str, dict[str, float]]:
        """:meth:`named_weights` rounded, for the run's statistics."""
        return {s: {op: round(v, 4) for op, v in row.items()}
                for s, row in self.named_weights().items()}


def wire_weights(msg: Message) -> dict[str, dict[str, float]] | None:
    """A message's weights as the elites message carries them: by name (an agent's own
    message has them so, :meth:`CBMAgent.message`)."""
    w = msg.weights
    if w is None:
        return None
    if not isinstance(w, Mapping):
        raise TypeError("weights travel by name (CBMAgent.named_weights)")
    return {s: dict(row) for s, row in w.items()}


def _claim_holds(item: Any, makespan: float, cost: float) -> bool:
    """Whether a peer's claimed (makespan, cost) are the ones its plan really has."""
    try:
        claimed = (float(item[1]), float(item[2]))
    except (TypeError, ValueError, IndexError):
        return False
    return all(math.isfinite(x) and abs(x - y) <= 1e-6 * max(1.0, abs(y))
               for x, y in zip(claimed, (makespan, cost)))
