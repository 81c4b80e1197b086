"""The team against one process (issue 27), for the ``distributed_at_scale`` section: the
same mission planned by ``mrplan run`` (one process per robot) and by ``mrplan plan`` (one
process, three agents) with the same time limit, on this machine: wall to the end, each
robot's ready time and CPU, consensus, makespan, cost and score of both, and the targets
(wall at most the limit + 30 s; the team's score within 5 % of one process's; no mobile
manipulator idle for the last half of the makespan while plants wait for the arms).

Nothing here registers a section (``bench_dist_scale`` calls it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .bench_scale import _cli, _run_cli, _score
from .common import Target, log

#: the wall a team's run may take beyond its time limit
WALL_SLACK_S = 30.0
#: how much worse than one process's the team's score may be
SCORE_SLACK = 0.05


def _last_finish(plan: dict[str, Any], rid: str) -> float:
    return max((float(e["finish_s"]) for e in plan["schedules"].get(rid, [])), default=0.0)


def idle_arms_wait(mission: dict[str, Any], plan: dict[str, Any]) -> list[str]:
    """The mobile manipulators done before half the makespan while an arm still works in
    the last half (plants waiting for the arms that a mobile manipulator could serve)."""
    types = {r["id"]: r["type"] for r in mission["robots"]}
    half = 0.5 * float(plan["makespan_s"])
    arms_late = any(_last_finish(plan, r) > half for r, t in types.items()
                    if t == "stationary_manipulator")
    if not arms_late:
        return []
    return [r for r, t in types.items() if t == "mobile_manipulator"
            and _last_finish(plan, r) < half]


def versus(mission: dict[str, Any], plants: int, mf: Path, team_plan: dict[str, Any] | None,
           team_wall: float, limit: float, seed: int, tmp: Path) -> dict[str, Any]:
    """One comparison: the team's plan (already run) and ``mrplan plan`` on the same file."""
    res = tmp / f"{mf.stem}-plan-{limit:g}.json"
    log(f"  mrplan plan, one process, --time-limit {limit:g}")
    one, one_wall, _ = _run_cli(_cli("plan", str(mf), "--time-limit", f"{limit:g}", "--seed",
                                     str(seed), "--out", str(res)), res, 900.0)
    rec: dict[str, Any] = {"plants": plants, "robots": len(mission["robots"]), "time_limit_s": limit,
                           "team_wall_s": round(team_wall, 1),
                           "one_wall_s": round(one_wall, 1)}
    for who, plan in (("team", team_plan), ("one", one)):
        if plan is None:
            rec[f"{who}_ok"] = False
            continue
        mk, c = float(plan["makespan_s"]), float(plan["cost_kj"])
        rec.update({f"{who}_ok": True, f"{who}_makespan_s": round(mk, 1),
                    f"{who}_cost_kj": round(c, 2),
                    f"{who}_score": round(_score(mission, None, mk, c), 5)})
    if team_plan is not None:
        st = team_plan.get("stats") or {}
        per = st.get("per_robot") or {}
        rec["ready_s"] = {r: s.get("ready_s") for r, s in per.items()}
        rec["robot_cpu_s"] = {r: s.get("process_cpu_s") for r, s in per.items()}
        rec["ready_cpu_s"] = {r: s.get("ready_cpu_s") for r, s in per.items()}
        rec["messaging_cpu_share"] = {r: s.get("messaging_cpu_share") for r, s in per.items()}
        rec["consensus_s"] = (st.get("consensus") or {}).get("consensus_s")
        rec["startup_s"] = st.get("startup_s")
        rec["idle_mobile_manipulators"] = idle_arms_wait(mission, team_plan)
    return rec


def _spread(d: dict[str, Any] | None) -> str:
    vals = sorted(v for v in (d or {}).values() if isinstance(v, (int, float)))
    if not vals:
        return "—"
    return f"{vals[0]:.1f}-{vals[-1]:.1f} (median {vals[len(vals) // 2]:.1f})"


def _trio(r: dict[str, Any], who: str) -> str:
    if not r.get(f"{who}_ok"):
        return "failed"
    return (f"{r[f'{who}_makespan_s']:,.1f} s / {r[f'{who}_cost_kj']:,.1f} kJ / "
            f"{r[f'{who}_score']:.4f}")


def table(recs: list[dict[str, Any]]) -> str:
    """The comparison as a markdown table (a note of the section)."""
    head = ("| plants / robots | limit (s) | team wall (s) | one wall (s) | robot ready (s) | "
            "robot CPU when ready (s) | robot CPU (s) | consensus (s) | "
            "team makespan / cost / score | one makespan / cost / score |\n"
            "| --- | ---: | ---: | ---: | --- | --- | --- | ---: | --- | --- |")
    rows = []
    for r in recs:
        cons = r.get("consensus_s")
        rows.append(f"| {r.get('plants')} / {r['robots']} | {r['time_limit_s']:g} | "
                    f"{r['team_wall_s']:.1f} | {r['one_wall_s']:.1f} | "
                    f"{_spread(r.get('ready_s'))} | {_spread(r.get('ready_cpu_s'))} | "
                    f"{_spread(r.get('robot_cpu_s'))} | "
                    f"{'—' if cons is None else f'{cons:.2f}'} | {_trio(r, 'team')} | "
                    f"{_trio(r, 'one')} |")
    return "\n".join([head, *rows])


def targets(recs: list[dict[str, Any]], big_plants: int) -> list[Target]:
    """The issue's three targets over every comparison (the idle one on the
    ``big_plants`` mission only, the issue's: not checked in quick mode)."""
    walls = [(r["team_wall_s"], r["time_limit_s"]) for r in recs]
    ratios = [r["team_score"] / r["one_score"] - 1 for r in recs
              if r.get("team_ok") and r.get("one_ok") and r["one_score"] > 0]
    idle = {f"{r['time_limit_s']:g} s": r.get("idle_mobile_manipulators") for r in recs
            if r.get("plants") == big_plants}
    return [
        Target(f"the team's wall at most the time limit + {WALL_SLACK_S:g} s",
               ", ".join(f"{w:.0f} s at {lim:g} s" for w, lim in walls),
               all(w <= lim + WALL_SLACK_S for w, lim in walls) if walls else None),
        Target(f"the team's score within {SCORE_SLACK:.0%} of one process's (same limit)",
               ", ".join(f"{x:+.1%}" for x in ratios) or "—",
               all(x <= SCORE_SLACK for x in ratios) if len(ratios) == len(recs) else False),
        Target("no mobile manipulator idle for the last half of the makespan while an arm "
               f"works ({big_plants} plants)",
               "; ".join(f"{k}: {', '.join(v) if v else 'none'}" for k, v in idle.items())
               or "not run (quick mode)",
               all(v == [] for v in idle.values()) if idle else None),
    ]
