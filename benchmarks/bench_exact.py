"""Benchmarks against the exact solver, the job-shop optima and the authors' C-MDVRP benchmark
(issue 5, items 1-3), and the child-process runner that ``bench_scale`` shares.

Sections (``python -m benchmarks.run --only greenhouse_vs_cpsat jobshop cmdvrp``):

- ``greenhouse_vs_cpsat``: per greenhouse setup 1-5 and on one generated greenhouse, the CBM
  (3 agents) against CP-SAT (``agents.search.exact.solve_cpsat``, one worker) at equal wall time;
- ``jobshop``: ft06, la01, ft10 and Brandimarte's mk01-mk10, CBM and CP-SAT against the
  optimum / best known makespan;
- ``cmdvrp``: Cordeau's p01-p05 (capacitated, closed routes) and p01 with the authors'
  precedence file: total travel and makespan at 10, 30 and 60 s, against the best known.

Every solver run is a fresh process (``python -m benchmarks.bench_exact --child``, the spec on
standard input, JSON lines on standard output), two at a time on this 2-core machine: the
runs are single-threaded (CP-SAT with ``workers=1``, numba with one thread), so two of them
share the machine without taking each other's core. A fresh process per run gives each run
its own peak memory, and a run that overruns its limit (a CBM cycle is not interrupted by the
stop criterion; a large mission's population seeding does not look at it) is killed at its
hard limit and read off the progress it reported (``killed`` in the records). This module must
not import ``benchmarks.run`` (which imports it; see ``bench_cbm``).
"""

from __future__ import annotations

import functools
import json
import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from .common import PLOTS, ROOT, Context, Section, Target, benchmark, load_average, log, save_plot

#: solver processes at a time (this machine has 2 cores; every run is single-threaded)
WORKERS = 2
SETUPS = (1, 2, 3, 4, 5)
_SHORT = {"ugv": "ugv", "mobile_manipulator": "mm", "stationary_manipulator": "arm"}


