"""Merge-then-pick, written once: the plans of several sources merged, in the sources'
order, into one archive of 100, and the plan the mission's criteria pick from it. The
coalition of one process merges its agents' archives (its own plans: taken as they are);
the broker the robots' archives at consensus and their proposals in a repair by the team
(each plan re-evaluated here, :func:`evaluate_claim`: a peer's objectives are never
believed; a genotype several sources sent is evaluated once)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from mission.check import valid_genotype
from mission.problem import Problem
from mission.schedule import OK, Evaluator, Routes, Schedule

from .fitness import Archive, Entry

#: a plan as a source offers it: (genotype, claimed makespan, claimed cost)
Offer = tuple[Any, float, float]


def evaluate_claim(problem: Problem, ev: Evaluator, routes: Any
                   ) -> tuple[Routes, float, float] | None:
    """Re-evaluate a claimed genotype: (routes, makespan, cost) or None if it is not a plan."""
    fr = valid_genotype(problem, routes)
    if fr is None:
        return None
    st, mk, c = ev.evaluate(fr)
    if st != OK:
        return None
    return fr, mk, c


@dataclass
class Tally:
    """What one source offered: plans, valid ones, the best score among them."""

    offered: int = 0
    valid: int = 0
    best_score: float | None = None


@dataclass
class Merged:
    """The merged archive, and what went into it."""

    archive: Archive
    offered: int = 0
    rejected: int = 0
    #: distinct genotypes evaluated
    distinct: int = 0
    per: dict[str, Tally] = field(default_factory=dict)
    #: each plan of the archive's first source
    origin: dict[Any, str] = field(default_factory=dict)


def merge_plans(sources: Iterable[tuple[str, Iterable[Offer]]],
                check: tuple[Problem, Evaluator] | None, size: int = 100) -> Merged:
    """The plans of ``sources`` (name, offers) merged in their order into an archive of
    ``size``: each re-evaluated on ``check``'s problem and evaluator, or taken as offered
    when ``check`` is None (a process's own plans)."""
    out = Merged(Archive(size=size))
    seen: dict[Any, tuple[Routes, float, float] | None] = {}
    for name, offers in sources:
        tally = out.per.setdefault(name, Tally())
        for routes, mk, c in offers:
            tally.offered += 1
            out.offered += 1
            got = (routes, mk, c) if check is None else _evaluated(seen, check, routes)
            if got is None:
                out.rejected += 1
                continue
            tally.valid += 1
            if check is not None:
                score = check[1].score(got[1], got[2])
                tally.best_score = score if tally.best_score is None \
                    else min(tally.best_score, score)
            out.origin.setdefault(got[0], name)
            out.archive.add(*got)
    out.distinct = len(seen)
    return out


def _evaluated(seen: dict[Any, tuple[Routes, float, float] | None],
               check: tuple[Problem, Evaluator], routes: Any
               ) -> tuple[Routes, float, float] | None:
    try:
        key: Any = tuple(tuple(x) for x in routes)
    except TypeError:
        key = None
    if key is not None and key in seen:
        return seen[key]
    got = evaluate_claim(check[0], check[1], routes)
    if key is not None:
        seen[key] = got
    return got


def pick_plan(archive: Archive, ev: Evaluator) -> tuple[Entry, Schedule] | None:
    """The plan the mission's criteria pick from ``archive``, and its schedule; None from
    an empty archive."""
    pick = archive.pick(ev.weights)
    if pick is None:
        return None
    return pick, ev.schedule(pick.routes)
