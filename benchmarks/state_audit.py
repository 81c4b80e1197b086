"""The shape of the processes' state and control flow, counted from the source:
``python -m benchmarks.state_audit`` (reads files with ``ast``; imports nothing of the product).

What it prints, per process (the broker: ``agents/broker/``; the robot: ``agents/robot/``;
both with ``agents/retransmit.py`` and ``agents/loop.py``, which they share):

- fields: for each class, the attributes it holds itself (a dataclass's fields and every
  ``self.NAME =`` of its methods) and the fields reachable from one object of it: its own
  plus those of the parts it always holds (an attribute built from another class of the
  process, or a dataclass field of such a class). Attributes typed as such a class but
  set later (``self.execution: Supervision | None = None``) are listed as phase objects,
  not counted in the reachable figure;
- poll loops: ``while`` loops whose body (functions defined inside excepted) waits or reads
  the network: a call of ``poll``, ``drain``, ``sleep``, ``wait``, ``tick`` or of one of
  the names ``run_loop`` gives its ``look``/``wait`` (``reading``, ``pause``, ``look``);
- resend loops: poll loops that also send (a call whose name starts with ``send``,
  ``publish`` or is ``send``/``put``/``exec_control``);
- phase assignments: ``X.phase = ...`` outside ``__init__`` (and the ``__init__`` ones).

Issue 23's targets: at most 15 fields per part, one poll loop and one resend helper per
process, one place that assigns a phase per process. The figures are in
docs/architecture.md ("The processes' state, counted").
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ["agents/retransmit.py", "agents/loop.py"]
PROCESSES = {"broker": ["agents/broker"] + SHARED, "robot": ["agents/robot"] + SHARED}
WAITS = {"poll", "drain", "sleep", "wait", "tick", "reading", "pause", "look"}
SENDS = {"send", "put", "exec_control", "control"}
PERIODS = {"REPEAT_S", "REMIND_S", "every"}
LIMIT = 15


@dataclass
class Cls:
    name: str
    where: str
    fields: set[str] = field(default_factory=set)
    parts: dict[str, str] = field(default_factory=dict)
    phase_objects: dict[str, str] = field(default_factory=dict)
    methods: set[str] = field(default_factory=set)


def files(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        path = ROOT / p
        if path.is_dir():
            out += sorted(q for q in path.rglob("*.py") if "driver" not in q.parts)
        elif path.exists():
            out.append(path)
    return out


def _names(node: ast.AST | None) -> set[str]:
    """The class names an annotation or a call mentions."""
    if node is None:
        return set()
    out: set[str] = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Name):
            out.add(n.id)
        elif isinstance(n, ast.Attribute):
            out.add(n.attr)
        elif isinstance(n, ast.Constant) and isinstance(n.value, str):
            out |= _names(ast.parse(n.value, mode="eval")) if n.value.isidentifier() else set()
    return out


def _built(value: ast.AST | None) -> str | None:
    """``Name(...)`` or ``field(default_factory=Name)``: the class built, else None."""
    if isinstance(value, ast.Call):
        f = value.func
        if isinstance(f, ast.Name) and f.id == "field":
            for kw in value.keywords:
                if kw.arg == "default_factory" and isinstance(kw.value, ast.Name):
                    return kw.value.id
                if kw.arg == "default_factory" and isinstance(kw.value, ast.Lambda):
                    return _built(kw.value.body)
            return None
        if isinstance(f, ast.Name):
            return f.id
        if isinstance(f, ast.Attribute):
            return f.attr
    return None


def classes(paths: list[str]) -> dict[str, Cls]:
    found: dict[str, Cls] = {}
    raw: list[tuple[Cls, str, ast.AST | None, ast.AST | None]] = []
    for path in files(paths):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.ClassDef):
                continue
            c = Cls(node.name, f"{path.relative_to(ROOT)}:{node.lineno}")
            is_dc = any("dataclass" in ast.unparse(d) for d in node.decorator_list)
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    c.methods.add(item.name)
                elif is_dc and isinstance(item, ast.AnnAssign) and \
                        isinstance(item.target, ast.Name) and \
                        "ClassVar" not in ast.unparse(item.annotation):
                    c.fields.add(item.target.id)
                    raw.append((c, item.target.id, item.annotation, item.value))
            for fn in node.body:
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for n in ast.walk(fn):
                    targets: list[tuple[ast.AST, ast.AST | None, ast.AST | None]] = []
                    if isinstance(n, ast.Assign):
                        for one in n.targets:
                            elts = one.elts if isinstance(one, ast.Tuple) else [one]
                            targets += [(e, None, n.value if len(elts) == 1 else None)
                                        for e in elts]
                    elif isinstance(n, ast.AnnAssign):
                        targets.append((n.target, n.annotation, n.value))
                    for t, ann, value in targets:
                        if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) \
                                and t.value.id == "self":
                            c.fields.add(t.attr)
                            if fn.name == "__init__":
                                raw.append((c, t.attr, ann, value))
            c.fields -= c.methods
            found[c.name] = c
    for c, name, ann, value in raw:
        built = _built(value)
        if built in found and built != c.name:
            c.parts[name] = built
        else:
            typed = [t for t in _names(ann) if t in found and t != c.name]
            if typed:
                c.phase_objects[name] = typed[0]
    return found


def reachable(c: Cls, found: dict[str, Cls], seen: frozenset[str] = frozenset()) -> int:
    n = len(c.fields)
    for part in c.parts.values():
        if part not in seen:
            n += reachable(found[part], found, seen | {c.name})
    return n


def _calls(body: list[ast.stmt]) -> set[str]:
    out: set[str] = set()
    stack: list[ast.AST] = list(body)
    while stack:
        n = stack.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(n, ast.Call):
            f = n.func
            out.add(f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute)
                    else "")
        stack.extend(ast.iter_child_nodes(n))
    return out


def _sends(calls: set[str]) -> bool:
    return bool(calls & SENDS) or any(c.startswith(("send", "publish")) for c in calls)


def loops(paths: list[str]) -> tuple[list[str], list[str]]:
    """The poll loops, and the places that send again on a clock: a poll loop that sends,
    or a function that sends and reads a period (``REPEAT_S``, ``REMIND_S``, ``every``)."""
    polls, resends = [], []
    for path in files(paths):
        if path.name == "worker.py":  # the search thread's own loop, not the process's
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.While) and _calls(node.body) & WAITS:
                polls.append(where)
                if _sends(_calls(node.body)):
                    resends.append(where)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                names = {n.id if isinstance(n, ast.Name) else n.attr
                         for n in ast.walk(node) if isinstance(n, (ast.Name, ast.Attribute))}
                if names & PERIODS and _sends(_calls(node.body)):
                    resends.append(f"{where} {node.name}")
    return polls, resends


def phase_assignments(paths: list[str]) -> tuple[list[str], list[str]]:
    places: list[str] = []
    inits: list[str] = []
    for path in files(paths):
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for n in ast.walk(fn):
                targets: list[ast.expr] = n.targets if isinstance(n, ast.Assign) else \
                    [n.target] if isinstance(n, ast.AnnAssign) else []
                for t in targets:
                    for e in t.elts if isinstance(t, ast.Tuple) else [t]:
                        if isinstance(e, ast.Attribute) and e.attr == "phase":
                            where = f"{path.relative_to(ROOT)}:{e.lineno}"
                            (inits if fn.name == "__init__" else places).append(where)
    return sorted(set(places)), sorted(set(inits))


def _used(process: list[str]) -> list[str]:
    """The process's own folder, and the shared modules it imports."""
    own = [p for p in process if p not in SHARED]
    text = "".join(f.read_text() for f in files(own))
    shared = [p for p in SHARED if Path(p).stem in text]
    if any(p.endswith("retransmit.py") for p in shared):  # it runs on agents.loop
        shared = list(dict.fromkeys(shared + ["agents/loop.py"]))
    return own + shared


