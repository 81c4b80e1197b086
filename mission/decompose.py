"""Stage 1: heuristic decomposition selection (the paper's Algorithm 1).

Alternatives are built bottom-up. A leaf has one alternative, its action with the averaged
estimates of eq. (1) over the robots able to do it. A task combines its children's
alternatives as its QAF says (AND: cartesian product; XOR: union; OR: non-empty subsets;
generally: between ``min_children`` and ``max_children`` children, one alternative each)
and keeps the best ``mu`` by the score of eq. (2),

    sc = alpha * q / q_ref - beta * d / d_ref - gamma * c / c_ref,

with (alpha, beta, gamma) the criteria weights normalised to sum 1 (quality, makespan,
cost). **Normalisation**: at each task, ``x_ref`` is the largest value of ``x`` that any
combination of its children could reach (the sum of the children's largest values, or of
the ``max_children`` largest for XOR-like tasks), so each term lies in [0, 1] and a weight of
0.5 really gives its criterion half the say, whatever the units (s, kJ, quality points).
A reference of 0 drops its term. Duration ``d`` is the summed work of the alternative and
cost ``c`` its summed cost; neither knows travel or parallelism, which stage 2 adds.

**Polynomial under pruning**: the product is folded one child at a time and pruned to the
best ``mu`` after every child (per count of children taken, for OR/XOR-like tasks), never
materialised in full. Because the score is additive in the children for fixed references,
this keeps exactly the ``mu`` best of the full product. Cost: O(children * mu^2) per task;
alternatives are kept as back-pointers and only the returned ones are expanded to action
sets.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .compiler.tree import Node
from .problem import Problem

log = logging.getLogger(__name__)

#: back-pointer chain of a task alternative: (previous link, child position, child alt index)
Link = Any


@dataclass
class NodeAlts:
    """The kept alternatives of one node, best first."""

    q: np.ndarray
    d: np.ndarray
    c: np.ndarray
    score: np.ndarray
    links: list[Link]

    def __len__(self) -> int:
        return len(self.links)


@dataclass
class Alternative:
    """One way to fulfil a task: the actions to do, with stage 1's estimates."""

    node: int
    actions: list[int]
    quality: float
    duration: float
    cost: float
    score: float
    #: task node index -> positions of its children that this alternative does
    choices: dict[int, tuple[int, ...]] = field(default_factory=dict)

    def describe(self, problem: Problem) -> dict[str, Any]:
        return {
            "node": problem.nodes[self.node].id,
            "actions": len(self.actions),
            "quality": self.quality,
            "duration_s": self.duration,
            "cost_kj": self.cost,
            "score": self.score,
        }


@dataclass
class Decomposition:
    problem: Problem
    mu: int
    node_alts: list[NodeAlts]
    alternatives: list[Alternative]
    elapsed_s: float

    def expand(self, node: int, j: int) -> Alternative:
        """Materialise alternative ``j`` of ``node`` as an action set with its choices."""
        alts = self.node_alts[node]
        actions: list[int] = []
        choices: dict[int, tuple[int, ...]] = {}
        stack: list[tuple[int, int]] = [(node, j)]
        nodes = self.problem.nodes
        while stack:
            n, k = stack.pop()
            nd = nodes[n]
            if nd.is_leaf:
                actions.append(nd.action)
                continue
            link = self.node_alts[n].links[k]
            taken: list[tuple[int, int]] = []
            while link is not None:
                link, pos, ck = link
                taken.append((pos, ck))
            taken.reverse()
            choices[n] = tuple(pos for pos, _ in taken)
            for pos, ck in reversed(taken):
                stack.append((nd.children[pos], ck))
        return Alternative(
            node, sorted(actions), float(alts.q[j]), float(alts.d[j]), float(alts.c[j]),
            float(alts.score[j]), choices,
        )


