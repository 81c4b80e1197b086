"""The processes' phases, the protocol's words for them: the broker's :class:`Phase` (the
``status`` of its status object) and the robot's :class:`RobotPhase` (the ``phase`` of its
progress and state messages). Both are string enums equal to those strings, so a document
read from the wire compares with them as it is; every process imports them from here
(``agents.broker.state`` and ``agents.robot.phase`` name them too). Their transitions are
drawn in docs/architecture.md."""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

from mission.compat import StrEnum

if TYPE_CHECKING:
    from transport.messages import RobotPhaseName


class Phase(StrEnum):
    """The broker's phase: the ``status`` of its status object (the same strings)."""

    WAITING = "waiting"
    PLANNING = "planning"
    CONSENSUS = "consensus"
    DONE = "done"
    REPLANNING = "replanning"
    #: the robots carry the plan out (``--execute``)
    EXECUTING = "executing"
    FAILED = "failed"


class RobotPhase(StrEnum):
    """A robot's phase: the ``phase`` of its progress messages (the same strings)."""

    WAITING = "waiting"
    SEARCHING = "searching"
    #: its iteration budget is used
    DONE = "done"
    #: its archive is sent
    FINAL = "final"
    ACKED = "acked"
    REJECTED = "rejected"
    #: left out of the roster in force
    BENCHED = "benched"
    SERVING = "serving"
    LEAVING = "leaving"
    ERROR = "error"

    @property
    def wire(self) -> RobotPhaseName:
        """The phase as the messages' typed ``phase`` carries it."""
        return cast("RobotPhaseName", self.value)
