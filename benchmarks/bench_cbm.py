"""Benchmark sections of the CBM search (issue "CBM search", item 6 and "What must show"; issue
"Resources", the holders' cost), and the runner that ``benchmarks.paper`` shares with them.

Sections (``python -m benchmarks.run --only cbm_quality cbm_vs_greedy holders_cost``):

- ``cbm_quality``: per greenhouse setup 1-5, for 1 and for 3 agents, one run of 60 s (``--quick``:
  10 s) recording the coalition's best as it improved; best makespan and cost at 10, 30 and 60 s
  read off that history, and evaluations per second.
- ``cbm_vs_greedy``: the issue's checks against the greedy planner as targets.
- ``holders_cost``: what the four-holder rule costs per setup (with against without); the
  numbers of the last ``python -m benchmarks.paper`` are reused when results.json has them.

A run's time limit here counts the whole ``solve`` (stage 1, seeding the populations and the
search), so that a "60 s run" is 60 s of wall time and the history's times read the same way.
This module must not import ``benchmarks.run`` (which imports it): that module is ``__main__``
under ``python -m benchmarks.run`` and a second copy would register its sections twice.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from .common import (
    Context,
    Section,
    Target,
    benchmark,
    load_results,
    log,
    plots_dir,
    robots_text,
    save_plot,
    validator,
)
from .records import at, mark_columns

SETUPS = (1, 2, 3, 4, 5)
#: the paper's findings quoted in the tables
PAPER_SLOWER = 0.57  # setup 1 takes 57 % longer than setup 2
PAPER_COSTLIER = 16.0  # setup 2 costs 16 times setup 1


# --------------------------------------------------------------------------- helpers


class Deadline:
    """Stop once ``seconds`` of wall time have passed since this object was made (before
    ``solve`` is called): the limit covers stage 1 and the seeding of the populations too."""

    def __init__(self, seconds: float) -> None:
        self.seconds = float(seconds)
        self.t0 = time.perf_counter()

    def __call__(self, best_score: float) -> bool:
        return time.perf_counter() - self.t0 >= self.seconds


def weights_text(mission: dict[str, Any]) -> str:
    c = mission["criteria"]
    return f"{c['makespan']:g}/{c['cost']:g}"


def greenhouse(setup: int, holders: bool = True, all_mobile: bool = False) -> dict[str, Any]:
    """The mission of a setup; ``all_mobile`` keeps only its mobile manipulators, so that
    every plant must take the mobile branch (the planner prunes what nobody present can do)."""
    from scenarios.greenhouse import build_greenhouse

    mission = build_greenhouse(setup, holders=holders)
    if all_mobile:
        mission["robots"] = [r for r in mission["robots"]
                             if r["type"] == "mobile_manipulator"]
        if not mission["robots"]:
            raise ValueError(f"setup {setup} has no mobile manipulator")
        mission["all_mobile"] = True
    return mission


def branch_counts(plan: dict[str, Any]) -> tuple[int, int]:
    """Plants whose XOR took the stationary / the mobile child."""
    st = mo = 0
    for kids in plan["branches"].values():
        for kid in kids:
            if kid.startswith("stationary("):
                st += 1
            elif kid.startswith("mobile("):
                mo += 1
    return st, mo


def ws_peak(problem: Any, plan: dict[str, Any]) -> int:
    """Most plants standing in the workspace at once (a delivery's finish to its return's
    start), the same count as the occupancy picture."""
    from mission.plots import occupancy

    if "ws" not in problem.loc_names:
        return 0
    return max(n for _, n in occupancy(problem, plan, "ws"))


def quality_at(history: Sequence[Sequence[float]], t: float) -> tuple[float, float] | None:
    """(makespan, cost) of the last history entry at or before ``t`` seconds."""
    h = at(history, t)
    return None if h is None else (float(h[1]), float(h[2]))


def summarise(mission: dict[str, Any], problem: Any, res: Any, wall: float, cpu: float
              ) -> dict[str, Any]:
    """The numbers of one run that the tables show (json-ready)."""
    rec: dict[str, Any] = {
        "setup": mission.get("setup"), "robots": robots_text(mission["robots"]),
        "criteria": weights_text(mission), "solver": res.solver, "feasible": res.feasible,
        "wall_s": round(wall, 3), "cpu_share": round(cpu / wall, 3) if wall > 0 else None,
        "evaluations": res.stats.get("evaluations"), "iterations": res.stats.get("iterations"),
        "agents": res.stats.get("agents"),
    }
    if res.stats.get("evaluations") is not None and wall > 0:
        rec["evaluations_per_s"] = round(res.stats["evaluations"] / wall, 1)
        if cpu > 0:
            rec["evaluations_per_cpu_s"] = round(res.stats["evaluations"] / cpu, 1)
    if not res.feasible:
        return rec
    plan = res.plan()
    st, mo = branch_counts(plan)
    v = validator()
    violations = v.check_plan(mission, plan) if v is not None else None
    rec.update(
        makespan_s=round(res.makespan, 3), cost_kj=round(res.cost, 4), stationary=st, mobile=mo,
        ws_peak=ws_peak(problem, plan),
        ws_claim_peak=(plan.get("resources") or {}).get("peak_occupancy", {}).get("ws"),
        history=[[round(t, 3), round(m, 3), round(c, 4)] for t, m, c in res.history],
        front=[[round(m, 3), round(c, 4)] for m, c in res.front],
        violations=None if violations is None else violations[:5],
        valid=None if violations is None else not violations,
    )
    return rec


#: runs of this process, (setup, holders, all_mobile, agents, seconds, seed) -> (record,
#: problem, plan); cbm_vs_greedy reuses cbm_quality's 3-agent runs
_RUNS: dict[tuple[Any, ...], tuple[dict[str, Any], Any, dict[str, Any] | None]] = {}


def run_cbm(setup: int, holders: bool, seconds: float, agents: int, seed: int,
            all_mobile: bool = False) -> tuple[dict[str, Any], Any, dict[str, Any] | None]:
    """One CBM run of ``seconds`` (whole solve) on a greenhouse setup: (record, problem, plan)."""
    from agents.search import solve
    from mission.problem import compile_mission

    key = (setup, holders, all_mobile, agents, float(seconds), seed)
    if key in _RUNS:
        return _RUNS[key]
    mission = greenhouse(setup, holders, all_mobile)
    stop = Deadline(seconds)  # made before stage 1: the limit covers the whole solve
    c0 = time.process_time()
    problem = compile_mission(mission)
    res = solve(problem, stop=stop, seed=seed, agents=agents)
    wall = time.perf_counter() - stop.t0
    rec = summarise(mission, problem, res, wall, time.process_time() - c0)
    rec.update(holders=holders, all_mobile=all_mobile, time_limit_s=seconds, seed=seed)
    out = (rec, problem, res.plan() if res.feasible else None)
    _RUNS[key] = out
    log(f"  cbm setup {setup}{' all-mobile' if all_mobile else ''} "
        f"{'with' if holders else 'without'} holders, {agents} agent(s), {seconds:g} s: "
        f"{rec.get('makespan_s', float('inf')):.1f} s, {rec.get('cost_kj', float('inf')):.2f} kJ, "
        f"{rec.get('stationary')}/{rec.get('mobile')}, {rec['evaluations']:,} evaluations")
    return out


def _warm_worker() -> None:
    """A pool worker compiles (or loads) every kernel before its first timed run, as the
    sequential runs of one process did once for all."""
    from agents.runtime import warm_all

    warm_all()


def _cbm_job(job: tuple[int, bool, float, int, int, bool]) -> tuple[dict[str, Any], Any]:
    rec, _, plan = run_cbm(*job)
    return rec, plan


def prefetch_cbm(jobs: Sequence[tuple[int, bool, float, int, int, bool]], workers: int = 2
                 ) -> None:
    """Run these CBM runs ``workers`` at a time, each in a process of its own, into the cache
    that ``run_cbm`` reads. Why: the runs are single-threaded and this machine has 2 cores,
    so two at a time halve the section's wall time without taking each other's core (the
    same as the job-shop and C-MDVRP sections)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from mission.problem import compile_mission

    todo = [j for j in jobs if (j[0], j[1], j[5], j[3], float(j[2]), j[4]) not in _RUNS]
    if not todo:
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=_warm_worker) as pool:
        for job, (rec, plan) in zip(todo, pool.map(_cbm_job, todo)):
            setup, holders, seconds, agents, seed, all_mobile = job
            problem = compile_mission(greenhouse(setup, holders, all_mobile))
            _RUNS[(setup, holders, all_mobile, agents, float(seconds), seed)] = (rec, problem, plan)
            log(f"  cbm setup {setup}, {agents} agent(s), {seconds:g} s: "
                f"{rec.get('makespan_s', float('inf')):.1f} s, "
                f"{rec.get('cost_kj', float('inf')):.2f} kJ (two at a time)")


