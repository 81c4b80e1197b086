"""Checks of genotypes and decompositions against the tree, shared by the search, the
robots and the broker."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .problem import Problem
from .schedule import Routes


def valid_genotype(problem: Problem, routes: Any) -> Routes | None:
    """A genotype received from anyone, if well-formed (one route per robot, known actions,
    each once) and completing the task tree; else None. Whether it schedules is the
    evaluator's business."""
    try:
        if len(routes) != problem.n_robots:
            return None
        fr = tuple(tuple(int(a) for a in r) for r in routes)
    except (TypeError, ValueError):
        return None
    acts = [a for r in fr for a in r]
    if any(a < 0 or a >= problem.n_actions for a in acts) or len(set(acts)) != len(acts):
        return None
    if not completes_tree(problem, acts):
        return None
    return fr


def completes_tree(problem: Problem, actions: Iterable[int]) -> bool:
    """Whether the chosen actions complete the root, with none in a branch that does not
    count (an XOR's other branches, an OR's incomplete ones): exactly when
    :func:`tree_problems` finds none, without writing them (half the time at 1,000 plants:
    the broker checks every plan it merges, a robot every proposal)."""
    chosen = set(int(a) for a in actions)
    complete, touched = completion(problem, chosen)
    root = problem.root
    if not complete[root] and not touched[root]:
        return False  # nothing is chosen
    # a node touched and not complete (a leaf is complete exactly when touched)
    return not any(t and not c for t, c in zip(touched, complete))


def completion(problem: Problem, chosen: set[int], excused: frozenset[int] = frozenset()
               ) -> tuple[list[bool], list[bool]]:
    """Per tree node, bottom-up: whether ``chosen`` completes it, and whether it touches it
    (some action of its subtree chosen). A task is complete when no child is half done
    (touched, not complete) and its QAF accepts the number of complete children. A node of
    ``excused`` (a task reported impossible) counts as complete and untouched, whatever of
    it was done."""
    nodes = problem.nodes
    complete = [False] * len(nodes)
    touched = [False] * len(nodes)
    for node in reversed(nodes):  # children after parents
        i = node.index
        if i in excused:
            complete[i] = True
            continue
        if node.is_leaf:
            complete[i] = touched[i] = node.action in chosen
            continue
        assert node.qaf is not None
        kids = node.children
        touched[i] = any(touched[c] for c in kids)
        half = any(touched[c] and not complete[c] for c in kids)
        complete[i] = not half and node.qaf.complete(len(kids), sum(complete[c] for c in kids))
    return complete, touched


def tree_problems(problem: Problem, chosen: set[int], excused: frozenset[int] = frozenset()
                  ) -> list[str]:
    """Why a set of actions does not complete the tree (empty when it does; ``excused``:
    see :func:`completion`)."""
    nodes = problem.nodes
    complete, touched = completion(problem, chosen, excused)
    inside = _under(problem, excused) if excused else None
    out: list[str] = []
    for node in reversed(nodes):
        i = node.index
        if node.is_leaf or (inside is not None and inside[i]):
            continue
        assert node.qaf is not None
        kids = node.children
        done = sum(complete[c] for c in kids)
        half = [nodes[c].id for c in kids if touched[c] and not complete[c]]
        if touched[i] and not complete[i]:
            if half:
                out.append(f"task {node.id!r}: branches {half} are only partly done")
            else:
                out.append(f"task {node.id!r} ({node.qaf.name}): {done} of {len(kids)} "
                           f"children done")
    if not complete[problem.root] and not touched[problem.root]:
        out.append("nothing is chosen")
    return out


def _under(problem: Problem, excused: frozenset[int]) -> list[bool]:
    """Per tree node, whether it is in the subtree of an excused node: one pass, parents
    first (a walk up to the root per node was quadratic on a deep tree)."""
    inside = [False] * len(problem.nodes)
    for node in problem.nodes:  # children after parents
        i = node.index
        inside[i] = i in excused or (node.parent >= 0 and inside[node.parent])
    return inside
