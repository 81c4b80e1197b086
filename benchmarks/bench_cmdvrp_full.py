"""Section ``cmdvrp_full``: all 23 of Cordeau's multi-depot instances, mrplan against the
best known, with PyVRP beside it (``python -m benchmarks.run --only cmdvrp_full``).

Each instance is the mission ``cmdvrp:pNN:closed:cap`` (Cordeau's problem: capacity Q as
payload, closed routes, a route-duration limit D > 0 as each vehicle's ``max_busy_s``), one
CBM run of 60 s (3 agents, one thread) in a fresh process (``benchmarks.child``), two runs
at a time on the 2 cores. PyVRP (the bench-only extra ``.[bench]``) runs the same instance
for the same time where it can state it (``benchmarks.pyvrp_vrp``); its routes are scheduled
by mrplan's builder with the true distances, so both are judged alike, and both plans go
through the independent validator (``tests/validator.py``). ``--quick``: p01, p12 and p13 at
10 s. :func:`run_instances` runs any list, for a spot check.
"""

from __future__ import annotations

from typing import Any

from .child import cbm_hard, run_jobs
from .common import Context, Section, Target, benchmark, load_average
from .records import at_limit, load_note, pct, slim

ALL = [f"p{i:02d}" for i in range(1, 24)]
QUICK = ["p01", "p12", "p13"]


def run_instances(insts: list[str], seconds: float, seed: int, agents: int = 3
                  ) -> list[dict[str, Any]]:
    """One CBM run and (when installed and able) one PyVRP run per instance: a record each
    with the instance's facts, both results and their gaps to the best known."""
    from scenarios.cmdvrp import DATA, best_known, parse_cordeau

    from .pyvrp_vrp import cannot_state, pyvrp_version

    have_pyvrp = pyvrp_version() is not None
    jobs = []
    why_not: dict[str, str | None] = {}
    for i in insts:
        spec = {"name": f"cmdvrp:{i}:closed:cap", "seconds": seconds, "seed": seed}
        jobs.append((f"cmdvrp_full {i} cbm", {**spec, "solver": "cbm", "agents": agents},
                     cbm_hard(seconds)))
        why_not[i] = "not installed (pip install -e '.[bench]')" if not have_pyvrp \
            else cannot_state(i)
        if why_not[i] is None:
            jobs.append((f"cmdvrp_full {i} pyvrp", {**spec, "solver": "pyvrp", "instance": i},
                         cbm_hard(seconds) + 30.0))
    recs = iter(run_jobs(jobs))
    out = []
    for i in insts:
        inst = parse_cordeau((DATA / i).read_text(), i)
        cbm = next(recs)
        pv = next(recs) if why_not[i] is None else None
        best = best_known(i)
        c = at_limit(cbm)[1]
        pc = None if pv is None or not pv.get("feasible") else pv.get("cost_kj")
        out.append({
            "instance": i, "customers": len(inst.customers), "depots": len(inst.depots),
            "vehicles_per_depot": inst.vehicles_per_depot,
            "max_route_duration": max(d for d, _ in inst.limits),
            "best_known": best, "cost_kj": c, "gap_pct": pct(c, best),
            "valid": None if cbm.get("killed") else cbm.get("valid"),
            "pyvrp_cost_kj": pc, "pyvrp_gap_pct": pct(pc, best),
            "pyvrp_valid": None if pv is None else pv.get("valid"),
            "pyvrp_not_run": why_not[i], "cbm": slim(cbm),
            "pyvrp": None if pv is None else slim(pv)})
    return out


