"""Pictures from the command line: ``mrplan plot PLAN --mission M --out DIR`` draws a saved
plan, ``mrplan plan ... --pictures DIR`` the plan it makes (``mission.plots.save_all``).

Bad paths are found before any work: a plan file that cannot be read or is no plan, a
mission that does not compile, an output directory that cannot be made -- each a message
naming the path, exit 2.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

from mission.errors import Issue, MissionError

if TYPE_CHECKING:
    from mission.plan import Plan
    from mission.problem import Problem

log = logging.getLogger("mrplan")

PICTURES = ("gantt.png", "front.png", "tree.png", "occupancy.png")


def pictures_dir(path: str, flag: str) -> Path:
    """The directory to draw into, made now (so that a bad one fails before the search)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise MissionError([Issue(flag, f"{out}: exists and is not a directory")])
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MissionError([Issue(flag, f"{out}: cannot make the directory: "
                                  f"{exc.strerror or exc}")]) from None
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise MissionError([Issue(flag, "pictures need matplotlib: pip install matplotlib")]
                           ) from None
    return out


def check_plan_fits(problem: Problem, plan: Plan, source: str) -> None:
    """A plan drawn against a mission must name only the mission's robots and actions."""
    issues = [Issue(f"{source}: schedules.{rid}", f"robot {rid!r} is not in the mission "
                    f"({problem.source})") for rid in plan.schedules
              if rid not in problem.robot_index]
    unknown = sorted({e.action for _, e in plan.entries()} - set(problem.action_index))
    if unknown:
        shown = ", ".join(unknown[:5]) + (f" and {len(unknown) - 5} more" if len(unknown) > 5
                                          else "")
        issues.append(Issue(f"{source}: schedules", f"actions not in the mission "
                            f"({problem.source}): {shown}"))
    if issues:
        raise MissionError(issues)


def draw(problem: Problem, plan: Plan, out: Path) -> list[Path]:
    """Every picture of the plan into ``out``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    from mission.plots import save_all

    paths = save_all(problem, plan, out)
    log.info("wrote %s", ", ".join(str(p) for p in paths))
    return paths


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw a saved plan of the mission ``--mission``."""
    from mission.plan import Plan

    from .args import mission_source

    plan = Plan.read(args.plan)
    problem = mission_source(args).load()
    check_plan_fits(problem, plan, args.plan)
    for path in draw(problem, plan, pictures_dir(args.out, "--out")):
        print(path)
    return 0


def add_plot_command(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("plot", help="draw a saved plan: gantt, front, tree, occupancy",
                       description="Draw a plan written by `mrplan plan`, `replan` or `run` "
                       "into PNGs: " + ", ".join(PICTURES) + " (occupancy when a location "
                       "has a capacity or the mission has a `ws`).")
    p.add_argument("plan", help="the plan (JSON), as written by --out")
    p.add_argument("--mission", required=True,
                   help="the mission it is a plan of: file (JSON/YAML) or scenario name")
    p.add_argument("--setup", type=int, default=None, help="scenario setup (greenhouse: 1-5)")
    p.add_argument("--criteria", default=None, help="override weights: makespan=W,cost=W")
    p.add_argument("--out", required=True, help="directory for the PNGs (made if needed)")
    p.set_defaults(func=cmd_plot, strict=False)
