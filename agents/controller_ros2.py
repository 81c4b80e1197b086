"""``mrplan controller ROBOT_ID --ros2``: the reference controller as the ROS 2 driver node
behind zenoh-bridge-ros2dds would be (docs/robots.md).

It speaks on the Zenoh keys the bridge gives the node's topics (``ugv_1/driver/command``,
...: :func:`agents.robot.driver.ros2_wire.keys_of`) in the CDR of the declared types, as a
ROS 2 node's messages arrive through the bridge: it takes ``DriveCommand`` and publishes
``DriverEvent``, ``DriverStatus`` and ``PoseStamped`` (5 Hz) and a ``Header`` heartbeat
(4 Hz). In a signed team it signs its messages with its key (``<robot>.controller``) and
takes commands signed by its robot only; others are dropped and counted (``wrong_key``). A
command that decodes but breaks the protocol's bounds is answered ``failed`` with the
reason; one that does not decode is dropped (the robot gives up on it within its answer
time). There is no liveliness token: the robot counts it alive by its messages.
"""

from __future__ import annotations

import logging
import re
import time
from typing import Any

from pydantic import ValidationError

from agents.robot.driver import ros2_cdr as C
from agents.robot.driver.ros2_link import bad_fields, command_of
from agents.robot.driver.ros2_wire import Ros2Wire, WireError, keys_of

log = logging.getLogger("mrplan.controller")

COMMAND_ID = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class Ros2Link:
    """The controller's end of the ROS 2 form of the protocol (see the module's docstring)."""

    name = "ros2"

    def __init__(self, node: Any, rid: str) -> None:
        import zenoh

        self.node, self.rid = node, rid
        signed = node.signed
        team = signed.identity.team if signed is not None else None
        robot = team.robots.get(rid) if team is not None else None
        if team is not None and robot is None:
            raise ValueError(f"robot {rid!r} is not in the team")
        self.wire = Ros2Wire(signed.identity if signed is not None else None,
                             robot.key if robot is not None else None, rid)
        self.keys = keys_of(rid)
        self.sub = node.session.declare_subscriber(self.keys["command"],
                                                   zenoh.handlers.RingChannel(64))
        self.pubs = {what: node.session.declare_publisher(
            self.keys[what], encoding=zenoh.Encoding.APPLICATION_CDR,
            congestion_control=zenoh.CongestionControl.BLOCK if what == "events"
            else zenoh.CongestionControl.DROP)
            for what in ("events", "state", "pose", "heartbeat")}

    def _put(self, what: str, value: dict[str, Any], t: float) -> None:
        typename = C.TOPICS[what][1]
        self.pubs[what].put(self.wire.seal(self.keys[what], typename, value, t))

    def commands(self, ctl: Any) -> list[Any]:
        """The commands since the last call, checked; a bad one with a usable id answered
        ``failed`` through ``ctl`` (the :class:`agents.controller.Controller`)."""
        out: list[Any] = []
        while True:
            s = self.sub.handler.try_recv()
            if s is None:
                return out
            try:
                v = self.wire.open(self.keys["command"], "command", s.payload.to_bytes())
            except WireError as err:
                self.node.codec._drop("wrong_key" if err.reason == "forged" else err.reason,
                                      err.detail)
                log.warning("a command dropped: %s", err.detail)
                continue
            try:
                out.append(command_of(v, self.rid, self.node.mission_id))
            except (ValidationError, ValueError) as exc:
                why = bad_fields(exc) if isinstance(exc, ValidationError) else str(exc)
                log.warning("a bad command %s: %s", v.get("id"), why)
                if COMMAND_ID.match(str(v.get("id", ""))):
                    ctl._event(v["id"], "", "failed", f"refused: a bad command ({why})")

    def event(self, cid: str, action: str, event: str, reason: str,
              fraction: float | None) -> None:
        self._put("events", {"command": cid, "action": action, "event": event,
                             "fraction": -1.0 if fraction is None else float(fraction),
                             "reason": reason}, time.time())

    def state(self, pose: tuple[float, float, float] | None, status: str, command: str) -> None:
        t = time.time()
        self._put("state", {"ready": True, "battery": -1.0, "status": status, "error": "",
                            "command": command}, t)
        if pose is not None:
            self._put("pose", C.pose_stamped(pose[0], pose[1], pose[2], t), t)

    def beat(self, n: int, command: str) -> None:
        self._put("heartbeat", {"stamp": C.stamp(time.time()), "frame_id": command},
                  time.time())
