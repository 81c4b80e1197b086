"""The distributed runtime at scale (issue 13, item 4): ``mrplan run`` with 4, 16 and 32 robot
processes on generated greenhouses that grow with the team (3 plants per robot), then the
1,000-plant greenhouse with its 32 robots: gossip per robot per second (messages and bytes,
out and in, elites alone), how it grows with the team (the slope of a log-log fit), start-up
and consensus times, peak resident memory per process, and the plan's validity.

Section ``distributed_at_scale`` (``python -m benchmarks.run --only distributed_at_scale``;
``--quick``: the 4- and 16-robot runs, 3 s each). This module must not import
``benchmarks.run`` (which imports it).
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

from .bench_scale import _cli, _loglog_exponent, _run_cli
from .child import team, team_text
from .common import ROOT, Context, Section, Target, benchmark, load_average, log
from .dist_versus import table as versus_table
from .dist_versus import targets as versus_targets
from .dist_versus import versus
from .records import load_note

#: robot processes -> plants of the generated greenhouse they plan
TEAMS = (4, 16, 32)
PLANTS_PER_ROBOT = 3
#: the issue's mission: 1,000 plants, 32 robots (full mode only), generated with seed 7
BIG = (1000, {"ugv": 16, "mobile_manipulator": 10, "stationary_manipulator": 6})
BIG_SEED = 7


def _mission(plants: int, robots: dict[str, int], seed: int, name: str) -> dict[str, Any]:
    from scenarios.greenhouse import generate_greenhouse

    data = generate_greenhouse(plants, math.ceil(plants / 4), robots, seed)
    data["name"] = name
    return data


def _valid(mission: dict[str, Any], plan: dict[str, Any]) -> bool:
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        from validator import check_plan  # the independent validator of the test suite
    finally:
        sys.path.pop(0)
    from mission.plan import export_mission
    from mission.problem import compile_mission

    return not check_plan(export_mission(compile_mission(mission, mission["name"])), plan)


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def _record(n: int, plants: int, robots: dict[str, int], mission: dict[str, Any],
            plan: dict[str, Any] | None, wall: float, limit: float) -> dict[str, Any]:
    rec: dict[str, Any] = {"robots": n, "plants": plants, "team": team_text(robots),
                           "time_limit_s": limit, "command_wall_s": round(wall, 1),
                           "ok": plan is not None}
    if plan is None:
        return rec
    st = plan.get("stats") or {}
    per = list((st.get("per_robot") or {}).values())

    def rate(key: str, kind: str | None = None) -> float | None:
        vals = []
        for s in per:
            w = s.get("search_wall_s") or st.get("planning_s") or 0.0
            if not w:
                continue
            v = s.get(key, 0) if kind is None else (s.get(key) or {}).get(kind, 0)
            vals.append(v / w)
        return _mean(vals)

    acks = (st.get("consensus") or {}).get("acks") or {}
    rec.update(
        valid=_valid(mission, plan), makespan_s=plan.get("makespan_s"),
        cost_kj=plan.get("cost_kj"), startup_s=st.get("startup_s"),
        planning_s=st.get("planning_s"),
        consensus_s=(st.get("consensus") or {}).get("consensus_s"),
        acked=sum(1 for v in acks.values() if v == "ok"),
        archives=len((st.get("merge") or {}).get("archives_from") or []),
        msgs_out=rate("msgs_out"), bytes_out=rate("bytes_out"), msgs_in=rate("msgs_in"),
        bytes_in=rate("bytes_in"), elites_out=rate("out_by_kind", "elites"),
        elites_in=rate("in_by_kind", "elites"),
        messaging_cpu=_mean([s["messaging_cpu_share"] for s in per
                             if s.get("messaging_cpu_share") is not None]),
        robot_rss_mb=max([s["rss_peak_mb"] for s in per if s.get("rss_peak_mb")], default=None),
        broker_rss_mb=(st.get("broker") or {}).get("rss_peak_mb"),
        iterations=_mean([s.get("iterations", 0) for s in per]),
        robot_cpu_s=_mean([s["process_cpu_s"] for s in per if s.get("process_cpu_s") is not None]),
        build_cpu_s=_mean([s["build_cpu_s"] for s in per if s.get("build_cpu_s")]),
    )
    return rec


def _team_run(ctx: Context, tmpd: Path, mf: Path, name: str, limit: float,
              pictures: bool = False) -> tuple[dict[str, Any] | None, float]:
    res = tmpd / f"{name}-{limit:g}-plan.json"
    plan, wall, _ = _run_cli(_cli("run", str(mf), "--time-limit", f"{limit:g}", "--seed",
                                  str(ctx.seed), "--out", str(res),
                                  *(() if pictures else ("--no-pictures",)),
                                  "--logs", str(tmpd / f"logs-{name}-{limit:g}")), res, 900.0)
    return plan, wall


def _runs(ctx: Context, teams: tuple[int, ...], limit: float, big: bool
          ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The gossip runs, then the team against one process (``dist_versus``): in quick
    mode on the largest quick team's mission at its limit, else on the 1,000-plant one at
    10 and 30 s (the team's 10-s run is the gossip table's, drawn with its pictures)."""
    jobs = [(n, PLANTS_PER_ROBOT * n, team(n)) for n in teams]
    if big:
        jobs.append((sum(BIG[1].values()), BIG[0], BIG[1]))
    out, vs = [], []
    with tempfile.TemporaryDirectory(prefix="mrplan-bench-dscale-") as tmp:
        tmpd = Path(tmp)
        for i, (n, plants, robots) in enumerate(jobs):  # one at a time: each takes both cores
            name = f"dscale-{plants}-{n}"
            mission = _mission(plants, robots, BIG_SEED if plants == BIG[0] else ctx.seed, name)
            mf = tmpd / f"{name}.json"
            mf.write_text(json.dumps(mission), encoding="utf-8")
            last = i == len(jobs) - 1
            log(f"  mrplan run, {n} robot processes, {plants} plants, {load_text()}")
            plan, wall = _team_run(ctx, tmpd, mf, name, limit, pictures=last)
            out.append(_record(n, plants, robots, mission, plan, wall, limit))
            if not last:
                continue
            vs.append(versus(mission, plants, mf, plan, wall, limit, ctx.seed, tmpd))
            for more in () if ctx.quick else (30.0,):
                log(f"  mrplan run, {n} robot processes, {plants} plants, --time-limit "
                    f"{more:g}, {load_text()}")
                plan, wall = _team_run(ctx, tmpd, mf, name, more, pictures=True)
                vs.append(versus(mission, plants, mf, plan, wall, more, ctx.seed, tmpd))
    return out, vs


