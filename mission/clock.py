"""The mission clock of an execution: mission seconds from a wall-clock origin, run at a
speed-up (``--execute --speedup``). The broker, the robots, their drivers, the status's
readers and the console all read mission time through :class:`MissionClock`."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

__all__ = ["MissionClock", "speedup_or_none"]


def speedup_or_none(value: Any) -> float | None:
    """``value`` as a speed-up: a positive finite number, else None (a plan from the
    network is taken as written: ``True`` or ``"4"`` is no speed-up)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) \
            or not math.isfinite(value) or value <= 0:
        return None
    return float(value)


@dataclass(frozen=True)
class MissionClock:
    """Mission time ``(wall - t0) * speedup``, never before 0."""

    #: wall clock (Unix s) of mission time 0 (the plan's ``started_at``)
    t0: float
    speedup: float = 1.0

    def at(self, wall: float) -> float:
        """Mission seconds at wall time ``wall`` (0 before the origin)."""
        return max(self.since(wall), 0.0)

    def since(self, wall: float) -> float:
        """Mission seconds at ``wall`` from the origin, negative before it."""
        return (wall - self.t0) * self.speedup

    def now(self) -> float:
        """Mission seconds now."""
        return self.at(time.time())
