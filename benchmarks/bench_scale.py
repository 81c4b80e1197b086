"""Scaling benchmarks (issues 5 and 13): generated greenhouses from 100 plants / 4 robots to
5,000 plants / 64 robots, and the distributed runtime with 1, 2 and 4 robot processes.

Sections (``python -m benchmarks.run --only scaling distributed_scaling``):

- ``scaling``: per size a fresh process (``benchmarks.child``) that times the compile,
  stage 1 and the first plan (``solve_greedy``: the list-schedule construction), its gap to
  the makespan lower bound and its validity, then (up to a size) runs the CBM (3 agents) for
  a fixed wall time; the process's peak resident memory (``VmHWM``) is the size's peak
  memory, and a log-log fit of first-plan time against the actions gives the exponent.
- ``distributed_scaling``: ``mrplan run`` with 1, 2 and 4 robot processes on equal wall time,
  and ``mrplan run`` against the one-process coalition (``mrplan plan --agents 3``) on
  greenhouse setup 4.

This module must not import ``benchmarks.run`` (which imports it; see ``bench_cbm``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from .bench_exact import (
    WORKERS,
    at,
    cbm_hard,
    generated_spec,
    load_note,
    pct,
    run_jobs,
    team,
    team_text,
)
from .common import (
    ROOT,
    Context,
    Section,
    Target,
    benchmark,
    load_average,
    load_results,
    log,
    plots_dir,
    save_plot,
)

SIZES = ((100, 4), (500, 16), (1000, 32), (2000, 48), (5000, 64))
#: the CBM runs after the first plan up to this many plants (above: the first plan only)
CBM_UP_TO = {True: 1000, False: 2000}


@benchmark("scaling")
def bench_scaling(ctx: Context) -> Section:
    """Time to the first plan, its gap to the lower bound, the CBM after it, peak memory."""
    load0 = load_average()
    limit = 5.0 if ctx.quick else 60.0
    #: a run is killed this long after its start (a CBM cycle in flight is not interrupted)
    cap = 30.0 if ctx.quick else 180.0
    marks = sorted({t for t in (5.0, 10.0, 30.0, 60.0) if t <= limit})
    recs = _scaling_runs(ctx, limit, cap)
    data = [_scaling_record(plants, robots, r, marks) for (plants, robots), r in zip(SIZES, recs)]
    fit = _loglog_exponent([(d["actions"], d["first_plan_cpu_s"]) for d in data])
    cols, fm = _scaling_columns(marks)
    sec = Section(
        title="Scaling on generated greenhouses",
        text=_scaling_text(ctx, limit), columns=cols,
        rows=[_scaling_row(d, marks) for d in data], formats=fm,
        targets=_scaling_targets(data, fit),
        data={"time_limit_s": limit, "marks_s": marks, "seed": ctx.seed, "sizes": data,
              "loglog_exponent": fit, "cap_s": cap},
        notes=[load_note(load0)],
    )
    _scaling_plot(sec, data, limit, cap)
    return sec


def _scaling_runs(ctx: Context, limit: float, cap: float) -> list[dict[str, Any]]:
    """One child process per size (the largest first), results in ``SIZES`` order."""
    jobs = []
    for plants, robots in SIZES:
        spec = {**generated_spec(plants, team(robots), ctx.seed), "solver": "cbm",
                "seconds": limit, "seed": ctx.seed, "agents": 3, "greedy_first": True,
                "greedy_only": plants > CBM_UP_TO[ctx.quick]}
        # the first plan's own timing comes first (up to minutes on a shared machine)
        jobs.append((f"scaling {plants} plants / {robots} robots", spec,
                     600.0 if spec["greedy_only"] else max(cbm_hard(limit), cap) + 300.0))
    order = sorted(range(len(jobs)), key=lambda i: -SIZES[i][0])  # the largest first
    done = run_jobs([jobs[i] for i in order])
    recs: list[dict[str, Any]] = [{}] * len(jobs)
    for i, r in zip(order, done):
        recs[i] = r
    return recs


def _scaling_row(d: dict[str, Any], marks: list[float]) -> list[Any]:
    return ([d["plants"], d["robots"], team_text(team(d["robots"])), d["actions"], d["chosen"],
             d["compile_s"], d["stage1_s"], d["first_plan_s"], d["first_plan_cpu_s"],
             d["greedy_makespan_s"],
             d["lower_bound_s"], d["gap_pct"], d["idle_robots"],
             {True: "yes", False: "NO", None: "—"}[d["valid"]], d["cbm_first_plan_s"]]
            + [d["cbm_score_at"].get(f"{t:g}") for t in marks]
            + [d["greedy_score"], d["cbm_vs_greedy_pct"], d["score_bound"],
               pct(d["greedy_score"], d["score_bound"]), pct(d["cbm_end_score"], d["score_bound"]),
               d["gap_closed_pct"], d["split_bound"], pct(d["cbm_end_score"], d["split_bound"]),
               d["evals_full_per_s"], d["evals_incremental_per_s"],
               d["rss_peak_mb"]])


def _scaling_columns(marks: list[float]) -> tuple[list[str], dict[str, str]]:
    cols = ["plants", "robots", "team", "actions", "chosen", "compile (s)", "stage 1 (s)",
            "first plan (s)", "first plan CPU (s)", "makespan (s)", "lower bound (s)", "gap (%)", "idle robots",
            "valid", "CBM first plan (s)"] + [f"CBM score @{t:g} s" for t in marks] + [
            "first plan score", "CBM vs first plan (%)", "score bound",
            "first plan gap to score bound (%)", "CBM gap to score bound (%)",
            "gap closed by the CBM (%)", "score bound over all ways",
            "CBM gap to it (%)", "evals/s full", "evals/s incremental",
            "peak RSS (MB)"]
    fm = {"compile (s)": ".2f", "stage 1 (s)": ".2f", "first plan (s)": ".2f",
          "first plan CPU (s)": ".2f",
          "makespan (s)": ".0f", "lower bound (s)": ".0f", "gap (%)": ".1f",
          "CBM first plan (s)": ".1f", "first plan score": ".4f",
          "CBM vs first plan (%)": "+.1f", "peak RSS (MB)": ".0f", "score bound": ".4f",
          "first plan gap to score bound (%)": ".1f", "CBM gap to score bound (%)": ".1f",
          "gap closed by the CBM (%)": ".1f", "score bound over all ways": ".4f",
          "CBM gap to it (%)": ".1f", "evals/s full": ",.0f",
          "evals/s incremental": ",.0f"}
    fm.update({f"CBM score @{t:g} s": ".4f" for t in marks})
    return cols, fm


def _scaling_targets(data: list[dict[str, Any]], fit: float | None) -> list[Target]:
    by = {d["plants"]: d for d in data}
    return [
        _time_target(by.get(1000), 5.0, "1,000 plants / 32 robots"),
        _time_target(by.get(5000), 60.0, "5,000 plants / 64 robots"),
        Target("log-log exponent of the first plan's CPU time against the actions <= 1.3",
               "—" if fit is None else f"{fit:.2f}", None if fit is None else fit <= 1.3),
        Target("every first plan valid (independent validator) and no robot idle",
               f"{sum(1 for d in data if d['valid'] and d['idle_robots'] == 0)}/{len(data)}",
               all(d["valid"] and d["idle_robots"] == 0 for d in data)),
    ]


def _scaling_text(ctx: Context, limit: float) -> str:
    return (
        "Generated greenhouses (`generate_greenhouse(plants, ceil(plants / 4), team, "
        f"seed={ctx.seed})`, 7 actions per plant; teams half UGVs, a third mobile "
        "manipulators, the rest stationary arms, 4 to 64 robots). One fresh process per size, "
        "two at a time on the 2 cores (single-threaded). *first plan*: `mrplan plan "
        "--solver greedy` without its imports: compile the mission, stage 1 (`decompose`, "
        "mu = 10, k = 5) and the first plan of each root alternative (`greedy.first_plan`: "
        "the list schedule of `agents/search/construct.py`; best insertion too below 150 "
        "actions); *stage 1*: median of 3 runs; *chosen*: actions in the plan. *lower "
        "bound*: `mission.bounds.lower_bound` of the chosen actions (critical path at the "
        "shortest durations; per robot type the work only it can do over its robots), "
        "*gap*: (makespan - bound) / bound. *valid*: the independent validator "
        "(`tests/validator.py`) on the plan; *idle robots*: robots without an action. "
        f"Then the CBM (`solve`, 3 agents) for {limit:g} s (sizes up to "
        f"{CBM_UP_TO[ctx.quick]:,} plants): *CBM first plan* in seconds from the start of "
        "its run (compile, stage 1 and its seeds included), *score* `Evaluator.score` of "
        "its best at that time (lower is better), *CBM vs first plan* its best at the end "
        "against the first plan's score. *peak RSS*: the process's peak resident memory "
        "(`VmHWM`). *score bound*: `Evaluator.score` of the makespan bound and a cost bound "
        "(each chosen action at its cheapest robot, travel ignored: loose where travel costs), "
        "*gap to score bound* of the first plan and of the CBM's best at the end, *gap closed*: "
        "(first - CBM) / (first - bound). *score bound over all ways*: "
        "`mission.bounds.split_bound`, below the score of every plan of every choice of "
        "ways (the tree's choices relaxed, per set of robots the work only it can do with "
        "a valid share of the arrival drives, each way's critical path, cost at the "
        "cheapest robots; solved through its Lagrangian dual), *CBM gap to it*: the CBM's "
        "best at the end against it. *evals/s*: evaluations of the first plan per CPU "
        "second, in full (`Evaluator.evaluate`) and incremental "
        "(`mission.schedule.IncrementalEvaluator`: a random action relocated to another robot "
        "at its place in time, as the granular operators try moves). *first plan CPU*: the process's CPU seconds for the same work (the wall "
        "clock on an unshared core); the time targets and the exponent (the slope of a "
        "least-squares line through (log actions, log first-plan CPU seconds)) are checked on "
        "it, as the builder's throughput is, because the machine is shared"
        + (f"; `--quick`: CBM for {limit:g} s." if ctx.quick else ".")
    )


def _scaling_record(plants: int, robots: int, r: dict[str, Any], marks: list[float]
                    ) -> dict[str, Any]:
    hist = r.get("history") or []
    first = first_cpu = None
    if r.get("compile_s") is not None and r.get("greedy_s") is not None:
        first = float(r["compile_s"]) + float(r["greedy_s"])
    if r.get("compile_cpu_s") is not None and r.get("greedy_cpu_s") is not None:
        first_cpu = float(r["compile_cpu_s"]) + float(r["greedy_cpu_s"])
    end = hist[-1][3] if hist else None
    gap = r.get("greedy_gap")
    return {
        "plants": plants, "robots": robots, "team": team(robots),
        "actions": r.get("n_actions"), "nodes": r.get("n_nodes"),
        "chosen": r.get("greedy_chosen"), "compile_s": r.get("compile_s"),
        "stage1_s": r.get("stage1_s"), "greedy_s": r.get("greedy_s"),
        "greedy_cpu_s": r.get("greedy_cpu_s"), "first_plan_s": first,
        "first_plan_cpu_s": first_cpu,
        "greedy_makespan_s": r.get("greedy_makespan_s"),
        "greedy_cost_kj": r.get("greedy_cost_kj"), "greedy_score": r.get("greedy_score"),
        "lower_bound_s": r.get("lower_bound_s"), "critical_path_s": r.get("critical_path_s"),
        "type_bounds_s": r.get("type_bounds_s"),
        "gap_pct": None if gap is None else 100.0 * gap, "idle_robots": r.get("idle_robots"),
        "valid": r.get("greedy_valid"),
        "cbm_first_plan_s": hist[0][0] if hist else None,
        "cbm_score_at": {f"{t:g}": _score_at(hist, t) for t in marks},
        "cbm_end_score": end, "cbm_vs_greedy_pct": pct(end, r.get("greedy_score")),
        "evaluations": r.get("evaluations"), "rss_peak_mb": r.get("rss_peak_mb"),
        "score_bound": r.get("score_bound"), "cost_bound_kj": r.get("cost_bound_kj"),
        "gap_closed_pct": _closed(r.get("greedy_score"), end, r.get("score_bound")),
        "split_bound": r.get("split_bound"),
        "split_bound_makespan_s": r.get("split_bound_makespan_s"),
        "split_bound_cost_kj": r.get("split_bound_cost_kj"),
        "split_bound_cpu_s": r.get("split_bound_cpu_s"),
        "evals_full_per_s": r.get("evals_full_per_s"),
        "evals_incremental_per_s": r.get("evals_incremental_per_s"),
        "incremental_touched": r.get("incremental_touched"),
        "incremental_skipped": r.get("incremental_skipped"),
        "rss_after_greedy_mb": r.get("rss_after_greedy_mb"),
        "base_rss_mb": r.get("base_rss_mb"), "killed": bool(r.get("killed")),
        "status": r.get("status"),
        "history": [[round(x, 6) for x in h] for h in hist[:400]], "wall_s": r.get("wall_s"),
    }


def _closed(first: Any, end: Any, bound: Any) -> float | None:
    """How much of the first plan's gap to the score bound the CBM closed (%)."""
    if first is None or end is None or bound is None or first - bound <= 0:
        return None
    return 100.0 * (first - end) / (first - bound)


