"""The ``mrplan`` command line. Errors reach the user as messages, never as tracebacks."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from agents.exits import Exit
from mission.errors import Issue, MissionError, OptionError
from transport.errors import TransportError

from .args import mission_args, mission_source, non_negative_float, search_args
from .conventions import (
    BadFlag,
    HelpFormatter,
    Parser,
    add_common,
    check_out,
    debug,
    exit_epilog,
    finish_parser,
    log_level,
    package_version,
)
from .output import NotWritten, write_json

if TYPE_CHECKING:
    from agents.search.stop import StoppingCriterion
    from mission.problem import Problem
    from mission.result import Result

    from .progress import Progress

log = logging.getLogger("mrplan")

#: the commands whose --out is a directory (checked by the command itself)
OUT_IS_A_DIRECTORY = frozenset({"plot"})


def load_problem(args: argparse.Namespace) -> Problem:
    problem = mission_source(args).load()
    if getattr(args, "durations", None):  # estimates learned from an execution's report
        from mission.criteria import parse_criteria
        from mission.learned import apply_durations, read_durations
        from mission.problem import compile_mission

        ratios = read_durations(args.durations)
        types = dict(zip(problem.robot_ids, problem.robot_types, strict=True))
        data = apply_durations(problem.mission.model_dump(mode="json", exclude_none=True),
                               ratios, types)
        problem = compile_mission(data, f"{problem.source} (durations of {args.durations})",
                                  parse_criteria(args.criteria) if args.criteria else None)
        log.info("durations learned from %s: %d robots, %d action types", args.durations,
                 len(ratios), sum(len(t) for t in ratios.values()))
    return problem


# --------------------------------------------------------------------------- commands


def cmd_export(args: argparse.Namespace) -> int:
    from mission.plan import export_mission

    problem = load_problem(args)
    write_json(export_mission(problem), args.out)
    return Exit.OK


def search_stop(args: argparse.Namespace) -> StoppingCriterion | None:
    """The stopping criteria of ``--time-limit`` and ``--iterations``, every search flag
    checked whichever solver uses it (OptionError: exit 2 naming the flag)."""
    from agents.search.solve import stop_after, validate

    stop = stop_after(args.time_limit, args.iterations)
    validate("cbm", stop, args.seed, {"agents": args.agents, "mu": args.mu, "k": args.k})
    return stop


def solve_args(problem: Problem, args: argparse.Namespace,
               progress: Progress | None = None) -> Result:
    """``mrplan.solve`` with the flags' solver, stopping criteria and options; ``progress``
    (cbm) counts the iterations beside the criteria and hears of every better plan."""
    from agents.search.solve import default_cbm_stop, stop_after
    from agents.search.stop import AnyOf
    from mrplan import solve

    stop = search_stop(args)
    if args.solver == "greedy":
        return solve(problem, "greedy", seed=args.seed, mu=args.mu, k=args.k)
    if args.solver == "cpsat":  # a time limit only (30 s without one)
        try:
            return solve(problem, "cpsat", stop=stop_after(args.time_limit), seed=args.seed)
        except ImportError as exc:
            raise MissionError([Issue("--solver cpsat", f"needs the exact extra: "
                                      f"pip install '.[exact]' ({exc})")]) from None
    if progress is None:
        return solve(problem, "cbm", stop=stop, seed=args.seed, agents=args.agents,
                     mu=args.mu, k=args.k)
    stop = AnyOf(stop if stop is not None else default_cbm_stop(), progress.ticker)
    return solve(problem, "cbm", stop=stop, seed=args.seed, agents=args.agents, mu=args.mu,
                 k=args.k, on_progress=progress.on_progress)


def cmd_plan(args: argparse.Namespace) -> int:

    from .pictures import draw, pictures_dir
    from .progress import Progress

    problem = load_problem(args)
    pictures = pictures_dir(args.pictures, "--pictures") if args.pictures else None
    with Progress(enabled=args.progress) as progress:
        result = solve_args(problem, args, progress)
    if not result.feasible:
        log.error("no feasible plan found (%s)", result.status)
        return Exit.NO_PLAN
    plan = result.to_plan(args.mission_id)
    write_json(plan.to_json(), args.out)
    log.info("%s", plan.summary())
    if pictures is not None:
        draw(problem, plan, pictures)
    return Exit.OK


def cmd_schema(args: argparse.Namespace) -> int:
    """The JSON Schema of a mission file or of a plan, for editors (docs/mission-format.md)."""
    if args.kind == "plan":
        from mission.plan import Plan

        schema = Plan.model_json_schema()
    else:
        from mission.model import mission_schema

        schema = mission_schema()
    write_json(schema, args.out)
    return Exit.OK


def cmd_replan(args: argparse.Namespace) -> int:
    """Plan what is left of a plan at ``--at`` seconds with the robots still alive."""
    from agents.search.replan import ReplanFailed, replan
    from mission.criteria import parse_criteria
    from mission.plan import Plan

    problem = load_problem(args)
    plan = Plan.read(args.plan)
    dead = [r.strip() for r in (args.dead or "").split(",") if r.strip()]
    unknown = [r for r in dead if r not in problem.robot_index]
    if unknown:
        raise MissionError([Issue("--dead", f"unknown robot {r!r} (robots: "
                                  f"{', '.join(problem.robot_ids)})") for r in unknown])
    alive = [r for r in problem.robot_ids if r not in dead]
    try:
        merged, info = replan(
            problem, plan, args.at, alive, solver=args.solver,
            stop=search_stop(args), seed=args.seed,
            agents=args.agents, mu=args.mu, k=args.k,
            criteria=parse_criteria(args.criteria), fallback=False, mission_id=args.mission_id)
    except ReplanFailed as exc:
        log.error("%s", exc.reason)
        return Exit.NO_PLAN
    write_json(merged.to_json(), args.out)
    log.info("revision %d: %s", info.revision, merged.summary())
    return Exit.OK


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="mrplan", description=__doc__, epilog=exit_epilog(),
                    formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"mrplan {package_version()}")
    add_common(parser, top=True)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("export", help="write the expanded mission file")
    mission_args(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("plan", help="plan in one process, no network")
    mission_args(p)
    p.add_argument("--solver", choices=("cbm", "greedy", "cpsat"), default="cbm",
                   help="cbm: the coalition of CBM agents; greedy: stage 1 and greedy "
                   "insertion; cpsat: one CP-SAT model (the exact extra)")
    search_args(p, default_time=None)
    p.add_argument("--pictures", default=None, metavar="DIR",
                   help="also draw the plan into DIR (gantt, front, tree, occupancy PNGs)")
    p.add_argument("--progress", action="store_true",
                   help="a progress line per second on standard error even when it is not a "
                   "terminal (on a terminal it is always shown)")
    p.add_argument("--durations", default=None, metavar="REPORT.json",
                   help="plan with the durations an execution learned: a plan as executed "
                   "(mrplan run --execute), whose execution.durations scale each robot's "
                   "estimates per action type (docs/robots.md)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("replan", help="plan what is left of a plan with the robots alive")
    mission_args(p)
    p.add_argument("--plan", required=True, metavar="FILE", help="the plan in force (JSON)")
    p.add_argument("--at", type=non_negative_float, required=True, metavar="S",
                   help="seconds into the plan")
    p.add_argument("--dead", default="", metavar="ID,...",
                   help="robots lost, comma-separated (default: none)")
    p.add_argument("--solver", choices=("cbm", "greedy"), default="cbm",
                   help="cbm: the coalition of CBM agents; greedy: greedy insertion")
    search_args(p, default_time=None)
    p.set_defaults(func=cmd_replan)

    p = sub.add_parser("schema", help="print the JSON Schema of a mission file or a plan",
                       description="Print the JSON Schema that the mission files (or the plans) "
                       "follow, for editors: see docs/mission-format.md.")
    p.add_argument("kind", nargs="?", choices=("mission", "plan"), default="mission",
                   help="which schema (default: mission)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write it here instead of standard output")
    p.set_defaults(func=cmd_schema)

    extra: Callable[[Any], None] | None
    try:
        from mrplan.commands import add_commands as extra
    except ImportError:  # the distributed commands are optional at import time
        extra = None
    if extra is not None:
        extra(sub)
    from mrplan.controller_cmd import add_controller_command
    from mrplan.keys_cmd import add_keys_command
    from mrplan.pictures import add_plot_command

    add_plot_command(sub)
    add_controller_command(sub)

    add_keys_command(sub)
    from mrplan.console.server import add_console_command

    add_console_command(sub)
    finish_parser(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The command's exit status (see the epilog); usage errors and --help give theirs too,
    rather than raising SystemExit."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (2, the flag named), --help, --version (0)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    logging.basicConfig(level=log_level(args), format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    from agents.interrupt import install, interrupted

    install()
    rc = _run(args)
    # SIGTERM in any phase: 130, whatever the command made of its KeyboardInterrupt
    return Exit.INTERRUPTED if interrupted() else rc


def _run(args: argparse.Namespace) -> int:
    """The command, its errors turned into exit statuses."""
    try:
        if args.command not in OUT_IS_A_DIRECTORY:
            check_out(getattr(args, "out", None))  # before the search, not after it
        return int(args.func(args) or 0)
    except (MissionError, TransportError) as err:
        print(str(err), file=sys.stderr)
        return Exit.INPUT
    except OptionError as err:  # a bad flag value: name the flag
        print(f"mrplan {args.command}: --{err.option.replace('_', '-')}: {err.message}",
              file=sys.stderr)
        return Exit.INPUT
    except BadFlag as err:
        print(f"mrplan {args.command}: {err}", file=sys.stderr)
        return Exit.INPUT
    except NotWritten:  # said on stderr, the JSON on stdout
        return Exit.NOT_WRITTEN
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return Exit.INTERRUPTED
    except Exception as exc:  # a message, not a traceback, unless --debug
        if debug(args):
            raise
        print(f"mrplan: internal error: {type(exc).__name__}: {exc} (run with --debug for "
              "the traceback)", file=sys.stderr)
        return Exit.ERROR


if __name__ == "__main__":
    sys.exit(main())
