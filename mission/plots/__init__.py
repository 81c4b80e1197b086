"""Pictures of a plan: Gantt chart, Pareto front, task tree and location occupancy.

In PyVRP's style, every ``plot_*`` function takes the problem and a
:class:`~mission.plan.Plan` (or its JSON dict), draws on the ``ax`` it is given, or on a new
figure when ``ax`` is None, and returns the Axes. :func:`save_all` writes the usual set of
PNGs (``mrplan plot``, ``mrplan plan --pictures`` and the broker call it).

A scenario passes its colours in as a :class:`Style` (``style=``), or once for all pictures
of its missions under the mission's ``meta.plot`` (``Style.to_meta()``; the greenhouse
does). Without one, actions are coloured by top-level task or robot type.

matplotlib is imported inside the functions, never at module import, and no display is ever
needed: new figures are plain ``matplotlib.figure.Figure`` objects (rendered with Agg), unless
``matplotlib.pyplot`` is already in use by the caller (a notebook, a script), in which case
they are made with ``pyplot.subplots`` so that they show up there as usual.
"""

from __future__ import annotations

from .common import DPI, Style, action_kinds
from .front import plot_front
from .gantt import plot_gantt
from .occupancy import capacity_locations, held, occupancy, plot_occupancy
from .save import occupancy_locations, save_all, write_pictures
from .tree import plot_tree

__all__ = [
    "DPI",
    "Style",
    "action_kinds",
    "capacity_locations",
    "held",
    "occupancy",
    "occupancy_locations",
    "plot_front",
    "plot_gantt",
    "plot_occupancy",
    "plot_tree",
    "save_all",
    "write_pictures",
]
