"""The independent validator's resource checks (part of ``tests/validator.py``): location
capacities over time, each robot's running load, and the plan's own ``resources`` report.
The rules are in ``tests/validator.py``'s docstring (*Resources*)."""

from __future__ import annotations

import math
from typing import Any

try:
    from validator_mission import MissionReader, few, fmt, is_num, short
except ImportError:  # tests/ imported as a package
    from .validator_mission import MissionReader, few, fmt, is_num, short


class ResourceChecks(MissionReader):
    """The checks of capacities, loads and the resources report, on the mission as read."""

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
                    claims_so_far.append(f"{aid!r} +{delta} at {fmt(t)}")
                else:
                    releases_so_far.append(f"{aid!r} -{-delta} at {fmt(t)}")
                peak = max(peak, occ)
                if delta > 0 and occ > cap:
                    if first is None:
                        first = (
                            f"location {loc!r}: occupancy {occ} exceeds its capacity {cap} "
                            f"at t={fmt(t)}, when action {aid!r} claims {delta} at its "
                            f"start (claimed so far: {few(claims_so_far)}; released so "
                            f"far: {few(releases_so_far)})"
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
                        f"{where}: load {fmt(a.load)} brings the robot's running load to "
                        f"{fmt(carried)}, above its payload {fmt(payload)}"
                    )
                if not under and not self.le(0.0, carried):
                    under = True
                    self.err(
                        f"{where}: load {fmt(a.load)} brings the robot's running load to "
                        f"{fmt(carried)}, below 0 (drops more than it carries)"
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
            self.err(f"plan: 'resources' is {short(res)}, not an object")
            return
        self._check_location_report(res, occ_peaks, overflowed)
        self._check_robot_report(res, load_peaks, overloaded)

    def _table(self, res: dict, key: str) -> dict | None:
        v = res.get(key)
        if v is None:
            return None
        if not isinstance(v, dict):
            self.err(f"plan: resources.{key} is {short(v)}, not a mapping")
            return None
        return v

    def _number(self, key: str, name: str, v: Any) -> float | None:
        if not (is_num(v) and math.isfinite(v)):
            self.err(f"plan: resources.{key}[{name!r}] is {short(v)}, not a finite number")
            return None
        return float(v)

    def _check_location_report(self, res: dict, occ_peaks: dict[str, int],
                               overflowed: set[str]) -> None:
        """``peak_occupancy`` and ``capacity`` against the true peaks and the mission."""
        peak_occ = self._table(res, "peak_occupancy")
        caps = self._table(res, "capacity")
        said_cap: dict[str, float] = {}
        if caps is not None:
            for loc, v in caps.items():
                n = self._number("capacity", loc, v)
                if n is None:
                    continue
                said_cap[loc] = n
                if loc not in self.locations:
                    self.err(f"plan: resources.capacity names unknown location {loc!r}")
                elif loc not in self.capacity:
                    self.err(
                        f"plan: resources.capacity[{loc!r}] is {fmt(n)}, but the mission "
                        f"gives location {loc!r} no capacity"
                    )
                elif not self.close(n, self.capacity[loc]):
                    self.err(
                        f"plan: resources.capacity[{loc!r}] is {fmt(n)}, but the mission's "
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
                n = self._number("peak_occupancy", loc, v)
                if n is None:
                    continue
                if loc not in self.locations:
                    self.err(f"plan: resources.peak_occupancy names unknown location {loc!r}")
                    continue
                true = occ_peaks.get(loc, 0)
                if not self.close(n, true):
                    self.err(
                        f"plan: resources.peak_occupancy[{loc!r}] is {fmt(n)}, but the true "
                        f"peak occupancy of {loc!r} is {true}"
                    )
                limit = said_cap.get(loc, self.capacity.get(loc))
                if limit is not None and loc not in overflowed and not self.le(n, limit):
                    self.err(
                        f"plan: resources.peak_occupancy[{loc!r}] {fmt(n)} exceeds the "
                        f"capacity {fmt(limit)}"
                    )

    def _check_robot_report(self, res: dict, load_peaks: dict[str, float],
                            overloaded: set[str]) -> None:
        """``peak_load`` and ``payload`` against the true peaks and the mission."""
        peak_load = self._table(res, "peak_load")
        pays = self._table(res, "payload")
        said_pay: dict[str, float] = {}
        if pays is not None:
            for rid, v in pays.items():
                n = self._number("payload", rid, v)
                if n is None:
                    continue
                said_pay[rid] = n
                robot = self.robots.get(rid)
                if robot is None:
                    self.err(f"plan: resources.payload names unknown robot {rid!r}")
                elif robot.payload is None:
                    self.err(
                        f"plan: resources.payload[{rid!r}] is {fmt(n)}, but the mission "
                        f"gives robot {rid!r} no payload"
                    )
                elif not self.close(n, robot.payload):
                    self.err(
                        f"plan: resources.payload[{rid!r}] is {fmt(n)}, but the mission's "
                        f"payload of robot {rid!r} is {fmt(robot.payload)}"
                    )
        if peak_load is not None:
            for rid, robot in self.robots.items():
                if robot.payload is not None and rid not in peak_load:
                    self.err(
                        f"plan: resources.peak_load has no entry for robot {rid!r} (payload "
                        f"{fmt(robot.payload)}, true peak load {fmt(load_peaks.get(rid, 0.0))})"
                    )
            for rid, v in peak_load.items():
                n = self._number("peak_load", rid, v)
                if n is None:
                    continue
                robot = self.robots.get(rid)
                if robot is None:
                    self.err(f"plan: resources.peak_load names unknown robot {rid!r}")
                    continue
                true_l = load_peaks.get(rid, 0.0)
                if not self.close(n, true_l):
                    self.err(
                        f"plan: resources.peak_load[{rid!r}] is {fmt(n)}, but the true "
                        f"peak load of robot {rid!r} is {fmt(true_l)}"
                    )
                limit_l = said_pay.get(rid, robot.payload)
                if limit_l is not None and rid not in overloaded and not self.le(n, limit_l):
                    self.err(
                        f"plan: resources.peak_load[{rid!r}] {fmt(n)} exceeds the payload "
                        f"{fmt(limit_l)}"
                    )
