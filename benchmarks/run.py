"""The benchmark harness: ``python -m benchmarks.run [--quick] [--only NAME ...]``.

Runs the registered benchmarks (``@benchmark("name")`` in :mod:`benchmarks.common`) and
rewrites ``benchmarks/RESULTS.md`` (the machine, then one section per benchmark: what was
measured, a table, the command and the target with PASS/MISS) and ``benchmarks/results.json``
(the same numbers, machine-readable). ``--only`` reruns some sections and keeps the others
from their last run; the long sections (``@benchmark(..., long=True)``: the fault soak, the
execution and flood runs, all of Cordeau's instances) run at full length only with
``--long`` (``make bench LONG=1``), so that ``make bench`` stays within about 45 minutes.
``--quick`` (``make bench QUICK=1``) writes to ``out/bench-quick/`` instead (the committed
files are the full-length runs'), in about 5 min, the long sections in their short form.

Single-threaded on purpose: NUMBA_NUM_THREADS is set to 1 before numba is imported.
"""

from __future__ import annotations

import os

os.environ["NUMBA_NUM_THREADS"] = "1"  # before anything imports numba

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from .common import (  # noqa: E402
    REGISTRY,
    ROOT,
    Context,
    Section,
    Target,
    benchmark,
    load_average,
    log,
    machine_info,
    median_time,
    rate,
    robots_text,
    section_record,
    timed,
    update_results,
    use_output,
    validator,
)
from .genotypes import compile_times, perturbed, valid_pool  # noqa: E402

#: The robot team of every generated greenhouse (setup 4's types, two of each mobile kind).
GEN_ROBOTS = {"ugv": 2, "mobile_manipulator": 2, "stationary_manipulator": 1}
#: Plants per batch group in generated greenhouses (the real one: 20 plants, 5 groups of 4).
PLANTS_PER_GROUP = 4


def generated(plants: int, seed: int = 1) -> dict[str, Any]:
    from scenarios.greenhouse import generate_greenhouse

    return generate_greenhouse(plants, math.ceil(plants / PLANTS_PER_GROUP), GEN_ROBOTS, seed)


@benchmark("schedule_builder")
def bench_schedule_builder(ctx: Context) -> Section:
    """Schedule builder throughput: Evaluator.evaluate and best_insertion per second."""
    from scenarios.greenhouse import build_greenhouse

    main_s = 2.0
    other_s = 0.5 if ctx.quick else 2.0
    rng = np.random.default_rng(ctx.seed)
    log("  compile-time probe (two fresh processes)")
    compile_t = compile_times()

    cases: list[tuple[str, dict[str, Any], float]] = [
        (f"setup {s}", build_greenhouse(s), main_s if s == 4 else other_s) for s in (4, 1, 2, 5)
    ]
    cases.append(("generated 200 plants", generated(200, ctx.seed), other_s))

    rows: list[list[Any]] = []
    data: dict[str, Any] = {"compile": compile_t, "cases": []}
    in_process_first: dict[str, float] = {}
    for label, mission, seconds in cases:
        _time_case(label, mission, seconds, rng, rows, data["cases"], in_process_first)
    data["in_process_first_call"] = in_process_first

    main = next(c for c in data["cases"] if c["problem"] == "setup 4"
                and c["workload"] == "evaluate: random valid genotypes")
    return Section(
        title="Schedule builder throughput",
        text=_schedule_text(main_s, other_s),
        columns=["problem", "plants", "robots", "capacities", "workload", "actions/genotype", "calls/s",
                 "OK calls/s", "OK share", "µs/call", "CPU share", "candidates/call"],
        rows=rows,
        formats={"calls/s": ",.0f", "OK calls/s": ",.0f", "OK share": ".0%", "CPU share": ".0%",
                 "µs/call": ".1f", "actions/genotype": ".0f", "candidates/call": ".0f"},
        targets=[Target(
            ">= 20,000 full evaluations/s on one core (per CPU-second of the process), "
            "setup 4, random valid genotypes",
            f"{main['ok_per_cpu_s']:,.0f} per CPU-second ({main['ok_per_s']:,.0f}/s by the "
            f"wall clock, CPU share {main['cpu_share']:.0%})", main["ok_per_cpu_s"] >= 20000)],
        data=data,
        notes=_schedule_notes(ctx, compile_t, in_process_first, data["cases"]),
    )


