"""Benchmarks against the exact solver (issue 5, item 1): the greenhouse, CBM against CP-SAT.

Sections (``python -m benchmarks.run --only greenhouse_vs_cpsat jobshop cmdvrp``):

- ``greenhouse_vs_cpsat`` (here): per greenhouse setup 1-5 and on one generated greenhouse,
  the CBM (3 agents) against CP-SAT (``agents.search.exact.solve_cpsat``, one worker) at equal
  wall time;
- ``jobshop`` and ``cmdvrp`` (``bench_exact_shops``): the job-shop optima and the authors'
  C-MDVRP benchmark.

Every solver run is a fresh process, two at a time (``benchmarks.child``). This module must
not import ``benchmarks.run`` (which imports it; see ``bench_cbm``). It still offers the child
runner's names (``run_child``, ``run_jobs``, ``team``...) for the modules that take them from
here, and ``python -m benchmarks.bench_exact --child`` runs a child as before.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from typing import Any

from .child import (
    WORKERS,
    _child,
    cbm_hard,
    cpsat_hard,
    generated_spec,
    run_child,
    run_jobs,
    team,
    team_text,
)
from .common import (
    Context,
    Section,
    Target,
    benchmark,
    load_average,
    plots_dir,
    robots_text,
    save_plot,
)
from .records import (
    at,
    at_limit,
    cpsat_available,
    cpsat_bound,
    fnum,
    load_note,
    mode_text,
    pct,
    primary,
    slim,
    step,
    valid_pair,
)

SETUPS = (1, 2, 3, 4, 5)

#: one case of the section: its label, the setup (None: generated), the generated spec, limit
Case = tuple[str, int | None, dict[str, Any] | None, float]


def _gh_spec(setup: int | None, solver: str, seconds: float, seed: int,
             gen: dict[str, Any] | None = None) -> dict[str, Any]:
    base = gen if gen is not None else {"name": "greenhouse", "setup": setup}
    return {**base, "solver": solver, "seconds": seconds, "seed": seed, "agents": 3}


@benchmark("greenhouse_vs_cpsat")
def bench_greenhouse_vs_cpsat(ctx: Context) -> Section:
    """CBM (3 agents) against CP-SAT at equal wall time on the greenhouse setups 1-5 and more."""
    load0 = load_average()
    limit = 8.0 if ctx.quick else 30.0
    g_plants, g_robots, g_limit = (100, 8, 15.0) if ctx.quick else (200, 12, 60.0)
    g_team = team(g_robots)
    if not cpsat_available():
        return Section(title="Greenhouse: CBM against CP-SAT",
                       text="OR-Tools is not installed (`pip install '.[exact]'`); not run.",
                       targets=[Target("within 1 % of CP-SAT's best on every setup", "not run",
                                       None)])
    gen = generated_spec(g_plants, g_team, ctx.seed)
    cases: list[Case] = [(f"generated {g_plants} plants", None, gen, g_limit)]
    cases += [(f"setup {s}", s, None, limit) for s in SETUPS]
    jobs = []
    for label, s, g, secs in cases:
        jobs.append((f"{label} cbm", _gh_spec(s, "cbm", secs, ctx.seed, g), cbm_hard(secs)))
        jobs.append((f"{label} cpsat", _gh_spec(s, "cpsat", secs, ctx.seed, g), cpsat_hard(secs)))
    rows, data = _gh_rows(cases, run_jobs(jobs), team_text(g_team))
    sec = Section(
        title="Greenhouse: CBM against CP-SAT",
        text=_gh_text(ctx, limit, g_plants, g_team, g_limit),
        columns=["case", "robots", "weights m/c", "objective", "limit (s)", "CBM makespan (s)",
                 "CBM cost (kJ)", "CBM score", "CP-SAT makespan (s)", "CP-SAT cost (kJ)",
                 "CP-SAT score", "CP-SAT status", "decode", "CP-SAT bound", "Δ CP-SAT best (%)",
                 "gap to bound (%)", "CBM first plan (s)", "CBM evaluations", "valid"],
        rows=rows,
        formats={"CBM makespan (s)": ".1f", "CBM cost (kJ)": ".2f", "CBM score": ".4f",
                 "CP-SAT makespan (s)": ".1f", "CP-SAT cost (kJ)": ".2f", "CP-SAT score": ".4f",
                 "CP-SAT bound": ".4g", "Δ CP-SAT best (%)": "+.2f", "gap to bound (%)": ".1f",
                 "CBM first plan (s)": ".1f", "limit (s)": "g"},
        targets=_gh_targets(ctx, data, limit, g_plants, g_robots, g_limit),
        data={"seed": ctx.seed, "time_limit_s": limit, "generated_time_limit_s": g_limit,
              "workers_at_a_time": WORKERS, "cases": data},
        notes=_gh_notes(load0, data),
    )
    _gh_plot(sec, data)
    return sec


def _gh_rows(cases: list[Case], recs: list[dict[str, Any]], generated_team: str
             ) -> tuple[list[list[Any]], list[dict[str, Any]]]:
    """The table's rows and the data of each case, from its CBM and CP-SAT records."""
    from scenarios.greenhouse import build_greenhouse

    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    for i, (label, s, g, secs) in enumerate(cases):
        cb, cp = recs[2 * i], recs[2 * i + 1]
        mode = cb.get("mode") or cp.get("mode") or "weighted"
        if s is not None:
            m = build_greenhouse(s)
            robots = robots_text(m["robots"])
            weights = f"{m['criteria']['makespan']:g}/{m['criteria']['cost']:g}"
        else:
            robots, weights = generated_team, "0.5/0.5"
        c_mk, c_c, c_s = at_limit(cb)
        p_mk, p_c, p_s = cp.get("makespan_s"), cp.get("cost_kj"), cp.get("score")
        c_obj, p_obj = primary(mode, c_mk, c_c, c_s), primary(mode, p_mk, p_c, p_s)
        bound = cpsat_bound(cp, mode)
        gap_best = pct(c_obj, p_obj)
        gap_bound = (None if bound is None or c_obj is None or c_obj <= 0
                     else 100.0 * (c_obj - bound) / c_obj)
        st = cp.get("stats") or {}
        first = (cb.get("history") or [[None]])[0][0]
        rows.append([label, robots, weights, mode_text(mode), secs, c_mk, c_c, c_s,
                     p_mk, p_c, p_s, st.get("cpsat_status", cp.get("status")),
                     st.get("decode"), bound, gap_best, gap_bound, first,
                     cb.get("evaluations"), valid_pair(cb, cp)])
        data.append({"case": label, "setup": s, "generated": g, "mode": mode,
                     "time_limit_s": secs, "cbm": slim(cb), "cpsat": slim(cp),
                     "cbm_objective": c_obj, "cpsat_objective": p_obj, "cpsat_bound": bound,
                     "gap_to_cpsat_best_pct": gap_best, "gap_to_cpsat_bound_pct": gap_bound})
    return rows, data