def team(n: int) -> dict[str, int]:
    """The robot team of a generated greenhouse with ``n`` robots: half UGVs, a third mobile
    manipulators, the rest (at least one) stationary arms (12 -> 6 UGV, 4 MM, 2 arms)."""
    fixed = {4: (2, 1, 1), 8: (4, 3, 1), 12: (6, 4, 2), 16: (8, 5, 3)}
    if n in fixed:
        u, m, a = fixed[n]
    else:
        u = max(1, n // 2)
        m = max(1, n // 3)
        a = max(1, n - u - m)
    return {"ugv": u, "mobile_manipulator": m, "stationary_manipulator": a}


def team_text(robots: dict[str, int]) -> str:
    return " + ".join(f"{k} {_SHORT.get(t, t)}" for t, k in robots.items() if k)


def generated_spec(plants: int, robots: dict[str, int], seed: int) -> dict[str, Any]:
    """A generated greenhouse: ``plants`` plants in groups of at most the 4 holders."""
    return {"generated": {"plants": plants, "groups": math.ceil(plants / 4), "robots": robots,
                          "seed": seed}}


# =========================================================================== child side


def _emit(**ev: Any) -> None:
    sys.stdout.write(json.dumps(ev, default=float) + "\n")
    sys.stdout.flush()


def _rss_peak_mb() -> float:
    """This process's peak resident memory: ``VmHWM`` (reset at exec, unlike ``ru_maxrss``,
    which Linux carries over from the parent across ``execve``)."""
    hwm = _vm_hwm_mb(os.getpid())
    if hwm is not None:
        return hwm
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _load_mission(spec: dict[str, Any]) -> dict[str, Any]:
    if "generated" in spec:
        from scenarios.greenhouse import generate_greenhouse

        g = spec["generated"]
        return generate_greenhouse(int(g["plants"]), int(g["groups"]), dict(g["robots"]),
                                   int(g["seed"]))
    from scenarios import resolve

    mission, _ = resolve(spec["name"], spec.get("setup"))
    return mission


def objective_mode(problem: Any) -> str:
    """What both solvers minimise: "makespan", "cost" or "weighted" (the Evaluator's score)."""
    _, w_m, w_c = problem.criteria
    if w_c <= 0 < w_m:
        return "makespan"
    if w_m <= 0 < w_c:
        return "cost"
    return "weighted"


def _validate(mission: dict[str, Any], plan: dict[str, Any]) -> list[str] | None:
    import importlib.util

    path = ROOT / "tests" / "validator.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("mrplan_bench_exact_validator", path)
    if spec is None or spec.loader is None:
        return None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return list(mod.check_plan(mission, plan))


_CPSAT_STATS = ("cpsat_status", "bound_makespan_s", "bound_objective", "bound_cost_kj", "gap",
                "objective", "objective_mode", "decode", "hint", "hint_makespan_s",
                "hint_cost_kj", "pruned", "build_s", "variables", "constraints", "arcs",
                "solutions", "branches", "conflicts", "workers")


def _child(spec: dict[str, Any]) -> None:
    """Run one solver as the spec says and report on standard output (JSON lines)."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from mission.problem import compile_mission
    from mission.schedule import Evaluator

    base_rss = _rss_peak_mb()
    _emit(ev="ready", base_rss_mb=base_rss)
    mission = _load_mission(spec)
    solver = spec["solver"]
    seconds = float(spec["seconds"])
    seed = int(spec.get("seed", 1))
    rec: dict[str, Any] = {"solver": solver, "seconds": seconds, "seed": seed,
                           "base_rss_mb": round(base_rss, 1)}

    if spec.get("greedy_first"):
        # scaling: compile, stage 1 and the greedy planner timed on their own first
        from agents.search.greedy import solve_greedy
        from mission.decompose import decompose

        t = time.perf_counter()
        problem = compile_mission(mission)
        rec["compile_s"] = time.perf_counter() - t
        runs = []
        for _ in range(3):  # median of 3: the first call also warms caches
            t = time.perf_counter()
            dec = decompose(problem, mu=10, k=5)
            runs.append(time.perf_counter() - t)
        rec["stage1_s"] = sorted(runs)[1]
        rec["stage1_runs_s"] = runs
        rec["root_alternatives"] = len(dec.alternatives)
        c0, t = time.process_time(), time.perf_counter()
        g = solve_greedy(problem)
        rec["greedy_s"] = time.perf_counter() - t
        rec["greedy_cpu_s"] = time.process_time() - c0
        ev0 = Evaluator(problem)
        if g.feasible:
            rec.update(greedy_makespan_s=g.makespan, greedy_cost_kj=g.cost,
                       greedy_score=ev0.score(g.makespan, g.cost))
        rec["rss_after_greedy_mb"] = round(_rss_peak_mb(), 1)
        _emit(ev="greedy", **{k: v for k, v in rec.items() if k not in ("solver", "seconds")})

    _emit(ev="start")
    c0 = time.process_time()
    t0 = time.perf_counter()  # the time limit covers compile, stage 1, seeding and search
    problem = compile_mission(mission)
    compile_s = time.perf_counter() - t0
    ev = Evaluator(problem)
    mode = objective_mode(problem)
    rec.update(n_actions=int(problem.n_actions), n_nodes=len(problem.nodes),
               n_robots=int(problem.n_robots), mode=mode, criteria=list(problem.criteria),
               top_children=len(problem.nodes[problem.root].children),
               compile_in_limit_s=round(compile_s, 3))
    _emit(ev="problem", **{k: rec[k] for k in ("n_actions", "n_nodes", "n_robots", "mode")})

    if solver == "cbm":
        from agents.search import solve

        target = spec.get("stop_makespan")
        target_score = None if target is None else ev.score(float(target), 0.0) + 1e-9

        def stop(best_score: float) -> bool:
            if target_score is not None and best_score <= target_score:
                return True
            return time.perf_counter() - t0 >= seconds

        offset = time.perf_counter() - t0

        def progress(t: float, mk: float, c: float) -> None:
            _emit(ev="progress", t=t + offset, mk=mk, c=c, score=ev.score(mk, c))

        res = solve(problem, stop, seed=seed, agents=int(spec.get("agents", 3)),
                    on_progress=progress)
        history = [(t + offset, mk, c) for t, mk, c in res.history]
        rec.update(evaluations=res.stats.get("evaluations"),
                   iterations=res.stats.get("iterations"), agents=res.stats.get("agents"),
                   stage1_in_run_s=res.stats.get("stage1_s"),
                   stopped_at_target=bool(target_score is not None and res.feasible
                                          and ev.score(res.makespan, res.cost) <= target_score))
    elif solver == "cpsat":
        from agents.search.exact import solve_cpsat

        res = solve_cpsat(problem, time_limit=seconds, seed=seed, workers=1)
        history = [(t, mk, c) for t, mk, c in res.history]
        rec["stats"] = {k: res.stats[k] for k in _CPSAT_STATS if k in res.stats}
        rec["evaluations"] = res.stats.get("evaluations")
    else:
        raise ValueError(f"unknown solver {solver!r}")
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    rec.update(status=res.status, feasible=res.feasible, wall_s=wall, cpu_s=cpu,
               history=[[t, mk, c, ev.score(mk, c)] for t, mk, c in history])
    if res.feasible:
        rec.update(makespan_s=res.makespan, cost_kj=res.cost, score=ev.score(res.makespan, res.cost))
        if spec.get("validate", True):
            try:
                viol = _validate(mission, res.plan())
            except Exception as exc:  # noqa: BLE001 - a validator crash is a finding, not fatal
                viol = [f"validator raised {type(exc).__name__}: {exc}"]
            rec["valid"] = None if viol is None else not viol
            rec["violations"] = None if viol is None else viol[:5]
    rec["rss_peak_mb"] = round(_rss_peak_mb(), 1)
    _emit(ev="done", rec=rec)


# =========================================================================== parent side


def _vm_hwm_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_child(spec: dict[str, Any], hard_s: float, setup_timeout_s: float = 900.0,
              label: str = "") -> dict[str, Any]:
    """Run one solver spec in a fresh process; kill it ``hard_s`` seconds after it started its
    timed part (``setup_timeout_s`` before that). Returns the child's record, or one made from
    its progress lines (``killed``: True) when it had to be killed or crashed."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    with tempfile.TemporaryFile(mode="w+", encoding="utf-8") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.bench_exact", "--child"], cwd=ROOT, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, text=True,
            start_new_session=True)
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(json.dumps(spec))
        proc.stdin.close()
        lines: queue.Queue[str | None] = queue.Queue()

        def reader() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.put(line)
            lines.put(None)

        threading.Thread(target=reader, daemon=True).start()
        events: dict[str, Any] = {}
        progress: list[list[float]] = []
        done: dict[str, Any] | None = None
        t_spawn = time.perf_counter()
        deadline = t_spawn + setup_timeout_s
        killed = False
        peak = None
        while True:
            try:
                line = lines.get(timeout=max(0.05, deadline - time.perf_counter()))
            except queue.Empty:
                peak = _vm_hwm_mb(proc.pid)
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                killed = True
                break
            if line is None:
                break
            if not line.startswith("{"):
                continue
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            kind = ev.pop("ev", "")
            if kind == "progress":
                progress.append([ev["t"], ev["mk"], ev["c"], ev["score"]])
            elif kind == "done":
                done = ev["rec"]
            else:
                events[kind] = {**ev, "at": time.perf_counter() - t_spawn}
                if kind == "start":
                    deadline = time.perf_counter() + hard_s
        proc.wait()
        err.seek(0)
        stderr = err.read()
    if done is not None:
        done["spawn_to_start_s"] = round(events.get("start", {}).get("at", 0.0), 3)
        return done
    rec: dict[str, Any] = {"solver": spec["solver"], "seconds": float(spec["seconds"]),
                           "killed": killed, "returncode": proc.returncode,
                           "history": progress, "status": "killed" if killed else "crashed",
                           "rss_peak_mb": None if peak is None else round(peak, 1)}
    if "ready" in events:
        rec["base_rss_mb"] = round(events["ready"].get("base_rss_mb", 0.0), 1)
    for k in ("greedy", "problem"):
        rec.update({a: b for a, b in events.get(k, {}).items() if a != "at"})
    if "start" in events:
        rec["wall_s"] = time.perf_counter() - t_spawn - events["start"]["at"]
    if not killed:
        rec["stderr_tail"] = stderr.strip()[-1500:]
        log(f"  child {label or spec.get('name')} failed (rc {proc.returncode}): "
            f"{stderr.strip()[-600:]}")
    if progress and (killed or not rec.get("feasible")):
        t, mk, c, sc = progress[-1]
        rec.update(makespan_s=mk, cost_kj=c, score=sc, feasible=True, last_progress_s=t)
    return rec


