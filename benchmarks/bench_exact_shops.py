"""Benchmarks against the job-shop optima and the authors' C-MDVRP benchmark (issue 5, items 2
and 3).

Sections (``python -m benchmarks.run --only jobshop cmdvrp``):

- ``jobshop``: ft06, la01, ft10 and Brandimarte's mk01-mk10, CBM and CP-SAT against the
  optimum / best known makespan;
- ``cmdvrp``: Cordeau's p01-p05 (capacitated, closed routes) and p01 with the authors'
  precedence file: total travel and makespan at 10, 30 and 60 s, against the best known.

Every solver run is a fresh process, two at a time (``benchmarks.child``). This module must
not import ``benchmarks.run`` (which imports it; see ``bench_cbm``).

On a shared machine, ``python -m benchmarks.bench_exact_shops --cpu 60 [names]`` runs the
CBM (3 agents) on the job shops one at a time, each in a fresh process, for a budget of
process CPU time (``MaxCpuTime``, counted from the search's first step) instead of wall
time, and prints one JSON line per instance (docs/search.md, "Job shops").
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from .child import WORKERS, cbm_hard, cpsat_hard, run_jobs, run_logged
from .common import Context, Section, Target, benchmark, load_average, plots_dir, save_plot
from .records import (
    at,
    at_limit,
    cpsat_available,
    fnum,
    load_note,
    mark_columns,
    pct,
    slim,
    step,
    valid_pair,
)

# =========================================================================== job shops


JOBSHOPS = ("jobshop:ft06", "jobshop:la01", "jobshop:ft10")
BRANDIMARTE = tuple(f"fjsp:mk{i:02d}" for i in range(1, 11))


@benchmark("jobshop")
def bench_jobshop(ctx: Context) -> Section:
    """CBM and CP-SAT makespans on classic and flexible job shops against the optima."""
    from scenarios.jobshop import JOBSHOP_OPTIMA, best_known

    load0 = load_average()
    limit = 10.0 if ctx.quick else 60.0
    names = (["jobshop:ft06", "jobshop:la01", "fjsp:mk01"] if ctx.quick
             else list(JOBSHOPS + BRANDIMARTE))
    cb_recs, cp_recs = _jobshop_runs(names, limit, ctx.seed, JOBSHOP_OPTIMA)
    rows, data = _jobshop_rows(names, cb_recs, cp_recs, best_known, JOBSHOP_OPTIMA)
    targets, mean_gap, cp_mean = _jobshop_targets(ctx, data, limit)
    notes = [load_note(load0)]
    if mean_gap is not None:
        notes.append(
            f"Brandimarte mean gap: CBM {mean_gap:.2f} %, CP-SAT {fnum(cp_mean, '.2f')} % (same "
            f"{limit:g} s). The 1.9 % of the data README is plain OR-Tools CP-SAT on a "
            "dedicated flexible-job-shop model; here it is `agents.search.exact`'s general mission "
            "model with `workers=1`, which also leaves out CP-SAT's parallel portfolio "
            "(LNS workers among others), beside another run.")
    return Section(
        title="Job shops: CBM and CP-SAT against the optima",
        text=_jobshop_text(ctx, limit),
        columns=["instance", "jobs x machines", "operations", "best known", "reference",
                 f"CBM makespan @{limit:g} s", "CBM gap (%)", "CBM reached at (s)",
                 "CBM wall (s)", f"CP-SAT makespan @{limit:g} s", "CP-SAT gap (%)",
                 "CP-SAT status", "CP-SAT bound", "CP-SAT wall (s)", "CBM evaluations/s",
                 "valid CBM / CP-SAT"],
        rows=rows,
        formats={f"CBM makespan @{limit:g} s": ".0f", "CBM gap (%)": "+.2f",
                 "CBM reached at (s)": ".1f", "CBM wall (s)": ".1f",
                 f"CP-SAT makespan @{limit:g} s": ".0f", "CP-SAT gap (%)": "+.2f",
                 "CP-SAT bound": ".0f", "CP-SAT wall (s)": ".1f", "CBM evaluations/s": ",.0f"},
        targets=targets,
        data={"time_limit_s": limit, "seed": ctx.seed, "brandimarte_mean_gap_pct": mean_gap,
              "brandimarte_cpsat_mean_gap_pct": cp_mean, "instances": data},
        notes=notes,
    )


def _jobshop_runs(names: list[str], limit: float, seed: int, optima: dict[str, Any]
                  ) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
    """The CBM and the CP-SAT record of every instance, by name.

    CP-SAT first (it often proves the optimum in seconds); each CBM run is queued when its
    CP-SAT run ends, to stop at a proven optimum (the classic optima are proved too)."""
    cp_recs: dict[str, dict[str, Any]] = {}
    cb_recs: dict[str, dict[str, Any]] = {}
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        cbm_futs: dict[str, Future[dict[str, Any]]] = {}
        lock = threading.Lock()

        def submit_cbm(name: str) -> None:
            proven = optima.get(name.split(":", 1)[1])
            cp = cp_recs.get(name) or {}
            if proven is None and cp.get("status") == "optimal":
                proven = cp.get("makespan_s")
            spec = {"name": name, "solver": "cbm", "seconds": limit, "seed": seed,
                    "agents": 3, "stop_makespan": proven}
            with lock:
                cbm_futs[name] = pool.submit(run_logged, f"{name} cbm", spec, cbm_hard(limit))

        def cp_done(name: str, fut: Future[dict[str, Any]]) -> None:
            try:
                cp_recs[name] = fut.result()
            except Exception as exc:  # noqa: BLE001 - the CBM run must still be queued
                cp_recs[name] = {"status": f"error: {type(exc).__name__}: {exc}"}
            submit_cbm(name)

        if cpsat_available():
            for name in names:
                spec = {"name": name, "solver": "cpsat", "seconds": limit, "seed": seed}
                f = pool.submit(run_logged, f"{name} cpsat", spec, cpsat_hard(limit))
                f.add_done_callback(functools.partial(cp_done, name))
        else:
            for name in names:
                submit_cbm(name)
        while True:
            with lock:
                if len(cbm_futs) == len(names):
                    break
            time.sleep(0.2)
        for name in names:
            cb_recs[name] = cbm_futs[name].result()
    return cb_recs, cp_recs


def _jobshop_rows(names: list[str], cb_recs: dict[str, dict[str, Any]],
                  cp_recs: dict[str, dict[str, Any]], best_known: Callable[[str], Any],
                  optima: dict[str, Any]) -> tuple[list[list[Any]], list[dict[str, Any]]]:
    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    for name in names:
        short = name.split(":", 1)[1]
        best = best_known(short)
        cb, cp = cb_recs[name], cp_recs.get(name, {})
        mk = at_limit(cb)[0]
        hist = cb.get("history") or []
        reached = next((h[0] for h in hist if mk is not None and h[1] <= mk + 1e-9), None)
        st = cp.get("stats") or {}
        ops, machines, jobs = cb.get("n_actions"), cb.get("n_robots"), cb.get("top_children")
        evps = (cb["evaluations"] / cb["wall_s"]) if cb.get("evaluations") and cb.get("wall_s") else None
        rows.append([short, f"{jobs} x {machines}" if jobs else None, ops, best,
                     "optimum" if short in optima else "best known", mk, pct(mk, best),
                     reached, cb.get("wall_s"), cp.get("makespan_s"), pct(cp.get("makespan_s"), best),
                     st.get("cpsat_status", cp.get("status")), st.get("bound_makespan_s"),
                     cp.get("wall_s"), evps, valid_pair(cb, cp) if cp else valid_pair(cb, {})])
        data.append({"instance": short, "best_known": best, "proven": short in optima,
                     "cbm_makespan": mk, "cbm_gap_pct": pct(mk, best), "cbm_reached_s": reached,
                     "cpsat_makespan": cp.get("makespan_s"),
                     "cpsat_gap_pct": pct(cp.get("makespan_s"), best),
                     "cbm": slim(cb), "cpsat": slim(cp) if cp else None})
    return rows, data


def _jobshop_targets(ctx: Context, data: list[dict[str, Any]], limit: float
                     ) -> tuple[list[Target], float | None, float | None]:
    """The targets, and the mean Brandimarte gaps of the CBM and of CP-SAT."""
    by = {d["instance"]: d for d in data}

    def opt_target(inst: str) -> Target:
        d = by.get(inst)
        if d is None:
            return Target(f"optimum on {inst} at 60 s", "not run", None)
        return Target(f"optimum on {inst} ({d['best_known']}) at {limit:g} s",
                      f"{fnum(d['cbm_makespan'], '.0f')}"
                      + (f" (reached after {d['cbm_reached_s']:.1f} s)"
                         if d["cbm_reached_s"] is not None else ""),
                      d["cbm_makespan"] is not None and d["cbm_makespan"] <= d["best_known"] + 1e-9)

    mks = [d for d in data if d["instance"].startswith("mk")]
    gaps = [d["cbm_gap_pct"] for d in mks if d["cbm_gap_pct"] is not None]
    cp_gaps = [d["cpsat_gap_pct"] for d in mks if d["cpsat_gap_pct"] is not None]
    mean_gap = sum(gaps) / len(gaps) if gaps and len(gaps) == len(mks) else None
    cp_mean = sum(cp_gaps) / len(cp_gaps) if cp_gaps and len(cp_gaps) == len(mks) else None
    ft10 = by.get("ft10")
    targets = [opt_target("ft06"), opt_target("la01"),
               Target("within 1 % of the optimum (930) on ft10 at 60 s",
                      "not run (`--quick`)" if ft10 is None else
                      f"{fnum(ft10['cbm_makespan'], '.0f')} ({fnum(ft10['cbm_gap_pct'], '+.2f')} %)",
                      None if ft10 is None else bool(ft10["cbm_gap_pct"] is not None
                                                     and ft10["cbm_gap_pct"] <= 1.0)),
               Target("Brandimarte mk01-mk10: mean gap to the best known at most 2 % at 60 s "
                      "(CP-SAT: 1.9 % per the data README)",
                      (f"mean {mean_gap:.2f} % (CP-SAT at the same time: "
                       f"{fnum(cp_mean, '.2f')} %)" if mean_gap is not None and not ctx.quick
                       else "not run (`--quick`: mk01 only, "
                       + (f"{gaps[0]:+.2f} %)" if gaps else "no plan)")),
                      None if ctx.quick or mean_gap is None else mean_gap <= 2.0)]
    return targets, mean_gap, cp_mean


def _jobshop_text(ctx: Context, limit: float) -> str:
    return (
        f"Job shops as missions (`scenarios.jobshop`: each machine a robot that does not move, "
        "each operation an action only its machines can do, job chains as precedence; "
        "makespan only). Per instance one CP-SAT run (`solve_cpsat(..., "
        f"time_limit={limit:g}, seed={ctx.seed}, workers=1)`) and one CBM run (3 agents, "
        f"seed {ctx.seed}) of {limit:g} s" + (" (`--quick`: 10 s, ft06, la01 and mk01 only; "
                                              "the full run is 60 s on all 13)" if ctx.quick
                                              else "")
        + ". **Two runs at a time on the 2 cores** (single-threaded processes): all CP-SAT "
        "runs are queued first and each instance's CBM run is queued when its CP-SAT run "
        "ends, so that the CBM can stop early at a proven optimum (the published optima of "
        "ft06, la01 and ft10, or CP-SAT's own proof) — it cannot improve on it, so its "
        f"makespan at {limit:g} s is the same. *gap*: (makespan − best known) / best known. "
        "*reached at*: when the CBM first had the makespan it ended with. *CBM wall*: the "
        "run's length (shorter when it stopped at the optimum). *evaluations/s*: the CBM's "
        "schedule evaluations over its wall time."
    )


def cpu_run(name: str, cpu: float, seed: int, agents: int) -> dict[str, Any]:
    """One CBM run of ``cpu`` seconds of process CPU on ``name`` (in this process)."""
    import scenarios
    from agents.search.solve import solve
    from agents.search.stop import MaxCpuTime

    problem = scenarios.load(name)
    c0, w0 = time.process_time(), time.perf_counter()
    res = solve(problem, "cbm", stop=MaxCpuTime(cpu), seed=seed, agents=agents)
    hist = res.history
    return {"name": name, "makespan": hist[-1][1] if hist else None,
            "reached_wall_s": round(hist[-1][0], 1) if hist else None, "cpu_budget_s": cpu,
            "cpu_s": round(time.process_time() - c0, 1),
            "wall_s": round(time.perf_counter() - w0, 1), "seed": seed, "agents": agents,
            "load_1min": round(os.getloadavg()[0], 2)}


def cpu_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_exact_shops",
                                 description="the job shops at a CPU budget, one at a time")
    ap.add_argument("names", nargs="*", default=list(JOBSHOPS[2:] + BRANDIMARTE))
    ap.add_argument("--cpu", type=float, default=60.0, help="CPU seconds of the search")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        print(json.dumps(cpu_run(a.names[0], a.cpu, a.seed, a.agents)), flush=True)
        return 0
    for name in a.names:
        out = subprocess.run(
            [sys.executable, "-m", "benchmarks.bench_exact_shops", "--one", name,
             "--cpu", str(a.cpu), "--seed", str(a.seed), "--agents", str(a.agents)],
            capture_output=True, text=True, check=False)
        line = out.stdout.strip().splitlines()[-1:] or [json.dumps(
            {"name": name, "error": out.stderr.strip().splitlines()[-1:]})]
        print(line[0], flush=True)
    return 0


# =========================================================================== C-MDVRP

AUTHORS_P01 = 577.46
AUTHORS_EVALS_PER_S = 2300
UNCAP_S = 10.0
UNCAP_COL = f"uncapacitated travel ({UNCAP_S:g}-s run)"


@benchmark("cmdvrp")
def bench_cmdvrp(ctx: Context) -> Section:
    """CBM total travel and makespan on Cordeau's p01-p05 (capacitated, closed) at 10/30/60 s."""
    from scenarios.cmdvrp import CAPACITATED_NOTE, best_known

    load0 = load_average()
    limit = 10.0 if ctx.quick else 60.0
    marks = [t for t in (10.0, 30.0, 60.0) if t <= limit]
    insts = ["p01", "p01+prec"] if ctx.quick else ["p01", "p02", "p03", "p04", "p05", "p01+prec"]
    jobs = [(f"cmdvrp {i} cap", {"name": f"cmdvrp:{i}:closed:cap", "solver": "cbm",
                                 "seconds": limit, "seed": ctx.seed, "agents": 3},
             cbm_hard(limit)) for i in insts]
    plain = [i for i in insts if "+" not in i]
    # the default coalition's best single agent, side by side (issue: never worse than it)
    jobs += [(f"cmdvrp {i} cap 1 agent", {"name": f"cmdvrp:{i}:closed:cap", "solver": "cbm",
                                          "seconds": limit, "seed": ctx.seed, "agents": 1},
              cbm_hard(limit)) for i in plain]
    if not ctx.quick:
        # reference runs: let one without a plan at 10 s run on to its first plan (40 s at most)
        jobs += [(f"cmdvrp {i} uncap", {"name": f"cmdvrp:{i}:closed", "solver": "cbm",
                                        "seconds": UNCAP_S, "seed": ctx.seed, "agents": 3},
                  max(cbm_hard(UNCAP_S), 40.0)) for i in insts]
    recs = run_jobs(jobs)
    cap = recs[:len(insts)]
    one = dict(zip(plain, recs[len(insts):len(insts) + len(plain)]))
    uncap: list[dict[str, Any] | None] = (list(recs[len(insts) + len(plain):])
                                          or [None] * len(insts))
    rows, data = _vrp_rows(insts, cap, uncap, marks, best_known, one)
    cols, fm = _vrp_columns(marks)
    p01 = data[0]
    notes = [
        "For scale: the authors' implementation (CBM-pop, Python 2 / ROS), run on this machine "
        f"on p01 (capacitated, closed), reached {AUTHORS_P01} (0.10 % above the best known "
        f"576.87) after 60-120 s of one core, at about {AUTHORS_EVALS_PER_S:,} schedule "
        f"evaluations per second. mrplan on p01 here: {fnum(p01['cost_kj'], '.2f')} "
        f"({fnum(p01['gap_pct'], '+.2f')} %) after {limit:g} s at "
        f"{fnum(p01['evaluations_per_s'], ',.0f')} evaluations/s "
        f"({fnum(p01['evaluations_per_cpu_s'], ',.0f')} per CPU-second).",
        CAPACITATED_NOTE,
        load_note(load0),
    ]
    sec = Section(title="C-MDVRP: the authors' benchmark", text=_vrp_text(ctx, limit, marks),
                  columns=cols, rows=rows,
                  formats=fm, data={"time_limit_s": limit, "marks_s": marks, "seed": ctx.seed,
                                    "authors_p01": AUTHORS_P01,
                                    "authors_evaluations_per_s": AUTHORS_EVALS_PER_S,
                                    "instances": data},
                  notes=notes, targets=_vrp_targets(ctx, data, limit))
    _vrp_plot(sec, data, limit)
    return sec


