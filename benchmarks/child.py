"""One solver run in a fresh process: the child that runs it and the parent that watches it.

``run_child(spec, hard_s)`` starts ``python -m benchmarks.child`` with the spec on standard
input; the child compiles the mission, runs the solver the spec names (``cbm``, ``cpsat``,
or ``pyvrp`` on a Cordeau instance: ``benchmarks.pyvrp_vrp``)
and reports JSON lines on standard output (``ready``, ``greedy``, ``start``, ``problem``,
``progress``..., ``done``). ``run_jobs`` runs such jobs two at a time on this 2-core machine:
the runs are single-threaded (CP-SAT with ``workers=1``, numba with one thread), so two of
them share the machine without taking each other's core. A fresh process per run gives each
run its own peak memory, and a run that overruns its limit (a CBM cycle is not interrupted by
the stop criterion; a large mission's population seeding does not look at it) is killed at
its hard limit and read off the progress it reported (``killed`` in the records).

Used by ``bench_exact``, ``bench_exact_shops`` and ``bench_scale``. This module must not
import ``benchmarks.run`` (which imports them; see ``bench_cbm``).
"""

from __future__ import annotations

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
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from .common import ROOT, SHORT_TYPES, log, validator
from .records import fnum

#: solver processes at a time (this machine has 2 cores; every run is single-threaded)
WORKERS = 2


# =========================================================================== specs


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
    return " + ".join(f"{k} {SHORT_TYPES.get(t, t)}" for t, k in robots.items() if k)


def generated_spec(plants: int, robots: dict[str, int], seed: int) -> dict[str, Any]:
    """A generated greenhouse: ``plants`` plants in groups of at most the 4 holders."""
    return {"generated": {"plants": plants, "groups": math.ceil(plants / 4), "robots": robots,
                          "seed": seed}}


def cbm_hard(seconds: float) -> float:
    """Kill a CBM run this long after it started (a cycle in flight may overrun a little)."""
    return seconds + max(3.0, 0.1 * seconds)


def cpsat_hard(seconds: float) -> float:
    return seconds + 30.0 + 0.5 * seconds


# =========================================================================== child side


def _emit(**ev: Any) -> None:
    sys.stdout.write(json.dumps(ev, default=float) + "\n")
    sys.stdout.flush()


def _vm_hwm_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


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
    mod = validator()
    return None if mod is None else list(mod.check_plan(mission, plan))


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
        _time_greedy(mission, rec)
        if spec.get("greedy_only"):
            rec["rss_peak_mb"] = round(_rss_peak_mb(), 1)
            _emit(ev="done", rec=rec)
            return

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
        res, history = _run_cbm(problem, ev, spec, rec, t0, c0)
    elif solver == "cpsat":
        res, history = _run_cpsat(problem, spec, rec)
    elif solver == "pyvrp":
        res, history = _run_pyvrp(problem, ev, spec, rec, t0)
    else:
        raise ValueError(f"unknown solver {solver!r}")
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    rec.update(status=res.status, feasible=res.feasible, wall_s=wall, cpu_s=cpu,
               history=[[t, mk, c, ev.score(mk, c)] for t, mk, c in history])
    if res.feasible:
        _record_plan(rec, res, ev, mission, bool(spec.get("validate", True)))
    rec["rss_peak_mb"] = round(_rss_peak_mb(), 1)
    _emit(ev="done", rec=rec)


def _time_greedy(mission: dict[str, Any], rec: dict[str, Any]) -> None:
    """Scaling: compile, stage 1 and the greedy planner timed on their own, before the run."""
    from agents.search.greedy import solve_greedy
    from mission.decompose import decompose
    from mission.problem import compile_mission
    from mission.schedule import Evaluator

    t, c = time.perf_counter(), time.process_time()
    problem = compile_mission(mission)
    rec["compile_s"] = time.perf_counter() - t
    rec["compile_cpu_s"] = time.process_time() - c
    rec.update(n_actions=int(problem.n_actions), n_nodes=len(problem.nodes),
               n_robots=int(problem.n_robots))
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
        from mission.bounds import lower_bound

        assert g.schedule is not None
        lb = lower_bound(problem, [a for r in g.schedule.routes for a in r])
        idle = [i for i, r in enumerate(g.schedule.routes) if not r]
        rec.update(greedy_makespan_s=g.makespan, greedy_cost_kj=g.cost,
                   greedy_score=ev0.score(g.makespan, g.cost), lower_bound_s=lb.value,
                   critical_path_s=lb.critical_path_s, type_bounds_s=lb.per_type_s,
                   greedy_gap=lb.gap(g.makespan), idle_robots=len(idle),
                   greedy_chosen=sum(len(r) for r in g.schedule.routes))
        _score_bound(problem, g.schedule.routes, lb.value, ev0, rec)
        _eval_rates(problem, g.schedule.routes, rec)
        t = time.perf_counter()
        problems = _validate(mission, g.plan())
        rec["greedy_valid"] = None if problems is None else not problems
        rec["greedy_validate_s"] = time.perf_counter() - t
    rec["rss_after_greedy_mb"] = round(_rss_peak_mb(), 1)
    _emit(ev="greedy", **{k: v for k, v in rec.items() if k not in ("solver", "seconds")})


