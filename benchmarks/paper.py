"""The paper's experiment: ``python -m benchmarks.paper [--time-limit S] [--agents N] [--seed S]
[--quick]`` (``make paper``).

Runs the CBM on the five greenhouse setups, with the workspace's four holders (the default model)
and without them (the paper's model), the greedy planner beside each, and the best plan that
leaves every plant to the mobile manipulator (the CBM on the mission with the stationary robots
removed); writes ``benchmarks/PAPER.md`` (the tables, the paper's findings checked one by one,
the cost of the holder rule), ``benchmarks/plots/paper-front-setupN.png`` and
``benchmarks/plots/paper-occupancy-setup4.png``, and caches the holder figures in
``benchmarks/results.json`` as the ``holders_cost`` section (``benchmarks.run`` reuses them).

Default 30 s per run (the time limit covers the whole solve), 3 agents, seed 1: about 5.5
minutes; ``--quick`` 8 s per run, about 1.5 minutes. One search at a time, one thread.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before anything imports numba

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from .bench_cbm import (  # noqa: E402
    HOLDERS_COLUMNS,
    HOLDERS_FORMATS,
    PAPER_COSTLIER,
    PAPER_SLOWER,
    SETUPS,
    greenhouse,
    holders_section,
    mm_work_s,
    paper_provenance,
    run_cbm,
    run_greedy,
    strip,
)
from .common import (  # noqa: E402
    HERE,
    PLOTS,
    Context,
    load_average,
    load_results,
    log,
    machine_info,
    machine_markdown,
    markdown_table,
    section_record,
    write_results,
)

PAPER_MD = HERE / "PAPER.md"
FRONT_PNG = "paper-front-setup{}.png"
OCC_PNG = "paper-occupancy-setup4.png"


def _bounds() -> dict[int, dict[str, Any]]:
    from scenarios.greenhouse import back_of_envelope

    return {s: back_of_envelope(greenhouse(s)) for s in SETUPS}


# --------------------------------------------------------------------------- tables

MODEL_COLUMNS = ["setup", "robots", "weights m/c", "planner", "makespan (s)", "cost (kJ)",
                 "stationary", "mobile", "plants in ws (peak)", "wall (s)", "evaluations",
                 "valid"]
MODEL_FORMATS = {"makespan (s)": ",.1f", "cost (kJ)": ",.2f", "wall (s)": ".1f"}


def model_rows(runs: dict[Any, Any], holders: bool) -> list[list[Any]]:
    rows = []
    for s in SETUPS:
        for kind in ("cbm", "greedy"):
            r = runs[kind, s, holders]
            label = "CBM" if kind == "cbm" else "greedy"
            rows.append([s, r["robots"], r["criteria"], label, r.get("makespan_s"),
                         r.get("cost_kj"), r.get("stationary"), r.get("mobile"),
                         r.get("ws_peak"), r["wall_s"], r.get("evaluations"), r.get("valid")])
    return rows


def _yes(flag: bool) -> str:
    return "**yes**" if flag else "**no**"


def findings(runs: dict[Any, Any], am: dict[str, Any], bounds: dict[int, dict[str, Any]]
             ) -> tuple[list[list[Any]], dict[str, Any], list[str]]:
    """The paper's findings against both models: table rows, the raw verdicts, the text."""
    lb_am = bounds[5]["mobile"]["makespan_lb_s"]
    work = mm_work_s()
    verdict, cells = _verdicts(runs, am, lb_am, work)
    rows = _finding_rows(verdict, cells, am, lb_am)
    text = _sizes_text(verdict, bounds) + _splits_text(verdict, am, lb_am, work)
    return rows, verdict, text


