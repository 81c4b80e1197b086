"""What the broker knows, in small typed parts, and its phase.

:class:`BrokerState` is handed to every phase function (``waiting``, ``planning``,
``consensus``, ``serving``): its parts say who is there (:class:`Team`), what the robots
said (:class:`Heard`), the coalition best (:class:`Best`), the clocks (:class:`Clock`), the
roster in force (:class:`RosterState`) and the plan served (:class:`Served`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from agents.exits import Exit
from mission.decompose import Decomposition
from mission.plan import Plan
from mission.plan import mission_id as make_mid
from mission.problem import Problem
from mission.schedule import Evaluator
from transport.config import DEFAULT_BROKER_ENDPOINT
from transport.faults import FaultPlan, parse_faults
from transport.messages import AckMsg, FinalMsg, MissionMsg, ProgressMsg

from ..config import BrokerConfig, PlanningConfig
from ..phases import Phase
from ..runtime import BROKER, ParentWatch, check_ids

if TYPE_CHECKING:
    from transport.node import Node

    from .receive import Inboxes
    from .supervision import Supervision

log = logging.getLogger("mrplan.broker")

#: the time limit counts from when every robot has started its search, or from this long
#: after the mission's publication or the last robot that started searching (a large team
#: on a few cores starts over minutes, one robot after another) if some robot never does
START_GRACE_S = 30.0
#: teams larger than this get START_GRACE_S * team / GRACE_TEAM
GRACE_TEAM = 8
#: a restarted broker waits this long after the last robot token for their states
STATE_SETTLE_S = 0.3

#: a re-evaluated genotype: (routes, makespan, cost)
Claim = tuple[Any, float, float]


#: phases in which the roster may change
SEARCH_PHASES = (Phase.PLANNING, Phase.CONSENSUS)


class BrokerFailure(Exception):
    """The broker cannot go on: the message for the user and the exit status."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class RosterChanged:
    """A consensus step's outcome (a transition, not an exception): a new roster was
    published during consensus (a robot lost or joining, or the mission blocked): the
    broker is back in ``planning`` and plans the new revision."""

    revision: int


@dataclass
class Team:
    """Who holds a liveliness token, who was lost, and what happened when."""

    present: set[str] = field(default_factory=set)
    lost: set[str] = field(default_factory=set)
    #: tokens of robots that are not the mission's
    ignored: set[str] = field(default_factory=set)
    #: robots whose token (re)appeared since the last look
    arrivals: list[str] = field(default_factory=list)
    #: liveliness events: {"robot", "event" (lost/back/joined), "t_s", "wall", ...}
    events: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class Heard:
    """What the robots said during this revision (cleared with each new roster)."""

    progress: dict[str, ProgressMsg] = field(default_factory=dict)
    finals: dict[str, FinalMsg] = field(default_factory=dict)
    acks: dict[str, AckMsg] = field(default_factory=dict)
    #: how often each robot sent its current acknowledgement
    ack_count: Counter[str] = field(default_factory=Counter)
    last_elites: dict[str, list[Claim]] = field(default_factory=dict)
    elites_rejected: int = 0
    #: plans handed back after a restart that were not restored from (agents.broker.trust)
    untrusted_plans: int = 0
    #: messages of another revision, dropped
    stale: int = 0
    #: the launcher's reports of the process faults it applied
    fault_events: list[dict[str, Any]] = field(default_factory=list)
    #: when each robot first said it searches, seconds after the mission's publication
    #: (its ready time, messaging included; the first revision's)
    ready_s: dict[str, float] = field(default_factory=dict)

    def clear_revision(self) -> None:
        self.last_elites.clear()
        self.finals.clear()
        self.acks.clear()
        self.ack_count.clear()


@dataclass
class Best:
    """The coalition best, re-evaluated here, and when it improved."""

    claim: Claim | None = None
    score: float = math.inf
    sender: str | None = None
    #: (seconds since the search started, makespan, cost) at each improvement
    history: list[tuple[float, float, float]] = field(default_factory=list)

    def reset(self) -> None:
        self.claim, self.score, self.sender = None, math.inf, None


@dataclass
class Clock:
    """perf_counter times of the run."""

    t0: float = field(default_factory=time.perf_counter)
    #: the mission's publication
    t_plan: float | None = None
    t_improved: float | None = None
    #: when every robot had started its search: the time limit counts from here
    t_search: float | None = None
    #: before t_search: how many robots searched at the last look, and since when
    started: int = 0
    t_started: float | None = None
    #: when planning ended
    t_stop: float = 0.0
    deadline: float | None = None
    end_reason: str = ""

    def __post_init__(self) -> None:
        self.t_stop = self.t0


@dataclass
class RosterState:
    """The revision of the mission in force: its roster, compiled mission and message."""

    problem: Problem
    ev: Evaluator
    roster: list[str]
    dec: Decomposition | None = None
    revision: int = 0
    mission_msg: MissionMsg | None = None
    mission_bytes: bytes | None = None
    digest: str = ""
    #: a token came or went: a new roster is due
    dirty: bool = False
    #: why the live robots cannot complete the mission, and since when
    blocked: str | None = None
    blocked_since: float | None = None
    #: every roster so far: {"revision", "robots", "reason", "t_s", "wall", ...}
    history: list[dict[str, Any]] = field(default_factory=list)
    #: every robot of a new roster searches it again
    resumed: bool = True
    last_mission_put: float = 0.0


