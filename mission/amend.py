"""An operator's change to a mission being carried out (``mrplan amend``): tasks added, a
task cancelled. Works on mission dicts (the model's JSON); the caller compiles the result
(``compile_mission`` names every problem of a bad addition).

An addition is a mission fragment: ``tree`` (one task node or a list of them, added under the
root), ``actions``, and optionally ``precedence`` and ``locations``. The root must be an AND
or SEQ task for the new ones to be required; otherwise the root becomes an AND of the old
root and the new tasks. A cancellation removes the task (a subtree of the tree, by id) and
its actions; the root itself cannot be cancelled.
"""

from __future__ import annotations

import copy
from typing import Any

from .errors import Issue, MissionError

#: keys an addition may have
ADD_KEYS = ("tree", "actions", "precedence", "locations")


def _leaves(node: dict[str, Any]) -> list[str]:
    if "action" in node:
        return [node["action"]]
    return [a for c in node.get("children", []) for a in _leaves(c)]


def _shape(add: Any, where: str) -> list[Issue]:
    if not isinstance(add, dict):
        return [Issue(where, "an addition is a mapping with tree and actions")]
    issues = [Issue(f"{where}: {k}", f"unknown key (expected {', '.join(ADD_KEYS)})")
              for k in add if k not in ADD_KEYS]
    if "tree" not in add:
        issues.append(Issue(where, "no tree: the tasks to add"))
    if not isinstance(add.get("actions", []), list):
        issues.append(Issue(f"{where}: actions", "a list of actions"))
    if not isinstance(add.get("precedence", []), list):
        issues.append(Issue(f"{where}: precedence", "a list of [before, after] pairs"))
    if not isinstance(add.get("locations", {}), dict):
        issues.append(Issue(f"{where}: locations", "a mapping of names to places"))
    return issues


def add_tasks(mission: dict[str, Any], add: Any, where: str = "--add") -> dict[str, Any]:
    """The mission with the fragment ``add`` in it (MissionError naming every problem)."""
    issues = _shape(add, where)
    if issues:
        raise MissionError(issues)
    out = copy.deepcopy(mission)
    nodes = add["tree"] if isinstance(add["tree"], list) else [add["tree"]]
    ids = {a.get("id") for a in out.get("actions", []) if isinstance(a, dict)}
    clash = [a.get("id") for a in add.get("actions", []) if isinstance(a, dict)
             and a.get("id") in ids]
    if clash:
        raise MissionError([Issue(f"{where}: actions", f"{a!r} is already an action of the "
                                  "mission") for a in clash])
    root = out["tree"]
    if str(root.get("q", "")).upper() in ("AND", "SEQ") and "children" in root:
        root["children"] = [*root["children"], *copy.deepcopy(nodes)]
    else:
        out["tree"] = {"id": f"{root.get('id', 'mission')}+amended", "q": "AND",
                       "children": [root, *copy.deepcopy(nodes)]}
    out["actions"] = [*out.get("actions", []), *copy.deepcopy(add.get("actions", []))]
    if add.get("precedence"):
        out["precedence"] = [*out.get("precedence", []), *copy.deepcopy(add["precedence"])]
    if add.get("locations"):
        out["locations"] = {**out.get("locations", {}), **copy.deepcopy(add["locations"])}
    return out


def cancel_task(mission: dict[str, Any], task: str, where: str = "--cancel"
                ) -> tuple[dict[str, Any], list[str]]:
    """The mission without task ``task`` (a node id, or an action's id as a leaf) and the
    action ids cancelled with it."""
    out = copy.deepcopy(mission)
    root = out["tree"]
    if root.get("id") == task:
        raise MissionError([Issue(where, f"{task!r} is the whole mission")])
    gone: list[str] = []
    nodes: list[str] = []

    def ids(node: dict[str, Any]) -> None:
        nodes.append(str(node.get("id", node.get("action"))))
        for c in node.get("children", []):
            ids(c)

    def prune(node: dict[str, Any]) -> bool:
        """Remove the task below ``node``; whether it was found."""
        kids = node.get("children", [])
        for i, c in enumerate(kids):
            if c.get("id") == task or c.get("action") == task:
                gone.extend(_leaves(c))
                ids(c)
                del kids[i]
                return True
            if prune(c):
                return True
        return False

    if not prune(root):
        raise MissionError([Issue(where, f"no task {task!r} in the mission's tree")])
    cut = set(gone)
    still = set(_leaves(root))
    cut -= still  # an action used elsewhere in the tree stays
    out["actions"] = [a for a in out.get("actions", []) if a.get("id") not in cut]
    dead = cut | (set(nodes) - still)
    out["precedence"] = [p for p in out.get("precedence", [])
                         if not (set(map(str, p)) & dead)]
    return out, sorted(cut)