def _gh_targets(ctx: Context, data: list[dict[str, Any]], limit: float, g_plants: int,
                g_robots: int, g_limit: float) -> list[Target]:
    setups = [d for d in data if d["setup"] is not None]
    worst = max((d["gap_to_cpsat_best_pct"] for d in setups
                 if d["gap_to_cpsat_best_pct"] is not None), default=None)
    all_have = all(d["gap_to_cpsat_best_pct"] is not None for d in setups)
    big = data[0]
    big_gap = big["gap_to_cpsat_best_pct"]
    return [
        Target("CBM within 1 % of CP-SAT's best on every setup at 30 s"
               + (f" (checked at {limit:g} s, `--quick`)" if ctx.quick else ""),
               "worst " + (f"{worst:+.2f} %" if worst is not None else "—")
               + ("" if all_have else " (a run had no plan)")
               + (" (not checked: the target is at 30 s)" if ctx.quick else ""),
               None if ctx.quick else (worst is not None and worst <= 1.0 and all_have)),
        Target("CBM ahead of CP-SAT at equal wall time from 200 plants and 12 robots up"
               + (f" (checked on {g_plants} plants, {g_robots} robots, `--quick`)"
                  if ctx.quick else ""),
               (f"{g_plants} plants, {g_robots} robots, {g_limit:g} s: "
                + (f"CBM {fnum(big['cbm_objective'], '.4f')} against CP-SAT "
                   f"{fnum(big['cpsat_objective'], '.4f')} ({big_gap:+.1f} %)"
                   if big_gap is not None else
                   f"CBM {'no plan' if big['cbm_objective'] is None else fnum(big['cbm_objective'], '.4f')}"
                   f", CP-SAT {'no plan' if big['cpsat_objective'] is None else fnum(big['cpsat_objective'], '.4f')}")),
               None if ctx.quick else bool(big_gap is not None and big_gap < 0
                                           or (big["cbm_objective"] is not None
                                               and big["cpsat_objective"] is None))),
    ]


def _gh_text(ctx: Context, limit: float, g_plants: int, g_team: dict[str, int],
             g_limit: float) -> str:
    return (
        f"Each case: one CBM run (`solve(problem, stop, seed={ctx.seed}, agents=3)`) and one "
        f"CP-SAT run (`solve_cpsat(problem, time_limit, seed={ctx.seed}, workers=1)`, greedy "
        f"hint) of the same wall time: {limit:g} s on the setups, {g_limit:g} s on "
        f"`generate_greenhouse({g_plants}, {math.ceil(g_plants / 4)}, {g_team}, "
        f"seed={ctx.seed})`" + (" (`--quick`; the full run is 30 s on the setups and 200 "
                                "plants with 12 robots at 60 s)" if ctx.quick else "")
        + ". Both limits cover everything after the mission is compiled "
        "(stage 1, seeding and search; greedy hint, model building and search). **Two runs "
        "at a time on the 2 cores** (each in its own process, CP-SAT beside the CBM of the "
        "same case; both single-threaded). *objective*: what both minimise — the "
        "criteria-weighted `Evaluator(problem).score(makespan, cost)` (lower is better) on "
        "the 50/50 setups, the makespan alone on setup 5, the cost alone on setup 3. "
        "*Δ CP-SAT best*: CBM against CP-SAT's plan in that objective (negative: the CBM is "
        "better). *gap to bound*: (CBM − CP-SAT's bound) / CBM, the CBM's distance to what "
        "CP-SAT proved no plan can beat. *decode*: how CP-SAT's plan was rebuilt (`builder`: "
        "by the project's schedule builder from CP-SAT's per-robot order; `hint`: CP-SAT "
        "found nothing of its own and returned its greedy hint). *CBM first plan*: seconds "
        "to the coalition's first plan (stage 1 and seeding three populations). *valid*: "
        "`tests/validator.py` on CBM / CP-SAT plans."
    )