def _verdicts(runs: dict[Any, Any], am: dict[str, Any], lb_am: float, work: float
              ) -> tuple[dict[str, Any], dict[str, list[str]]]:
    """Per model ("with" / "without" holders) the raw verdict on each finding, and the
    table cells that show it."""
    verdict: dict[str, Any] = {}
    cells: dict[str, list[str]] = {k: [] for k in ("f1", "f2", "f3", "f4", "f5")}
    for holders in (True, False):
        c = {s: runs["cbm", s, holders] for s in SETUPS}
        key = "with" if holders else "without"
        slower = c[1]["makespan_s"] / c[2]["makespan_s"] - 1.0
        costlier = c[2]["cost_kj"] / c[1]["cost_kj"]
        st3, mo3 = c[3]["stationary"], c[3]["mobile"]
        st4, mo4 = c[4]["stationary"], c[4]["mobile"]
        mk5 = c[5]["makespan_s"]
        best_am = min(lb_am, am["makespan_s"]) if am.get("makespan_s") else lb_am
        v = {
            "setup1_slower_pct": round(100 * slower, 3),
            "setup1_slower": slower > 0,
            "setup1_slower_size": abs(slower - PAPER_SLOWER) <= 0.20,
            "setup2_costlier_x": round(costlier, 4),
            "setup2_costlier": costlier > 1,
            "setup2_costlier_size": PAPER_COSTLIER / 1.5 <= costlier <= PAPER_COSTLIER * 1.5,
            "setup3_stationary": st3, "setup3_all_stationary": mo3 == 0,
            "setup4_split": [st4, mo4], "setup4_balanced": st4 > 0 and mo4 > 0,
            "setup5_makespan_s": mk5, "setup5_split": [c[5]["stationary"], c[5]["mobile"]],
            "setup5_beats_all_mobile": mk5 < best_am - 1e-6,
            "setup5_below_mm_work": mk5 < work,
        }
        verdict[key] = v
        cells["f1"].append(f"{100 * slower:+.0f} % ({c[1]['makespan_s']:,.0f} s against "
                           f"{c[2]['makespan_s']:,.0f} s)")
        cells["f2"].append(f"{costlier:.1f}× ({c[2]['cost_kj']:,.1f} kJ against "
                           f"{c[1]['cost_kj']:,.1f} kJ)")
        cells["f3"].append(f"{st3} of 20 stationary")
        cells["f4"].append(f"{st4} stationary, {mo4} mobile")
        cells["f5"].append(f"{mk5:,.1f} s with {c[5]['stationary']} stationary, "
                           f"{c[5]['mobile']} mobile")
    return verdict, cells


def _both(verdict: dict[str, Any], flag: str) -> bool:
    return bool(verdict["with"][flag] and verdict["without"][flag])


def _word(verdict: dict[str, Any], flag: str, size: str | None = None) -> str:
    if not (verdict["with"][flag] or verdict["without"][flag]):
        return "not reproduced"
    if not _both(verdict, flag):
        return "reproduced in one model only"
    if size is None:
        return "reproduced"
    if verdict["with"][size] and verdict["without"][size]:
        return "reproduced"
    return "direction reproduced, size not"


def _finding_rows(verdict: dict[str, Any], cells: dict[str, list[str]], am: dict[str, Any],
                  lb_am: float) -> list[list[Any]]:
    return [
        ["1. setup 1 (arm + 2 UGVs) slower than setup 2 (2 mobile manipulators)", "+57 %",
         *cells["f1"], _word(verdict, "setup1_slower", "setup1_slower_size")],
        ["2. setup 1 far cheaper: setup 2 costs n × setup 1", "16×", *cells["f2"],
         _word(verdict, "setup2_costlier", "setup2_costlier_size")],
        ["3. setup 3 (cost only): every plant through the stationary branch", "20 of 20",
         *cells["f3"], _word(verdict, "setup3_all_stationary")],
        ["4. setup 4 (50-50): balances the two branches", "both used", *cells["f4"],
         _word(verdict, "setup4_balanced")],
        [f"5. setup 5 (makespan only): the paper leaves every plant to the mobile manipulator; "
         f"mrplan must beat any all-mobile plan (≥ {lb_am:,.1f} s; best found "
         f"{am.get('makespan_s', float('nan')):,.1f} s)", "all mobile", *cells["f5"],
         "mrplan does better" if _both(verdict, "setup5_beats_all_mobile") else
         ("better in one model only" if (verdict["with"]["setup5_beats_all_mobile"]
                                         or verdict["without"]["setup5_beats_all_mobile"])
          else "not better")],
    ]



