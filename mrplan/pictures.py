"""Pictures from the command line: ``mrplan plot PLAN [--mission M] [--out DIR]`` draws a
saved plan (of the mission it names, into its directory by default), ``mrplan plan ... --pictures DIR`` the plan it makes (``mission.plots.save_all``).

Bad paths are found before any work: a plan file that cannot be read or is no plan, a
mission that does not compile, an output directory that cannot be made -- each a message
naming the path, exit 2.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

from agents.exits import Exit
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
        raise MissionError(issues, subject="the plan")


def draw(problem: Problem, plan: Plan, out: Path) -> list[Path]:
    """Every picture of the plan into ``out``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    from mission.plots import save_all

    paths = save_all(problem, plan, out)
    log.info("wrote %s", ", ".join(str(p) for p in paths))
    return paths


def plans_mission(args: argparse.Namespace, plan: Plan) -> None:
    """Without ``--mission``: the mission the plan names (``stats.mission_source``, which
    ``mrplan run`` writes), else its ``mission`` as a scenario name (MissionError: neither)."""
    src = (plan.stats.model_extra or {}).get("mission_source") if plan.stats else None
    if isinstance(src, dict) and isinstance(src.get("mission"), str):
        args.mission = src["mission"]
        if args.setup is None and isinstance(src.get("setup"), int):
            args.setup = src["setup"]
        crit = src.get("criteria")
        if args.criteria is None and isinstance(crit, dict) and crit:
            args.criteria = ",".join(f"{k}={v}" for k, v in crit.items())
        return
    from scenarios import load

    try:
        load(plan.mission, plan.setup if args.setup is None else args.setup)
    except (MissionError, ValueError, OSError):
        raise MissionError([Issue("--mission", f"{args.plan} does not say where its mission "
                                  f"{plan.mission!r} is: give --mission")]) from None
    args.mission = plan.mission
    if args.setup is None:
        args.setup = plan.setup


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw a saved plan of the mission ``--mission`` (default: the one the plan names)
    into ``--out`` (default: the plan's directory)."""
    from mission.plan import Plan

    from .args import mission_source

    plan = Plan.read(args.plan)
    if args.mission is None:
        plans_mission(args, plan)
    problem = mission_source(args).load()
    check_plan_fits(problem, plan, args.plan)
    if plan.setup is not None and args.setup is not None and plan.setup != args.setup:
        raise MissionError([Issue(f"{args.plan}: setup", f"the plan is of setup {plan.setup}, "
                                  f"--setup {args.setup} was given (leave it out to use the "
                                  "plan's own)")], subject="the plan")
    out = args.out if args.out is not None else str(Path(args.plan).resolve().parent)
    for path in draw(problem, plan, pictures_dir(out, "--out")):
        print(path)
    return Exit.OK


def add_plot_command(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("plot", help="draw a saved plan: gantt, front, tree, occupancy",
                       description="Draw a plan written by `mrplan plan`, `replan` or `run` "
                       "into PNGs: " + ", ".join(PICTURES) + " (occupancy when a location "
                       "has a capacity or the mission has a `ws`).")
    p.add_argument("plan", help="the plan (JSON), as written by --out")
    p.add_argument("--mission", default=None,
                   help="the mission it is a plan of: file (JSON/YAML) or scenario name "
                   "(default: the one the plan names, as `mrplan run` writes it)")
    p.add_argument("--setup", type=int, default=None, help="scenario setup (greenhouse: 1-5)")
    p.add_argument("--criteria", default=None, help="override weights: makespan=W,cost=W")
    p.add_argument("--out", default=None,
                   help="directory for the PNGs (made if needed; default: the plan's)")
    p.set_defaults(func=cmd_plot, strict=False)