def _vrp_targets(ctx: Context, data: list[dict[str, Any]], limit: float) -> list[Target]:
    """Issue 14's: p01 at or below the authors' 577.46, a mean gap over p01-p05 of at most
    1 %, the coalition not worse than one agent (mean gap, 0.5 points of seed noise)."""
    plain = [d for d in data if "+" not in d["instance"]]
    p01 = next((d for d in plain if d["instance"] == "p01"), None)
    gaps = [d["gap_pct"] for d in plain]
    ones = [d["one_agent_gap_pct"] for d in plain]
    full = not ctx.quick and len(plain) == 5 and None not in gaps
    mean = sum(gaps) / len(gaps) if full else None
    mean1 = sum(ones) / len(ones) if full and None not in ones else None
    p01_c = None if ctx.quick or p01 is None else p01["cost_kj"]
    out = [Target(f"p01 at or below the authors' {AUTHORS_P01} within 60 s (3 agents)",
                  "not run (`--quick`: 10 s)" if ctx.quick else
                  "no plan" if p01_c is None else f"{p01_c:.2f}",
                  None if p01_c is None else p01_c <= AUTHORS_P01 + 1e-6)]
    out.append(Target("p01-p05: mean gap to the best known at most 1 % at 60 s (3 agents)",
                      "not run (`--quick`)" if mean is None else f"{mean:+.2f} %",
                      None if mean is None else mean <= 1.0))
    out.append(Target("p01-p05: the coalition (3 agents) not worse than one agent, mean gap, "
                      "within 0.5 points", "not run (`--quick`)" if mean is None or mean1 is None
                      else f"{mean:+.2f} % against {mean1:+.2f} %",
                      None if mean is None or mean1 is None else mean <= mean1 + 0.5))
    return out


