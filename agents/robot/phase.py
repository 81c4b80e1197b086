"""A robot's phase (:class:`RobotPhase`, from ``agents.phases``), the team's gossip budget,
its exit statuses and failures."""

from __future__ import annotations

from agents.exits import Exit

from ..phases import RobotPhase

PROGRESS_HZ = 2.0
#: gossip budget of the whole team: elites messages per second and bytes per second. Each
#: robot of n sends at most one elites message every max(n / E, n * size / B) seconds (the
#: newest waits, superseding older ones), so that what a robot sends falls as 1/n and what
#: it receives stays under E messages and B bytes a second however large the team
TEAM_ELITES_PER_S = 8.0
TEAM_ELITE_BYTES_PER_S = 128 * 1024
#: the archives sent at "stop" hold at most max(FINAL_MIN, FINAL_PLANS // n) plans each
#: (the best by the mission's criteria): the broker re-evaluates every one of them
FINAL_PLANS = 200
FINAL_MIN = 8


#: phases in which the robot searches
SEARCHING = (RobotPhase.SEARCHING,)


class RobotFailure(Exception):
    def __init__(self, message: str, code: int = Exit.INPUT) -> None:
        super().__init__(message)
        self.code = code


class Leave(Exception):
    """No broker for too long, with a consensus in hand: leave quietly."""


def elites_interval(team: int, size: int) -> float:
    """Seconds between two elites messages of one robot of ``team`` (its last was ``size``
    bytes): the team's gossip budget shared among its robots."""
    n = max(team, 1)
    return max(n / TEAM_ELITES_PER_S, n * size / TEAM_ELITE_BYTES_PER_S)


def final_plans(team: int) -> int:
    """How many plans one robot of ``team`` sends at "stop"."""
    return max(FINAL_MIN, FINAL_PLANS // max(team, 1))
