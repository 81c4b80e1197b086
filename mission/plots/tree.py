"""The task tree with the plan's choices marked (layered or radial)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .common import (
    CHOSEN,
    UNCHOSEN,
    ColorBy,
    PlanLike,
    Style,
    action_kinds,
    as_plan,
    new_axes,
    px_per_unit,
    text_px,
)
from .tree_layout import DNode, display_tree, neighbour_gaps, place, tree_layout, tree_size, walk

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ..problem import Problem

#: Tree node markers by quality accumulation function (others: "P").
QAF_MARKER = {"AND": "s", "XOR": "D", "OR": "^", "SEQ": ">"}
_GREY = "#b0b0b0"


@dataclass
class _Tree:
    """One tree being drawn."""

    ax: Axes
    problem: Problem
    radial: bool
    nodes: list[DNode]
    n_leaves: int
    chosen: set[int]
    impossible: set[int]
    kinds: dict[str, str]
    colours: dict[str, str]
    fallback: str

    def xy(self, d: DNode) -> tuple[float, float]:
        if not self.radial:
            return d.x, -float(d.depth)
        if d.depth == 0:
            return 0.0, 0.0
        a = 2 * math.pi * d.x / max(self.n_leaves, 1) + math.pi / 2
        return d.depth * math.cos(a), d.depth * math.sin(a)

    def angle_deg(self, d: DNode) -> float:
        return math.degrees(2 * math.pi * d.x / max(self.n_leaves, 1) + math.pi / 2)

    def on(self, d: DNode) -> bool:
        return bool(self.chosen.intersection(d.actions))

    def edges(self) -> None:
        for d in self.nodes:
            if d.collapsed:
                continue
            x0, y0 = self.xy(d)
            for c in d.children:
                x1, y1 = self.xy(c)
                on = self.on(c)
                self.ax.plot([x0, x1], [y0, y1], color=CHOSEN if on else UNCHOSEN,
                             lw=1.1 if on else 0.7, zorder=2 if on else 1,
                             solid_capstyle="round")

    def markers(self) -> None:
        big = self.n_leaves > 48
        leaf_size, task_size = (14, 22) if big else (40, 70)
        for d in self.nodes:
            x, y = self.xy(d)
            on = self.on(d)
            if not d.children:  # an action
                k = d.actions[0] if d.actions else -1
                aid = self.problem.action_ids[k] if k >= 0 else d.label
                face = self.colours.get(self.kinds.get(aid, ""), self.fallback) if on else "white"
                self.ax.scatter([x], [y], s=leaf_size, marker="X" if k in self.impossible else "o",
                                facecolor=face, edgecolor=CHOSEN if on else _GREY,
                                linewidth=0.5, zorder=4)
                continue
            marker = "o" if d.collapsed else QAF_MARKER.get(d.qaf or "", "P")
            self.ax.scatter([x], [y], s=task_size * (1.5 if d.collapsed else 1), marker=marker,
                            facecolor=CHOSEN if on else "white",
                            edgecolor=CHOSEN if on else _GREY, linewidth=0.8, zorder=4)

    def text_of(self, d: DNode) -> str:
        if not d.collapsed:
            return d.label
        k = len(self.chosen.intersection(d.actions))
        text = f"{d.label}: {len(d.actions)} actions"
        return text + (f" ({k} chosen)" if 0 < k < len(d.actions) else "")

    def labels(self) -> None:
        if self.radial:
            fs = 6.5 if self.n_leaves <= 160 else 5.0
        else:
            fs = 8.0 if self.n_leaves <= 48 else 6.0
        slot_px = px_per_unit(self.ax, self.n_leaves + 0.4)  # pixels between two leaves
        gap = neighbour_gaps(self.nodes)
        for d in self.nodes:
            colour = CHOSEN if self.on(d) else "#9a9a9a"
            if self.radial:
                self.radial_label(d, self.text_of(d), fs, colour)
            else:
                self.layered_label(d, self.text_of(d), fs, colour,
                                   gap.get(id(d), math.inf) * slot_px)

    def layered_label(self, d: DNode, text: str, fs: float, colour: str, room: float) -> None:
        """Below a leaf, above a task (with its QAF); upright when it fits, else turned."""
        x, y = self.xy(d)
        if d.is_rim:
            fits = text_px(text, fs) + 6 < room
            self.ax.text(x, y - 0.12, text, rotation=0 if fits else 90, ha="center", va="top",
                         fontsize=fs, color=colour)
            return
        qaf = d.qaf or ""
        fits = max(text_px(text, fs), text_px(qaf, fs)) + 6 < room
        self.ax.text(x, y + 0.13, f"{text}\n{qaf}" if fits else text,
                     rotation=0 if fits else 90, ha="center", va="bottom", fontsize=fs,
                     color=colour, linespacing=1.0, zorder=6,
                     bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                           "edgecolor": "none", "alpha": 0.85})

    def radial_label(self, d: DNode, text: str, fs: float, colour: str) -> None:
        """The root in the centre, leaves outwards along their ray, tasks along their edge."""
        import matplotlib.patheffects as pe

        x, y = self.xy(d)
        if d.depth == 0:
            t = self.ax.text(0, 0.1, f"{text} ({d.qaf})" if d.qaf else text, ha="center",
                             va="bottom", fontsize=fs + 2, color=colour, fontweight="bold",
                             zorder=6)
            t.set_path_effects([pe.withStroke(linewidth=2.5, foreground="white")])
            return
        if d.is_rim:  # on the rim: outwards along the ray
            a = self.angle_deg(d)
            rad = math.radians(a)
            right = -90 <= ((a + 180) % 360) - 180 <= 90  # reads left to right
            self.ax.text(x + 0.06 * math.cos(rad), y + 0.06 * math.sin(rad), text,
                         rotation=a if right else a - 180, rotation_mode="anchor",
                         ha="left" if right else "right", va="center", fontsize=fs,
                         color=colour, zorder=6)
            return
        # a task: along its incoming edge, just beside it, near the node
        assert d.parent is not None
        x0, y0 = self.xy(d.parent)
        ex, ey = x - x0, y - y0
        theta = math.atan2(ey, ex)
        rot = math.degrees(theta)
        flipped = not -90 <= rot <= 90
        if flipped:  # keep the text upright
            rot += -180 if rot > 0 else 180
        # always on the counter-clockwise side of the edge, so neighbours never meet
        nx, ny = -math.sin(theta), math.cos(theta)
        t = self.ax.text(x0 + 0.62 * ex + 0.02 * nx, y0 + 0.62 * ey + 0.02 * ny, text,
                         rotation=rot, rotation_mode="anchor", ha="center",
                         va="top" if flipped else "bottom", fontsize=fs, color=colour, zorder=6)
        t.set_path_effects([pe.withStroke(linewidth=2.0, foreground="white")])

    def frame(self, depth: int) -> None:
        self.ax.set_aspect("equal" if self.radial else "auto")
        self.ax.axis("off")
        if self.radial:
            r = depth + 0.75
            self.ax.set_xlim(-r, r)
            self.ax.set_ylim(-r, r)
        else:
            self.ax.set_xlim(-0.7, self.n_leaves - 0.3)
            self.ax.set_ylim(-depth - (1.3 if self.n_leaves > 8 else 0.6), 0.8)

    def handles(self) -> list[Any]:
        from matplotlib.lines import Line2D

        out: list[Any] = []
        for q in sorted({d.qaf for d in self.nodes if d.qaf and not d.collapsed}):
            out.append(Line2D([], [], ls="", marker=QAF_MARKER.get(q, "P"), color=CHOSEN,
                              markersize=6, label=f"{q} task"))
        if any(d.collapsed for d in self.nodes):
            out.append(Line2D([], [], ls="", marker="o", color=CHOSEN, markersize=7,
                              label="collapsed task"))
        used = {self.kinds.get(self.problem.action_ids[d.actions[0]], "") for d in self.nodes
                if not d.children and d.actions and d.actions[0] in self.chosen}
        for kind, kc in self.colours.items():
            if kind in used:
                out.append(Line2D([], [], ls="", marker="o", markerfacecolor=kc,
                                  markeredgecolor=CHOSEN, markersize=6, label=kind))
        out.append(Line2D([], [], color=CHOSEN, lw=1.1, label="chosen"))
        out.append(Line2D([], [], color=UNCHOSEN, lw=1.1, marker="o", markerfacecolor="white",
                          markeredgecolor=_GREY, markersize=5, label="not chosen"))
        if self.impossible:
            out.append(Line2D([], [], ls="", marker="X", markerfacecolor="white",
                              markeredgecolor=_GREY, markersize=6,
                              label="no robot present can do it"))
        return out

    def title_and_legend(self, title: str) -> None:
        handles = self.handles()
        if self.radial:
            self.ax.set_title(title, fontsize=11)
            self.ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(-0.02, 1.0),
                           fontsize=7.5, frameon=False, ncol=1)
            return
        # above the tree: below it, the leaves' labels take as much room as they need
        ncol = min(len(handles), 6)
        self.ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0),
                       ncol=ncol, fontsize=7.5, frameon=False)
        self.ax.set_title(title, fontsize=11, pad=8 + 15 * math.ceil(len(handles) / ncol))


def plot_tree(
    problem: Problem,
    plan: PlanLike | None,
    ax: Axes | None = None,
    max_leaves: int = 200,
    *,
    layout: str = "auto",
    color_by: ColorBy = "auto",
    style: Style | None = None,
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
    typed = None if plan is None else as_plan(plan)
    root, leaves = display_tree(problem, max_leaves)
    chosen = set(typed.actions) if typed is not None else set()
    st = Style.of(problem, style)
    kinds, colours = action_kinds(problem, typed, color_by, st)
    layout = tree_layout(layout, len(leaves))
    nodes = list(walk(root))
    if ax is None:
        ax = new_axes(tree_size(problem, max_leaves, layout))
    place(nodes, leaves)
    tree = _Tree(ax, problem, layout == "radial", nodes, len(leaves),
                 {problem.action_index[a] for a in chosen if a in problem.action_index},
                 set(problem.impossible), kinds, colours, st.palette[-1])
    tree.edges()
    tree.markers()
    tree.labels()
    tree.frame(max(d.depth for d in nodes))
    label = typed.label() if typed is not None else problem.name
    tree.title_and_legend(f"{label}: task tree, {len(problem.nodes)} nodes, "
                          f"{len(tree.chosen)} of {problem.n_actions} actions chosen")
    return ax