def _vrp_rows(insts: list[str], cap: list[dict[str, Any]], uncap: list[dict[str, Any] | None],
              marks: list[float], best_known: Callable[[str], Any],
              one: dict[str, dict[str, Any]]) -> tuple[list[list[Any]], list[dict[str, Any]]]:
    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    for inst, r, u in zip(insts, cap, uncap):
        base = inst.split("+", 1)[0]
        best = best_known(base)
        row: list[Any] = [inst]
        at_marks = {}
        for t in marks:
            h = at(r.get("history") or [], t)
            at_marks[f"{t:g}"] = None if h is None else {"makespan_s": h[1], "cost_kj": h[2]}
            row += [None if h is None else h[2], None if h is None else h[1]]
        mk, c, _ = at_limit(r)
        evps = r["evaluations"] / r["wall_s"] if r.get("evaluations") and r.get("wall_s") else None
        evcpu = r["evaluations"] / r["cpu_s"] if r.get("evaluations") and r.get("cpu_s") else None
        u_mk, u_c, _ = at_limit(u) if u else (None, None, None)
        o_c = at_limit(one[inst])[1] if inst in one else None
        row += [c, mk, best, pct(c, best), o_c, pct(o_c, best), u_c, evps, evcpu, r.get("wall_s"),
                valid_pair(r, u) if u else valid_pair(r, {})]
        rows.append(row)
        data.append({"instance": inst, "best_known": best, "cost_kj": c, "makespan_s": mk,
                     "gap_pct": pct(c, best), "one_agent_cost_kj": o_c,
                     "one_agent_gap_pct": pct(o_c, best), "at": at_marks, "evaluations_per_s": evps,
                     "evaluations_per_cpu_s": evcpu, "uncapacitated_cost_kj": u_c,
                     "uncapacitated_makespan_s": u_mk, "cbm": slim(r),
                     "uncapacitated": slim(u) if u else None})
    return rows, data


