"""The broker's status object as one typed document, :class:`StatusDoc`: written by
``agents.broker.status`` (the ``status`` queryable, and ``result`` until the plan is final)
and read, through :meth:`StatusDoc.of`, by the launcher, the robots, ``mrplan result``,
``status`` and ``amend``. Only pydantic, the phases and the mission clock: a command that reads a status
(``mrplan status``) does not load the planning core for it."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from mission.clock import MissionClock

from .phases import Phase


class _Doc(BaseModel):
    #: unknown keys are kept: a newer broker's document still reads
    model_config = ConfigDict(extra="allow")


class BestView(_Doc):
    """The coalition's best so far (``from``: the robot that found it, kept as extra data)."""

    makespan_s: float
    cost_kj: float


class AgentStatus(_Doc):
    """What a robot last said of its search (its progress message), as the status has it."""

    #: the robot's own word (a :class:`~agents.phases.RobotPhase` string from an honest one)
    phase: str
    revision: int
    best_makespan_s: float | None = None
    best_cost_kj: float | None = None
    iterations: int = 0
    evaluations: int = 0
    msgs_out: int = 0
    bytes_out: int = 0


class StatusDoc(_Doc):
    """The broker's status object: written by ``agents.broker.status`` and read, through
    :meth:`of`, by the launcher, the robots, ``mrplan result --status`` / ``mrplan status``
    and the console. A field that is None is left out of the document (:meth:`dump`);
    ``status`` is None only in a reader's empty doc (nobody answered yet). Unknown keys are
    kept: a newer broker's document still reads."""

    status: Phase | None = None
    mission_id: str | None = None
    #: robot -> lost / missing / joining / present / its phase
    robots: dict[str, str] = Field(default_factory=dict)
    roster: list[str] = Field(default_factory=list)
    roster_revision: int = 0
    #: the revision of the plan served
    revision: int | None = None
    elapsed_s: float = 0.0
    planning_s: float | None = None
    search_s: float | None = None
    time_limit_s: float | None = None
    best: BestView | None = None
    agents: dict[str, AgentStatus] | None = None
    #: while waiting (or failed): robots whose token never came
    missing: list[str] | None = None
    lost: list[str] | None = None
    ignored: list[str] | None = None
    #: the run id of a signed team
    run: str | None = None
    dropped: dict[str, int] | None = None
    acks: dict[str, bool] | None = None
    blocked: str | None = None
    #: the last replan after consensus
    replanned: dict[str, Any] | None = None
    restored: dict[str, Any] | None = None
    error: str | None = None
    #: ``--execute``: the execution's summary (``Supervision.summary``)
    execution: dict[str, Any] | None = None
    makespan_s: float | None = None
    cost_kj: float | None = None

    @property
    def over(self) -> bool:
        """Executing, the execution is over (``execution.over``)."""
        return isinstance(self.execution, dict) and self.execution.get("over") is True

    def mission_t(self, now: float) -> float | None:
        """The execution's mission time at wall time ``now`` (``--execute``: its ``t0`` and
        ``speedup``), None before it or from a document without them."""
        ex = self.execution or {}
        if not all(isinstance(ex.get(k), (int, float)) for k in ("t0", "speedup")):
            return None
        return MissionClock(float(ex["t0"]), float(ex["speedup"])).since(now)

    def dump(self) -> dict[str, Any]:
        """The document as a dict for ``json.dumps``, its None fields left out."""
        return self.model_dump(exclude={k for k, v in self if v is None})

    @classmethod
    def of(cls, data: object) -> StatusDoc | None:
        """The doc of a status payload, or None if it is not one."""
        try:
            return cls.model_validate(data)
        except ValueError:
            return None
