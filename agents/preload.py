"""The mission compiled once by the launcher before it forks its robots (``agents.forkstart``).

Every robot compiles the mission the broker publishes (0.35-0.45 s of CPU at 1,000 plants,
half its build); 32 of them on 2 cores are 7 s of wall. ``mrplan run`` has the mission's
file already: it compiles the mission the broker will publish for the whole roster (the
same dict, ``agents.roster.roster_mission``, the same source and criteria) once, before the
fork, and each forked robot takes that compile (copy-on-write) when the mission it is sent
has exactly that digest (``transport.messages.mission_digest``, which the robot has checked
against the message's content) and source. Any other mission (a new roster, another
broker's, a robot started by hand) is compiled as before. Nothing crosses the network: it
is the robot's own code and memory, made before it was forked.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from mission.problem import Problem, compile_mission

log = logging.getLogger(__name__)

#: (digest, source) -> the compiled mission
_compiled: dict[tuple[str, str], Problem] = {}


def prepare(base: Problem, robots: Sequence[str], criteria: dict[str, float] | None) -> float:
    """Compile the mission the broker publishes first (every robot of ``base``); seconds."""
    from transport.messages import mission_digest

    from .roster import roster_mission

    t0 = time.perf_counter()
    data = roster_mission(base, robots)
    _compiled[(mission_digest(data, criteria), base.source)] = compile_mission(
        data, base.source, criteria)
    return time.perf_counter() - t0


def take(digest: str, source: str) -> Problem | None:
    """The compile of the mission with this digest and source, if the launcher made it (once:
    a later build compiles its own)."""
    return _compiled.pop((digest, source), None)