def _score_at(hist: list[Any], t: float) -> float | None:
    h = at(hist, t)
    return None if h is None else h[3]


def _loglog_exponent(points: list[tuple[Any, Any]]) -> float | None:
    """Slope of the least-squares line through (log x, log y) (None below two points)."""
    import math

    pts = [(math.log(x), math.log(y)) for x, y in points if x and y and x > 0 and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return None if sxx == 0 else sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx


def _time_target(d: dict[str, Any] | None, limit: float, what: str) -> Target:
    """Checked on CPU seconds (the wall clock on an unshared core), as the builder's rate."""
    t = None if d is None else d.get("first_plan_cpu_s")
    wall = None if d is None else d.get("first_plan_s")
    return Target(f"first valid plan on {what} in <= {limit:g} s of CPU (compile and stage 1 "
                  "included)", "—" if t is None else f"{t:.2f} s (wall clock {wall or 0.0:.2f} s)",
                  None if t is None else bool(t <= limit and d is not None and d["valid"]))


def _scaling_plot(sec: Section, data: list[dict[str, Any]], limit: float, cap: float
                  ) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.2), dpi=110,
                                  gridspec_kw={"width_ratios": [1.6, 1]})
    colours = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f"]
    for d, col in zip(data, colours):
        lab = f"{d['plants']} plants, {d['robots']} robots"
        h = d["history"]
        if h:
            ts = [x[0] for x in h] + [max(limit, d.get("wall_s") or 0.0, h[-1][0])]
            ys = [x[3] for x in h] + [h[-1][3]]
            ax.step(ts, ys, where="post", color=col, label=f"{lab}: CBM")
            ax.plot(ts[:1], ys[:1], "o", ms=4, color=col)
        else:
            ax.plot([], [], color=col, label=f"{lab}: CBM (no plan in {cap:g} s)")
        if d.get("greedy_score") is not None:
            ax.axhline(d["greedy_score"], color=col, ls=":", lw=1.0)
    ax.plot([], [], color="#555", ls=":", label="greedy plan (dotted, same colour)")
    right = max([limit] + [max(d["history"][-1][0], d.get("wall_s") or 0.0)
                           for d in data if d["history"]])
    ax.set_xlim(0, right * 1.05)
    if right > limit:
        ax.axvline(limit, color="#999", lw=0.8, ls="--")
    ax.set_xlabel("seconds from the start of the CBM run (dashed: the limit)")
    ax.set_ylabel("score (lower is better)")
    ax.grid(color="#e6e6e6", lw=0.6)
    ax.legend(fontsize=7.5, frameon=False)
    ax.set_title("Quality against time (3 agents, one thread)", fontsize=10)
    pts = [(d["actions"], d["stage1_s"]) for d in data if d.get("actions") and d.get("stage1_s")]
    if pts:
        ax2.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color="#4e79a7",
                 label="stage 1")
        gp = [(d["actions"], d["first_plan_s"]) for d in data
              if d.get("actions") and d.get("first_plan_s")]
        ax2.plot([p[0] for p in gp], [p[1] for p in gp], "s--", color="#f28e2b",
                 label="first plan (compile + stage 1 + construction)")
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax2.set_xticks([p[0] for p in pts], [f"{p[0]:,}" for p in pts])
        ax2.minorticks_off()
    ax2.set_xlabel("actions in the mission")
    ax2.set_ylabel("seconds")
    ax2.grid(color="#e6e6e6", lw=0.6, which="both")
    ax2.legend(fontsize=8, frameon=False)
    ax2.set_title("Stage 1 and first plan against mission size", fontsize=10)
    save_plot(fig, plots_dir() / "scaling.png", sec)


