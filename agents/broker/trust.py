"""What a restarted broker believes of the plans robots hand back (``restore``).

A robot holds the plan in force and gives it to a broker that restarts; a compromised robot
could give back a plan of its own. So, before a plan is served again:

* with signing on, it must come with the broker's signature (the ``PlanMsg`` bytes the
  robot kept, ``StateMsg.plan_envelope``), verified again, and say what the robot says;
* a first plan (revision 0: one consensus genotype) is re-evaluated from its schedules: it
  must be a plan of the mission whose makespan and cost are the ones it claims. (A replanned
  plan, merged from what was done and a new plan, is checked by its signature only.)

A plan that fails is not restored from (counted in ``Heard.untrusted_plans``); with none
left the broker plans again from the robots' elites and archives, re-evaluated as always.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from transport.messages import StateMsg

from ..search.merge import evaluate_claim
from .state import BrokerState

log = logging.getLogger("mrplan.broker")


def trusted_plans(b: BrokerState, states: list[StateMsg]) -> list[StateMsg]:
    out = []
    for s in states:
        why = _why_not(b, s)
        if why is None:
            out.append(s)
            continue
        b.heard.untrusted_plans += 1
        if b.served.restored is not None:
            b.served.restored["untrusted_plans"] = b.heard.untrusted_plans
        log.warning("restart: the plan robot %s holds is not restored from: %s", s.sender, why)
    return out


def _why_not(b: BrokerState, s: StateMsg) -> str | None:
    signed = b.net.signed
    if signed is not None:
        m = (signed.decode(s.plan_envelope, ("plan",), fresh=False, any_run=True)
             if s.plan_envelope else None)
        if m is None:
            return "not signed by the broker"
        if m.plan != s.plan or m.plan_revision != s.plan_revision:
            return "not the plan the broker signed"
    if s.plan_revision == 0 and s.plan is not None and not plan_adds_up(b, s.plan):
        return "not a plan of the mission at the objectives it claims"
    return None


def _close(a: float, b: Any) -> bool:
    return isinstance(b, (int, float)) and math.isclose(a, float(b), rel_tol=1e-6, abs_tol=1e-6)


def plan_adds_up(b: BrokerState, plan: dict[str, Any]) -> bool:
    """Its schedules, as routes of the roster in force, re-evaluated: a plan, and the
    makespan and cost it claims."""
    p = b.rs.problem
    sched = plan.get("schedules")
    if not isinstance(sched, dict) or any(r not in p.robot_index for r in sched):
        return False
    try:
        routes = [[p.action_index[e["action"]] for e in sched.get(r, [])] for r in p.robot_ids]
    except (KeyError, TypeError):
        return False
    got = evaluate_claim(p, b.rs.ev, routes)
    if got is None:
        return False
    _routes, mk, cost = got
    return _close(mk, plan.get("makespan_s")) and _close(cost, plan.get("cost_kj"))
