"""The fault soak: many ``mrplan run --execute`` runs under random fault schedules, each
checked by the independent validator and the robots' own reports (issue 21, item 3).

``python -m benchmarks.soak [--runs N] [--first-seed S] [--workers W] [--out FILE]``
draws case ``S, S+1, ...`` (``benchmarks.soak_draw``: greenhouse setups 1-5 and generated
greenhouses of 40-200 plants; one to three fault kinds of every kind the grammar has, a robot
coming back, the broker killed, amendments added and cancelled; timed in planning and in
execution), runs them ``W`` at a time (``benchmarks.soak_run``), classifies each
(``benchmarks.soak_check``: valid, impossible-and-reported, invalid, hung, lost, doubled,
orphan) and prints a summary. Every failure is printed with its seed, its schedule and the
one command that replays it:

``python -m benchmarks.soak --replay SEED --mission M --faults F --inject I --time-limit L
--speedup X`` (``--replay SEED`` alone draws the case of SEED again).

Registered as the ``soak`` section of ``benchmarks.run`` (``make bench``; ``QUICK=1``: a
handful of runs). The run directories of failures are kept under ``out/soak/runs``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from .soak_check import CLASSES, judge
from .soak_draw import KINDS, Case, draw, estimate, kinds_of
from .soak_run import Run, bound_s

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "soak"
#: the share of generated greenhouses (40-200 plants) among the cases: they take 2-4 times
#: as long as a setup's run
GENERATED_SHARE = 0.2
#: what counts against the target (impossible-and-reported is a valid outcome)
FAILURES = ("invalid", "hung", "lost", "doubled", "orphan", "error")


def load_scale() -> float:
    """How much the bound stretches on a loaded machine: the load per core, 1 to 3."""
    try:
        per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        return 1.0
    return min(3.0, max(1.0, per_core))


def run_case(case: Case, keep: bool = False, log: Callable[[str], None] | None = None,
             root: Path = OUT) -> dict[str, Any]:
    """One case to its verdict in ``root/runs/seed-N``, removed unless the run failed (or
    ``keep``)."""
    d = root / "runs" / f"seed-{case.seed}"
    shutil.rmtree(d, ignore_errors=True)
    bound = bound_s(case, estimate(case.mission), load_scale())
    try:
        rec = Run(case, d, bound).go()
        verdict = judge(case, rec, d)
    except Exception as exc:  # noqa: BLE001 - the soak's own failure: one run, not all
        log_exc = traceback.format_exc(limit=4)
        rec = {"rc": None, "hung": False, "wall_s": 0.0, "bound_s": bound, "orphans": [],
               "injections": []}
        verdict = {"class": "error", "findings": {"error": [f"the soak failed: {exc!r}: "
                                                            f"{log_exc}"]}}
    out = {"seed": case.seed, "mission": case.mission, "faults": case.faults,
           "inject": case.inject, "kinds": case.kinds, "time_limit": case.time_limit,
           "speedup": case.speedup, "replay": case.replay(), **rec, **verdict,
           "dir": str(d)}
    failed = verdict["class"] in FAILURES
    if not failed and not keep:
        shutil.rmtree(d, ignore_errors=True)
    if log is not None:
        log(line(out))
    return out


def line(r: dict[str, Any]) -> str:
    """One run in a line; a failure with its schedule, first findings and replay command."""
    head = (f"seed {r['seed']:>4} {r['class']:<24} {r['mission']:<16} {r['wall_s']:6.1f} s "
            f"[{', '.join(r['kinds'])}]")
    if r["class"] not in FAILURES:
        return head
    order = [r["class"], *(k for k in FAILURES if k != r["class"])]
    first = [f"    {k}: {r['findings'][k][0][:300]}" for k in order if r["findings"].get(k)]
    return "\n".join([head, f"    faults: {r['faults']!r} inject: {r['inject']!r}", *first,
                      f"    replay: {r['replay']}", f"    logs: {r['dir']}"])


def soak(cases: list[Case], workers: int, keep: bool = False,
         log: Callable[[str], None] | None = None, root: Path = OUT) -> dict[str, Any]:
    """Every case, ``workers`` at a time; the runs and the summary."""
    for c in cases:
        estimate(c.mission)  # the greedy estimates first, in this thread
    t0 = time.monotonic()
    load0 = os.getloadavg()
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        runs = list(pool.map(lambda c: run_case(c, keep, log, root), cases))
    return {"runs": runs, "wall_s": round(time.monotonic() - t0, 1), "workers": workers,
            "load_start": [round(x, 2) for x in load0],
            "load_end": [round(x, 2) for x in os.getloadavg()], **summarise(runs)}


def _stats(xs: list[float]) -> dict[str, Any]:
    xs = sorted(x for x in xs if isinstance(x, (int, float)))
    if not xs:
        return {"n": 0}
    return {"n": len(xs), "median": round(statistics.median(xs), 3),
            "p90": round(xs[min(len(xs) - 1, int(0.9 * len(xs)))], 3), "max": round(xs[-1], 3)}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per class, per fault kind, the times from fault to revision, the failures."""
    classes = {c: sum(1 for r in runs if r["class"] == c) for c in CLASSES}
    per_kind = {}
    for k in KINDS:
        mine = [r for r in runs if k in r["kinds"]]
        per_kind[k] = {"runs": len(mine), **{c: sum(1 for r in mine if r["class"] == c)
                                             for c in CLASSES}}
    execution = [v["fault_to_revision_s"] for r in runs for v in r.get("revisions") or []
                 if v.get("cause", "").startswith(("lost", "back", "delay"))]
    amend = [v["fault_to_revision_s"] for r in runs for v in r.get("revisions") or []
             if v.get("cause", "").startswith("amend")]
    planning = [x for r in runs for x in ((r.get("planning_faults") or {}).get("replan_s") or [])]
    detection = [x for r in runs for xs in (((r.get("planning_faults") or {})
                                             .get("detection_s") or {}).values()) for x in xs]
    return {"n": len(runs), "classes": classes, "per_kind": per_kind,
            "fault_to_revision_s": _stats(execution), "amend_to_revision_s": _stats(amend),
            "planning_detection_s": _stats(detection), "planning_replan_s": _stats(planning),
            "run_wall_s": _stats([r["wall_s"] for r in runs]),
            "wall_over_bound": _stats([r["wall_s"] / r["bound_s"] for r in runs
                                       if not r["hung"] and r["bound_s"]]),
            "missions": sorted({r["mission"].split(":")[0] + (":" + r["mission"].split(":")[1]
                                if r["mission"].startswith("greenhouse") else "")
                                for r in runs}),
            "failures": [{"seed": r["seed"], "class": r["class"], "replay": r["replay"],
                          "finding": r["findings"][r["class"]][0][:400]}
                         for r in runs if r["class"] in FAILURES]}