# =========================================================================== distributed

#: robot processes -> team of the generated 20-plant greenhouse they plan
DIST_TEAMS = {1: {"mobile_manipulator": 1}, 2: {"mobile_manipulator": 2},
              4: {"ugv": 1, "mobile_manipulator": 2, "stationary_manipulator": 1}}
DIST_PLANTS = 20


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "mrplan", *args]


def _run_cli(argv: list[str], out: Path, timeout: float) -> tuple[dict[str, Any] | None, float, str]:
    """Run an ``mrplan`` command; (plan dict or None, wall seconds, stderr tail)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    t = time.perf_counter()
    try:
        proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=timeout, check=False)
        tail = (proc.stderr or "").strip()[-1200:]
        rc = proc.returncode
    except subprocess.TimeoutExpired as exc:
        tail = f"timed out after {timeout:g} s: {str(exc.stderr or '')[-600:]}"
        rc = -1
    wall = time.perf_counter() - t
    if rc != 0 or not out.exists():
        log(f"  {' '.join(argv[3:6])}: failed (rc {rc}): {tail[-400:]}")
        return None, wall, tail
    return json.loads(out.read_text(encoding="utf-8")), wall, tail


def _score(mission: dict[str, Any] | str, setup: int | None, mk: float, c: float) -> float:
    from mission.problem import compile_mission
    from mission.schedule import Evaluator

    if isinstance(mission, str):
        from scenarios import resolve

        mission, _ = resolve(mission, setup)
    return Evaluator(compile_mission(mission)).score(mk, c)


def _dist_record(label: str, kind: str, plan: dict[str, Any] | None, wall: float,
                 mission: dict[str, Any] | str, setup: int | None, seed: int, limit: float,
                 processes: int, team_s: str) -> dict[str, Any]:
    rec: dict[str, Any] = {"run": label, "mode": kind, "processes": processes, "team": team_s,
                           "seed": seed, "time_limit_s": limit, "command_wall_s": round(wall, 2),
                           "ok": plan is not None}
    if plan is None:
        return rec
    st = plan.get("stats") or {}
    mk, c = float(plan["makespan_s"]), float(plan["cost_kj"])
    rec.update(makespan_s=mk, cost_kj=c, score=_score(mission, setup, mk, c),
               evaluations=st.get("evaluations"), wall_s=st.get("wall_s"),
               planning_s=st.get("planning_s"), startup_s=st.get("startup_s"),
               messages_total=st.get("messages_total"), bytes=st.get("bytes"),
               elites=st.get("messages"), end=st.get("end"))
    search_s = st.get("planning_s") or st.get("wall_s")
    if st.get("evaluations") and search_s:
        rec["evaluations_per_s"] = st["evaluations"] / search_s
    per = st.get("per_robot") or {}
    if per:
        keep = ("msgs_out_per_s", "bytes_out_per_s", "msgs_in_per_s", "bytes_in_per_s",
                "messaging_cpu_share", "messaging_share", "process_cpu_s", "search_s",
                "transport_s", "receive_s", "zenoh_threads_cpu_s", "evaluations", "iterations")
        rec["per_robot"] = {r: {k: v.get(k) for k in keep} for r, v in per.items()}

        def span(key: str, scale: float = 1.0) -> tuple[float, float, float] | None:
            xs = [float(v[key]) * scale for v in per.values() if v.get(key) is not None]
            return (sum(xs) / len(xs), min(xs), max(xs)) if xs else None

        rec["msgs_out_per_s"] = span("msgs_out_per_s")
        rec["kb_out_per_s"] = span("bytes_out_per_s", 1e-3)
        rec["msgs_in_per_s"] = span("msgs_in_per_s")
        rec["kb_in_per_s"] = span("bytes_in_per_s", 1e-3)
        rec["messaging_cpu_share"] = span("messaging_cpu_share")
        cpu = [float(v["process_cpu_s"]) for v in per.values() if v.get("process_cpu_s")]
        if cpu and search_s:
            rec["robot_cpu_share"] = sum(cpu) / len(cpu) / search_s
    return rec


def _span_text(s: Any, spec: str, pct_: bool = False) -> str | None:
    if not s:
        return None
    k = 100.0 if pct_ else 1.0
    mean, lo, hi = (x * k for x in s)
    unit = " %" if pct_ else ""
    if abs(hi - lo) < 10 ** -6:
        return f"{format(mean, spec)}{unit}"
    return f"{format(mean, spec)}{unit} ({format(lo, spec)}–{format(hi, spec)})"


@benchmark("distributed_scaling")
def bench_distributed_scaling(ctx: Context) -> Section:
    """`mrplan run` with 1, 2 and 4 robot processes; distributed against one process on setup 4."""
    title = "Distributed runtime: 1, 2 and 4 robot processes"
    if ctx.quick:
        return _dist_quick(title)
    load0 = load_average()
    limit = 20.0
    seeds = (ctx.seed, ctx.seed + 1)
    recs = _dist_runs(ctx, limit, seeds)
    rows = [_dist_row(r) for r in recs]
    notes = _dist_notes(recs, limit, load0)
    text = _dist_text(ctx, limit, seeds)
    return Section(
        title=title, text=text,
        columns=["mission", "mode", "robot processes", "team", "seed", "makespan (s)",
                 "cost (kJ)", "score", "evaluations", "evaluations/s", "msg/s out per robot",
                 "kB/s out per robot", "msg/s in per robot", "kB/s in per robot",
                 "messaging CPU", "robot CPU share", "command wall (s)"],
        rows=rows,
        formats={"makespan (s)": ".1f", "cost (kJ)": ".2f", "score": ".4f",
                 "evaluations/s": ",.0f", "robot CPU share": ".0%", "command wall (s)": ".1f"},
        data={"time_limit_s": limit, "seeds": list(seeds), "plants": DIST_PLANTS,
              "teams": {str(k): v for k, v in DIST_TEAMS.items()}, "runs": recs},
        notes=notes,
    )


def _dist_quick(title: str) -> Section:
    """``--quick``: the last full run's section if there is one (the runtime is not run)."""
    prev = (load_results().get("sections") or {}).get("distributed_scaling") or {}
    if prev and not prev.get("quick") and prev.get("rows"):
        ran = prev.get("ran") or {}
        return Section(
            title=title,
            text=(prev.get("text") or "") + f"\n\n*`--quick` does not run the distributed "
                 f"runtime: these numbers are from the last full run "
                 f"(`{prev.get('command')}`, {ran.get('date')}, `{ran.get('commit')}`).*",
            columns=prev.get("columns") or [], rows=prev.get("rows") or [],
            formats=prev.get("formats") or {},
            targets=[Target(t["what"], t["value"], t["passed"])
                     for t in prev.get("targets") or []],
            data={**(prev.get("data") or {}), "reused_from": ran},
            plots=list(prev.get("plots") or []), notes=list(prev.get("notes") or []))
    return Section(title=title, text="Not run with `--quick` (about 3 minutes of "
                   "`mrplan run`; `python -m benchmarks.run --only distributed_scaling`).")