def _vrp_columns(marks: list[float]) -> tuple[list[str], dict[str, str]]:
    mark_cols, fm = mark_columns(marks, ("travel", ".2f"), ("makespan", ".1f"))
    cols = ["instance", *mark_cols]
    cols += ["end: travel", "end: makespan", "best known", "gap (%)",
             "1 agent: travel", "1 agent: gap (%)", UNCAP_COL, "evaluations/s", "evaluations/CPU-s",
             "wall (s)", "valid cap / uncap"]
    fm.update({"end: travel": ".2f", "end: makespan": ".1f", "best known": ".2f",
               "gap (%)": "+.2f", "1 agent: travel": ".2f", "1 agent: gap (%)": "+.2f",
               UNCAP_COL: ".2f",
               "evaluations/s": ",.0f", "evaluations/CPU-s": ",.0f", "wall (s)": ".1f"})
    return cols, fm


def _vrp_text(ctx: Context, limit: float, marks: list[float]) -> str:
    from scenarios.cmdvrp import BEST_KNOWN

    return (
        "Cordeau's multi-depot instances as missions (`scenarios.cmdvrp`, "
        "`cmdvrp:pNN:closed:cap`: customers are actions at their coordinates with their "
        "service time, each depot's vehicles are robots starting and ending there, Cordeau's "
        "vehicle capacity enforced as payload; `+prec`: the authors' precedence file for p01, "
        "12→33, 21→13, 15→17). Criteria: total travel only (speed 1, 1000 W: *travel* = "
        f"`cost_kj` = route length). One CBM run (3 agents, seed {ctx.seed}) of {limit:g} s per "
        "instance (and, side by side, one of a single agent: *1 agent*), read off its `history` at " + ", ".join(f"{t:g}" for t in marks) + " s"
        + (" (`--quick`: 10 s, p01 only; the full run reads 10, 30 and 60 s on p01-p05)"
           if ctx.quick else "")
        + "; *end*: the plan the run returned. **Two runs at a time on the 2 cores** "
        "(single-threaded processes). *best known*: capacitated, closed routes, no precedence "
        f"({', '.join(f'{k} {v}' for k, v in BEST_KNOWN.items())}); for p01+prec it is the "
        "value without precedence, a lower reference. *uncapacitated*: the same instance "
        "without the capacity (`cmdvrp:pNN:closed`), "
        + ("not run in `--quick`." if ctx.quick else "one 10-s run each, for reference only "
           "(a run without a plan at 10 s ends at its first plan, or is killed at 40 s).")
        + " *evaluations/s*: the CBM's full schedule evaluations (all three agents, one "
        "thread) over its wall time; per CPU-second: over the process's CPU time."
    )


