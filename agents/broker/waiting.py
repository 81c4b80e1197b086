"""Phase ``waiting``: open the session, wait for every robot's token (or, after a broker
restart, for the robots' states), then stage 1 and the mission's publication."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from agents.exits import Exit
from transport.envelope import new_run_id
from transport.errors import TransportError
from transport.faults import LinkFilter
from transport.messages import StateMsg

from ..phases import RobotPhase
from ..runtime import BROKER, warm_up
from .loop import run_until
from .publish import publish_mission
from .receive import ask_states, open_inboxes
from .rosters import set_roster
from .state import STATE_SETTLE_S, BrokerFailure, BrokerState, Phase
from .status import answer_mission, answer_result, answer_status

log = logging.getLogger("mrplan.broker")


def open_session(b: BrokerState) -> None:
    """The Zenoh session, the inboxes, the three queryables and the broker's token."""
    from transport.node import Node

    warm_up()
    seed = b.seed * 1000 + 999
    try:
        b.session.node = Node(b.session.settings, BROKER, b.mid, LinkFilter(BROKER, b.session.faults, seed=seed),
                      identity=b.session.identity,
                              run=new_run_id() if b.session.identity else None)
    except TransportError:  # a --listen address in use: exit 2, the endpoint named
        raise
    except Exception as exc:  # zenoh.ZError: an endpoint in use, unreachable, bad config
        raise BrokerFailure(f"cannot open the Zenoh session (listen {b.session.settings.listen}, "
                            f"connect {b.session.settings.connect}): {str(exc).split(' at ')[0]}",
                            Exit.LOST) from None
    node = b.net
    k = node.keys
    b.session.inboxes = open_inboxes(b)
    node.queryable(k.result, lambda: answer_result(b), kind="result")
    node.queryable(k.status, lambda: answer_status(b), kind="status")
    node.queryable(k.mission, lambda: answer_mission(b))
    node.token(k.broker)
    log.info("READY broker mission %s robots %s listen %s connect %s zid %s%s",
             b.mid, ",".join(b.robots), b.session.settings.listen, b.session.settings.connect, node.zid,
             f" signed run {node.signed.run}" if node.signed else "")


def wait_robots(b: BrokerState, states: bool = True) -> list[StateMsg]:
    """Until every robot is present (fresh start: []), or robots that already plan this
    mission answer (a restart: their states; not asked with ``states=False``)."""
    return run_until(b, WaitingRound(b, states).step)


@dataclass
class WaitingRound:
    """The waiting phase's state: when the robots' states were last asked and the last
    robot arrived (monotonic), how many are there."""

    b: BrokerState
    #: ask the robots' states (a restart: robots that already plan this mission answer)
    states: bool
    deadline: float = 0.0
    next_q: float = 0.0
    last_q: float = 0.0
    last_arrival: float = field(default_factory=time.perf_counter)
    n_present: int = 0

    def __post_init__(self) -> None:
        self.deadline = time.perf_counter() + self.b.planning.wait_timeout

    def step(self) -> list[StateMsg] | None:
        """One look: the useful states (a restart), [] once everyone is present and
        settled, None to wait on; BrokerFailure at ``--wait-timeout``."""
        b = self.b
        now = time.perf_counter()
        if len(b.team.present) != self.n_present:
            self.n_present, self.last_arrival = len(b.team.present), now
        if now >= self.next_q:
            self.last_q = now
            if self.states:
                useful = [s for s in ask_states(b)
                          if s.digest and s.phase not in (RobotPhase.WAITING, RobotPhase.ERROR)]
                if useful:
                    return useful
            self.next_q = time.perf_counter() + 0.5
        if all(r in b.team.present for r in b.robots) and \
                now - self.last_arrival >= STATE_SETTLE_S \
                and self.last_q - self.last_arrival >= STATE_SETTLE_S:
            log.info("all %d robots present after %.2f s", len(b.robots),
                     time.perf_counter() - b.clock.t0)
            return []
        if now > self.deadline:
            missing = [r for r in b.robots if r not in b.team.present]
            raise BrokerFailure(
                f"mission {b.mid}: robot{'s' if len(missing) > 1 else ''} "
                f"{', '.join(missing)} did not show up within "
                f"{b.planning.wait_timeout:g} s (present: "
                f"{', '.join(sorted(b.team.present)) or 'none'})", Exit.LOST)
        return None


def start_planning(b: BrokerState) -> None:
    """Stage 1 for the whole team and the mission's publication: phase ``planning``."""
    if not set_roster(b, list(b.robots), "start"):
        raise BrokerFailure(b.rs.blocked or "stage 1 found no way to complete the mission",
                            Exit.NO_PLAN)
    dec = b.rs.dec
    assert dec is not None
    with b.phase_change(Phase.PLANNING):
        b.clock.t_plan = time.perf_counter()
        b.clock.t_improved = b.clock.t_plan
    b.rs.history[-1]["t_s"] = 0.0
    b.net.link_filter.start()
    publish_mission(b)
    h = b.rs.history[-1]
    log.info("stage 1: %d alternatives in %.3f s (their first plans and the split: %d in "
             "%.3f s%s); mission published (%d bytes); planning for %s", len(dec.alternatives),
             dec.elapsed_s, h.get("first_plans", 0) + h.get("split_plans", 0),
             h.get("start_s", 0.0), ", made by the launcher" if h.get("preloaded") else "",
             len(b.rs.mission_bytes or b""),
             f"{b.planning.time_limit:g} s" if b.planning.time_limit is not None else "ever")
