"""Criteria weights given as text (``--criteria makespan=1,cost=0``) and back."""

from __future__ import annotations

from .errors import Issue, MissionError

CRITERIA = ("makespan", "cost", "quality")


def parse_criteria(text: str | None) -> dict[str, float] | None:
    """``makespan=1,cost=0`` -> {"makespan": 1.0, "cost": 0.0}; every bad item is named."""
    if not text:
        return None
    out: dict[str, float] = {}
    problems: list[Issue] = []
    for item in text.split(","):
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep or key not in CRITERIA:
            problems.append(Issue("--criteria", f"{item!r}: expected makespan=W, cost=W or quality=W"))
            continue
        try:
            w = float(val)
        except ValueError:
            problems.append(Issue("--criteria", f"{item!r}: {val!r} is not a number"))
            continue
        if not (w >= 0 and w != float("inf")):
            problems.append(Issue("--criteria", f"{item!r}: weights are finite and >= 0"))
            continue
        out[key] = w
    if problems:
        raise MissionError(problems)
    return out  # merged with the file's weights and checked by compile_mission


def format_criteria(weights: dict[str, float]) -> str:
    """The text :func:`parse_criteria` reads back to the same weights (exactly: repr)."""
    return ",".join(f"{k}={v!r}" for k, v in weights.items())