def _gh_notes(load0: list[float], data: list[dict[str, Any]]) -> list[str]:
    """The load, the cases where CP-SAT returned its hint, the CBM runs killed at the limit."""
    notes = [load_note(load0)]
    for d in data:
        st = d["cpsat"].get("stats") or {}
        hm, hc = st.get("hint_makespan_s"), st.get("hint_cost_kj")
        if (hm is not None and d["cpsat"].get("makespan_s") is not None
                and abs(d["cpsat"]["makespan_s"] - hm) < 1e-6
                and abs(d["cpsat"]["cost_kj"] - hc) < 1e-6):
            notes.append(f"{d['case']}: CP-SAT's plan is its greedy hint; it found nothing "
                         f"better in {d['time_limit_s']:g} s"
                         + (" (the model was pruned to the nearest arcs, so no bound either)"
                            if st.get("pruned") else "") + ".")
    killed = [d["case"] for d in data if d["cbm"].get("killed")]
    if killed:
        notes.append(
            "The CBM run on " + ", ".join(killed) + " did not stop by itself within its limit "
            "plus the grace and was killed (a cycle in flight, or the population seeding of "
            "a large mission, does not look at the stop criterion); its row is its progress "
            "at the limit" + (" — none: it had no plan yet" if any(
                d["cbm_objective"] is None for d in data if d["case"] in killed) else "") + ".")
    return notes


def _gh_plot(sec: Section, data: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(data)
    cols = 3
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(13, 3.6 * rows), dpi=110)
    axes = list(axes.flat)
    order = [d for d in data if d["setup"] is not None] + [d for d in data if d["setup"] is None]
    for ax, d in zip(axes, order):
        _gh_panel(ax, d)
    for ax in axes[n:]:
        ax.axis("off")
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle("Best plan over time, CBM against CP-SAT (lower is better; two runs at a time "
                 "on 2 cores)", fontsize=11)
    save_plot(fig, plots_dir() / "greenhouse-vs-cpsat.png", sec)


def _gh_panel(ax: Any, d: dict[str, Any]) -> None:
    """One case: both runs' best objective over time, and CP-SAT's bound."""
    c = {"makespan": 1, "cost": 2, "weighted": 3}[d["mode"]]
    end = d["time_limit_s"]
    step(ax, d["cbm"].get("history") or [], c, end, color="#e15759", label="CBM (3 agents)")
    step(ax, d["cpsat"].get("history") or [], c, end, color="#4e79a7", label="CP-SAT")
    if d["cpsat_bound"] is not None:
        ax.axhline(d["cpsat_bound"], color="#4e79a7", ls="--", lw=0.9, label="CP-SAT bound")
    ax.set_title(f"{d['case']} ({mode_text(d['mode'])})", fontsize=10)
    ax.set_xlim(0, end * 1.02)
    ax.set_xlabel("time (s)")
    ax.grid(color="#e6e6e6", lw=0.6)
    if not d["cbm"].get("history"):
        ax.text(0.03, 0.06, f"CBM: no plan in {end:g} s", transform=ax.transAxes,
                color="#e15759", fontsize=9)
    ys = [h[c] for r in (d["cbm"], d["cpsat"]) for h in (r.get("history") or [])]
    if ys:
        lo, hi = min(ys), max(ys)
        if d["cpsat_bound"] is not None:
            lo = min(lo, d["cpsat_bound"])
        pad = 0.05 * (hi - lo or abs(hi) or 1.0)
        ax.set_ylim(lo - pad, hi + pad)
    else:
        ax.text(0.5, 0.5, "no plan from either", ha="center", transform=ax.transAxes)


def _main(argv: Sequence[str]) -> int:
    if argv[:1] == ["--child"]:
        _child(json.loads(sys.stdin.read()))
        return 0
    print("usage: python -m benchmarks.bench_exact --child < spec.json  (used by the benchmark "
          "runner; run the sections with python -m benchmarks.run --only NAME)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))


__all__: list[str] = ["run_child", "run_jobs", "team", "team_text", "generated_spec", "at",
                      "at_limit", "pct", "load_note", "WORKERS", "cbm_hard", "cpsat_hard",
                      "fnum"]