def _sizes_text(verdict: dict[str, Any], bounds: dict[int, dict[str, Any]]) -> list[str]:
    """Findings 1 and 2: why the sizes differ from the paper's."""
    b1, b2 = bounds[1]["stationary"], bounds[2]["mobile"]
    text = []
    w, wo = verdict["with"], verdict["without"]

    if (_both(verdict, "setup1_slower")
            and not (w["setup1_slower_size"] and wo["setup1_slower_size"])):
        text.append(
            f"**Findings 1 and 2, the size.** Setup 1 is slower and far cheaper, as in the "
            f"paper, but {w['setup1_slower_pct']:+.0f} % (with holders) and "
            f"{wo['setup1_slower_pct']:+.0f} % (without) slower, not +57 %. That is the "
            "reconstructed model, not the search: the paper gives neither the geometry nor "
            "the arm's durations (scenario README, *Modelling choices*). Here the arm's "
            "operation on a plant lasts as long as the mobile manipulator's two sides (10 s per "
            "unit operation), batching only synchronises a group and gives no speed-up, and "
            "prep and ready add 10 s each: the one arm has "
            f"{b1['arm_work_s']:,.0f} s of work, so no setup-1 plan is shorter than "
            f"{b1['makespan_lb_s']:,.1f} s, while the two mobile manipulators share "
            f"{bounds[2]['mobile']['mm_work_s']:,.0f} s (setup 2 ≥ {b2['makespan_lb_s']:,.1f} s). "
            f"The bounds alone put setup 1 at least "
            f"{100 * (b1['makespan_lb_s'] / b2['makespan_lb_s'] - 1):+.0f} % above setup 2's "
            "bound; the "
            "paper's +57 % needs its batch to speed the arm up by an amount it does not state."
        )
    if _both(verdict, "setup2_costlier"):
        size = ("matches the paper's 16× within a factor 1.5"
                if w["setup2_costlier_size"] and wo["setup2_costlier_size"] else
                "differs from the paper's 16×")
        text.append(
            f"The cost ratio ({w['setup2_costlier_x']:.1f}× with holders, "
            f"{wo['setup2_costlier_x']:.1f}× without) {size}: it is set by the powers (400 W "
            f"against 30 W, the arm free) and the bounds give {b2['cost_lb_kj']:.1f} / "
            f"{b1['cost_lb_kj']:.1f} = {b2['cost_lb_kj'] / b1['cost_lb_kj']:.1f}×; a "
            "setup-1 plan dearer than its bound (empty UGV drives out and back) brings the "
            "ratio down."
        )
    return text


