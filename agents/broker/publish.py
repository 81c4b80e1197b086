"""Everything the broker sends: the mission, control ("stop", "done"), the plan.

The proposal is sent by ``consensus.collect_acks``. Whatever the robots must hear is
repeated until they answer (``REPEAT_S``): the mission to robots not on its revision yet.
"""

from __future__ import annotations

import time
from typing import Literal

from transport.messages import ControlMsg, PlanMsg

from ..runtime import BROKER
from .state import REPEAT_S, BrokerState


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
           and progress[r].phase not in ("benched", "error")]
    if behind or out:
        publish_mission(b)


def send_plan(b: BrokerState) -> None:
    assert b.served.plan is not None
    node = b.net
    node.publish(node.keys.plan,
                 PlanMsg(sender=BROKER, mission_id=b.mid, seq=node.next_seq(),
                         revision=b.rs.revision, plan_revision=b.served.revision,
                         plan=b.served.plan.to_json()), block=True)