@benchmark("cmdvrp_full", long=True)
def bench_cmdvrp_full(ctx: Context) -> Section:
    """All 23 Cordeau instances at 60 s: mrplan against the best known, PyVRP beside it.

    Capacitated, closed routes, duration-limited where D > 0 (the module doc)."""
    from .pyvrp_vrp import pyvrp_version

    load0 = load_average()
    seconds = 10.0 if ctx.quick else 60.0
    insts = QUICK if ctx.quick else ALL
    data = run_instances(insts, seconds, ctx.seed)
    cols = ["instance", "customers / depots", "D", "best known", "mrplan", "gap (%)",
            "valid", "PyVRP", "PyVRP gap (%)", "PyVRP valid"]
    rows = [[d["instance"], f"{d['customers']} / {d['depots']}",
             d["max_route_duration"] or None, d["best_known"], d["cost_kj"], d["gap_pct"],
             _yes(d["valid"]), d["pyvrp_cost_kj"], d["pyvrp_gap_pct"],
             _yes(d["pyvrp_valid"]) if d["pyvrp_not_run"] is None else d["pyvrp_not_run"]]
            for d in data]
    fm = {"D": ".0f", "best known": ".2f", "mrplan": ".2f", "gap (%)": "+.2f",
          "PyVRP": ".2f", "PyVRP gap (%)": "+.2f"}
    version = pyvrp_version()
    text = (
        f"Cordeau's 23 MDVRP instances as missions `cmdvrp:pNN:closed:cap` (capacity Q as "
        f"payload, closed routes, D > 0 as each vehicle's `max_busy_s`), one CBM run of "
        f"{seconds:g} s each (3 agents, one thread, seed {ctx.seed}), two runs at a time on "
        "the 2 cores; *mrplan*: total travel of its plan at the limit. *PyVRP* "
        + (f"{version}" if version else "(not installed: `pip install -e '.[bench]'`)")
        + f": the same instance for the same {seconds:g} s (integer distances x 1000, rounded "
        "up), its routes scheduled by mrplan's builder with the true distances. *valid*: the "
        "independent validator's verdict (`tests/validator.py`)."
        + (" `--quick`: p01, p12, p13 at 10 s; the targets need the full run." if ctx.quick
           else ""))
    return Section(title="C-MDVRP: all 23 Cordeau instances", text=text, columns=cols,
                   rows=rows, formats=fm,
                   data={"time_limit_s": seconds, "seed": ctx.seed, "pyvrp": version,
                         "instances": data},
                   notes=[load_note(load0)], targets=_targets(ctx, data))


def _yes(v: bool | None) -> str:
    return "—" if v is None else ("yes" if v else "NO")


def _targets(ctx: Context, data: list[dict[str, Any]]) -> list[Target]:
    """Issue 26's: mean gap at most 1 % over the 12 without D, none above 2 %, p21 at most
    2 %, the 11 with D all valid with a mean gap at most 2 %."""
    full = not ctx.quick and len(data) == len(ALL)
    free = [d for d in data if not d["max_route_duration"]]
    lim = [d for d in data if d["max_route_duration"]]

    def mean(ds: list[dict[str, Any]]) -> float | None:
        gaps = [d["gap_pct"] for d in ds]
        return None if not full or not gaps or None in gaps else sum(gaps) / len(gaps)

    m_free, m_lim = mean(free), mean(lim)
    gaps = [d["gap_pct"] for d in data]
    worst = None if not full or None in gaps else max(gaps)
    p21 = next((d["gap_pct"] for d in data if d["instance"] == "p21"), None) if full else None
    valid = [d["valid"] for d in lim]
    nr = "not run (`--quick`)"
    return [
        Target("mean gap at most 1 % over the 11 instances without a duration limit",
               nr if m_free is None else f"{m_free:+.2f} %",
               None if m_free is None else m_free <= 1.0),
        Target("no instance above 2 %", nr if worst is None else f"worst {worst:+.2f} %",
               None if worst is None else worst <= 2.0),
        Target("p21 at most 2 %", nr if p21 is None else f"{p21:+.2f} %",
               None if p21 is None else p21 <= 2.0),
        Target("the 12 duration-limited instances all valid, mean gap at most 2 %",
               nr if m_lim is None else f"{sum(v is True for v in valid)}/{len(valid)} valid, "
               f"mean {m_lim:+.2f} %",
               None if m_lim is None else all(v is True for v in valid) and m_lim <= 2.0),
    ]