def average_estimates(problem: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (1): (q, d, c) of each action averaged over the robots able to do it (NaN: nobody)."""
    cap = problem.capable
    n = cap.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(cap, problem.quality, 0.0).sum(axis=1) / n
        d = np.where(cap, problem.duration, 0.0).sum(axis=1) / n
        c = np.where(cap, problem.cost, 0.0).sum(axis=1) / n
    q[n == 0] = np.nan
    return q, d, c


_Partial = tuple[np.ndarray, np.ndarray, np.ndarray, list[Link]]


def _weights(criteria: tuple[float, float, float], kid_max: np.ndarray, hi: int,
             n: int) -> np.ndarray:
    """Eq. 2's weights, each term divided by the largest value the children can reach."""
    alpha, beta, gamma = criteria
    if hi >= n:
        ref = kid_max.sum(axis=0)
    else:
        ref = -np.sort(-kid_max, axis=0)[:hi].sum(axis=0)
    return np.array([alpha, -beta, -gamma]) / np.where(ref > 0, ref, np.inf)


def _score(q: np.ndarray, d: np.ndarray, c: np.ndarray, w: np.ndarray) -> np.ndarray:
    return w[0] * q + w[1] * d + w[2] * c


def _fold_child(states: dict[int, _Partial], alts: NodeAlts, pos: int, remaining: int,
                lo: int, hi: int, unbounded: bool) -> dict[int, list[_Partial]]:
    """Every kept partial with this child left out, or with each of its alternatives."""
    new: dict[int, list[_Partial]] = {}
    for s, (pq, pd, pc, pl) in states.items():
        if s + remaining >= lo:  # leave this child out, if the rest can still make lo
            new.setdefault(s, []).append((pq, pd, pc, pl))
        ns = min(s + 1, lo) if unbounded else s + 1
        if len(alts) and (unbounded or s + 1 <= hi) and ns + remaining >= lo:
            m, kk = len(pl), len(alts)
            cq = (pq[:, None] + alts.q[None, :]).ravel()
            cd = (pd[:, None] + alts.d[None, :]).ravel()
            cc = (pc[:, None] + alts.c[None, :]).ravel()
            cl = [(pl[x], pos, y) for x in range(m) for y in range(kk)]
            new.setdefault(ns, []).append((cq, cd, cc, cl))
    return new


def _join(parts: list[_Partial]) -> _Partial:
    q = np.concatenate([p[0] for p in parts])
    d = np.concatenate([p[1] for p in parts])
    c = np.concatenate([p[2] for p in parts])
    return q, d, c, [x for p in parts for x in p[3]]


def _prune(new: dict[int, list[_Partial]], mu: int, w: np.ndarray) -> dict[int, _Partial]:
    """The best ``mu`` partials of every state (the paper's pruning at each step)."""
    states: dict[int, _Partial] = {}
    for s, parts in new.items():
        q, d, c, links = _join(parts)
        if len(links) > mu:
            keep = np.argsort(-_score(q, d, c, w), kind="stable")[:mu]
            q, d, c = q[keep], d[keep], c[keep]
            links = [links[j] for j in keep]
        states[s] = (q, d, c, links)
    return states


def _task_alts(node: Node, out: list[NodeAlts | None], maxima: np.ndarray,
               criteria: tuple[float, float, float], mu: int) -> NodeAlts | None:
    """A task's best ``mu`` alternatives, its children folded in one at a time."""
    assert node.qaf is not None
    kids = node.children
    n = len(kids)
    lo, hi = node.qaf.min_children(n), min(node.qaf.max_children(n), n)
    w = _weights(criteria, maxima[kids], hi, n)
    unbounded = hi >= n
    # state: number of children taken, capped at `lo` when the upper bound is n
    states: dict[int, _Partial] = {0: (np.zeros(1), np.zeros(1), np.zeros(1), [None])}
    for pos, ch in enumerate(kids):
        alts = out[ch]
        assert alts is not None
        new = _fold_child(states, alts, pos, n - pos - 1, lo, hi, unbounded)
        states = _prune(new, mu, w)
    finals = [v for s, v in states.items() if max(lo, 1) <= s and (unbounded or s <= hi)]
    if not finals:
        return None
    q, d, c, links = _join(finals)
    sc = _score(q, d, c, w)
    order = np.argsort(-sc, kind="stable")[:mu]
    return NodeAlts(q[order], d[order], c[order], sc[order], [links[j] for j in order])


def decompose(problem: Problem, mu: int = 10, k: int = 5) -> Decomposition:
    """Run Algorithm 1; returns the ``k`` best root alternatives (``k`` <= ``mu``)."""
    if mu < 1:
        raise ValueError("mu must be at least 1")
    t0 = time.perf_counter()
    q_a, d_a, c_a = average_estimates(problem)
    nodes = problem.nodes
    out: list[NodeAlts | None] = [None] * len(nodes)
    maxima = np.zeros((len(nodes), 3))
    empty = NodeAlts(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), [])

    for node in reversed(nodes):  # children are built after their parent: reverse = bottom-up
        i = node.index
        if node.is_leaf:
            a = node.action
            if np.isnan(q_a[a]):
                out[i] = empty
                continue
            out[i] = NodeAlts(
                np.array([q_a[a]]), np.array([d_a[a]]), np.array([c_a[a]]),
                np.array([0.0]), [None],
            )
            maxima[i] = (q_a[a], d_a[a], c_a[a])
            continue
        alts = _task_alts(node, out, maxima, problem.criteria, mu)
        if alts is None:
            out[i] = empty
            continue
        out[i] = alts
        maxima[i] = (alts.q.max(), alts.d.max(), alts.c.max())

    node_alts = [a if a is not None else empty for a in out]
    dec = Decomposition(problem, mu, node_alts, [], 0.0)
    root_alts = node_alts[problem.root]
    dec.alternatives = [dec.expand(problem.root, j) for j in range(min(k, len(root_alts)))]
    dec.elapsed_s = time.perf_counter() - t0
    log.debug("stage 1: %d nodes, %d root alternatives in %.3f s", len(nodes),
              len(root_alts), dec.elapsed_s)
    return dec
