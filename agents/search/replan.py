"""The replan pipeline, written once: what is left -> compile -> solve -> merge.

``mrplan replan`` and the broker (a robot lost after consensus) both call :func:`replan`:

    plan, info = replan(problem, plan, at_s=400.0, alive=["ugv-1", "arm-1"],
                        stop=MaxRuntime(2.0), seed=1)

``problem`` is the mission the plan was made for (every robot it names), ``plan`` the plan in
force (a :class:`~mission.plan.Plan`, or its JSON dict). The answer is the merged plan
(revision ``plan.revision + 1`` unless given) and a :class:`ReplanInfo`. When the survivors
cannot complete what is left, :class:`ReplanFailed` says why; a remaining mission that does
not compile raises the :class:`~mission.errors.MissionError` of ``compile_mission``.

Every merged plan is checked against the whole mission before it is answered
(:func:`check_revision`, ``mission.rules``: precedence, capacity, payload, each action once,
the tree with the tasks reported impossible): one that breaks a rule is never answered, it
is logged and the next planner of the chain is tried (:func:`plan_chain`: in a repair while
executing the team's plan, then the broker's CBM, then the greedy build; elsewhere the CBM,
then the greedy build), and when none is left :class:`RevisionRejected` (a
:class:`ReplanFailed`) names the breaches. Tasks that
can no longer be done legally (``mission.replan``: an action that would come after a kept
successor) are in ``ReplanInfo.impossible`` and the plan's ``replan.impossible``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mission.plan import Plan
from mission.problem import Problem, compile_mission
from mission.replan import Split, merge, remaining_mission
from mission.result import Result
from mission.rules import Breach, breaches, one_line

from .stop import StoppingCriterion

log = logging.getLogger(__name__)


class ReplanFailed(RuntimeError):
    """The survivors cannot complete what is left (nobody alive, or no feasible plan)."""

    def __init__(self, reason: str, status: str = "infeasible") -> None:
        super().__init__(reason)
        self.reason = reason
        self.status = status


class RevisionRejected(ReplanFailed):
    """A merged plan breaks a rule of the mission (``breaches``): it is not answered."""

    def __init__(self, found: list[Breach], used: str) -> None:
        super().__init__(f"the {used} plan breaks {len(found)} rule(s) of the mission: "
                         f"{one_line(found)}", "rejected")
        self.breaches = found
        self.used = used

    def record(self) -> dict[str, Any]:
        """The rejected plan in a record: who made it, how many breaches, the first ones."""
        return {"solver": self.used, "breaches": len(self.breaches),
                "first": [b.as_dict() for b in self.breaches[:5]]}


def check_revision(problem: Problem, plan: Plan, split: Split) -> list[Breach]:
    """What of the mission ``plan`` (a merge over ``split``) breaks, against the whole
    mission and what is done (``mission.rules.breaches``; the tasks ``split`` reports
    impossible excused). A breach among done or running actions alone is history: logged,
    not counted (no revision can mend it)."""
    history = {a for a, st in split.status.items() if st in ("done", "running")}
    found = breaches(problem, plan, excused=[i["task"] for i in split.impossible],
                     fixed=history)
    for b in found:
        if b.fixed:
            log.warning("revision: already broken before it (history): %s", b)
    return [b for b in found if not b.fixed] + _before_history(problem, plan, split)


def _before_history(problem: Problem, plan: Plan, split: Split) -> list[Breach]:
    """An action planned anew that must finish before an action done but not counted
    (``split.history``: it is not in the plan, so ``breaches`` cannot see the pair), or
    an action of the history planned again."""
    if not split.history:
        return []
    ids = problem.action_ids
    planned = {e.action for _, e in plan.entries()}
    out = [Breach("history", f"{h} was done in a branch given up and is planned again",
                  (h,)) for h in sorted(split.history & planned)]
    for a in range(problem.n_actions):
        if ids[a] not in planned or split.status.get(ids[a]) in ("done", "running"):
            continue
        for b in problem.succs(a):
            h = ids[int(b)]
            if h in split.history:
                out.append(Breach("precedence", f"{ids[a]} is planned, but must finish "
                                  f"before {h}, done already (not counted)", (ids[a], h)))
    return out


@dataclass
class ReplanInfo:
    """What a replan did (the broker's ``stats.replans`` entries are :meth:`as_dict`)."""

    revision: int
    at_s: float
    alive: list[str]
    #: "cbm", "greedy", or "none" when nothing was left to plan
    solver: str
    replan_s: float
    makespan_s: float
    cost_kj: float
    split: Split = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {"revision": self.revision, "alive": list(self.alive),
                "at_s": round(self.at_s, 3), "solver": self.solver,
                "replan_s": round(self.replan_s, 3), "kept": len(self.split.kept_actions),
                "lost_actions": list(self.split.lost),
                "abandoned": list(self.split.abandoned),
                "impossible": list(self.split.impossible),
                "makespan_s": self.makespan_s, "cost_kj": self.cost_kj}


@dataclass
class Remainder:
    """What is left of a plan at ``at_s`` for the robots ``alive``: the remaining mission
    (a dict), compiled (``rest``; None when nothing is left), and the split it came from."""

    at_s: float
    alive: list[str]
    mission: dict[str, Any]
    rest: Problem | None
    split: Split
    plan: Plan
    t0: float = field(default_factory=time.perf_counter)


def remainder(problem: Problem, plan: Plan | Mapping[str, Any], at_s: float,
              alive: list[str], criteria: dict[str, float] | None = None,
              frozen: set[str] | frozenset[str] = frozenset(),
              not_before: float = 0.0,
              history: set[str] | frozenset[str] = frozenset()) -> Remainder:
    """The first half of :func:`replan`: what is left, compiled (MissionError if it does
    not compile; ReplanFailed when nobody is alive to do it). ``frozen``: actions kept
    though not started (``mission.replan.split_plan``); ``not_before``: no robot starts
    anything left before then (when the new plan can be in force); ``history``: actions
    done that ``plan`` no longer has (``Execution.history``)."""
    t0 = time.perf_counter()
    typed = Plan.from_json(plan)
    mission, split = remaining_mission(problem, typed, at_s, alive, frozen, history)
    for r in mission["robots"]:
        r["available_s"] = max(float(r.get("available_s", 0.0)), not_before)
    rest = None
    if not alive and (mission["tree"] is not None or split.impossible):
        raise ReplanFailed("nobody is left to do what is left")
    if mission["tree"] is not None:
        rest = compile_mission(mission, f"{problem.source} (left at {at_s:g} s)", criteria)
    return Remainder(at_s, list(alive), mission, rest, split, typed, t0)


def merged_plan(problem: Problem, rem: Remainder, result: Result | None, used: str,
                seed: int | None, revision: int | None = None,
                mission_id: str | None = None) -> tuple[Plan, ReplanInfo]:
    """The second half of :func:`replan`: the remainder's plan (``result``, planned by
    ``used``; None when nothing was left) merged with what is kept."""
    new_plan: Plan | None = None
    if result is not None:
        if not result.feasible:
            raise ReplanFailed(f"no feasible plan for what is left ({result.status})",
                               result.status)
        result.seed = seed
        new_plan = result.to_plan(mission_id)
    typed = rem.plan
    rev = (typed.revision or 0) + 1 if revision is None else revision
    merged = merge(problem, rem.split, new_plan, rev)
    merged.mission_id = mission_id or merged.mission_id or typed.mission_id
    found = check_revision(problem, merged, rem.split)
    if found:
        log.error("replan at %.1f s: the %s plan is not used, it breaks %d rule(s) of the "
                  "mission: %s", rem.at_s, used, len(found), one_line(found))
        raise RevisionRejected(found, used)
    for imp in rem.split.impossible:
        log.warning("replan at %.1f s: task %s can no longer be done: %s", rem.at_s,
                    imp["task"], imp["why"])
    info = ReplanInfo(rev, rem.at_s, list(rem.alive), used, time.perf_counter() - rem.t0,
                      merged.makespan_s, merged.cost_kj, rem.split)
    log.info("replanned at %.1f s for %s: %s (%s, %.2f s)", rem.at_s, ", ".join(rem.alive),
             merged.summary(), used, info.replan_s)
    return merged, info


#: a planner of a replan's chain: its name (the plan's ``solver``, ``ReplanInfo.solver``) and
#: what it makes of the compiled remaining mission (None: nothing, the next one is tried)
Planner = tuple[str, Callable[[Problem], "Result | None"]]


def plan_chain(problem: Problem, rem: Remainder, planners: Sequence[Planner], *,
               seed: int | None, revision: int | None = None, mission_id: str | None = None,
               rejected: list[dict[str, Any]] | None = None,
               before: Callable[[str], object] | None = None) -> tuple[Plan, ReplanInfo]:
    """The one replan: ``rem`` (nothing left: what is kept, merged) planned by each of
    ``planners`` in turn (``before(name)`` first) until one's plan is feasible and keeps
    every rule once merged (:func:`merged_plan`); a plan refused is recorded in
    ``rejected`` and the next planner tried. The last planner's answer is final
    (:class:`ReplanFailed`: nothing feasible; :class:`RevisionRejected`: a rule broken)."""
    if not planners:
        raise ValueError("a replan needs at least one planner")
    if rem.rest is None:
        return merged_plan(problem, rem, None, "none", seed, revision, mission_id)
    for i, (name, plan_rest) in enumerate(planners):
        last = i == len(planners) - 1
        if before is not None:
            before(name)
        result = plan_rest(rem.rest)
        if not last and (result is None or not result.feasible):
            continue
        try:
            return merged_plan(problem, rem, result, name, seed, revision, mission_id)
        except RevisionRejected as exc:  # logged: the next planner is tried
            if rejected is not None:
                rejected.append(exc.record())
            if last:
                raise
    raise AssertionError("unreachable: the last planner answers or raises")


def own_planners(solver: str, stop: StoppingCriterion | None, seed: int | None,
                 agents: int = 3, mu: int = 10, k: int = 5,
                 fallback: bool = True) -> list[Planner]:
    """The chain's planners in this process: the CBM (stopped by ``stop``), then, with
    ``fallback`` (or alone, ``solver="greedy"``), the greedy build."""
    if solver not in ("cbm", "greedy"):
        raise ValueError(f"replan solver must be 'cbm' or 'greedy', got {solver!r}")
    cbm: Planner = ("cbm", lambda rest: _solve_rest(rest, "cbm", stop, seed, agents, mu, k))
    greedy: Planner = ("greedy",
                       lambda rest: _solve_rest(rest, "greedy", stop, seed, agents, mu, k))
    if solver == "greedy":
        return [greedy]
    return [cbm, greedy] if fallback else [cbm]


def replan(
    problem: Problem,
    plan: Plan | Mapping[str, Any],
    at_s: float,
    alive: list[str],
    *,
    solver: str = "cbm",
    stop: StoppingCriterion | None = None,
    seed: int | None = 1,
    agents: int = 3,
    mu: int = 10,
    k: int = 5,
    criteria: dict[str, float] | None = None,
    fallback: bool = True,
    revision: int | None = None,
    mission_id: str | None = None,
    rem: Remainder | None = None,
    rejected: list[dict[str, Any]] | None = None,
    first: Sequence[Planner] = (),
    before: Callable[[str], object] | None = None,
) -> tuple[Plan, ReplanInfo]:
    """Plan what is left of ``plan`` at ``at_s`` with the robots ``alive`` and merge it
    (:func:`plan_chain` over ``first``, then :func:`own_planners`).

    ``solver``: ``"cbm"`` (stopped by ``stop``; default: 10 s or 200 idle iterations) or
    ``"greedy"``; ``fallback``: try the greedy build when the CBM finds nothing feasible.
    ``criteria`` overrides the mission's weights for the remaining mission, as
    ``compile_mission`` does. ``mission_id``: the merged plan's (default: the plan's).
    ``rem``: the :func:`remainder` already made (``plan``, ``at_s`` and ``alive`` its own).
    ``rejected``: each plan refused by :func:`check_revision` is recorded there (solver,
    number of breaches, the first ones). ``first``: planners tried before this process's
    own (the broker's repair: the team's); ``before``: told each planner's name before it
    plans.
    """
    own = own_planners(solver, stop, seed, agents, mu, k, fallback)
    if rem is None:
        rem = remainder(problem, plan, at_s, alive, criteria)
    return plan_chain(problem, rem, [*first, *own], seed=seed, revision=revision,
                      mission_id=mission_id, rejected=rejected, before=before)


def _solve_rest(rest: Problem, solver: str, stop: StoppingCriterion | None, seed: int | None,
                agents: int, mu: int, k: int) -> Result:
    """The remaining mission planned by ``solver``."""
    from .solve import solve

    if solver == "cbm":
        return solve(rest, "cbm", stop=stop, seed=1 if seed is None else seed,
                     agents=max(1, agents), mu=mu, k=k)
    return solve(rest, "greedy")
