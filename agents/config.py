"""Typed configuration of the distributed processes: what the broker, a robot and the
launcher are given.

The command line (``mrplan/``) builds these from argparse; nothing in ``agents/`` reads an
``argparse.Namespace``. A process that starts another (the launcher starting the broker and
the robots as ``python -m mrplan broker|robot ...``) hands its configuration on with
``to_argv()``: one new option is one field here, its flag in ``mrplan/args.py`` and its line
in ``to_argv``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from mission.criteria import format_criteria
from transport.config import SessionSettings, session_settings

if TYPE_CHECKING:
    from mission.problem import Problem
    from transport.identity import Identity


def _num(x: float) -> str:
    return repr(float(x))


@dataclass(frozen=True)
class TransportConfig:
    """A process's Zenoh endpoints and config file (``--listen``, ``--connect``, ...)."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_config: str | None = None
    mode: str = "peer"
    #: the team file and this process's signing key (``mrplan keys init``): sign every
    #: message, verify every one received (None: unsigned, the default outside ``run``)
    team: str | None = None
    key: str | None = None

    def identity(self, me: str) -> Identity | None:
        """This process's identity in the team (MissionError naming the file and field)."""
        if self.team is None and self.key is None:
            return None
        from mission.errors import Issue, MissionError
        from transport.identity import TeamFileError, load_identity

        if self.team is None or self.key is None:
            missing = "--team" if self.team is None else "--key"
            raise MissionError([Issue(missing, "--team and --key go together")])
        try:
            return load_identity(self.team, self.key, me)
        except TeamFileError as exc:
            raise MissionError([Issue("", p) for p in exc.problems]) from None

    def settings(self, *, default_listen: Sequence[str] = (),
                 default_connect: Sequence[str] = ()) -> SessionSettings:
        """Checked session settings (TransportError names every bad endpoint)."""
        return session_settings(self.listen, self.connect, self.zenoh_config, self.mode,
                                default_listen=default_listen, default_connect=default_connect)

    def to_argv(self) -> list[str]:
        out: list[str] = []
        for e in self.listen:
            out += ["--listen", e]
        for e in self.connect:
            out += ["--connect", e]
        if self.zenoh_config:
            out += ["--zenoh-config", self.zenoh_config]
        if self.mode != "peer":
            out += ["--mode", self.mode]
        if self.team:
            out += ["--team", self.team]
        if self.key:
            out += ["--key", self.key]
        return out


@dataclass(frozen=True)
class MissionSource:
    """Which mission: a file or scenario name, its setup, a criteria override and the robots
    to plan for (None: all)."""

    mission: str
    setup: int | None = None
    criteria: dict[str, float] | None = None
    robots: tuple[str, ...] | None = None
    #: warnings about the mission are errors (``--strict``)
    strict: bool = False

    def load(self) -> Problem:
        """The compiled mission (MissionError: every problem, with its place), restricted to
        ``robots`` if given (keeping the criteria override). Its warnings go to standard
        error, or are the errors with ``strict``."""
        from mission.errors import Issue, MissionError
        from scenarios import load

        from .roster import roster_problem

        problem = load(self.mission, self.setup, self.criteria)
        if self.robots:
            unknown = [r for r in self.robots if r not in problem.robot_ids]
            if unknown:
                raise MissionError([Issue("--robots", f"{', '.join(unknown)}: not robots of the "
                                          f"mission ({', '.join(problem.robot_ids)})")])
            problem = roster_problem(problem, list(self.robots), self.criteria)
        if problem.warnings and self.strict:
            raise MissionError([Issue(w.where, f"{w.message} (an error with --strict)")
                                for w in problem.warnings], problem.source)
        for w in problem.warnings:
            print(f"warning: {w}", file=sys.stderr)
        return problem

    def to_argv(self) -> list[str]:
        out = [self.mission]
        if self.setup is not None:
            out += ["--setup", str(self.setup)]
        if self.criteria:
            out += ["--criteria", format_criteria(self.criteria)]
        if self.robots:
            out += ["--robots", ",".join(self.robots)]
        if self.strict:
            out += ["--strict"]
        return out


@dataclass(frozen=True)
class PlanningConfig:
    """How the broker runs the distributed search and what it does after it."""

    seed: int = 1
    #: seconds of search from when every robot has started (None: no limit)
    time_limit: float | None = 10.0
    #: also end after this long without a better coalition best
    stall: float | None = None
    #: per-agent iteration budget
    iterations: int | None = None
    mu: int = 10
    k: int = 5
    #: the ``--faults`` spec (checked by ``transport.faults.parse_faults``)
    faults: str | None = None
    #: keep serving the result (and replan after a loss) until interrupted
    serve: bool = False
    wait_timeout: float = 60.0
    ack_timeout: float = 5.0
    pictures: bool = True
    replan_time: float = 2.0
    #: after consensus, replan as if the failure happened this far into the plan (None: now)
    replan_at: float | None = None
    #: after consensus the robots carry the plan out on the mission clock (``--execute``),
    #: ``speedup`` mission seconds per wall second; a revision is made when the projected end
    #: is more than ``repair_delay`` (a fraction of the plan's makespan) late
    execute: bool = False
    speedup: float = 1.0
    repair_delay: float = 0.25
    #: the fraction of its duration by which an action may finish sooner than planned
    #: (``mission.execution.Tolerance.early``; robots read it from the plan)
    early: float = 0.1

    def to_argv(self) -> list[str]:
        out = ["--seed", str(self.seed), "--mu", str(self.mu), "--k", str(self.k),
               "--wait-timeout", _num(self.wait_timeout), "--ack-timeout", _num(self.ack_timeout)]
        if self.time_limit is not None:
            out += ["--time-limit", _num(self.time_limit)]
        if self.stall is not None:
            out += ["--stall", _num(self.stall)]
        if self.iterations is not None:
            out += ["--iterations", str(self.iterations)]
        if self.faults:
            out += ["--faults", self.faults]
        if self.serve:
            out += ["--serve"]
        if not self.pictures:
            out += ["--no-pictures"]
        out += ["--replan-time", _num(self.replan_time), "--replan-at",
                "now" if self.replan_at is None else _num(self.replan_at)]
        if self.execute:
            out += ["--execute", "--speedup", _num(self.speedup),
                    "--repair-delay", _num(self.repair_delay), "--early", _num(self.early)]
        return out


