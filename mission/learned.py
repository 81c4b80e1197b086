"""Estimates learned from execution: actual against planned durations, and a mission
planned with them (``mrplan plan --durations REPORT.json``).

The execution report (``execution.durations`` of the plan as executed, from
:func:`duration_stats`) keeps, per robot and action *type*, how many actions of that type it
finished at its first attempt, their planned and actual seconds in all, and the ratio. An
action's type is its id up to the first ``(`` (the greenhouse's ``o_A(1.1.0)`` is of type
``o_A``; an id without one is its own type), so that what one plant taught applies to the
others. :func:`apply_durations` scales each action's estimate for each robot that learned its
type by that ratio, as an estimate keyed by the robot's id (which wins over its type's:
docs/mission-format.md), and leaves everything else as the mission says.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

from .errors import Issue, MissionError

#: ratios outside these bounds are not believed (a report of something else)
MIN_RATIO, MAX_RATIO = 0.1, 10.0


def action_type(action: str) -> str:
    return action.split("(", 1)[0] or action


def duration_stats(executed: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Robot -> type -> {n, planned_s, actual_s, ratio} over the actions each robot finished
    at its first attempt (a report's ``executed``: start, finish, planned times, attempts)."""
    out: dict[str, dict[str, Any]] = {}
    for robot, entries in executed.items():
        for e in entries:
            s, f = e.get("start_s"), e.get("finish_s")
            planned = (e.get("planned_finish_s") or 0.0) - (e.get("planned_start_s") or 0.0)
            if e.get("status") != "done" or s is None or f is None or planned <= 0 \
                    or e.get("attempts", 1) != 1:
                continue
            t = out.setdefault(robot, {}).setdefault(action_type(e["action"]),
                                                     {"n": 0, "planned_s": 0.0, "actual_s": 0.0})
            t["n"] += 1
            t["planned_s"] += planned
            t["actual_s"] += f - s
    for types in out.values():
        for t in types.values():
            t["planned_s"], t["actual_s"] = round(t["planned_s"], 3), round(t["actual_s"], 3)
            t["ratio"] = round(t["actual_s"] / t["planned_s"], 4)
    return out


def read_durations(path: str | Path) -> dict[str, dict[str, float]]:
    """Robot -> type -> ratio from a plan as executed (its ``execution.durations``) or the
    durations themselves; MissionError naming the file and the place."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise MissionError([Issue("--durations", f"{p}: cannot read it as JSON ({exc})")]) \
            from None
    if isinstance(data, dict) and isinstance(data.get("execution"), dict):
        data = data["execution"].get("durations")
    if not isinstance(data, dict):
        raise MissionError([Issue("--durations", f"{p}: no execution.durations (a plan as "
                                  "executed by mrplan run --execute)")])
    out: dict[str, dict[str, float]] = {}
    issues = []
    for robot, types in data.items():
        if not isinstance(types, dict):
            issues.append(Issue(f"--durations {robot}", "expected type -> statistics"))
            continue
        for typ, t in types.items():
            ratio = t.get("ratio") if isinstance(t, dict) else None
            if not isinstance(ratio, (int, float)) or isinstance(ratio, bool) \
                    or not math.isfinite(ratio) or not MIN_RATIO <= ratio <= MAX_RATIO:
                issues.append(Issue(f"--durations {robot}.{typ}.ratio",
                                    f"expected a number in [{MIN_RATIO}, {MAX_RATIO}]"))
                continue
            out.setdefault(str(robot), {})[str(typ)] = float(ratio)
    if issues:
        raise MissionError(issues, str(p))
    return out


def apply_durations(mission: dict[str, Any], ratios: dict[str, dict[str, float]],
                    robot_types: dict[str, str]) -> dict[str, Any]:
    """The mission with each learned (robot, type) estimate scaled by its ratio, as an
    estimate keyed by the robot's id (``robot_types``: robot id -> its type)."""
    out = copy.deepcopy(mission)
    for a in out.get("actions") or []:
        by = a.get("by") or {}
        typ = action_type(str(a.get("id", "")))
        for robot, types in ratios.items():
            ratio = types.get(typ)
            base = by.get(robot) or by.get(robot_types.get(robot, ""))
            if ratio is None or not isinstance(base, dict) or "duration_s" not in base:
                continue
            by[robot] = {**base, "duration_s": round(float(base["duration_s"]) * ratio, 6)}
        if by:
            a["by"] = by
    return out