def load_text() -> str:
    la = load_average()
    return "load " + ("?" if la is None else ", ".join(f"{x:.1f}" for x in la))


COLUMNS = ["robots", "plants", "team", "valid", "acks", "startup (s)", "consensus (s)",
           "msg/s out", "kB/s out", "msg/s in", "kB/s in", "elites/s out", "elites/s in",
           "messaging CPU", "iterations", "robot CPU (s)", "build CPU (s)",
           "robot peak RSS (MB)", "broker peak RSS (MB)", "command wall (s)"]
FORMATS = {"startup (s)": ".1f", "consensus (s)": ".2f", "msg/s out": ".2f",
           "kB/s out": ".2f", "msg/s in": ".2f", "kB/s in": ".2f", "elites/s out": ".3f",
           "elites/s in": ".2f", "messaging CPU": ".1%", "iterations": ".0f",
           "robot CPU (s)": ".2f", "build CPU (s)": ".2f",
           "robot peak RSS (MB)": ".0f", "broker peak RSS (MB)": ".0f",
           "command wall (s)": ".1f"}


def _kb(x: float | None) -> float | None:
    return None if x is None else x / 1000.0


def _row(r: dict[str, Any]) -> list[Any]:
    kb = _kb
    return [r["robots"], r["plants"], r["team"],
            {True: "yes", False: "NO", None: "—"}[r.get("valid")] if r["ok"] else "failed",
            f"{r.get('acked', 0)}/{r['robots']}", r.get("startup_s"), r.get("consensus_s"),
            r.get("msgs_out"), kb(r.get("bytes_out")), r.get("msgs_in"), kb(r.get("bytes_in")),
            r.get("elites_out"), r.get("elites_in"), r.get("messaging_cpu"), r.get("iterations"),
            r.get("robot_cpu_s"), r.get("build_cpu_s"), r.get("robot_rss_mb"), r.get("broker_rss_mb"), r.get("command_wall_s")]


def _growth(recs: list[dict[str, Any]], key: str) -> float | None:
    pts = [(r["robots"], r.get(key)) for r in recs
           if r["ok"] and r["plants"] == PLANTS_PER_ROBOT * r["robots"]]
    return _loglog_exponent(pts)


