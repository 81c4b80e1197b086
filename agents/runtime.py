"""Helpers shared by the distributed processes (broker, robots, launcher).

Nothing here imports zenoh.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from mission.problem import Problem
from mission.schedule import Evaluator

log = logging.getLogger(__name__)

BROKER = "broker"

def amended_in(data: Any) -> dict[str, Any] | None:
    """The amended mission a plan's JSON carries (``execution.mission``, a revision after
    ``mrplan amend``), read before the plan is checked against it; None when it has none."""
    ex = data.get("execution") if isinstance(data, dict) else None
    mission = ex.get("mission") if isinstance(ex, dict) else None
    return mission if isinstance(mission, dict) else None


def compile_amended(mission: dict[str, Any], source: str,
                    criteria: dict[str, float] | None,
                    last: tuple[str, Problem] | None = None) -> tuple[str, Problem]:
    """(digest, problem) of an amended mission compiled as every process compiles it (the
    robots and a restarted broker: ``source (amended)``, the run's criteria override);
    ``last`` again when it is the same content. A mission that does not compile is a
    :class:`~mission.errors.MissionError`."""
    from mission.problem import compile_mission
    from transport.messages import mission_digest

    digest = mission_digest(mission, criteria)
    if last is not None and last[0] == digest:
        return last
    return digest, compile_mission(mission, f"{source} (amended)", criteria)


def check_ids(mission_id: str, robot_ids: Sequence[str]) -> None:
    """The mission id and robot ids must be usable as Zenoh key chunks (MissionError)."""
    from mission.errors import Issue, MissionError
    from transport.keys import check_chunk

    issues: list[Issue] = []
    for what, value in [("mission id", mission_id)] + [("robot id", r) for r in robot_ids]:
        try:
            check_chunk(value, what)
        except ValueError as exc:
            issues.append(Issue("--mission-id" if what == "mission id" else "robots", str(exc)))
    if issues:
        raise MissionError(issues)


def alternatives_ids(problem: Problem, alternatives: Sequence[Any]) -> list[list[str]]:
    """Stage 1's root alternatives as sorted action ids (what the broker publishes)."""
    return [sorted(problem.action_ids[a] for a in alt.actions) for alt in alternatives]


_WARM = {
    "name": "warm-up",
    "robots": [{"id": "r", "type": "t", "start": "a", "speed_mps": 1.0, "power_w": 1.0}],
    "locations": {"a": [0, 0], "b": [1, 0]},
    "tree": {"id": "m", "q": "AND", "children": [{"action": "x"}, {"action": "y"}]},
    "actions": [
        {"id": "x", "at": "a", "to": "b", "quality": 1, "by": {"t": {"duration_s": 1, "cost_kj": 1}}},
        {"id": "y", "at": "b", "quality": 1, "by": {"t": {"duration_s": 1, "cost_kj": 1}}},
    ],
    "precedence": [["x", "y"]],
}


def warm_up() -> float:
    """Load (or compile) the schedule kernels on a two-action mission, before the clock runs."""
    t0 = time.perf_counter()
    from agents.search.greedy import greedy_insertion
    from mission.problem import compile_mission

    p = compile_mission(dict(_WARM), "warm-up")
    ev = Evaluator(p)
    ev.evaluate(((0, 1),))
    greedy_insertion(p, [0, 1], ev)
    return time.perf_counter() - t0


def mrplan_command() -> str:
    """``mrplan`` as a user can paste it: the venv's own when ``mrplan`` on the PATH is not
    this one (``make run-greenhouse`` runs ``.venv/bin/mrplan`` with no venv active)."""
    import shutil
    from pathlib import Path

    mine = Path(sys.executable).parent / "mrplan"
    found = shutil.which("mrplan")
    if not mine.exists() or (found is not None and Path(found).resolve() == mine.resolve()):
        return "mrplan"
    try:
        return str(mine.relative_to(Path.cwd()))
    except ValueError:
        return str(mine)


def kernels_cold() -> bool:
    """Whether numba's cache lacks the schedule kernels (a fresh clone or install): their
    index files sit beside the sources, in ``mission/schedule/__pycache__``."""
    from pathlib import Path

    import mission.schedule as sched

    cache = Path(sched.__file__).parent / "__pycache__"
    return not any(cache.glob("kernels.*.nbi"))


def warm_all(seed: int = 0, routing: bool = True) -> float:
    """Compile every kernel into numba's cache once, in this process: each operator once on
    a generated greenhouse of 406 actions (large enough for the operators of large
    missions), then stage 1 and the construction, then each operator once on a small
    routing mission (the fast path's kernels: 13 ms once cached, about 130 s of CPU to
    compile on this 2-core machine, so ``routing=False`` leaves them out where the mission
    cannot use them: :func:`routing_possible`).

    The launcher calls it before it starts the robots: 32 processes compiling the same
    kernels at the same moment write numba's cache over each other (measured: four robots
    of 32 died with "no compiled object yet" errors, and each spent 5 s of CPU compiling).
    With the cache warm it costs about 0.8 s of CPU."""
    import numpy as np

    from agents.search.cbm import CBMAgent, CBMConfig
    from mission.decompose import decompose
    from mission.problem import compile_mission
    from scenarios.greenhouse import generate_greenhouse

    t0 = time.perf_counter()
    if kernels_cold():
        log.info("schedule kernels: compiling them into numba's cache, once per install "
                 "(about a minute of CPU; `make install` does it beforehand)")
    warm_up()
    team = {"ugv": 2, "mobile_manipulator": 1, "stationary_manipulator": 1}
    p = compile_mission(generate_greenhouse(58, 15, team, seed=1), "warm-up")
    agent = CBMAgent("warm-up", p, decompose(p, mu=10, k=5), np.random.default_rng(seed),
                     CBMConfig(population=4))
    agent.initialise()
    _apply_every_operator(agent, np.random.default_rng(seed + 1))
    if not routing:
        return time.perf_counter() - t0
    # a routing mission (no precedence): the fast path's kernels (route search, O(1) moves),
    # which no greenhouse uses; else the first routing run or test compiles them, each
    # process of a team (or worker of the tests) at the same moment
    rp = compile_mission(_warm_routing(np.random.default_rng(seed)), "warm-up routing")
    agent = CBMAgent("warm-up", rp, decompose(rp, mu=10, k=5),
                     np.random.default_rng(seed), CBMConfig(population=4))
    agent.initialise()
    _apply_every_operator(agent, np.random.default_rng(seed + 2))
    return time.perf_counter() - t0


def routing_possible(problem: Problem) -> bool:
    """Whether the routing fast path may apply (no precedence at all): else its kernels
    need no warming before a run."""
    return int(problem.pred_ptr[-1]) == 0


def _apply_every_operator(agent: Any, rng: Any) -> None:
    if agent.population:
        first, last = agent.population[0], agent.population[-1]
        for op in agent.ops:
            if op.applicable(agent.ctx):
                if op.kind == "crossover":
                    op.fn(first, last, agent.ctx, rng)
                else:
                    op.fn(first, agent.ctx, rng)


def _warm_routing(rng: Any) -> dict[str, Any]:
    """A 12-customer, 2-depot capacitated routing mission with a working-time limit."""
    from scenarios.cmdvrp import Customer, MDVRPInstance, mdvrp_mission

    xy = rng.uniform(0.0, 50.0, size=(14, 2)).round(1)
    customers = [Customer(id=i + 1, x=float(x), y=float(y), service=2.0, demand=3.0,
                          depots=[0, 1])
                 for i, (x, y) in enumerate(xy[2:])]
    inst = MDVRPInstance("warm-up", 2, customers, [(float(x), float(y)) for x, y in xy[:2]],
                         [(400.0, 20.0), (400.0, 20.0)])
    return mdvrp_mission(inst, capacitated=True)


# --------------------------------------------------------------------------- processes


class ParentWatch:
    """Ends a child whose launcher died: ``MRPLAN_PARENT_PID`` names the launcher."""

    def __init__(self) -> None:
        pid = os.environ.get("MRPLAN_PARENT_PID")
        self.pid = int(pid) if pid and pid.isdigit() else None
        self._next = 0.0

    def gone(self) -> bool:
        if self.pid is None:
            return False
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + 0.5
        if os.getppid() != self.pid:
            return True
        return False


#: the niceness a robot process adds to its own when started by ``mrplan run`` (the
#: environment variable's value): on one machine the broker, whom every robot waits on at
#: consensus, runs first; the robots' searches take the rest of the CPU
NICE_ENV = "MRPLAN_ROBOT_NICE"


def nice_from_env() -> None:
    """Lower this process's priority by ``$MRPLAN_ROBOT_NICE`` (unset: unchanged)."""
    value = os.environ.get(NICE_ENV, "")
    if value.isdigit() and int(value) > 0:
        try:
            os.nice(min(int(value), 19))
        except OSError:
            pass


def terminate_on_sigterm() -> None:
    """SIGTERM (and SIGHUP) raise KeyboardInterrupt in the main thread: clean shutdown, exit
    130 (``agents.interrupt``)."""
    from .interrupt import install

    install()


def cpu_times() -> dict[str, float]:
    """Process CPU (all threads, Zenoh's included) and this (main) thread's CPU, seconds."""
    return {"process_cpu_s": time.process_time(), "main_thread_cpu_s": time.thread_time()}


def peak_rss_mb() -> float | None:
    """This process's peak resident memory (``VmHWM``), MB; None where /proc has none."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def thread_count() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


def usable_cores() -> int:
    """The cores this process may run on (its affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


#: processes per core up to which the links keep their 1-s lease (``crowded_lease_ms``)
LEASE_CROWD = 4


def crowded_lease_ms(robots: int, cores: int | None = None) -> int | None:
    """The lease every process of a run takes (``transport.config.LEASE_ENV``) when its
    robot processes and broker crowd the cores more than LEASE_CROWD to one: a second per
    LEASE_CROWD processes a core (33 on 2 cores: 5 s). Starved of CPU for over a second, a
    process missed its keep-alives and the whole team lost its tokens at consensus
    (1,000 plants, 32 robots on 2 cores: twice in one run, every robot "lost"). None: the
    cores are not that crowded, the 1-s lease stays."""
    from transport.config import LEASE_MS, ZENOH_DEFAULT_LEASE_MS

    cores = usable_cores() if cores is None else cores
    per_core = (robots + 1) / cores
    if per_core <= LEASE_CROWD:
        return None
    return min(LEASE_MS * math.ceil(per_core / LEASE_CROWD), ZENOH_DEFAULT_LEASE_MS)


def crowded_env(env: dict[str, str], robots: int) -> dict[str, str]:
    """``env`` with the crowded cores' lease (:func:`crowded_lease_ms`) for every child of
    a run alike, unless it names one already."""
    from transport.config import LEASE_ENV

    if (lease := crowded_lease_ms(robots)) is not None:
        env.setdefault(LEASE_ENV, str(lease))
    return env


def crowding(robots: int, cores: int | None = None) -> str | None:
    """What to tell the operator when the robot processes outnumber the cores (None: they
    do not): each robot gets a fraction of a core, and its start-up and search slow down
    by as much (docs/distributed.md, "Where the time goes")."""
    cores = usable_cores() if cores is None else cores
    if robots <= cores:
        return None
    return (f"{robots} robot processes and the broker on {cores} core{'s' if cores > 1 else ''}: "
            f"each robot gets about 1/{math.ceil(robots / cores)} of a core, so it is ready "
            f"and searches that much slower (one process, `mrplan plan`, uses the cores "
            f"better here)" + (f"; links' lease {lease / 1000:g} s, not 1 s"
                               if (lease := crowded_lease_ms(robots, cores)) else ""))
