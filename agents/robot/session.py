"""A robot's session, apart from what plans, executes and repairs: its Zenoh session
(:class:`transport.node.Node`, signing on with its identity), the inboxes it reads, the
broker's liveliness watch and the launcher's (:class:`RobotSession`). ``main``'s
:class:`~agents.robot.main.Robot` holds one; what is read from it is handled by ``receive``,
``execute`` and ``repairing``, and what is sent goes through its node (``report``)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from agents.exits import Exit
from transport.config import DEFAULT_BROKER_ENDPOINT, DEFAULT_PEER_LISTEN
from transport.errors import TransportError
from transport.faults import LinkFilter

from ..runtime import ParentWatch, warm_up
from .phase import RobotFailure

if TYPE_CHECKING:
    from ..config import RobotConfig

log = logging.getLogger("mrplan.robot")


@dataclass
class Inboxes:
    """What the robot reads: one inbox per key (None until opened; the execution's and the
    repair's only with ``--execute``)."""

    mission: Any = None
    control: Any = None
    proposal: Any = None
    plan: Any = None
    elites: Any = None
    #: ``--execute``: the team's events, the broker's ``exec`` control
    events: Any = None
    exec: Any = None
    #: ``--execute``: a repair by the team's problem and its elites
    repair: Any = None
    repair_elites: Any = None


class RobotSession:
    """One robot's connection to its team: settings, identity, the node, its inboxes."""

    def __init__(self, config: RobotConfig, rid: str, mid: str) -> None:
        self.rid, self.mid = rid, mid
        self.execute = config.execute
        self.settings = config.transport.settings(default_listen=[DEFAULT_PEER_LISTEN],
                                                  default_connect=[DEFAULT_BROKER_ENDPOINT])
        #: signing on (``--team``/``--key``): this robot's identity in the team
        self.identity = config.transport.identity(rid)
        #: the launcher's watch: a robot whose launcher died leaves
        self.parent = ParentWatch()
        self.node: Any = None
        self.boxes = Inboxes()
        #: the broker's liveliness token
        self.broker_watch: Any = None
        #: seconds the schedule kernels took to load (or compile)
        self.warm_s = 0.0

    def open(self) -> Any:
        """The kernels loaded, the session opened, every inbox subscribed; the node."""
        from transport.node import Node

        self.warm_s = warm_up()
        try:
            self.node = Node(self.settings, self.rid, self.mid, LinkFilter(self.rid, seed=0),
                             identity=self.identity)
        except TransportError:  # a --listen address in use: exit 2, the endpoint named
            raise
        except Exception as exc:  # zenoh.ZError: an endpoint in use, unreachable, bad config
            raise RobotFailure(f"cannot open the Zenoh session (listen {self.settings.listen}, "
                               f"connect {self.settings.connect}): "
                               f"{str(exc).split(' at ')[0]}", Exit.LOST) from None
        node, box = self.node, self.boxes
        k = node.keys
        # the newest two: the broker repeats a mission (2 MB at 1,000 plants) until the
        # robot reports it, and a robot compiling one must not find a queue of copies
        box.mission = node.inbox(k.mission, ("mission",), size=2)
        box.control = node.inbox(k.control, ("control",), size=64)
        box.proposal = node.inbox(k.proposal, ("proposal",), size=16)
        box.plan = node.inbox(k.plan, ("plan",), size=8)
        box.elites = node.inbox(k.elites("*"), ("elites",), size=512)
        self.broker_watch = node.watch(k.broker)
        if self.execute:  # from the start: an early event must not be missed
            box.events = node.inbox(k.events("*"), ("event",), size=4096)
            box.exec = node.inbox(k.exec, ("exec",), size=64)
            # with the session: a repair may come at any time
            box.repair = node.inbox(k.repair, ("mission",), size=4)
            box.repair_elites = node.inbox(k.repair_elites("*"), ("elites",), size=512)
        return node

    def close(self) -> None:
        if self.node is not None:
            self.node.close()