def _splits_text(verdict: dict[str, Any], am: dict[str, Any], lb_am: float, work: float
                 ) -> list[str]:
    """Findings 3 to 5: the plants' split between the branches and setup 5's makespan."""
    text = []
    w, wo = verdict["with"], verdict["without"]

    if not _both(verdict, "setup3_all_stationary"):
        text.append(
            f"**Finding 3 not fully reproduced**: setup 3's plan sends {w['setup3_stationary']} "
            f"(with holders) and {wo['setup3_stationary']} (without) of 20 plants through the "
            "stationary branch. In this model the stationary branch is the cheaper one for "
            "every plant (0.9-1.9 kJ against 8-40 kJ), so an all-stationary plan is the "
            "cost optimum; a run that ends with a mobile plant had not yet found it."
        )
    if not _both(verdict, "setup4_balanced"):
        text.append(
            f"**Finding 4 not reproduced in both models**: setup 4 takes "
            f"{w['setup4_split'][0]}/{w['setup4_split'][1]} (with holders) and "
            f"{wo['setup4_split'][0]}/{wo['setup4_split'][1]} (without) stationary/mobile. "
            "With the weights 50-50 on normalised criteria the front's knee decides; see "
            "the front pictures."
        )
    else:
        lopsided = min(w["setup4_split"] + wo["setup4_split"]) < 5
        text.append(
            f"**Finding 4**: setup 4 splits the plants {w['setup4_split'][0]}/"
            f"{w['setup4_split'][1]} (with holders) and {wo['setup4_split'][0]}/"
            f"{wo['setup4_split'][1]} (without), stationary/mobile: the 50-50 weights on "
            "normalised criteria pick a plan between the extremes of the front"
            + (", though not an even split: each plant sent to the mobile manipulator "
               "costs 8-40 kJ against 0.9-1.9 kJ and saves at best its share of the arm's "
               "and the UGV's work, so on this front a few mobile plants buy most of the "
               "makespan worth buying at these weights. The paper gives no split to compare."
               if lopsided else ". The paper gives no split to compare.")
        )
    text.append(
        f"**Finding 5**: the paper's all-mobile plan for setup 5 cannot be shorter than "
        f"{lb_am:,.1f} s (the mobile manipulator's {work:,.0f} s of work plus the least "
        "driving between its 30 access points; `back_of_envelope`), and the best all-mobile "
        f"plan the CBM found (the mission without the UGV and the arm, {am['time_limit_s']:g} s) "
        f"takes {am['makespan_s']:,.1f} s. With the stationary branch working in parallel "
        f"mrplan's setup-5 plan takes {w['setup5_makespan_s']:,.1f} s with holders "
        f"({w['setup5_split'][0]} plants to the arm) and {wo['setup5_makespan_s']:,.1f} s "
        f"without ({wo['setup5_split'][0]} to the arm)"
        + (": " + ("better than any all-mobile plan in both models, and below the mobile "
                   "manipulator's own work on all plants."
                   if _both(verdict, "setup5_beats_all_mobile")
                   and _both(verdict, "setup5_below_mm_work")
                   else "not better than every all-mobile plan in both models.")))
    return text


# --------------------------------------------------------------------------- pictures


#: overlay styles, the same in every picture: label -> (marker, colour)
_OVERLAY = {
    "greedy (holders)": ("o", "#59a14f"),
    "greedy (no holders)": ("s", "#9c755f"),
    "all-mobile plan (CBM, mm only)": ("^", "#b07aa1"),
    "all-mobile LB": ("D", "#76b7b2"),
}


