"""What a distributed run reports at its end: the broker's ``stats`` read as typed views
(:class:`RunStats`), and the lines the launcher logs from them.

The broker writes its figures into the plan's ``stats`` (``agents.broker.stats``); a
:class:`~mission.plan.Plan` keeps them as extra fields of its ``Stats``. The views below
type the ones the report reads (unknown keys are kept, missing ones take their defaults:
a plan from an older broker still reports).
"""

from __future__ import annotations

import logging
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from mission.plan import Plan, PlanExecution


def summary_line(plan: Plan | dict[str, Any]) -> str:
    """:meth:`Plan.summary` of a plan or of its JSON dict (read as it is, not validated:
    a plan the launcher just received is summarised, never rejected, here)."""
    if isinstance(plan, Plan):
        return plan.summary()
    return Plan.model_construct(**plan).summary()


class _View(BaseModel):
    model_config = ConfigDict(extra="allow")


class RobotRates(_View):
    msgs_out_per_s: float = 0.0
    bytes_out_per_s: float = 0.0
    messaging_cpu_share: float = 0.0


class ProcessFault(_View):
    """A signal the launcher sent, and when the broker noticed it."""

    robot: str
    action: str
    at_s: float
    detected_after_s: float | None = None


class RosterChange(_View):
    revision: int
    t_s: float
    robots: list[str]
    reason: str
    detect_to_roster_s: float | None = None


class FaultStats(_View):
    spec: str | None = None
    process: list[ProcessFault] = Field(default_factory=list)
    rosters: list[RosterChange] = Field(default_factory=list)
    #: process -> link filter counter -> count
    link: dict[str, dict[str, int]] = Field(default_factory=dict)


class ConsensusStats(_View):
    acks: dict[str, str] = Field(default_factory=dict)
    not_agreed: list[str] = Field(default_factory=list)
    #: robots present by their token only: nothing they sent was ever heard
    token_only: list[str] = Field(default_factory=list)


class ReplanEntry(_View):
    """One replan after consensus (the broker's ``stats.replans``)."""

    at_s: float = 0.0
    dead: list[str] = Field(default_factory=list)
    replan_s: float = 0.0
    solver: str | None = None


class RunStats(_View):
    """The figures of a distributed run the report reads."""

    agents: int = 0
    evaluations: int = 0
    messages_total: int = 0
    #: elites messages
    messages: int = 0
    bytes: int = 0
    planning_s: float = 0.0
    per_robot: dict[str, RobotRates] = Field(default_factory=dict)
    faults: FaultStats = Field(default_factory=FaultStats)
    consensus: ConsensusStats = Field(default_factory=ConsensusStats)
    replans: list[ReplanEntry] = Field(default_factory=list)
    #: process -> {"dropped": {reason: n}, "refused": {reason: n}}, and the totals
    audit: dict[str, Any] = Field(default_factory=dict)

    @classmethod
    def of(cls, plan: Plan) -> RunStats:
        return cls.model_validate(plan.stats.model_dump())


def report(plan: Plan, log: logging.Logger) -> None:
    """The run's summary: the plan, messages, faults and their detection, consensus."""
    stats = RunStats.of(plan)
    line = executed_line(plan) or plan.summary()
    said = audit_text(stats.audit)
    log.info("%s%s", line, f"; {said}" if said else "")
    rates = ", ".join(
        f"{r}: {s.msgs_out_per_s:.1f} msg/s {s.bytes_out_per_s / 1000:.1f} kB/s"
        f" ({100 * s.messaging_cpu_share:.1f} % CPU on messaging)"
        for r, s in stats.per_robot.items())
    log.info("%d agents, %d evaluations, %d messages (%d elites), %.1f kB in %.1f s; %s",
             stats.agents, stats.evaluations, stats.messages_total, stats.messages,
             stats.bytes / 1000, stats.planning_s, rates)
    faults = stats.faults
    for f in faults.process:
        seen = f.detected_after_s
        log.info("fault %s %s at %.1f s: %s", f.action, f.robot, f.at_s,
                 f"noticed by the broker after {1000 * seen:.0f} ms" if seen is not None
                 else "not noticed by the broker")
    for r in faults.rosters[1:]:
        log.info("roster revision %d at %.1f s: %s (%s)%s", r.revision, r.t_s,
                 ", ".join(r.robots), r.reason,
                 f"; {1000 * r.detect_to_roster_s:.0f} ms after detection"
                 if r.detect_to_roster_s is not None else "")
    counts = {n: c for n, c in faults.link.items() if any(c.values())}
    if faults.spec and counts:
        log.info("link faults: %s", "; ".join(
            f"{n}: " + ", ".join(f"{v} {k}" for k, v in c.items() if v)
            for n, c in counts.items()))
    cons = stats.consensus
    if cons.not_agreed:
        log.warning("not agreed: %s", {r: cons.acks[r] for r in cons.not_agreed})
    if cons.token_only:
        log.warning("present by their liveliness token only (nothing they sent was heard: "
                    "a squatted token?): %s", ", ".join(cons.token_only))


