"""The mission file (contract: JSON or YAML) as pydantic models.

Field-level checks (types, finiteness, signs, unknown keys) live here so that pydantic
reports every field error at once; checks that need the whole mission (ids, references,
cycles, capability) live in :mod:`mission.compiler`, run by
:func:`mission.problem.compile_mission`. ``docs/mission-format.md`` describes every field.
"""

from __future__ import annotations

from typing import Annotated, Any, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

FiniteNonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Coord = Annotated[float, Field(allow_inf_nan=False)]
Point = tuple[Coord, Coord]
#: A place is a location name or inline [x, y] coordinates.
LocRef = Union[str, Point]


#: Free data for the user's own tools: kept in the model, never read by the planner.
Meta = dict[str, Any]


class _Model(BaseModel):
    # An unknown key is an error (a misspelt `precedence` would silently change the plan);
    # free data goes under `meta`.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)


class Estimate(_Model):
    """What one robot (or robot type) needs for an action."""

    duration_s: FiniteNonNeg
    cost_kj: FiniteNonNeg = 0.0
    #: Optional per-robot quality; defaults to the action's quality.
    quality: FiniteNonNeg | None = None


class Place(_Model):
    """A named location with a capacity: at most ``capacity`` units held there at once
    (the greenhouse workspace's four holders)."""

    xy: Point
    capacity: Annotated[int, Field(ge=0)] | None = None
    #: units already held when the plan starts (a replan: plants still in the workspace)
    occupied: Annotated[int, Field(ge=0)] = 0

    @model_validator(mode="before")
    @classmethod
    def _bare_point(cls, value: Any) -> Any:
        # `ws: [2, 0]` is a place without a capacity
        if isinstance(value, (list, tuple)):
            return {"xy": value}
        return value


class Robot(_Model):
    id: str = Field(min_length=1)
    type: str = Field(min_length=1)
    start: LocRef
    end: LocRef | None = None
    speed_mps: FiniteNonNeg = 0.0
    power_w: FiniteNonNeg = 0.0
    #: the most load the robot carries at once (sum of its actions' `load` so far)
    payload: FiniteNonNeg | None = None
    #: the robot is busy until then (s): a replan starts it where its last action left it
    available_s: FiniteNonNeg = 0.0
    meta: Meta | None = None


class Action(_Model):
    id: str = Field(min_length=1)
    at: LocRef
    to: LocRef | None = None
    quality: FiniteNonNeg = 1.0
    #: robot type or robot id -> estimates; a robot id entry wins over its type's.
    by: dict[str, Estimate] = Field(default_factory=dict)
    #: units of a location's capacity taken when the action starts (a plant put in a holder)
    claim: dict[str, Annotated[int, Field(ge=0)]] = Field(default_factory=dict)
    #: units of a location's capacity given back when the action finishes
    release: dict[str, Annotated[int, Field(ge=0)]] = Field(default_factory=dict)
    #: load the robot picks up (positive) or drops (negative) with this action
    load: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    #: the action cannot start before this time (s): a release date, e.g. after a replan
    earliest_s: FiniteNonNeg = 0.0
    meta: Meta | None = None

    @property
    def dest(self) -> LocRef:
        return self.at if self.to is None else self.to


class TreeNode(_Model):
    """A task node (``id``, ``q``, ``children``) or a leaf naming an action (``action``)."""

    id: str | None = None
    q: str | None = None
    children: list[TreeNode] | None = None
    action: str | None = None

    @model_validator(mode="before")
    @classmethod
    def _leaf_shorthand(cls, value: Any) -> Any:
        # A bare string in `children` names an action: handy in hand-written YAML.
        if isinstance(value, str):
            return {"action": value}
        return value

    @model_validator(mode="after")
    def _leaf_or_task(self) -> TreeNode:
        if self.action is not None:
            if self.children is not None or self.q is not None:
                raise ValueError("a leaf names an action and has no `q` or `children`")
        else:
            missing = [k for k in ("id", "q", "children") if getattr(self, k) is None]
            if missing:
                raise ValueError(
                    "a task node needs " + ", ".join(f"`{k}`" for k in missing)
                    + " (or `action` for a leaf)"
                )
            if not self.children:
                raise ValueError(f"task {self.id!r} has no children")
        return self

    @property
    def is_leaf(self) -> bool:
        return self.action is not None

    @property
    def name(self) -> str:
        """The id that precedence and messages use for this node."""
        return self.action if self.action is not None else str(self.id)


class Criteria(_Model):
    """Importance weights; normalised to sum 1 where they are used."""

    makespan: FiniteNonNeg = 0.5
    cost: FiniteNonNeg = 0.5
    quality: FiniteNonNeg = 0.0

    @model_validator(mode="after")
    def _not_all_zero(self) -> Criteria:
        if self.makespan + self.cost + self.quality <= 0:
            raise ValueError("criteria weights are all zero")
        return self

    def normalised(self) -> tuple[float, float, float]:
        """(quality, makespan, cost) weights summing to 1: the paper's alpha, beta, gamma."""
        total = self.makespan + self.cost + self.quality
        return self.quality / total, self.makespan / total, self.cost / total


class Travel(_Model):
    """Another travel model than euclidean distance / speed: explicit distances in metres."""

    distances: dict[str, dict[str, FiniteNonNeg]] = Field(default_factory=dict)
    symmetric: bool = True


class MissionFile(_Model):
    name: str = Field(min_length=1)
    robots: list[Robot]
    locations: dict[str, Place] = Field(default_factory=dict)
    tree: TreeNode
    actions: list[Action]
    criteria: Criteria = Field(default_factory=Criteria)
    precedence: list[tuple[str, str]] = Field(default_factory=list)
    travel: Travel | None = None
    setup: int | None = None
    #: free text: where the mission comes from, what it models
    notes: str | None = None
    #: the best known objective values (``makespan_s``, ``cost_kj``), for comparison only
    best_known: dict[str, float | bool] | None = None
    meta: Meta | None = None

    @field_validator("robots")
    @classmethod
    def _some_robot(cls, v: list[Robot]) -> list[Robot]:
        if not v:
            raise ValueError("a mission needs at least one robot")
        return v

    @field_validator("actions")
    @classmethod
    def _some_action(cls, v: list[Action]) -> list[Action]:
        if not v:
            raise ValueError("a mission needs at least one action")
        return v


TreeNode.model_rebuild()