def report(process: str, paths: list[str], top: int = 6) -> bool:
    paths = _used(paths)
    found = classes(paths)
    rows = sorted(found.values(), key=lambda c: -reachable(c, found))
    print(f"## {process}")
    over = [c for c in found.values() if len(c.fields) > LIMIT]
    print(f"fields (own / reachable from one object; parts; phase objects), the {top} largest:")
    for c in rows[:top]:
        parts = ", ".join(f"{a}: {p}" for a, p in sorted(c.parts.items())) or "-"
        phases = ", ".join(f"{a}: {p}" for a, p in sorted(c.phase_objects.items())) or "-"
        print(f"  {c.name} ({c.where}): {len(c.fields)} / {reachable(c, found)}; "
              f"parts {parts}; phase objects {phases}")
    print(f"  parts over {LIMIT} own fields: "
          + (", ".join(f"{c.name} {len(c.fields)}" for c in over) or "none"))
    polls, resends = loops(paths)
    print(f"poll loops: {len(polls)} ({', '.join(polls)})")
    print(f"resends on a clock: {len(resends)} ({', '.join(resends)})")
    places, inits = phase_assignments(paths)
    print(f"phase assigned: {len(places)} ({', '.join(places)}); in __init__: {len(inits)}")
    return not over and len(polls) <= 1 and len(resends) <= 1 and len(places) <= 1


def main() -> int:
    ok = [report(p, paths) for p, paths in PROCESSES.items()]
    print("targets met" if all(ok) else "targets not met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
