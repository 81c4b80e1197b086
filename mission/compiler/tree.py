"""The task tree: nodes in build order, and whether the robots present can complete it.

A branch that no robot present can do is never chosen: a warning; a mission whose root
cannot be completed at all is an error naming the actions nobody can do, and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import qaf as qaf_registry
from ..model import MissionFile, TreeNode
from ..qaf import QAF
from .actions import Actions
from .checks import Checker


@dataclass
class Node:
    """A tree node: a task (``qaf`` set) or a leaf (``action`` >= 0)."""

    index: int
    id: str
    qaf: QAF | None
    children: list[int]
    action: int = -1
    parent: int = -1
    #: action indices in this subtree, in tree order
    actions: list[int] = field(default_factory=list)

    @property
    def is_leaf(self) -> bool:
        return self.action >= 0


@dataclass
class Tree:
    nodes: list[Node]
    index: dict[str, int]
    #: for each action, the leaf node holding it
    leaf_of: np.ndarray
    root: int


def compile_tree(mf: MissionFile, acts: Actions, ck: Checker) -> Tree:
    """Nodes parent-first (children after their parent); unknown or repeated names are
    problems, and so is an action that is not in the tree."""
    tree = Tree([], {}, np.full(len(acts.ids), -1, np.int32), -1)
    if mf.tree is None:  # the tree did not parse: its problems are reported already
        return tree
    tree.root = _build(mf.tree, "tree", -1, tree, acts, ck)
    for name, k in acts.index.items():
        if tree.leaf_of[k] < 0:
            ck.add(f"actions({name})", "action is not in the tree")
    return tree


def _build(tn: TreeNode, path: str, parent: int, tree: Tree, acts: Actions,
           ck: Checker) -> int:
    nodes, idx = tree.nodes, len(tree.nodes)
    if tn.is_leaf:
        name = str(tn.action)
        k = acts.index.get(name, -1)
        if k < 0:
            if name not in ck.broken.actions:
                ck.add(f"{path}", f"unknown action {name!r}")
        elif tree.leaf_of[k] >= 0:
            ck.add(f"{path}", f"action {name!r} appears more than once in the tree")
            k = -1
        node = Node(idx, name, None, [], action=k, parent=parent)
        nodes.append(node)
        if k >= 0:
            tree.leaf_of[k] = idx
            node.actions = [k]
        return idx
    tid = str(tn.id)
    if tid in tree.index:
        ck.add(f"{path}({tid})", f"duplicate task id {tid!r}")
    elif tid in acts.index:
        ck.add(f"{path}({tid})", f"task id {tid!r} is also an action id")
    try:
        q = qaf_registry.get(str(tn.q))
    except KeyError:
        ck.add(f"{path}({tid}).q", f"unknown quality accumulation function {tn.q!r} "
               f"(known: {', '.join(qaf_registry.names())})")
        q = qaf_registry.get("AND")
    node = Node(idx, tid, q, [], parent=parent)
    nodes.append(node)
    tree.index.setdefault(tid, idx)
    for c, child in enumerate(tn.children or []):
        ci = _build(child, f"{path}.children[{c}]", idx, tree, acts, ck)
        node.children.append(ci)
        node.actions.extend(nodes[ci].actions)
    return idx


def check_completable(mf: MissionFile, tree: Tree, acts: Actions, ck: Checker) -> None:
    """Error if the robots present cannot complete the root; warn for each branch that can
    never be chosen (nobody present can do it)."""
    nodes = tree.nodes
    capable = acts.capable
    if not nodes or ck.issues or ck.partial:
        return
    feasible = _feasible(nodes, capable)
    if not feasible[tree.root]:
        missing: list[int] = []
        _why_infeasible(nodes, tree.root, feasible, missing)
        robots = ", ".join(f"{r.id} ({r.type})" for r in mf.robots)
        for k in missing:
            ck.add(f"actions({acts.ids[k]})",
                   f"no robot present can do it ({_who(mf, acts, k)}; robots: {robots})")
        ck.add(f"tree({nodes[tree.root].id})", "the robots present cannot complete the mission")
        return
    _warn_dead_branches(mf, tree, feasible, acts, ck)


def _warn_dead_branches(mf: MissionFile, tree: Tree, feasible: list[bool], acts: Actions,
                        ck: Checker) -> None:
    """One warning per branch that can never be chosen; branches dead for the same reason
    (the same robots listed, none present: a scenario without a robot type) in one."""
    nodes, capable = tree.nodes, acts.capable
    groups: dict[str, list[tuple[Node, list[int]]]] = {}
    for node in nodes:
        if node.parent >= 0 and not feasible[node.index] and feasible[node.parent]:
            nobody = [k for k in node.actions if not capable[k].any()]
            key = ", ".join(sorted({b for k in nobody for b in mf.actions[acts.pos[k]].by}))
            groups.setdefault(key, []).append((node, nobody))
    for key, dead in groups.items():
        if len(dead) == 1 or any(k for _, ks in dead for k in ks if _unreachable(acts, k)):
            for node, nobody in dead:
                parent = nodes[node.parent]
                assert parent.qaf is not None
                ck.warn(f"tree({parent.id})",
                        f"branch {node.id!r} of {parent.qaf.name} task {parent.id!r} can never "
                        "be chosen: no robot present can do "
                        + "; ".join(f"{acts.ids[k]} ({_who(mf, acts, k)})" for k in nobody))
            continue
        names = [node.id for node, _ in dead]
        shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
        ck.warn("tree", f"{len(dead)} branches can never be chosen ({shown}): no robot present "
                f"can do their actions (by: {key or 'nobody'})")


def _unreachable(acts: Actions, k: int) -> bool:
    return any(a == k for a, _ in acts.unreachable)


def _who(mf: MissionFile, acts: Actions, k: int) -> str:
    """Who the file lists for action k, and why those present cannot do it."""
    keys = ", ".join(sorted(mf.actions[acts.pos[k]].by)) or "nobody"
    why = [w for (a, _), w in sorted(acts.unreachable.items()) if a == k]
    return f"by: {keys}" + "".join(f"; {w}" for w in why)


def _feasible(nodes: list[Node], capable: np.ndarray) -> list[bool]:
    out = [False] * len(nodes)
    for node in reversed(nodes):  # children come after their parent in build order
        if node.is_leaf:
            out[node.index] = bool(capable[node.action].any())
        elif node.qaf is not None:
            possible = sum(out[c] for c in node.children)
            out[node.index] = node.qaf.feasible(len(node.children), possible)
    return out


def _why_infeasible(nodes: list[Node], i: int, feasible: list[bool], out: list[int]) -> None:
    node = nodes[i]
    if node.is_leaf:
        out.append(node.action)
        return
    for c in node.children:
        if not feasible[c]:
            _why_infeasible(nodes, c, feasible, out)
