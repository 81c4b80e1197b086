"""Cordeau's multi-depot VRP instances (and the authors' precedence file) as mrplan missions.

* each customer becomes an action at its coordinates (location ``c<i>``, action ``c<i>``,
  ``i`` the instance's 1-based customer label), lasting its service duration;
* each depot ``k`` (1-based, in file order) is a location ``depot-<k>``, and its ``m``
  vehicles are robots ``d<k>-v<v>`` of type ``vehicle`` starting there; with
  ``closed=True`` each must end there too (``end``), otherwise routes are open;
* speed 1 m/s, so travel time equals euclidean distance; power 1000 W, so the travel
  cost in kJ equals the distance travelled, and a plan's ``cost_kj`` is the total route
  length (actions cost nothing);
* a customer restricted to some depots (its allowed visit combinations) can be done only
  by those depots' vehicles;
* the precedence file's ``pred succ`` pairs become precedence constraints (pred finishes
  before succ starts, possibly on different vehicles).

* a depot's route-duration limit D > 0 becomes each of its vehicles' working-time limit
  ``max_busy_s`` (in every variant: it is the instance's): the vehicle must be back at its
  depot (closed routes) or done with its last customer (open routes) within D of its start,
  service times included, as in Cordeau's problem.

The missions run **uncapacitated** unless asked (``:cap``, Cordeau's problem); the demands
and capacities are kept as free data (``meta.demand`` on the actions, ``meta.capacity`` on
the robots) and the mission's ``notes`` says so. The criteria are total travel only
(``cost: 1, makespan: 0``), the usual MDVRP objective.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .parsing import count, instance_path, numbers, plain

DATA = Path(__file__).resolve().parent / "data" / "cmdvrp"
PRECEDENCE_DIR = DATA / "precedence"

#: Best known total route length (capacitated, closed routes, route durations within D,
#: euclidean, not rounded). p01's is given with the data (see data/README.md); the others
#: are the values commonly reported in the MDVRP literature (Vidal et al., Operations
#: Research 2012, their table of best known solutions).
BEST_KNOWN: dict[str, float | None] = {
    "p01": 576.87, "p02": 473.53, "p03": 641.19, "p04": 1001.04, "p05": 750.03,
    "p06": 876.50, "p07": 885.80, "p08": 4437.68, "p09": 3900.22, "p10": 3663.02,
    "p11": 3554.18, "p12": 1318.95, "p13": 1318.95, "p14": 1360.12, "p15": 2505.42,
    "p16": 2572.23, "p17": 2709.09, "p18": 3702.85, "p19": 3827.06, "p20": 4058.07,
    "p21": 5474.84, "p22": 5702.16, "p23": 6078.75,
}

CAPACITATED_NOTE = (
    "Cordeau's vehicle capacity is enforced: each vehicle's payload is Q and each "
    "customer's load its demand, so a route serves at most Q. A route-duration limit D > 0 "
    "is each vehicle's max_busy_s. Speed 1 and power 1000 W make cost_kj equal the "
    "distance travelled."
)

UNCAPACITATED_NOTE = (
    "This C-MDVRP instance runs uncapacitated (demands and capacities are kept as free "
    "data, `meta.demand` and `meta.capacity`, but not enforced; `:cap` enforces them), so "
    "its totals are not comparable to the capacitated best known values. A route-duration "
    "limit D > 0 is each vehicle's max_busy_s. Speed 1 and power 1000 W make cost_kj equal "
    "the distance travelled."
)


@dataclass
class Customer:
    id: int
    x: float
    y: float
    service: float
    demand: float
    #: 0-based indices of the depots allowed to serve it (all of them if the file allows all)
    depots: list[int] = field(default_factory=list)


@dataclass
class MDVRPInstance:
    name: str
    vehicles_per_depot: int
    customers: list[Customer]
    depots: list[tuple[float, float]]
    #: per depot: (max route duration, 0 = none; vehicle capacity)
    limits: list[tuple[float, float]]


def parse_cordeau(text: str, name: str = "cmdvrp") -> MDVRPInstance:
    """Parse a Cordeau MDVRP file (type 2)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise ValueError(f"{name}: empty file")
    head = numbers(lines[0], f"{name} line 1")
    if len(head) < 4:
        raise ValueError(f"{name} line 1: expected `type m n t`")
    typ, m, n, t = (count(v, f"{name} line 1") for v in head[:4])
    if typ != 2:
        raise ValueError(f"{name}: problem type {typ}, only type 2 (MDVRP) is supported")
    if t < 1 or m < 1:
        raise ValueError(f"{name}: needs at least one depot and one vehicle per depot")
    need = 1 + t + n + t
    if len(lines) < need:
        raise ValueError(f"{name}: expected {need} lines for {n} customers and {t} depots, "
                         f"found {len(lines)}")
    limits = []
    for k in range(t):
        v = numbers(lines[1 + k], f"{name} line {2 + k}")
        if len(v) < 2:
            raise ValueError(f"{name} line {2 + k}: expected `D Q`")
        if not all(math.isfinite(x) and x >= 0 for x in v[:2]):
            raise ValueError(f"{name} line {2 + k}: D and Q must be finite and not negative")
        limits.append((v[0], v[1]))
    customers = []
    seen: set[int] = set()
    full_mask = (1 << t) - 1
    for i in range(n):
        where = f"{name} customer line {i + 1}"
        v = numbers(lines[1 + t + i], where)
        if len(v) < 7:
            raise ValueError(f"{where}: expected `i x y d q f a list`")
        cid = count(v[0], where)
        if cid in seen:
            raise ValueError(f"{where}: duplicate customer id {cid}")
        seen.add(cid)
        freq, n_comb = count(v[5], where), count(v[6], where)
        if freq not in (0, 1):
            raise ValueError(f"{where}: visit frequency {freq}; only single visits are supported")
        combos = [count(c, where) for c in v[7:7 + n_comb]]
        if len(combos) < n_comb:
            raise ValueError(f"{where}: {n_comb} visit combinations announced, {len(combos)} given")
        mask = 0
        for c in combos:
            mask |= c
        mask &= full_mask
        if n_comb == 0 or mask == 0:
            mask = full_mask
        allowed = [k for k in range(t) if mask >> k & 1]
        if v[3] < 0:
            raise ValueError(f"{where}: negative service duration")
        customers.append(Customer(cid, v[1], v[2], v[3], v[4], allowed))
    depots: list[tuple[float, float]] = []
    for k in range(t):
        where = f"{name} depot line {k + 1}"
        v = numbers(lines[1 + t + n + k], where)
        if len(v) < 3:
            raise ValueError(f"{where}: expected `i x y ...`")
        depots.append((v[1], v[2]))
    return MDVRPInstance(name, m, customers, depots, limits)


