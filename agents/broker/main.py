"""The broker's run: its phases in order, and what ends it.

``waiting`` -> ``planning`` -> ``consensus`` -> ``done`` (-> ``executing`` -> ``done`` with
``--execute``; -> ``replanning`` -> ``done`` ... with ``--serve``), or ``failed``; a restarted
broker may go from ``waiting`` straight to ``planning``, ``done`` or ``executing``
(``restore``). Each phase lives in its module; this one strings them together. The phase
changes only through ``BrokerState.phase_change`` (the table in docs/architecture.md).
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Any

from agents.exits import Exit
from mission.problem import Problem
from mission.schedule import Schedule
from transport.faults import parse_faults

from ..config import BrokerConfig
from ..report import broken_rules
from ..runtime import terminate_on_sigterm
from ..search.fitness import Archive
from .consensus import collect_acks, collect_finals, merge, propose
from .execution import execute
from .planning import plan_until_done
from .restore import restore, resume_execution
from .serving import draw, finish, linger, serve_forever, write
from .state import BrokerFailure, BrokerState, Phase, RosterChanged
from .stats import build_stats
from .supervision import open_events
from .waiting import open_session, start_planning, wait_robots

log = logging.getLogger("mrplan.broker")


class Broker:
    """``mrplan broker``: one mission's broker (see ``agents.broker`` for the phases)."""

    def __init__(self, config: BrokerConfig, problem: Problem) -> None:
        self.state = BrokerState(config, problem)

    def run(self) -> int:
        b = self.state
        terminate_on_sigterm()
        try:
            open_session(b)
            if b.planning.execute:
                open_events(b)
            states = wait_robots(b)
            done = restore(b, states) if states else False
            if not done:
                if b.served.restored is None:
                    if states:  # nothing to restore from: a fresh start with everyone
                        wait_robots(b, states=False)
                    start_planning(b)
                self._plan(b)
                if b.planning.execute:
                    execute(b)
            elif b.planning.execute:  # restarted mid-execution: it goes on
                execute(b, resume_execution(b, states))
            elif not b.planning.serve:
                assert b.served.plan is not None
                write(b, b.served.plan)
            if b.planning.serve:
                draw(b)
                serve_forever(b)
            else:
                linger(b)  # the robots released first, then the pictures
                draw(b)
            report = b.execution.report if b.execution is not None else None
            return Exit.RULES if report is not None and broken_rules(report.get("rules")) \
                else Exit.OK
        except BrokerFailure as exc:
            with b.phase_change(Phase.FAILED, str(exc)):
                b.error = str(exc)
            print(f"mrplan broker: {exc}", file=sys.stderr)
            if b.planning.serve and b.session.node is not None and exc.code != Exit.INPUT:
                try:
                    serve_forever(b)
                except KeyboardInterrupt:
                    pass
            return exc.code
        finally:
            b.session.close()

    @staticmethod
    def _plan(b: BrokerState) -> None:
        """Planning and consensus; a roster change during consensus (its outcome,
        :class:`RosterChanged`) is the transition back to planning."""
        while True:
            out = _consensus(b, plan_until_done(b))
            if not isinstance(out, RosterChanged):
                break
            log.warning("the roster changed during consensus: planning again (revision %d)",
                        out.revision)
        sched, archive, extra, consensus = out
        consensus["at"] = round(time.time(), 3)
        finish(b, sched, archive, build_stats(b, extra, consensus))


def _consensus(b: BrokerState, reason: str
               ) -> tuple[Schedule, Archive, dict[str, Any], dict[str, Any]] | RosterChanged:
    """Phase ``consensus`` after planning ended for ``reason``: the archives, the merge,
    the proposal and the acknowledgements; or a roster change meanwhile."""
    changed = collect_finals(b, reason)
    if changed is not None:
        return changed
    archive, extra = merge(b)
    sched, proposal = propose(b, archive)
    consensus = collect_acks(b, proposal)
    if isinstance(consensus, RosterChanged):
        return consensus
    return sched, archive, extra, consensus


def cmd_broker(config: BrokerConfig) -> int:
    problem = config.source.load()  # MissionError -> message, exit 2 (cli.main)
    parse_faults(config.planning.faults, problem.robot_ids)
    return Broker(config, problem).run()
