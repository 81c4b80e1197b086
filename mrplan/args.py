"""Argument groups shared by the subcommands, each defined once, and the typed
configurations (``agents.config``) built from what they parse.

Only the command line reads an ``argparse.Namespace``; the processes get the dataclasses.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from agents.config import (
    BrokerConfig,
    MissionSource,
    PlanningConfig,
    RobotConfig,
    RunConfig,
    TransportConfig,
)
from mission.criteria import parse_criteria
from mission.errors import MissionError

#: the mission argument's help: every form ``scenarios.resolve`` reads
MISSION_HELP = (
    "the mission: a mission file (JSON or YAML, docs/mission-format.md), or a scenario: "
    "greenhouse (with --setup 1..5), jobshop:NAME|PATH[#INSTANCE] (a shipped instance such "
    "as ft06, or a Taillard / OR-Library file), fjsp:NAME|PATH (a .fjs file), "
    "cmdvrp:NAME|PATH[+prec][:closed|:open][:cap] (a Cordeau file)")

# --------------------------------------------------------------------------- checked values
#
# argparse calls these on the text of a flag; an ArgumentTypeError becomes "argument
# --time-limit: ..." and exit 2, before anything else runs.


def _number(text: str, kind: type[float] | type[int]) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not {'a whole number' if kind is int else 'a number'}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_float(text: str) -> float:
    """Seconds that must be > 0 (``--time-limit``, ``--stall``, the timeouts)."""
    value = _number(text, float)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, not {text}")
    return value


def non_negative_float(text: str) -> float:
    """Seconds that may be 0 (``--at``, ``--replan-time``, ``result --wait``)."""
    value = _number(text, float)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, not {text}")
    return value


def positive_int(text: str) -> int:
    """Counts that must be >= 1 (``--agents``, ``--iterations``, ``--mu``, ``--k``)."""
    value = int(_number(text, int))
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, not {text}")
    return value


def non_negative_int(text: str) -> int:
    """``--seed``: a whole number >= 0 (numpy's SeedSequence takes no negative seed)."""
    value = int(_number(text, int))
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, not {text}")
    return value


def criteria_text(text: str) -> str:
    """``--criteria``: checked here so that a bad weight names the flag (the text is kept:
    ``mission_source`` parses it again into the weights)."""
    try:
        parse_criteria(text)
    except MissionError as err:
        raise argparse.ArgumentTypeError(
            "; ".join(i.message for i in err.issues)) from None
    return text


# --------------------------------------------------------------------------- groups


def mission_args(p: argparse.ArgumentParser) -> None:
    """The mission, its setup and criteria override, the output and the mission id."""
    p.add_argument("mission", help=MISSION_HELP)
    p.add_argument("--setup", type=int, default=None,
                   help="the scenario's setup (greenhouse: 1..5, default 4)")
    p.add_argument("--criteria", type=criteria_text, default=None, metavar="K=W,...",
                   help="override the mission's weights: makespan=W,cost=W,quality=W "
                   "(default: the mission file's)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the JSON here (its directory is made) instead of standard "
                   "output; checked before anything starts")
    p.add_argument("--mission-id", default=None, help="mission id (default: name[-setup])")
    p.add_argument("--strict", action="store_true",
                   help="treat warnings about the mission (a branch that can never be chosen) "
                   "as errors: exit 2")


def search_args(p: argparse.ArgumentParser, *, default_time: float | None,
                agents: bool = True, time_help: str = "seconds of search") -> None:
    """The search's seed, budget and stage 1 parameters (``plan``, ``replan``, ``run``,
    ``broker``); ``--agents`` only where one process runs the coalition."""
    if agents:
        p.add_argument("--agents", type=positive_int, default=3,
                       help="CBM agents in the coalition")
    p.add_argument("--seed", type=non_negative_int, default=1, help="the coalition's seed "
                   "(agent i gets SeedSequence(seed).spawn(n)[i], in one process as over the "
                   "network)")
    p.add_argument("--time-limit", type=positive_float, default=default_time, metavar="S",
                   help=time_help + ("" if default_time is not None else
                                     " (default: 10 s or 200 iterations without a better "
                                     "plan for cbm, 30 s for cpsat)"))
    p.add_argument("--iterations", type=positive_int, default=None, metavar="N",
                   help="per-agent iteration budget; planning ends when every agent used it "
                   "(default: no budget)")
    p.add_argument("--mu", type=positive_int, default=10,
                   help="stage 1: alternatives kept per task")
    p.add_argument("--k", type=positive_int, default=5,
                   help="stage 1: root alternatives handed on")


def planning_args(p: argparse.ArgumentParser) -> None:
    """What the broker does besides searching (``run`` and ``broker``)."""
    search_args(p, default_time=10.0, agents=False,
                time_help="seconds of search, from when every robot has started")
    p.add_argument("--stall", type=positive_float, default=None, metavar="S",
                   help="also end planning after S seconds without a better coalition best "
                   "(default: no such end)")
    p.add_argument("--robots", default=None, metavar="ID,...",
                   help="plan for these robots only, e.g. ugv-1,mm-1 (default: all)")
    p.add_argument("--faults", default=None, metavar="SPEC",
                   help="kill:ROBOT@T, stop:ROBOT@T1-T2, drop:P, delay:S, "
                   "partition:A+B|C@T1-T2, corrupt:P, lose:TO:WHAT[*N]; with --execute "
                   "late:ROBOT:ACTION+S, slow:ROBOT*F, fail:ROBOT:ACTION, kill/stop at @mT "
                   "(comma-separated; default: none)")
    p.add_argument("--serve", action="store_true",
                   help="keep serving the result until interrupted")
    p.add_argument("--wait-timeout", type=positive_float, default=60.0, metavar="S",
                   help="how long the broker waits for every robot's token")
    p.add_argument("--ack-timeout", type=positive_float, default=5.0, metavar="S",
                   help="how long the broker waits for archives, then for acknowledgements")
    p.add_argument("--no-pictures", action="store_true", help="do not draw PNGs next to --out")
    p.add_argument("--replan-time", type=non_negative_float, default=2.0, metavar="S",
                   help="after a roster change, search at least S more seconds; after "
                   "consensus (--serve), the broker's own search for what is left (0: greedy)")
    p.add_argument("--replan-at", type=replan_at, default="now", metavar="T|now",
                   help="after consensus, replan as if the failure happened T seconds into "
                   "the plan (now: seconds since consensus, the plan's time origin)")
    p.add_argument("--execute", action="store_true",
                   help="after consensus the robots carry the plan out on the mission clock "
                   "(simulated), reporting what they start and finish; the broker repairs the "
                   "plan when it cannot hold")
    p.add_argument("--speedup", type=positive_float, default=1.0, metavar="X",
                   help="with --execute: mission seconds per wall second")
    p.add_argument("--repair-delay", type=positive_float, default=0.25, metavar="F",
                   help="with --execute: make a new revision when the projected end is more "
                   "than F times the plan's makespan late")
    p.add_argument("--early", type=fraction, default=None, metavar="F",
                   help="with --execute: an action may be reported finished up to F of its "
                   "duration sooner than planned (default 0.1; mrplan run --noise N: "
                   "max(0.1, N + 0.05))")


def fraction(text: str) -> float:
    """A share in [0, 1) (``--early``, ``--noise``)."""
    value = _number(text, float)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 0 and < 1, not {text}")
    return value


def driver_args(p: argparse.ArgumentParser, *, run: bool) -> None:
    """Who carries the actions out (``robot``, ``run``): docs/robots.md."""
    p.add_argument("--driver", choices=("sim", "zenoh", "ros2"), default="sim",
                   help="with --execute: sim (the simulation in the robot process), zenoh "
                   "(the driver protocol of docs/robots.md, spoken with a controller process"
                   + (": one mrplan controller per robot is started" if run else "") + ") or "
                   "ros2 (the same as ROS 2 messages on zenoh-bridge-ros2dds's keys"
                   + (": one mrplan controller --ros2 per robot" if run else "") + ")")
    p.add_argument("--driver-lease", type=positive_float, default=1.0, metavar="S",
                   help="--driver zenoh or ros2: a controller silent this long (wall seconds) is "
                   "lost, and its robot with it until it answers again")
    if run:
        p.add_argument("--noise", type=fraction, default=0.0, metavar="F",
                       help="--driver zenoh or ros2: each controller's durations drawn within +-F "
                       "of the plan's (seeded by --seed)")
        p.add_argument("--controller-faults", default=None, metavar="SPEC",
                       help="--driver zenoh or ros2: faults of the controllers: fail:ROBOT:ACTION, "
                       "refuse:ROBOT:ACTION, kill:ROBOT@mT (it dies), stop:ROBOT@mT1-mT2 (it "
                       "stops answering), late:ROBOT:ACTION+S, slow:ROBOT*F")


def transport_args(p: argparse.ArgumentParser, *, listen_help: str, connect_help: str,
                   mode: str | None = None) -> None:
    """A process's Zenoh endpoints and config file; ``--mode`` where a client makes sense."""
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=connect_help + " (repeatable), e.g. tcp/10.0.0.5:7447")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help=listen_help + " (repeatable)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="a Zenoh config file (JSON5) to start from; --listen/--connect win "
                   "(default: $ZENOH_CONFIG if set, else none)")
    p.add_argument("--team", default=None, metavar="FILE",
                   help="the team file (mrplan keys init): sign every message and accept "
                   "only messages signed by their sender's key")
    p.add_argument("--key", default=None, metavar="FILE", help="this process's signing key")
    if mode:
        p.add_argument("--mode", choices=("peer", "client"), default=mode,
                       help="Zenoh mode (client: through a router or peer given with "
                       "--connect, no listening, no gossip)")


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
                           args.zenoh_config, mode, getattr(args, "team", None),
                           getattr(args, "key", None))


