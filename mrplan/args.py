"""Argument groups shared by the subcommands, each defined once, and the typed
configurations (``agents.config``) built from what they parse.

Only the command line reads an ``argparse.Namespace``; the processes get the dataclasses.
"""

from __future__ import annotations

import argparse

from agents.config import (
    BrokerConfig,
    MissionSource,
    PlanningConfig,
    RobotConfig,
    RunConfig,
    TransportConfig,
)
from mission.criteria import parse_criteria
from mission.errors import Issue, MissionError

# --------------------------------------------------------------------------- groups


def mission_args(p: argparse.ArgumentParser) -> None:
    """The mission, its setup and criteria override, the output and the mission id."""
    p.add_argument("mission", help="mission file (JSON/YAML) or scenario name (greenhouse)")
    p.add_argument("--setup", type=int, default=None, help="scenario setup (greenhouse: 1-5)")
    p.add_argument("--criteria", default=None, help="override weights: makespan=W,cost=W")
    p.add_argument("--out", default=None, help="write JSON here instead of standard output")
    p.add_argument("--mission-id", default=None, help="mission id (default: name[-setup])")
    p.add_argument("--strict", action="store_true",
                   help="treat warnings about the mission (a branch that can never be chosen) "
                   "as errors: exit 2")


def search_args(p: argparse.ArgumentParser, *, default_time: float | None,
                agents: bool = True, time_help: str = "seconds of search") -> None:
    """The search's seed, budget and stage 1 parameters (``plan``, ``replan``, ``run``,
    ``broker``); ``--agents`` only where one process runs the coalition."""
    if agents:
        p.add_argument("--agents", type=int, default=3, help="CBM agents in the coalition")
    p.add_argument("--seed", type=int, default=1, help="the coalition's seed (agent i gets "
                   "SeedSequence(seed).spawn(n)[i], in one process as over the network)")
    p.add_argument("--time-limit", type=float, default=default_time,
                   help=time_help + ("" if default_time is None else
                                     f" (default {default_time:g})"))
    p.add_argument("--iterations", type=int, default=None,
                   help="per-agent iteration budget; planning ends when every agent used it")
    p.add_argument("--mu", type=int, default=10, help="stage 1: alternatives kept per task")
    p.add_argument("--k", type=int, default=5, help="stage 1: root alternatives handed on")


def planning_args(p: argparse.ArgumentParser) -> None:
    """What the broker does besides searching (``run`` and ``broker``)."""
    search_args(p, default_time=10.0, agents=False,
                time_help="seconds of search, from when every robot has started")
    p.add_argument("--stall", type=float, default=None, metavar="S",
                   help="also end planning after S seconds without a better coalition best")
    p.add_argument("--robots", default=None, help="plan for these robots only: ugv-1,mm-1")
    p.add_argument("--faults", default=None, metavar="SPEC",
                   help="kill:ROBOT@T, stop:ROBOT@T1-T2, drop:P, delay:S, "
                   "partition:A+B|C@T1-T2, corrupt:P (comma-separated)")
    p.add_argument("--serve", action="store_true",
                   help="keep serving the result until interrupted")
    p.add_argument("--wait-timeout", type=float, default=60.0, metavar="S",
                   help="how long the broker waits for every robot's token")
    p.add_argument("--ack-timeout", type=float, default=5.0, metavar="S",
                   help="how long the broker waits for archives, then for acknowledgements")
    p.add_argument("--no-pictures", action="store_true", help="do not draw PNGs next to --out")
    p.add_argument("--replan-time", type=float, default=2.0, metavar="S",
                   help="after a roster change, search at least S more seconds; after "
                   "consensus (--serve), the broker's own search for what is left (0: greedy)")
    p.add_argument("--replan-at", default="now", metavar="T|now",
                   help="after consensus, replan as if the failure happened T seconds into "
                   "the plan (default now: seconds since consensus, the plan's time origin)")


def transport_args(p: argparse.ArgumentParser, *, listen_help: str, connect_help: str,
                   mode: str | None = None) -> None:
    """A process's Zenoh endpoints and config file; ``--mode`` where a client makes sense."""
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=connect_help + " (repeatable), e.g. tcp/10.0.0.5:7447")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help=listen_help + " (repeatable)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="a Zenoh config file (JSON5) to start from; --listen/--connect win")
    if mode:
        p.add_argument("--mode", choices=("peer", "client"), default=mode,
                       help=f"Zenoh mode (default {mode}; client: through a router or peer "
                       "given with --connect, no listening, no gossip)")


# --------------------------------------------------------------------------- configs


def mission_source(args: argparse.Namespace, *, robots: str | None = None) -> MissionSource:
    """The mission of ``mission_args``; ``robots``: the ``--robots`` text, if the command
    has it."""
    wanted = tuple(r.strip() for r in robots.split(",") if r.strip()) if robots else None
    return MissionSource(args.mission, args.setup, parse_criteria(args.criteria), wanted,
                         strict=args.strict)


def transport_config(args: argparse.Namespace, *, mode: str = "peer") -> TransportConfig:
    """The endpoints of ``transport_args``; ``mode``: ``args.mode`` where the command has it."""
    return TransportConfig(tuple(args.listen or ()), tuple(args.connect or ()),
                           args.zenoh_config, mode)


def _replan_at(text: str) -> float | None:
    if text == "now":
        return None
    try:
        return float(text)
    except ValueError:
        raise MissionError([Issue("--replan-at", f"{text!r}: expected seconds or now")]) from None


def planning_config(args: argparse.Namespace) -> PlanningConfig:
    return PlanningConfig(
        seed=args.seed, time_limit=args.time_limit, stall=args.stall,
        iterations=args.iterations, mu=args.mu, k=args.k, faults=args.faults,
        serve=args.serve, wait_timeout=args.wait_timeout, ack_timeout=args.ack_timeout,
        pictures=not args.no_pictures, replan_time=args.replan_time,
        replan_at=_replan_at(args.replan_at))


def broker_config(args: argparse.Namespace) -> BrokerConfig:
    return BrokerConfig(mission_source(args, robots=args.robots), planning_config(args), transport_config(args),
                        args.mission_id, args.out)


def run_config(args: argparse.Namespace) -> RunConfig:
    return RunConfig(mission_source(args, robots=args.robots), planning_config(args), transport_config(args),
                     args.mission_id, args.out, args.logs)


def robot_config(args: argparse.Namespace) -> RobotConfig:
    return RobotConfig(args.robot_id, args.mission_id, args.seed, args.serve,
                       args.wait_timeout, transport_config(args, mode=args.mode))
