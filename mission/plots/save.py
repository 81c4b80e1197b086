"""Writing the usual set of PNGs: gantt, front, tree and occupancy."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .common import DPI, WIDTH_IN, PlanLike, Style, as_plan
from .front import Other, plot_front
from .gantt import gantt_size, plot_gantt
from .occupancy import capacity_locations, plot_occupancy
from .tree import plot_tree
from .tree_layout import tree_size

if TYPE_CHECKING:
    from ..problem import Problem

log = logging.getLogger(__name__)
_OCCUPANCY_IN = 3.8


def occupancy_locations(problem: Problem, location: str | None = "ws") -> list[str]:
    """The locations the occupancy picture shows: every one with a capacity, and
    ``location`` (the greenhouse workspace ``ws`` by default) if the mission has it."""
    out = capacity_locations(problem)
    if location is not None and location in problem.loc_names and location not in out:
        out.append(location)
    return out


def save_all(
    problem: Problem,
    plan: PlanLike,
    out_dir: str | Path,
    *,
    dpi: int = DPI,
    others: Sequence[Other] | None = None,
    location: str | None = "ws",
    style: Style | None = None,
) -> list[Path]:
    """Write gantt.png, front.png, tree.png and, when there is a location to show (see
    :func:`occupancy_locations`), occupancy.png (one panel per location) to ``out_dir``;
    returns the paths written. Uses bare Figures: no pyplot state, no display."""
    from matplotlib.figure import Figure

    typed = as_plan(plan)
    st = Style.of(problem, style)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def save(name: str, draw: Callable[[Any], Any], figsize: tuple[float, float],
             rows: int = 1) -> None:
        fig = Figure(figsize=figsize)
        axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
        for i, ax in enumerate(axes):
            draw(ax) if rows == 1 else draw((i, ax))
        if rows > 1:
            fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=dpi, bbox_inches="tight", facecolor="white")
        paths.append(path)

    n_rob = len(set(problem.robot_ids) | set(typed.schedules))
    save("gantt.png", lambda ax: plot_gantt(problem, typed, ax, style=st), gantt_size(n_rob))
    save("front.png", lambda ax: plot_front(typed, ax, others=others), (WIDTH_IN, 6.0))
    save("tree.png", lambda ax: plot_tree(problem, typed, ax, style=st),
         tree_size(problem, 200, "auto"))
    places = occupancy_locations(problem, location)
    if len(places) == 1:
        save("occupancy.png", lambda ax: plot_occupancy(problem, typed, places[0], ax, style=st),
             (WIDTH_IN, _OCCUPANCY_IN))
    elif places:
        save("occupancy.png",
             lambda i_ax: plot_occupancy(problem, typed, places[i_ax[0]], i_ax[1], style=st),
             (WIDTH_IN, _OCCUPANCY_IN * len(places)), rows=len(places))
    return paths


#: above this many scheduled actions (or mission actions: the tree) :func:`write_pictures`
#: draws nothing and says so: the batched Gantt chart takes about 1.5 s at 3,512 actions,
#: so this bounds a run's pictures to some seconds at any size (``mrplan plot`` draws more)
MAX_DRAWN_ACTIONS = 20_000


def too_large(problem: Problem, plan: PlanLike) -> str | None:
    """Why :func:`write_pictures` would not draw ``plan`` (None: it would)."""
    n = sum(len(v) for v in as_plan(plan).schedules.values())
    if max(n, problem.n_actions) > MAX_DRAWN_ACTIONS:
        return (f"{n} scheduled actions of {problem.n_actions}: over {MAX_DRAWN_ACTIONS}, "
                "not drawn here")
    return None


def write_pictures(problem: Problem, plan: PlanLike, out_dir: str | Path) -> list[Path]:
    """:func:`save_all` for a process that must not fail on a picture, bounded in time: a
    missing matplotlib, a drawing error or a plan over :data:`MAX_DRAWN_ACTIONS` is logged,
    and the paths written (maybe none) returned."""
    try:
        why = too_large(problem, plan)
    except Exception as exc:  # noqa: BLE001 - not a plan: drawn as nothing, below
        log.warning("pictures failed: %s: %s", type(exc).__name__, exc)
        return []
    if why is not None:
        log.warning("no pictures: %s (mrplan plot PLAN --out DIR draws them)", why)
        return []
    try:
        import matplotlib

        matplotlib.use("Agg")
    except Exception as exc:  # noqa: BLE001 - no pictures is not an error of the plan
        log.info("no pictures: matplotlib is not available (%s)", exc)
        return []
    try:
        paths = save_all(problem, plan, out_dir)
    except Exception as exc:  # noqa: BLE001
        log.warning("pictures failed: %s: %s", type(exc).__name__, exc)
        return []
    log.info("wrote %s", ", ".join(str(p) for p in paths))
    return paths