def markdown(s: dict[str, Any]) -> str:
    """The summary as text: classes, per kind, times, failures with their replay commands."""
    c = s["classes"]
    lines = [f"{s['n']} runs in {s['wall_s']:.0f} s ({s['workers']} at a time; load "
             f"{s['load_start'][0]} at the start, {s['load_end'][0]} at the end): "
             + ", ".join(f"{k} {c[k]}" for k in CLASSES), "",
             "| fault kind | runs | " + " | ".join(CLASSES) + " |",
             "|---" * (len(CLASSES) + 2) + "|"]
    for k, v in s["per_kind"].items():
        lines.append(f"| {k} | {v['runs']} | " + " | ".join(str(v[x]) for x in CLASSES) + " |")
    t = s["fault_to_revision_s"]
    lines += ["", f"Fault to revision in force (execution, wall s): {_txt(t)}; amendment to "
              f"revision: {_txt(s['amend_to_revision_s'])}; planning: detection "
              f"{_txt(s['planning_detection_s'])}, detection to new roster "
              f"{_txt(s['planning_replan_s'])}; run wall time {_txt(s['run_wall_s'])}, over "
              f"its bound {_txt(s['wall_over_bound'])}."]
    for f in s["failures"]:
        lines += ["", f"* seed {f['seed']}: **{f['class']}**: {f['finding']}",
                  f"  `{f['replay']}`"]
    return "\n".join(lines)


def _txt(t: dict[str, Any]) -> str:
    return "none" if not t["n"] else f"median {t['median']}, p90 {t['p90']}, max {t['max']} " \
                                     f"({t['n']})"


