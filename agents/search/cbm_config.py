"""The CBM agent's parameters (``agents.search.cbm.CBMAgent``): the authors' defaults and
the project's additions (the walk, the large-mission fills), each with why."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class CBMConfig:
    """Defaults as in the authors' code: population 50, sigma = (0.5, 1.0), rho = 0.3."""

    population: int = 50
    sigma1: float = 0.5
    sigma2: float = 1.0
    rho: float = 0.3
    intensify_fail: int = 3
    elite: int = 3
    archive: int = 50
    tournament: int = 2
    #: share of the uniform choice mixed into the roulette (exploration floor)
    explore: float = 0.05
    #: above this many actions the population is filled by mutation, not by greedy builds
    big: int = 400
    #: on such a large mission, how many plans the first fill makes (None: ``population``);
    #: the population grows to its size as the search adds plans. The robots of a team use
    #: 12: 38 mutations and evaluations fewer each, before it searches (agents/robot/build)
    big_fill: int | None = None
    #: on pure routing (the fast path), the population's random-order builds, each a
    #: descent from a fresh plan, stop once they have placed this many actions (at least 4
    #: builds; 0: no bound); the rest of the population is filled by ruins of its members,
    #: each descended from the optimum it was ruined from (the warm start: a tenth of a
    #: fresh descent's CPU at 360 customers). 2,500: 6 builds an agent at 360 customers;
    #: none cut up to 166 customers with 3 agents (15 builds each), nor on p01 with one
    #: agent's population of 50 (docs/search.md, "At the bench's budget")
    fresh_work: int = 2500
    #: the walk: a cycle starts from the agent's current solution instead of a tournament
    #: parent, and its result becomes the current one by simulated annealing (SISR's rule:
    #: taken if below current - T ln u); T relative to the best score, cooled from
    #: ``t_start`` to ``t_end`` over ``epoch`` cycles, then heated again (docs/search.md)
    walk: bool = True
    t_start: float = 0.003
    t_end: float = 0.0001
    epoch: int = 1000
    #: cycles without a better own best after which the walk restarts from a perturbed elite
    restart_after: int = 300
    #: whether a cycle starts from the walk's current or from a tournament parent is learned
    #: like an operator (two arms, reinforced by the cycle's success); False: always the walk;
    #: None: learned where the makespan is weighted (the greenhouse, the job shops), always
    #: the walk where it is not (Cordeau's, travel only: p04 at 60 s 1009.1 -> 1037.7 with
    #: the learned start, docs/search.md)
    walk_learned: bool | None = None

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError("population must be >= 2")
        if not (0.0 <= self.rho <= 1.0):
            raise ValueError("rho must lie in [0, 1]")