def _dist_runs(ctx: Context, limit: float, seeds: tuple[int, int]) -> list[dict[str, Any]]:
    """1, 2 and 4 robot processes, then setup 4 distributed and in one process."""
    from scenarios.greenhouse import generate_greenhouse

    recs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="mrplan-bench-dist-") as tmp:
        tmpd = Path(tmp)
        # 1, 2, 4 robot processes, one at a time (each run uses both cores)
        for n, robots in DIST_TEAMS.items():
            mission = generate_greenhouse(DIST_PLANTS, 5, robots, ctx.seed)
            mission["name"] = f"bench-dist-{n}"
            mf = tmpd / f"mission-{n}.json"
            mf.write_text(json.dumps(mission), encoding="utf-8")
            out = tmpd / f"run-{n}.json"
            log(f"  mrplan run, {n} robot process(es)")
            plan, wall, _ = _run_cli(_cli("run", str(mf), "--time-limit", f"{limit:g}", "--seed",
                                          str(ctx.seed), "--out", str(out), "--no-pictures",
                                          "--logs", str(tmpd / f"logs-{n}")), out, limit + 180)
            recs.append(_dist_record(f"generated {DIST_PLANTS} plants", "mrplan run", plan, wall,
                                     mission, None, ctx.seed, limit, n, team_text(robots)))
        # setup 4: distributed (one at a time) ...
        for s in seeds:
            out = tmpd / f"gh4-run-{s}.json"
            log(f"  mrplan run greenhouse --setup 4, seed {s}")
            plan, wall, _ = _run_cli(_cli("run", "greenhouse", "--setup", "4", "--time-limit",
                                          f"{limit:g}", "--seed", str(s), "--out", str(out),
                                          "--no-pictures", "--logs", str(tmpd / f"logs-gh4-{s}")),
                                     out, limit + 180)
            recs.append(_dist_record("greenhouse setup 4", "mrplan run", plan, wall, "greenhouse",
                                     4, s, limit, 3, "1 ugv + 1 mm + 1 arm"))

        # ... and the one-process coalition, two at a time (each one thread)
        def plan_one(s: int) -> dict[str, Any]:
            out = tmpd / f"gh4-plan-{s}.json"
            plan, wall, _ = _run_cli(_cli("plan", "greenhouse", "--setup", "4", "--agents", "3",
                                          "--time-limit", f"{limit:g}", "--seed", str(s),
                                          "--out", str(out)), out, limit + 180)
            return _dist_record("greenhouse setup 4", "mrplan plan --agents 3", plan, wall,
                                "greenhouse", 4, s, limit, 0, "1 ugv + 1 mm + 1 arm")

        log("  mrplan plan greenhouse --setup 4 --agents 3, two seeds side by side")
        with ThreadPoolExecutor(max_workers=WORKERS) as pool:
            recs += list(pool.map(plan_one, seeds))
    return recs


