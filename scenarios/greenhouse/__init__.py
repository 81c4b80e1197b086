"""The paper's greenhouse use case as mission dicts, and a generator of greenhouses of any size.

The mission format is mrplan's mission file (``docs/mission-format.md``: robots, locations,
tree, actions, criteria, precedence), given here as plain Python dicts so that the same builder serves
the shipped scenario (``build_greenhouse``) and the synthetic ones (``generate_greenhouse``).
Every modelling choice is written down in ``README.md`` next to this file.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from mission.plots.common import Style

from ..parsing import whole

__all__ = [
    "ROBOT_TYPES",
    "ROBOT_ID_PREFIX",
    "START_LOCATION",
    "WORKSPACE",
    "HANDLING_S",
    "PREP_S",
    "READY_S",
    "DEFAULT_WEIGHT",
    "Plant",
    "robot_id",
    "load_greenhouse_data",
    "greenhouse_plants",
    "build_greenhouse",
    "build_mission",
    "generate_greenhouse",
    "back_of_envelope",
    "PLOT_STYLE",
]

log = logging.getLogger(__name__)

#: The robot types of the greenhouse, spelled as in ``greenhouse.json``; robots are listed in
#: this order in a mission.
ROBOT_TYPES: tuple[str, ...] = ("ugv", "mobile_manipulator", "stationary_manipulator")
#: Short prefixes for robot ids (``ugv-1``, ``mm-1``, ``arm-1``): short because they are typed in
#: ``--faults kill:mm-1@5`` and shown in every schedule.
ROBOT_ID_PREFIX: dict[str, str] = {
    "ugv": "ugv",
    "mobile_manipulator": "mm",
    "stationary_manipulator": "arm",
}
#: The named start location of each type; robots of one type share it.
START_LOCATION: dict[str, str] = {
    "ugv": "ugv_start",
    "mobile_manipulator": "mm_start",
    "stationary_manipulator": "arm_start",
}
#: The greenhouse's pictures: action kinds by id (label, pattern, colour) in legend order, and
#: plants at the workspace. Every mission built here carries it under ``meta.plot``.
PLOT_STYLE = Style(
    kinds=(
        ("UGV carry out (o_)", r"^o_[A-Z]+\(", "#1f77b4"),
        ("UGV carry back (i_)", r"^i_[A-Z]+\(", "#7fb8e6"),
        ("arm prep", r"^[A-Z]+_prep\(", "#fdb863"),
        ("arm operate", r"^[A-Z]+\(", "#e66101"),
        ("arm ready", r"^[A-Z]+_ready\(", "#8c2d04"),
        ("mobile left (l_)", r"^l_[A-Z]+\(", "#1a9641"),
        ("mobile right (r_)", r"^r_[A-Z]+\(", "#a6d96a"),
    ),
    item="plants",
)
#: Location name of the workspace (the stationary arm and its four holders).
WORKSPACE = "ws"

#: UGV load + unload handling per carry (``o_G`` / ``i_G``), added to the carrying drive.
HANDLING_S = 10.0
#: Stationary arm's handling time to take a plant into a batch (``G_prep``).
PREP_S = 10.0
#: Stationary arm's handling time to release a plant from a batch (``G_ready``).
READY_S = 10.0
#: Makespan weight when the setup gives none (setups 1 and 2 have a single way to do the job).
DEFAULT_WEIGHT = 0.5

_DATA_FILE = "greenhouse.json"
_DURATION_DIGITS = 3  # milliseconds: readable JSON, far below any meaningful time
_COST_DIGITS = 6  # millijoules

# Geometry of the real greenhouse, read off greenhouse.json (tests check that these offsets
# reproduce every plant there); the generator lays out its tables with them.
_TABLE_PITCH_X = 2.5
_TABLE_PITCH_Y = 3.5
_TABLE_WIDTH = 1.0
_TABLE_LENGTH = 2.0
_SLOT_X0, _SLOT_DX = 0.25, 0.5  # slot x = table x + 0.25 + 0.5 * col
_SLOT_Y0, _SLOT_DY = 0.5, 1.0  # slot y = table y + 0.5 + 1.0 * row
_LEFT_DX, _RIGHT_DX = -0.4, 1.4  # access points beside the table, at the slot's y
_SLOTS_PER_TABLE = 4  # 2 rows x 2 cols
_FILL = 20 / 32  # fraction of slots holding a plant in the real greenhouse
_MAX_OPS = 5  # unit-operation counts per side are 1..5


@dataclass(frozen=True)
class Plant:
    """One plant: where it sits, where it is tended from, its batch group and its work."""

    id: str  # "table.row.col"
    xy: tuple[float, float]
    left_xy: tuple[float, float]
    right_xy: tuple[float, float]
    group: str
    left_ops: int
    right_ops: int


def robot_id(robot_type: str, k: int) -> str:
    """Id of the k-th robot (k from 1) of a type, e.g. ``robot_id("mobile_manipulator", 2)`` ->
    ``"mm-2"``."""
    if robot_type not in ROBOT_ID_PREFIX:
        raise ValueError(f"unknown robot type {robot_type!r}; known: {', '.join(ROBOT_TYPES)}")
    if k < 1:
        raise ValueError(f"robot numbers start at 1, got {k}")
    return f"{ROBOT_ID_PREFIX[robot_type]}-{k}"


def load_greenhouse_data() -> dict[str, Any]:
    """The greenhouse description shipped next to this module (never ``../shared``), so that an
    installed mrplan runs without the source tree."""
    text = resources.files(__name__).joinpath(_DATA_FILE).read_text(encoding="utf-8")
    return json.loads(text)


def greenhouse_plants(data: Mapping[str, Any] | None = None) -> list[Plant]:
    """The plants of greenhouse.json, in file order, as :class:`Plant` records."""
    data = load_greenhouse_data() if data is None else data
    return [
        Plant(
            id=str(p["id"]),
            xy=_point(p["xy"]),
            left_xy=_point(p["left_access_xy"]),
            right_xy=_point(p["right_access_xy"]),
            group=str(p["group"]),
            left_ops=int(p["left_ops"]),
            right_ops=int(p["right_ops"]),
        )
        for p in data["plants"]
    ]


def build_greenhouse(
    setup: int, data: dict[str, Any] | None = None, holders: bool = True
) -> dict[str, Any]:
    """The mission dict of the paper's setup 1..5 (robots and criteria from the json's
    ``setups``); the mission id ``greenhouse-N`` is made by the caller from ``name`` and
    ``setup``. With ``holders`` (the default) the workspace holds at most its four plants
    at once (``workspace.holders`` in the json); ``holders=False`` gives the model without
    that limit, as the paper's figures were made."""
    data = load_greenhouse_data() if data is None else data
    setups = {int(s["id"]): s for s in data["setups"]}
    if isinstance(setup, bool) or not isinstance(setup, int) or setup not in setups:
        known = ", ".join(str(k) for k in sorted(setups))
        raise ValueError(f"unknown greenhouse setup {setup!r}; known setups: {known}")
    spec = setups[setup]
    weight = spec.get("makespan_weight")
    if weight is None:
        weight, cost_weight = DEFAULT_WEIGHT, 1.0 - DEFAULT_WEIGHT
    else:
        weight = float(weight)
        cost_weight = float(spec.get("cost_weight", 1.0 - weight))
    mission = build_mission(
        name=str(data.get("name", "greenhouse")),
        plants=greenhouse_plants(data),
        robots={t: int(n) for t, n in spec["robots"].items()},
        data=data,
        criteria={"makespan": weight, "cost": cost_weight},
        workspace_xy=_point(data["workspace"]["xy"]),
        start_xy={t: _point(xy) for t, xy in data["start_xy"].items()},
        holders=int(data["workspace"].get("holders", 4)) if holders else None,
    )
    mission["setup"] = setup
    log.debug("greenhouse setup %d: %d actions, %d precedence pairs",
              setup, len(mission["actions"]), len(mission["precedence"]))
    return mission


