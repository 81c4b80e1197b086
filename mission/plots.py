"""Pictures of a plan: Gantt chart, Pareto front, task tree and workspace occupancy.

In PyVRP's style, every ``plot_*`` function draws on the ``ax`` it is given, or on a new
figure when ``ax`` is None, and returns the Axes. ``save_all`` writes the usual set of PNGs
(``mrplan`` commands and the broker call it).

matplotlib is imported inside the functions, never at module import, and no display is ever
needed: new figures are plain ``matplotlib.figure.Figure`` objects (rendered with Agg), unless
``matplotlib.pyplot`` is already in use by the caller (a notebook, a script), in which case
they are made with ``pyplot.subplots`` so that they show up there as usual.

Reading the Gantt chart: a robot leaves as soon as it has finished its previous action (or at
time 0), so the grey hatched bar (travel, ``travel_s``) follows the previous finish, and the
dotted line after it is the time it waits at the action's place (for a predecessor on another
robot, typically) until ``start_s``.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from .problem import Problem

__all__ = [
    "DPI",
    "action_kinds",
    "plot_gantt",
    "plot_front",
    "plot_tree",
    "plot_occupancy",
    "occupancy",
    "save_all",
]

#: Figures are about 10 inches wide: at this DPI a saved PNG is about 1600 px wide.
DPI = 160
_WIDTH_IN = 10.0
#: a radial tree leaves its corners empty, which a saved PNG crops: start it larger
_RADIAL_IN = 12.5
_EPS = 1e-9

#: Greenhouse action kinds: (label, pattern on the action id, colour), in legend order.
_GREENHOUSE_KINDS: tuple[tuple[str, str, str], ...] = (
    ("UGV carry out (o_)", r"^o_[A-Z]+\(", "#1f77b4"),
    ("UGV carry back (i_)", r"^i_[A-Z]+\(", "#7fb8e6"),
    ("arm prep", r"^[A-Z]+_prep\(", "#fdb863"),
    ("arm operate", r"^[A-Z]+\(", "#e66101"),
    ("arm ready", r"^[A-Z]+_ready\(", "#8c2d04"),
    ("mobile left (l_)", r"^l_[A-Z]+\(", "#1a9641"),
    ("mobile right (r_)", r"^r_[A-Z]+\(", "#a6d96a"),
)
_GREENHOUSE_RE = [(label, re.compile(pat), colour) for label, pat, colour in _GREENHOUSE_KINDS]
_PALETTE = (
    "#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948", "#b07aa1",
    "#ff9da7", "#9c755f", "#bab0ac", "#1f77b4", "#8c564b",
)
_TRAVEL = "#9a9a9a"
_WAIT = "#6b6b6b"
_UNCHOSEN = "#d0d0d0"
_CHOSEN = "#202020"
#: Tree node markers by quality accumulation function (others: "P").
_QAF_MARKER = {"AND": "s", "XOR": "D", "OR": "^", "SEQ": ">"}

#: a trailing "(...)" of an id: the greenhouse's plant, "o_B(0.1.0)" -> "(0.1.0)"
_SUFFIX = re.compile(r"^(.*?)(\([^()]*\))$")

ColorBy = Union[str, Callable[[str], str]]
Predicate = Union[str, Callable[[str], bool], None]


# --------------------------------------------------------------------------- helpers


def _new_axes(figsize: tuple[float, float]) -> Axes:
    """A fresh Axes: on a pyplot figure if the caller uses pyplot, else on a bare Figure."""
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize)
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig.add_subplot()


def _mission_label(plan: Mapping[str, Any]) -> str:
    return str(plan.get("mission_id") or plan.get("mission") or "plan")


def _robot_type(problem: Problem | None, rid: str) -> str:
    if problem is not None and rid in problem.robot_index:
        return problem.robot_types[problem.robot_index[rid]]
    return ""


def _entries(plan: Mapping[str, Any]) -> Iterable[tuple[str, dict[str, Any]]]:
    for rid, entries in (plan.get("schedules") or {}).items():
        for e in entries:
            yield rid, e


def _is_greenhouse(action_ids: Iterable[str]) -> bool:
    ids = list(action_ids)
    return bool(ids) and all(any(rx.match(a) for _, rx, _ in _GREENHOUSE_RE) for a in ids)


def _greenhouse_kind(aid: str) -> str:
    for label, rx, _ in _GREENHOUSE_RE:
        if rx.match(aid):
            return label
    return "other"


def _top_task(problem: Problem, aid: str) -> str:
    """The id of the root's child whose subtree holds the action."""
    k = problem.action_index.get(aid)
    if k is None:
        return "other"
    i = int(problem.leaf_of[k])
    while i >= 0 and problem.nodes[i].parent != problem.root and problem.nodes[i].parent >= 0:
        i = problem.nodes[i].parent
    return problem.nodes[i].id if i >= 0 else "other"


