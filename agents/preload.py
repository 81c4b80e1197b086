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

*The start of a large mission too* (:class:`Start`). Above ``CBMConfig.big`` actions the
broker sends its stage 1, the first plan of each alternative and the relaxation's split
with the mission, and every robot checked them: the stage 1 against its compile (0.26
CPU-s at 1,000 plants), each plan a genotype completing the task tree (0.1 CPU-s for the
six), 32 times over on two cores (about 6 s of wall). The launcher now makes them before
the fork (``start``: the broker's own ``agents.broker.rosters.start_of``); the forked
broker takes them instead of making them again (its compile too), and a robot takes the
stage 1 when the broker's is exactly the one made here (:func:`stage1_for`) and a plan
without the tree check when it is exactly one made and checked here (:func:`known_plan`);
anything else it checks as before.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from mission.check import valid_genotype
from mission.decompose import Decomposition
from mission.problem import Problem, compile_mission
from mission.schedule import Routes
from transport.messages import Elite, Stage1

log = logging.getLogger(__name__)


@dataclass
class Start:
    """What the broker sends with a large mission besides it: stage 1 (``dec``, packed as
    ``stage1``) for ``mu`` and ``k``, the first plans above ``big`` actions and the split."""

    mu: int
    k: int
    big: int | None
    dec: Decomposition
    stage1: Stage1 | None
    first_plans: list[Elite]
    split_plans: list[Elite]


@dataclass
class Preloaded:
    """The launcher's compile of a mission, its :class:`Start` if made, and the plans of it
    checked here (frozen routes, as ``valid_genotype`` returns them)."""

    problem: Problem
    start: Start | None = None
    known: set[Routes] = field(default_factory=set)


#: (digest, source) -> what the launcher made of that mission
_compiled: dict[tuple[str, str], Preloaded] = {}
#: what this process took (``take``): the stage 1 and plans a robot may take without checks
_taken: Preloaded | None = None


def prepare(base: Problem, robots: Sequence[str], criteria: dict[str, float] | None,
            start: Callable[[Problem], Start | None] | None = None) -> float:
    """Compile the mission the broker publishes first (every robot of ``base``) and make its
    ``start`` (the broker's, for a large mission); seconds."""
    from transport.messages import mission_digest

    from .roster import roster_mission

    t0 = time.perf_counter()
    data = roster_mission(base, robots)
    pre = Preloaded(compile_mission(data, base.source, criteria))
    pre.start = start(pre.problem) if start is not None else None
    if pre.start is not None:
        for e in [*pre.start.first_plans, *pre.start.split_plans]:
            routes = valid_genotype(pre.problem, e.routes)
            if routes is not None:
                pre.known.add(routes)
    _compiled[(mission_digest(data, criteria), base.source)] = pre
    return time.perf_counter() - t0


def take(digest: str, source: str) -> Problem | None:
    """The compile of the mission with this digest and source, if the launcher made it (once:
    a later build compiles its own)."""
    global _taken
    got = _compiled.pop((digest, source), None)
    if got is None:
        return None
    _taken = got
    return got.problem


def take_start(digest: str, source: str, mu: int, k: int, big: int | None) -> Preloaded | None:
    """The broker's: the launcher's compile and start of this mission (once), if it made
    them for these ``mu``, ``k`` and ``big``."""
    got = _compiled.get((digest, source))
    st = got.start if got is not None else None
    if st is None or (st.mu, st.k, st.big) != (mu, k, big):
        return None
    del _compiled[(digest, source)]
    return got


def stage1_for(problem: Problem, stage1: Stage1 | None, mu: int, k: int
               ) -> Decomposition | None:
    """The launcher's stage 1 of ``problem`` (the compile this robot took), when the
    broker's is exactly it (the same ``mu`` and ``k``, the same packed content)."""
    pre = _taken
    st = pre.start if pre is not None and pre.problem is problem else None
    if st is None or stage1 is None or st.stage1 is None or (st.mu, st.k) != (mu, k):
        return None
    return st.dec if stage1 == st.stage1 else None


def known_plan(problem: Problem, routes: object) -> Routes | None:
    """``routes`` as ``valid_genotype`` would return them, when they are exactly one of the
    plans of ``problem`` the launcher made and checked (else None: check them)."""
    pre = _taken
    if pre is None or pre.problem is not problem or not pre.known:
        return None
    try:
        fr = tuple(tuple(int(a) for a in r) for r in routes)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return None
    return fr if fr in pre.known else None
