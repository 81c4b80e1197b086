"""What every picture shares: sizes, colours, the scenario's :class:`Style`, new Axes.

matplotlib is imported inside the functions, never at module import.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Union

from ..plan import Plan

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ..problem import Problem

#: Figures are about 10 inches wide: at this DPI a saved PNG is about 1600 px wide.
DPI = 160
WIDTH_IN = 10.0
#: a radial tree leaves its corners empty, which a saved PNG crops: start it larger
RADIAL_IN = 12.5
EPS = 1e-9

PALETTE = (
    "#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948", "#b07aa1",
    "#ff9da7", "#9c755f", "#bab0ac", "#1f77b4", "#8c564b",
)
TRAVEL = "#9a9a9a"
WAIT = "#6b6b6b"
UNCHOSEN = "#d0d0d0"
CHOSEN = "#202020"

#: a trailing "(...)" of an id: the greenhouse's plant, "o_B(0.1.0)" -> "(0.1.0)"
SUFFIX = re.compile(r"^(.*?)(\([^()]*\))$")

ColorBy = Union[str, Callable[[str], str]]
PlanLike = Union[Plan, Mapping[str, Any]]


@dataclass(frozen=True)
class Style:
    """How a scenario wants its pictures: action kinds and their colours, the word for what
    occupies a location. A scenario passes it in (``style=``), or puts :meth:`to_meta` under
    its mission's ``meta.plot`` so that every picture of the mission (the broker's too)
    finds it (:meth:`of`).

    ``kinds``: ``(label, regular expression on the action id, colour)`` in legend order.
    """

    kinds: tuple[tuple[str, str, str], ...] = ()
    palette: tuple[str, ...] = PALETTE
    item: str = "items"

    def kind_of(self, action_id: str) -> str | None:
        for label, pattern, _ in self.kinds:
            if re.match(pattern, action_id):
                return label
        return None

    def to_meta(self) -> dict[str, Any]:
        return {"kinds": [{"label": lab, "match": pat, "colour": col}
                          for lab, pat, col in self.kinds], "item": self.item}

    @classmethod
    def from_meta(cls, meta: Any) -> Style:
        """The style a mission's ``meta.plot`` describes (the default for anything else)."""
        if not isinstance(meta, Mapping):
            return cls()
        kinds = []
        for k in meta.get("kinds") or []:
            if isinstance(k, Mapping) and all(isinstance(k.get(f), str)
                                              for f in ("label", "match", "colour")):
                try:
                    re.compile(k["match"])
                except re.error:
                    continue
                kinds.append((k["label"], k["match"], k["colour"]))
        item = meta.get("item")
        return cls(tuple(kinds), item=item if isinstance(item, str) else "items")

    @classmethod
    def of(cls, problem: Problem, style: Style | None = None) -> Style:
        """``style`` if given, else the mission's own (``meta.plot``), else the default."""
        if style is not None:
            return style
        meta = getattr(problem.mission, "meta", None) or {}
        return cls.from_meta(meta.get("plot") if isinstance(meta, Mapping) else None)


def as_plan(plan: PlanLike) -> Plan:
    """A :class:`Plan`; a dict may be partial (a hand-made plan, a front point)."""
    if isinstance(plan, Plan):
        return plan
    base: dict[str, Any] = {"mission": "", "makespan_s": 0.0, "cost_kj": 0.0, "schedules": {}}
    return Plan.from_json({**base, **dict(plan)})


def new_axes(figsize: tuple[float, float]) -> Axes:
    """A fresh Axes: on a pyplot figure if the caller uses pyplot, else on a bare Figure."""
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize)
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig.add_subplot()


def plain_frame(ax: Axes) -> None:
    """Light grid under the data, no top and right spines."""
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)


def robot_type(problem: Problem | None, rid: str) -> str:
    if problem is not None and rid in problem.robot_index:
        return problem.robot_types[problem.robot_index[rid]]
    return ""


def _top_task(problem: Problem, aid: str) -> str:
    """The id of the root's child whose subtree holds the action."""
    k = problem.action_index.get(aid)
    if k is None:
        return "other"
    i = int(problem.leaf_of[k])
    while i >= 0 and problem.nodes[i].parent != problem.root and problem.nodes[i].parent >= 0:
        i = problem.nodes[i].parent
    return problem.nodes[i].id if i >= 0 else "other"


def _kinds_by_style(ids: Sequence[str], style: Style) -> tuple[dict[str, str], dict[str, str]]:
    kinds = {a: style.kind_of(a) or "other" for a in ids}
    used = set(kinds.values())
    colours = {label: c for label, _, c in style.kinds if label in used}
    if "other" in used:
        colours["other"] = style.palette[-1]
    return kinds, colours


def _kinds_by_type(problem: Problem, plan: Plan | None) -> dict[str, str]:
    done_by = {e.action: rid for rid, e in plan.entries()} if plan is not None else {}
    kinds = {}
    for k, a in enumerate(problem.action_ids):
        rid = done_by.get(a)
        if rid is not None:
            kinds[a] = robot_type(problem, rid) or rid
        else:
            capable = problem.capable_robots(k)
            kinds[a] = problem.robot_types[int(capable[0])] if len(capable) else "nobody"
    return kinds


def action_kinds(
    problem: Problem, plan: PlanLike | None = None, color_by: ColorBy = "auto",
    style: Style | None = None,
) -> tuple[dict[str, str], dict[str, str]]:
    """How actions are coloured: (action id -> kind, kind -> colour in legend order).

    ``color_by``: ``"kind"`` (the style's action kinds, see :class:`Style`; the greenhouse's:
    o_/i_ UGV carry, prep/op/ready arm, l_/r_ mobile), ``"task"`` (the root's child holding
    the action), ``"type"`` (the type of the robot doing it in ``plan``, else of the first
    robot able to), a callable from action id to a kind name, or ``"auto"``: kind when the
    style names a kind for every action, task when the root has 2..12 children, type
    otherwise.
    """
    st = Style.of(problem, style)
    ids = list(problem.action_ids)
    if color_by == "auto":
        if ids and st.kinds and all(st.kind_of(a) for a in ids):
            color_by = "kind"
        else:
            n_top = len(problem.nodes[problem.root].children) if problem.nodes else 0
            color_by = "task" if 2 <= n_top <= len(st.palette) else "type"
    if color_by == "kind":
        return _kinds_by_style(ids, st)
    if color_by == "task":
        kinds = {a: _top_task(problem, a) for a in ids}
    elif color_by == "type":
        kinds = _kinds_by_type(problem, None if plan is None else as_plan(plan))
    elif callable(color_by):
        kinds = {a: str(color_by(a)) for a in ids}
    else:
        raise ValueError(f"color_by must be 'auto', 'kind', 'task', 'type' or a callable, "
                         f"got {color_by!r}")
    order = list(dict.fromkeys(kinds[a] for a in ids))  # legend in first-appearance order
    colours = {kind: st.palette[i % len(st.palette)] for i, kind in enumerate(order)}
    return kinds, colours


def text_colour(hex_colour: str) -> str:
    from matplotlib.colors import to_rgb

    r, g, b = to_rgb(hex_colour)
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.55 else "white"


def px_per_unit(ax: Axes, span: float) -> float:
    """Approximate horizontal pixels (at DPI) per data unit when the x range is ``span``."""
    width_in = ax.bbox.width / ax.figure.dpi
    return width_in * DPI / max(span, EPS)


def text_px(text: str, fontsize: float) -> float:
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