def action_kinds(
    problem: Problem, plan: Mapping[str, Any] | None = None, color_by: ColorBy = "auto"
) -> tuple[dict[str, str], dict[str, str]]:
    """How actions are coloured: (action id -> kind, kind -> colour in legend order).

    ``color_by``: ``"kind"`` (the greenhouse's action families: o_/i_ UGV carry, prep/op/ready
    arm, l_/r_ mobile), ``"task"`` (the root's child holding the action), ``"type"`` (the type
    of the robot doing it in ``plan``, else of the first robot able to), a callable from action
    id to a kind name, or ``"auto"``: kind for a greenhouse, task when the root has 2..12
    children, type otherwise.
    """
    ids = list(problem.action_ids)
    if color_by == "auto":
        if _is_greenhouse(ids):
            color_by = "kind"
        else:
            n_top = len(problem.nodes[problem.root].children) if problem.nodes else 0
            color_by = "task" if 2 <= n_top <= len(_PALETTE) else "type"
    kinds: dict[str, str] = {}
    colours: dict[str, str] = {}
    if color_by == "kind":
        for a in ids:
            kinds[a] = _greenhouse_kind(a)
        used = set(kinds.values())
        colours = {label: c for label, _, c in _GREENHOUSE_KINDS if label in used}
        if "other" in used:
            colours["other"] = _PALETTE[-1]
        return kinds, colours
    if color_by == "task":
        for a in ids:
            kinds[a] = _top_task(problem, a)
    elif color_by == "type":
        done_by = {e["action"]: rid for rid, e in _entries(plan or {})}
        for k, a in enumerate(ids):
            rid = done_by.get(a)
            if rid is not None:
                kinds[a] = _robot_type(problem, rid) or rid
            else:
                capable = problem.capable_robots(k)
                kinds[a] = problem.robot_types[int(capable[0])] if len(capable) else "nobody"
    elif callable(color_by):
        for a in ids:
            kinds[a] = str(color_by(a))
    else:
        raise ValueError(f"color_by must be 'auto', 'kind', 'task', 'type' or a callable, "
                         f"got {color_by!r}")
    order: list[str] = []
    for a in ids:  # legend in first-appearance order
        if kinds[a] not in order:
            order.append(kinds[a])
    colours = {kind: _PALETTE[i % len(_PALETTE)] for i, kind in enumerate(order)}
    return kinds, colours


def _text_colour(hex_colour: str) -> str:
    from matplotlib.colors import to_rgb

    r, g, b = to_rgb(hex_colour)
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.55 else "white"


def _px_per_unit(ax: Axes, span: float) -> float:
    """Approximate horizontal pixels (at DPI) per data unit when the x range is ``span``."""
    width_in = ax.bbox.width / ax.figure.dpi
    return width_in * DPI / max(span, _EPS)


# --------------------------------------------------------------------------- gantt


def _text_px(text: str, fontsize: float) -> float:
    """Rough width in pixels (at DPI) of ``text`` in matplotlib's default DejaVu Sans."""
    em = 0.0
    for ch in text:
        if ch in ".,:;'|!il()[]j":
            em += 0.32
        elif ch in "-_ frt":
            em += 0.42
        elif ch.isupper() or ch in "mw":
            em += 0.72
        else:
            em += 0.61
    return em * fontsize * DPI / 72


def _bar_label(aid: str, width_px: float, fontsize: float) -> str | None:
    """The action id if it fits in the bar, else its ``(...)`` part (the greenhouse's plant:
    the colour already tells the kind), else nothing."""
    m = _SUFFIX.match(aid)
    for text in (aid, m.group(2)[1:-1] if m else ""):
        if text and width_px > _text_px(text, fontsize) + 4:
            return text
    return None


def _gantt_size(n_rows: int) -> tuple[float, float]:
    return _WIDTH_IN, max(3.2, 1.9 + 0.62 * n_rows)


