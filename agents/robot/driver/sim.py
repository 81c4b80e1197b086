"""``--driver sim``: the simulation that carried every action before drivers existed.

Each step takes its planned time on the mission clock from the time the executor starts it
(``Step.start_at``): a drive its planned travel time, an action its planned duration. The
execution faults of ``--faults`` act here, in the world and not in the executor:
``slow:ROBOT*F`` (every drive and action F times as long), ``late:ROBOT:ACTION+S`` (its first
attempt S mission seconds longer), ``fail:ROBOT:ACTION`` (its first attempt fails at its
end). Events carry the exact mission times (a finish at start + duration, not when it was
noticed), so a run's times are the plan's own where nothing interferes.
"""

from __future__ import annotations

from dataclasses import dataclass

from transport.faults import FaultPlan

from . import DriverEvent, DriverState, Step


@dataclass
class _Running:
    command: str
    step: Step
    start: float
    end: float
    fails: bool
    told_start: bool = False


class SimDriver:
    """The simulated driver of robot ``rid`` under ``faults``."""

    name = "sim"

    def __init__(self, rid: str, faults: FaultPlan | None = None) -> None:
        self.rid = rid
        self.faults = faults or FaultPlan()
        self.cur: _Running | None = None
        self.n = 0
        #: actions whose work was started (``late`` and ``fail`` hit the first attempt)
        self.started: dict[str, int] = {}
        self.pose: tuple[float, float, float] | None = None

    def _slow(self) -> float:
        f = 1.0
        for s in self.faults.slow:
            if s.robot == self.rid:
                f *= s.factor
        return f

    def start(self, step: Step, now: float) -> str:
        self.n += 1
        cid = f"sim-{self.n}"
        d = step.expected_s * self._slow()
        fails = False
        if step.kind == "work":
            attempt = self.started.get(step.action, 0) + 1
            self.started[step.action] = attempt
            d += sum(late.by for late in self.faults.late
                     if late.robot == self.rid and late.action == step.action and attempt <= 1)
            fails = attempt == 1 and any(f.robot == self.rid and f.action == step.action
                                         for f in self.faults.fail)
        self.cur = _Running(cid, step, step.start_at, step.start_at + d, fails)
        return cid

    def cancel(self, command: str, now: float) -> None:
        if self.cur is not None and self.cur.command == command:
            self.cur = None

    def poll(self, now: float) -> list[DriverEvent]:
        c = self.cur
        if c is None:
            return []
        out: list[DriverEvent] = []
        if not c.told_start:
            c.told_start = True
            out += [DriverEvent(c.command, "accepted", c.start),
                    DriverEvent(c.command, "started", c.start)]
        if now >= c.end:
            self.cur = None
            if c.fails:
                out.append(DriverEvent(c.command, "failed", c.end, "fault: fail"))
            else:
                out.append(DriverEvent(c.command, "finished", c.end))
                xy = c.step.target_xy if c.step.kind == "work" else c.step.place_xy
                if xy is not None:
                    self.pose = (xy[0], xy[1], 0.0)
        return out

    def state(self) -> DriverState:
        busy = self.cur is not None
        return DriverState(pose=self.pose, status=("moving" if busy and self.cur is not None
                                                   and self.cur.step.kind == "travel"
                                                   else "working" if busy else "idle"))

    def close(self) -> None:
        self.cur = None
