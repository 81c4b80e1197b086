"""A robot's phase (the ``phase`` of its progress messages: the same strings), its exit
statuses and failures."""

from __future__ import annotations

from enum import StrEnum

PROGRESS_HZ = 2.0
EXIT_OK, EXIT_MISSION, EXIT_LOST = 0, 2, 4


class RobotPhase(StrEnum):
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


#: phases in which the robot searches
SEARCHING = (RobotPhase.SEARCHING,)


class RobotFailure(Exception):
    def __init__(self, message: str, code: int = EXIT_MISSION) -> None:
        super().__init__(message)
        self.code = code


class Leave(Exception):
    """No broker for too long, with a consensus in hand: leave quietly."""
