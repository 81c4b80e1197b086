"""The remainder of a repair planned by the robots alive (``--execute``): the team's CBM
agents together, as in the planning phase, for ``--replan-time`` seconds.

The broker sends the repair problem on ``repair`` (a ``MissionMsg`` whose ``repair`` says
which repair, the plan revision being made, the mission time of the snapshot and the seed:
the plan in force repaired for the remainder, ``agents.search.reseed``), repeated every
``REPEAT_S`` until every robot alive sent its plans on ``repair-final/<robot_id>`` or the
search time and a grace have passed. Every plan received is re-evaluated here against the
remainder (``evaluate_claim``: a peer's objectives are never believed), merged into one
archive in robot order as at consensus, and the best by the mission's criteria picked.
:func:`team_plan` answers the result and the record of who planned it; None when no valid
plan came (the caller falls back to its own search).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mission.decompose import decompose
from mission.result import Result
from mission.schedule import Evaluator
from transport.messages import FinalMsg, MissionMsg, RepairSpec, mission_digest

from ..retransmit import retransmit_until
from ..runtime import BROKER, alternatives_ids
from ..search import merge
from ..search.operators import Context
from ..search.reseed import plan_as_genotype
from .state import BrokerState
from .supervision import poll_events

if TYPE_CHECKING:
    from ..search.replan import Remainder

log = logging.getLogger("mrplan.broker")

#: how long after the search time the broker waits for robots' plans that have not come
GRACE_S = 1.0


@dataclass
class TeamRepairs:
    """The broker's side of the repairs by the team: the inbox of the robots' plans and
    the next repair id."""

    box: Any
    #: ids grow across broker runs (a restarted broker's first repair is newer than any
    #: the robots hold): microseconds of the wall clock at the first repair, then + 1
    next_id: int = field(default_factory=lambda: time.time_ns() // 1000)


def _repairs(b: BrokerState) -> TeamRepairs:
    if b.session.team_repair is None:
        node = b.net
        b.session.team_repair = TeamRepairs(node.inbox(node.keys.repair_final("*"), ("final",),
                                               size=256))
    assert isinstance(b.session.team_repair, TeamRepairs)
    return b.session.team_repair


def problem_message(b: BrokerState, rem: Remainder, rev: int, rid: int
                    ) -> tuple[MissionMsg, bool]:
    """The repair problem for the robots of ``rem.rest``; whether it carries a seed."""
    rest = rem.rest
    assert rest is not None
    pc = b.planning
    dec = decompose(rest, mu=pc.mu, k=pc.k)
    ctx = Context.build(rest, Evaluator(rest), dec)
    seed = plan_as_genotype(rest, rem.plan, ctx, np.random.default_rng([b.seed, rev, rid]))
    spec = RepairSpec(id=rid, plan_revision=rev, at_s=round(rem.at_s, 6),
                      seed=None if seed is None else [list(r) for r in seed])
    msg = MissionMsg(
        sender=BROKER, mission_id=b.mid, seq=0, revision=b.rs.revision,
        mission=rem.mission, source=rest.source, criteria_override=b.criteria,
        digest=mission_digest(rem.mission, b.criteria), robots=list(rest.robot_ids),
        seed=b.seed, mu=pc.mu, k=pc.k, alternatives=alternatives_ids(rest, dec.alternatives),
        time_limit=pc.replan_time, repair=spec)
    return msg, seed is not None


def team_plan(b: BrokerState, rem: Remainder, rev: int
              ) -> tuple[Result | None, dict[str, Any]]:
    """The remainder planned by the robots alive (see the module's docstring): the picked
    plan as a result of ``rem.rest`` (None: no valid plan came) and the record."""
    t0 = time.perf_counter()
    tr = _repairs(b)
    rid = tr.next_id
    tr.next_id += 1
    msg, seeded = problem_message(b, rem, rev, rid)
    robots = list(msg.robots)
    got = _collect(b, tr, msg, robots)
    result, record = pick_plan(rem, robots, got, b.team.lost, b.seed)
    record.update(repair_id=rid, seeded=seeded, asked=robots,
                  team_s=round(time.perf_counter() - t0, 3))
    return result, record


def _collect(b: BrokerState, tr: TeamRepairs, msg: MissionMsg, robots: list[str]
             ) -> dict[str, FinalMsg]:
    """The problem (repeated) until every robot alive sent its plans, or the search time
    and ``GRACE_S`` have passed; the plans by robot."""
    node = b.net
    spec = msg.repair
    assert spec is not None
    got: dict[str, FinalMsg] = {}

    def look() -> None:
        poll_events(b)
        for f in tr.box.drain():  # this repair's, from a robot asked, the first of each
            if f.repair == spec.id and f.sender in robots:
                got.setdefault(f.sender, f)
            else:
                b.heard.stale += 1

    retransmit_until(
        lambda: [r for r in robots if r not in got and r not in b.team.lost],
        lambda _waiting: node.publish(
            node.keys.repair, msg.model_copy(update={"seq": node.next_seq()}), block=True),
        timeout=float(msg.time_limit or 0.0) + GRACE_S, look=look, wait=b.tick)
    return got


def pick_plan(rem: Remainder, robots: list[str], got: dict[str, FinalMsg], lost: set[str],
              seed: int | None) -> tuple[Result | None, dict[str, Any]]:
    """The robots' plans (``got``, by robot) re-evaluated against ``rem.rest``, one archive
    fed in robot order, the best by the criteria: its result (None when no plan is valid)
    and the record (who sent how many plans, how many valid, whose plan was chosen)."""
    rest = rem.rest
    assert rest is not None
    ev = Evaluator(rest)
    merged = merge.merge_plans(((r, [(e.routes, e.makespan, e.cost) for e in got[r].archive])
                          for r in robots if r in got), (rest, ev))
    proposals: dict[str, dict[str, Any]] = {}
    for r in robots:
        f = got.get(r)
        if f is None:
            proposals[r] = {"plans": 0, "why": "lost" if r in lost else "missing"}
            continue
        t = merged.per[r]
        proposals[r] = {"plans": t.offered, "valid": t.valid,
                        "best_score": None if t.best_score is None else round(t.best_score, 6),
                        **{k: f.stats[k] for k in ("iterations", "evaluations", "accepted", "seeded")
                           if k in f.stats}}
    picked = merge.pick_plan(merged.archive, ev)
    if picked is None:
        return None, {"by": "broker", "proposals": proposals,
                      "why": "no valid plan from the robots alive"}
    entry, sched = picked
    result = Result(rest, "cbm-team", "feasible", sched, None,
                    [(sched.makespan, sched.cost)], {"proposals": proposals}, seed)
    return result, {"by": "team", "proposals": proposals,
                    "chosen": merged.origin.get(entry.routes),
                    "makespan_s": round(sched.makespan, 3)}
