"""Independent plan validator for the test suite.

Written from the rules in the contract ("Plan" section) only.  It deliberately imports
nothing from the product packages (``mission``, ``agents``, ``transport``) so that the
product's schedule builder is checked by code that does not share its logic.  Its parts
sit beside it: ``validator_mission.py`` reads the mission, ``validator_resources.py``
checks capacities, loads and the plan's ``resources`` report; this module checks the rest
(the robots' lists, the totals, the task tree, precedence).

Public API::

    check_plan(mission: dict, plan: dict, tol: float = 1e-6) -> list[str]
    assert_valid_plan(mission: dict, plan: dict, tol: float = 1e-6) -> None

``check_plan`` returns every violation it finds (an empty list means the plan is valid);
it never raises on malformed input, it reports it.  Each message names its place: a robot
id and entry index (``robot 'ugv-1' entry 2 (action 'a3'): ...``), a tree node, a
precedence pair, or a plan key.  Problems with the mission itself (unknown location names,
missing estimates, ...) are reported with the prefix ``mission:``.

Mission format (contract "Mission file", as written by ``mrplan export``):

* ``robots``: a list of ``{id, type, start, end?, speed_mps, power_w, payload?,
  available_s?, max_busy_s?}`` (a dict keyed by robot id is accepted too).  ``payload`` (a
  number >= 0) is the most load the robot may carry at once.  ``max_busy_s`` (a number
  >= 0) bounds the robot's working time: the time it is back (at its ``end`` after the
  return travel, or its last finish without an end; 0 with nothing to do and no end) minus
  its ``available_s`` (default 0) must not exceed it.
* ``locations``: name -> ``[x, y]`` or ``{"xy": [x, y], "capacity": N}`` (N an integer
  >= 0; ``capacity`` absent or null: no limit).  Wherever a location is expected (``at``,
  ``to``, ``start``, ``end``) an inline ``[x, y]`` (or ``{"xy": [x, y]}``) is accepted as
  well.
* ``actions``: a list of ``{id, at, to?, quality, by, claim?, release?, load?}`` (or a dict
  keyed by action id); ``to`` defaults to ``at``.  ``claim`` / ``release`` map a location
  name to an integer >= 0: units of that location's capacity taken at the action's start /
  given back at its finish; naming a location without a capacity is a mission error.
  ``load`` (a finite number, default 0) is picked up (> 0) or dropped (< 0) by the robot
  doing the action.  ``by`` maps a robot id or a robot type to
  ``{duration_s, cost_kj}``: for a given robot, a key equal to its id wins, otherwise a key
  equal to its type applies.
* ``tree``: nodes ``{id, q, children}`` with ``q`` in AND / XOR / OR (case-insensitive);
  leaves ``{"action": id}`` (a bare string child is read as a leaf too).
* ``precedence``: ``[a, b]`` pairs, a finishes before b starts.  Each side is an action id
  or a task (tree node) id; a task stands for every action in its subtree, and the pair
  must hold for every chosen action on each side.

Travel is euclidean only: distance / ``speed_mps`` seconds, costing
``travel_s * power_w / 1000`` kJ.  A mission key ``travel`` (another travel model) is
ignored.  A robot with ``speed_mps == 0`` may not move at all: any positive distance is a
violation.  Two places closer than ``tol`` metres count as the same place.

Readings of the contract made here (where it is not explicit):

* Time starts at 0 with every robot at its ``start``, busy until its ``available_s``
  (default 0); so the first entry's travel must fit in ``[available_s, start_s]``, and a
  robot with nothing to do is done at its ``available_s`` (plus its way to its end).
* The "chosen" set, used for the task tree and precedence, is the union of
  ``plan["actions"]`` and the scheduled actions (a mismatch between the two is reported
  separately).
* Checks of travel, entry cost, the travel gap and the return to ``end`` use the *true*
  euclidean travel time; checks of ``makespan_s`` and ``cost_kj`` use the plan's own
  ``finish_s`` and entry ``cost_kj`` values (plus the true return travel), so that one
  wrong number is reported once and does not cascade.
* A robot with an ``end`` that has no entries (or is absent from ``schedules``) still
  travels from its ``start`` to its ``end`` at time 0; that travel counts in both totals.
* Makespan of a plan with nothing to do (and no return travel) is 0.
* Comparisons use ``|a - b| <= tol * (1 + max(|a|, |b|))`` (absolute + relative); the
  same slack applies to the inequalities.

Resources (issue 6):

* Occupancy of a location with a capacity, over time: units claimed so far minus units
  released so far, by the chosen, scheduled actions (claims at ``start_s``, releases at
  ``finish_s``).  It must never exceed the capacity.  Events at the same instant (within
  the tolerance): releases first, then claims; so a claim may start exactly when a release
  finishes.  The one exception is an action that claims and releases the same location
  and lasts 0 s: its own release follows its own claim.  The first instant at which a
  location overflows is reported (naming the location, the time and the claiming action),
  with the number of further overflowing claims.  Occupancy below 0 (releasing more than
  was claimed) is not a violation of that rule and is not reported; the peak is at least 0.
* Load: along each robot's list, in list order, the running sum of the actions' ``load``
  (from 0) never exceeds the robot's ``payload`` (when it has one) and never goes below 0.
  The first entry breaking each bound is reported per robot.
* A plan key ``resources`` is optional; when present it is checked:
  ``peak_occupancy`` (location -> int) must give every location with a capacity and equal
  the true peak of its occupancy (0 for a location without capacity); ``capacity`` must
  equal the mission's capacities; ``peak_load`` (robot -> number) must give every robot
  with a payload and equal the true peak running load (the maximum of 0 and the running
  sums); ``payload`` must equal the mission's payloads.  A reported peak above its
  reported limit is a violation too, unless the true peak already overflowed (then the
  timeline or load check has said so once).
"""