def _rates(calls: int, dt: float, cpu: float, ok_share: float) -> dict[str, float]:
    """A timed workload's rates: per second of wall and of CPU time, all calls and OK ones."""
    return {"calls": calls, "seconds": dt, "cpu_seconds": cpu, "cpu_share": cpu / dt,
            "per_s": calls / dt, "per_cpu_s": calls / cpu, "ok_share": ok_share,
            "ok_per_s": calls / dt * ok_share, "ok_per_cpu_s": calls / cpu * ok_share}


def _time_case(label: str, mission: dict[str, Any], seconds: float, rng: np.random.Generator,
               rows: list[list[Any]], cases: list[dict[str, Any]],
               in_process_first: dict[str, float]) -> None:
    """Time one problem's workloads: ``evaluate`` on its genotype pools, then
    ``best_insertion``; a row and a record each. The first problem also times the first call
    of each kernel in this process (``in_process_first``)."""
    from agents.search.greedy import solve_greedy
    from mission.problem import compile_mission
    from mission.schedule import OK, Evaluator

    problem = compile_mission(mission)
    ev = Evaluator(problem)
    if not in_process_first:
        a0 = next(a for a in range(problem.n_actions)
                  if problem.pred_ptr[a] == problem.pred_ptr[a + 1] and problem.capable[a].any())
        empty: list[list[int]] = [[] for _ in problem.robot_ids]
        in_process_first["evaluate_s"], _ = timed(lambda ev=ev, e=empty: ev.evaluate(e))
        in_process_first["best_insertion_s"], _ = timed(
            lambda ev=ev, e=empty, a=a0: ev.best_insertion(e, a))
    log(f"  {label}: greedy plan")
    greedy_s, res = timed(lambda p=problem: solve_greedy(p))
    if not res.feasible:
        raise RuntimeError(f"{label}: the greedy planner found no plan")
    base = [list(r) for r in res.schedule.routes]
    n_pool = 32 if problem.n_actions > 500 else 128
    valid, kept = valid_pool(problem, ev, n_pool, rng)
    capacities = bool(getattr(problem, "has_resources", False))
    perturbed_pool = [perturbed(problem, base, rng, int(rng.integers(1, 4)))
                      for _ in range(n_pool)]
    workloads: list[tuple[str, list[list[list[int]]]]] = [
        ("evaluate: random valid genotypes", valid),
        ("evaluate: greedy plan, 1-3 random moves", perturbed_pool),
    ]
    if label == "setup 4":
        workloads.insert(0, ("evaluate: the greedy plan itself", [base]))
    n_plants = sum(1 for c in mission["tree"]["children"])
    head = {"problem": label, "plants": n_plants, "actions": problem.n_actions,
            "robots": problem.n_robots, "capacities": capacities}
    row_head = [label, n_plants, len(problem.robot_ids), capacities]
    for name, pool in workloads:
        statuses = [ev.evaluate(g)[0] for g in pool]  # warm-up, and the OK share
        ok_share = sum(1 for s in statuses if s == OK) / len(pool)
        size = float(np.mean([sum(len(r) for r in g) for g in pool]))
        k = len(pool)
        calls, dt, cpu = rate(lambda i, ev=ev, pool=pool, k=k: ev.evaluate(pool[i % k]),
                              seconds)
        rows.append([*row_head, name, size, calls / dt, calls / dt * ok_share, ok_share, 1e6 * dt / calls,
                     cpu / dt, None])
        cases.append({**head, "workload": name, "genotypes": k,
                      "valid_draw_share": kept if pool is valid else None,
                      "mean_actions": size, **_rates(calls, dt, cpu, ok_share)})
    _time_insertion(ev, base, n_pool, seconds, rng, rows, cases, head, row_head, greedy_s)


