"""Actions: ids, places, what each robot needs for each, and the resources they use.

A robot that is listed for an action (by its type or id) but cannot get there, because it
has speed 0 and stands elsewhere or because the action would move it, is simply not able
to do that action, like a robot of another type.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import MissionFile
from .checks import EPS, Checker, csr_weighted
from .places import Places
from .robots import Robots


@dataclass
class Actions:
    ids: list[str]
    index: dict[str, int]
    #: position of each action's (first) entry in the file's `actions` list
    pos: list[int]
    at: np.ndarray  # (A,) int32
    to: np.ndarray  # (A,) int32
    duration: np.ndarray  # (A, R), NaN where the robot cannot do the action
    cost: np.ndarray
    quality: np.ndarray
    #: (action, robot) pairs listed in the file that the robot cannot reach, and why
    unreachable: dict[tuple[int, int], str] = field(default_factory=dict)
    load: np.ndarray = field(default_factory=lambda: np.zeros(0))
    earliest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    claim: tuple[np.ndarray, np.ndarray, np.ndarray] = field(
        default_factory=lambda: csr_weighted([]))
    release: tuple[np.ndarray, np.ndarray, np.ndarray] = field(
        default_factory=lambda: csr_weighted([]))

    @property
    def capable(self) -> np.ndarray:
        return ~np.isnan(self.duration)

    def take_from(self, k: int, j: int, why: str) -> None:
        """Robot j listed for action k cannot do it after all: not able, with the reason."""
        self.unreachable[(k, j)] = why
        self.duration[k, j] = self.cost[k, j] = self.quality[k, j] = np.nan


def compile_actions(mf: MissionFile, places: Places, robots: Robots, ck: Checker) -> Actions:
    """Ids (the first of duplicates counts), places and the estimates matrix."""
    ids: list[str] = []
    index: dict[str, int] = {}
    pos: list[int] = []
    for i, a in enumerate(mf.actions):
        if a.id in index:
            ck.add(f"actions[{ck.pos('actions', i)}]({a.id})", f"duplicate action id {a.id!r}")
            continue
        index[a.id] = len(ids)
        ids.append(a.id)
        pos.append(i)
    n_a, n_r = len(ids), len(robots.ids)
    acts = Actions(ids, index, pos, np.full(n_a, -1, np.int32), np.full(n_a, -1, np.int32),
                   np.full((n_a, n_r), np.nan), np.full((n_a, n_r), np.nan),
                   np.full((n_a, n_r), np.nan))
    for k, i in enumerate(pos):
        a = mf.actions[i]
        where = f"actions[{ck.pos('actions', i)}]({a.id})"
        acts.at[k] = places.resolve(a.at, f"{where}.at", ck)
        acts.to[k] = acts.at[k] if a.to is None else places.resolve(a.to, f"{where}.to", ck)
        for j, r in enumerate(mf.robots):
            est = a.by.get(r.id) or a.by.get(r.type)
            if est is None:
                continue
            acts.duration[k, j] = est.duration_s
            acts.cost[k, j] = est.cost_kj
            acts.quality[k, j] = a.quality if est.quality is None else est.quality
    return acts


def drop_unreachable(acts: Actions, robots: Robots, places: Places) -> None:
    """A robot of speed 0 can do only the actions at its start that do not move it."""
    for j in np.flatnonzero(robots.speed <= 0):
        home = int(robots.start[j])
        ks = np.flatnonzero(acts.capable[:, j])
        # only the actions it cannot reach need a closer look (and a reason)
        far = (places.distances(np.full(len(ks), home), acts.at[ks]) > EPS) | \
            (places.distances(acts.at[ks], acts.to[ks]) > EPS)
        for k in ks[far]:
            at, to = int(acts.at[k]), int(acts.to[k])
            if places.distance(home, at) > EPS:
                why = (f"{robots.ids[j]} has speed 0 at {places.label(home)} and cannot reach "
                       f"{places.label(at)}")
            elif places.distance(at, to) > EPS:
                why = f"{robots.ids[j]} has speed 0 and the action would move it to " \
                      f"{places.label(to)}"
            else:
                continue
            acts.take_from(int(k), int(j), why)


def compile_resources(mf: MissionFile, acts: Actions, places: Places, robots: Robots,
                      ck: Checker) -> None:
    """Capacity claimed and released per action, loads against payloads, release dates."""
    n_a = len(acts.ids)
    claims: list[list[tuple[int, int]]] = [[] for _ in range(n_a)]
    releases: list[list[tuple[int, int]]] = [[] for _ in range(n_a)]
    acts.load = np.zeros(n_a)
    acts.earliest = np.zeros(n_a)
    res_index = places.res_index
    for k, i in enumerate(acts.pos):
        a = mf.actions[i]
        acts.load[k] = a.load
        acts.earliest[k] = a.earliest_s
        for field_name, amounts, out in (("claim", a.claim, claims),
                                         ("release", a.release, releases)):
            for loc, amt in amounts.items():
                where = f"actions[{ck.pos('actions', i)}]({a.id}).{field_name}.{loc}"
                if loc in ck.broken.locations:  # reported by the schema already
                    continue
                if loc not in places.index:
                    ck.add(where, f"unknown location {loc!r}")
                elif loc not in res_index:
                    ck.add(where, f"location {loc!r} has no capacity")
                elif amt > places.res_cap[res_index[loc]]:
                    ck.add(where, f"claims {amt} but {loc!r} holds at most "
                                  f"{places.res_cap[res_index[loc]]}")
                elif amt > 0:
                    out[k].append((res_index[loc], int(amt)))
    if not ck.partial:  # with robots missing, "every robot able" would be wrong
        capable = acts.capable  # a property over the whole matrix: once, not per action
        for k in np.flatnonzero(acts.load > 0).tolist():
            able = np.flatnonzero(capable[k])
            if able.size and \
                    all(acts.load[k] > robots.payload[j] + EPS for j in able):
                ck.add(f"actions({acts.ids[k]}).load",
                       f"load {acts.load[k]:g} exceeds the payload of every robot able to do it")
    acts.claim = csr_weighted(claims)
    acts.release = csr_weighted(releases)