def replan_at(text: str) -> str:
    """``--replan-at``: ``now`` or seconds >= 0 (kept as text; see :func:`_replan_at`)."""
    if text != "now":
        try:
            non_negative_float(text)
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: expected seconds >= 0 or now "
                                             f"({exc})") from None
    return text


def _replan_at(text: str) -> float | None:
    return None if text == "now" else float(text)


def planning_config(args: argparse.Namespace) -> PlanningConfig:
    return PlanningConfig(
        seed=args.seed, time_limit=args.time_limit, stall=args.stall,
        iterations=args.iterations, mu=args.mu, k=args.k, faults=args.faults,
        serve=args.serve, wait_timeout=args.wait_timeout, ack_timeout=args.ack_timeout,
        pictures=not args.no_pictures, replan_time=args.replan_time,
        replan_at=_replan_at(args.replan_at), execute=args.execute, speedup=args.speedup,
        repair_delay=args.repair_delay, early=0.1 if args.early is None else args.early)


def broker_config(args: argparse.Namespace) -> BrokerConfig:
    return BrokerConfig(mission_source(args, robots=args.robots), planning_config(args), transport_config(args),
                        args.mission_id, args.out)


def run_config(args: argparse.Namespace) -> RunConfig:
    from agents.controller import controller_faults

    controller_faults(args.controller_faults, "")  # a bad spec: exit 2, before anything
    planning = planning_config(args)
    if args.early is None and args.driver in ("zenoh", "ros2"):  # the controllers' noise is allowed for
        planning = replace(planning, early=max(0.1, args.noise + 0.05))
    return RunConfig(mission_source(args, robots=args.robots), planning, transport_config(args),
                     args.mission_id, args.out, args.logs, sign=not args.unsigned,
                     keys=getattr(args, "keys", None), console=getattr(args, "console", None),
                     driver=args.driver, noise=args.noise,
                     controller_faults=args.controller_faults,
                     driver_lease=args.driver_lease)


def robot_config(args: argparse.Namespace) -> RobotConfig:
    return RobotConfig(args.robot_id, args.mission_id, args.seed, args.serve,
                       args.wait_timeout, transport_config(args, mode=args.mode),
                       execute=args.execute, driver=args.driver,
                       driver_lease=args.driver_lease)