def _time_insertion(ev: Any, base: list[list[int]], n_pool: int, seconds: float,
                    rng: np.random.Generator, rows: list[list[Any]],
                    cases: list[dict[str, Any]], head: dict[str, Any], row_head: list[Any],
                    greedy_s: float) -> None:
    """best_insertion: put a removed action of the greedy plan back."""
    ins_pool: list[tuple[list[list[int]], int]] = []
    for _ in range(n_pool):
        routes = [list(r) for r in base]
        nonempty = [i for i, r in enumerate(routes) if r]
        r = nonempty[int(rng.integers(len(nonempty)))]
        a = routes[r].pop(int(rng.integers(len(routes[r]))))
        ins_pool.append((routes, a))
    found = [ev.best_insertion(rt, a)[0] >= 0 for rt, a in ins_pool]
    k = len(ins_pool)
    e0 = ev.evaluations
    calls, dt, cpu = rate(
        lambda i, ev=ev, pool=ins_pool, k=k: ev.best_insertion(*pool[i % k]), seconds,
        batch=8)
    cand = (ev.evaluations - e0) / calls
    ok_share = sum(found) / k
    size = float(np.mean([sum(len(r) for r in rt) for rt, _ in ins_pool]))
    rows.append([*row_head, "best_insertion (one action back)", size, calls / dt,
                 calls / dt * ok_share, ok_share, 1e6 * dt / calls, cpu / dt, cand])
    cases.append({**head, "workload": "best_insertion", "genotypes": k, "mean_actions": size,
                  **_rates(calls, dt, cpu, ok_share), "candidates_per_call": cand,
                  "greedy_s": greedy_s})


def _schedule_text(main_s: float, other_s: float) -> str:
    return (
        "Full evaluations per second of `Evaluator.evaluate(routes)` (flattening the routes "
        "plus the numba schedule kernel, one thread), on genotypes of realistic plans: "
        "*random valid* = a random branch per plant, a random capable robot per action and "
        "every route following one random topological order of the precedence (the planner's "
        "`topological_order(..., rng)`, which with location capacities releases open claims "
        "before making new ones); the few draws that still fail are redrawn, so all evaluate "
        "OK; "
        "*1-3 random moves* = the greedy plan (`solve_greedy`) with one to three actions "
        "moved to a random position of a random capable robot, as a search operator would "
        "propose (some deadlock; those are detected and cut short). `best_insertion` puts a "
        "random action removed from the greedy plan back at its best place; *candidates/call* "
        "is the insertion positions it counts. Each row is timed over at least "
        + (f"{main_s:g} s" if main_s == other_s else
           f"{main_s:g} s (setup 4) / {other_s:g} s (the others, `--quick`)")
        + " after a warm-up pass over its genotype pool; numba compilation is excluded and "
        "measured below. *capacities*: the mission has location capacities (the greenhouse "
        "setups: 4 workspace holders), so the kernel takes its event-driven path; without "
        "them (the generated greenhouse) it takes the plain one. Rates are by the wall clock; *CPU share* is the process's CPU time "
        "over that wall time (below 100%: other work shared the core). The target is checked "
        "on the rate per CPU-second, which is the wall-clock rate on an unshared core."
    )


