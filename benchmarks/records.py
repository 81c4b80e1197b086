"""Reading the records of solver runs (``benchmarks.child``): the plan at a time, gaps, CP-SAT's
bound, the cells and notes the sections share, and the step curve of a run's history."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .common import load_average


def fnum(x: Any, spec: str = ".1f") -> str:
    return "—" if not isinstance(x, (int, float)) or not math.isfinite(x) else format(x, spec)


def at(history: Sequence[Sequence[float]], t: float) -> list[float] | None:
    """The last history entry at or before ``t`` seconds (t, makespan, cost, score)."""
    best = None
    for h in history or []:
        if h[0] <= t + 1e-9:
            best = list(h)
        else:
            break
    return best


def at_limit(rec: dict[str, Any]) -> tuple[float | None, float | None, float | None]:
    """(makespan, cost, score) of a run at its time limit: its final plan when it finished
    (within a cycle of the limit), else the last progress at or before the limit."""
    if not rec.get("killed") and rec.get("feasible") and rec.get("makespan_s") is not None:
        return rec["makespan_s"], rec["cost_kj"], rec["score"]
    h = at(rec.get("history") or [], float(rec.get("seconds", math.inf)))
    return (None, None, None) if h is None else (h[1], h[2], h[3])


def primary(mode: str, mk: float | None, c: float | None, score: float | None) -> float | None:
    return {"makespan": mk, "cost": c}.get(mode, score)


def pct(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not math.isfinite(a) or not math.isfinite(b) or b == 0:
        return None
    return 100.0 * (a - b) / b


def cpsat_bound(rec: dict[str, Any], mode: str) -> float | None:
    """CP-SAT's bound in the primary objective's units (None when pruned / not reported)."""
    st = rec.get("stats") or {}
    if mode == "makespan":
        return st.get("bound_makespan_s")
    if mode == "cost":
        return st.get("bound_cost_kj", st.get("bound_objective"))
    return st.get("bound_objective")


def cpsat_available() -> bool:
    try:
        from agents.search.exact import available
    except ImportError:
        return False
    return bool(available())


def load_note(start: list[float]) -> str:
    end = load_average()
    return ("Load average (1/5/15 min) at the section's start " + " / ".join(map(str, start))
            + ", at its end " + " / ".join(map(str, end)) + " (2 cores: above 2 means other "
            "work shared them, so the runs had less than a core each).")


def mode_text(mode: str) -> str:
    return {"makespan": "makespan (s)", "cost": "cost (kJ)",
            "weighted": "score"}.get(mode, mode)


def mark_columns(marks: Sequence[float], *columns: tuple[str, str]
                 ) -> tuple[list[str], dict[str, str]]:
    """The columns of values read at time marks: ``"<name> @<t> s"`` for every mark and every
    ``(name, format)``, and their formats."""
    cols: list[str] = []
    fm: dict[str, str] = {}
    for t in marks:
        for name, spec in columns:
            cols.append(f"{name} @{t:g} s")
            fm[f"{name} @{t:g} s"] = spec
    return cols, fm


def valid_pair(a: dict[str, Any], b: dict[str, Any]) -> str:
    """The validator's verdict on two runs' plans, as one cell: ``"yes / NO"``."""
    def w(r: dict[str, Any]) -> str:
        if r.get("killed"):
            return "killed"
        v = r.get("valid")
        return "—" if v is None else ("yes" if v else "NO")
    return f"{w(a)} / {w(b)}"


def slim(rec: dict[str, Any]) -> dict[str, Any]:
    """A run's record for results.json, with its history thinned to at most 200 points."""
    out = dict(rec)
    h = out.get("history") or []
    if len(h) > 200:
        step = len(h) / 200.0
        out["history"] = [h[int(i * step)] for i in range(200)] + [h[-1]]
    out["history"] = [[round(x, 6) for x in e] for e in out.get("history") or []]
    return out


def step(ax: Any, hist: Sequence[Sequence[float]], col: int, end: float, **kw: Any) -> None:
    """Column ``col`` of a run's history as a step curve to ``end``, its first plan a dot."""
    if not hist:
        return
    ts = [h[0] for h in hist] + [max(end, hist[-1][0])]
    ys = [h[col] for h in hist] + [hist[-1][col]]
    lines = ax.step(ts, ys, where="post", **kw)
    # the first plan as a dot, so that a run with a single late plan still shows
    ax.plot(ts[:1], ys[:1], "o", ms=3.5, color=lines[0].get_color())
