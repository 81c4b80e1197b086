"""Independent plan validator for the test suite.

Written from the rules in the contract ("Plan" section) only.  It deliberately imports
nothing from the product packages (``mission``, ``agents``, ``transport``) so that the
product's schedule builder is checked by code that does not share its logic.

Public API::

    check_plan(mission: dict, plan: dict, tol: float = 1e-6) -> list[str]
    assert_valid_plan(mission: dict, plan: dict, tol: float = 1e-6) -> None

``check_plan`` returns every violation it finds (an empty list means the plan is valid);
it never raises on malformed input, it reports it.  Each message names its place: a robot
id and entry index (``robot 'ugv-1' entry 2 (action 'a3'): ...``), a tree node, a
precedence pair, or a plan key.  Problems with the mission itself (unknown location names,
missing estimates, ...) are reported with the prefix ``mission:``.

Mission format (contract "Mission file", as written by ``mrplan export``):

* ``robots``: a list of ``{id, type, start, end?, speed_mps, power_w, payload?}`` (a dict
  keyed by robot id is accepted too).  ``payload`` (a number >= 0) is the most load the
  robot may carry at once.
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

* Time starts at 0 with every robot at its ``start``; so the first entry's travel must fit
  in ``[0, start_s]``.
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
from collections.abc import Iterable
from typing import Any

__all__ = ["check_plan", "assert_valid_plan"]

_QS = ("AND", "XOR", "OR")
_PLAN_KEYS = ("makespan_s", "cost_kj", "actions", "schedules")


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


# --------------------------------------------------------------------------------------
# helpers


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _as_count(v: Any) -> int | None:
    """An integer >= 0 (an integral float is read as one), else None."""
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v if v >= 0 else None
    if isinstance(v, float) and math.isfinite(v) and v.is_integer() and v >= 0:
        return int(v)
    return None


def _short(v: Any, limit: int = 60) -> str:
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _fmt(v: Any) -> str:
    if _is_num(v):
        return f"{float(v):.6g}"
    return _short(v)


def _fmt_xy(p: tuple[float, float]) -> str:
    return f"({p[0]:.6g}, {p[1]:.6g})"


class _Node:
    __slots__ = ("label", "q", "children", "action", "actions")

    def __init__(self, label: str, q: str | None, action: str | None) -> None:
        self.label = label
        self.q = q
        self.action = action
        self.children: list[_Node] = []
        self.actions: frozenset[str] = frozenset()


class _Robot:
    __slots__ = ("id", "type", "start", "end", "has_end", "speed", "power", "payload")

    def __init__(self, rid: str) -> None:
        self.id = rid
        self.type: str | None = None
        self.start: tuple[float, float] | None = None
        self.end: tuple[float, float] | None = None
        self.has_end = False
        self.speed: float | None = None
        self.power: float | None = None
        self.payload: float | None = None


class _Action:
    __slots__ = ("id", "at", "to", "by", "claim", "release", "load")

    def __init__(self, aid: str) -> None:
        self.id = aid
        self.at: tuple[float, float] | None = None
        self.to: tuple[float, float] | None = None
        self.by: dict = {}
        self.claim: dict[str, int] = {}
        self.release: dict[str, int] = {}
        self.load = 0.0


class _Checker:
    def __init__(self, mission: Any, plan: Any, tol: float) -> None:
        self.mission = mission if isinstance(mission, dict) else {}
        self.plan = plan
        self.tol = float(tol)
        self.out: list[str] = []
        self.mission_ok = isinstance(mission, dict)
        self.locations: dict[str, tuple[float, float]] = {}
        self.capacity: dict[str, int] = {}
        self.robots: dict[str, _Robot] = {}
        self.actions: dict[str, _Action] = {}
        self.root: _Node | None = None
        self.nodes: dict[str, _Node] = {}
        self.prec: list[tuple[str, str, frozenset[str], frozenset[str]]] = []

    # ---- tolerance ------------------------------------------------------------------
    def close(self, a: float, b: float) -> bool:
        return abs(a - b) <= self.tol * (1.0 + max(abs(a), abs(b)))

    def le(self, a: float, b: float) -> bool:
        return a <= b + self.tol * (1.0 + max(abs(a), abs(b)))

    def err(self, msg: str) -> None:
        self.out.append(msg)

    def merr(self, msg: str) -> None:
        self.out.append(f"mission: {msg}")

    # ---- mission parsing --------------------------------------------------------------
    def _items(self, key: str) -> list[tuple[str, dict]]:
        raw = self.mission.get(key)
        items: list[tuple[str, dict]] = []
        if isinstance(raw, dict):
            for k, v in raw.items():
                if isinstance(v, dict):
                    items.append((str(v.get("id", k)), v))
                else:
                    self.merr(f"{key}[{k!r}] is not an object")
        elif isinstance(raw, list):
            for i, v in enumerate(raw):
                if isinstance(v, dict) and isinstance(v.get("id"), str):
                    items.append((v["id"], v))
                else:
                    self.merr(f"{key}[{i}] is not an object with a string 'id'")
        else:
            self.merr(f"'{key}' is missing or not a list")
        seen: set[str] = set()
        for ident, _ in items:
            if ident in seen:
                self.merr(f"{key}: duplicate id {ident!r}")
            seen.add(ident)
        return items

    def _xy(self, v: Any) -> tuple[float, float] | None:
        if (
            isinstance(v, (list, tuple))
            and len(v) == 2
            and all(_is_num(c) and math.isfinite(c) for c in v)
        ):
            return (float(v[0]), float(v[1]))
        return None

    def _loc(self, v: Any, where: str) -> tuple[float, float] | None:
        if isinstance(v, str):
            if v in self.locations:
                return self.locations[v]
            self.merr(f"{where}: unknown location {v!r}")
            return None
        p = self._xy(v["xy"] if isinstance(v, dict) and "xy" in v else v)
        if p is None:
            self.merr(f"{where}: {_short(v)} is neither a location name nor [x, y]")
        return p

    def parse_mission(self) -> None:
        if not self.mission_ok:
            self.merr("the mission is not an object")
        locs = self.mission.get("locations", {})
        if isinstance(locs, dict):
            for name, v in locs.items():
                cap: Any = None
                if isinstance(v, dict):
                    cap = v.get("capacity")
                    p = self._xy(v.get("xy"))
                    if p is None:
                        self.merr(
                            f"location {name!r}: 'xy' is {_short(v.get('xy'))}, not [x, y] "
                            f"with finite numbers"
                        )
                        continue
                else:
                    p = self._xy(v)
                    if p is None:
                        self.merr(
                            f"location {name!r}: {_short(v)} is not [x, y] with finite "
                            f"numbers (nor {{xy, capacity}})"
                        )
                        continue
                self.locations[str(name)] = p
                if cap is not None:
                    n = _as_count(cap)
                    if n is None:
                        self.merr(
                            f"location {name!r}: capacity {_short(cap)} is not an integer >= 0"
                        )
                    else:
                        self.capacity[str(name)] = n
        else:
            self.merr("'locations' is not a mapping")

        for rid, spec in self._items("robots"):
            r = _Robot(rid)
            where = f"robot {rid!r}"
            t = spec.get("type")
            r.type = t if isinstance(t, str) else None
            if "start" in spec:
                r.start = self._loc(spec["start"], f"{where} start")
            else:
                self.merr(f"{where}: no 'start'")
            if spec.get("end") is not None:
                r.has_end = True
                r.end = self._loc(spec["end"], f"{where} end")
            for key, attr in (("speed_mps", "speed"), ("power_w", "power")):
                v = spec.get(key)
                if _is_num(v) and math.isfinite(v) and v >= 0:
                    setattr(r, attr, float(v))
                else:
                    self.merr(f"{where}: '{key}' is {_short(v)}, not a finite number >= 0")
            pl = spec.get("payload")
            if pl is not None:
                if _is_num(pl) and math.isfinite(pl) and pl >= 0:
                    r.payload = float(pl)
                else:
                    self.merr(f"{where}: 'payload' is {_short(pl)}, not a finite number >= 0")
            self.robots.setdefault(rid, r)

        for aid, spec in self._items("actions"):
            a = _Action(aid)
            where = f"action {aid!r}"
            if "at" in spec:
                a.at = self._loc(spec["at"], f"{where} at")
            else:
                self.merr(f"{where}: no 'at'")
            a.to = self._loc(spec["to"], f"{where} to") if spec.get("to") is not None else a.at
            by = spec.get("by")
            if isinstance(by, dict):
                a.by = by
            else:
                self.merr(f"{where}: 'by' is not a mapping")
            for key in ("claim", "release"):
                raw = spec.get(key)
                if raw is None:
                    continue
                if not isinstance(raw, dict):
                    self.merr(f"{where}: '{key}' is {_short(raw)}, not a mapping location -> units")
                    continue
                amounts: dict[str, int] = {}
                for loc, amt in raw.items():
                    n = _as_count(amt)
                    if n is None:
                        self.merr(f"{where} {key}: {loc!r}: {_short(amt)} is not an integer >= 0")
                    elif loc not in self.locations:
                        self.merr(f"{where} {key}: unknown location {loc!r}")
                    elif loc not in self.capacity:
                        self.merr(f"{where} {key}: location {loc!r} has no capacity")
                    elif n > 0:
                        amounts[str(loc)] = n
                setattr(a, key, amounts)
            ld = spec.get("load")
            if ld is not None:
                if _is_num(ld) and math.isfinite(ld):
                    a.load = float(ld)
                else:
                    self.merr(f"{where}: 'load' is {_short(ld)}, not a finite number")
            self.actions.setdefault(aid, a)

        tree = self.mission.get("tree")
        if tree is None:
            self.merr("no 'tree'")
        else:
            self.root = self._node(tree, "tree", 0)

        prec = self.mission.get("precedence") or []
        if not isinstance(prec, list):
            self.merr("'precedence' is not a list")
            prec = []
        for i, pair in enumerate(prec):
            where = f"precedence[{i}]"
            if not (
                isinstance(pair, (list, tuple))
                and len(pair) == 2
                and all(isinstance(x, str) for x in pair)
            ):
                self.merr(f"{where}: {_short(pair)} is not a pair of ids")
                continue
            a, b = pair
            sa, sb = self._expand(a, where), self._expand(b, where)
            if sa is None or sb is None:
                continue
            if a == b:
                self.merr(f"{where}: [{a}, {b}] is a self-loop")
                continue
            if sa & sb:
                self.merr(
                    f"{where}: [{a}, {b}]: both sides contain {', '.join(sorted(sa & sb))}"
                )
                continue
            self.prec.append((a, b, sa, sb))

    def _node(self, raw: Any, where: str, depth: int) -> _Node | None:
        if depth > 500:
            self.merr(f"{where}: tree too deep")
            return None
        if isinstance(raw, str):
            raw = {"action": raw}
        if not isinstance(raw, dict):
            self.merr(f"{where}: tree node {_short(raw)} is not an object")
            return None
        if "action" in raw and not raw.get("children"):
            aid = raw["action"]
            if not isinstance(aid, str):
                self.merr(f"{where}: leaf action {_short(aid)} is not a string")
                return None
            if aid not in self.actions:
                self.merr(f"{where}: leaf names unknown action {aid!r}")
            n = _Node(aid, None, aid)
            n.actions = frozenset([aid])
            return n
        label = raw.get("id")
        label = label if isinstance(label, str) else where
        q = raw.get("q")
        qn = q.upper() if isinstance(q, str) else None
        if qn not in _QS:
            self.merr(f"tree node {label!r}: q {q!r} is not one of AND, XOR, OR (read as AND)")
            qn = "AND"
        n = _Node(label, qn, None)
        kids = raw.get("children", [])
        if not isinstance(kids, list):
            self.merr(f"tree node {label!r}: 'children' is not a list")
            kids = []
        acts: set[str] = set()
        for j, k in enumerate(kids):
            c = self._node(k, f"{label}.children[{j}]", depth + 1)
            if c is not None:
                n.children.append(c)
                acts |= c.actions
        n.actions = frozenset(acts)
        if isinstance(raw.get("id"), str):
            if label in self.nodes:
                self.merr(f"tree: duplicate task id {label!r}")
            else:
                self.nodes[label] = n
        return n

    def _expand(self, ident: str, where: str) -> frozenset[str] | None:
        if ident in self.actions:
            return frozenset([ident])
        if ident in self.nodes:
            return self.nodes[ident].actions
        self.merr(f"{where}: {ident!r} is neither an action nor a task")
        return None

    # ---- plan numbers ----------------------------------------------------------------
    def num(self, container: dict, key: str, where: str) -> float | None:
        if key not in container:
            self.err(f"{where}: missing '{key}'")
            return None
        v = container[key]
        if not _is_num(v):
            self.err(f"{where}: '{key}' is {_short(v)}, not a number")
            return None
        if not math.isfinite(v):
            self.err(f"{where}: '{key}' is {_short(v)}, not finite")
            return None
        if v < 0 and not self.le(0.0, float(v)):
            self.err(f"{where}: '{key}' is {_fmt(v)}, negative")
        return float(v)

    def estimate(self, action: _Action, robot: _Robot) -> dict | None:
        if robot.id in action.by:
            est = action.by[robot.id]
        elif robot.type is not None and robot.type in action.by:
            est = action.by[robot.type]
        else:
            return None
        return est if isinstance(est, dict) else {}

    def travel(
        self, robot: _Robot, a: tuple[float, float], b: tuple[float, float]
    ) -> tuple[float, float | None]:
        """(distance, time); time None when the robot cannot make the move."""
        d = math.hypot(b[0] - a[0], b[1] - a[1])
        if d <= self.tol:
            return d, 0.0
        if robot.speed is None:
            return d, None
        if robot.speed <= 0:
            return d, None
        return d, d / robot.speed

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

        listed: list[str] = []
        raw_actions = plan.get("actions", [])
        if not isinstance(raw_actions, list):
            self.err("plan: 'actions' is not a list")
            raw_actions = []
        for i, a in enumerate(raw_actions):
            if isinstance(a, str):
                listed.append(a)
            else:
                self.err(f"plan: actions[{i}] is {_short(a)}, not an action id")
        counts: dict[str, int] = {}
        for a in listed:
            counts[a] = counts.get(a, 0) + 1
        for a, c in counts.items():
            if c > 1:
                self.err(f"plan: action {a!r} appears {c} times in 'actions'")

        schedules = plan.get("schedules", {})
        if not isinstance(schedules, dict):
            self.err("plan: 'schedules' is not a mapping of robot id -> list")
            schedules = {}

        occurrences: dict[str, list[str]] = {}
        times: dict[str, tuple[float, float]] = {}  # action -> (start, finish), first seen
        totals_ok = True
        expected_makespan = 0.0
        makespan_who = "no entries"
        entries_cost = 0.0
        return_cost = 0.0
        returns: list[str] = []

        robot_ids = list(schedules.keys()) + [r for r in self.robots if r not in schedules]
        for rid in robot_ids:
            lst = schedules.get(rid, [])
            robot = self.robots.get(rid)
            if robot is None:
                self.err(f"robot {rid!r}: not a robot of the mission")
            if not isinstance(lst, list):
                self.err(f"robot {rid!r}: schedule is not a list")
                totals_ok = False
                continue
            place = robot.start if robot is not None else None
            prev_finish = 0.0
            prev_start: float | None = None
            prev_label = "its start at time 0"
            done = 0.0
            for i, entry in enumerate(lst):
                where = f"robot {rid!r} entry {i}"
                if not isinstance(entry, dict):
                    self.err(f"{where}: not an object")
                    place = None
                    totals_ok = False
                    continue
                aid = entry.get("action")
                if not isinstance(aid, str):
                    self.err(f"{where}: 'action' is {_short(aid)}, not an action id")
                    place = None
                    totals_ok = False
                    continue
                where = f"robot {rid!r} entry {i} (action {aid!r})"
                occurrences.setdefault(aid, []).append(f"robot {rid!r} entry {i}")
                start = self.num(entry, "start_s", where)
                finish = self.num(entry, "finish_s", where)
                travel_s = self.num(entry, "travel_s", where)
                cost = self.num(entry, "cost_kj", where)
                if start is not None and finish is not None and aid not in times:
                    times[aid] = (start, finish)
                if cost is None:
                    totals_ok = False
                else:
                    entries_cost += cost
                if finish is None:
                    totals_ok = False
                else:
                    done = max(done, finish)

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

                # order and overlap
                overlap = False
                if start is not None:
                    if prev_start is not None and start < prev_start and not self.le(
                        prev_start, start
                    ):
                        self.err(
                            f"{where}: start_s {_fmt(start)} is before the previous entry's "
                            f"start_s {_fmt(prev_start)} (list not in start order)"
                        )
                    if i > 0 and not self.le(prev_finish, start):
                        overlap = True
                        self.err(
                            f"{where}: overlaps {prev_label}: starts at {_fmt(start)} before "
                            f"it finishes at {_fmt(prev_finish)}"
                        )

                # travel
                true_t: float | None = None
                if robot is not None and action is not None and place is not None and action.at is not None:
                    dist, true_t = self.travel(robot, place, action.at)
                    if true_t is None:
                        if robot.speed is not None:
                            self.err(
                                f"{where}: robot {rid!r} has speed 0 and may not move, but "
                                f"would have to travel {_fmt(dist)} m from {_fmt_xy(place)} "
                                f"to {_fmt_xy(action.at)}"
                            )
                    else:
                        if travel_s is not None and not self.close(travel_s, true_t):
                            self.err(
                                f"{where}: travel_s {_fmt(travel_s)} != {_fmt(true_t)} "
                                f"(distance {_fmt(dist)} m from {_fmt_xy(place)} to "
                                f"{_fmt_xy(action.at)} at {_fmt(robot.speed)} m/s)"
                            )
                        if start is not None and not overlap:
                            ready = prev_finish + true_t
                            if not self.le(ready, start):
                                self.err(
                                    f"{where}: travel does not fit before start_s: "
                                    f"{prev_label} ends at {_fmt(prev_finish)}, plus travel "
                                    f"{_fmt(true_t)} s = {_fmt(ready)} > start_s {_fmt(start)}"
                                )

                # duration and cost
                if est is not None and robot is not None:
                    dur = est.get("duration_s")
                    if not (_is_num(dur) and math.isfinite(dur) and dur >= 0):
                        self.merr(f"action {aid!r} for robot {rid!r}: duration_s is {dur!r}")
                    elif start is not None and finish is not None:
                        if not self.close(finish - start, float(dur)):
                            self.err(
                                f"{where}: lasts {_fmt(finish - start)} s (finish_s "
                                f"{_fmt(finish)} - start_s {_fmt(start)}), but its duration "
                                f"for robot {rid!r} is {_fmt(dur)} s"
                            )
                    acost = est.get("cost_kj")
                    if not (_is_num(acost) and math.isfinite(acost)):
                        self.merr(f"action {aid!r} for robot {rid!r}: cost_kj is {acost!r}")
                    elif cost is not None and robot.power is not None:
                        t_used = true_t if true_t is not None else travel_s
                        if t_used is not None:
                            want = float(acost) + t_used * robot.power / 1000.0
                            if not self.close(cost, want):
                                self.err(
                                    f"{where}: cost_kj {_fmt(cost)} != {_fmt(want)} (action "
                                    f"cost {_fmt(acost)} + travel {_fmt(t_used)} s x "
                                    f"{_fmt(robot.power)} W / 1000)"
                                )

                place = action.to if action is not None else None
                if finish is not None:
                    prev_finish = finish
                if start is not None:
                    prev_start = start
                prev_label = f"entry {i} (action {aid!r})"

            # return to end
            if robot is not None and robot.has_end:
                if robot.end is None or place is None or robot.power is None:
                    totals_ok = False
                else:
                    dist, ret_t = self.travel(robot, place, robot.end)
                    if ret_t is None:
                        totals_ok = False
                        if robot.speed is not None:
                            self.err(
                                f"robot {rid!r}: has speed 0 and may not move, but its end "
                                f"{_fmt_xy(robot.end)} is {_fmt(dist)} m from its last place "
                                f"{_fmt_xy(place)}"
                            )
                    else:
                        last = prev_finish if lst else 0.0
                        done = max(done, last + ret_t)
                        rc = ret_t * robot.power / 1000.0
                        return_cost += rc
                        if ret_t > 0:
                            returns.append(
                                f"robot {rid!r} returns to its end at {_fmt(last + ret_t)} "
                                f"(travel {_fmt(ret_t)} s, {_fmt(rc)} kJ)"
                            )
            if done > expected_makespan or makespan_who == "no entries":
                expected_makespan = max(expected_makespan, done)
                makespan_who = f"robot {rid!r}" + (
                    " including its travel to its end"
                    if robot is not None and robot.has_end
                    else ""
                )

        # totals
        if totals_ok and makespan is not None and not self.close(makespan, expected_makespan):
            self.err(
                f"plan: makespan_s {_fmt(makespan)} != true maximum finish "
                f"{_fmt(expected_makespan)} ({makespan_who})"
                + (f"; with end travel: {'; '.join(returns)}" if returns else "")
            )
        want_cost = entries_cost + return_cost
        if totals_ok and total_cost is not None and not self.close(total_cost, want_cost):
            self.err(
                f"plan: cost_kj {_fmt(total_cost)} != true sum {_fmt(want_cost)} (entries "
                f"{_fmt(entries_cost)} + end travel {_fmt(return_cost)})"
                + (f"; {'; '.join(returns)}" if returns else "")
            )

        # exactly once, and listed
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

        chosen = listed_set | set(occurrences)
        self.check_tree(chosen)
        self.check_precedence(chosen, times)
        occ_peaks, overflowed = self.check_capacity(chosen, times)
        load_peaks, overloaded = self.check_loads(schedules, robot_ids)
        if "resources" in plan:
            self.check_resources(plan["resources"], occ_peaks, overflowed, load_peaks,
                                 overloaded)
        return self.out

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

        def touched(n: _Node) -> bool:
            return not n.actions.isdisjoint(chosen)

        def complete(n: _Node) -> bool:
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

        def names(n: _Node) -> str:
            return ", ".join(repr(a) for a in sorted(n.actions & chosen))

        def require(n: _Node, path: list[str]) -> None:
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
            for a in _sorted(sa & chosen):
                for b in _sorted(sb & chosen):
                    if a not in times or b not in times:
                        continue
                    fa, sb_ = times[a][1], times[b][0]
                    if not self.le(fa, sb_):
                        self.err(
                            f"precedence [{pa}, {pb}]: action {a!r} finishes at {_fmt(fa)} "
                            f"after action {b!r} starts at {_fmt(sb_)}"
                        )

    # ---- location capacity -----------------------------------------------------------------
    def check_capacity(
        self, chosen: set[str], times: dict[str, tuple[float, float]]
    ) -> tuple[dict[str, int], set[str]]:
        """Sweep each capacity's occupancy timeline; returns (true peaks, overflowed locations)."""
        peaks: dict[str, int] = {}
        overflowed: set[str] = set()
        for loc, cap in self.capacity.items():
            # (time, order, delta, action): order 0 release, 1 claim, 2 own release of a
            # zero-length action that claims the same place
            events: list[tuple[float, int, int, str]] = []
            for aid in sorted(chosen):
                a = self.actions.get(aid)
                if a is None or aid not in times:
                    continue
                start, finish = times[aid]
                if loc in a.claim:
                    events.append((start, 1, a.claim[loc], aid))
                if loc in a.release:
                    own = loc in a.claim and self.close(start, finish)
                    events.append((finish, 2 if own else 0, -a.release[loc], aid))
            events.sort(key=lambda e: (e[0], e[1], e[3]))
            # group events at the same instant (within the tolerance), then order within
            ordered: list[tuple[float, int, int, str]] = []
            group: list[tuple[float, int, int, str]] = []
            for ev in events:
                if group and not self.close(group[0][0], ev[0]):
                    ordered += sorted(group, key=lambda e: (e[1], e[0], e[3]))
                    group = []
                group.append(ev)
            ordered += sorted(group, key=lambda e: (e[1], e[0], e[3]))

            occ = 0
            peak = 0
            first: str | None = None
            more = 0
            claims_so_far: list[str] = []
            releases_so_far: list[str] = []
            for t, _order, delta, aid in ordered:
                occ += delta
                if delta > 0:
                    claims_so_far.append(f"{aid!r} +{delta} at {_fmt(t)}")
                else:
                    releases_so_far.append(f"{aid!r} -{-delta} at {_fmt(t)}")
                peak = max(peak, occ)
                if delta > 0 and occ > cap:
                    if first is None:
                        first = (
                            f"location {loc!r}: occupancy {occ} exceeds its capacity {cap} "
                            f"at t={_fmt(t)}, when action {aid!r} claims {delta} at its "
                            f"start (claimed so far: {_few(claims_so_far)}; released so "
                            f"far: {_few(releases_so_far)})"
                        )
                    else:
                        more += 1
            peaks[loc] = peak
            if first is not None:
                overflowed.add(loc)
                self.err(
                    first
                    + (f"; {more} later claim(s) also overfill it" if more else "")
                    + f"; peak occupancy {peak}"
                )
        return peaks, overflowed

    # ---- robot load --------------------------------------------------------------------------
    def check_loads(
        self, schedules: dict, robot_ids: list[str]
    ) -> tuple[dict[str, float], set[str]]:
        """Running load along each robot's list; returns (true peaks, overloaded robots)."""
        peaks: dict[str, float] = {}
        overloaded: set[str] = set()
        for rid in robot_ids:
            lst = schedules.get(rid, [])
            if not isinstance(lst, list):
                continue
            robot = self.robots.get(rid)
            payload = robot.payload if robot is not None else None
            carried = 0.0
            peak = 0.0
            over = under = False
            for i, entry in enumerate(lst):
                if not isinstance(entry, dict):
                    continue
                aid = entry.get("action")
                a = self.actions.get(aid) if isinstance(aid, str) else None
                if a is None or a.load == 0:
                    continue
                carried += a.load
                peak = max(peak, carried)
                where = f"robot {rid!r} entry {i} (action {aid!r})"
                if payload is not None and not over and not self.le(carried, payload):
                    over = True
                    overloaded.add(rid)
                    self.err(
                        f"{where}: load {_fmt(a.load)} brings the robot's running load to "
                        f"{_fmt(carried)}, above its payload {_fmt(payload)}"
                    )
                if not under and not self.le(0.0, carried):
                    under = True
                    self.err(
                        f"{where}: load {_fmt(a.load)} brings the robot's running load to "
                        f"{_fmt(carried)}, below 0 (drops more than it carries)"
                    )
            peaks[rid] = peak
        return peaks, overloaded

    # ---- the plan's resources report -------------------------------------------------------
    def check_resources(
        self,
        res: Any,
        occ_peaks: dict[str, int],
        overflowed: set[str],
        load_peaks: dict[str, float],
        overloaded: set[str],
    ) -> None:
        if not isinstance(res, dict):
            self.err(f"plan: 'resources' is {_short(res)}, not an object")
            return

        def table(key: str) -> dict | None:
            v = res.get(key)
            if v is None:
                return None
            if not isinstance(v, dict):
                self.err(f"plan: resources.{key} is {_short(v)}, not a mapping")
                return None
            return v

        def number(key: str, name: str, v: Any) -> float | None:
            if not (_is_num(v) and math.isfinite(v)):
                self.err(f"plan: resources.{key}[{name!r}] is {_short(v)}, not a finite number")
                return None
            return float(v)

        # locations
        peak_occ = table("peak_occupancy")
        caps = table("capacity")
        said_cap: dict[str, float] = {}
        if caps is not None:
            for loc, v in caps.items():
                n = number("capacity", loc, v)
                if n is None:
                    continue
                said_cap[loc] = n
                if loc not in self.locations:
                    self.err(f"plan: resources.capacity names unknown location {loc!r}")
                elif loc not in self.capacity:
                    self.err(
                        f"plan: resources.capacity[{loc!r}] is {_fmt(n)}, but the mission "
                        f"gives location {loc!r} no capacity"
                    )
                elif not self.close(n, self.capacity[loc]):
                    self.err(
                        f"plan: resources.capacity[{loc!r}] is {_fmt(n)}, but the mission's "
                        f"capacity of {loc!r} is {self.capacity[loc]}"
                    )
        if peak_occ is not None:
            for loc in self.capacity:
                if loc not in peak_occ:
                    self.err(
                        f"plan: resources.peak_occupancy has no entry for location {loc!r} "
                        f"(capacity {self.capacity[loc]}, true peak {occ_peaks.get(loc, 0)})"
                    )
            for loc, v in peak_occ.items():
                n = number("peak_occupancy", loc, v)
                if n is None:
                    continue
                if loc not in self.locations:
                    self.err(f"plan: resources.peak_occupancy names unknown location {loc!r}")
                    continue
                true = occ_peaks.get(loc, 0)
                if not self.close(n, true):
                    self.err(
                        f"plan: resources.peak_occupancy[{loc!r}] is {_fmt(n)}, but the true "
                        f"peak occupancy of {loc!r} is {true}"
                    )
                limit = said_cap.get(loc, self.capacity.get(loc))
                if limit is not None and loc not in overflowed and not self.le(n, limit):
                    self.err(
                        f"plan: resources.peak_occupancy[{loc!r}] {_fmt(n)} exceeds the "
                        f"capacity {_fmt(limit)}"
                    )

        # robots
        peak_load = table("peak_load")
        pays = table("payload")
        said_pay: dict[str, float] = {}
        if pays is not None:
            for rid, v in pays.items():
                n = number("payload", rid, v)
                if n is None:
                    continue
                said_pay[rid] = n
                robot = self.robots.get(rid)
                if robot is None:
                    self.err(f"plan: resources.payload names unknown robot {rid!r}")
                elif robot.payload is None:
                    self.err(
                        f"plan: resources.payload[{rid!r}] is {_fmt(n)}, but the mission "
                        f"gives robot {rid!r} no payload"
                    )
                elif not self.close(n, robot.payload):
                    self.err(
                        f"plan: resources.payload[{rid!r}] is {_fmt(n)}, but the mission's "
                        f"payload of robot {rid!r} is {_fmt(robot.payload)}"
                    )
        if peak_load is not None:
            for rid, robot in self.robots.items():
                if robot.payload is not None and rid not in peak_load:
                    self.err(
                        f"plan: resources.peak_load has no entry for robot {rid!r} (payload "
                        f"{_fmt(robot.payload)}, true peak load {_fmt(load_peaks.get(rid, 0.0))})"
                    )
            for rid, v in peak_load.items():
                n = number("peak_load", rid, v)
                if n is None:
                    continue
                robot = self.robots.get(rid)
                if robot is None:
                    self.err(f"plan: resources.peak_load names unknown robot {rid!r}")
                    continue
                true_l = load_peaks.get(rid, 0.0)
                if not self.close(n, true_l):
                    self.err(
                        f"plan: resources.peak_load[{rid!r}] is {_fmt(n)}, but the true "
                        f"peak load of robot {rid!r} is {_fmt(true_l)}"
                    )
                limit_l = said_pay.get(rid, robot.payload)
                if limit_l is not None and rid not in overloaded and not self.le(n, limit_l):
                    self.err(
                        f"plan: resources.peak_load[{rid!r}] {_fmt(n)} exceeds the payload "
                        f"{_fmt(limit_l)}"
                    )


def _few(items: list[str], limit: int = 8) -> str:
    if not items:
        return "none"
    if len(items) <= limit:
        return ", ".join(items)
    return f"... {len(items) - limit} more, " + ", ".join(items[-limit:])


def _sorted(s: Iterable[str]) -> list[str]:
    return sorted(s)