def parse_precedence(text: str, name: str = "precedence") -> list[tuple[int, int]]:
    """``pred succ [offset_start offset_end]`` lines; blank lines are skipped.

    mrplan's precedence has no time lags: a line with a non-zero offset is refused.
    """
    pairs = []
    for i, ln in enumerate(text.splitlines()):
        if not ln.strip():
            continue
        where = f"{name} line {i + 1}"
        v = numbers(ln, where)
        if len(v) not in (2, 4):
            raise ValueError(f"{where}: expected `pred succ [offset_start offset_end]`")
        if len(v) == 4 and (v[2] != 0 or v[3] != 0):
            raise ValueError(f"{where}: time offsets are not supported (only 0 0)")
        pairs.append((count(v[0], where), count(v[1], where)))
    return pairs


def _vehicles(inst: MDVRPInstance, closed: bool, capacitated: bool,
              locations: dict[str, list[float | int]]
              ) -> tuple[list[dict[str, Any]], list[list[str]]]:
    """Every depot's vehicles (robots) and their ids by depot; each depot's place added to
    ``locations``."""
    robots: list[dict[str, Any]] = []
    by_depot: list[list[str]] = []
    for k, (x, y) in enumerate(inst.depots):
        loc = f"depot-{k + 1}"
        locations[loc] = [plain(x), plain(y)]
        ids = []
        d_max, cap = inst.limits[k]
        for v in range(inst.vehicles_per_depot):
            rid = f"d{k + 1}-v{v + 1}"
            ids.append(rid)
            meta: dict[str, Any] = {"capacity": plain(cap)}
            r: dict[str, Any] = {"id": rid, "type": "vehicle", "start": loc,
                                 "speed_mps": 1, "power_w": 1000, "meta": meta}
            if d_max > 0:
                r["max_busy_s"] = plain(d_max)
            if capacitated:
                r["payload"] = plain(cap)
            if closed:
                r["end"] = loc
            robots.append(r)
        by_depot.append(ids)
    return robots, by_depot