@benchmark("distributed_at_scale")
def bench_distributed_at_scale(ctx: Context) -> Section:
    """Gossip per robot at 4, 16 and 32 robot processes, and the 1,000-plant run."""
    load0 = load_average()
    teams, limit = ((4, 16), 3.0) if ctx.quick else (TEAMS, 10.0)
    recs, vs = _runs(ctx, teams, limit, big=not ctx.quick)
    slopes = {k: _growth(recs, k) for k in ("msgs_out", "bytes_out", "msgs_in", "bytes_in",
                                            "elites_out", "elites_in")}
    rss = [x for r in recs for x in (r.get("robot_rss_mb"), r.get("broker_rss_mb")) if x]
    targets = [
        Target("every run ends with a valid plan (independent validator), every robot's "
               "acknowledgement", f"{sum(1 for r in recs if r.get('valid') and r.get('acked') == r['robots'])}/{len(recs)}",
               all(r.get("valid") and r.get("acked") == r["robots"] for r in recs)),
        Target("per-robot messages out do not grow with the team (log-log slope <= 0.2)",
               "—" if slopes["msgs_out"] is None else f"{slopes['msgs_out']:+.2f}",
               None if slopes["msgs_out"] is None else slopes["msgs_out"] <= 0.2),
        Target("peak RSS of every process below 1 GB", f"{max(rss, default=0):.0f} MB",
               bool(rss) and max(rss) < 1024),
    ] + versus_targets(vs, BIG[0])
    note = ("Growth with the team, slope of log(per-robot rate) against log(robots) over the "
            "generated missions: " + ", ".join(
                f"{k.replace('_', ' ')} {v:+.2f}" for k, v in slopes.items() if v is not None)
            + " (0: flat; 1: linear in the team).")
    return Section(
        title="Distributed runtime at scale: 4, 16 and 32 robot processes",
        text=(f"`mrplan run MISSION --time-limit {limit:g} --seed {ctx.seed} --no-pictures` on "
              f"generated greenhouses of {PLANTS_PER_ROBOT} plants per robot (teams half UGVs, "
              "a third mobile manipulators, the rest arms)"
              + ("" if ctx.quick else ", then the 1,000-plant greenhouse with its 32 robots")
              + ", one run at a time, every process on this machine. Per-robot rates are "
              "means over the robots of the plan's `stats.per_robot` (counts over each "
              "robot's search wall time); *in* counts what a robot's subscriptions took in "
              "(peers' elites, the broker's mission, control, proposal, plan); *elites/s* the "
              "elites messages alone, which the team's gossip budget bounds "
              "(`agents/robot/phase.py`: 8 messages and 128 kB a second for the whole team, "
              "so one robot of n sends at most one every n / 8 s). *startup*: mission "
              "published to every robot searching; *consensus*: proposal to the last "
              "acknowledgement; *peak RSS*: `VmHWM` of the largest robot process and of the "
              "broker. *messaging CPU*: (Zenoh threads' CPU + CPU in transport calls) / the "
              "process's CPU. *robot CPU*: a robot process's CPU seconds (mean), *build CPU*: "
              "of which building its agent (compiling the mission, stage 1, the population)."),
        columns=COLUMNS, rows=[_row(r) for r in recs], formats=FORMATS, targets=targets,
        data={"time_limit_s": limit, "teams": list(teams), "runs": recs, "slopes": slopes,
              "versus": vs},
        notes=[note, "The team against one process (`mrplan plan MISSION --time-limit L "
               "--seed S`, three agents) on the same mission and limit; robot ready: "
               "mission published to its first 'searching' (min-max, median over the "
               "robots), robot CPU: each robot process's CPU seconds; wall: the command's, "
               "to its end (the team's run draws its pictures):\n\n" + versus_table(vs),
               load_note(load0)],
    )


def main(argv: list[str] | None = None) -> int:
    """Standalone, writing nothing under benchmarks/: the team against one process on the
    issue's 1,000-plant mission (``--quick``: the 16-robot one) at each ``--limits``, the
    table and the three targets on standard output, the records as JSON to ``--json``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_dist_scale",
                                 description=main.__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--limits", type=float, nargs="+", default=[10.0, 30.0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None, help="write the records here")
    a = ap.parse_args(argv)
    ctx = Context(quick=a.quick, seed=a.seed)
    n, plants, robots = ((16, 3 * 16, team(16)) if a.quick
                         else (sum(BIG[1].values()), BIG[0], BIG[1]))
    vs = []
    with tempfile.TemporaryDirectory(prefix="mrplan-bench-dscale-") as tmp:
        tmpd = Path(tmp)
        name = f"dscale-{plants}-{n}"
        mission = _mission(plants, robots, ctx.seed if a.quick else BIG_SEED, name)
        mf = tmpd / f"{name}.json"
        mf.write_text(json.dumps(mission), encoding="utf-8")
        for limit in a.limits:
            log(f"  mrplan run, {n} robot processes, {plants} plants, --time-limit {limit:g}, "
                f"{load_text()}")
            plan, wall = _team_run(ctx, tmpd, mf, name, limit, pictures=True)
            rec = versus(mission, plants, mf, plan, wall, limit, ctx.seed, tmpd)
            rec["load_after"] = load_text()
            vs.append(rec)
            log(f"  {load_text()}")
    print(versus_table(vs))
    for t in versus_targets(vs, BIG[0]):
        print(f"{t.word}: {t.what}: {t.value}")
    if a.json:
        Path(a.json).write_text(json.dumps(vs, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
