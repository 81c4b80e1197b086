"""What a solver returns (after PyVRP's ``Result``): the best plan, its front and a status."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .compat import StrEnum
from .decompose import Alternative
from .plan import Plan, build_plan
from .problem import Problem
from .schedule import Schedule


class SolveStatus(StrEnum):
    """How a solve ended (after PyJobShop's ``SolveStatus``); equal to its string value, which
    is what JSON carries."""

    #: a plan, proved best (the exact solver only)
    OPTIMAL = "optimal"
    #: a valid plan, not proved best
    FEASIBLE = "feasible"
    #: no plan exists (proved by the exact solver), or none was found
    INFEASIBLE = "infeasible"
    #: the exact solver ran out of time before it found a plan or proved there is none
    UNKNOWN = "unknown"

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


@dataclass
class Result:
    problem: Problem
    solver: str
    #: a :class:`SolveStatus`; a string given here is converted to it
    status: SolveStatus | str
    schedule: Schedule | None
    alternative: Alternative | None = None
    front: list[tuple[float, float]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    #: quality-against-time trace: (seconds, makespan, cost) of the chosen plan as it improved
    history: list[tuple[float, float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.status = SolveStatus(self.status)

    @property
    def feasible(self) -> bool:
        return self.schedule is not None and self.schedule.feasible

    @property
    def makespan(self) -> float:
        return self.schedule.makespan if self.schedule is not None else float("inf")

    @property
    def cost(self) -> float:
        return self.schedule.cost if self.schedule is not None else float("inf")

    def to_plan(self, mission_id: str | None = None) -> Plan:
        """The best plan as a typed :class:`~mission.plan.Plan` (ValueError if none)."""
        if self.schedule is None:
            raise ValueError("no feasible plan was found")
        return build_plan(
            self.problem, self.schedule, seed=self.seed, solver=self.solver,
            pareto_front=self.front or None, stats=self.stats,
            mission_id_override=mission_id, alternative=self.alternative,
        )

    def plan(self, mission_id: str | None = None) -> dict[str, Any]:
        """The best plan as the contract's JSON dict (``to_plan().to_json()``)."""
        return self.to_plan(mission_id).to_json()