def mdvrp_mission(
    inst: MDVRPInstance,
    precedence: list[tuple[int, int]] | None = None,
    closed: bool = True,
    best: float | None = None,
    capacitated: bool = False,
) -> dict[str, Any]:
    """The mission of an instance. With ``capacitated`` each vehicle's `payload` is the
    depot's capacity Q and each customer's `load` its demand, so a route carries at most Q
    (Cordeau's problem, as the authors' implementation solves it)."""
    locations: dict[str, list[float | int]] = {}
    robots, by_depot = _vehicles(inst, closed, capacitated, locations)
    actions = []
    all_depots = list(range(len(inst.depots)))
    for c in inst.customers:
        loc = f"c{c.id}"
        locations[loc] = [plain(c.x), plain(c.y)]
        est = {"duration_s": plain(c.service), "cost_kj": 0}
        if c.depots == all_depots:
            by = {"vehicle": est}
        else:
            by = {rid: dict(est) for k in c.depots for rid in by_depot[k]}
        act: dict[str, Any] = {"id": loc, "at": loc, "by": by,
                               "meta": {"demand": plain(c.demand)}}
        if capacitated:
            act["load"] = plain(c.demand)
        actions.append(act)
    known = {c.id for c in inst.customers}
    prec = []
    for a, b in precedence or []:
        for x in (a, b):
            if x not in known:
                raise ValueError(f"{inst.name}: precedence names customer {x}, not in the instance")
        prec.append([f"c{a}", f"c{b}"])
    suffix = (("-prec" if precedence else "") + ("-closed" if closed else "-open")
              + ("-cap" if capacitated else ""))
    head = (CAPACITATED_NOTE if capacitated else UNCAPACITATED_NOTE)
    notes = head + (
        f" {len(inst.customers)} customers, {len(inst.depots)} depots, "
        f"{inst.vehicles_per_depot} vehicles per depot, "
        + ("closed routes (each vehicle ends at its depot)" if closed else "open routes")
        + (f", {len(prec)} precedence constraints" if prec else "")
        + "."
    )
    mission: dict[str, Any] = {
        "name": f"cmdvrp-{inst.name}{suffix}",
        "robots": robots,
        "locations": locations,
        "tree": {"id": inst.name, "q": "AND", "children": [{"action": a["id"]} for a in actions]},
        "actions": actions,
        "criteria": {"makespan": 0, "cost": 1},
        "precedence": prec,
        "notes": notes,
    }
    if best is not None:
        mission["best_known"] = {"cost_kj": best, "capacitated": True, "closed_routes": True}
    return mission


def best_known(name: str | Path) -> float | None:
    """Best known total distance of the capacitated, closed-route instance; None if unknown."""
    return BEST_KNOWN.get(Path(str(name)).name.lower())


def load_cmdvrp(
    path: str | Path, precedence_path: str | Path | None = None, closed: bool = True,
    capacitated: bool = False,
) -> dict[str, Any]:
    """The mission of a Cordeau MDVRP file (or a shipped name, ``p01``); uncapacitated
    unless ``capacitated``."""
    p = instance_path(path, DATA)
    inst = parse_cordeau(p.read_text(), p.name)
    prec = None
    if precedence_path is not None:
        q = Path(precedence_path)
        if not q.is_file():
            q = instance_path(q.name if q.suffix else f"{q.name}.txt", PRECEDENCE_DIR)
        prec = parse_precedence(q.read_text(), q.name)
    return mdvrp_mission(inst, prec, closed, best_known(p.name), capacitated)


def shipped_precedence(name: str) -> Path | None:
    """The shipped precedence file of an instance (only p01 has one)."""
    q = PRECEDENCE_DIR / f"{name.lower()}.txt"
    return q if q.is_file() else None


def resolve_name(name: str) -> tuple[dict[str, Any], str]:
    """``cmdvrp:p01``, ``cmdvrp:p01+prec``, ``cmdvrp:p01:closed``, ``cmdvrp:p01+prec:closed``,
    and ``:cap`` for Cordeau's vehicle capacities (``cmdvrp:p01:closed:cap``).

    Without ``:closed`` the routes are open (``:open`` says so explicitly); ``+prec`` adds
    the instance's shipped precedence file (only p01 has one). The instance may also be a
    file path (``cmdvrp:/path/to/p01:closed``).
    """
    from mission.errors import Issue, MissionError

    _, _, rest = name.partition(":")
    closed = False
    capacitated = False
    changed = True
    while changed:
        changed = False
        for tail in (":closed", ":open", ":cap"):
            if rest.endswith(tail):
                rest = rest[: -len(tail)]
                changed = True
                if tail == ":cap":
                    capacitated = True
                else:
                    closed = tail == ":closed"
    prec = rest.endswith("+prec")
    if prec:
        rest = rest[: -len("+prec")]
    if not rest:
        raise MissionError([Issue(name, "expected cmdvrp:NAME[+prec][:closed|:open]")])
    try:
        prec_path = None
        if prec:
            prec_path = shipped_precedence(Path(rest).name)
            if prec_path is None:
                raise ValueError(f"{rest!r} has no precedence file (only p01 has one)")
        mission = load_cmdvrp(rest, prec_path, closed=closed, capacitated=capacitated)
    except (ValueError, OSError) as exc:
        raise MissionError([Issue(name, str(exc))]) from None
    return mission, name
