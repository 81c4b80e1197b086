"""The broker's transitions, written down once: :data:`TRANSITIONS` maps (the phase, the
type of the last phase's outcome) to the step taken next; each step runs one phase (the
phase functions of ``waiting``, ``restore``, ``planning``, ``consensus``, ``serving`` and
``execution``, which change the phase through ``BrokerState.phase_change``) and returns the
next typed outcome, until :class:`Over`. docs/architecture.md draws the same table. A
``BrokerFailure`` (any phase -> ``failed``) is raised, and ``main`` takes it."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Union

from agents.exits import Exit
from mission.schedule import Schedule
from transport.messages import StateMsg

from ..report import broken_rules
from ..search.fitness import Archive
from .consensus import collect_acks, collect_finals, merge, propose
from .execution import execute
from .planning import plan_until_done
from .restore import restore, resume_execution
from .serving import draw, finish, linger, serve_forever, write
from .state import BrokerState, Phase, RosterChanged
from .stats import build_stats
from .supervision import open_events
from .waiting import open_session, start_planning, wait_robots

log = logging.getLogger("mrplan.broker")


@dataclass(frozen=True)
class Started:
    """The broker's process started (``waiting``)."""


@dataclass(frozen=True)
class TokensIn:
    """Every robot's token is there; ``states``: what the robots hold (a restart)."""

    states: list[StateMsg]


@dataclass(frozen=True)
class Searching:
    """The robots search the mission in force (``planning``): started here, or the
    search taken back by a restarted broker."""


@dataclass(frozen=True)
class PlanningOver:
    """The time limit, the iteration budget or no improvement: ``reason``."""

    reason: str


@dataclass(frozen=True)
class Agreed:
    """Consensus: the plan picked, its archive, and what the consensus took."""

    sched: Schedule
    archive: Archive
    extra: dict[str, Any]
    consensus: dict[str, Any]


@dataclass(frozen=True)
class Served:
    """The plan is in force (``done``): consensus here, or the robots handed it back to a
    restarted broker (``states``, which the execution taken back reads)."""

    states: list[StateMsg] | None = None


@dataclass(frozen=True)
class ExecutionOver:
    """``--execute``: every action done, or the execution stuck."""


@dataclass(frozen=True)
class Over:
    """The run is over: the broker's exit status."""

    code: int


Event = Union[Started, TokensIn, Searching, PlanningOver, RosterChanged, Agreed, Served,
              ExecutionOver, Over]
Step = Callable[[BrokerState, Any], Event]


def _wait(b: BrokerState, _e: Started) -> TokensIn:
    open_session(b)
    if b.planning.execute:
        open_events(b)
    return TokensIn(wait_robots(b))


def _take_over(b: BrokerState, e: TokensIn) -> Served | Searching:
    """A restarted broker takes back the plan (-> ``done``) or the search (->
    ``planning``); else (a fresh start) planning starts here."""
    if e.states and restore(b, e.states):
        return Served(e.states)
    if b.served.restored is None:
        if e.states:  # nothing to restore from: a fresh start with everyone
            wait_robots(b, states=False)
        start_planning(b)
    return Searching()


def _search(b: BrokerState, e: Searching | RosterChanged) -> PlanningOver:
    if isinstance(e, RosterChanged):
        log.warning("the roster changed during consensus: planning again (revision %d)",
                    e.revision)
    return PlanningOver(plan_until_done(b))


def _consensus(b: BrokerState, e: PlanningOver) -> Agreed | RosterChanged:
    """Phase ``consensus`` after planning ended: the archives, the merge, the proposal
    and the acknowledgements; or a roster change meanwhile (back in ``planning``)."""
    changed = collect_finals(b, e.reason)
    if changed is not None:
        return changed
    archive, extra = merge(b)
    sched, proposal = propose(b, archive)
    consensus = collect_acks(b, proposal)
    if isinstance(consensus, RosterChanged):
        return consensus
    return Agreed(sched, archive, extra, consensus)


def _finish(b: BrokerState, e: Agreed) -> Served:
    consensus = {**e.consensus, "at": round(time.time(), 3)}
    finish(b, e.sched, e.archive, build_stats(b, e.extra, consensus))
    return Served()


def _served(b: BrokerState, e: Served) -> ExecutionOver | Over:
    """``--execute``: carried out (a restarted broker: the execution taken back);
    a plan handed back is written (unless served); then the end."""
    if b.planning.execute:
        execute(b, resume_execution(b, e.states) if e.states is not None else None)
        return ExecutionOver()
    if e.states is not None and not b.planning.serve:
        assert b.served.plan is not None
        write(b, b.served.plan)
    return _end(b, ExecutionOver())


def _end(b: BrokerState, _e: ExecutionOver) -> Over:
    """Serving until interrupted (``--serve``), else the robots released, the pictures."""
    if b.planning.serve:
        draw(b)
        serve_forever(b)
    else:
        linger(b)  # the robots released first, then the pictures
        draw(b)
    report = b.execution.report if b.execution is not None else None
    return Over(Exit.RULES if report is not None and broken_rules(report.get("rules"))
                else Exit.OK)


#: (phase, the last outcome's type) -> the step taken next
TRANSITIONS: dict[tuple[Phase, type], Step] = {
    (Phase.WAITING, Started): _wait,
    (Phase.WAITING, TokensIn): _take_over,
    (Phase.PLANNING, Searching): _search,
    (Phase.PLANNING, RosterChanged): _search,
    (Phase.PLANNING, PlanningOver): _consensus,
    (Phase.CONSENSUS, Agreed): _finish,
    (Phase.DONE, Served): _served,
    (Phase.DONE, ExecutionOver): _end,
    (Phase.EXECUTING, ExecutionOver): _end,
}


def run_phases(b: BrokerState, table: dict[tuple[Phase, type], Step] | None = None) -> int:
    """From :class:`Started` through ``table`` (:data:`TRANSITIONS`) to :class:`Over`:
    the exit status. A (phase, outcome) the table lacks is a bug, said as such."""
    steps = TRANSITIONS if table is None else table
    event: Event = Started()
    while not isinstance(event, Over):
        step = steps.get((b.phase, type(event)))
        if step is None:
            raise RuntimeError(f"the broker has no transition from {b.phase.value!r} on "
                               f"{type(event).__name__}")
        event = step(b, event)
    return event.code
