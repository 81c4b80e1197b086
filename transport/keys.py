"""The Zenoh key space of one mission: every key lives under ``mrplan/<mission_id>/``.

Contract keys: ``robots/<robot_id>`` (a liveliness token per robot process) and ``result``
(the broker's queryable: the plan, or a status object before consensus). The others are
the runtime's own:

======================== ========== ==================================================
key                      who puts   what
======================== ========== ==================================================
``broker``               broker     liveliness token of the broker
``mission``              broker     the mission, stage 1's alternatives (put + queryable)
``status``               broker     the status object, always (queryable, JSON)
``control``              broker     "stop": planning is over, send your archive
``proposal``             broker     the final plan proposed for consensus
``elites/<robot_id>``    robot      elite genotypes and weight matrix (mimetism)
``progress/<robot_id>``  robot      best makespan/cost, counters, at most a few Hz
``final/<robot_id>``     robot      the robot's archive and stats, after "stop"
``acks/<robot_id>``      robot      acknowledgement of its own schedule in the proposal
``schedules/<robot_id>`` robot      its own schedule (queryable, with ``--serve``)
``state/<robot_id>``     robot      what it holds: roster, elites, archive, last proposal
                                    and plan (queryable: a restarted broker reads it)
``plan``                 broker     the plan in force after consensus and every replan
``faults``               launcher   a process fault it applied (kill, stop, cont)
``events/<robot_id>``    robot      execution events: started, finished, failed, ack
``exec``                 broker     execution control: hold, go, over
``execution``            broker     the execution state, then its report (queryable)
``amend``                operator   tasks added or cancelled while executing
``repair``               broker     a repair's remainder mission, for the robots alive
``repair-elites/<id>``   robot      elites of the repair's search (as ``elites``)
``repair-final/<id>``    robot      its best plans for the repair (as ``final``)
``robots/<id>/driver/command``   robot       commands to its controller (docs/robots.md)
``robots/<id>/driver/events``    controller  accepted, started, progress, finished, failed
``robots/<id>/driver/state``     controller  pose, ready, battery, error (5 Hz)
``robots/<id>/driver/heartbeat`` controller  alive and answering (4 Hz)
``robots/<id>/driver/alive``     controller  its liveliness token
======================== ========== ==================================================

Nothing here imports zenoh: these are strings.
"""

from __future__ import annotations

ROOT = "mrplan"
#: the keys of the driver protocol under ``robots/<robot_id>/driver/``
DRIVER_KEYS = ("command", "events", "state", "heartbeat", "alive")
_FORBIDDEN = set("*$?#/")


def check_chunk(text: str, what: str = "id") -> str:
    """A single key chunk: non-empty, no ``/ * $ ? #``, not starting with ``@``."""
    if not isinstance(text, str) or not text:
        raise ValueError(f"{what} must be a non-empty string")
    bad = sorted(_FORBIDDEN.intersection(text))
    if bad:
        raise ValueError(f"{what} {text!r} may not contain {' '.join(bad)}")
    if text.startswith("@"):
        raise ValueError(f"{what} {text!r} may not start with '@'")
    if any(c.isspace() for c in text):
        raise ValueError(f"{what} {text!r} may not contain white space")
    return text


class Keys:
    """Key builders for one mission id (validated once)."""

    def __init__(self, mission_id: str) -> None:
        self.mission_id = check_chunk(mission_id, "mission id")
        self.prefix = f"{ROOT}/{mission_id}"

    def _k(self, *parts: str) -> str:
        return "/".join((self.prefix, *parts))

    # contract
    def robot(self, robot_id: str) -> str:
        return self._k("robots", check_chunk(robot_id, "robot id"))

    @property
    def robots(self) -> str:
        return self._k("robots", "*")

    @property
    def result(self) -> str:
        return self._k("result")

    # broker
    @property
    def broker(self) -> str:
        return self._k("broker")

    @property
    def mission(self) -> str:
        return self._k("mission")

    @property
    def status(self) -> str:
        return self._k("status")

    @property
    def control(self) -> str:
        return self._k("control")

    @property
    def proposal(self) -> str:
        return self._k("proposal")

    # robots
    def elites(self, robot_id: str = "*") -> str:
        return self._k("elites", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def progress(self, robot_id: str = "*") -> str:
        return self._k("progress", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def final(self, robot_id: str = "*") -> str:
        return self._k("final", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def ack(self, robot_id: str = "*") -> str:
        return self._k("acks", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def schedule(self, robot_id: str = "*") -> str:
        return self._k("schedules", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def state(self, robot_id: str = "*") -> str:
        return self._k("state", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    @property
    def plan(self) -> str:
        return self._k("plan")

    @property
    def faults(self) -> str:
        return self._k("faults")

    def events(self, robot_id: str = "*") -> str:
        return self._k("events", robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    @property
    def exec(self) -> str:
        return self._k("exec")

    @property
    def execution(self) -> str:
        return self._k("execution")

    @property
    def amend(self) -> str:
        return self._k("amend")

    @property
    def repair(self) -> str:
        return self._k("repair")

    def repair_elites(self, robot_id: str = "*") -> str:
        return self._k("repair-elites",
                       robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def repair_final(self, robot_id: str = "*") -> str:
        return self._k("repair-final",
                       robot_id if robot_id == "*" else check_chunk(robot_id, "robot id"))

    def driver(self, robot_id: str, what: str) -> str:
        """A key of the driver protocol of a robot and its controller (``command``,
        ``events``, ``state``, ``heartbeat``, ``alive``: docs/robots.md); robot ``*``:
        every robot's (what the console subscribes to)."""
        if what not in DRIVER_KEYS:
            raise ValueError(f"driver key {what!r}: one of {', '.join(DRIVER_KEYS)}")
        rid = robot_id if robot_id == "*" else check_chunk(robot_id, "robot id")
        return self._k("robots", rid, "driver", what)

    @property
    def everything(self) -> str:
        return self._k("**")

    def last_chunk(self, key: str) -> str:
        """The robot id at the end of ``.../robots/<id>`` and the like."""
        return str(key).rsplit("/", 1)[-1]

    def owns(self, key: str) -> bool:
        return str(key).startswith(self.prefix + "/")