def _dist_row(r: dict[str, Any]) -> list[Any]:
    procs = str(r["processes"]) if r["processes"] else "none (one process, 3 agents)"
    return [r["run"], r["mode"], procs, r["team"], r["seed"],
            r.get("makespan_s"), r.get("cost_kj"), r.get("score"), r.get("evaluations"),
            r.get("evaluations_per_s"), _span_text(r.get("msgs_out_per_s"), ".2f"),
            _span_text(r.get("kb_out_per_s"), ".2f"),
            _span_text(r.get("msgs_in_per_s"), ".2f"),
            _span_text(r.get("kb_in_per_s"), ".2f"),
            _span_text(r.get("messaging_cpu_share"), ".1f", True),
            r.get("robot_cpu_share"), r.get("command_wall_s")]


def _dist_notes(recs: list[dict[str, Any]], limit: float, load0: list[float]) -> list[str]:
    dist4 = [r for r in recs if r["run"] == "greenhouse setup 4" and r["mode"] == "mrplan run"
             and r.get("score") is not None]
    one4 = [r for r in recs if r["mode"].startswith("mrplan plan") and r.get("score") is not None]
    notes = []
    if dist4 and one4:
        md, mo = (sum(r["score"] for r in dist4) / len(dist4),
                  sum(r["score"] for r in one4) / len(one4))
        wins = sum(1 for a in dist4 for b in one4 if a["seed"] == b["seed"]
                   and a["score"] < b["score"])
        notes.append(
            f"Setup 4, {limit:g} s: distributed mean score {md:.4f} against the one-process "
            f"coalition's {mo:.4f} ({pct(md, mo):+.1f} %); better on {wins} of "
            f"{min(len(dist4), len(one4))} seed(s). The docs' 5-seed runs show the spread "
            "between seeds is of the same size, so one or two seeds do not rank them.")
    notes += [
        "**2 cores**: the 1-, 2- and 4-process runs put N robot processes, the broker and the "
        "launcher on 2 cores, so 4 robot processes get about half a core each; the "
        "one-process coalition runs its 3 agents in turn on one thread (two such runs side "
        "by side). *robot CPU share*: a robot process's CPU time over the planning time, "
        "mean over the robots.",
        load_note(load0),
    ]
    return notes


