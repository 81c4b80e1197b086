"""The task tree as drawn: nodes, collapsed tasks, leaf positions and the figure's size."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

from .common import RADIAL_IN, SUFFIX, WIDTH_IN

if TYPE_CHECKING:
    from ..problem import Problem


class DNode:
    """A node of the tree as drawn: a task, an action, or a task collapsed to a count."""

    __slots__ = ("index", "label", "qaf", "children", "actions", "collapsed", "depth",
                 "x", "y", "parent")

    def __init__(self, index: int, label: str, qaf: str | None, actions: list[int],
                 parent: DNode | None) -> None:
        self.index = index
        self.label = label
        self.qaf = qaf
        self.children: list[DNode] = []
        self.actions = actions
        self.collapsed = False
        self.depth: int = 0 if parent is None else parent.depth + 1
        self.x = 0.0
        self.y = 0.0
        self.parent = parent

    @property
    def is_rim(self) -> bool:
        """Drawn as a leaf: an action, or a collapsed task."""
        return not self.children or self.collapsed


def short_label(label: str, parent_label: str | None) -> str:
    """Drop a trailing ``(...)`` that the parent's label ends with too: under
    ``plant(0.1.0)``, ``stationary(0.1.0)`` reads ``stationary`` and ``o_B(0.1.0)`` ``o_B``."""
    m = SUFFIX.match(label)
    if m and parent_label and parent_label.endswith(m.group(2)) and m.group(1):
        return m.group(1)
    return label


def display_tree(problem: Problem, max_leaves: int) -> tuple[DNode, list[DNode]]:
    """The drawn tree and its leaves; tasks whose children are all leaves are collapsed,
    level by level, until at most ``max_leaves`` leaves are left."""
    nodes = problem.nodes

    def build(i: int, parent: DNode | None) -> DNode:
        n = nodes[i]
        parent_id = nodes[n.parent].id if n.parent >= 0 else None
        d = DNode(i, short_label(n.id, parent_id), None if n.qaf is None else n.qaf.name,
                  list(n.actions), parent)
        d.children = [build(c, d) for c in n.children]
        return d

    root = build(problem.root, None)

    def leaves(d: DNode) -> list[DNode]:
        if d.is_rim:
            return [d]
        return [x for c in d.children for x in leaves(c)]

    out = leaves(root)
    while len(out) > max(1, max_leaves):
        # collapse every task all of whose drawn children are drawn leaves
        parents = {id(x.parent): x.parent for x in out if x.parent is not None}
        changed = False
        for p in parents.values():
            assert p is not None
            if all(c.is_rim for c in p.children):
                p.collapsed = True
                changed = True
        if not changed:
            break
        out = leaves(root)
    return root, out


def walk(d: DNode) -> Iterable[DNode]:
    yield d
    if not d.collapsed:
        for c in d.children:
            yield from walk(c)


def tree_layout(layout: str, n_leaves: int) -> str:
    if layout == "auto":
        return "layered" if n_leaves <= 48 else "radial"
    if layout not in ("layered", "radial"):
        raise ValueError(f"layout must be 'auto', 'layered' or 'radial', got {layout!r}")
    return layout


def tree_size(problem: Problem, max_leaves: int, layout: str) -> tuple[float, float]:
    root, leaves = display_tree(problem, max_leaves)
    if tree_layout(layout, len(leaves)) == "radial":
        return RADIAL_IN, RADIAL_IN
    depth = max(d.depth for d in walk(root))
    return WIDTH_IN, max(4.0, 1.6 + 1.25 * depth)


def place(all_nodes: list[DNode], leaves: list[DNode]) -> None:
    """Leaves evenly in depth-first order, tasks at the middle of their children."""
    for i, leaf in enumerate(leaves):
        leaf.x = float(i)
    for d in reversed(all_nodes):
        if not d.is_rim:
            d.x = (d.children[0].x + d.children[-1].x) / 2


def neighbour_gaps(all_nodes: list[DNode]) -> dict[int, float]:
    """node id -> distance to its nearest drawn neighbour on its level, in leaves (labels of
    leaves and of tasks sit on different sides of a level, so they are apart)."""
    gap: dict[int, float] = {}
    by_depth: dict[tuple[int, bool], list[DNode]] = {}
    for d in all_nodes:
        by_depth.setdefault((d.depth, d.is_rim), []).append(d)
    for level in by_depth.values():
        level.sort(key=lambda d: d.x)
        for n1, n2 in zip(level, level[1:]):
            g = n2.x - n1.x
            gap[id(n1)] = min(gap.get(id(n1), math.inf), g)
            gap[id(n2)] = min(gap.get(id(n2), math.inf), g)
    return gap