def plot_gantt(
    problem: Problem,
    plan: Mapping[str, Any],
    ax: Axes | None = None,
    *,
    color_by: ColorBy = "auto",
    arrows: bool | None = None,
    labels: bool | None = None,
    legend: bool = True,
) -> Axes:
    """One row per robot (id and type), a bar per action from ``start_s`` to ``finish_s``
    coloured by kind (see :func:`action_kinds`), the travel before it as a thin grey hatched
    bar right after the previous finish, and the wait from arrival to ``start_s`` as a dotted
    line. A robot with an ``end`` shows its final drive there.

    ``arrows``: precedence arrows between actions on different robots (default: when the plan
    has fewer than 40 actions). ``labels``: action ids inside the bars wide enough to hold them
    (default: on).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    schedules: dict[str, list[dict[str, Any]]] = dict(plan.get("schedules") or {})
    robots = [r for r in problem.robot_ids if r in schedules]
    robots += [r for r in schedules if r not in robots]
    robots += [r for r in problem.robot_ids if r not in robots]
    n_actions = sum(len(v) for v in schedules.values())
    if ax is None:
        ax = _new_axes(_gantt_size(len(robots)))
    kinds, colours = action_kinds(problem, plan, color_by)
    makespan = float(plan.get("makespan_s") or 0.0)
    horizon = max([makespan] + [float(e["finish_s"]) for _, e in _entries(plan)] + [1.0])
    px = _px_per_unit(ax, horizon * 1.02)
    show_labels = True if labels is None else labels
    fontsize = 6.5 if n_actions > 40 else 8

    where: dict[str, tuple[int, float, float]] = {}  # action -> (row, start, finish)
    h = 0.62
    used_kinds: set[str] = set()
    any_travel = any_wait = False
    for row, rid in enumerate(robots):
        t_prev = 0.0
        last_to = -1
        r_index = problem.robot_index.get(rid, -1)
        for e in sorted(schedules.get(rid, []), key=lambda x: float(x["start_s"])):
            aid = str(e["action"])
            s, f = float(e["start_s"]), float(e["finish_s"])
            travel = max(0.0, float(e.get("travel_s") or 0.0))
            t_arrive = min(s, t_prev + travel)
            if travel > _EPS:
                any_travel = True
                ax.broken_barh([(t_arrive - travel, travel)], (row - 0.14, 0.28),
                               facecolors="#e6e6e6", edgecolors=_TRAVEL, hatch="////",
                               linewidth=0.5, zorder=2)
            if s - t_arrive > 1e-6:
                any_wait = True
                ax.plot([t_arrive, s], [row, row], color=_WAIT, lw=1.0, ls=(0, (1, 1.5)),
                        zorder=1)
            kind = kinds.get(aid, "other")
            used_kinds.add(kind)
            colour = colours.get(kind, _PALETTE[-1])
            ax.broken_barh([(s, f - s)], (row - h / 2, h), facecolors=colour,
                           edgecolors="white", linewidth=0.4, zorder=3)
            text = _bar_label(aid, (f - s) * px, fontsize) if show_labels else None
            if text:
                ax.text((s + f) / 2, row, text, ha="center", va="center", fontsize=fontsize,
                        color=_text_colour(colour), zorder=4, clip_on=True)
            where[aid] = (row, s, f)
            t_prev = f
            k = problem.action_index.get(aid)
            if k is not None:
                last_to = int(problem.to[k])
        if 0 <= r_index and problem.end[r_index] >= 0 and last_to >= 0:
            back = problem.travel_time(r_index, last_to, int(problem.end[r_index]))
            if 0 < back < math.inf:
                any_travel = True
                ax.broken_barh([(t_prev, back)], (row - 0.14, 0.28), facecolors="#e6e6e6",
                               edgecolors=_TRAVEL, hatch="////", linewidth=0.5, zorder=2)

    draw_arrows = n_actions < 40 if arrows is None else arrows
    n_arrows = 0
    if draw_arrows:
        for aid, (ra, _, fa) in where.items():
            k = problem.action_index.get(aid)
            if k is None:
                continue
            for b in problem.succs(k):
                bid = problem.action_ids[int(b)]
                if bid not in where or where[bid][0] == ra:
                    continue
                rb, sb, _ = where[bid]
                ax.annotate("", xy=(sb, rb - h / 2 if rb > ra else rb + h / 2),
                            xytext=(fa, ra + h / 2 if rb > ra else ra - h / 2),
                            arrowprops={"arrowstyle": "-|>", "color": "#444444", "lw": 0.7,
                                        "alpha": 0.7, "shrinkA": 0, "shrinkB": 0},
                            zorder=5)
                n_arrows += 1

    if makespan > 0:
        ax.axvline(makespan, color="#b2182b", lw=1.0, ls="--", zorder=0)
    ax.set_yticks(range(len(robots)))
    ax.set_yticklabels([f"{r}\n{_robot_type(problem, r)}".strip() for r in robots],
                       fontsize=8.5)
    ax.set_ylim(len(robots) - 0.5, -0.5)
    ax.set_xlim(0, horizon * 1.02)
    ax.set_xlabel("time (s)")
    ax.grid(axis="x", color="#e0e0e0", lw=0.6, zorder=0)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    cost = plan.get("cost_kj")
    title = f"{_mission_label(plan)}: makespan {makespan:.1f} s"
    if cost is not None:
        title += f", cost {float(cost):.2f} kJ"
    title += f", {n_actions} actions"
    if plan.get("solver"):
        title += f" ({plan['solver']})"
    ax.set_title(title, fontsize=11)

    if legend:
        handles: list[Any] = [Patch(facecolor=c, label=k) for k, c in colours.items()
                              if k in used_kinds]
        if any_travel:
            handles.append(Patch(facecolor="#e6e6e6", edgecolor=_TRAVEL, hatch="////",
                                 label="travel"))
        if any_wait:
            handles.append(Line2D([], [], color=_WAIT, lw=1.0, ls=(0, (1, 1.5)),
                                  label="waiting"))
        if n_arrows:
            handles.append(Line2D([], [], color="#444444", lw=0.7, marker=">",
                                  markersize=4, label="precedence"))
        if makespan > 0:
            handles.append(Line2D([], [], color="#b2182b", lw=1.0, ls="--", label="makespan"))
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                  ncol=min(len(handles), 6), frameon=False, fontsize=8,
                  handlelength=1.6, columnspacing=1.4)
    return ax


# --------------------------------------------------------------------------- front


def plot_front(
    plan: Mapping[str, Any],
    ax: Axes | None = None,
    others: Sequence[tuple[str, float, float] | tuple[str, Mapping[str, Any]]] | None = None,
) -> Axes:
    """The Pareto front of the search (``plan["pareto_front"]``, makespan vs cost) as a
    staircase, with the chosen plan highlighted; ``others`` overlays more plans, each
    ``(label, makespan_s, cost_kj)`` or ``(label, plan_dict)`` (greedy, CP-SAT...)."""
    if ax is None:
        ax = _new_axes((_WIDTH_IN, 6.0))
    front = sorted((float(p["makespan_s"]), float(p["cost_kj"]))
                   for p in plan.get("pareto_front") or [])
    if front:
        xs = [m for m, _ in front]
        ys = [c for _, c in front]
        ax.step(xs, ys, where="post", color="#4e79a7", lw=1.0, alpha=0.6, zorder=2)
        ax.scatter(xs, ys, s=28, color="#4e79a7", edgecolor="white", linewidth=0.5,
                   zorder=3, label=f"Pareto front ({len(front)} plan{'s' if len(front) != 1 else ''})")
    m, c = plan.get("makespan_s"), plan.get("cost_kj")
    if m is not None and c is not None:
        crit = plan.get("criteria") or {}
        weights = ", ".join(f"{k} {float(v):g}" for k, v in crit.items())
        label = "chosen plan" + (f" (weights: {weights})" if weights else "")
        ax.scatter([float(m)], [float(c)], s=220, marker="*", color="#d62728",
                   edgecolor="black", linewidth=0.6, zorder=5, label=label)
        ax.annotate(f"{float(m):.0f} s, {float(c):.1f} kJ", (float(m), float(c)),
                    xytext=(10, 8), textcoords="offset points", fontsize=8.5, color="#d62728")
    markers = ["o", "s", "^", "D", "v", "P", "X"]
    for i, item in enumerate(others or []):
        if len(item) == 2:
            label, other = item  # type: ignore[misc]
            om, oc = float(other["makespan_s"]), float(other["cost_kj"])  # type: ignore[index]
        else:
            label, om, oc = item  # type: ignore[misc]
            om, oc = float(om), float(oc)
        colour = _PALETTE[(i + 1) % len(_PALETTE)]
        ax.scatter([om], [oc], s=70, marker=markers[i % len(markers)], color=colour,
                   edgecolor="black", linewidth=0.5, zorder=4, label=str(label))
        ax.annotate(str(label), (om, oc), xytext=(7, -12), textcoords="offset points",
                    fontsize=8.5, color=colour)
    ax.set_xlabel("makespan (s)")
    ax.set_ylabel("cost (kJ)")
    ax.grid(color="#e6e6e6", lw=0.6)
    ax.set_axisbelow(True)
    ax.margins(0.08)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.set_title(f"{_mission_label(plan)}: makespan vs cost", fontsize=11)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8.5, frameon=False)
    return ax


# --------------------------------------------------------------------------- tree


class _DNode:
    """A node of the tree as drawn: a task, an action, or a task collapsed to a count."""

    __slots__ = ("index", "label", "qaf", "children", "actions", "collapsed", "depth",
                 "x", "y", "parent")

    def __init__(self, index: int, label: str, qaf: str | None, actions: list[int],
                 parent: _DNode | None) -> None:
        self.index = index
        self.label = label
        self.qaf = qaf
        self.children: list[_DNode] = []
        self.actions = actions
        self.collapsed = False
        self.depth: int = 0 if parent is None else parent.depth + 1
        self.x = 0.0
        self.y = 0.0
        self.parent = parent




def _short_label(label: str, parent_label: str | None) -> str:
    """Drop a trailing ``(...)`` that the parent's label ends with too: under
    ``plant(0.1.0)``, ``stationary(0.1.0)`` reads ``stationary`` and ``o_B(0.1.0)`` ``o_B``."""
    m = _SUFFIX.match(label)
    if m and parent_label and parent_label.endswith(m.group(2)) and m.group(1):
        return m.group(1)
    return label


def _display_tree(problem: Problem, max_leaves: int) -> tuple[_DNode, list[_DNode]]:
    nodes = problem.nodes

    def build(i: int, parent: _DNode | None) -> _DNode:
        n = nodes[i]
        parent_id = nodes[n.parent].id if n.parent >= 0 else None
        d = _DNode(i, _short_label(n.id, parent_id), None if n.qaf is None else n.qaf.name,
                   list(n.actions), parent)
        d.children = [build(c, d) for c in n.children]
        return d

    root = build(problem.root, None)

    def leaves(d: _DNode) -> list[_DNode]:
        if not d.children or d.collapsed:
            return [d]
        return [x for c in d.children for x in leaves(c)]

    out = leaves(root)
    while len(out) > max(1, max_leaves):
        # collapse every task all of whose drawn children are drawn leaves
        parents = {id(x.parent): x.parent for x in out if x.parent is not None}
        changed = False
        for p in parents.values():
            assert p is not None
            if all((not c.children or c.collapsed) for c in p.children):
                p.collapsed = True
                changed = True
        if not changed:
            break
        out = leaves(root)
    return root, out


def _walk(d: _DNode) -> Iterable[_DNode]:
    yield d
    if not d.collapsed:
        for c in d.children:
            yield from _walk(c)


def _tree_layout(layout: str, n_leaves: int) -> str:
    if layout == "auto":
        return "layered" if n_leaves <= 48 else "radial"
    if layout not in ("layered", "radial"):
        raise ValueError(f"layout must be 'auto', 'layered' or 'radial', got {layout!r}")
    return layout


def _tree_size(problem: Problem, max_leaves: int, layout: str) -> tuple[float, float]:
    root, leaves = _display_tree(problem, max_leaves)
    if _tree_layout(layout, len(leaves)) == "radial":
        return _RADIAL_IN, _RADIAL_IN
    depth = max(d.depth for d in _walk(root))
    return _WIDTH_IN, max(4.0, 1.6 + 1.25 * depth)


def plot_tree(
    problem: Problem,
    plan: Mapping[str, Any] | None,
    ax: Axes | None = None,
    max_leaves: int = 200,
    *,
    layout: str = "auto",
    color_by: ColorBy = "auto",
) -> Axes:
    """The task tree with the plan's choices marked: chosen tasks and edges dark, the branches
    left out light grey, chosen actions coloured as in the Gantt chart. Marker shape gives a
    task's QAF (AND square, XOR diamond, OR triangle, SEQ arrow), actions are dots.

    When the tree has more than ``max_leaves`` leaves, the tasks whose children are all
    leaves are drawn as one node with their action count (``5 actions``), repeatedly until
    it fits. ``layout``: ``"layered"`` (root on top; every node labelled with its QAF),
    ``"radial"`` (root in the centre, leaves on the rim), or ``"auto"``: layered up to 48
    drawn leaves, radial beyond. A label drops a ``(...)`` suffix its parent's label shares.
    """
    from matplotlib.lines import Line2D

    root, leaves = _display_tree(problem, max_leaves)
    chosen = set((plan or {}).get("actions") or [])
    chosen_idx = {problem.action_index[a] for a in chosen if a in problem.action_index}
    impossible = set(problem.impossible)
    kinds, colours = action_kinds(problem, plan, color_by)
    layout = _tree_layout(layout, len(leaves))
    all_nodes = list(_walk(root))
    depth = max(d.depth for d in all_nodes)
    if ax is None:
        ax = _new_axes(_tree_size(problem, max_leaves, layout))

    # positions: leaves evenly in depth-first order, tasks at the mean of their children
    n_leaves = len(leaves)
    for i, leaf in enumerate(leaves):
        leaf.x = float(i)
    for d in reversed(all_nodes):
        if d.children and not d.collapsed:
            d.x = (d.children[0].x + d.children[-1].x) / 2

    def xy(d: _DNode) -> tuple[float, float]:
        if layout == "radial":
            if d.depth == 0:
                return 0.0, 0.0
            a = 2 * math.pi * d.x / max(n_leaves, 1) + math.pi / 2
            return d.depth * math.cos(a), d.depth * math.sin(a)
        return d.x, -float(d.depth)

    def angle_deg(d: _DNode) -> float:
        return math.degrees(2 * math.pi * d.x / max(n_leaves, 1) + math.pi / 2)

    def is_chosen(d: _DNode) -> bool:
        return bool(chosen_idx.intersection(d.actions))

    # edges
    for d in all_nodes:
        if d.collapsed:
            continue
        x0, y0 = xy(d)
        for c in d.children:
            x1, y1 = xy(c)
            on = is_chosen(c)
            ax.plot([x0, x1], [y0, y1], color=_CHOSEN if on else _UNCHOSEN,
                    lw=1.1 if on else 0.7, zorder=1 if not on else 2, solid_capstyle="round")

    # nodes
    big = n_leaves > 48
    leaf_size = 14 if big else 40
    task_size = 22 if big else 70
    for d in all_nodes:
        x, y = xy(d)
        on = is_chosen(d)
        if not d.children:  # an action
            k = d.actions[0] if d.actions else -1
            aid = problem.action_ids[k] if k >= 0 else d.label
            if on:
                face = colours.get(kinds.get(aid, ""), _PALETTE[-1])
            else:
                face = "white"
            marker = "X" if k in impossible else "o"
            ax.scatter([x], [y], s=leaf_size, marker=marker, facecolor=face,
                       edgecolor=_CHOSEN if on else "#b0b0b0", linewidth=0.5, zorder=4)
        else:
            marker = _QAF_MARKER.get(d.qaf or "", "P")
            if d.collapsed:
                marker = "o"
            ax.scatter([x], [y], s=task_size * (1.5 if d.collapsed else 1), marker=marker,
                       facecolor=_CHOSEN if on else "white",
                       edgecolor=_CHOSEN if on else "#b0b0b0", linewidth=0.8, zorder=4)

    # labels
    if layout == "radial":
        lab_fs = 6.5 if n_leaves <= 160 else 5.0
    else:
        lab_fs = 8.0 if n_leaves <= 48 else 6.0
    slot_px = _px_per_unit(ax, n_leaves + 0.4)  # pixels between two neighbouring leaves
    gap: dict[int, float] = {}  # node -> distance to its nearest drawn neighbour, in leaves
    by_depth: dict[tuple[int, bool], list[_DNode]] = {}
    for d in all_nodes:  # labels of leaves and of tasks sit on different sides of a level
        by_depth.setdefault((d.depth, not d.children or d.collapsed), []).append(d)
    for level in by_depth.values():
        level.sort(key=lambda d: d.x)
        for n1, n2 in zip(level, level[1:]):
            g = n2.x - n1.x
            gap[id(n1)] = min(gap.get(id(n1), math.inf), g)
            gap[id(n2)] = min(gap.get(id(n2), math.inf), g)
    for d in all_nodes:
        on = is_chosen(d)
        colour = _CHOSEN if on else "#9a9a9a"
        text = d.label
        if d.collapsed:
            k = len(chosen_idx.intersection(d.actions))
            text = f"{d.label}: {len(d.actions)} actions"
            if 0 < k < len(d.actions):
                text += f" ({k} chosen)"
        x, y = xy(d)
        if layout == "layered":
            room = gap.get(id(d), math.inf) * slot_px
            if not d.children or d.collapsed:
                fits = _text_px(text, lab_fs) + 6 < room
                ax.text(x, y - 0.12, text, rotation=0 if fits else 90,
                        ha="center", va="top", fontsize=lab_fs, color=colour)
            else:
                qaf = d.qaf or ""
                fits = max(_text_px(text, lab_fs), _text_px(qaf, lab_fs)) + 6 < room
                ax.text(x, y + 0.13, f"{text}\n{qaf}" if fits else text,
                        rotation=0 if fits else 90, ha="center", va="bottom",
                        fontsize=lab_fs, color=colour, linespacing=1.0, zorder=6,
                        bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                              "edgecolor": "none", "alpha": 0.85})
        else:
            if d.depth == 0:
                import matplotlib.patheffects as pe

                t = ax.text(0, 0.1, f"{text} ({d.qaf})" if d.qaf else text, ha="center",
                            va="bottom",
                            fontsize=lab_fs + 2, color=colour, fontweight="bold", zorder=6)
                t.set_path_effects([pe.withStroke(linewidth=2.5, foreground="white")])
                continue
            a = angle_deg(d)
            if not d.children or d.collapsed:  # on the rim: outwards along the ray
                rad = math.radians(a)
                right = -90 <= ((a + 180) % 360) - 180 <= 90  # reads left to right
                ax.text(x + 0.06 * math.cos(rad), y + 0.06 * math.sin(rad), text,
                        rotation=a if right else a - 180, rotation_mode="anchor",
                        ha="left" if right else "right", va="center", fontsize=lab_fs,
                        color=colour, zorder=6)
                continue
            # a task: along its incoming edge, just beside it, near the node
            assert d.parent is not None
            x0, y0 = xy(d.parent)
            ex, ey = x - x0, y - y0
            theta = math.atan2(ey, ex)
            rot = math.degrees(theta)
            flipped = not -90 <= rot <= 90
            if flipped:  # keep the text upright
                rot += -180 if rot > 0 else 180
            # always on the counter-clockwise side of the edge, so neighbours never meet
            nx, ny = -math.sin(theta), math.cos(theta)
            t = ax.text(x0 + 0.62 * ex + 0.02 * nx, y0 + 0.62 * ey + 0.02 * ny, text,
                        rotation=rot, rotation_mode="anchor", ha="center",
                        va="top" if flipped else "bottom",
                        fontsize=lab_fs, color=colour, zorder=6)
            import matplotlib.patheffects as pe

            t.set_path_effects([pe.withStroke(linewidth=2.0, foreground="white")])

    ax.set_aspect("equal" if layout == "radial" else "auto")
    ax.axis("off")
    if layout == "radial":
        r = depth + 0.75
        ax.set_xlim(-r, r)
        ax.set_ylim(-r, r)
    else:
        ax.set_xlim(-0.7, n_leaves - 0.3)
        ax.set_ylim(-depth - (1.3 if n_leaves > 8 else 0.6), 0.8)

    n_chosen = len(chosen_idx)
    title = f"{_mission_label(plan or {'mission': problem.name})}: task tree, " \
            f"{len(problem.nodes)} nodes, {n_chosen} of {problem.n_actions} actions chosen"
    ax.set_title(title, fontsize=11)
    handles: list[Any] = []
    qafs = sorted({d.qaf for d in all_nodes if d.qaf and not d.collapsed})
    for q in qafs:
        handles.append(Line2D([], [], ls="", marker=_QAF_MARKER.get(q, "P"), color=_CHOSEN,
                              markersize=6, label=f"{q} task"))
    if any(d.collapsed for d in all_nodes):
        handles.append(Line2D([], [], ls="", marker="o", color=_CHOSEN, markersize=7,
                              label="collapsed task"))
    used = {kinds.get(problem.action_ids[d.actions[0]], "") for d in all_nodes
            if not d.children and d.actions and d.actions[0] in chosen_idx}
    for kind, kc in colours.items():
        if kind in used:
            handles.append(Line2D([], [], ls="", marker="o", markerfacecolor=kc,
                                  markeredgecolor=_CHOSEN, markersize=6, label=kind))
    handles.append(Line2D([], [], color=_CHOSEN, lw=1.1, label="chosen"))
    handles.append(Line2D([], [], color=_UNCHOSEN, lw=1.1, marker="o", markerfacecolor="white",
                          markeredgecolor="#b0b0b0", markersize=5, label="not chosen"))
    if impossible:
        handles.append(Line2D([], [], ls="", marker="X", markerfacecolor="white",
                              markeredgecolor="#b0b0b0", markersize=6,
                              label="no robot present can do it"))
    if layout == "radial":
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(-0.02, 1.0),
                  fontsize=7.5, frameon=False, ncol=1)
    else:  # above the tree: below it, the leaves' labels take as much room as they need
        ncol = min(len(handles), 6)
        ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0),
                  ncol=ncol, fontsize=7.5, frameon=False)
        ax.set_title(title, fontsize=11, pad=8 + 15 * math.ceil(len(handles) / ncol))
    return ax


# --------------------------------------------------------------------------- occupancy


def _predicate(p: Predicate, default: Callable[[str], bool]) -> Callable[[str], bool]:
    if p is None:
        return default
    if isinstance(p, str):
        prefix = p
        return lambda a: a.startswith(prefix)
    return p


def occupancy(
    problem: Problem,
    plan: Mapping[str, Any],
    location: str = "ws",
    *,
    enter: Predicate = None,
    leave: Predicate = None,
) -> list[tuple[float, int]]:
    """The number of items at ``location`` over time, as ``(time, count from then on)`` steps
    starting at (0, 0). An item arrives at the finish of an ``enter`` action and goes at the
    start of a ``leave`` action (at one instant, departures count first).

    ``enter`` / ``leave``: an action-id prefix, a predicate on the action id, or None: the
    actions that move a robot to ``location`` from elsewhere (enter) and away from it
    (leave) -- for the greenhouse workspace exactly the ``o_*`` deliveries and ``i_*``
    returns.
    """
    if location not in problem.loc_names:
        raise ValueError(f"unknown location {location!r}; known: "
                         f"{', '.join(n for n in problem.loc_names if not n.startswith('@'))}")
    loc = problem.loc_names.index(location)

    def moves_in(a: str) -> bool:
        k = problem.action_index.get(a)
        return k is not None and int(problem.to[k]) == loc and int(problem.at[k]) != loc

    def moves_out(a: str) -> bool:
        k = problem.action_index.get(a)
        return k is not None and int(problem.at[k]) == loc and int(problem.to[k]) != loc

    is_in = _predicate(enter, moves_in)
    is_out = _predicate(leave, moves_out)
    events: list[tuple[float, int]] = []
    for _, e in _entries(plan):
        a = str(e["action"])
        if is_in(a):
            events.append((float(e["finish_s"]), +1))
        if is_out(a):
            events.append((float(e["start_s"]), -1))
    events.sort()  # at one time, -1 sorts before +1
    steps: list[tuple[float, int]] = [(0.0, 0)]
    n = 0
    for t, d in events:
        n += d
        if abs(t - steps[-1][0]) <= _EPS:
            steps[-1] = (steps[-1][0], n)
        else:
            steps.append((t, n))
    return steps


def plot_occupancy(
    problem: Problem,
    plan: Mapping[str, Any],
    location: str = "ws",
    ax: Axes | None = None,
    *,
    enter: Predicate = None,
    leave: Predicate = None,
    capacity: float | None = None,
    item: str = "items",
) -> Axes:
    """How many items occupy ``location`` over time (see :func:`occupancy`) as a step plot,
    with a horizontal line at ``capacity`` when given and the time spent above it."""
    if ax is None:
        ax = _new_axes((_WIDTH_IN, 3.8))
    steps = occupancy(problem, plan, location, enter=enter, leave=leave)
    makespan = float(plan.get("makespan_s") or 0.0)
    end = max(makespan, steps[-1][0], 1.0)
    ts = [t for t, _ in steps] + [end]
    ns = [n for _, n in steps] + [steps[-1][1]]
    ax.fill_between(ts, ns, step="post", color="#4e79a7", alpha=0.25, lw=0, zorder=2)
    ax.step(ts, ns, where="post", color="#4e79a7", lw=1.4, zorder=3,
            label=f"{item} at {location}")
    peak = max(ns)
    title = f"{_mission_label(plan)}: {item} at {location} (peak {peak}"
    if capacity is not None:
        ax.axhline(capacity, color="#d62728", lw=1.2, ls="--", zorder=4,
                   label=f"capacity {capacity:g}")
        over = sum(t1 - t0 for (t0, n0), t1 in zip(steps, ts[1:]) if n0 > capacity)
        if over > 0:
            title += f", above capacity for {over:.0f} s"
            first = True
            for (t0, n0), t1 in zip(steps, ts[1:]):
                if n0 > capacity:
                    ax.axvspan(t0, t1, color="#d62728", alpha=0.08, lw=0, zorder=1,
                               label="above capacity" if first else None)
                    first = False
    title += ")"
    ax.set_title(title, fontsize=11)
    ax.set_xlim(0, end * 1.02)
    top = max(peak, capacity or 0)
    ax.set_ylim(0, top + 1)
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(item)
    ax.grid(color="#e6e6e6", lw=0.6)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.legend(loc="upper right", fontsize=8.5, frameon=False)
    return ax


# --------------------------------------------------------------------------- save_all


def _workspace_capacity(problem: Problem) -> float | None:
    """The greenhouse workspace's holders, for a greenhouse mission (shipped or generated)."""
    if not problem.name.startswith("greenhouse"):
        return None
    try:
        from scenarios.greenhouse import load_greenhouse_data

        return float(load_greenhouse_data()["workspace"]["holders"])
    except Exception:  # noqa: BLE001 - a picture without the line is still a picture
        return None