def _dist_text(ctx: Context, limit: float, seeds: tuple[int, int]) -> str:
    return (
        f"`mrplan run MISSION --time-limit {limit:g} --seed S --out F --no-pictures` (one OS "
        "process per robot, Zenoh on loopback, the broker ending planning and reaching "
        "consensus) on generated 20-plant greenhouses "
        f"(`generate_greenhouse({DIST_PLANTS}, 5, team, seed={ctx.seed})`) whose teams have "
        "1, 2 and 4 robots, so 1, 2 and 4 robot processes (the mission grows its team with "
        "the processes, so their qualities are of different missions); then greenhouse "
        f"setup 4 (3 robots) with `mrplan run` against `mrplan plan --agents 3` (one process, "
        f"3 agents) at the same `--time-limit {limit:g}` (both count from the end of "
        f"initialisation), seeds {', '.join(map(str, seeds))}. Every distributed run is run "
        "alone; the two one-process runs side by side. Per-robot figures are from the plan's "
        "`stats.per_robot`: mean (min–max) over the robots; *msg/s*, *kB/s* out and in; "
        "*messaging CPU*: `messaging_cpu_share` = (Zenoh threads' CPU + transport calls) / "
        "the process's CPU. *evaluations/s*: all agents' evaluations over the planning time. "
        "*command wall*: the whole command (start-up, planning, consensus, shutdown). "
        "*score*: `Evaluator.score` (0.5/0.5; lower is better)."
    )
