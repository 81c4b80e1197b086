"""mrplan: mission planning for heterogeneous robot teams; the public Python API.

    import mrplan

    problem = mrplan.load_mission("mission.yaml")      # or "greenhouse" with setup=4, or a dict
    result = mrplan.solve(problem, "cbm", stop=mrplan.MaxIterations(2000), seed=1)
    print(result.status, result.makespan, result.cost)
    plan = result.plan()                               # the plan as a JSON-ready dict

A thin facade: every name is defined elsewhere (``scenarios``, ``agents.search``, ``mission``)
and imported on first use, so that ``import mrplan`` (and the command line, which lives in this
package) stays quick and needs neither numba nor matplotlib until they are used.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("mrplan")
except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

if TYPE_CHECKING:
    from agents.search.solve import SOLVERS, solve
    from agents.search.stop import (
        AnyOf,
        MaxCpuTime,
        MaxIterations,
        MaxRuntime,
        NoImprovement,
        StoppingCriterion,
    )
    from mission.errors import MissionError, OptionError
    from mission.plan import Plan, ScheduledAction
    from mission.plots import Style, plot_front, plot_gantt, plot_occupancy, plot_tree, save_all
    from mission.result import Result, SolveStatus
    from scenarios import load as load_mission

#: public name -> (module, name there)
_EXPORTS: dict[str, tuple[str, str]] = {
    "load_mission": ("scenarios", "load"),
    "solve": ("agents.search.solve", "solve"),
    "SOLVERS": ("agents.search.solve", "SOLVERS"),
    "Result": ("mission.result", "Result"),
    "SolveStatus": ("mission.result", "SolveStatus"),
    "Plan": ("mission.plan", "Plan"),
    "ScheduledAction": ("mission.plan", "ScheduledAction"),
    "MissionError": ("mission.errors", "MissionError"),
    "OptionError": ("mission.errors", "OptionError"),
    "StoppingCriterion": ("agents.search.stop", "StoppingCriterion"),
    "MaxRuntime": ("agents.search.stop", "MaxRuntime"),
    "MaxIterations": ("agents.search.stop", "MaxIterations"),
    "MaxCpuTime": ("agents.search.stop", "MaxCpuTime"),
    "NoImprovement": ("agents.search.stop", "NoImprovement"),
    "AnyOf": ("agents.search.stop", "AnyOf"),
    "plot_gantt": ("mission.plots", "plot_gantt"),
    "plot_front": ("mission.plots", "plot_front"),
    "plot_tree": ("mission.plots", "plot_tree"),
    "plot_occupancy": ("mission.plots", "plot_occupancy"),
    "save_all": ("mission.plots", "save_all"),
    "Style": ("mission.plots", "Style"),
}

__all__ = [
    "SOLVERS",
    "AnyOf",
    "MaxCpuTime",
    "MaxIterations",
    "MaxRuntime",
    "MissionError",
    "NoImprovement",
    "OptionError",
    "Plan",
    "Result",
    "ScheduledAction",
    "SolveStatus",
    "StoppingCriterion",
    "Style",
    "__version__",
    "load_mission",
    "plot_front",
    "plot_gantt",
    "plot_occupancy",
    "plot_tree",
    "save_all",
    "solve",
]


def __getattr__(name: str) -> Any:
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'mrplan' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    """The public API and the package's submodules, not the helpers this file imports."""
    subs = {n for n, v in globals().items() if type(v).__name__ == "module"
            and getattr(v, "__name__", "").startswith("mrplan.")}
    return sorted(set(__all__) | subs)