def run_greedy(setup: int, holders: bool, all_mobile: bool = False
               ) -> tuple[dict[str, Any], Any, dict[str, Any] | None]:
    from agents.search.greedy import solve_greedy
    from mission.problem import compile_mission

    key = ("greedy", setup, holders, all_mobile)
    if key in _RUNS:
        return _RUNS[key]
    mission = greenhouse(setup, holders, all_mobile)
    c0 = time.process_time()
    t0 = time.perf_counter()
    problem = compile_mission(mission)
    res = solve_greedy(problem)
    wall = time.perf_counter() - t0
    rec = summarise(mission, problem, res, wall, time.process_time() - c0)
    rec.update(holders=holders, all_mobile=all_mobile)
    out = (rec, problem, res.plan() if res.feasible else None)
    _RUNS[key] = out
    return out


def mm_work_s(setup: int = 5) -> float:
    """The mobile manipulator's own work on all plants (1,260 s)."""
    from scenarios.greenhouse import back_of_envelope

    return float(back_of_envelope(greenhouse(setup))["mobile"]["mm_work_s"])


def _get(rec: dict[str, Any] | None, key: str) -> Any:
    return None if rec is None else rec.get(key)


def _pct(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return 100.0 * (a - b) / b


# --------------------------------------------------------------------------- cbm_quality


@benchmark("cbm_quality")
def bench_cbm_quality(ctx: Context) -> Section:
    """CBM quality against time on setups 1-5, 1 and 3 agents; evaluations per second."""
    limit = 10.0 if ctx.quick else 60.0
    marks = [t for t in (10.0, 30.0, 60.0) if t <= limit]
    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    prefetch_cbm([(s, True, limit, n, ctx.seed, False) for s in SETUPS for n in (1, 3)])
    for s in SETUPS:
        for n in (1, 3):
            rec, _, _ = run_cbm(s, True, limit, n, ctx.seed)
            at = {f"{t:g}": quality_at(rec.get("history", []), t) for t in marks}
            row: list[Any] = [s, rec["robots"], rec["criteria"], n]
            for t in marks:
                q = at[f"{t:g}"]
                row += [None if q is None else q[0], None if q is None else q[1]]
            hist = rec.get("history") or []
            row += [rec.get("makespan_s"), rec.get("cost_kj"),
                    f"{rec.get('stationary')}/{rec.get('mobile')}",
                    hist[0][0] if hist else None, rec["evaluations"],
                    rec.get("evaluations_per_s"), rec.get("evaluations_per_cpu_s"),
                    rec["wall_s"], rec["cpu_share"], rec.get("valid")]
            rows.append(row)
            data.append({**{k: v for k, v in rec.items() if k != "front"},
                         "at": {k: (None if q is None else {"makespan_s": q[0], "cost_kj": q[1]})
                                for k, q in at.items()}})
    mark_cols, fm = mark_columns(marks, ("makespan", ".1f"), ("cost", ".2f"))
    cols = ["setup", "robots", "weights m/c", "agents", *mark_cols]
    cols += ["end: makespan (s)", "end: cost (kJ)", "stationary/mobile", "first plan at (s)",
             "evaluations", "evaluations/s", "evaluations/CPU-s", "wall (s)", "CPU share",
             "valid"]
    fm.update({"end: makespan (s)": ".1f", "end: cost (kJ)": ".2f", "first plan at (s)": ".1f",
               "evaluations/s": ",.0f", "evaluations/CPU-s": ",.0f", "wall (s)": ".1f",
               "CPU share": ".0%"})
    checked = [d for d in data if d.get("valid") is not None]
    n_ok = sum(1 for d in checked if d["valid"])
    sec = Section(
        title="CBM quality against time",
        text=(
            f"`solve(build_greenhouse(N), ..., seed={ctx.seed}, agents=A)` (with the workspace's "
            f"4 holders), one run of {limit:g} s per setup and team size"
            + (" (`--quick`; the full run is 60 s and also reads 30 and 60 s)" if ctx.quick
               else "") + ", **two runs at a time** on the 2 cores, each in a process of its "
            "own with its kernels compiled before its clock starts. The time limit covers the whole solve (stage 1, seeding the "
            "populations of 50, the search). *makespan/cost @T s*: the coalition's best plan "
            "at T seconds from the start of the solve (the last entry of `Result.history` at "
            "or before T; — when none was there yet). *end*: the plan picked from the merged "
            "archive by the criteria weights when the run stopped. *evaluations/s*: schedule "
            "evaluations of all agents over the run's wall time (the agents take turns on one "
            "thread); *evaluations/CPU-s*: the same over the process's CPU time, the rate on an "
            "unshared core. *CPU share*: CPU time over wall time; below 100 % other work "
            "shared the core (see the load average above). *first plan at*: when the "
            "coalition had its first plan (stage 1 and seeding every agent's population; three "
            "agents seed three populations, so they start later). *valid*: "
            "`tests/validator.py` on the plan."
        ),
        columns=cols, rows=rows, formats=fm,
        targets=[Target("every plan of the 10 runs valid (independent validator)",
                        f"{n_ok}/{len(data)} valid" if checked else "validator unavailable",
                        (n_ok == len(data)) if checked else None)],
        data={"time_limit_s": limit, "marks_s": marks, "seed": ctx.seed, "runs": data},
    )
    _quality_plot(ctx, sec, data, limit)
    return sec


def _quality_plot(ctx: Context, sec: Section, data: list[dict[str, Any]], limit: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 5, figsize=(16, 5.6), dpi=110, sharex=True)
    for j, s in enumerate(SETUPS):
        for d in data:
            if d["setup"] != s or not d.get("history"):
                continue
            h = d["history"]
            ts = [x[0] for x in h] + [d["wall_s"]]
            colour = "#4e79a7" if d["agents"] == 1 else "#e15759"
            lab = f"{d['agents']} agent{'s' if d['agents'] > 1 else ''}"
            axes[0, j].step(ts, [x[1] for x in h] + [h[-1][1]], where="post", color=colour,
                            label=lab)
            axes[1, j].step(ts, [x[2] for x in h] + [h[-1][2]], where="post", color=colour,
                            label=lab)
        axes[0, j].set_title(f"setup {s} ({next(d['criteria'] for d in data if d['setup'] == s)})",
                             fontsize=10)
        axes[1, j].set_xlabel("time (s)")
        for ax in axes[:, j]:
            ax.grid(color="#e6e6e6", lw=0.6)
            ax.set_xlim(0, limit * 1.05)
    axes[0, 0].set_ylabel("makespan (s)")
    axes[1, 0].set_ylabel("cost (kJ)")
    axes[0, 0].legend(fontsize=8, frameon=False)
    fig.suptitle("Coalition's best plan over time (weights makespan/cost in brackets)",
                 fontsize=11)
    save_plot(fig, plots_dir() / "cbm-quality.png", sec)


# --------------------------------------------------------------------------- cbm_vs_greedy


@benchmark("cbm_vs_greedy")
def bench_cbm_vs_greedy(ctx: Context) -> Section:
    """The issue's checks of the CBM against the greedy planner on setups 1-5."""
    full = 10.0 if ctx.quick else 60.0
    reuse = all((s, True, False, 3, full, ctx.seed) in _RUNS for s in SETUPS)
    limit = full if reuse else (10.0 if ctx.quick else 30.0)
    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    for s in SETUPS:
        c, _, _ = run_cbm(s, True, limit, 3, ctx.seed)
        g, _, _ = run_greedy(s, True)
        dom = None
        if c.get("makespan_s") is not None and g.get("makespan_s") is not None:
            le = c["makespan_s"] <= g["makespan_s"] + 1e-6 and c["cost_kj"] <= g["cost_kj"] + 1e-9
            lt = c["makespan_s"] < g["makespan_s"] - 1e-6 or c["cost_kj"] < g["cost_kj"] - 1e-9
            dom = le and lt
        rows.append([s, c["robots"], c["criteria"], c.get("makespan_s"), g.get("makespan_s"),
                     _pct(c.get("makespan_s"), g.get("makespan_s")), c.get("cost_kj"),
                     g.get("cost_kj"), _pct(c.get("cost_kj"), g.get("cost_kj")), dom,
                     f"{c.get('stationary')}/{c.get('mobile')}",
                     f"{g.get('stationary')}/{g.get('mobile')}", c.get("valid"), g.get("valid")])
        data.append({"setup": s, "cbm": {k: v for k, v in c.items() if k != "history"},
                     "greedy": {k: v for k, v in g.items() if k not in ("history", "front")}})
    work = mm_work_s()
    d5, d3 = data[4], data[2]
    mk5, gmk5 = d5["cbm"].get("makespan_s"), d5["greedy"].get("makespan_s")
    c3, gc3 = d3["cbm"].get("cost_kj"), d3["greedy"].get("cost_kj")
    ok = [d["cbm"].get("valid") for d in data]
    targets = [
        Target("setup 5: CBM makespan strictly better than greedy's",
               f"{mk5:,.1f} s against {gmk5:,.1f} s" if mk5 and gmk5 else "no plan",
               bool(mk5 and gmk5 and mk5 < gmk5 - 1e-6)),
        Target(f"setup 5: CBM makespan below the mobile manipulator's own total work on all "
               f"plants ({work:,.0f} s)",
               f"{mk5:,.1f} s" if mk5 else "no plan", bool(mk5 and mk5 < work)),
        Target("setup 3: CBM cost at least as good as greedy's",
               f"{c3:.2f} kJ against {gc3:.2f} kJ" if c3 and gc3 else "no plan",
               bool(c3 and gc3 and c3 <= gc3 + 1e-9)),
        Target("every CBM plan valid (independent validator)",
               "validator unavailable" if None in ok else f"{sum(ok)}/{len(ok)} valid",
               None if None in ok else all(ok)),
    ]
    src = (f"the 3-agent runs of *CBM quality against time* ({limit:g} s each, this process)"
           if reuse else f"one {limit:g}-s run per setup")
    return Section(
        title="CBM against the greedy planner",
        text=(
            f"The CBM (`solve`, 3 agents, seed {ctx.seed}; {src}) against `solve_greedy` on "
            "the greenhouse setups with the workspace's 4 holders. *Δ*: CBM relative to "
            "greedy in per cent (negative is better). The issue's checks are the targets: on setup 5 "
            "(makespan only) a makespan strictly better than greedy's and below the mobile "
            "manipulator's own work on all plants; on setup 3 (cost only) a cost at least as "
            "good as greedy's."
        ),
        columns=["setup", "robots", "weights m/c", "CBM makespan (s)", "greedy makespan (s)",
                 "Δ makespan (%)", "CBM cost (kJ)", "greedy cost (kJ)", "Δ cost (%)",
                 "CBM dominates", "CBM stat/mob", "greedy stat/mob", "CBM valid",
                 "greedy valid"],
        rows=rows,
        formats={"CBM makespan (s)": ".1f", "greedy makespan (s)": ".1f",
                 "Δ makespan (%)": "+.1f", "CBM cost (kJ)": ".2f", "greedy cost (kJ)": ".2f",
                 "Δ cost (%)": "+.1f"},
        targets=targets,
        data={"time_limit_s": limit, "reused_quality_runs": reuse, "seed": ctx.seed,
              "mm_work_s": work, "setups": data},
        notes=["*CBM dominates*: the CBM's plan is at least as good as greedy's in both "
               "criteria and better in one. Where it is not (a 50-50 setup), the CBM's plan "
               "trades one criterion for the other: the pick from its front by the weights, "
               "each criterion normalised over the front's range, lands elsewhere than "
               "greedy's single plan."],
    )


# --------------------------------------------------------------------------- holders_cost


def front_extremes(rec: dict[str, Any]) -> tuple[float | None, float | None]:
    """(fastest makespan, cheapest cost) over a run's Pareto front (its chosen plan if none)."""
    pts = [tuple(p) for p in rec.get("front") or []]
    if not pts and rec.get("makespan_s") is not None:
        pts = [(rec["makespan_s"], rec["cost_kj"])]
    if not pts:
        return None, None
    return min(p[0] for p in pts), min(p[1] for p in pts)


def holders_rows(pairs: list[dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for p in pairs:
        w, wo = p["with"], p["without"]
        fw, cw = front_extremes(w)
        fo, co = front_extremes(wo)
        rows.append([p["setup"], w["criteria"], w.get("makespan_s"), wo.get("makespan_s"),
                     _pct(w.get("makespan_s"), wo.get("makespan_s")), w.get("cost_kj"),
                     wo.get("cost_kj"), _pct(w.get("cost_kj"), wo.get("cost_kj")),
                     fw, fo, None if fw is None or fo is None else fw - fo, cw, co,
                     w.get("ws_claim_peak"), w.get("ws_peak"), wo.get("ws_peak")])
    return rows


HOLDERS_COLUMNS = ["setup", "weights m/c", "makespan with (s)", "makespan without (s)",
                   "Δ makespan (%)", "cost with (kJ)", "cost without (kJ)", "Δ cost (%)",
                   "fastest with (s)", "fastest without (s)", "Δ fastest (s)",
                   "cheapest with (kJ)", "cheapest without (kJ)", "holders taken (peak)",
                   "plants in ws with (peak)", "plants in ws without (peak)"]
HOLDERS_FORMATS = {"makespan with (s)": ".1f", "makespan without (s)": ".1f",
                   "Δ makespan (%)": "+.1f", "cost with (kJ)": ".2f", "cost without (kJ)": ".2f",
                   "Δ cost (%)": "+.1f", "fastest with (s)": ".1f", "fastest without (s)": ".1f",
                   "Δ fastest (s)": "+.1f", "cheapest with (kJ)": ".2f",
                   "cheapest without (kJ)": ".2f"}


def holders_section(pairs: list[dict[str, Any]], source: str, provenance: str,
                    limit: float, agents: int, seed: int,
                    extra: dict[str, Any] | None = None) -> Section:
    worst = max((max(p["with"].get("ws_claim_peak") or 0, p["with"].get("ws_peak") or 0)
                 for p in pairs), default=0)
    valid = [p["with"].get("valid") for p in pairs] + [p["without"].get("valid") for p in pairs]
    binds = [p["setup"] for p in pairs if (p["without"].get("ws_peak") or 0) > 4]
    notes = [
        "Without the rule the plans put up to "
        f"{max(p['without'].get('ws_peak') or 0 for p in pairs)} plants in the workspace at once"
        + (f" (more than its 4 holders on setup(s) {', '.join(map(str, binds))})" if binds
           else "") + ".",
        "Every plan valid with the holders is valid without them, so the true optimum never "
        "gains from the rule: a negative Δ is the search ending nearer its optimum on one "
        "model than on the other in runs of this length (one run per model and setup). "
        "Setup 2 has no UGV and no arm, so the rule cannot touch it and its Δ is run-to-run "
        "noise; elsewhere the rule costs only through the plants a plan sends to the arm.",
    ]
    dearer = [p["setup"] for p in pairs if p["setup"] != 2
              and (front_extremes(p["without"])[1] or 0) > (front_extremes(p["with"])[1] or 0)
              + 1e-6]
    if dearer:
        notes.append(
            "On setup(s) " + ", ".join(map(str, dearer)) + " the cheapest plan found without "
            "the rule is dearer than the cheapest found with it: the wider search space (any "
            "number of plants may wait in the workspace) did not pay within the time limit. "
            "A likely cause is the seeding: the populations start from greedy insertions in "
            "a topological order that brings a group's plants in, works them and takes them "
            "back before the next group only when the workspace has a capacity "
            "(`agents.search.greedy.topological_order`); the greedy planner's own plans are "
            "dearer without the rule too.")
    if None not in valid:
        notes.append(f"Independent validator: {sum(bool(v) for v in valid)}/{len(valid)} "
                     "plans valid (with holders checked against the capacity too).")
    return Section(
        title="Cost of the four-holder rule",
        text=(
            f"The CBM ({agents} agents, seed {seed}, {limit:g} s per run, the time limit "
            "covering the whole solve) on each greenhouse setup with the workspace's 4 holders "
            "(`build_greenhouse(N)`, the default model) and without them "
            "(`build_greenhouse(N, holders=False)`, the paper's model). *makespan*, *cost*: "
            "the plan picked by the setup's weights; *fastest* / *cheapest*: the ends of the "
            "run's Pareto front, so *Δ fastest* (the fastest plan found with the rule minus the "
            "fastest found without) estimates the makespan the rule costs. *Δ* in per cent: with against without. *holders taken*: the "
            "plan's own resource report (a holder is taken "
            "when the UGV picks the plant up and given back when it has set it down again); "
            "*plants in ws*: plants standing in the workspace (delivered, not yet picked up), "
            "from the schedule. " + provenance
        ),
        columns=HOLDERS_COLUMNS, rows=holders_rows(pairs), formats=HOLDERS_FORMATS,
        targets=[Target("greenhouse plans never hold more than 4 plants in the workspace "
                        "(with holders, all setups)", f"peak {worst}", worst <= 4)],
        data={"source": source, "time_limit_s": limit, "agents": agents, "seed": seed,
              **(extra or {}), "setups": pairs},
        notes=notes,
    )


def paper_provenance(data: dict[str, Any]) -> str:
    ran = data.get("paper_ran") or {}
    return (f"From `{data.get('command', 'python -m benchmarks.paper')}` on "
            f"{ran.get('date', '?')} at `{ran.get('commit', '?')}`, cached in results.json and "
            "not rerun by `benchmarks.run` (`make paper` refreshes them; the full story is in "
            "`benchmarks/PAPER.md`).")


def strip(rec: dict[str, Any], keep_front: bool = False) -> dict[str, Any]:
    drop = ("history",) if keep_front else ("history", "front")
    return {k: v for k, v in rec.items() if k not in drop}


@benchmark("holders_cost")
def bench_holders_cost(ctx: Context) -> Section:
    """Makespan and cost of the four-holder rule per setup (reuses `make paper`'s runs)."""
    prev = load_results().get("sections", {}).get("holders_cost") or {}
    pd = prev.get("data") or {}
    if pd.get("source") == "benchmarks.paper" and len(pd.get("setups") or []) == len(SETUPS):
        return holders_section(
            pd["setups"], "benchmarks.paper", paper_provenance(pd),
            float(pd.get("time_limit_s", 0)), int(pd.get("agents", 3)),
            int(pd.get("seed", ctx.seed)),
            {k: pd[k] for k in ("command", "paper_ran", "quick") if k in pd})
    limit = 10.0
    pairs = []
    for s in SETUPS:
        w, _, _ = run_cbm(s, True, limit, 3, ctx.seed)
        wo, _, _ = run_cbm(s, False, limit, 3, ctx.seed)
        pairs.append({"setup": s, "with": strip(w, True), "without": strip(wo, True)})
    return holders_section(pairs, "benchmarks.run", "Ten 10-s runs made by this section "
                           "(`make paper` gives longer ones and this section then reuses them).",
                           limit, 3, ctx.seed)


def finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)
