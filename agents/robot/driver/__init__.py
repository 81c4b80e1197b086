"""The driver: the one place where a robot process's action meets the world.

The executor (``agents.robot.execute``) asks its driver to carry out *steps* (drive to the
next action's place; do the action there, from its place to its target place) and learns
what happened only from the driver's events: ``accepted``, ``started``, ``progress``,
``finished`` and ``failed`` (with a reason), each at a mission time. It never times an
action itself: the actual durations are the driver's. The driver also says the robot's state
(pose, ready, battery if known, error) and whether it answers at all (:attr:`DriverState.
alive`): a driver that stops answering makes the robot look frozen to the broker
(``agents.robot.execute``: its liveliness token goes), and its work is repaired around.

Drivers (``--driver``):

* ``sim`` (:mod:`.sim`, the default): today's simulation in the robot process: each step
  takes its planned time on the mission clock, changed by the ``late``/``slow``/``fail``
  faults of ``--faults``;
* ``zenoh`` (:mod:`.zenoh_link`): the driver protocol of docs/robots.md, spoken with a
  controller process (``mrplan controller``, or any program that speaks it) under
  ``robots/<id>/driver/``;
* ``ros2`` (:mod:`.ros2_link`): the same protocol as ROS 2 messages for zenoh-bridge-ros2dds:
  on the keys the bridge gives the driver node's topics, CDR of the declared types
  (:mod:`.ros2_cdr`), signed in the message (:mod:`.ros2_wire`; docs/robots.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

#: the drivers ``--driver`` takes
DRIVERS = ("sim", "zenoh", "ros2")

StepKind = Literal["travel", "work"]
EventKind = Literal["accepted", "started", "progress", "finished", "failed"]


@dataclass(frozen=True)
class Step:
    """What the executor asks of its driver: ``travel`` to ``place``, or ``work``: do
    ``action`` at ``place``, ending at ``target`` (a carry). ``expected_s``: the plan's
    duration (mission seconds); ``start_at``: the mission time the executor starts it at (a
    simulation keeps to it; a real robot starts when it can and says when)."""

    kind: StepKind
    action: str
    place: str
    place_xy: tuple[float, float] | None
    target: str
    target_xy: tuple[float, float] | None
    expected_s: float
    start_at: float
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DriverEvent:
    """What became of command ``command`` (a step), at mission time ``t``."""

    command: str
    event: EventKind
    t: float
    reason: str = ""
    fraction: float | None = None


@dataclass
class DriverState:
    """The robot as its driver last said: pose (x, y, heading), whether it can take work,
    battery (0..1) if known, its error; ``alive``: it answers (heard within the lease)."""

    pose: tuple[float, float, float] | None = None
    ready: bool = True
    battery: float | None = None
    error: str = ""
    alive: bool = True
    status: str = "idle"


class Driver(Protocol):
    """A robot's driver (see the module's docstring)."""

    name: str

    def start(self, step: Step, now: float) -> str:
        """Begin ``step`` (mission time ``now``); the command's id, which its events name."""

    def cancel(self, command: str, now: float) -> None:
        """Stop command ``command`` (nothing more of it is reported)."""

    def poll(self, now: float) -> list[DriverEvent]:
        """The events since the last call, in order (mission time ``now``)."""

    def state(self) -> DriverState:
        """The robot's state as last reported."""

    def close(self) -> None:
        """Let go of the driver (the robot leaves)."""