from __future__ import annotations

import math
from typing import Any

try:
    from validator_mission import Action, Node, Robot, fmt, fmt_xy, is_num, short, sorted_ids
    from validator_resources import ResourceChecks
except ImportError:  # tests/ imported as a package
    from .validator_mission import Action, Node, Robot, fmt, fmt_xy, is_num, short, sorted_ids
    from .validator_resources import ResourceChecks

__all__ = ["check_plan", "assert_valid_plan"]


def check_plan(mission: dict, plan: dict, tol: float = 1e-6) -> list[str]:
    """Return every violation of the contract's plan-validity rules (empty list = valid)."""
    try:
        return _Checker(mission, plan, tol).run()
    except Exception as exc:  # pragma: no cover - a bug here must not hide the plan's own
        return [f"validator: internal error while checking: {type(exc).__name__}: {exc}"]


def assert_valid_plan(mission: dict, plan: dict, tol: float = 1e-6) -> None:
    """Raise AssertionError listing every violation, if there is any."""
    problems = check_plan(mission, plan, tol)
    if problems:
        raise AssertionError(
            f"plan has {len(problems)} violation(s):\n" + "\n".join(f"  - {p}" for p in problems)
        )


def unexcused(problems: list[str], impossible: list[str]) -> list[str]:
    """The problems a report's impossible tasks do not excuse: only a tree line (a branch
    incomplete, an action not chosen) that names one of those tasks is excused; any other
    rule (precedence, capacity, travel, ...) never is."""
    return [p for p in problems
            if not (p.startswith("tree:") and any(f"'{t}'" in p or f"> {t}(" in p
                                                    for t in impossible))]


_PLAN_KEYS = ("makespan_s", "cost_kj", "actions", "schedules")


class _Walk:
    """What the walk along the robots' lists gathers for the checks after it."""

    def __init__(self) -> None:
        self.occurrences: dict[str, list[str]] = {}
        self.times: dict[str, tuple[float, float]] = {}  # action -> (start, finish), first seen
        self.totals_ok = True
        self.expected_makespan = 0.0
        self.makespan_who = "no entries"
        self.entries_cost = 0.0
        self.return_cost = 0.0
        self.returns: list[str] = []