def _front_picture(s: int, runs: dict[Any, Any], plans: dict[Any, Any], am: dict[str, Any],
                   bounds: dict[int, dict[str, Any]], path: Path) -> None:
    from matplotlib.figure import Figure

    from mission.plots import plot_front

    with_plan = plans["cbm", s, True]
    wo = runs["cbm", s, False]
    others: list[tuple[str, str, float, float]] = []
    g, gw = runs["greedy", s, True], runs["greedy", s, False]
    others.append(("greedy (holders)", "greedy (holders)", g["makespan_s"], g["cost_kj"]))
    if abs(gw["makespan_s"] - g["makespan_s"]) > 1e-3 or abs(gw["cost_kj"] - g["cost_kj"]) > 1e-3:
        others.append(("greedy (no holders)", "greedy (no holders)", gw["makespan_s"],
                       gw["cost_kj"]))
    mob = bounds[s]["mobile"]
    n_mm = bounds[s]["robots"]["mobile_manipulator"]
    if n_mm == 1:
        others.append(("all-mobile plan (CBM, mm only)", "all-mobile plan (CBM, mm only)",
                       am["makespan_s"], am["cost_kj"]))
    if n_mm:
        others.append(("all-mobile LB", f"all-mobile lower bound ({n_mm} mm)",
                       mob["makespan_lb_s"], mob["cost_lb_kj"]))
    fig = Figure(figsize=(11.5, 6.2))
    ax = fig.add_subplot()
    plot_front(with_plan, ax)
    for coll in ax.collections:  # name the model in plot_front's own legend entries
        lab = str(coll.get_label())
        if lab.startswith("Pareto front ("):
            coll.set_label("Pareto front with holders (" + lab.split("(", 1)[1])
        elif lab.startswith("chosen plan"):
            coll.set_label("chosen plan with holders" + lab[len("chosen plan"):])
    for style, label, m, c in others:
        marker, colour = _OVERLAY[style]
        ax.scatter([m], [c], s=70, marker=marker, color=colour, edgecolor="black",
                   linewidth=0.5, zorder=4, label=label)
    front = sorted((m, c) for m, c in wo.get("front") or [])
    if front:
        ax.step([m for m, _ in front], [c for _, c in front], where="post", color="#f28e2b",
                lw=1.0, alpha=0.6, zorder=2)
        ax.scatter([m for m, _ in front], [c for _, c in front], s=22, marker="s",
                   color="#f28e2b", edgecolor="white", linewidth=0.5, zorder=3,
                   label=f"Pareto front without holders ({len(front)} "
                         f"plan{'s' if len(front) != 1 else ''})")
    ax.scatter([wo["makespan_s"]], [wo["cost_kj"]], s=160, marker="*", color="#ffbf00",
               edgecolor="black", linewidth=0.6, zorder=5,
               label="chosen plan without holders")
    ax.annotate(f"{wo['makespan_s']:.0f} s, {wo['cost_kj']:.1f} kJ",
                (wo["makespan_s"], wo["cost_kj"]), xytext=(-10, -16), textcoords="offset points",
                ha="right", fontsize=8.5, color="#b8860b")
    ys = [c for _, c in front] + [c for _, _, _, c in others] + [wo["cost_kj"],
                                                                 with_plan["cost_kj"]]
    ys += [float(p["cost_kj"]) for p in with_plan.get("pareto_front") or []]
    if min(ys) > 0 and max(ys) / min(ys) > 6:
        from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel("cost (kJ, log scale)")
    r = runs["cbm", s, True]
    ax.set_title(f"Setup {s} ({r['robots']}, weights makespan/cost {r['criteria']}): "
                 "fronts with the 4 holders (blue) and without (orange)", fontsize=10.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5, frameon=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight", facecolor="white")


def _occupancy_picture(plans: dict[Any, Any], problems: dict[Any, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    from mission.plots import plot_occupancy

    fig = Figure(figsize=(10, 6.8))
    axes = fig.subplots(2, 1, sharex=True)
    end = 0.0
    for ax, holders in zip(axes, (True, False)):
        plan = plans["cbm", 4, holders]
        plot_occupancy(problems["cbm", 4, holders], plan, "ws", ax, capacity=4, item="plants")
        ax.set_title(f"Setup 4, {'with the 4-holder rule' if holders else 'without it'}: "
                     + ax.get_title().split(": ", 1)[-1], fontsize=10.5)
        end = max(end, float(plan["makespan_s"]))
    for ax in axes:
        ax.set_xlim(0, end * 1.02)
        ax.set_ylim(0, max(ax.get_ylim()[1], 5))
    axes[0].set_xlabel("")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight", facecolor="white")


# --------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.paper", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--time-limit", type=float, default=None, metavar="S",
                    help="seconds per CBM run, the whole solve (default 30; --quick 8)")
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="8 s per run")
    ap.add_argument("--no-results", action="store_true",
                    help="do not cache the holder figures in benchmarks/results.json")
    args = ap.parse_args(argv)
    limit = args.time_limit if args.time_limit is not None else (8.0 if args.quick else 30.0)
    am_limit = max(limit / 2, 4.0)
    cmd = "python -m benchmarks.paper" + (" --quick" if args.quick else "")
    if args.time_limit is not None:
        cmd += f" --time-limit {args.time_limit:g}"
    if args.agents != 3:
        cmd += f" --agents {args.agents}"
    if args.seed != 1:
        cmd += f" --seed {args.seed}"
    warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)

    machine = machine_info()
    t_all = time.perf_counter()
    log(f"{cmd}: {limit:g} s per run, {args.agents} agents, seed {args.seed}")
    runs: dict[Any, dict[str, Any]] = {}
    plans: dict[Any, Any] = {}
    problems: dict[Any, Any] = {}
    run_greedy(4, True)  # warm-up: numba's cache loads outside any timed run
    for s in SETUPS:
        for holders in (True, False):
            for kind in ("greedy", "cbm"):
                rec, problem, plan = (run_greedy(s, holders) if kind == "greedy" else
                                      run_cbm(s, holders, limit, args.agents, args.seed))
                if plan is None:
                    raise SystemExit(f"{kind} found no plan for setup {s}")
                runs[kind, s, holders], plans[kind, s, holders] = rec, plan
                problems[kind, s, holders] = problem
    am, _, am_plan = run_cbm(5, True, am_limit, args.agents, args.seed, all_mobile=True)
    amg, _, _ = run_greedy(5, True, all_mobile=True)
    if am_plan is None:
        raise SystemExit("no all-mobile plan")
    bounds = _bounds()

    PLOTS.mkdir(parents=True, exist_ok=True)
    for s in SETUPS:
        _front_picture(s, runs, plans, am, bounds, PLOTS / FRONT_PNG.format(s))
    _occupancy_picture(plans, problems, PLOTS / OCC_PNG)

    rows, verdict, text = findings(runs, am, bounds)
    pairs = [{"setup": s, "with": strip(runs["cbm", s, True], True),
              "without": strip(runs["cbm", s, False], True)} for s in SETUPS]
    elapsed = time.perf_counter() - t_all
    machine["load_avg_end"] = load_average()
    extra = {"command": cmd, "quick": args.quick,
             "paper_ran": {"date": machine["date"], "commit": machine["git"]["commit"]},
             "all_mobile": strip(am), "all_mobile_greedy": strip(amg),
             "greedy": {f"{s}-{'with' if h else 'without'}": strip(runs["greedy", s, h])
                        for s in SETUPS for h in (True, False)},
             "findings": verdict}
    hsec = holders_section(pairs, "benchmarks.paper", paper_provenance(extra), limit,
                           args.agents, args.seed, extra)
    PAPER_MD.write_text(render(cmd, machine, limit, am_limit, args, runs, am, amg, bounds,
                               rows, text, hsec, elapsed), encoding="utf-8")
    log(f"wrote {PAPER_MD.relative_to(HERE.parent)} and {len(SETUPS) + 1} pictures "
        f"({elapsed:.0f} s)")
    if not args.no_results:
        ctx = Context(quick=args.quick, seed=args.seed, command=cmd)
        cache_section("holders_cost", section_record("holders_cost", hsec, ctx, machine,
                                                     elapsed))
        log("cached the holder figures in benchmarks/results.json (section holders_cost)")
    return 0