def save_all(
    problem: Problem,
    plan: Mapping[str, Any],
    out_dir: str | Path,
    *,
    dpi: int = DPI,
    others: Sequence[Any] | None = None,
    location: str = "ws",
) -> list[Path]:
    """Write gantt.png, front.png, tree.png (and occupancy.png when the mission has the
    location ``location``, the greenhouse workspace ``ws`` by default) to ``out_dir``;
    returns the paths written. Uses bare Figures: no pyplot state, no display."""
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def save(name: str, draw: Callable[[Any], Any], figsize: tuple[float, float]) -> None:
        fig = Figure(figsize=figsize)
        ax = fig.add_subplot()
        draw(ax)
        path = out / name
        fig.savefig(path, dpi=dpi, bbox_inches="tight", facecolor="white")
        paths.append(path)

    n_rob = len(set(problem.robot_ids) | set(plan.get("schedules") or {}))
    save("gantt.png", lambda ax: plot_gantt(problem, plan, ax), _gantt_size(n_rob))
    save("front.png", lambda ax: plot_front(plan, ax, others=others), (_WIDTH_IN, 6.0))
    save("tree.png", lambda ax: plot_tree(problem, plan, ax), _tree_size(problem, 200, "auto"))
    if location in problem.loc_names:
        cap = _workspace_capacity(problem) if location == "ws" else None
        item = "plants" if cap is not None else "items"
        save("occupancy.png",
             lambda ax: plot_occupancy(problem, plan, location, ax, capacity=cap, item=item),
             (_WIDTH_IN, 3.8))
    return paths
