"""Execution under faults: time from the fault to the revision in force, and completion time
against the fault-free plan and against a hindsight plan.

``python -m benchmarks.bench_execution [--quick] [--seeds 1,2,3] [--time-limit S] [--only
TEXT]`` runs
``mrplan run greenhouse --execute --speedup 50`` (one OS process per robot) per setup, seed
and fault; registered as the ``execution`` section of ``benchmarks.run``.

* fault-free: the same run without a fault; its completion (mission time of the last finish).
* hindsight: the mission planned from scratch knowing the fault from the start: the survivors
  alone for a robot killed, in one process (``solve(..., "cbm")`` on the mission for the
  survivors, the same time limit and seed). A freeze has no hindsight figure here (the robot
  is away for a while only).
* fault -> revision: wall seconds from the launcher's signal to the revision in force
  (acknowledged by every robot alive), from the execution report.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from agents.launcher import free_port

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 50.0
#: the repair's search time: a freeze is noticed after about 0.9 s (the liveliness lease), so
#: 1 s of search put the freeze's fault -> revision at 2.2 s; 0.5 s leaves room for the lease
REPLAN_S = 0.5

#: (label, --faults, the robots left for the hindsight plan, or None)
FAULTS: list[tuple[str, str, list[str] | None]] = [
    ("none", "", None),
    ("kill mm-1 @m300", "kill:mm-1@m300", ["ugv-1", "arm-1"]),
    ("kill ugv-1 @m300", "kill:ugv-1@m300", ["mm-1", "arm-1"]),
    ("freeze mm-1 m300-m900", "stop:mm-1@m300-m900", None),
    # robots in the loop (docs/robots.md): a controller process per robot, 10 % noise on
    # the durations; its death is noticed by its robot (no launcher's signal to time from:
    # fault -> revision counts from the broker seeing the robot withdraw)
    ("zenoh, noise 0.1", "", None),
    ("zenoh, noise 0.1, ugv-1's controller dies @m300", "", ["mm-1", "arm-1"]),
]
#: the runs' own flags, by label (the driver's)
EXTRA: dict[str, list[str]] = {
    "zenoh, noise 0.1": ["--driver", "zenoh", "--noise", "0.1"],
    "zenoh, noise 0.1, ugv-1's controller dies @m300": [
        "--driver", "zenoh", "--noise", "0.1", "--controller-faults", "kill:ugv-1@m300"],
}


def run_one(setup: int, faults: str, seed: int, limit: float, tmp: Path,
            extra: list[str] | None = None) -> dict[str, Any]:
    """One ``mrplan run --execute`` (``extra``: more flags): its execution figures (or its
    error)."""
    out, logs = tmp / "plan.json", tmp / "logs"
    cmd = [sys.executable, "-m", "mrplan", "run", "greenhouse", "--setup", str(setup),
           "--seed", str(seed), "--time-limit", str(limit), "--execute", "--speedup",
           str(SPEEDUP), "--replan-time", str(REPLAN_S), "--no-pictures", "--listen",
           f"tcp/127.0.0.1:{free_port()}", "--out", str(out), "--logs", str(logs)]
    if faults:
        cmd += ["--faults", faults]
    cmd += extra or []
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    rec: dict[str, Any] = {"setup": setup, "faults": faults, "seed": seed, "rc": res.returncode}
    rec["tracebacks"] = [f.name for f in logs.rglob("*.log")
                         if "Traceback" in f.read_text(errors="replace")]
    if res.returncode != 0 or not out.exists():
        rec["error"] = res.stderr[-2000:]
        return rec
    plan = json.loads(out.read_text())
    ex = plan.get("execution", {})
    revs = ex.get("revisions", [])
    rec.update(complete=ex.get("complete"), completion_s=ex.get("completion_s"),
               planned_makespan_s=ex.get("planned_makespan_s"),
               executed_once=ex.get("executed_once"), not_done=len(ex.get("not_done", [])),
               revisions=[{k: r.get(k) for k in ("cause", "fault_to_revision_s", "repair_s",
                                                  "makespan_s", "error")} for r in revs],
               fault_to_revision_s=revs[0].get("fault_to_revision_s") if revs else None)
    return rec


def hindsight(setup: int, robots: list[str], seed: int, limit: float) -> float | None:
    """The makespan of the survivors planned alone from the start (one process)."""
    from agents.roster import roster_problem
    from agents.search.solve import solve
    from agents.search.stop import MaxRuntime
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", setup)
    problem = roster_problem(compile_mission(data, source), robots)
    result = solve(problem, "cbm", stop=MaxRuntime(limit), seed=seed, agents=len(robots))
    return float(result.schedule.makespan) if result.feasible else None


def measure(setups: list[int], seeds: list[int], faults: list[tuple[str, str, list[str] | None]],
            limit: float, log: Any = None, workers: int = 1) -> list[dict[str, Any]]:
    """Every (setup, seed, fault) run, ``workers`` at a time (a run's robots mostly wait on
    the mission clock); then the hindsight plans one at a time, each with the whole core."""
    from concurrent.futures import ThreadPoolExecutor

    jobs = [(setup, seed, label, spec, survivors) for setup in setups for seed in seeds
            for label, spec, survivors in faults]

    def one(job: tuple[int, int, str, str, list[str] | None]) -> dict[str, Any]:
        setup, seed, label, spec, _ = job
        with tempfile.TemporaryDirectory() as d:
            rec = run_one(setup, spec, seed, limit, Path(d), EXTRA.get(label))
        rec["label"] = label
        if log:
            log(f"  setup {setup} seed {seed} {label}: completion "
                f"{rec.get('completion_s')} s, fault->revision "
                f"{rec.get('fault_to_revision_s')} s")
        return rec

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        runs = list(pool.map(one, jobs))
    for rec, (setup, seed, _, _, survivors) in zip(runs, jobs):
        if survivors is not None:
            rec["hindsight_s"] = hindsight(setup, survivors, seed, limit)
    return runs


def _median(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return round(statistics.median(xs), 3) if xs else None


def summarise(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per setup and fault: medians over seeds, against the fault-free run."""
    free = {(r["setup"], r["seed"]): r.get("completion_s") for r in runs if r["label"] == "none"}
    rows = []
    for key in dict.fromkeys((r["setup"], r["label"]) for r in runs):
        rs = [r for r in runs if (r["setup"], r["label"]) == key]
        vs_free = [100 * (r["completion_s"] / free[(r["setup"], r["seed"])] - 1) for r in rs
                   if r.get("completion_s") and free.get((r["setup"], r["seed"]))]
        vs_hind = [100 * (r["completion_s"] / r["hindsight_s"] - 1) for r in rs
                   if r.get("completion_s") and r.get("hindsight_s")]
        vs_plan = [100 * (r["completion_s"] / r["planned_makespan_s"] - 1) for r in rs
                   if r.get("completion_s") and r.get("planned_makespan_s")]
        rows.append({"setup": key[0], "fault": key[1], "vs_plan_pct": _median(vs_plan),
                     "revisions": _median([len(r.get("revisions") or []) for r in rs]),
                     "done": f"{sum(1 for r in rs if r.get('complete'))}/{len(rs)}",
                     "to_revision_s": _median([r.get("fault_to_revision_s") for r in rs]),
                     "completion_s": _median([r.get("completion_s") for r in rs]),
                     "vs_fault_free_pct": _median(vs_free), "vs_hindsight_pct": _median(vs_hind),
                     "clean": all(not r.get("tracebacks") and r.get("rc") == 0 for r in rs)})
    return rows


