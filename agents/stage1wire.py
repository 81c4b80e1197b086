"""Stage 1 on the wire: the broker's decomposition of a large mission, sent with it so that
a robot does not run stage 1 again (0.5 CPU-s of a robot's start at 1,000 plants, 32 times
over on one machine).

What travels is every task node's kept alternatives (their estimates and which child
alternatives each takes), flat (:class:`transport.messages.Stage1`). A robot takes it only
after checking it against its own compile of the mission: one entry per node, at most ``mu``
alternatives per task, estimates finite, every child position and child alternative in
range and in order, as many children taken as the task's QAF allows, every leaf's
alternatives those of its own average estimates (none for an action no robot can do); so
every alternative it expands is a choice that completes the task tree, and the root's must
be the broker's ``alternatives``. Anything else: it runs stage 1 itself. What a wrong estimate could do is
steer an operator's choice of branch; every plan is still the robot's own evaluation of a
valid genotype.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from mission.decompose import Decomposition, NodeAlts, average_estimates
from mission.problem import Problem
from transport.messages import Stage1

from .runtime import alternatives_ids

log = logging.getLogger("mrplan.robot")


def _pairs(link: Any) -> list[tuple[int, int]]:
    """A link chain as (child position, child alternative) pairs, in child order."""
    out: list[tuple[int, int]] = []
    while link is not None:
        link, pos, ck = link
        out.append((int(pos), int(ck)))
    out.reverse()
    return out


def pack_stage1(problem: Problem, dec: Decomposition) -> Stage1:
    """The decomposition as it travels (leaves are left out: a robot makes them)."""
    counts: list[int] = []
    est: list[float] = []
    lengths: list[int] = []
    pairs: list[int] = []
    for nd, alts in zip(problem.nodes, dec.node_alts):
        if nd.is_leaf:
            counts.append(len(alts))
            continue
        counts.append(len(alts))
        for j in range(len(alts)):
            est += [float(alts.q[j]), float(alts.d[j]), float(alts.c[j]), float(alts.score[j])]
            taken = _pairs(alts.links[j])
            lengths.append(len(taken))
            for pos, ck in taken:
                pairs += [pos, ck]
    return Stage1(mu=dec.mu, counts=counts, est=est, lengths=lengths, pairs=pairs)


def _leaves(problem: Problem) -> dict[int, NodeAlts]:
    """Every leaf's alternatives as stage 1 makes them (its action's average estimates; none
    if no robot can do it), as views of four arrays (they are only read)."""
    q, d, c = (np.array(x, float) for x in average_estimates(problem))
    zero = np.zeros(problem.n_actions)
    empty = NodeAlts(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), [])
    out: dict[int, NodeAlts] = {}
    for nd in problem.nodes:
        if nd.is_leaf:
            a = nd.action
            out[nd.index] = empty if np.isnan(q[a]) else \
                NodeAlts(q[a:a + 1], d[a:a + 1], c[a:a + 1], zero[a:a + 1], [None])
    return out


def _node_alts(problem: Problem, st: Stage1) -> list[NodeAlts] | None:
    """The node alternatives of ``st`` if they are well-formed for ``problem``, else None."""
    nodes = problem.nodes
    if len(st.counts) != len(nodes) or len(st.est) != 4 * len(st.lengths) \
            or len(st.pairs) != 2 * sum(st.lengths):
        return None
    leaves = _leaves(problem)
    out: list[NodeAlts | None] = [None] * len(nodes)
    e = k = p = 0
    for nd in nodes:
        n = st.counts[nd.index]
        if nd.is_leaf:
            out[nd.index] = leaf = leaves[nd.index]
            if n != len(leaf):
                return None
            continue
        if n > st.mu or k + n > len(st.lengths):
            return None
        assert nd.qaf is not None
        kids = len(nd.children)
        least, most = nd.qaf.min_children(kids), nd.qaf.max_children(kids)
        est = np.array(st.est[4 * e:4 * (e + n)], float).reshape(n, 4)
        links: list[Any] = []
        for _ in range(n):
            m = st.lengths[k]
            k += 1
            if not max(least, 1) <= m <= most:  # a choice its QAF allows
                return None
            link: Any = None
            last = -1
            for _ in range(m):
                pos, ck = st.pairs[p], st.pairs[p + 1]
                p += 2
                if not last < pos < len(nd.children) or \
                        not 0 <= ck < st.counts[nd.children[pos]]:
                    return None
                last = pos
                link = (link, pos, ck)
            links.append(link)
        e += n
        out[nd.index] = NodeAlts(est[:, 0].copy(), est[:, 1].copy(), est[:, 2].copy(),
                                 est[:, 3].copy(), links)
    if k != len(st.lengths) or p != len(st.pairs):
        return None
    return [a for a in out if a is not None] if all(a is not None for a in out) else None


def unpack_stage1(problem: Problem, st: Stage1 | None, mu: int, k: int,
                  alternatives: list[list[str]]) -> Decomposition | None:
    """The broker's decomposition for ``problem`` (this robot's compile), checked (see the
    module's doc), or None: then the robot runs stage 1 itself."""
    if st is None:
        return None
    if st.mu != mu:
        log.warning("the broker's stage 1 has mu %d, the mission %d: running mine", st.mu, mu)
        return None
    node_alts = _node_alts(problem, st)
    if node_alts is None:
        log.warning("the broker's stage 1 is not one of this mission: running mine")
        return None
    dec = Decomposition(problem, mu, node_alts, [], 0.0)
    root = node_alts[problem.root]
    dec.alternatives = [dec.expand(problem.root, j) for j in range(min(k, len(root)))]
    if alternatives_ids(problem, dec.alternatives) != alternatives:
        log.warning("the broker's stage 1 does not give its alternatives: running mine")
        return None
    return dec