def _schedule_notes(ctx: Context, compile_t: dict[str, Any], in_process_first: dict[str, float],
                    cases: list[dict[str, Any]]) -> list[str]:
    """The kernels' first-call times (compile, cache, this process), the generated mission
    and the share of random draws kept."""
    cold, cached = compile_t["cold"], compile_t["cached"]
    return [
        f"One-off numba compile, fresh process with an empty cache: evaluate "
        f"{cold['evaluate_first_s']:.2f} s, best_insertion {cold['best_insertion_first_s']:.2f} s "
        f"more. With the cache filled (every later start): {cached['evaluate_first_s']:.3f} s "
        f"and {cached['best_insertion_first_s']:.3f} s. In this process (cache already warm): "
        f"{in_process_first['evaluate_s']:.3f} s and {in_process_first['best_insertion_s']:.3f} s.",
        f"Generated 200 plants: `generate_greenhouse(200, 50, {GEN_ROBOTS}, seed={ctx.seed})`.",
        "Share of random draws that evaluated OK (and were kept): " + ", ".join(
            f"{c['problem']} {c['valid_draw_share']:.0%}" for c in cases
            if c.get("valid_draw_share") is not None) + ".",
    ]


# --------------------------------------------------------------------------- stage 1


@benchmark("decomposition")
def bench_decomposition(ctx: Context) -> Section:
    """Stage 1 (Algorithm 1) wall time on generated greenhouses."""
    from mission.decompose import decompose
    from mission.problem import compile_mission

    sizes = [100, 300, 1000] + ([] if ctx.quick else [3000])
    runs: list[tuple[int, int]] = []
    for n in sizes:
        runs.append((n, 10))
        if n == 1000:
            runs += [(n, 3), (n, 30)]
    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    problems: dict[int, tuple[Any, float, float]] = {}
    for n, mu in runs:
        if n not in problems:
            gen_s, mission = timed(lambda n=n: generated(n, ctx.seed))
            comp_s, comp_all, problem = median_time(lambda m=mission: compile_mission(m))
            problems[n] = (problem, gen_s, comp_s)
        problem, gen_s, comp_s = problems[n]
        log(f"  {n} plants, mu = {mu}")
        decompose(problem, mu=mu)  # warm-up
        med, all_s, dec = median_time(lambda p=problem, mu=mu: decompose(p, mu=mu))
        best = dec.alternatives[0]
        stationary = sum(1 for node, kids in best.choices.items()
                         if problem.nodes[node].id.startswith("plant(")
                         and problem.nodes[problem.nodes[node].children[kids[0]]].id
                         .startswith("stationary("))
        n_root = len(dec.node_alts[problem.root])
        rows.append([n, problem.n_actions, len(problem.pred_idx), mu, gen_s, comp_s, med,
                     f"{min(all_s):.3f}–{max(all_s):.3f}", n_root, len(best.actions),
                     stationary])
        data.append({"plants": n, "groups": math.ceil(n / PLANTS_PER_GROUP),
                     "actions": problem.n_actions, "precedence_pairs": len(problem.pred_idx),
                     "mu": mu, "generate_s": gen_s, "compile_s": comp_s, "stage1_s": med,
                     "stage1_runs_s": all_s, "root_alternatives": n_root,
                     "best_actions": len(best.actions), "best_stationary_plants": stationary})
    target = next(d for d in data if d["plants"] == 1000 and d["mu"] == 10)
    text = (
        "Wall time of stage 1, `decompose(problem, mu)` (k = 5 root alternatives expanded), "
        "on generated greenhouses (`generate_greenhouse(plants, ceil(plants / 4), "
        f"{GEN_ROBOTS}, seed={ctx.seed})`; 7 actions and 2 XOR children per plant). Median "
        "of 3 runs after a warm-up run; the mission compile (`compile_mission(dict)`, also a "
        "median of 3) and the generation are timed separately and not included."
        + (" `--quick` leaves out 3,000 plants." if ctx.quick else "")
    )
    return Section(
        title="Stage 1 decomposition time",
        text=text,
        columns=["plants", "actions", "precedence pairs", "mu", "generate (s)", "compile (s)",
                 "stage 1 median (s)", "stage 1 runs (s)", "root alternatives",
                 "best: actions", "best: stationary plants"],
        rows=rows,
        formats={"generate (s)": ".3f", "compile (s)": ".3f", "stage 1 median (s)": ".3f"},
        targets=[Target("stage 1 on 1,000 plants, mu = 10, < 1 s",
                        f"{target['stage1_s']:.3f} s", target["stage1_s"] < 1.0)],
        data={"runs": data},
    )


