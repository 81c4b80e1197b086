"""The driver protocol's messages: a robot process and its controller (docs/robots.md).

Four kinds, each a versioned pydantic model like every mrplan message (``v``, ``kind``,
``sender``, ``mission_id``, ``seq``, ``t``) and carried by the same codec
(:mod:`transport.messages`, signed by :mod:`transport.envelope` when the team signs):

* ``drive`` (robot -> controller, ``robots/<id>/driver/command``): start a step (``travel``
  to a place, or ``work``: the action itself, from its place to its target place) with its
  expected duration, or cancel one;
* ``driver_event`` (controller -> robot, ``.../driver/events``): ``accepted``, ``started``,
  ``progress``, ``finished``, ``failed`` (with a reason) of one command;
* ``driver_state`` (controller -> robot, ``.../driver/state``): pose, ready, battery, error;
* ``heartbeat`` (controller -> robot, ``.../driver/heartbeat``): answering, 4 times a second.

Everything is bounded (ids, texts, parameters, numbers finite): the controller is another
process, maybe another program, and nothing it says is trusted beyond its schema. This
module imports nothing of the project's (``transport.messages`` imports it).
"""

from __future__ import annotations

import time
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

#: the most a command's or an event's duration, time or coordinate may be
MAX_SECONDS = 1e7
MAX_COORD = 1e7
#: parameters of a command: a few short scalars
MAX_PARAMS = 32

Count = Annotated[int, Field(ge=0, lt=2**63)]
Id = Annotated[str, Field(min_length=1, max_length=200)]
#: an action id or nothing (a cancel names no action)
MaybeId = Annotated[str, Field(max_length=200)]
#: a command's id: drawn fresh by the robot for every command (an event of another
#: command, a replay of an older one, matches none)
CommandId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
Seconds = Annotated[float, Field(ge=0, le=MAX_SECONDS, allow_inf_nan=False)]
Coord = Annotated[float, Field(ge=-MAX_COORD, le=MAX_COORD, allow_inf_nan=False)]
Text = Annotated[str, Field(max_length=1000)]
Fraction = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
Param = Annotated[str, Field(max_length=200)] | bool | int | float
#: x, y (metres, the mission's frame; a list on the wire: msgpack has no tuples)
XY = Annotated[list[Coord], Field(min_length=2, max_length=2)]
#: x, y and heading (radians)
Pose = Annotated[list[Coord], Field(min_length=3, max_length=3)]


class _DriverMsg(BaseModel):
    """The fields every mrplan message has (``transport.messages._Msg``'s, repeated here so
    that this module imports nothing)."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    v: Literal[1] = 1
    sender: Id
    mission_id: Id
    seq: Count = 0
    t: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(default_factory=time.time)
    revision: Annotated[int, Field(ge=0, lt=2**31)] = 0


class DriveMsg(_DriverMsg):
    """Robot -> its controller: ``start`` a step, or ``cancel`` command ``id``."""

    kind: Literal["drive"] = "drive"
    command: Literal["start", "cancel"]
    id: CommandId
    action: MaybeId = ""
    #: ``travel``: drive to ``place``; ``work``: do ``action`` at ``place``, ending at
    #: ``target`` (a carry moves the robot while it works)
    step: Literal["travel", "work"] = "work"
    place: MaybeId = ""
    place_xy: XY | None = None
    target: MaybeId = ""
    target_xy: XY | None = None
    #: what the plan expects, in mission seconds
    expected_s: Seconds = 0.0
    #: mission seconds per wall second (the run's speed-up; 1 on a real robot)
    time_scale: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)] = 1.0
    #: the robot's mission time when it sent this
    mission_t: Seconds = 0.0
    #: the robot's speed in the mission (m/s; 0: it does not move)
    speed_mps: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False)] = 0.0
    params: Annotated[dict[Annotated[str, Field(min_length=1, max_length=64)], Param],
                      Field(max_length=MAX_PARAMS)] = Field(default_factory=dict)


class DriverEventMsg(_DriverMsg):
    """Controller -> its robot: what became of command ``command``."""

    kind: Literal["driver_event"] = "driver_event"
    command: CommandId
    action: MaybeId = ""
    event: Literal["accepted", "started", "progress", "finished", "failed"]
    #: the controller's wall clock (time.time()) when it happened
    stamp: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    #: ``progress``: the share of the step done
    fraction: Fraction | None = None
    #: ``failed``: why (a refusal, a fault, a cancel)
    reason: Text = ""


class DriverStateMsg(_DriverMsg):
    """Controller -> its robot: where it is and whether it can work (5 Hz)."""

    kind: Literal["driver_state"] = "driver_state"
    #: x, y (metres, the mission's frame) and heading (radians)
    pose: Pose | None = None
    ready: bool = True
    #: state of charge, 0..1, if known
    battery: Fraction | None = None
    #: idle, moving, working or error
    status: Literal["idle", "moving", "working", "error"] = "idle"
    error: Text = ""
    #: the command it carries out ("" when idle)
    command: Annotated[str, Field(max_length=64)] = ""
    stamp: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0


class HeartbeatMsg(_DriverMsg):
    """Controller -> its robot: it answers (4 Hz); its count and current command."""

    kind: Literal["heartbeat"] = "heartbeat"
    n: Count = 0
    command: Annotated[str, Field(max_length=64)] = ""
