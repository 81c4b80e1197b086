"""Precedence: task- and action-level pairs and SEQ-like orders expanded to action pairs,
with every cycle named (after the expansion, where task pairs can close one)."""

from __future__ import annotations

import numpy as np

from ..model import MissionFile
from .actions import Actions
from .checks import Checker, csr
from .tree import Tree

Pairs = dict[tuple[int, int], str]


def compile_precedence(
    mf: MissionFile, acts: Actions, tree: Tree, ck: Checker
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(pred_ptr, pred_idx, succ_ptr, succ_idx): CSR predecessors and successors per action."""
    pairs = _file_pairs(mf, acts, tree, ck)
    nodes = tree.nodes
    for node in nodes:  # SEQ-like QAFs: child i before child i+1
        if node.qaf is not None and node.qaf.sequential:
            for c1, c2 in zip(node.children, node.children[1:]):
                for x in nodes[c1].actions:
                    for y in nodes[c2].actions:
                        pairs.setdefault((x, y), f"{node.qaf.name} order of {node.id!r}")
    n_a = len(acts.ids)
    _report_cycles(n_a, pairs, acts.ids, ck)
    pred_ptr, pred_idx = csr(n_a, [(b, a) for (a, b) in pairs])
    succ_ptr, succ_idx = csr(n_a, list(pairs))
    return pred_ptr, pred_idx, succ_ptr, succ_idx


def _file_pairs(mf: MissionFile, acts: Actions, tree: Tree, ck: Checker) -> Pairs:
    """The file's `precedence`, each side a task (all its actions) or an action."""

    def actions_of(name: str) -> list[int] | None:
        if name in acts.index:
            return [acts.index[name]]
        if name in tree.index:
            return tree.nodes[tree.index[name]].actions
        return None

    pairs: Pairs = {}
    for n, (a_name, b_name) in enumerate(mf.precedence):
        i = ck.pos("precedence", n)
        aa, bb = actions_of(a_name), actions_of(b_name)
        for nm, got in ((a_name, aa), (b_name, bb)):
            if got is None and nm not in ck.broken.actions and not ck.broken.tree:
                ck.add(f"precedence[{i}]", f"unknown task or action {nm!r}")
        if aa is None or bb is None:
            continue
        if a_name == b_name:
            ck.add(f"precedence[{i}]", f"{a_name!r} cannot precede itself")
            continue
        for x in aa:
            for y in bb:
                if x == y:
                    ck.add(
                        f"precedence[{i}]",
                        f"{a_name!r} and {b_name!r} share action {acts.ids[x]!r}: "
                        "it would have to finish before it starts",
                    )
                    break
                pairs.setdefault((x, y), f"[{a_name}, {b_name}]")
            else:
                continue
            break
    return pairs


def _report_cycles(n: int, pairs: Pairs, ids: list[str], ck: Checker) -> None:
    """Name the actions on a cycle in each strongly connected component (iterative Tarjan)."""
    adj: list[list[int]] = [[] for _ in range(n)]
    for a, b in pairs:
        adj[a].append(b)
    index = [-1] * n
    low = [0] * n
    on_stack = [False] * n
    stack: list[int] = []
    counter = 0
    for s in range(n):
        if index[s] >= 0:
            continue
        work = [(s, 0)]
        while work:
            v, pi = work.pop()
            if pi == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on_stack[v] = True
            recurse = False
            for i in range(pi, len(adj[v])):
                w = adj[v][i]
                if index[w] < 0:
                    work.append((v, i + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                if on_stack[w]:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack[w] = False
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    _name_cycle(comp, adj, pairs, ids, ck)
            if work:
                u, _ = work[-1]
                low[u] = min(low[u], low[v])


def _name_cycle(comp: list[int], adj: list[list[int]], pairs: Pairs, ids: list[str],
                ck: Checker) -> None:
    cyc = _cycle_in(set(comp), adj, comp[-1])
    names = " -> ".join(ids[x] for x in cyc + [cyc[0]])
    origins = sorted({pairs[(cyc[i], cyc[(i + 1) % len(cyc)])] for i in range(len(cyc))})
    ck.add("precedence", f"cycle {names} (from {', '.join(origins)})")


def _cycle_in(comp: set[int], adj: list[list[int]], s: int) -> list[int]:
    """A simple cycle through ``s`` inside one strongly connected component (BFS back to s)."""
    prev = {s: -1}
    queue = [s]
    for v in queue:
        for w in adj[v]:
            if w not in comp:
                continue
            if w == s:
                path = [v]
                while prev[path[-1]] != -1:
                    path.append(prev[path[-1]])
                return path[::-1]
            if w not in prev:
                prev[w] = v
                queue.append(w)
    return [s]
