"""What a solver returns (after PyVRP's ``Result``): the best plan, its front and a status."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .decompose import Alternative
from .plan import plan_dict
from .problem import Problem
from .schedule import Schedule


@dataclass
class Result:
    problem: Problem
    solver: str
    #: "feasible" (a valid plan), "infeasible" (none found), "optimal" (proved, exact solvers)
    status: str
    schedule: Schedule | None
    alternative: Alternative | None = None
    front: list[tuple[float, float]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    #: quality-against-time trace: (seconds, makespan, cost) of the chosen plan as it improved
    history: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return self.schedule is not None and self.schedule.feasible

    @property
    def makespan(self) -> float:
        return self.schedule.makespan if self.schedule is not None else float("inf")

    @property
    def cost(self) -> float:
        return self.schedule.cost if self.schedule is not None else float("inf")

    def plan(self, mission_id: str | None = None) -> dict[str, Any]:
        if self.schedule is None:
            raise ValueError("no feasible plan was found")
        return plan_dict(
            self.problem, self.schedule, seed=self.seed, solver=self.solver,
            pareto_front=self.front or None, stats=self.stats,
            mission_id_override=mission_id, alternative=self.alternative,
        )
