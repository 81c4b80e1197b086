"""The executor's side of its driver (``agents.robot.driver``): which driver, the steps it
is given, and what the robot does when its driver stops answering.

The steps are built from the mission in force (the amended one after ``mrplan amend``): a
drive to the action's place (``travel``, its planned travel time), the action itself
(``work``: from its place to its target place, its planned duration), with the robot's
speed. A driver that stops answering (:attr:`~agents.robot.driver.DriverState.alive`
false: its controller's token gone, or no heartbeat within the lease) makes the robot look
frozen: it withdraws its liveliness token, so that the broker sees it lost exactly as it
sees a frozen robot within the lease, and repairs the plan around it; the command in flight
is cancelled. When the driver answers again the token is declared again (the broker takes
the robot back with a revision). A driver that refuses the same action
:data:`MAX_REFUSALS` times is given up for the run: the robot stays withdrawn.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING, Any

from transport.faults import FaultPlan

from .driver import Driver, Step, StepKind
from .driver.sim import SimDriver

if TYPE_CHECKING:
    from mission.clock import MissionClock
    from mission.problem import Problem

    from .main import Robot

log = logging.getLogger("mrplan.robot")

#: a driver never heard from this long (wall seconds) after execution began is lost
GRACE_S = 20.0
#: a driver that refuses (or fails before starting) the same action this often is given up
MAX_REFUSALS = 3


def make_driver(r: Robot, clock: MissionClock, faults: FaultPlan,
                speed_mps: float) -> Driver:
    """The driver ``--driver`` names, for robot ``r`` on the mission clock ``clock``."""
    name = r.config.driver
    if name == "sim":
        return SimDriver(r.rid, faults)
    if name == "zenoh":
        from .driver.zenoh_link import ZenohDriver

        return ZenohDriver(r.node, r.rid, clock, speed_mps, lease_s=r.config.driver_lease)
    if name == "ros2":
        from .driver.ros2_link import Ros2Driver

        return Ros2Driver(r.node, r.rid, clock, speed_mps, lease_s=r.config.driver_lease)
    raise ValueError(f"--driver {name!r}: one of sim, zenoh, ros2")


def step_of(problem: Problem, rid: str, kind: StepKind, action: str, expected_s: float,
            start_at: float, where: tuple[float, float] | None = None) -> Step:
    """The step ``kind`` of ``action`` for robot ``rid`` (places and coordinates from the
    mission; an action the mission does not know goes without them); ``where``: the robot's
    position as the executor knows it (parameters ``from_x``, ``from_y``)."""
    params = {} if where is None else {"from_x": where[0], "from_y": where[1]}
    i = problem.action_index.get(action)
    if i is None:
        return Step(kind, action, "", None, "", None, expected_s, start_at, params)
    at, to = int(problem.at[i]), int(problem.to[i])

    def xy(loc: int) -> tuple[float, float]:
        return float(problem.loc_xy[loc][0]), float(problem.loc_xy[loc][1])

    place, target = problem.loc_names[at], problem.loc_names[to]
    if kind == "travel":
        return Step(kind, action, place, xy(at), place, xy(at), expected_s, start_at, params)
    return Step(kind, action, place, xy(at), target, xy(to), expected_s, start_at, params)


def work_duration(problem: Problem, rid: str, action: str, planned: float) -> float:
    """How long robot ``rid`` takes for ``action`` by the mission: a revision's entry for
    an action that was running at its snapshot spans from its start to the snapshot's
    projection, not the work (a failed attempt redone under that revision would take the
    span: docs/distributed.md, the soak's seed 10128); ``planned`` where the mission does
    not say."""
    i, j = problem.action_index.get(action), problem.robot_index.get(rid)
    if i is None or j is None:
        return planned
    d = float(problem.duration[i, j])
    return d if math.isfinite(d) else planned


def robot_speed(problem: Problem, rid: str) -> float:
    j = problem.robot_index.get(rid)
    return float(problem.speed[j]) if j is not None else 0.0


def start_xy(problem: Problem, rid: str) -> tuple[float, float] | None:
    """Where robot ``rid`` starts (its ``start`` place)."""
    j = problem.robot_index.get(rid)
    if j is None:
        return None
    loc = int(problem.start[j])
    return float(problem.loc_xy[loc][0]), float(problem.loc_xy[loc][1])


class Liveness:
    """Whether robot ``r``'s driver answers, and the robot's token to match."""

    def __init__(self, r: Robot) -> None:
        self.r = r
        self.since = time.monotonic()
        self.seen = False
        #: withdrawn (its token gone) because the driver does not answer
        self.down = False
        #: given up for the run (refusals): never back
        self.out = False
        self.lost: list[dict[str, Any]] = []

    def ok(self, driver: Driver, now: float) -> bool:
        """Whether the robot may go on with its driver now (see the module's docstring)."""
        if self.out:
            return False
        alive = driver.state().alive
        if alive:
            self.seen = True
            if self.down:
                self.down = False
                self.r.node.token(self.r.node.keys.robot(self.r.rid))
                log.warning("my driver answers again at %.1f s: back in the execution", now)
                self.lost[-1]["back_t"] = round(now, 3)
            return True
        if not self.down and (self.seen or time.monotonic() - self.since > GRACE_S):
            self.withdraw(now, "my driver stopped answering" if self.seen
                          else f"my driver never answered within {GRACE_S:g} s")
        return False

    def withdraw(self, now: float, why: str, for_good: bool = False) -> None:
        """Out of the execution: the robot's token goes (the broker repairs around it)."""
        self.out = self.out or for_good
        if self.down:
            return
        self.down = True
        self.lost.append({"t": round(now, 3), "why": why})
        log.error("%s at %.1f s: I withdraw my token (the broker repairs around me)%s", why,
                  now, "" if not for_good else " for the rest of the run")
        self.r.node.drop_token(self.r.node.keys.robot(self.r.rid))