# --------------------------------------------------------------------------- greedy


@benchmark("greedy")
def bench_greedy(ctx: Context) -> Section:
    """The greedy insertion planner on the greenhouse setups 1-5."""
    from agents.search.greedy import solve_greedy
    from mission.problem import compile_mission
    from scenarios.greenhouse import back_of_envelope, build_greenhouse, load_greenhouse_data

    check = validator()
    setups = {int(s["id"]): s for s in load_greenhouse_data()["setups"]}
    solve_greedy(compile_mission(build_greenhouse(4)))  # warm-up: numba cache load
    rows: list[list[Any]] = []
    data: list[dict[str, Any]] = []
    for s in range(1, 6):
        mission = build_greenhouse(s)
        problem = compile_mission(mission)
        med, all_s, res = median_time(lambda p=problem: solve_greedy(p))
        m_w, c_w = mission["criteria"]["makespan"], mission["criteria"]["cost"]
        if not res.feasible:
            rows.append([s, setups[s].get("class"), robots_text(mission["robots"]), f"{m_w:g}/{c_w:g}",
                         None, None, None, None, None, None, med, False])
            data.append({"setup": s, "feasible": False, "wall_s": med})
            continue
        plan = res.plan()
        per_branch: dict[str, int] = {}
        for kids in plan["branches"].values():
            for kid in kids:
                kind = kid.split("(", 1)[0]
                per_branch[kind] = per_branch.get(kind, 0) + 1
        violations = check.check_plan(mission, plan) if check else None
        bounds = back_of_envelope(mission)
        pure = [k for k in ("stationary", "mobile") if per_branch.get(k, 0) == bounds["plants"]]
        lb = bounds[pure[0]]["makespan_lb_s"] if pure else None
        rows.append([s, setups[s].get("class"), robots_text(mission["robots"]), f"{m_w:g}/{c_w:g}",
                     res.makespan, lb, res.cost, per_branch.get("stationary", 0),
                     per_branch.get("mobile", 0), res.stats.get("evaluations"), med,
                     None if violations is None else not violations])
        data.append({"setup": s, "feasible": True, "makespan_s": res.makespan,
                     "cost_kj": res.cost, "branches": per_branch, "makespan_lb_s": lb,
                     "evaluations": res.stats.get("evaluations"),
                     "stage1_s": res.stats.get("stage1_s"), "wall_s": med, "wall_runs_s": all_s,
                     "violations": violations})
    checked = [d for d in data if d.get("violations") is not None]
    all_valid = len(checked) == 5 and all(not d["violations"] for d in checked)
    n_bad = sum(1 for d in data if not d["feasible"] or d.get("violations"))
    text = (
        "`solve_greedy(problem)` (stage 1 with mu = 10, then greedy best insertion of each of "
        "the k = 5 best alternatives in topological order; the best schedule wins) on the "
        "paper's greenhouse setups (20 plants). *stationary* / *mobile* count the plants whose "
        "XOR task took that child (`plan()['branches']`). *makespan LB* is the lower bound of "
        "`back_of_envelope` for plans that send every plant down one branch. Wall time is the "
        "median of 3 runs after a warm-up run; *valid* is the verdict of the independent "
        "validator `tests/validator.py` on the exported plan."
    )
    return Section(
        title="Greedy planner on the greenhouse setups",
        text=text,
        columns=["setup", "class", "robots", "weights m/c", "makespan (s)", "makespan LB (s)",
                 "cost (kJ)", "stationary", "mobile", "evaluations", "wall (s)", "valid"],
        rows=rows,
        formats={"makespan (s)": ".1f", "makespan LB (s)": ".1f", "cost (kJ)": ".2f",
                 "wall (s)": ".3f"},
        targets=[Target(
            "every setup gets a plan that the independent validator accepts",
            "validator unavailable" if check is None else
            ("5/5 valid" if all_valid else f"{5 - n_bad}/5 valid"),
            None if check is None else all_valid)],
        data={"setups": data},
    )


