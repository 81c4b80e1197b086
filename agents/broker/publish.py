"""Everything the broker sends: the mission, control ("stop", "done"), the plan.

The proposal is sent by ``consensus.collect_acks``. Whatever the robots must hear is
repeated until they answer (``REPEAT_S``): the mission to robots not on its revision yet;
while executing (:func:`remind`), ``done`` to robots not executing yet, the plan in force to
robots that have not acknowledged its revision, and ``go``. A robot that missed all of
them can still fetch each by query (``agents.robot.receive.ask_broker``).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Literal

from transport.messages import ControlMsg, ExecMsg, PlanMsg

from ..phases import RobotPhase
from ..retransmit import REPEAT_S
from ..runtime import BROKER
from .state import BrokerState

if TYPE_CHECKING:
    from .supervision import Supervision

#: while executing, the plan in force and ``go`` again this often (wall seconds)
REMIND_S = 1.0


def control(b: BrokerState, command: Literal["stop", "done"], robots: list[str] | None,
            reason: str = "") -> None:
    node = b.net
    node.publish(node.keys.control,
                 ControlMsg(sender=BROKER, mission_id=b.mid, seq=node.next_seq(),
                            revision=b.rs.revision, command=command, robots=robots,
                            reason=reason), block=True)


def publish_mission(b: BrokerState) -> None:
    assert b.rs.mission_msg is not None
    b.rs.last_mission_put = time.perf_counter()
    b.net.publish(b.net.keys.mission, b.rs.mission_msg, block=True)


def resend_mission(b: BrokerState) -> None:
    """Every REPEAT_S (longer for a large mission), again to robots of the roster not yet
    on this revision (a robot reports a revision as soon as it has it)."""
    now = time.perf_counter()
    rs = b.rs
    # a large mission less often: REPEAT_S per 256 kB (2 MB at 1,000 plants: every 4 s)
    every = REPEAT_S * max(1.0, len(rs.mission_bytes or b"") / (256 * 1024))
    if rs.mission_msg is None or now - rs.last_mission_put < every:
        return
    progress = b.heard.progress
    behind = [r for r in b.live() if r not in progress or progress[r].revision != rs.revision]
    # robots outside the roster must hear that they are out (a woken robot, say)
    out = [r for r in b.robots if r not in rs.roster and r in b.team.present
           and r not in b.team.lost and r in progress
           and progress[r].revision < rs.revision
           and progress[r].phase not in (RobotPhase.BENCHED, RobotPhase.ERROR)]
    if behind or out:
        publish_mission(b)


def send_plan(b: BrokerState) -> None:
    assert b.served.plan is not None
    node = b.net
    node.publish(node.keys.plan,
                 PlanMsg(sender=BROKER, mission_id=b.mid, seq=node.next_seq(),
                         revision=b.rs.revision, plan_revision=b.served.revision,
                         plan=b.served.plan.to_json()), block=True)


def exec_control(b: BrokerState, command: str, reason: str = "") -> None:
    node = b.net
    sup = b.execution
    rev = sup.state.revision if sup is not None else 0
    node.publish(node.keys.exec, ExecMsg(sender=BROKER, mission_id=b.mid, seq=node.next_seq(),
                                         revision=b.rs.revision, command=command,  # type: ignore[arg-type]
                                         plan_revision=rev, reason=reason), block=True)


def remind(b: BrokerState, sup: Supervision, last: dict[str, float]) -> None:
    """While executing, outside a repair: every phase change a robot alive may have
    missed, again (``last``: when each was sent). ``done`` (every REPEAT_S) to robots of the
    mission present that do not say they execute (their progress: ``serving``); the plan
    in force (every REMIND_S) while a robot alive has not acknowledged its revision; ``go``
    (every REMIND_S: a robot still held by a ``hold`` whose ``go`` it missed goes on; a
    robot on an older revision stays held until it has the plan)."""
    now = time.perf_counter()
    present = [r for r in b.robots if r in b.team.present and r not in b.team.lost]
    progress = b.heard.progress
    idle = [r for r in present if r not in progress
            or progress[r].phase not in (RobotPhase.SERVING, RobotPhase.LEAVING)]
    if idle and now - last.get("done", 0.0) >= REPEAT_S:
        control(b, "done", idle, "consensus reached (again)")
        last["done"] = now
    plan = b.served.plan
    if plan is not None and now - last.get("plan", 0.0) >= REMIND_S:
        roster = plan.roster or b.robots
        if any(sup.acks.get(r, -1) < sup.state.revision for r in present if r in roster):
            send_plan(b)
            last["plan"] = now
    if now - last.get("go", 0.0) >= REMIND_S:
        exec_control(b, "go", "in force")
        last["go"] = now