def cache_section(name: str, record: dict[str, Any]) -> None:
    """Put one section into results.json (and re-render RESULTS.md) under the harness's lock
    on the directory, keeping every other section and the header of the last bench run."""
    import fcntl

    from . import run as _run  # registers every section: RESULTS.md's order

    fd = os.open(HERE, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        results = load_results()
        results.setdefault("sections", {})[name] = record
        results.setdefault("machine", {})
        write_results(results, list(_run.REGISTRY))
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def share_text(runs: dict[Any, Any], machine: dict[str, Any]) -> str:
    shares = [r["cpu_share"] for (kind, _, _), r in runs.items()
              if kind == "cbm" and r.get("cpu_share") is not None]
    load = machine.get("load_avg") or [0.0]
    text = (f"The CBM runs had {min(shares):.0%}-{max(shares):.0%} of a core (process CPU time "
            "over wall time)")
    if load[0] > (machine.get("usable_cpus") or 1):
        text += (f": other work shared the machine (load average {load[0]:g} on "
                 f"{machine.get('usable_cpus')} CPUs at the start), so a run searched for "
                 "about that share of its time limit; the evaluation counts show how much "
                 "search each got.")
    else:
        text += "."
    return text


def render(cmd: str, machine: dict[str, Any], limit: float, am_limit: float,
           args: argparse.Namespace, runs: dict[Any, Any], am: dict[str, Any],
           amg: dict[str, Any], bounds: dict[int, dict[str, Any]], rows: list[list[Any]],
           text: list[str], hsec: Any, elapsed: float) -> str:
    out = [
        "# The paper's experiment, rerun",
        "",
        f"Generated by `{cmd}` (`make paper`) in {elapsed:.0f} s; do not edit by hand. "
        "The holder figures are also in `benchmarks/results.json` (section `holders_cost`). "
        "The paper: Arbanas Ferreira, Petrović and Bogdan, *Distributed Mission Planning of "
        "Complex Tasks for Heterogeneous Multi-Robot Teams*, Section V.",
        "",
        machine_markdown(machine),
        "",
        "## What was run",
        "",
        f"The five greenhouse setups of the paper's Table I (`scenarios/greenhouse`, 20 plants, "
        f"the reconstructed geometry and durations of its README), each planned by the CBM "
        f"(`agents.search.solve`, {args.agents} agents, seed {args.seed}, {limit:g} s per run; "
        "the time limit covers the whole solve: stage 1, seeding the populations, the search) "
        "and by the greedy insertion planner (`agents.search.greedy.solve_greedy`), in two models:",
        "",
        "- **with holders** (`build_greenhouse(N)`, the default): the workspace has 4 holders, "
        "so at most 4 plants may be there at once (a holder is taken when the UGV picks a plant "
        "up for the workspace and given back when it has set it down on its table again);",
        "- **without holders** (`build_greenhouse(N, holders=False)`): the model the paper's "
        "figures were made with.",
        "",
        "*stationary* / *mobile*: plants whose XOR took that branch. *plants in ws (peak)*: the "
        "most plants standing in the workspace at once. *evaluations*: schedule evaluations "
        "of all agents. *valid*: the independent validator `tests/validator.py` on the plan. "
        f"The all-mobile reference: the CBM on setup 5's mission with the UGV and the arm "
        f"removed ({am_limit:g} s), so that every plant goes to the mobile manipulator: "
        f"{am['makespan_s']:,.1f} s, {am['cost_kj']:,.1f} kJ (greedy: "
        f"{amg['makespan_s']:,.1f} s, {amg['cost_kj']:,.1f} kJ; lower bound "
        f"{bounds[5]['mobile']['makespan_lb_s']:,.1f} s, {bounds[5]['mobile']['cost_lb_kj']:,.1f} "
        "kJ). With one mobile manipulator its cost is its driving and working time × 400 W, "
        "so the same plan serves setups 3, 4 and 5.",
        "",
        share_text(runs, machine),
        "",
        "## With the workspace's 4 holders (the default model)",
        "",
        markdown_table(MODEL_COLUMNS, model_rows(runs, True), MODEL_FORMATS),
        "",
        "## Without the holders (the paper's model)",
        "",
        markdown_table(MODEL_COLUMNS, model_rows(runs, False), MODEL_FORMATS),
        "",
        "## The paper's findings, one by one",
        "",
        markdown_table(["finding", "paper", "mrplan, with holders", "mrplan, without holders",
                        "verdict"], rows),
        "",
    ]
    for t in text:
        out += [t, ""]
    out += [
        "## What the holder rule costs",
        "",
        markdown_table(HOLDERS_COLUMNS, hsec.rows, HOLDERS_FORMATS),
        "",
    ]
    for tg in hsec.targets:
        out += [f"- Target: {tg.what} — measured {tg.value}: **{tg.word}**"]
    for n in hsec.notes:
        out += [f"- {n}"]
    out += ["", "## Pictures", "",
            "Pareto fronts (blue: with holders, the chosen plan a red star; orange: without "
            "holders, its chosen plan a yellow star), with the greedy plans, the all-mobile "
            "plan and the all-mobile lower bound overlaid:", ""]
    for s in SETUPS:
        out += [f"![setup {s}](plots/{FRONT_PNG.format(s)})", ""]
    out += ["Workspace occupancy of setup 4's chosen plan, with and without the 4-holder rule:",
            "", f"![setup 4 occupancy](plots/{OCC_PNG})", ""]
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    sys.exit(main())