class _Cursor:
    """Where one robot is along its list: its place and the previous entry."""

    def __init__(self, place: tuple[float, float] | None, available: float = 0.0) -> None:
        self.place = place
        self.prev_finish = available
        self.prev_start: float | None = None
        self.prev_label = f"its start at time {fmt(available)}"
        self.done = available


class _Checker(ResourceChecks):
    def __init__(self, mission: Any, plan: Any, tol: float) -> None:
        super().__init__(mission, tol)
        self.plan = plan

    # ---- plan numbers ----------------------------------------------------------------
    def num(self, container: dict, key: str, where: str) -> float | None:
        if key not in container:
            self.err(f"{where}: missing '{key}'")
            return None
        v = container[key]
        if not is_num(v):
            self.err(f"{where}: '{key}' is {short(v)}, not a number")
            return None
        if not math.isfinite(v):
            self.err(f"{where}: '{key}' is {short(v)}, not finite")
            return None
        if v < 0 and not self.le(0.0, float(v)):
            self.err(f"{where}: '{key}' is {fmt(v)}, negative")
        return float(v)

    # ---- main -----------------------------------------------------------------------------
    def run(self) -> list[str]:
        self.parse_mission()
        plan = self.plan
        if not isinstance(plan, dict):
            self.err("plan: not an object")
            return self.out
        for key in _PLAN_KEYS:
            if key not in plan:
                self.err(f"plan: missing required key '{key}'")

        makespan = self.num(plan, "makespan_s", "plan") if "makespan_s" in plan else None
        total_cost = self.num(plan, "cost_kj", "plan") if "cost_kj" in plan else None
        listed = self._listed(plan)
        schedules = plan.get("schedules", {})
        if not isinstance(schedules, dict):
            self.err("plan: 'schedules' is not a mapping of robot id -> list")
            schedules = {}

        walk = _Walk()
        robot_ids = list(schedules.keys()) + [r for r in self.robots if r not in schedules]
        for rid in robot_ids:
            self._walk_robot(rid, schedules.get(rid, []), walk)
        self._check_totals(makespan, total_cost, walk)
        self._check_once(listed, walk.occurrences)

        chosen = set(listed) | set(walk.occurrences)
        self.check_tree(chosen)
        self.check_precedence(chosen, walk.times)
        occ_peaks, overflowed = self.check_capacity(chosen, walk.times)
        load_peaks, overloaded = self.check_loads(schedules, robot_ids)
        if "resources" in plan:
            self.check_resources(plan["resources"], occ_peaks, overflowed, load_peaks,
                                 overloaded)
        return self.out

    def _listed(self, plan: dict) -> list[str]:
        """The plan's ``actions``: the ids, each one at most once."""
        listed: list[str] = []
        raw_actions = plan.get("actions", [])
        if not isinstance(raw_actions, list):
            self.err("plan: 'actions' is not a list")
            raw_actions = []
        for i, a in enumerate(raw_actions):
            if isinstance(a, str):
                listed.append(a)
            else:
                self.err(f"plan: actions[{i}] is {short(a)}, not an action id")
        counts: dict[str, int] = {}
        for a in listed:
            counts[a] = counts.get(a, 0) + 1
        for a, c in counts.items():
            if c > 1:
                self.err(f"plan: action {a!r} appears {c} times in 'actions'")
        return listed

    # ---- one robot's list -------------------------------------------------------------------
    def _walk_robot(self, rid: str, lst: Any, walk: _Walk) -> None:
        robot = self.robots.get(rid)
        if robot is None:
            self.err(f"robot {rid!r}: not a robot of the mission")
        if not isinstance(lst, list):
            self.err(f"robot {rid!r}: schedule is not a list")
            walk.totals_ok = False
            return
        cur = _Cursor(robot.start if robot is not None else None,
                      robot.available if robot is not None else 0.0)
        for i, entry in enumerate(lst):
            self._entry(rid, robot, i, entry, cur, walk)
        if robot is not None and robot.has_end:
            self._return_to_end(rid, robot, bool(lst), cur, walk)
        if robot is not None and robot.max_busy is not None:
            span = cur.done - robot.available
            if not self.le(span, robot.max_busy):
                self.err(f"robot {rid!r}: back at {fmt(cur.done)}"
                         + (" (at its end)" if robot.has_end else " (its last finish)")
                         + f", {fmt(span)} s after it is available at {fmt(robot.available)}: "
                         f"over its max_busy_s {fmt(robot.max_busy)}")
        if cur.done > walk.expected_makespan or walk.makespan_who == "no entries":
            walk.expected_makespan = max(walk.expected_makespan, cur.done)
            walk.makespan_who = f"robot {rid!r}" + (
                " including its travel to its end"
                if robot is not None and robot.has_end
                else ""
            )

    def _entry(self, rid: str, robot: Robot | None, i: int, entry: Any, cur: _Cursor,
               walk: _Walk) -> None:
        where = f"robot {rid!r} entry {i}"
        if not isinstance(entry, dict):
            self.err(f"{where}: not an object")
            cur.place = None
            walk.totals_ok = False
            return
        aid = entry.get("action")
        if not isinstance(aid, str):
            self.err(f"{where}: 'action' is {short(aid)}, not an action id")
            cur.place = None
            walk.totals_ok = False
            return
        where = f"robot {rid!r} entry {i} (action {aid!r})"
        walk.occurrences.setdefault(aid, []).append(f"robot {rid!r} entry {i}")
        start = self.num(entry, "start_s", where)
        finish = self.num(entry, "finish_s", where)
        travel_s = self.num(entry, "travel_s", where)
        cost = self.num(entry, "cost_kj", where)
        if start is not None and finish is not None and aid not in walk.times:
            walk.times[aid] = (start, finish)
        if cost is None:
            walk.totals_ok = False
        else:
            walk.entries_cost += cost
        if finish is None:
            walk.totals_ok = False
        else:
            cur.done = max(cur.done, finish)

        action = self.actions.get(aid)
        est = None
        if action is None:
            self.err(f"{where}: unknown action (not in the mission)")
        elif robot is not None:
            est = self.estimate(action, robot)
            if est is None:
                self.err(
                    f"{where}: robot {rid!r} (type {robot.type!r}) is not able to do "
                    f"action {aid!r} (its 'by' has {sorted(action.by)})"
                )
        overlap = self._check_order(where, i, start, cur)
        true_t = self._check_travel(where, rid, robot, action, start, travel_s, overlap, cur)
        if est is not None and robot is not None:
            self._check_estimate(where, rid, aid, robot, est, (start, finish, cost),
                                 true_t if true_t is not None else travel_s)

        cur.place = action.to if action is not None else None
        if finish is not None:
            cur.prev_finish = finish
        if start is not None:
            cur.prev_start = start
        cur.prev_label = f"entry {i} (action {aid!r})"

    def _check_order(self, where: str, i: int, start: float | None, cur: _Cursor) -> bool:
        """Start order and overlap with the previous entry; True if they overlap."""
        overlap = False
        if start is not None:
            prev_start = cur.prev_start
            if prev_start is not None and start < prev_start and not self.le(
                prev_start, start
            ):
                self.err(
                    f"{where}: start_s {fmt(start)} is before the previous entry's "
                    f"start_s {fmt(prev_start)} (list not in start order)"
                )
            if i > 0 and not self.le(cur.prev_finish, start):
                overlap = True
                self.err(
                    f"{where}: overlaps {cur.prev_label}: starts at {fmt(start)} before "
                    f"it finishes at {fmt(cur.prev_finish)}"
                )
        return overlap

    def _check_travel(self, where: str, rid: str, robot: Robot | None, action: Action | None,
                      start: float | None, travel_s: float | None, overlap: bool,
                      cur: _Cursor) -> float | None:
        """The travel to the action: possible, as reported, and fitting before its start.
        Returns the true travel time (None when it cannot be known)."""
        place = cur.place
        if robot is None or action is None or place is None or action.at is None:
            return None
        dist, true_t = self.travel(robot, place, action.at)
        if true_t is None:
            if robot.speed is not None:
                self.err(
                    f"{where}: robot {rid!r} has speed 0 and may not move, but "
                    f"would have to travel {fmt(dist)} m from {fmt_xy(place)} "
                    f"to {fmt_xy(action.at)}"
                )
            return None
        if travel_s is not None and not self.close(travel_s, true_t):
            self.err(
                f"{where}: travel_s {fmt(travel_s)} != {fmt(true_t)} "
                f"(distance {fmt(dist)} m from {fmt_xy(place)} to "
                f"{fmt_xy(action.at)} at {fmt(robot.speed)} m/s)"
            )
        if start is not None and not overlap:
            ready = cur.prev_finish + true_t
            if not self.le(ready, start):
                self.err(
                    f"{where}: travel does not fit before start_s: "
                    f"{cur.prev_label} ends at {fmt(cur.prev_finish)}, plus travel "
                    f"{fmt(true_t)} s = {fmt(ready)} > start_s {fmt(start)}"
                )
        return true_t

    def _check_estimate(self, where: str, rid: str, aid: str, robot: Robot, est: dict,
                        numbers: tuple[float | None, float | None, float | None],
                        t_used: float | None) -> None:
        """The entry's length and cost against the robot's estimate (cost plus travel)."""
        start, finish, cost = numbers
        dur = est.get("duration_s")
        if not (is_num(dur) and math.isfinite(dur) and dur >= 0):
            self.merr(f"action {aid!r} for robot {rid!r}: duration_s is {dur!r}")
        elif start is not None and finish is not None:
            if not self.close(finish - start, float(dur)):
                self.err(
                    f"{where}: lasts {fmt(finish - start)} s (finish_s "
                    f"{fmt(finish)} - start_s {fmt(start)}), but its duration "
                    f"for robot {rid!r} is {fmt(dur)} s"
                )
        acost = est.get("cost_kj")
        if not (is_num(acost) and math.isfinite(acost)):
            self.merr(f"action {aid!r} for robot {rid!r}: cost_kj is {acost!r}")
        elif cost is not None and robot.power is not None and t_used is not None:
            want = float(acost) + t_used * robot.power / 1000.0
            if not self.close(cost, want):
                self.err(
                    f"{where}: cost_kj {fmt(cost)} != {fmt(want)} (action "
                    f"cost {fmt(acost)} + travel {fmt(t_used)} s x "
                    f"{fmt(robot.power)} W / 1000)"
                )

    def _return_to_end(self, rid: str, robot: Robot, has_entries: bool, cur: _Cursor,
                       walk: _Walk) -> None:
        """The travel from the robot's last place to its end, after its last entry."""
        place = cur.place
        if robot.end is None or place is None or robot.power is None:
            walk.totals_ok = False
            return
        dist, ret_t = self.travel(robot, place, robot.end)
        if ret_t is None:
            walk.totals_ok = False
            if robot.speed is not None:
                self.err(
                    f"robot {rid!r}: has speed 0 and may not move, but its end "
                    f"{fmt_xy(robot.end)} is {fmt(dist)} m from its last place "
                    f"{fmt_xy(place)}"
                )
            return
        last = cur.prev_finish if has_entries else robot.available
        cur.done = max(cur.done, last + ret_t)
        rc = ret_t * robot.power / 1000.0
        walk.return_cost += rc
        if ret_t > 0:
            walk.returns.append(
                f"robot {rid!r} returns to its end at {fmt(last + ret_t)} "
                f"(travel {fmt(ret_t)} s, {fmt(rc)} kJ)"
            )

    # ---- the plan's totals and its list of actions ---------------------------------------
    def _check_totals(self, makespan: float | None, total_cost: float | None,
                      walk: _Walk) -> None:
        returns = walk.returns
        if (walk.totals_ok and makespan is not None
                and not self.close(makespan, walk.expected_makespan)):
            self.err(
                f"plan: makespan_s {fmt(makespan)} != true maximum finish "
                f"{fmt(walk.expected_makespan)} ({walk.makespan_who})"
                + (f"; with end travel: {'; '.join(returns)}" if returns else "")
            )
        want_cost = walk.entries_cost + walk.return_cost
        if walk.totals_ok and total_cost is not None and not self.close(total_cost, want_cost):
            self.err(
                f"plan: cost_kj {fmt(total_cost)} != true sum {fmt(want_cost)} (entries "
                f"{fmt(walk.entries_cost)} + end travel {fmt(walk.return_cost)})"
                + (f"; {'; '.join(returns)}" if returns else "")
            )

    def _check_once(self, listed: list[str], occurrences: dict[str, list[str]]) -> None:
        """Every action scheduled exactly once, and listed in ``actions``."""
        listed_set = set(listed)
        for aid in listed:
            if aid not in occurrences:
                self.err(f"action {aid!r}: in plan 'actions' but not scheduled on any robot")
        for aid, places in occurrences.items():
            if len(places) > 1:
                self.err(
                    f"action {aid!r}: scheduled {len(places)} times ({', '.join(places)}); "
                    f"must be exactly once"
                )
            if aid not in listed_set:
                self.err(f"action {aid!r}: scheduled ({places[0]}) but not in plan 'actions'")

    # ---- task tree ------------------------------------------------------------------------
    def check_tree(self, chosen: set[str]) -> None:
        root = self.root
        in_tree = root.actions if root is not None else frozenset()
        for aid in sorted(chosen):
            if aid in self.actions and aid not in in_tree:
                self.err(f"tree: chosen action {aid!r} is not in the task tree")
        if root is None:
            return
        memo: dict[int, bool] = {}

        def touched(n: Node) -> bool:
            return not n.actions.isdisjoint(chosen)

        def complete(n: Node) -> bool:
            k = id(n)
            if k in memo:
                return memo[k]
            if n.action is not None:
                r = n.action in chosen
            elif n.q == "AND":
                r = all(complete(c) for c in n.children)
            else:
                t = [c for c in n.children if touched(c)]
                if not t:
                    r = any(complete(c) for c in n.children)
                elif n.q == "XOR":
                    r = len(t) == 1 and complete(t[0])
                else:  # OR
                    r = all(complete(c) for c in t)
            memo[k] = r
            return r

        def names(n: Node) -> str:
            return ", ".join(repr(a) for a in sorted(n.actions & chosen))

        def require(n: Node, path: list[str]) -> None:
            here = path + [n.label if n.q is None else f"{n.label}({n.q})"]
            p = " > ".join(here)
            if n.action is not None:
                if n.action not in chosen:
                    self.err(f"tree: action {n.action!r} is required but not chosen ({p})")
                return
            if n.q == "AND":
                for c in n.children:
                    require(c, here)
                return
            t = [c for c in n.children if touched(c)]
            if not t:
                if not any(complete(c) for c in n.children):
                    self.err(f"tree: {n.q} node {n.label!r} has no chosen branch ({p})")
                return
            if n.q == "XOR":
                if len(t) > 1:
                    self.err(
                        f"tree: XOR node {n.label!r} has chosen actions in "
                        f"{len(t)} branches, exactly one allowed: "
                        + "; ".join(f"branch {c.label!r} ({names(c)})" for c in t)
                        + f" ({p})"
                    )
                    return
                if not complete(t[0]):
                    self.err(
                        f"tree: XOR node {n.label!r}: chosen branch {t[0].label!r} "
                        f"({names(t[0])}) is incomplete ({p})"
                    )
                    require(t[0], here)
                return
            for c in t:  # OR: every branch with chosen actions must be complete
                if not complete(c):
                    self.err(
                        f"tree: OR node {n.label!r}: branch {c.label!r} has chosen actions "
                        f"({names(c)}) but is incomplete, so they do not count ({p})"
                    )
                    require(c, here)

        require(root, [])

    # ---- precedence ----------------------------------------------------------------------
    def check_precedence(self, chosen: set[str], times: dict[str, tuple[float, float]]) -> None:
        for pa, pb, sa, sb in self.prec:
            for a in sorted_ids(sa & chosen):
                for b in sorted_ids(sb & chosen):
                    if a not in times or b not in times:
                        continue
                    fa, sb_ = times[a][1], times[b][0]
                    if not self.le(fa, sb_):
                        self.err(
                            f"precedence [{pa}, {pb}]: action {a!r} finishes at {fmt(fa)} "
                            f"after action {b!r} starts at {fmt(sb_)}"
                        )
