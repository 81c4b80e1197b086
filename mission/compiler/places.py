"""Locations: names, coordinates, capacities, and the travel distances between them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model import LocRef, MissionFile
from .checks import Checker


@dataclass
class Places:
    """Every place of the mission: the file's named locations, then inline [x, y] points in
    the order they are first met (robots' starts, their ends, then the actions)."""

    names: list[str] = field(default_factory=list)
    points: list[tuple[float, float]] = field(default_factory=list)
    index: dict[str, int] = field(default_factory=dict)
    #: locations with a capacity, their capacities and the units held at the start
    res_names: list[str] = field(default_factory=list)
    res_cap: list[int] = field(default_factory=list)
    res_init: list[int] = field(default_factory=list)
    inline: dict[tuple[float, float], int] = field(default_factory=dict)
    #: set by :func:`finish`: coordinates (L, 2) and explicit distances ((0, 0) if euclidean)
    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    dist: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def res_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.res_names)}

    def resolve(self, ref: LocRef, where: str, ck: Checker) -> int:
        """The index of a place reference; -1 (and a problem) for an unknown name."""
        if isinstance(ref, str):
            if ref not in self.index:
                if ref not in ck.broken.locations:
                    ck.add(where, f"unknown location {ref!r}")
                return -1
            return self.index[ref]
        key = (float(ref[0]), float(ref[1]))
        if key not in self.inline:
            self.inline[key] = len(self.names)
            self.names.append(f"@{key[0]:g},{key[1]:g}")
            self.points.append(key)
        return self.inline[key]

    def distance(self, i: int, j: int) -> float:
        """Metres between two places (0 if either is unknown)."""
        if i < 0 or j < 0:
            return 0.0
        if self.dist.size:
            return float(self.dist[i, j])
        return float(math.hypot(self.xy[i, 0] - self.xy[j, 0], self.xy[i, 1] - self.xy[j, 1]))

    def distances(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """:meth:`distance` of each pair ``(i[n], j[n])``, at once."""
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        known = (i >= 0) & (j >= 0)
        out = np.zeros(len(i))
        if not known.any():
            return out
        a, b = i[known], j[known]
        if self.dist.size:
            out[known] = self.dist[a, b]
        else:
            d = self.xy[a] - self.xy[b]
            out[known] = np.hypot(d[:, 0], d[:, 1])
        return out

    def label(self, i: int) -> str:
        return self.names[i] if i >= 0 else "?"


def compile_places(mf: MissionFile, ck: Checker) -> Places:
    """The file's named locations and their capacities."""
    places = Places()
    for name, place in mf.locations.items():
        pt = place.xy
        places.index[name] = len(places.names)
        places.names.append(name)
        places.points.append((float(pt[0]), float(pt[1])))
        if place.capacity is not None:
            places.res_names.append(name)
            places.res_cap.append(int(place.capacity))
            places.res_init.append(int(place.occupied))
            if place.occupied > place.capacity:
                ck.add(f"locations.{name}.occupied",
                       f"{place.occupied} units held but the capacity is {place.capacity}")
    return places


def finish(mf: MissionFile, places: Places, ck: Checker) -> None:
    """Fix the coordinates once every inline point is known, and read the travel model."""
    places.xy = np.array(places.points, np.float64).reshape(-1, 2)
    places.dist = _explicit_distances(mf, places, ck)


def _explicit_distances(mf: MissionFile, places: Places, ck: Checker) -> np.ndarray:
    if mf.travel is None or not mf.travel.distances:
        return np.zeros((0, 0))
    xy, index = places.xy, places.index
    n = xy.shape[0]
    diff = xy[:, None, :] - xy[None, :, :]
    dist = np.sqrt((diff**2).sum(axis=2))  # pairs not given stay euclidean
    for a, row in mf.travel.distances.items():
        if a not in index:
            if a not in ck.broken.locations:
                ck.add(f"travel.distances({a})", f"unknown location {a!r}")
            continue
        for b, d in row.items():
            if b not in index:
                if b not in ck.broken.locations:
                    ck.add(f"travel.distances({a}).{b}", f"unknown location {b!r}")
                continue
            dist[index[a], index[b]] = d
            if mf.travel.symmetric:
                dist[index[b], index[a]] = d
    assert dist.shape == (n, n)
    return dist