def run_jobs(jobs: Sequence[tuple[str, dict[str, Any], float]], workers: int = WORKERS
             ) -> list[dict[str, Any]]:
    """Run ``(label, spec, hard_s)`` jobs ``workers`` at a time; records in job order."""
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(_run_logged, label, spec, hard) for label, spec, hard in jobs]
        return [f.result() for f in futs]


def _run_logged(label: str, spec: dict[str, Any], hard_s: float) -> dict[str, Any]:
    t = time.perf_counter()
    rec = run_child(spec, hard_s, label=label)
    rec["label"] = label
    log(f"  {label}: {rec.get('status')} makespan {fnum(rec.get('makespan_s'))}, cost "
        f"{fnum(rec.get('cost_kj'))}, score {fnum(rec.get('score'), '.4f')} "
        f"({time.perf_counter() - t:.1f} s)")
    return rec


def fnum(x: Any, spec: str = ".1f") -> str:
    return "—" if not isinstance(x, (int, float)) or not math.isfinite(x) else format(x, spec)


def cbm_hard(seconds: float) -> float:
    """Kill a CBM run this long after it started (a cycle in flight may overrun a little)."""
    return seconds + max(3.0, 0.1 * seconds)


def cpsat_hard(seconds: float) -> float:
    return seconds + 30.0 + 0.5 * seconds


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