def _register() -> None:
    try:
        from .common import Context, Section, Target, benchmark
    except ImportError:
        return

    @benchmark("execution", long=True)
    def bench_execution(ctx: Context) -> Section:
        """Execution: fault -> revision in force, completion against fault-free and hindsight."""
        limit = 2.0 if ctx.quick else 5.0
        setups = [4] if ctx.quick else [4, 5]
        seeds = [ctx.seed] if ctx.quick else [1, 2, 3]
        faults = [FAULTS[0], FAULTS[2], FAULTS[4]] if ctx.quick else FAULTS
        workers = 1 if ctx.quick else 2
        runs = measure(setups, seeds, faults, limit, workers=workers)
        rows = summarise(runs)
        cols = ["setup", "fault", "done", "revisions", "fault -> revision (s)",
                "completion (s)", "vs plan %", "vs fault-free %", "vs hindsight %"]
        table = [[r["setup"], r["fault"], r["done"], r["revisions"], r["to_revision_s"],
                  r["completion_s"], r["vs_plan_pct"], r["vs_fault_free_pct"],
                  r["vs_hindsight_pct"]] for r in rows]
        to_rev = [r["to_revision_s"] for r in rows if r["to_revision_s"] is not None]
        hind = [r["vs_hindsight_pct"] for r in rows if r["vs_hindsight_pct"] is not None]
        worst_rev = max(to_rev) if to_rev else None
        worst_hind = max(hind) if hind else None
        return Section(
            title="Execution",
            text=(f"`mrplan run greenhouse --execute --speedup {SPEEDUP:g}` (time limit "
                  f"{limit:g} s, `--replan-time {REPLAN_S:g}`), setups {setups}, seeds {seeds}, {workers} "
                  "run(s) at a time (the hindsight plans after them, one at a time): medians "
                  "over seeds. Completion is the mission time of the last finish; hindsight "
                  "is the survivors planned alone from the start (one process, same limit)."),
            columns=cols, rows=table,
            formats={"fault -> revision (s)": ".2f", "completion (s)": ".1f",
                     "vs plan %": "+.1f", "vs fault-free %": "+.1f",
                     "vs hindsight %": "+.1f"},
            targets=[
                Target("every run ends with every action done once", "yes" if all(
                    r["done"].split("/")[0] == r["done"].split("/")[1] and r["clean"]
                    for r in rows) else "no",
                    all(r["done"].split("/")[0] == r["done"].split("/")[1] for r in rows)),
                Target("fault -> revision in force <= 2 s (median, worst fault)",
                       f"{worst_rev} s", None if worst_rev is None else worst_rev <= 2.0),
                Target("completion within 10 % of hindsight (median, worst fault)",
                       f"{worst_hind} %", None if worst_hind is None else worst_hind <= 10.0)],
            data={"runs": runs, "rows": rows})


_register()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--setups", default="4,5")
    ap.add_argument("--quick", action="store_true", help="setup 4, seed 1, one fault")
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--only", default=None, metavar="TEXT",
                    help="only the faults whose label holds TEXT (e.g. zenoh)")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench-execution.json"))
    args = ap.parse_args(argv)
    quick = args.quick
    seeds = [1] if quick else [int(x) for x in args.seeds.split(",")]
    setups = [4] if quick else [int(x) for x in args.setups.split(",")]
    ap_only = [f for f in FAULTS if args.only in f[0]] if args.only else None
    runs = measure(setups, seeds, ap_only or ([FAULTS[0], FAULTS[2]] if quick else FAULTS),
                   args.time_limit,
                   log=lambda s: print(s, file=sys.stderr, flush=True))
    rows = summarise(runs)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"runs": runs, "rows": rows}, indent=1) + "\n")
    for r in rows:
        print(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