#: drops every run has, left out of the summary line (plan.json's stats.audit has them): a
#: robot's progress from before it joined the run, a mission superseded by its repeat
EXPECTED = frozenset({"no_run", "superseded"})


def audit_text(audit: dict[str, Any]) -> str:
    """What every process dropped and refused, by reason (``stats.audit``), in a few words:
    ``dropped 120 (broker: 100 over_budget, 20 bad_signature; ugv-1: 3 future_sequence)``;
    empty when nothing was (but the EXPECTED drops)."""
    parts = []
    for what in ("dropped", "refused"):
        per = []
        total = 0
        for proc, counts in audit.items():
            got = counts.get(what) if isinstance(counts, dict) else None
            if not isinstance(got, dict) or not got:
                continue
            items = sorted(((int(n), str(k)) for k, n in got.items()
                            if isinstance(n, (int, float)) and n and k not in EXPECTED),
                           reverse=True)
            total += sum(n for n, _ in items)
            if items:
                per.append(f"{proc}: " + ", ".join(f"{n} {k}" for n, k in items))
        if per:
            parts.append(f"{what} {total} ({'; '.join(per)})")
    return ", ".join(parts)


def executed_line(plan: Plan) -> str | None:
    """The summary of a plan as executed (``--execute``: its ``execution`` report), with
    what was planned beside it; None for a plan that was not executed."""
    ex = plan.execution
    if ex is None or ex.complete is None:
        return None
    per = ", ".join(f"{r}: {len(s)}" for r, s in plan.schedules.items())
    done = (f"executed in {plan.makespan_s:.1f} s" if ex.complete
            else f"executed in part ({len(ex.not_done or [])} actions not done), "
                 f"{plan.makespan_s:.1f} s")
    lb, gap = plan.stats.lower_bound_s, plan.stats.gap
    bound = f" (lower bound {lb:.1f} s, gap {100 * gap:.1f} %)" \
        if lb is not None and gap is not None else ""
    line = (f"{plan.mission_id}: {done}{bound}, cost {plan.cost_kj:.2f} kJ, "
            f"{len(plan.actions)} actions done ({per})")
    first = ex.planned_makespan_s
    if first is not None:
        line += f"; planned {first:.1f} s at consensus"
    revs = [r for r in ex.revisions or [] if "error" not in r]
    planned = ex.planned
    if revs and isinstance(planned, dict) and isinstance(planned.get("makespan_s"), (int, float)) \
            and isinstance(planned.get("cost_kj"), (int, float)):
        line += (f", {planned['makespan_s']:.1f} s and {planned['cost_kj']:.2f} kJ in "
                 f"revision {planned.get('revision')}")
    line = f"{line}; {len(revs)} revision{'s' if len(revs) != 1 else ''}"
    return line + _rules_part(ex)


def _rules_part(ex: PlanExecution) -> str:
    """What the executed line says of the mission's rules (``execution.rules``) and of the
    tasks that could not be done (``execution.impossible``)."""
    out = ""
    imp = ex.impossible or []
    if imp:
        out += (f"; {len(imp)} task{'s' if len(imp) != 1 else ''} impossible: "
                + ", ".join(str(i.get("task")) for i in imp[:5])
                + (" ..." if len(imp) > 5 else ""))
    if ex.rules is None:
        return out
    broken = broken_rules(ex.rules)
    if not broken:
        return out + "; every rule of the mission holds"
    return out + "; BREAKS the mission's rules: " + ", ".join(broken)


def broken_rules(rules: dict[str, Any] | None) -> list[str]:
    """The rules an execution report's check (``execution.rules``) says its plan breaks,
    each as ``rule (count)``; empty when they hold or the report has no check."""
    if not isinstance(rules, dict) or rules.get("hold") is not False:
        return []
    broken = rules.get("broken")
    if not isinstance(broken, dict) or not broken:
        return ["unnamed"]
    return [f"{r} ({v.get('count') if isinstance(v, dict) else '?'})"
            for r, v in broken.items()]


def execution_breaks_rules(plan: Plan) -> list[str]:
    """:func:`broken_rules` of a plan's execution report."""
    return broken_rules(plan.execution.rules) if plan.execution is not None else []


def replan_line(plan: Plan) -> str:
    """A replanned plan in one line: its summary and how the last replan went."""
    replans = RunStats.of(plan).replans
    info = replans[-1] if replans else ReplanEntry()
    return (f"{plan.summary()}; replanned at {info.at_s:.1f} s into the plan without "
            f"{', '.join(info.dead)} in {info.replan_s:.2f} s ({info.solver})")