# =========================================================================== greenhouse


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
    cases: list[tuple[str, int | None, dict[str, Any] | None, float]] = [
        (f"generated {g_plants} plants", None, gen, g_limit)]
    cases += [(f"setup {s}", s, None, limit) for s in SETUPS]
    jobs = []
    for label, s, g, secs in cases:
        jobs.append((f"{label} cbm", _gh_spec(s, "cbm", secs, ctx.seed, g), cbm_hard(secs)))
        jobs.append((f"{label} cpsat", _gh_spec(s, "cpsat", secs, ctx.seed, g), cpsat_hard(secs)))
    recs = run_jobs(jobs)
    from scenarios.greenhouse import build_greenhouse

    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    for i, (label, s, g, secs) in enumerate(cases):
        cb, cp = recs[2 * i], recs[2 * i + 1]
        mode = cb.get("mode") or cp.get("mode") or "weighted"
        if s is not None:
            m = build_greenhouse(s)
            robots = " + ".join(f"{n} {_SHORT[t]}" for t, n in _count(m["robots"]).items())
            weights = f"{m['criteria']['makespan']:g}/{m['criteria']['cost']:g}"
        else:
            robots, weights = team_text(g_team), "0.5/0.5"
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
                     cb.get("evaluations"), _valid_pair(cb, cp)])
        data.append({"case": label, "setup": s, "generated": g, "mode": mode,
                     "time_limit_s": secs, "cbm": _slim(cb), "cpsat": _slim(cp),
                     "cbm_objective": c_obj, "cpsat_objective": p_obj, "cpsat_bound": bound,
                     "gap_to_cpsat_best_pct": gap_best, "gap_to_cpsat_bound_pct": gap_bound})
    setups = [d for d in data if d["setup"] is not None]
    worst = max((d["gap_to_cpsat_best_pct"] for d in setups
                 if d["gap_to_cpsat_best_pct"] is not None), default=None)
    all_have = all(d["gap_to_cpsat_best_pct"] is not None for d in setups)
    big = data[0]
    big_gap = big["gap_to_cpsat_best_pct"]
    targets = [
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
    text = (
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
    sec = Section(
        title="Greenhouse: CBM against CP-SAT",
        text=text,
        columns=["case", "robots", "weights m/c", "objective", "limit (s)", "CBM makespan (s)",
                 "CBM cost (kJ)", "CBM score", "CP-SAT makespan (s)", "CP-SAT cost (kJ)",
                 "CP-SAT score", "CP-SAT status", "decode", "CP-SAT bound", "Δ CP-SAT best (%)",
                 "gap to bound (%)", "CBM first plan (s)", "CBM evaluations", "valid"],
        rows=rows,
        formats={"CBM makespan (s)": ".1f", "CBM cost (kJ)": ".2f", "CBM score": ".4f",
                 "CP-SAT makespan (s)": ".1f", "CP-SAT cost (kJ)": ".2f", "CP-SAT score": ".4f",
                 "CP-SAT bound": ".4g", "Δ CP-SAT best (%)": "+.2f", "gap to bound (%)": ".1f",
                 "CBM first plan (s)": ".1f", "limit (s)": "g"},
        targets=targets,
        data={"seed": ctx.seed, "time_limit_s": limit, "generated_time_limit_s": g_limit,
              "workers_at_a_time": WORKERS, "cases": data},
        notes=notes,
    )
    _gh_plot(sec, data)
    return sec


def _count(robots: list[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in robots:
        out[r["type"]] = out.get(r["type"], 0) + 1
    return out


def _valid_pair(a: dict[str, Any], b: dict[str, Any]) -> str:
    def w(r: dict[str, Any]) -> str:
        if r.get("killed"):
            return "killed"
        v = r.get("valid")
        return "—" if v is None else ("yes" if v else "NO")
    return f"{w(a)} / {w(b)}"


def _slim(rec: dict[str, Any]) -> dict[str, Any]:
    """A run's record for results.json, with its history thinned to at most 200 points."""
    out = dict(rec)
    h = out.get("history") or []
    if len(h) > 200:
        step = len(h) / 200.0
        out["history"] = [h[int(i * step)] for i in range(200)] + [h[-1]]
    out["history"] = [[round(x, 6) for x in e] for e in out.get("history") or []]
    return out


def _step(ax: Any, hist: Sequence[Sequence[float]], col: int, end: float, **kw: Any) -> None:
    if not hist:
        return
    ts = [h[0] for h in hist] + [max(end, hist[-1][0])]
    ys = [h[col] for h in hist] + [hist[-1][col]]
    lines = ax.step(ts, ys, where="post", **kw)
    # the first plan as a dot, so that a run with a single late plan still shows
    ax.plot(ts[:1], ys[:1], "o", ms=3.5, color=lines[0].get_color())


def _gh_plot(sec: Section, data: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(data)
    cols = 3
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(13, 3.6 * rows), dpi=110)
    axes = list(axes.flat)
    col_of = {"makespan": 1, "cost": 2, "weighted": 3}
    order = [d for d in data if d["setup"] is not None] + [d for d in data if d["setup"] is None]
    for ax, d in zip(axes, order):
        c = col_of[d["mode"]]
        end = d["time_limit_s"]
        _step(ax, d["cbm"].get("history") or [], c, end, color="#e15759", label="CBM (3 agents)")
        _step(ax, d["cpsat"].get("history") or [], c, end, color="#4e79a7", label="CP-SAT")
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
    for ax in axes[n:]:
        ax.axis("off")
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle("Best plan over time, CBM against CP-SAT (lower is better; two runs at a time "
                 "on 2 cores)", fontsize=11)
    save_plot(fig, PLOTS / "greenhouse-vs-cpsat.png", sec)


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
    have_cpsat = cpsat_available()
    cp_recs: dict[str, dict[str, Any]] = {}
    cb_recs: dict[str, dict[str, Any]] = {}
    # CP-SAT first (it often proves the optimum in seconds); each CBM run is queued when its
    # CP-SAT run ends, to stop at a proven optimum (the classic optima are proved too)
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        cbm_futs: dict[str, Future[dict[str, Any]]] = {}
        lock = threading.Lock()

        def submit_cbm(name: str) -> None:
            proven = JOBSHOP_OPTIMA.get(name.split(":", 1)[1])
            cp = cp_recs.get(name) or {}
            if proven is None and cp.get("status") == "optimal":
                proven = cp.get("makespan_s")
            spec = {"name": name, "solver": "cbm", "seconds": limit, "seed": ctx.seed,
                    "agents": 3, "stop_makespan": proven}
            with lock:
                cbm_futs[name] = pool.submit(_run_logged, f"{name} cbm", spec, cbm_hard(limit))

        def cp_done(name: str, fut: Future[dict[str, Any]]) -> None:
            try:
                cp_recs[name] = fut.result()
            except Exception as exc:  # noqa: BLE001 - the CBM run must still be queued
                cp_recs[name] = {"status": f"error: {type(exc).__name__}: {exc}"}
            submit_cbm(name)

        if have_cpsat:
            for name in names:
                spec = {"name": name, "solver": "cpsat", "seconds": limit, "seed": ctx.seed}
                f = pool.submit(_run_logged, f"{name} cpsat", spec, cpsat_hard(limit))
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
                     "optimum" if short in JOBSHOP_OPTIMA else "best known", mk, pct(mk, best),
                     reached, cb.get("wall_s"), cp.get("makespan_s"), pct(cp.get("makespan_s"), best),
                     st.get("cpsat_status", cp.get("status")), st.get("bound_makespan_s"),
                     cp.get("wall_s"), evps, _valid_pair(cb, cp) if cp else _valid_pair(cb, {})])
        data.append({"instance": short, "best_known": best, "proven": short in JOBSHOP_OPTIMA,
                     "cbm_makespan": mk, "cbm_gap_pct": pct(mk, best), "cbm_reached_s": reached,
                     "cpsat_makespan": cp.get("makespan_s"),
                     "cpsat_gap_pct": pct(cp.get("makespan_s"), best),
                     "cbm": _slim(cb), "cpsat": _slim(cp) if cp else None})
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
               Target("within 5 % of the optimum (930) on ft10 at 60 s",
                      "not run (`--quick`)" if ft10 is None else
                      f"{fnum(ft10['cbm_makespan'], '.0f')} ({fnum(ft10['cbm_gap_pct'], '+.2f')} %)",
                      None if ft10 is None else bool(ft10["cbm_gap_pct"] is not None
                                                     and ft10["cbm_gap_pct"] <= 5.0)),
               Target("Brandimarte mk01-mk10: mean gap to the best known within 5 % at 60 s "
                      "(CP-SAT: 1.9 % per the data README)",
                      (f"mean {mean_gap:.2f} % (CP-SAT at the same time: "
                       f"{fnum(cp_mean, '.2f')} %)" if mean_gap is not None and not ctx.quick
                       else "not run (`--quick`: mk01 only, "
                       + (f"{gaps[0]:+.2f} %)" if gaps else "no plan)")),
                      None if ctx.quick or mean_gap is None else mean_gap <= 5.0)]
    text = (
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
        text=text,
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


# =========================================================================== C-MDVRP

AUTHORS_P01 = 577.46
AUTHORS_EVALS_PER_S = 2300


@benchmark("cmdvrp")
def bench_cmdvrp(ctx: Context) -> Section:
    """CBM total travel and makespan on Cordeau's p01-p05 (capacitated, closed) at 10/30/60 s."""
    from scenarios.cmdvrp import BEST_KNOWN, CAPACITATED_NOTE, best_known

    load0 = load_average()
    limit = 10.0 if ctx.quick else 60.0
    marks = [t for t in (10.0, 30.0, 60.0) if t <= limit]
    insts = ["p01", "p01+prec"] if ctx.quick else ["p01", "p02", "p03", "p04", "p05", "p01+prec"]
    jobs = [(f"cmdvrp {i} cap", {"name": f"cmdvrp:{i}:closed:cap", "solver": "cbm",
                                 "seconds": limit, "seed": ctx.seed, "agents": 3},
             cbm_hard(limit)) for i in insts]
    uncap_s = 10.0
    uncap_col = f"uncapacitated travel ({uncap_s:g}-s run)"
    if not ctx.quick:
        # reference runs: let one without a plan at 10 s run on to its first plan (40 s at most)
        jobs += [(f"cmdvrp {i} uncap", {"name": f"cmdvrp:{i}:closed", "solver": "cbm",
                                        "seconds": uncap_s, "seed": ctx.seed, "agents": 3},
                  max(cbm_hard(uncap_s), 40.0)) for i in insts]
    recs = run_jobs(jobs)
    cap = recs[:len(insts)]
    uncap: list[dict[str, Any] | None] = list(recs[len(insts):]) or [None] * len(insts)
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
        row += [c, mk, best, pct(c, best), u_c, evps, evcpu, r.get("wall_s"),
                _valid_pair(r, u) if u else _valid_pair(r, {})]
        rows.append(row)
        data.append({"instance": inst, "best_known": best, "cost_kj": c, "makespan_s": mk,
                     "gap_pct": pct(c, best), "at": at_marks, "evaluations_per_s": evps,
                     "evaluations_per_cpu_s": evcpu, "uncapacitated_cost_kj": u_c,
                     "uncapacitated_makespan_s": u_mk, "cbm": _slim(r),
                     "uncapacitated": _slim(u) if u else None})
    cols = ["instance"]
    fm: dict[str, str] = {}
    for t in marks:
        cols += [f"travel @{t:g} s", f"makespan @{t:g} s"]
        fm[f"travel @{t:g} s"] = ".2f"
        fm[f"makespan @{t:g} s"] = ".1f"
    cols += ["end: travel", "end: makespan", "best known", "gap (%)",
             uncap_col, "evaluations/s", "evaluations/CPU-s",
             "wall (s)", "valid cap / uncap"]
    fm.update({"end: travel": ".2f", "end: makespan": ".1f", "best known": ".2f",
               "gap (%)": "+.2f", uncap_col: ".2f",
               "evaluations/s": ",.0f", "evaluations/CPU-s": ",.0f", "wall (s)": ".1f"})
    p01 = data[0]
    text = (
        "Cordeau's multi-depot instances as missions (`scenarios.cmdvrp`, "
        "`cmdvrp:pNN:closed:cap`: customers are actions at their coordinates with their "
        "service time, each depot's vehicles are robots starting and ending there, Cordeau's "
        "vehicle capacity enforced as payload; `+prec`: the authors' precedence file for p01, "
        "12→33, 21→13, 15→17). Criteria: total travel only (speed 1, 1000 W: *travel* = "
        f"`cost_kj` = route length). One CBM run (3 agents, seed {ctx.seed}) of {limit:g} s per "
        "instance, read off its `history` at " + ", ".join(f"{t:g}" for t in marks) + " s"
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
    sec = Section(title="C-MDVRP: the authors' benchmark", text=text, columns=cols, rows=rows,
                  formats=fm, data={"time_limit_s": limit, "marks_s": marks, "seed": ctx.seed,
                                    "authors_p01": AUTHORS_P01,
                                    "authors_evaluations_per_s": AUTHORS_EVALS_PER_S,
                                    "instances": data},
                  notes=notes)
    _vrp_plot(sec, data, limit)
    return sec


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
        _step(ax, g, 3, d["cbm"].get("wall_s") or limit, label=d["instance"],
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
    save_plot(fig, PLOTS / "cmdvrp-quality.png", sec)


# =========================================================================== entry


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
                      "at_limit", "pct", "load_note", "WORKERS"]
