"""Faults on the distributed runtime: detection, replan time and quality under each kind.

``python -m benchmarks.bench_faults [--quick] [--seeds 1,2,3] [--time-limit S] [--out F]``
runs ``mrplan run greenhouse`` (one OS process per robot on loopback Zenoh) once per fault
kind and seed, plus the fault-free run at the same seed and time limit, and the survivors
planned alone from the start (``--robots``) as the best a smaller team could do. It prints a
markdown table and writes the raw figures as JSON. Registered as the ``faults`` section for
``benchmarks.run`` too (``from . import bench_faults`` there).

Score: ``Evaluator.score`` of the *full* mission (the criteria-weighted objective the search
minimises, lower is better), so that plans of smaller teams compare on one scale.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from agents.launcher import free_port

from .common import validator

ROOT = Path(__file__).resolve().parents[1]

#: (label, setup, --faults, extra arguments)
KINDS: list[tuple[str, int, str, list[str]]] = [
    ("none", 4, "", []),
    ("kill mm-1 @5", 4, "kill:mm-1@5", []),
    ("kill ugv-1 @5", 4, "kill:ugv-1@5", []),
    ("freeze mm-1 @5", 4, "stop:mm-1@5-1000", []),
    ("freeze mm-1 3-6 s, woken", 4, "stop:mm-1@3-6", []),
    ("drop 0.3", 4, "drop:0.3", []),
    ("delay 0.5 s", 4, "delay:0.5", []),
    ("corrupt 0.05", 4, "corrupt:0.05", []),
    ("partition ugv-1 | mm-1+arm-1 2-8 s", 4, "partition:ugv-1|mm-1+arm-1@2-8", []),
    ("drop 0.3 + corrupt 0.05 + partition 2-8 s", 4,
     "drop:0.3,corrupt:0.05,partition:ugv-1|mm-1+arm-1@2-8", []),
    ("survivors only: ugv-1, arm-1", 4, "", ["--robots", "ugv-1,arm-1"]),
    ("survivors only: mm-1, arm-1", 4, "", ["--robots", "mm-1,arm-1"]),
    ("none", 5, "", []),
    ("kill mm-1 @5", 5, "kill:mm-1@5", []),
    ("survivors only: ugv-1, arm-1", 5, "", ["--robots", "ugv-1,arm-1"]),
]


def run_one(setup: int, faults: str, extra: list[str], seed: int, limit: float,
            tmp: Path) -> dict[str, Any]:
    from mission.plan import export_mission
    from mission.problem import compile_mission
    from mission.schedule import Evaluator
    from scenarios import resolve

    out, logs = tmp / "plan.json", tmp / "logs"
    cmd = [sys.executable, "-m", "mrplan", "run", "greenhouse", "--setup", str(setup),
           "--seed", str(seed), "--time-limit", str(limit), "--no-pictures",
           "--listen", f"tcp/127.0.0.1:{free_port()}", "--out", str(out), "--logs", str(logs),
           *extra]
    if faults:
        cmd += ["--faults", faults]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t0
    rec: dict[str, Any] = {"setup": setup, "faults": faults, "extra": extra, "seed": seed,
                           "rc": res.returncode, "run_wall_s": round(wall, 2)}
    tracebacks = [f.name for f in logs.rglob("*.log") if "Traceback" in f.read_text(errors="replace")]
    rec["tracebacks"] = tracebacks + (["launcher"] if "Traceback" in res.stderr else [])
    if res.returncode != 0 or not out.exists():
        rec["error"] = res.stderr[-2000:]
        return rec
    plan = json.loads(out.read_text())
    data, source = resolve("greenhouse", setup)
    base = compile_mission(data, source)
    ev = Evaluator(base)
    val = validator()
    rec.update({
        "makespan_s": plan["makespan_s"], "cost_kj": plan["cost_kj"],
        "score": ev.score(plan["makespan_s"], plan["cost_kj"]),
        "valid": None if val is None else val.check_plan(export_mission(base), plan) == [],
        "roster": plan.get("roster"), "evaluations": plan["stats"].get("evaluations"),
        "planning_s": plan["stats"].get("planning_s"),
        "mobile_plants": sum(1 for b in plan.get("branches", {}).values()
                             if b and b[0].startswith("mobile")),
    })
    f = plan["stats"].get("faults") or {}
    rec["detection_s"] = f.get("detection_s", {})
    rec["replan_s"] = f.get("replan_s", [])
    rec["resume_s"] = f.get("resume_s", [])
    rec["link"] = f.get("link", {})
    rec["rosters"] = [(r["revision"], r["robots"]) for r in f.get("rosters", [])]
    rec["acks"] = plan["stats"].get("consensus", {}).get("acks")
    return rec


def measure(seeds: list[int], limit: float, log: Any = None) -> list[dict[str, Any]]:
    runs: list[dict[str, Any]] = []
    for seed in seeds:
        for label, setup, faults, extra in KINDS:
            with tempfile.TemporaryDirectory(prefix="mrplan-faults-") as d:
                rec = run_one(setup, faults, extra, seed, limit, Path(d))
            rec["label"] = label
            runs.append(rec)
            if log is not None:
                log(f"setup {setup} seed {seed} {label}: "
                    + (f"{rec['makespan_s']:.1f} s / {rec['cost_kj']:.2f} kJ, score "
                       f"{rec['score']:.4f}, valid {rec['valid']}, detection "
                       f"{rec['detection_s']}, replan {rec['replan_s']}, resume "
                       f"{rec['resume_s']}" if "score" in rec else f"FAILED rc {rec['rc']}"))
    return runs


def _med(xs: list[float]) -> float | None:
    return round(statistics.median(xs), 4) if xs else None


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    kill = [x for r in runs for x in r.get("detection_s", {}).get("kill", [])]
    stop = [x for r in runs for x in r.get("detection_s", {}).get("stop", [])]
    cont = [x for r in runs for x in r.get("detection_s", {}).get("cont", [])]
    replan = [x for r in runs for x in r.get("replan_s", [])]
    resume = [x for r in runs for x in r.get("resume_s", [])]
    rows = []
    for label, setup, _faults, _extra in KINDS:
        mine = [r for r in runs if r.get("label") == label and r["setup"] == setup]
        ok = [r for r in mine if "score" in r]
        free = {r["seed"]: r for r in runs if r.get("label") == "none" and r["setup"] == setup
                and "score" in r}
        losses = [100.0 * (r["score"] - free[r["seed"]]["score"]) / free[r["seed"]]["score"]
                  for r in ok if r["seed"] in free]
        # makespan and cost of the run with the median score (one plan, not two medians)
        mid = sorted(ok, key=lambda r: r["score"])[(len(ok) - 1) // 2] if ok else None
        rows.append({
            "setup": setup, "label": label, "runs": len(mine), "valid": sum(1 for r in ok if r["valid"]),
            "makespan_s": None if mid is None else round(mid["makespan_s"], 1),
            "cost_kj": None if mid is None else round(mid["cost_kj"], 2),
            "score": _med([r["score"] for r in ok]),
            "scores": {r["seed"]: round(r["score"], 4) for r in ok},
            "mean_score": round(statistics.fmean([r["score"] for r in ok]), 4) if ok else None,
            "loss_pct": round(statistics.fmean(losses), 1) if losses else None,
            "tracebacks": sum(len(r.get("tracebacks", [])) for r in mine),
        })
    return {"detection_kill_s": _med(kill), "detection_freeze_s": _med(stop),
            "detection_wake_s": _med(cont), "replan_s": _med(replan), "resume_s": _med(resume),
            "n": {"kill": len(kill), "freeze": len(stop), "wake": len(cont),
                  "replan": len(replan), "resume": len(resume)},
            "samples": {"kill": kill, "freeze": stop, "wake": cont, "replan": replan,
                        "resume": resume},
            "rows": rows}


def markdown(summary: dict[str, Any], seeds: list[int], limit: float) -> str:
    lines = [f"Greenhouse, seeds {', '.join(map(str, seeds))}, time limit {limit:g} s, faults "
             "at 5 s. Score: `Evaluator.score` of the full mission, lower is better; per "
             "seed, and its mean; makespan and cost of the median-score run; loss: mean over "
             "the seeds of the score against the fault-free run of the same seed.", "",
             "| setup | fault | valid | score per seed | mean score | makespan (s) | cost (kJ) "
             "| loss |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in summary["rows"]:
        loss = "" if r["loss_pct"] is None else f"{r['loss_pct']:+.1f} %"
        per = " / ".join(f"{v:.3f}" for _, v in sorted(r["scores"].items()))
        label = r["label"].replace("|", "\\|")
        lines.append(f"| {r['setup']} | {label} | {r['valid']}/{r['runs']} | {per} | "
                     f"{r['mean_score'] or 0:.3f} | {r['makespan_s'] or 0:.1f} | "
                     f"{r['cost_kj'] or 0:.2f} | {loss} |")
    n = summary["n"]

    def ms(x: float | None) -> str:
        return "-" if x is None else f"{1000 * x:.0f} ms"

    lines += ["", f"Detection (median): kill {ms(summary['detection_kill_s'])} ({n['kill']} "
              f"runs), freeze {ms(summary['detection_freeze_s'])} ({n['freeze']}), wake-up "
              f"{ms(summary['detection_wake_s'])} ({n['wake']}); detection to new roster "
              f"{ms(summary['replan_s'])} ({n['replan']}); new roster to every survivor "
              f"searching again {ms(summary['resume_s'])} ({n['resume']})."]
    return "\n".join(lines)


def _register() -> None:
    try:
        from .common import Context, Section, Target, benchmark
    except ImportError:
        return

    @benchmark("faults")
    def bench_faults(ctx: Context) -> Section:
        """Faults: detection, replan time, quality under each fault kind (mrplan run)."""
        limit = 10.0
        reused = ""
        if ctx.quick and SAVED.is_file():
            # the quick run reuses the last full measurement (like holders_cost reuses make
            # paper's runs): 45 mrplan runs do not fit in QUICK's five minutes
            old = json.loads(SAVED.read_text())
            seeds, limit, runs = old["seeds"], old["time_limit_s"], old["runs"]
            reused = (f" Reused from `{SAVED.relative_to(ROOT)}` (the last full run, "
                      "`python -m benchmarks.bench_faults --out benchmarks/faults-runs.json`).")
        else:
            seeds = [ctx.seed] if ctx.quick else [1, 2]
            runs = measure(seeds, limit)
            SAVED.write_text(json.dumps({"seeds": seeds, "time_limit_s": limit, "runs": runs},
                                        indent=1) + "\n")
        s = summarise(runs)
        cols = ["setup", "fault", "valid", "makespan (s)", "cost (kJ)", "mean score", "loss %"]
        rows = [[r["setup"], r["label"], f"{r['valid']}/{r['runs']}", r["makespan_s"],
                 r["cost_kj"], r["mean_score"], r["loss_pct"]] for r in s["rows"]]
        ok = all(r["valid"] == r["runs"] and not r["tracebacks"] for r in s["rows"])
        return Section(
            title="Faults", text=markdown(s, seeds, limit).split("\n\n")[0] + reused,
            columns=cols,
            rows=rows, formats={"makespan (s)": ".1f", "cost (kJ)": ".2f", "mean score": ".3f",
                                "loss %": "+.1f"},
            targets=[Target("every faulty run ends with a valid plan, no traceback",
                            "yes" if ok else "no", ok),
                     Target("a freeze noticed within ~3 s",
                            f"{s['detection_freeze_s']} s", None if s["detection_freeze_s"]
                            is None else s["detection_freeze_s"] < 3.0)],
            data={"summary": {k: v for k, v in s.items() if k != "rows"}, "runs": runs},
            notes=[markdown(s, seeds, limit).split("\n\n")[1]])


SAVED = ROOT / "benchmarks" / "faults-runs.json"

_register()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--quick", action="store_true", help="seed 1 only")
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--out", default=str(ROOT / "out" / "bench-faults.json"))
    ap.add_argument("--from-json", default=None, metavar="F",
                    help="summarise the runs of an earlier --out instead of running")
    args = ap.parse_args(argv)
    if args.from_json:
        old = json.loads(Path(args.from_json).read_text())
        s = summarise(old["runs"])
        print(markdown(s, old["seeds"], old["time_limit_s"]))
        return 0
    seeds = [1] if args.quick else [int(x) for x in args.seeds.split(",")]
    runs = measure(seeds, args.time_limit, log=lambda s: print(s, file=sys.stderr, flush=True))
    s = summarise(runs)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"seeds": seeds, "time_limit_s": args.time_limit,
                                          "summary": s, "runs": runs}, indent=1) + "\n")
    print(markdown(s, seeds, args.time_limit))
    return 0


if __name__ == "__main__":
    sys.exit(main())