def _score_bound(problem: Any, routes: list[list[int]], makespan_bound: float, ev: Any,
                 rec: dict[str, Any]) -> None:
    """The score's lower bound for the first plan's actions: the makespan bound and the cost
    bound (each action at its cheapest robot, travel ignored), weighted as ``ev.score``; and
    the bound over every choice of ways (``mission.bounds.split_bound``)."""
    from mission.bounds import cost_lower_bound

    cost_lb = cost_lower_bound(problem, [a for r in routes for a in r])
    rec.update(cost_bound_kj=cost_lb, score_bound=ev.score(makespan_bound, cost_lb))
    from mission.bounds import split_bound

    c0 = time.process_time()
    every = split_bound(problem, ev.weights)
    rec.update(split_bound=every.score, split_bound_makespan_s=every.makespan_s,
               split_bound_cost_kj=every.cost_kj, split_bound_cpu_s=time.process_time() - c0)


def _eval_rates(problem: Any, routes: list[list[int]], rec: dict[str, Any],
                budget_s: float = 0.5) -> None:
    """Evaluations per CPU second of the first plan: in full, and incrementally (relocate
    moves of a random action to another robot at its place in time, as the granular
    operators try them; moves out of time order are not counted)."""
    import numpy as np

    from mission.schedule import Evaluator, IncrementalEvaluator

    ev = Evaluator(problem)
    frozen = tuple(tuple(r) for r in routes)
    n, c0 = 0, time.process_time()
    while time.process_time() - c0 < budget_s:
        ev.evaluate(frozen)
        n += 1
    rec["evals_full_per_s"] = n / (time.process_time() - c0)
    inc = IncrementalEvaluator(ev)
    inc.load(frozen)
    base = inc.base
    rng = np.random.default_rng(0)
    placed = [(r, k) for r, route in enumerate(frozen) for k in range(len(route))]
    if base is None or not placed:
        return
    moves = []
    for _ in range(500):  # made first: only the evaluations are timed
        r1, k = placed[int(rng.integers(len(placed)))]
        x = frozen[r1][k]
        others = [r for r in np.flatnonzero(problem.capable[x]) if r != r1]
        if not others:
            continue
        r2 = int(others[int(rng.integers(len(others)))])
        dst = frozen[r2]
        pos = int(np.searchsorted(base.start[list(dst)], base.start[x])) if dst else 0
        moves.append(([(r1, frozen[r1][:k] + frozen[r1][k + 1:]),
                       (r2, dst[:pos] + (x,) + dst[pos:])], [x]))
    if not moves:
        return
    c0 = time.process_time()
    i = 0
    while time.process_time() - c0 < budget_s:
        inc.evaluate(*moves[i % len(moves)], full=False)
        i += 1
    dt = time.process_time() - c0
    rec.update(evals_incremental_per_s=inc.incremental / dt,
               incremental_touched=inc.touched / max(inc.incremental + inc.skipped, 1),
               incremental_skipped=inc.skipped / max(inc.incremental + inc.skipped, 1))