# --------------------------------------------------------------------------- CBM search

from . import (  # noqa: E402  the modules register their sections on import
    bench_cbm,  # noqa: F401  cbm_quality, cbm_vs_greedy, holders_cost
    bench_cmdvrp_full,  # noqa: F401  cmdvrp_full
    bench_console,  # noqa: F401  console
    bench_dist_scale,  # noqa: F401  distributed_at_scale
    bench_exact,  # noqa: F401  greenhouse_vs_cpsat
    bench_exact_shops,  # noqa: F401  jobshop, cmdvrp
    bench_execution,  # noqa: F401  execution
    bench_faults,  # noqa: F401  faults
    bench_floods,  # noqa: F401  floods
    bench_scale,  # noqa: F401  scaling, distributed_scaling
    soak,  # noqa: F401  soak
)

# --------------------------------------------------------------------------- runner


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller sizes, shorter timings "
                    "(about 5 minutes); writes out/bench-quick/, not benchmarks/")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks "
                    "(the other sections of RESULTS.md are kept from their last run)")
    ap.add_argument("--long", action="store_true", help="also the long sections (" + ", ".join(
        n for n, b in REGISTRY.items() if b.long) + "; over an hour more at full length: "
        "without it, RESULTS.md shows their last run)")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = ap.parse_args(argv)
    if args.list:
        for b in REGISTRY.values():
            print(f"{b.name:20s} {'(long) ' if b.long else ''}{b.doc}")
        return 0
    # at full length the long sections only with --long (make bench stays within 45 min)
    names = [n for n, b in REGISTRY.items() if args.long or args.quick or not b.long]
    if args.only:
        unknown = [n for n in args.only if n not in REGISTRY]
        if unknown:
            ap.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(REGISTRY)}")
        names = [n for n in REGISTRY if n in args.only]

    def command(selected: Sequence[str] | None) -> str:
        cmd = "python -m benchmarks.run"
        if args.quick:
            cmd += " --quick"
        if args.seed != 1:
            cmd += f" --seed {args.seed}"
        if args.long and not selected:
            cmd += " --long"
        if selected:
            cmd += " --only " + " ".join(selected)
        return cmd

    # all-NaN rows (actions nobody present can do) make nanmean warn; not news here
    warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)
    machine = machine_info()
    fresh: dict[str, Any] = {}
    out_dir = use_output(args.quick)

    t_all = time.perf_counter()
    for name in names:
        ctx = Context(quick=args.quick, seed=args.seed, command=command([name]))
        log(f"[{name}]")
        t0 = time.perf_counter()
        try:
            sec = REGISTRY[name].fn(ctx)
        except Exception as exc:  # noqa: BLE001 - one broken benchmark must not hide the rest
            tb = traceback.format_exc()
            log(tb)
            sec = Section(
                title=f"{name} (failed)",
                text="The benchmark raised:\n\n```\n" + "\n".join(tb.strip().splitlines()[-8:])
                     + "\n```",
                targets=[Target("runs without error", f"{type(exc).__name__}: {exc}", False)],
            )
        dt = time.perf_counter() - t0
        fresh[name] = section_record(name, sec, ctx, machine, dt)
        for t in sec.targets:
            log(f"  {t.word}: {t.what} — {t.value}  ({dt:.1f} s)")
    machine["load_avg_end"] = load_average()
    results = update_results(fresh, machine, command(args.only),
                             bool(args.only) or len(names) < len(REGISTRY),
                             list(REGISTRY), time.perf_counter() - t_all)
    log(f"wrote {out_dir.relative_to(ROOT)}/RESULTS.md and results.json "
        f"({time.perf_counter() - t_all:.1f} s)")
    missed = [t for s in results["sections"].values() for t in s.get("targets", [])
              if t.get("passed") is False]
    return 1 if (args.strict and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