@dataclass(frozen=True)
class BrokerConfig:
    """``mrplan broker``: the mission, how to plan it, where to listen, where to write."""

    source: MissionSource
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    transport: TransportConfig = field(default_factory=TransportConfig)
    mission_id: str | None = None
    #: the plan's file (pictures beside it); None: standard output
    out: str | None = None

    def to_argv(self) -> list[str]:
        out = ["broker", *self.source.to_argv()]
        if self.mission_id:
            out += ["--mission-id", self.mission_id]
        if self.out:
            out += ["--out", self.out]
        return out + self.planning.to_argv() + self.transport.to_argv()


@dataclass(frozen=True)
class RobotConfig:
    """``mrplan robot``: who I am, which mission to join, how to reach the broker."""

    robot_id: str
    mission_id: str
    #: overrides the broker's seed
    seed: int | None = None
    serve: bool = False
    wait_timeout: float = 120.0
    transport: TransportConfig = field(default_factory=TransportConfig)
    #: after consensus, carry my schedule out on the broker's mission clock
    execute: bool = False
    #: who carries my actions out (``agents.robot.driver``: sim, zenoh) and, zenoh, how
    #: long (wall seconds) my controller may be silent before I count it lost
    driver: str = "sim"
    driver_lease: float = 1.0

    def to_argv(self) -> list[str]:
        out = ["robot", self.robot_id, "--mission-id", self.mission_id,
               "--wait-timeout", _num(self.wait_timeout)]
        if self.driver != "sim":
            out += ["--driver", self.driver, "--driver-lease", _num(self.driver_lease)]
        if self.seed is not None:
            out += ["--seed", str(self.seed)]
        if self.serve:
            out += ["--serve"]
        if self.execute:
            out += ["--execute"]
        return out + self.transport.to_argv()


@dataclass(frozen=True)
class RunConfig:
    """``mrplan run``: a broker and one process per robot on this host."""

    source: MissionSource
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    #: the broker's endpoints (``listen``; default a free loopback port) and a router
    #: every process also connects to (``connect``)
    transport: TransportConfig = field(default_factory=TransportConfig)
    mission_id: str | None = None
    out: str | None = None
    logs: str | None = None
    #: sign every message (keys made for the run in the logs directory unless the
    #: transport names a team file); False: ``--unsigned``
    sign: bool = True
    #: a ``mrplan keys init`` directory (``--keys``): TLS only, each process with its own
    #: Zenoh config (certificate, password, access control) and signing key from it
    keys: str | None = None
    #: ``--console [PORT]``: the operator's console on this HTTP port (0: a free one),
    #: a child process like the others (``mrplan console``)
    console: int | None = None
    #: the robots' driver (``--driver``); zenoh: one ``mrplan controller`` per robot, with
    #: this noise on its durations and these faults (``--controller-faults``)
    driver: str = "sim"
    noise: float = 0.0
    controller_faults: str | None = None
    driver_lease: float = 1.0


@dataclass(frozen=True)
class ControllerConfig:
    """``mrplan controller``: the reference controller of one robot (docs/robots.md)."""

    robot_id: str
    mission_id: str
    transport: TransportConfig = field(default_factory=TransportConfig)
    #: durations drawn uniformly within +-noise of the expected (seeded)
    noise: float = 0.0
    seed: int = 1
    #: ``--faults`` items for this controller (fail, refuse, kill at mT: die, stop: stall)
    faults: str | None = None
    #: how often (Hz) it says its state, and its heartbeat
    state_hz: float = 5.0
    heartbeat_hz: float = 4.0
    #: leave after this long with no command (wall seconds; None: until interrupted)
    idle_exit: float | None = None
    #: speak the protocol as ROS 2 messages on the bridge's keys (``--driver ros2``)
    ros2: bool = False

    def to_argv(self) -> list[str]:
        out = ["controller", self.robot_id, "--mission-id", self.mission_id,
               "--noise", _num(self.noise), "--seed", str(self.seed),
               "--state-hz", _num(self.state_hz), "--heartbeat-hz", _num(self.heartbeat_hz)]
        if self.ros2:
            out.append("--ros2")
        if self.faults:
            out += ["--faults", self.faults]
        if self.idle_exit is not None:
            out += ["--idle-exit", _num(self.idle_exit)]
        return out + self.transport.to_argv()