def _run_cbm(problem: Any, ev: Any, spec: dict[str, Any], rec: dict[str, Any], t0: float,
             c0: float) -> tuple[Any, list[tuple[float, float, float]]]:
    """The CBM until the time limit (counted from ``t0``, or from the CPU clock's ``c0``) or
    the spec's ``stop_makespan``."""
    from agents.search import solve
    from agents.search.stop import AnyOf, MaxCpuTime, MaxRuntime

    seconds = float(spec["seconds"])
    target = spec.get("stop_makespan")
    target_score = None if target is None else ev.score(float(target), 0.0) + 1e-9

    def at_target(best_score: float) -> bool:
        return target_score is not None and best_score <= target_score

    offset = time.perf_counter() - t0
    # a MaxRuntime, not a plain function, so that the coalition knows its deadline and stops
    # its intensification at it (with none, a cycle ran on past the limit: docs/search.md);
    # ``"clock": "cpu"``: the same budget in this process's CPU seconds, counted from the
    # same point (the compile included), for runs on a shared machine
    limit: MaxRuntime | MaxCpuTime = MaxRuntime(max(seconds - offset, 0.0))
    if spec.get("clock") == "cpu":
        limit = MaxCpuTime(max(seconds - (time.process_time() - c0), 0.0))
    stop = AnyOf(limit, at_target)

    def progress(t: float, mk: float, c: float) -> None:
        _emit(ev="progress", t=t + offset, mk=mk, c=c, score=ev.score(mk, c))

    res = solve(problem, stop=stop, seed=int(spec.get("seed", 1)), agents=int(spec.get("agents", 3)),
                on_progress=progress)
    history = [(t + offset, mk, c) for t, mk, c in res.history]
    rec.update(evaluations=res.stats.get("evaluations"),
               iterations=res.stats.get("iterations"), agents=res.stats.get("agents"),
               stage1_in_run_s=res.stats.get("stage1_s"),
               stopped_at_target=bool(target_score is not None and res.feasible
                                      and ev.score(res.makespan, res.cost) <= target_score))
    return res, history


def _run_cpsat(problem: Any, spec: dict[str, Any], rec: dict[str, Any]
               ) -> tuple[Any, list[tuple[float, float, float]]]:
    from agents.search.exact import solve_cpsat

    res = solve_cpsat(problem, time_limit=float(spec["seconds"]), seed=int(spec.get("seed", 1)),
                      workers=1)
    history = [(t, mk, c) for t, mk, c in res.history]
    rec["stats"] = {k: res.stats[k] for k in _CPSAT_STATS if k in res.stats}
    rec["evaluations"] = res.stats.get("evaluations")
    return res, history


def _run_pyvrp(problem: Any, ev: Any, spec: dict[str, Any], rec: dict[str, Any], t0: float
               ) -> tuple[Any, list[tuple[float, float, float]]]:
    """PyVRP on the spec's ``instance`` (``benchmarks.pyvrp_vrp``), its routes scheduled by
    mrplan's builder on the spec's mission (``cmdvrp:<instance>:closed:cap``)."""
    from mission.result import Result

    from .pyvrp_vrp import solve_pyvrp

    left = float(spec["seconds"]) - (time.perf_counter() - t0)
    routes, stats = solve_pyvrp(str(spec["instance"]), left, int(spec.get("seed", 1)))
    rec.update(iterations=stats.get("iterations"), pyvrp_feasible=stats.get("pyvrp_feasible"))
    if routes is None:
        return Result(problem, "pyvrp", "infeasible", None, stats=stats), []
    sched = ev.schedule([[problem.action_index[a] for a in r] for r in routes])
    rec["builder_status"] = sched.reason
    if not sched.feasible:
        return Result(problem, "pyvrp", "infeasible", None, stats=stats), []
    took = time.perf_counter() - t0
    return (Result(problem, "pyvrp", "feasible", sched, stats=stats),
            [(took, sched.makespan, sched.cost)])


def _record_plan(rec: dict[str, Any], res: Any, ev: Any, mission: dict[str, Any],
                 validate: bool) -> None:
    rec.update(makespan_s=res.makespan, cost_kj=res.cost, score=ev.score(res.makespan, res.cost))
    if validate:
        try:
            viol = _validate(mission, res.plan())
        except Exception as exc:  # noqa: BLE001 - a validator crash is a finding, not fatal
            viol = [f"validator raised {type(exc).__name__}: {exc}"]
        rec["valid"] = None if viol is None else not viol
        rec["violations"] = None if viol is None else viol[:5]


# =========================================================================== parent side


@dataclass
class _Watch:
    """What the parent read from one child: its events, progress and final record."""

    t_spawn: float
    events: dict[str, Any] = field(default_factory=dict)
    progress: list[list[float]] = field(default_factory=list)
    done: dict[str, Any] | None = None
    killed: bool = False
    peak: float | None = None