@dataclass
class Served:
    """The plan in force (after consensus) and what happened to it."""

    plan: Plan | None = None
    #: the plan's JSON, as served on ``result``
    plan_bytes: bytes | None = None
    revision: int = 0
    #: wall time of consensus: the plan's time origin
    t_consensus_wall: float | None = None
    replans: list[dict[str, Any]] = field(default_factory=list)
    #: what a restarted broker took over from the robots
    restored: dict[str, Any] | None = None


@dataclass
class BrokerSession:
    """The broker's connection to its team: the Zenoh settings, its identity (signing on),
    the link faults its node applies, the launcher's watch, the node and every inbox (the
    phases' own, the execution's events, amendments and the repairs by the team: opened by
    ``waiting.open_session``, ``supervision.open_events`` and ``teamrepair``)."""

    settings: Any
    identity: Any
    faults: FaultPlan
    parent: ParentWatch = field(default_factory=ParentWatch)
    node: Node | None = None
    inboxes: Inboxes | None = None
    #: ``--execute``: the robots' events and ``mrplan amend``'s inboxes
    exec_box: Any = None
    amend_box: Any = None
    #: the repairs by the team: the robots' plans inbox, the next id (``teamrepair``)
    team_repair: Any = None

    def close(self) -> None:
        if self.node is not None:
            self.node.close()


def check_team(team: Any, mid: str, robots: list[str]) -> None:
    """A team file that cannot sign for this mission is an operator's error (exit 2)."""
    from mission.errors import Issue, MissionError

    issues = []
    if team.mission_id is not None and team.mission_id != mid:
        issues.append(Issue(f"{team.source}: mission_id",
                            f"the team is for mission {team.mission_id!r}, not {mid!r}"))
    missing = [r for r in robots if r not in team.robots]
    if missing:
        issues.append(Issue(f"{team.source}: robots", f"no key for {', '.join(missing)} "
                            "(robots of the mission)"))
    if issues:
        raise MissionError(issues)


class BrokerState:
    """The broker's configuration, session and state, shared by its phase functions."""

    def __init__(self, config: BrokerConfig, problem: Problem) -> None:
        self.config = config
        self.base = problem
        self.mid = make_mid(problem, config.mission_id)
        #: every robot of the mission (the roster's superset), in the mission's order
        self.robots = list(problem.robot_ids)
        check_ids(self.mid, self.robots)
        #: signing on (``--team``/``--key``): the broker's identity, checked against the mission
        identity = config.transport.identity(BROKER)
        if identity is not None:
            check_team(identity.team, self.mid, self.robots)
        self.session = BrokerSession(
            config.transport.settings(default_listen=[DEFAULT_BROKER_ENDPOINT]), identity,
            parse_faults(config.planning.faults, self.robots))
        self.lock = threading.Lock()
        self.phase = Phase.WAITING
        self.error: str | None = None
        self.team = Team()
        self.heard = Heard()
        self.best = Best()
        self.clock = Clock()
        self.rs = RosterState(problem, Evaluator(problem), list(self.robots))
        self.served = Served()
        #: ``--execute``: the execution kept (agents.broker.supervision)
        self.execution: Supervision | None = None

    @property
    def planning(self) -> PlanningConfig:
        return self.config.planning

    @property
    def exec_box(self) -> Any:
        """``--execute``: the robots' events inbox (the session's)."""
        return self.session.exec_box

    @property
    def seed(self) -> int:
        return self.planning.seed

    @property
    def criteria(self) -> dict[str, float] | None:
        """The command line's criteria override (kept for every roster's mission)."""
        return self.config.source.criteria

    @property
    def net(self) -> Node:
        """The open session's node (after ``waiting.open_session``)."""
        assert self.session.node is not None
        return self.session.node

    @property
    def box(self) -> Inboxes:
        assert self.session.inboxes is not None
        return self.session.inboxes

    def live(self) -> list[str]:
        """Robots of the roster that are present and not lost."""
        return [r for r in self.rs.roster if r in self.team.present and r not in self.team.lost]

    def set_phase(self, phase: Phase, detail: str = "") -> None:
        """Into ``phase`` (logged when it changes, with ``detail``)."""
        with self.phase_change(phase, detail):
            pass

    @contextmanager
    def phase_change(self, phase: Phase, detail: str = "") -> Iterator[None]:
        """The one place the broker's phase changes: ``with b.phase_change(p): ...`` runs
        the block and sets ``p`` under the lock, so that a status read sees the new phase
        with what the block set (the execution, the clocks) or neither; then the change is
        logged (``phase: p (detail)``), once, when the phase was another."""
        with self.lock:
            yield
            before, self.phase = self.phase, phase
        if before != phase:
            log.info("phase: %s%s", phase.value, f" ({detail})" if detail else "")

    def t(self) -> float:
        """Seconds since planning started (the faults' clock), 0 before."""
        t_plan = self.clock.t_plan
        return round(time.perf_counter() - t_plan, 4) if t_plan is not None else 0.0

    def tick(self) -> None:
        """Between two looks at the inboxes; ends the broker whose launcher died."""
        if self.session.parent.gone():
            raise BrokerFailure("the launcher is gone", Exit.LOST)
        time.sleep(0.02)