def _check_generated(plants: int, groups: int, holders: int, makespan_weight: float) -> None:
    """``generate_greenhouse``'s arguments, each problem a ValueError."""
    whole("plants", plants, 1)
    whole("groups", groups, 1)
    if groups > plants:
        raise ValueError(f"groups ({groups}) must not exceed plants ({plants}): no empty groups")
    if math.ceil(plants / groups) > holders:
        raise ValueError(
            f"{plants} plants in {groups} groups puts more than {holders} plants (the "
            f"workspace's holders) in a group; use at least {math.ceil(plants / holders)} groups"
        )
    if not 0.0 <= float(makespan_weight) <= 1.0:
        raise ValueError(f"makespan_weight must lie in [0, 1], got {makespan_weight}")


def generate_greenhouse(
    plants: int,
    groups: int,
    robots: dict[str, int],
    seed: int,
    makespan_weight: float = 0.5,
    data: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A synthetic greenhouse shaped like the paper's (for scaling benchmarks): tables of
    2x2 slots on a grid, ``plants`` plants at random slots, random unit-operation counts 1..5
    per side, ``groups`` batch groups of at most the workspace's holders (4), the same robot
    types, speeds, powers and per-plant template. Deterministic for a given seed."""
    data = load_greenhouse_data() if data is None else data
    _check_generated(plants, groups, int(data["workspace"].get("holders", 4)), makespan_weight)
    rng = np.random.default_rng(seed)
    n_tables = max(1, math.ceil(plants / (_SLOTS_PER_TABLE * _FILL)))
    cols = math.ceil(math.sqrt(2 * n_tables))  # 8 tables -> 4 x 2, like the real one
    rows = math.ceil(n_tables / cols)
    slots = np.sort(rng.choice(n_tables * _SLOTS_PER_TABLE, size=plants, replace=False))
    ops = rng.integers(1, _MAX_OPS + 1, size=(plants, 2))
    group_of = np.empty(plants, dtype=np.int64)
    group_of[rng.permutation(plants)] = np.arange(plants) % groups  # sizes differ by <= 1
    names = [_group_name(g) for g in range(groups)]

    records: list[Plant] = []
    for i, slot in enumerate(slots.tolist()):
        table, within = divmod(slot, _SLOTS_PER_TABLE)
        row, col = divmod(within, 2)
        tx = (table % cols) * _TABLE_PITCH_X
        ty = (table // cols) * _TABLE_PITCH_Y
        y = ty + _SLOT_Y0 + _SLOT_DY * row
        records.append(Plant(
            id=f"{table}.{row}.{col}",
            xy=(tx + _SLOT_X0 + _SLOT_DX * col, y),
            left_xy=(tx + _LEFT_DX, y),
            right_xy=(tx + _RIGHT_DX, y),
            group=names[int(group_of[i])],
            left_ops=int(ops[i, 0]),
            right_ops=int(ops[i, 1]),
        ))

    # Workspace and starts placed as in the real greenhouse relative to its grid: the
    # workspace 2 m left of the first column, half-way up; UGVs start bottom-left, mobile
    # manipulators top-left, the arm at the workspace.
    height = (rows - 1) * _TABLE_PITCH_Y + _TABLE_LENGTH
    ws = (-2.0, height / 2)
    starts = {
        "ugv": (-1.0, _SLOT_Y0),
        "mobile_manipulator": (-1.0, (rows - 1) * _TABLE_PITCH_Y + _SLOT_Y0 + _SLOT_DY),
        "stationary_manipulator": ws,
    }
    w = float(makespan_weight)
    mission = build_mission(
        name=f"greenhouse-gen-{plants}p-s{seed}",
        plants=records,
        robots=robots,
        data=data,
        criteria={"makespan": w, "cost": 1.0 - w},
        workspace_xy=ws,
        start_xy=starts,
    )
    mission["meta"]["generator"] = {
        "plants": plants, "groups": groups, "seed": seed,
        "tables": n_tables, "grid": [cols, rows],
    }
    log.debug("generated %s: %d tables on a %dx%d grid", mission["name"], n_tables, cols, rows)
    return mission


def build_mission(
    name: str,
    plants: Sequence[Plant],
    robots: Mapping[str, int],
    data: Mapping[str, Any],
    criteria: Mapping[str, float],
    workspace_xy: tuple[float, float],
    start_xy: Mapping[str, tuple[float, float]],
    holders: int | None = None,
) -> dict[str, Any]:
    """The mission dict for any set of plants: one XOR subtree per plant under an AND root,
    the template's actions, in-plant chains and in-group batch synchronisation. With
    ``holders``, the workspace has that capacity: a delivery claims a holder when it starts
    and the return gives it back when it finishes."""
    _check_team(robots, plants)
    locations: dict[str, Any] = {
        WORKSPACE: list(workspace_xy) if holders is None
        else {"xy": list(workspace_xy), "capacity": int(holders)}
    }
    for t in ROBOT_TYPES:
        locations[START_LOCATION[t]] = list(start_xy[t])
    actions: list[dict[str, Any]] = []
    children: list[dict[str, Any]] = []
    precedence: list[list[str]] = []
    members: dict[str, list[str]] = {}
    make = _PlantActions(data, workspace_xy, holders)
    for p in plants:
        x = p.id
        locations[f"slot_{x}"] = list(p.xy)
        locations[f"left_{x}"] = list(p.left_xy)
        locations[f"right_{x}"] = list(p.right_xy)
        plant_actions, subtree, chain = make(p)
        actions += plant_actions
        children.append(subtree)
        precedence += chain
        members.setdefault(p.group, []).append(x)
    for g, xs in members.items():
        precedence += _batch_pairs(g, xs)
    return {
        "name": name,
        "robots": _team(robots, data["robot_types"]),
        "locations": locations,
        "tree": {"id": "mission", "q": "AND", "children": children},
        "actions": actions,
        "criteria": {"makespan": float(criteria["makespan"]), "cost": float(criteria["cost"])},
        "precedence": precedence,
        "meta": {"plot": PLOT_STYLE.to_meta()},
    }


def _check_team(robots: Mapping[str, int], plants: Sequence[Plant]) -> None:
    unknown = sorted(set(robots) - set(ROBOT_TYPES))
    if unknown:
        raise ValueError(f"unknown robot type(s) {', '.join(unknown)}; known: "
                         f"{', '.join(ROBOT_TYPES)}")
    bad = [f"{t}={n}" for t, n in robots.items() if isinstance(n, bool) or int(n) != n or n < 0]
    if bad:
        raise ValueError(f"robot counts must be whole numbers >= 0: {', '.join(bad)}")
    if sum(int(n) for n in robots.values()) == 0:
        raise ValueError("a greenhouse needs at least one robot")
    ids = [p.id for p in plants]
    if len(set(ids)) != len(ids):
        raise ValueError("two plants share a slot id")


def _team(robots: Mapping[str, int], types: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The robots, type by type in ROBOT_TYPES order (``ugv-1``, ``ugv-2``, ``mm-1``...)."""
    return [
        {
            "id": robot_id(t, k),
            "type": t,
            "start": START_LOCATION[t],
            "speed_mps": float(types[t]["speed_mps"]),
            "power_w": float(types[t]["power_w"]),
        }
        for t in ROBOT_TYPES
        for k in range(1, int(robots.get(t, 0)) + 1)
    ]


class _PlantActions:
    """One plant's seven actions, its XOR subtree (stationary or mobile tending) and the
    stationary branch's chain."""

    def __init__(self, data: Mapping[str, Any], workspace_xy: tuple[float, float],
                 holders: int | None) -> None:
        types = data["robot_types"]
        self.unit = float(data["unit_operation_s"])
        self.ugv_speed = float(types["ugv"]["speed_mps"])
        self.power = {t: float(types[t]["power_w"]) for t in ROBOT_TYPES}
        self.workspace_xy = workspace_xy
        self.claim = {"claim": {WORKSPACE: 1}} if holders is not None else {}
        self.release = {"release": {WORKSPACE: 1}} if holders is not None else {}

    def est(self, robot_type: str, duration: float) -> dict[str, dict[str, float]]:
        d = round(duration, _DURATION_DIGITS)
        return {robot_type: {"duration_s": d, "cost_kj": round(
            d * self.power[robot_type] / 1000.0, _COST_DIGITS)}}

    def __call__(self, p: Plant) -> tuple[list[dict[str, Any]], dict[str, Any], list[list[str]]]:
        x, g, unit, est = p.id, p.group, self.unit, self.est
        slot, left, right = f"slot_{x}", f"left_{x}", f"right_{x}"
        carry = HANDLING_S + math.dist(p.xy, self.workspace_xy) / self.ugv_speed
        o, prep, op, ready, back = _stationary_ids(g, x)
        lft, rgt = f"l_{g}({x})", f"r_{g}({x})"
        arm = "stationary_manipulator"
        mm = "mobile_manipulator"
        actions = [
            {"id": o, "at": slot, "to": WORKSPACE, "quality": 1.0, "by": est("ugv", carry),
             **self.claim},
            {"id": prep, "at": WORKSPACE, "quality": 1.0, "by": est(arm, PREP_S)},
            {"id": op, "at": WORKSPACE, "quality": 1.0,
             "by": est(arm, (p.left_ops + p.right_ops) * unit)},
            {"id": ready, "at": WORKSPACE, "quality": 1.0, "by": est(arm, READY_S)},
            {"id": back, "at": WORKSPACE, "to": slot, "quality": 1.0, "by": est("ugv", carry),
             **self.release},
            {"id": lft, "at": left, "quality": 1.0, "by": est(mm, p.left_ops * unit)},
            {"id": rgt, "at": right, "quality": 1.0, "by": est(mm, p.right_ops * unit)},
        ]
        subtree = {"id": f"plant({x})", "q": "XOR", "children": [
            {"id": f"stationary({x})", "q": "AND",
             "children": [{"action": a} for a in (o, prep, op, ready, back)]},
            {"id": f"mobile({x})", "q": "AND",
             "children": [{"action": lft}, {"action": rgt}]},
        ]}
        return actions, subtree, [[o, prep], [prep, op], [op, ready], [ready, back]]


def back_of_envelope(mission: Mapping[str, Any],
                     data: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Work totals and simple lower bounds per branch, from a mission built here, so that a
    reader can judge a plan's makespan and cost at a glance (see README for the reasoning).

    Bounds ignore everything that only makes a plan longer or dearer, so every valid plan that
    takes that branch for every plant is at least this long and this dear."""
    locs = {k: _point(v) for k, v in mission["locations"].items()}
    acts = {a["id"]: a for a in mission["actions"]}
    types = (load_greenhouse_data() if data is None else data)["robot_types"]
    speed = {t: float(types[t]["speed_mps"]) for t in ROBOT_TYPES}
    power = {t: float(types[t]["power_w"]) for t in ROBOT_TYPES}
    count = {t: 0 for t in ROBOT_TYPES}
    for r in mission["robots"]:
        count[r["type"]] += 1

    def est(aid: str) -> dict[str, float]:
        return next(iter(acts[aid]["by"].values()))

    def nearest(point: tuple[float, float], start: tuple[float, float],
                others: Iterable[tuple[float, float]]) -> float:
        # the least drive to arrive at `point` from anywhere else a robot can be
        if point == start:
            return 0.0
        return min((math.dist(point, q) for q in [start, *others] if q != point), default=0.0)

    plants = [c["id"][len("plant("):-1] for c in mission["tree"]["children"]]
    stat_ids = {x: [leaf["action"] for leaf in c["children"][0]["children"]]
                for x, c in zip(plants, mission["tree"]["children"])}
    mob_ids = {x: [leaf["action"] for leaf in c["children"][1]["children"]]
               for x, c in zip(plants, mission["tree"]["children"])}

    # Stationary branch: the UGVs carry every plant there and back, the arm works them all.
    arm_work = sum(est(a)["duration_s"] for x in plants for a in stat_ids[x][1:4])
    carry = sum(est(stat_ids[x][i])["duration_s"] for x in plants for i in (0, 4))
    slots = [locs[f"slot_{x}"] for x in plants]
    ws, ugv_start = locs[WORKSPACE], locs[START_LOCATION["ugv"]]
    ugv_v = speed["ugv"]
    # each o_X needs the UGV to drive to slot_X from somewhere else (start, workspace or
    # another slot): at least its nearest such point
    empty = sum(nearest(s, ugv_start, [ws, *slots]) for s in slots) / ugv_v
    first = min(math.dist(ugv_start, s) / ugv_v + est(stat_ids[x][0])["duration_s"]
                for x, s in zip(plants, slots))
    last = min(est(stat_ids[x][4])["duration_s"] for x in plants)
    n_ugv = max(count["ugv"], 1)
    n_arm = max(count["stationary_manipulator"], 1)
    ugv_p = power["ugv"]
    arm_p = power["stationary_manipulator"]
    stationary = {
        "arm_work_s": round(arm_work, 1),
        "ugv_carry_s": round(carry, 1),
        "ugv_empty_drive_lb_s": round(empty, 1),
        "makespan_lb_s": round(max(first + arm_work / n_arm + last,
                                       (carry + empty) / n_ugv), 1),
        "cost_lb_kj": round(((carry + empty) * ugv_p + arm_work * arm_p) / 1000.0, 2),
    }

    # Mobile branch: the mobile manipulators stand at every distinct access point once at least.
    mm_work = sum(est(a)["duration_s"] for x in plants for a in mob_ids[x])
    points = sorted({locs[acts[a]["at"]] for x in plants for a in mob_ids[x]})
    mm_start = locs[START_LOCATION["mobile_manipulator"]]
    mm_v = speed["mobile_manipulator"]
    drive = sum(nearest(q, mm_start, points) for q in points) / mm_v
    n_mm = max(count["mobile_manipulator"], 1)
    mm_p = power["mobile_manipulator"]
    mobile = {
        "mm_work_s": round(mm_work, 1),
        "access_points": len(points),
        "mm_drive_lb_s": round(drive, 1),
        "makespan_lb_s": round((mm_work + drive) / n_mm, 1),
        "cost_lb_kj": round((mm_work + drive) * mm_p / 1000.0, 2),
    }
    return {"plants": len(plants), "robots": dict(count),
            "stationary": stationary, "mobile": mobile}


def _stationary_ids(g: str, x: str) -> tuple[str, str, str, str, str]:
    """Action ids of the stationary branch: o, prep, op, ready, i."""
    return f"o_{g}({x})", f"{g}_prep({x})", f"{g}({x})", f"{g}_ready({x})", f"i_{g}({x})"


def _batch_pairs(g: str, xs: Sequence[str]) -> list[list[str]]:
    """prep(X) -> op(Y) and op(X) -> ready(Y) for every ordered pair of distinct plants of a
    group: its operations start once all its workspace plants are in, none leaves before all
    are done."""
    out: list[list[str]] = []
    for x in xs:
        _, prep_x, op_x, _, _ = _stationary_ids(g, x)
        for y in xs:
            if y != x:
                _, _, op_y, ready_y, _ = _stationary_ids(g, y)
                out += [[prep_x, op_y], [op_x, ready_y]]
    return out


def _group_name(k: int) -> str:
    """Spreadsheet-style group names: A..Z, AA, AB, ..."""
    name = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        name = chr(ord("A") + r) + name
    return name


def _point(xy: Any) -> tuple[float, float]:
    """A point from ``[x, y]`` or from a location with a capacity, ``{"xy": [x, y], ...}``."""
    if isinstance(xy, Mapping):
        xy = xy["xy"]
    return float(xy[0]), float(xy[1])