def run_child(spec: dict[str, Any], hard_s: float, setup_timeout_s: float = 900.0,
              label: str = "") -> dict[str, Any]:
    """Run one solver spec in a fresh process; kill it ``hard_s`` seconds after it started its
    timed part (``setup_timeout_s`` before that). Returns the child's record, or one made from
    its progress lines (``killed``: True) when it had to be killed or crashed."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    with tempfile.TemporaryFile(mode="w+", encoding="utf-8") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.child"], cwd=ROOT, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, text=True,
            start_new_session=True)
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(json.dumps(spec))
        proc.stdin.close()
        watch = _watch(proc, hard_s, setup_timeout_s)
        proc.wait()
        err.seek(0)
        stderr = err.read()
    if watch.done is not None:
        watch.done["spawn_to_start_s"] = round(watch.events.get("start", {}).get("at", 0.0), 3)
        return watch.done
    return _record_of_failure(spec, watch, proc.returncode, stderr, label)


def _watch(proc: subprocess.Popen[str], hard_s: float, setup_timeout_s: float) -> _Watch:
    """Read the child's lines until it ends, or kill its group at the deadline: the setup
    timeout until it says ``start``, ``hard_s`` after that."""
    lines: queue.Queue[str | None] = queue.Queue()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=reader, daemon=True).start()
    watch = _Watch(t_spawn=time.perf_counter())
    deadline = watch.t_spawn + setup_timeout_s
    while True:
        try:
            line = lines.get(timeout=max(0.05, deadline - time.perf_counter()))
        except queue.Empty:
            watch.peak = _vm_hwm_mb(proc.pid)
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            watch.killed = True
            return watch
        if line is None:
            return watch
        if not line.startswith("{"):
            continue
        try:
            ev = json.loads(line)
        except ValueError:
            continue
        kind = ev.pop("ev", "")
        if kind == "progress":
            watch.progress.append([ev["t"], ev["mk"], ev["c"], ev["score"]])
        elif kind == "done":
            watch.done = ev["rec"]
        else:
            watch.events[kind] = {**ev, "at": time.perf_counter() - watch.t_spawn}
            if kind == "start":
                deadline = time.perf_counter() + hard_s


def _record_of_failure(spec: dict[str, Any], watch: _Watch, returncode: int | None,
                       stderr: str, label: str) -> dict[str, Any]:
    """The record of a child killed at its limit or crashed: what its events and progress
    said, its last progress as its plan."""
    events, progress, killed = watch.events, watch.progress, watch.killed
    rec: dict[str, Any] = {"solver": spec["solver"], "seconds": float(spec["seconds"]),
                           "killed": killed, "returncode": returncode,
                           "history": progress, "status": "killed" if killed else "crashed",
                           "rss_peak_mb": None if watch.peak is None else round(watch.peak, 1)}
    if "ready" in events:
        rec["base_rss_mb"] = round(events["ready"].get("base_rss_mb", 0.0), 1)
    for k in ("greedy", "problem"):
        rec.update({a: b for a, b in events.get(k, {}).items() if a != "at"})
    if "start" in events:
        rec["wall_s"] = time.perf_counter() - watch.t_spawn - events["start"]["at"]
    if not killed:
        rec["stderr_tail"] = stderr.strip()[-1500:]
        log(f"  child {label or spec.get('name')} failed (rc {returncode}): "
            f"{stderr.strip()[-600:]}")
    if progress and (killed or not rec.get("feasible")):
        t, mk, c, sc = progress[-1]
        rec.update(makespan_s=mk, cost_kj=c, score=sc, feasible=True, last_progress_s=t)
    return rec


def run_jobs(jobs: Sequence[tuple[str, dict[str, Any], float]], workers: int = WORKERS
             ) -> list[dict[str, Any]]:
    """Run ``(label, spec, hard_s)`` jobs ``workers`` at a time; records in job order."""
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(run_logged, label, spec, hard) for label, spec, hard in jobs]
        return [f.result() for f in futs]


def run_logged(label: str, spec: dict[str, Any], hard_s: float) -> dict[str, Any]:
    """One job, its outcome logged in one line."""
    t = time.perf_counter()
    rec = run_child(spec, hard_s, label=label)
    rec["label"] = label
    log(f"  {label}: {rec.get('status')} makespan {fnum(rec.get('makespan_s'))}, cost "
        f"{fnum(rec.get('cost_kj'))}, score {fnum(rec.get('score'), '.4f')} "
        f"({time.perf_counter() - t:.1f} s)")
    return rec


def _main(argv: Sequence[str]) -> int:
    if argv:
        print("usage: python -m benchmarks.child < spec.json  (used by the benchmark runner; "
              "run the sections with python -m benchmarks.run --only NAME)", file=sys.stderr)
        return 2
    _child(json.loads(sys.stdin.read()))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
