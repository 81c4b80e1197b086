"""Robots: ids, where they start and end, speed, power, payload, when they are free."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import MissionFile
from .checks import EPS, Checker
from .places import Places


@dataclass
class Robots:
    ids: list[str]
    types: list[str]
    start: np.ndarray  # (R,) int32
    end: np.ndarray  # (R,) int32, -1 where the robot need not return
    speed: np.ndarray  # (R,)
    power: np.ndarray  # (R,)
    payload: np.ndarray  # (R,), inf: no limit
    available: np.ndarray  # (R,) s

    @property
    def index(self) -> dict[str, int]:
        return {r: i for i, r in enumerate(self.ids)}


def compile_robots(mf: MissionFile, places: Places, ck: Checker) -> Robots:
    """The robots' arrays; duplicate ids and unknown places are problems."""
    ids: list[str] = []
    seen: set[str] = set()
    for i, r in enumerate(mf.robots):
        if r.id in seen:
            ck.add(f"robots[{ck.pos('robots', i)}]({r.id})", f"duplicate robot id {r.id!r}")
        seen.add(r.id)
        ids.append(r.id)
    start = np.array([places.resolve(r.start, f"robots[{ck.pos('robots', i)}]({r.id}).start",
                                     ck) for i, r in enumerate(mf.robots)], np.int32)
    end = np.array(
        [-1 if r.end is None else
         places.resolve(r.end, f"robots[{ck.pos('robots', i)}]({r.id}).end", ck)
         for i, r in enumerate(mf.robots)],
        np.int32,
    )
    return Robots(
        ids=ids,
        types=[r.type for r in mf.robots],
        start=start,
        end=end,
        speed=np.array([r.speed_mps for r in mf.robots], np.float64),
        power=np.array([r.power_w for r in mf.robots], np.float64),
        payload=np.array([math.inf if r.payload is None else r.payload for r in mf.robots],
                         np.float64),
        available=np.array([r.available_s for r in mf.robots], np.float64),
    )


def check_ends(mf: MissionFile, robots: Robots, places: Places, ck: Checker) -> None:
    """A robot with speed 0 cannot be asked to end somewhere else than where it starts."""
    for j, r in enumerate(mf.robots):
        end = int(robots.end[j])
        if r.speed_mps <= 0 and end >= 0 and places.distance(int(robots.start[j]), end) > EPS:
            ck.add(f"robots[{ck.pos('robots', j)}]({r.id}).end",
                   "a robot with speed 0 cannot travel to its end")
