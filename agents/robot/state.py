"""What a robot keeps besides its session, its agent and the plan in force, in small typed
parts: what it reports about its run (:class:`RunRecord`), what passed with the broker
(:class:`BrokerContact`), its answer to the last proposal (:class:`Agreement`) and its
gossip (:class:`Gossip`): :class:`~agents.robot.main.Robot` holds one of each; and the
executor's parts (:class:`Hold`, :class:`Doing`, :class:`Drive`, :class:`Room`,
:class:`Joining`), which :class:`~agents.robot.execute.Executor` holds."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mission.arrivals import Done
from mission.execution import Capacities
from mission.problem import Problem
from mission.schedule import Evaluator
from transport.messages import ProposalMsg

from ..search.cbm import Message


def _totals() -> dict[str, int]:
    return {"iterations": 0, "cycles": 0, "evaluations": 0, "accepted": 0, "rejected": 0}


@dataclass
class RunRecord:
    """What the robot's stats and progress say about its run (``report``)."""

    #: perf_counter: the first mission built, the first search, the search's end
    t_mission: float = 0.0
    t_search0: float = 0.0
    t_search_end: float = 0.0
    #: seconds its loop napped while not searching
    idle_s: float = 0.0
    #: how many of the broker's first plans the first agent took (``build``)
    first_plans_taken: int = 0
    split_plans_taken: int = 0
    #: whether the last build took the broker's stage 1 (``agents.stage1wire``), and the
    #: launcher's compile of the mission (``agents.preload``)
    stage1_taken: bool = False
    preloaded: bool = False
    #: CPU seconds the first build took (compile, stage 1, the population)
    build_cpu_s: float = 0.0
    #: the first build's wall seconds, and the process's CPU seconds (imports, kernels,
    #: Zenoh, the build) when it first searched: what being ready cost
    build_s: float = 0.0
    ready_cpu_s: float = 0.0
    #: counters of the agents replaced by a rebuild, and the rebuilds
    totals: dict[str, int] = field(default_factory=_totals)
    rebuilds: list[dict[str, Any]] = field(default_factory=list)
    #: why the robot failed (its last progress says it)
    error: str | None = None


@dataclass
class BrokerContact:
    """What passed between the robot and the broker (monotonic times)."""

    #: the broker's token is there (it may still be preparing the mission), and since when
    #: it is gone
    present: bool = False
    lost_at: float | None = None
    #: when the robot waiting for its mission asks for it next, and until when it waits
    next_get: float = 0.0
    deadline: float = 0.0
    #: when it asks the broker's status next (``receive.ask_broker``)
    next_ask: float = 0.0
    #: perf_counter of the last progress sent
    last_progress: float = 0.0
    #: "done" heard, and the robot serving its schedule since
    done_seen: bool = False
    serving: bool = False


@dataclass
class Agreement:
    """The robot's answer to the broker's last proposal."""

    #: the proposal's sequence number answered, the answer, the proposal acknowledged (the
    #: last consensus)
    acked_seq: int | None = None
    ok: bool | None = None
    proposal: ProposalMsg | None = None
    #: the plan in force as the broker signed it (signing on), for a restarted broker
    plan_envelope: bytes | None = None
    #: this (main) thread's evaluator, for checking proposals (the agent's is the search
    #: thread's: an evaluator is not thread-safe)
    check_ev: Evaluator | None = None


@dataclass
class Gossip:
    """The newest elites message not sent yet, and when the gossip budget allows one."""

    pending: Message | None = None
    next_at: float = 0.0


@dataclass
class Hold:
    """The executor held by the broker (``exec`` ``hold``) while it makes a revision."""

    #: since when (monotonic), or None: not held
    since: float | None = None
    #: the actions it may still start (the broker's frozen horizon)
    allow: set[str] = field(default_factory=set)
    #: mission time the last hold was lifted (nothing held starts before it)
    released_at: float = 0.0


@dataclass
class Doing:
    """The executor's own action in progress beyond its id and step (``Executor.cur``,
    ``step_name``): when it got to the action's place, whether it waited for room, and
    its last action done (carried by its next ``started``)."""

    t_end: float = 0.0
    waited: bool = False
    last_done: Done | None = None


@dataclass
class Drive:
    """What the executor asked of its driver: the command in flight (id, step kind), a
    finish held to the tolerance's bound, refusals by action, and where the robot is (its
    start place, then each step's end: a driver that does not know its pose starts there)."""

    cmd: tuple[str, str] | None = None
    finish_at: float | None = None
    refusals: dict[str, int] = field(default_factory=dict)
    where: tuple[float, float] | None = None


@dataclass
class Room:
    """The locations' capacities (of which problem), and the action last seen waiting for
    room."""

    caps: tuple[Problem, Capacities] | None = None
    full: str | None = None


@dataclass
class Joining:
    """A robot that must catch up: its first plan is a revision of an execution under way
    (``joining``: it learns what is done), or it must wait out a revision under way
    (``wait_repair``: it was frozen, taken for lost, or it joins; a robot merely cut off
    goes on once the broker answered)."""

    joining: bool = False
    wait_repair: bool = False
