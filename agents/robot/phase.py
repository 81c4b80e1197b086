"""A robot's phase (:class:`RobotPhase`, from ``agents.phases``), the team's gossip budget,
its exit statuses and failures."""

from __future__ import annotations

from agents.exits import Exit

from ..phases import RobotPhase

PROGRESS_HZ = 2.0
#: progress of the whole team, messages a second: a robot of n publishes it at most
#: min(PROGRESS_HZ, TEAM_PROGRESS_PER_S / n) times a second (a phase change at once), so
#: that the broker, which decodes every one, takes in at most this many whatever the team
#: (32 robots at 2 Hz: 64 a second, into a broker that had 1/33 of two cores)
TEAM_PROGRESS_PER_S = 16.0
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


def progress_interval(team: int) -> float:
    """Seconds between two progress messages of one robot of ``team`` (phase changes aside):
    the team's progress budget shared among its robots, at most PROGRESS_HZ a second."""
    return max(1.0 / PROGRESS_HZ, max(team, 1) / TEAM_PROGRESS_PER_S)


def final_plans(team: int) -> int:
    """How many plans one robot of ``team`` sends at "stop"."""
    return max(FINAL_MIN, FINAL_PLANS // max(team, 1))