def _register() -> None:
    from .common import Context, Section, Target, benchmark

    @benchmark("soak", long=True)
    def bench_soak(ctx: Context) -> Section:
        """Fault soak: random fault schedules, every run checked by the validator."""
        reused = ""
        if ctx.quick and SAVED.is_file():
            # the quick run reuses the last full soak (as faults does): 200 mrplan runs take
            # about an hour on this machine
            s = json.loads(SAVED.read_text())
            n, workers = s["n"], s["workers"]
            reused = (f" Reused from `{SAVED.relative_to(ROOT)}` (the last full soak, "
                      f"`{s['command']}`, at `{s.get('commit', '?')}`).")
        else:
            n, workers = (4, 2) if ctx.quick else (200, 4)
            s = soak([draw(ctx.seed * 10_000 + i, GENERATED_SHARE) for i in range(n)], workers,
                     log=lambda x: print(x, file=sys.stderr, flush=True))
            if not ctx.quick:
                save(s, f"python -m benchmarks.soak --runs {n} --first-seed "
                        f"{ctx.seed * 10_000} --workers {workers} --generated "
                        f"{GENERATED_SHARE:g}")
        c = s["classes"]
        bad = sum(c[k] for k in FAILURES)
        rows = [[k, v["runs"], *(v[x] for x in CLASSES)] for k, v in s["per_kind"].items()]
        rows.append(["all runs", s["n"], *(c[x] for x in CLASSES)])
        text = markdown(s)
        return Section(
            title="Fault soak",
            text=(f"`python -m benchmarks.soak --runs {n} --first-seed {ctx.seed * 10_000} "
                  f"--workers {workers} --generated {GENERATED_SHARE:g}`: `mrplan run --execute` under random fault schedules "
                  "(seeded; missions " + ", ".join(s["missions"]) + "); every run checked by "
                  "`tests/validator.py` against the mission in force and by the robots' "
                  "reports. " + text.split("\n\n")[0] + reused),
            columns=["fault kind", "runs", *CLASSES], rows=rows,
            targets=[Target(f">= {200 if not ctx.quick else n} runs, 0 invalid, 0 hung, 0 lost, "
                            "0 doubled, 0 orphan", f"{s['n']} runs, {bad} failing",
                            s["n"] >= (200 if not ctx.quick else n) and bad == 0),
                     Target("within ~25 min", f"{s['wall_s'] / 60:.1f} min",
                            s["wall_s"] <= 25 * 60 * (1 if not ctx.quick else 0.2))],
            data={k: v for k, v in s.items() if k != "runs"} | {
                "runs": [{k: r.get(k) for k in ("seed", "mission", "faults", "inject", "class",
                                                 "wall_s", "bound_s", "rc", "replay")}
                         for r in s["runs"]]},
            notes=[p for p in text.split("\n\n")[1:] if not p.startswith("|")])


#: the last full soak, for the quick bench (``save``)
SAVED = ROOT / "benchmarks" / "soak-runs.json"
#: what a saved soak keeps of each run
SAVED_FIELDS = ("seed", "mission", "faults", "inject", "kinds", "class", "wall_s", "bound_s",
                "rc", "replay")


def save(s: dict[str, Any], command: str, path: Path = SAVED) -> None:
    """A soak's summary and its runs (their verdicts and revisions, not their findings in
    full) for the quick bench to show again, with the command and commit that made it."""
    import subprocess

    commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    runs = [{k: r.get(k) for k in SAVED_FIELDS} | {"finding": (r.get("findings") or {}).get(
        r["class"], [""])[0][:400] if r["class"] in FAILURES else ""} for r in s["runs"]]
    path.write_text(json.dumps({**s, "runs": runs, "command": command, "commit": commit},
                               indent=1) + "\n")


def cases_of(args: argparse.Namespace) -> list[Case]:
    if args.replay is None:
        return [draw(args.first_seed + i, args.generated) for i in range(args.runs)]
    if args.mission is None:
        return [draw(args.replay, args.generated)]
    return [Case(args.replay, args.mission, args.faults, args.inject, args.time_limit,
                 args.speedup, kinds_of(args.faults, args.inject))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.soak",
                                 description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--generated", type=float, default=GENERATED_SHARE,
                    help="the share of generated greenhouses among the cases drawn")
    ap.add_argument("--replay", type=int, default=None, metavar="SEED")
    ap.add_argument("--mission", default=None, help="greenhouse:N or gen:PLANTS:SEED")
    ap.add_argument("--faults", default="")
    ap.add_argument("--inject", default="")
    ap.add_argument("--time-limit", type=float, default=1.5)
    ap.add_argument("--speedup", type=float, default=400.0)
    ap.add_argument("--keep", action="store_true", help="keep every run's directory")
    ap.add_argument("--out", default=str(OUT / "soak-runs.json"))
    ap.add_argument("--save", action="store_true",
                    help=f"also save the soak for the quick bench ({SAVED.relative_to(ROOT)})")
    ap.add_argument("--from-json", default=None, metavar="F",
                    help="with --save: save the soak of an earlier --out instead of running")
    args = ap.parse_args(argv)
    if args.from_json is not None:
        s = json.loads(Path(args.from_json).read_text())
        if args.save:
            save(s, f"python -m benchmarks.soak --runs {s['n']} --first-seed "
                    f"{min(r['seed'] for r in s['runs'])} --workers {s['workers']} "
                    f"--generated {args.generated:g}")
        print(markdown(s))
        return 1 if any(s["classes"][k] for k in FAILURES) else 0
    try:
        cases = cases_of(args)
    except ValueError as exc:
        ap.error(str(exc))
    s = soak(cases, args.workers, args.keep, log=lambda x: print(x, flush=True))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(s, indent=1) + "\n")
    print(markdown(s))
    return 1 if any(s["classes"][k] for k in FAILURES) else 0


_register()

if __name__ == "__main__":
    sys.exit(main())
