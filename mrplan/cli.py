"""The ``mrplan`` command line. Errors reach the user as messages, never as tracebacks."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mission.errors import Issue, MissionError

log = logging.getLogger("mrplan")


def parse_criteria(text: str | None) -> dict[str, float] | None:
    """``makespan=1,cost=0`` -> {"makespan": 1.0, "cost": 0.0}; every bad item is named."""
    if not text:
        return None
    out: dict[str, float] = {}
    problems: list[Issue] = []
    for item in text.split(","):
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep or key not in ("makespan", "cost", "quality"):
            problems.append(Issue("--criteria", f"{item!r}: expected makespan=W, cost=W or quality=W"))
            continue
        try:
            w = float(val)
        except ValueError:
            problems.append(Issue("--criteria", f"{item!r}: {val!r} is not a number"))
            continue
        if not (w >= 0 and w != float("inf")):
            problems.append(Issue("--criteria", f"{item!r}: weights are finite and >= 0"))
            continue
        out[key] = w
    if problems:
        raise MissionError(problems)
    return out  # merged with the file's weights and checked by compile_mission


def load_problem(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve(args.mission, getattr(args, "setup", None))
    return compile_mission(data, source, parse_criteria(getattr(args, "criteria", None)))


def write_json(obj: Any, out: str | None) -> None:
    text = json.dumps(obj, indent=1)
    if out:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n", encoding="utf-8")
        log.info("wrote %s", path)
    else:
        sys.stdout.write(text + "\n")


def summary_line(plan: dict[str, Any]) -> str:
    n_by = {r: len(s) for r, s in plan["schedules"].items()}
    return (f"{plan.get('mission_id')}: makespan {plan['makespan_s']:.1f} s, cost "
            f"{plan['cost_kj']:.2f} kJ, {len(plan['actions'])} actions "
            f"({', '.join(f'{r}: {n}' for r, n in n_by.items())})")


# --------------------------------------------------------------------------- commands


def cmd_export(args: argparse.Namespace) -> int:
    from mission.plan import export_mission

    problem = load_problem(args)
    write_json(export_mission(problem), args.out)
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    problem = load_problem(args)
    if args.solver == "greedy":
        from agents.search.greedy import solve_greedy

        result = solve_greedy(problem, mu=args.mu, k=args.k)
    elif args.solver == "cbm":
        from agents.search.solve import solve_cli

        result = solve_cli(problem, args)
    elif args.solver == "cpsat":
        try:
            from agents.search.exact import solve_cpsat
        except ImportError as exc:
            raise MissionError([Issue("--solver cpsat", f"needs the exact extra: "
                                      f"pip install '.[exact]' ({exc})")]) from None
        result = solve_cpsat(problem, time_limit=args.time_limit or 30.0, seed=args.seed)
    else:  # argparse guards this
        raise MissionError([Issue("--solver", f"unknown solver {args.solver!r}")])
    if not result.feasible:
        log.error("no feasible plan found (%s)", result.status)
        return 3
    result.seed = args.seed
    plan = result.plan(args.mission_id)
    write_json(plan, args.out)
    log.info("%s", summary_line(plan))
    return 0


def cmd_replan(args: argparse.Namespace) -> int:
    """Plan what is left of a plan at ``--at`` seconds with the robots still alive."""
    from mission.io import read_mission_data
    from mission.problem import compile_mission
    from mission.replan import merge, remaining_mission

    problem = load_problem(args)
    plan = read_mission_data(args.plan)
    if not isinstance(plan, dict) or "schedules" not in plan:
        raise MissionError([Issue(args.plan, "not a plan (no `schedules`)")])
    dead = [r.strip() for r in (args.dead or "").split(",") if r.strip()]
    unknown = [r for r in dead if r not in problem.robot_index]
    if unknown:
        raise MissionError([Issue("--dead", f"unknown robot {r!r} (robots: "
                                  f"{', '.join(problem.robot_ids)})") for r in unknown])
    alive = [r for r in problem.robot_ids if r not in dead]
    mission, split = remaining_mission(problem, plan, args.at, alive)
    revision = int(plan.get("revision", 0)) + 1
    new_plan = None
    if mission["tree"] is not None:
        rest = compile_mission(mission, f"{problem.source} (left at {args.at:g} s)")
        if args.solver == "greedy":
            from agents.search.greedy import solve_greedy

            result = solve_greedy(rest)
        else:
            from agents.search.solve import solve_cli

            result = solve_cli(rest, args)
        if not result.feasible:
            log.error("no feasible plan for what is left (%s)", result.status)
            return 3
        result.seed = args.seed
        new_plan = result.plan(args.mission_id)
    merged = merge(problem, split, new_plan, revision)
    merged.setdefault("mission_id", plan.get("mission_id"))
    write_json(merged, args.out)
    log.info("revision %d: %s", revision, summary_line(merged))
    return 0


def _add_mission_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission file (JSON/YAML) or scenario name (greenhouse)")
    p.add_argument("--setup", type=int, default=None, help="scenario setup (greenhouse: 1-5)")
    p.add_argument("--criteria", default=None, help="override weights: makespan=W,cost=W")
    p.add_argument("--out", default=None, help="write JSON here instead of standard output")
    p.add_argument("--mission-id", default=None, help="mission id (default: name[-setup])")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mrplan", description=__doc__)
    parser.add_argument("-v", "--verbose", action="count", default=0)
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("export", help="write the expanded mission file")
    _add_mission_args(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("plan", help="plan in one process, no network")
    _add_mission_args(p)
    p.add_argument("--solver", choices=("cbm", "greedy", "cpsat"), default="cbm")
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--time-limit", type=float, default=None)
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--mu", type=int, default=10, help="stage 1: alternatives kept per task")
    p.add_argument("--k", type=int, default=5, help="stage 1: root alternatives handed on")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("replan", help="plan what is left of a plan with the robots alive")
    _add_mission_args(p)
    p.add_argument("--plan", required=True, help="the plan in force (JSON)")
    p.add_argument("--at", type=float, required=True, help="seconds into the plan")
    p.add_argument("--dead", default="", help="robots lost, comma-separated")
    p.add_argument("--solver", choices=("cbm", "greedy"), default="cbm")
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--time-limit", type=float, default=None)
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--mu", type=int, default=10)
    p.add_argument("--k", type=int, default=5)
    p.set_defaults(func=cmd_replan)

    extra: Callable[[Any], None] | None
    try:
        from mrplan.commands import add_commands as extra
    except ImportError:  # the distributed commands are optional at import time
        extra = None
    if extra is not None:
        extra(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose + 1, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except MissionError as err:
        print(str(err), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a message, not a traceback, unless --debug
        if args.debug:
            raise
        print(f"mrplan: internal error: {type(exc).__name__}: {exc} (run with --debug for "
              "the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
