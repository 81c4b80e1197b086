"""Phase ``planning``: the robots search; the broker re-evaluates every elite it hears
(``receive``), follows roster changes (``rosters``) and decides when planning ends."""

from __future__ import annotations

import logging
import time

from agents.exits import Exit

from ..phases import RobotPhase
from .loop import run_until
from .rosters import check_resumed, reroster
from .state import GRACE_TEAM, START_GRACE_S, BrokerFailure, BrokerState

log = logging.getLogger("mrplan.broker")


def plan_until_done(b: BrokerState) -> str:
    """Until the time limit, ``--stall`` seconds without a better best, or every agent is
    done; the reason planning ends. BrokerFailure when every robot is lost, or the
    survivors stay blocked for ``--wait-timeout``."""
    return run_until(b, lambda: _planning_step(b))


def _planning_step(b: BrokerState) -> str | None:
    """One look at planning: the reason it ends, or None."""
    if b.rs.dirty:
        reroster(b)
    now = time.perf_counter()
    if b.clock.t_search is None and not _search_started(b, now):
        return None
    check_resumed(b, now)
    live = b.live()
    if not live:
        raise BrokerFailure("every robot was lost", Exit.LOST)
    if b.rs.blocked:
        assert b.rs.blocked_since is not None
        if now - b.rs.blocked_since > b.planning.wait_timeout:
            raise BrokerFailure(b.rs.blocked, Exit.LOST)
        return None
    if not b.rs.resumed:
        return None
    return _end_reason(b, now, live) or None


def _search_started(b: BrokerState, now: float) -> bool:
    """Every live robot searches this revision (or none more did for START_GRACE_S, times
    the team over GRACE_TEAM robots if larger, since the publication or the last one that
    did): the clock of the time limit starts."""
    clock, progress = b.clock, b.heard.progress
    assert clock.t_plan is not None
    live = b.live()
    n = sum(1 for r in live if r in progress and progress[r].phase != RobotPhase.WAITING
            and progress[r].revision == b.rs.revision)
    if clock.t_started is None or n > clock.started:
        clock.started, clock.t_started = n, (now if n else clock.t_plan)
    # a large team on a few cores: every robot compiles the mission, one after another
    grace = START_GRACE_S * max(1.0, len(live) / GRACE_TEAM)
    if n < len(live) and now - max(clock.t_plan, clock.t_started) <= grace:
        return False
    clock.t_search = clock.t_improved = now
    if b.planning.time_limit is not None:
        clock.deadline = now + b.planning.time_limit
    b.rs.resumed = True
    log.info("search started on %d of %d robots %.2f s after the mission's publication",
             n, len(live), now - clock.t_plan)
    return True


def _end_reason(b: BrokerState, now: float, live: list[str]) -> str:
    clock, pc = b.clock, b.planning
    if clock.deadline is not None and now >= clock.deadline:
        assert clock.t_search is not None
        return f"time limit {pc.time_limit:g} s" + (
            "" if len(b.rs.history) <= 1 and not b.served.restored else
            f" (ended at {now - clock.t_search:.1f} s)")
    if pc.stall is not None and clock.t_improved is not None and \
            now - clock.t_improved >= pc.stall:
        return f"no better plan for {pc.stall:g} s"
    progress = b.heard.progress
    phases = [progress[r].phase if r in progress and progress[r].revision == b.rs.revision
              else "" for r in live]
    if all(ph in (RobotPhase.DONE, RobotPhase.ERROR) for ph in phases):
        if all(ph == RobotPhase.ERROR for ph in phases):
            errs = {r: progress[r].error for r in live}
            raise BrokerFailure(f"every robot failed: {errs}", Exit.INPUT)
        return "every agent is done"
    return ""