def _vrp_plot(sec: Section, data: list[dict[str, Any]], limit: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.8, 4.0), dpi=120)
    for d in data:
        h = d["cbm"].get("history") or []
        if not h or not d["best_known"]:
            continue
        g = [[x[0], 0, 0, 100.0 * (x[2] - d["best_known"]) / d["best_known"]] for x in h]
        step(ax, g, 3, d["cbm"].get("wall_s") or limit, label=d["instance"],
             ls="--" if "prec" in d["instance"] else "-")
    ax.axhline(100.0 * (AUTHORS_P01 - 576.87) / 576.87, color="#777", lw=0.8, ls=":",
               label="authors, p01 (60-120 s)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("travel above best known (%)")
    ax.set_xlim(0, limit * 1.02)
    ys = [100.0 * (x[2] - d["best_known"]) / d["best_known"] for d in data
          for x in (d["cbm"].get("history") or []) if d["best_known"] and x[0] >= 1.0]
    if ys:
        ax.set_ylim(min(0.0, min(ys)) - 1, max(ys) + 2)
    ax.grid(color="#e6e6e6", lw=0.6)
    ax.legend(fontsize=8, frameon=False, ncol=2)
    ax.set_title("C-MDVRP (capacitated, closed): CBM travel over time (3 agents, 1 thread)",
                 fontsize=10)
    save_plot(fig, plots_dir() / "cmdvrp-quality.png", sec)


if __name__ == "__main__":
    raise SystemExit(cpu_main())
