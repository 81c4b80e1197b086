"""The plan of the contract as a typed object (:class:`Plan`); the expanded mission of
``mrplan export`` is :mod:`mission.export` (``export_mission`` is re-exported here).

A plan crosses every layer (solvers, broker, robots, replanning, plots, CLI) as a
:class:`Plan`; JSON exists only at the edges:

- read:  ``Plan.model_validate(json_dict)`` (or :meth:`Plan.read` for a file, which reports
  bad input as a :class:`~mission.errors.MissionError` naming the field);
- write: ``plan.to_json()`` gives exactly the dict the contract's plan JSON holds (the same
  keys as always: optional parts such as ``resources``, ``stage1``, ``revision`` or
  ``replan`` are left out while unset), ``plan.dumps()`` the text (``indent=1``);
- schema: ``Plan.model_json_schema()`` (``mrplan schema plan``).

Build one from a schedule with :func:`build_plan`, or from a solver's answer with
``Result.to_plan()``; ``plan_dict`` and ``Result.plan()`` give the same as JSON, for the
code that still passes dicts around (``Plan.from_json`` of either gives the :class:`Plan`;
a :class:`Plan` passes through it unchanged). Robots' entries are
:class:`ScheduledAction` (``plan.schedules[robot_id]``, in time order); ``plan.stats`` is a
:class:`Stats` with the common counters typed and every solver's own figures kept as extra
fields (``plan.stats.model_extra``, or ``getattr``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    SerializerFunctionWrapHandler,
    ValidationError,
    ValidatorFunctionWrapHandler,
    field_validator,
    model_serializer,
    model_validator,
)

from .bounds import lower_bound
from .clock import MissionClock, speedup_or_none
from .decompose import Alternative
from .errors import Issue, MissionError
from .export import export_mission
from .problem import Problem
from .schedule import Schedule

__all__ = [
    "FrontPoint", "HistoryPoint", "Plan", "PlanExecution", "ReplanRecord", "Resources",
    "ScheduledAction", "Stage1", "Stats", "build_plan", "export_mission", "plan_dict",
    "plan_of_mission", "plan_problems",
]


class _Part(BaseModel):
    """A part of a plan: unknown keys are kept (and written back), never dropped."""

    model_config = ConfigDict(extra="allow")


class ScheduledAction(_Part):
    """One action on one robot's timeline (seconds from the plan's start, kJ)."""

    action: str = Field(description="action id")
    start_s: float = Field(allow_inf_nan=False, description="when the robot starts the action")
    finish_s: float = Field(allow_inf_nan=False, description="when it is done")
    travel_s: float = Field(default=0.0, description="the drive to the action's place before it")
    cost_kj: float = Field(default=0.0, description="energy of the action and of that drive")

    # a plan from the network is taken as written: 1 is no action id, "0" or True no time
    @field_validator("action", mode="before")
    @classmethod
    def _an_id(cls, v: Any) -> Any:
        if not isinstance(v, str):
            raise ValueError("an action id is a string")
        return v

    @field_validator("start_s", "finish_s", mode="before")
    @classmethod
    def _a_time(cls, v: Any) -> Any:
        if isinstance(v, (bool, str)):
            raise ValueError("a time is a number")
        return v

    @model_validator(mode="after")
    def _finish_after_start(self) -> ScheduledAction:
        if self.finish_s < self.start_s:
            raise ValueError("finish_s is before start_s")
        return self


class FrontPoint(_Part):
    makespan_s: float
    cost_kj: float


class HistoryPoint(_Part):
    """The chosen plan as the search improved it (seconds since planning began)."""

    t_s: float
    makespan_s: float
    cost_kj: float


class Resources(_Part):
    """Peaks against limits: units held at each location, load carried by each robot."""

    peak_occupancy: dict[str, int] = Field(default_factory=dict)
    capacity: dict[str, int] = Field(default_factory=dict)
    peak_load: dict[str, float] = Field(default_factory=dict)
    payload: dict[str, float] = Field(default_factory=dict)


class Stage1(_Part):
    """The stage 1 alternative the plan's actions are (the root's task decomposition)."""

    node: str
    actions: int
    quality: float
    duration_s: float
    cost_kj: float
    score: float


class ReplanRecord(_Part):
    """How a replanned plan came about: what was kept, lost and abandoned at ``at_s``, and
    the tasks that could no longer be done (``{"task", "why", "kept_successors",
    "no_robot"}``, ``mission.replan.Split.impossible``)."""

    at_s: float
    alive: list[str]
    kept: list[str] = Field(default_factory=list)
    lost: list[str] = Field(default_factory=list)
    abandoned: list[str] = Field(default_factory=list)
    impossible: list[dict[str, Any]] = Field(default_factory=list)


class _Written(_Part):
    """A part written as it was given: only the fields set, in the writer's order."""

    _order: tuple[str, ...] = PrivateAttr(default=())

    @model_validator(mode="wrap")
    @classmethod
    def _remember_order(cls, data: Any, handler: ValidatorFunctionWrapHandler) -> Any:
        part = handler(data)
        if isinstance(data, dict):
            part._order = tuple(data)
        return part

    @model_serializer(mode="wrap")
    def _only_set(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """The fields set, in the writer's order (the JSON as it was written)."""
        out: dict[str, Any] = handler(self)
        declared = type(self).model_fields
        keep = [k for k in out if k not in declared or k in self.model_fields_set]
        rank = {k: i for i, k in enumerate(self._order)}
        keep.sort(key=lambda k: rank.get(k, len(rank)))
        return {k: out[k] for k in keep}


class Stats(_Written):
    """What the search did. The common counters are typed; each solver adds its own
    figures (CP-SAT's bounds, the broker's messages and faults...) as extra fields.
    Only the fields a solver set are written, in its order."""

    agents: int | None = None
    evaluations: int | None = None
    iterations: int | None = None
    wall_s: float | None = None
    stage1_s: float | None = None
    replans: list[dict[str, Any]] | None = None
    faults: dict[str, Any] | None = None
    per_robot: dict[str, dict[str, Any]] | None = None
    #: the makespan's lower bound (critical path; per robot type, the work only it can do
    #: over its robots: mission.bounds) and the plan's gap to it, (makespan - bound) / bound
    lower_bound_s: float | None = None
    gap: float | None = None


class PlanExecution(_Written):
    """A plan's ``execution`` (``--execute``): the protocol the broker sends the robots with
    every revision (the clock's speed-up, how early an action may finish, the revision's
    precedence, the amended mission after ``mrplan amend``) and, in the plan as executed,
    the execution's report (these fields typed, the rest of it extra fields). Only the
    fields set are written. The protocol's fields are taken as the robots always took
    them: a value that is not one (a speed-up of 0, an early finish of 2, a precedence that
    is not lists of ids) is None, its default, rather than a plan refused."""

    #: mission seconds per wall second (None: not given; the clock's default, 1)
    speedup: float | None = None
    #: the fraction of its duration by which an action may finish early (None: 0.1)
    early: float | None = None
    #: each planned action's predecessors among the planned ones (a revision)
    preds: dict[str, list[str]] | None = None
    #: the mission in force, amended (a revision after ``mrplan amend``; the report)
    mission: dict[str, Any] | None = None
    # the report (agents.broker.execution)
    complete: bool | None = None
    not_done: list[str] | None = None
    planned_makespan_s: float | None = None
    planned: dict[str, Any] | None = None
    revisions: list[dict[str, Any]] | None = None
    impossible: list[dict[str, Any]] | None = None
    rules: dict[str, Any] | None = None

    @field_validator("speedup", mode="before")
    @classmethod
    def _a_speedup(cls, v: Any) -> Any:
        return speedup_or_none(v)

    @field_validator("early", mode="before")
    @classmethod
    def _an_early(cls, v: Any) -> Any:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1
        return float(v) if ok else None

    @field_validator("preds", mode="before")
    @classmethod
    def _some_preds(cls, v: Any) -> Any:
        if not isinstance(v, dict):
            return None
        return {a: [p for p in ps if isinstance(p, str)] for a, ps in v.items()
                if isinstance(a, str) and isinstance(ps, list)}

    @field_validator("mission", mode="before")
    @classmethod
    def _a_mission(cls, v: Any) -> Any:
        return v if isinstance(v, dict) else None

    def early_or(self, default: float = 0.1) -> float:
        return self.early if self.early is not None else default


#: parts of a plan that only some plans have: left out of the JSON while None
_OPTIONAL = ("mission_id", "branches", "resources", "stage1", "history", "revision", "roster",
             "started_at", "replan", "execution")


class Plan(_Part):
    """A plan of the contract: who does what when, its totals, and how it was found."""

    mission: str = Field(description="the mission's name")
    mission_id: str | None = Field(default=None, description="name[-setup], the key space's id")
    setup: int | None = Field(default=None, description="the scenario's setup, if any")
    seed: int | None = None
    solver: str = ""
    status: str = "ok"
    criteria: dict[str, float] = Field(default_factory=dict,
                                       description="weights: makespan, cost, quality")
    makespan_s: float
    cost_kj: float
    actions: list[str] = Field(default_factory=list, description="chosen action ids, sorted")
    schedules: dict[str, list[ScheduledAction]] = Field(
        description="robot id -> its actions in time order")
    branches: dict[str, list[str]] | None = Field(
        default=None, description="choice task id -> the children the plan goes through")
    pareto_front: list[FrontPoint] = Field(default_factory=list)
    stats: Stats = Field(default_factory=Stats)
    resources: Resources | None = None
    stage1: Stage1 | None = None
    history: list[HistoryPoint] | None = None
    revision: int | None = Field(default=None, description="0 at consensus, +1 per replan")
    roster: list[str] | None = Field(default=None, description="the robots the plan was made for")
    started_at: float | None = Field(default=None, description="wall clock (Unix s) of time 0")
    replan: ReplanRecord | None = None
    execution: PlanExecution | None = Field(
        default=None, description="--execute: the execution protocol, then its report")

    @field_validator("execution", mode="before")
    @classmethod
    def _an_execution(cls, v: Any) -> Any:
        # as the robots always took it: an execution that is not an object is none
        return v if isinstance(v, (dict, PlanExecution)) else None

    @model_serializer(mode="wrap")
    def _drop_unset_parts(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out: dict[str, Any] = handler(self)
        for key in _OPTIONAL:
            if out.get(key, 0) is None:
                del out[key]
        return out

    # ------------------------------------------------------------------ the edges

    def to_json(self) -> dict[str, Any]:
        """The contract's plan JSON as a dict (``json.dumps`` it, or use :meth:`dumps`)."""
        out: dict[str, Any] = self.model_dump(mode="python")
        return out

    def dumps(self, indent: int | None = 1) -> str:
        return json.dumps(self.to_json(), indent=indent)

    @classmethod
    def from_json(cls, data: Any, source: str = "plan") -> Plan:
        """Validate a plan dict; every problem named (``source: schedules.r1[2].start_s``)."""
        if isinstance(data, cls):
            return data
        if not isinstance(data, dict):
            raise MissionError([Issue(source, "a plan is a JSON object")], subject="the plan")
        try:
            return cls.model_validate(data)
        except ValidationError as err:
            from .io import issues_from_validation

            raise MissionError(issues_from_validation(err, data, source),
                               subject="the plan") from None

    @classmethod
    def read(cls, path: str | Path) -> Plan:
        """A plan file (JSON, or YAML), or a :class:`MissionError` naming file and field."""
        from .io import read_mission_data

        return cls.from_json(read_mission_data(path), str(path))

    # ------------------------------------------------------------------ reading it

    def entries(self) -> Iterator[tuple[str, ScheduledAction]]:
        """(robot id, entry) for every scheduled action."""
        for rid, entries in self.schedules.items():
            for e in entries:
                yield rid, e

    def clock(self, speedup: float = 1.0) -> MissionClock:
        """The execution's mission clock: from ``started_at`` (now, before it is set) at
        the execution's speed-up (``speedup`` when the plan carries none)."""
        ex = self.execution
        t0 = self.started_at if self.started_at is not None else time.time()
        return MissionClock(float(t0), ex.speedup if ex is not None and ex.speedup is not None
                            else float(speedup))

    def with_execution(self, **fields: Any) -> Plan:
        """The plan with these fields of its ``execution`` set (the others kept)."""
        old = self.execution.model_dump() if self.execution is not None else {}
        return self.model_copy(update={"execution": PlanExecution.model_validate(
            {**old, **fields})})

    def label(self) -> str:
        return self.mission_id or self.mission or "plan"

    def summary(self) -> str:
        """One line: mission id, makespan (with the lower bound and gap when the stats have
        them), cost, actions per robot."""
        per = ", ".join(f"{r}: {len(s)}" for r, s in self.schedules.items())
        return (f"{self.mission_id}: makespan {self.makespan_s:.1f} s{self._bound()}, cost "
                f"{self.cost_kj:.2f} kJ, {len(self.actions)} actions ({per})")

    def _bound(self) -> str:
        """`` (lower bound B s, gap G %)`` when the plan's stats have the bound."""
        stats = self.stats
        lb, gap = (stats.get("lower_bound_s"), stats.get("gap")) if isinstance(stats, dict) \
            else (stats.lower_bound_s, stats.gap)  # a dict: Plan.model_construct (summary_line)
        if not isinstance(lb, (int, float)) or not isinstance(gap, (int, float)):
            return ""
        return f" (lower bound {lb:.1f} s, gap {100 * gap:.1f} %)"


def plan_problems(problem: Problem, plan: Plan, source: str = "plan") -> list[Issue]:
    """Why ``plan`` is not a plan of ``problem`` (empty: it is): the mission's name, every
    robot that has work a robot of the mission (a robot it does not know may only have
    none: a lost robot's empty row), every entry an action of the mission that its robot
    can do, at most once in the plan, at finite times from 0, and finite totals. What a
    robot checks of every plan the broker sends (``agents.robot.receive.keep_plan``) and a
    restarted broker of every plan robots hand back."""
    out: list[Issue] = []
    if plan.mission != problem.name:
        out.append(Issue(f"{source}: mission", f"{plan.mission!r} is not the mission in force "
                                               f"({problem.name!r})"))
    for field in ("makespan_s", "cost_kj"):
        if not np.isfinite(getattr(plan, field)) or getattr(plan, field) < 0:
            out.append(Issue(f"{source}: {field}", "not a finite amount"))
    seen: set[str] = set()
    for rid, entries in plan.schedules.items():
        r = problem.robot_index.get(rid)
        if r is None:
            if entries:
                out.append(Issue(f"{source}: schedules.{rid}", "not a robot of the mission"))
            continue
        for i, e in enumerate(entries):
            where = f"{source}: schedules.{rid}[{i}]"
            a = problem.action_index.get(e.action)
            if a is None:
                out.append(Issue(f"{where}.action", f"{e.action!r} is not an action of the "
                                                    "mission"))
            elif not problem.capable[a, r]:
                out.append(Issue(f"{where}.action", f"{rid} cannot do {e.action!r}"))
            if e.action in seen:
                out.append(Issue(f"{where}.action", f"{e.action!r} is in the plan twice"))
            seen.add(e.action)
            if e.start_s < 0:
                out.append(Issue(f"{where}.start_s", "before the plan's start"))
    return out


def plan_of_mission(data: Any, problem: Problem, source: str = "plan") -> Plan:
    """``data`` as a :class:`Plan` of ``problem``, or a :class:`MissionError` listing every
    problem (its shape first: :meth:`Plan.from_json`; then :func:`plan_problems`)."""
    plan = Plan.from_json(data, source)
    problems = plan_problems(problem, plan, source)
    if problems:
        raise MissionError(problems, subject="the plan")
    return plan


def mission_id(problem: Problem, override: str | None = None) -> str:
    """The contract's mission id: the name, with ``-N`` for a scenario's setup N."""
    if override:
        return override
    setup = problem.mission.setup
    return f"{problem.name}-{setup}" if setup is not None else problem.name


def criteria_dict(problem: Problem) -> dict[str, float]:
    q, m, c = problem.criteria
    out = {"makespan": m, "cost": c}
    if q:
        out["quality"] = q
    return out


def chosen_branches(problem: Problem, actions: list[int]) -> dict[str, list[str]]:
    """For every XOR/OR-like task, the children that the chosen actions go through."""
    chosen = set(actions)
    out: dict[str, list[str]] = {}
    for node in problem.nodes:
        if node.qaf is None or node.qaf.min_children(len(node.children)) == len(node.children):
            continue
        used = [problem.nodes[c].id for c in node.children
                if chosen.intersection(problem.nodes[c].actions)]
        out[node.id] = used
    return out


def build_plan(
    problem: Problem,
    schedule: Schedule,
    *,
    seed: int | None = None,
    solver: str = "cbm",
    pareto_front: list[tuple[float, float]] | None = None,
    stats: dict[str, Any] | None = None,
    mission_id_override: str | None = None,
    alternative: Alternative | None = None,
) -> Plan:
    """The plan of a feasible schedule (every robot of the problem in ``schedules``)."""
    if not schedule.feasible:
        raise ValueError(f"cannot write an infeasible schedule: {schedule.reason}")
    actions = [a for r in schedule.routes for a in r]
    schedules = {
        rid: [ScheduledAction(action=problem.action_ids[e.action], start_s=round(e.start, 9),
                              finish_s=round(e.finish, 9), travel_s=round(e.travel, 9),
                              cost_kj=round(e.cost, 9))
              for e in schedule.entries(r)]
        for r, rid in enumerate(problem.robot_ids)
    }
    front = pareto_front if pareto_front is not None else [(schedule.makespan, schedule.cost)]
    plan = Plan(
        mission=problem.name, mission_id=mission_id(problem, mission_id_override),
        setup=problem.mission.setup, seed=seed, solver=solver, status="ok",
        criteria=criteria_dict(problem), makespan_s=schedule.makespan, cost_kj=schedule.cost,
        actions=sorted(problem.action_ids[a] for a in actions), schedules=schedules,
        branches=chosen_branches(problem, actions),
        pareto_front=[FrontPoint(makespan_s=m, cost_kj=c) for m, c in sorted(front)],
        stats=Stats.model_validate(_with_bound(problem, schedule, stats)),
    )
    if problem.has_resources or (problem.payload.size and np.isfinite(problem.payload).any()):
        plan.resources = Resources(
            peak_occupancy={n: int(v) for n, v in zip(problem.res_names,
                                                      schedule.peak_occupancy.tolist())},
            capacity={n: int(c) for n, c in zip(problem.res_names, problem.res_cap.tolist())},
            peak_load={rid: float(v) for rid, v in zip(problem.robot_ids,
                                                       schedule.peak_load.tolist())},
            payload={rid: float(v) for rid, v in zip(problem.robot_ids,
                                                     problem.payload.tolist())
                     if np.isfinite(v)},
        )
    if alternative is not None:
        plan.stage1 = Stage1.model_validate(alternative.describe(problem))
    return plan


def _with_bound(problem: Problem, schedule: Schedule,
                stats: dict[str, Any] | None) -> dict[str, Any]:
    """The solver's stats plus the makespan's lower bound and the plan's gap to it
    (:mod:`mission.bounds`), unless the solver gave its own."""
    out = dict(stats or {})
    if "lower_bound_s" not in out:
        lb = lower_bound(problem, [a for r in schedule.routes for a in r])
        out["lower_bound_s"] = round(lb.value, 3)
        out["gap"] = round(lb.gap(schedule.makespan), 4)
    return out


def plan_dict(problem: Problem, schedule: Schedule, **options: Any) -> dict[str, Any]:
    """:func:`build_plan` as the contract's JSON dict (for code not yet on :class:`Plan`)."""
    return build_plan(problem, schedule, **options).to_json()
