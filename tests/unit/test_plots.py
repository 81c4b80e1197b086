"""Tests of mission.plots: every picture on a tiny hand-made plan and on a greenhouse plan.

Tiny mission (metres, seconds):

    depot (0, 0)   ws (4, 0)   field (4, 3)

    mission AND
      fetch                 depot -> ws, ugv-1: 8 s     (brings an item to ws)
      process XOR
        by-arm AND: weld    ws, arm-1: 10 s
        by-ugv AND: weld-mobile   (not chosen)
      scan                  field, ugv-1: 5 s
      take-away             ws -> depot, ugv-2: 4 s     (takes the item away)

    ugv-1: fetch 0-8, travel 6 s to field, scan 14-19
    arm-1: weld 8-18 (waits 8 s for fetch)
    ugv-2: take-away 18-22 (starts at ws, waits for weld)
    => one item at ws from 8 (fetch done) to 18 (take-away starts)
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

matplotlib = pytest.importorskip("matplotlib")
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from mission import plots  # noqa: E402
from mission.problem import compile_mission  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def est(d: float, c: float) -> dict:
    return {"duration_s": d, "cost_kj": c}


TINY = {
    "name": "tiny-plots",
    "robots": [
        {"id": "ugv-1", "type": "ugv", "start": "depot", "speed_mps": 0.5, "power_w": 30},
        {"id": "ugv-2", "type": "ugv", "start": "ws", "speed_mps": 0.5, "power_w": 30},
        {"id": "arm-1", "type": "arm", "start": "ws", "speed_mps": 0, "power_w": 100},
    ],
    "locations": {"depot": [0, 0], "ws": [4, 0], "field": [4, 3]},
    "tree": {"id": "mission", "q": "AND", "children": [
        {"action": "fetch"},
        {"id": "process", "q": "XOR", "children": [
            {"id": "by-arm", "q": "AND", "children": [{"action": "weld"}]},
            {"id": "by-ugv", "q": "AND", "children": [{"action": "weld-mobile"}]},
        ]},
        {"action": "scan"},
        {"action": "take-away"},
    ]},
    "actions": [
        {"id": "fetch", "at": "depot", "to": "ws", "by": {"ugv-1": est(8, 0.2)}},
        {"id": "weld", "at": "ws", "by": {"arm": est(10, 1.0)}},
        {"id": "weld-mobile", "at": "ws", "by": {"ugv": est(30, 0.5)}},
        {"id": "scan", "at": "field", "by": {"ugv": est(5, 0.1)}},
        {"id": "take-away", "at": "ws", "to": "depot", "by": {"ugv": est(4, 0.1)}},
    ],
    "precedence": [["fetch", "weld"], ["weld", "take-away"]],
}


def entry(action: str, start: float, finish: float, travel: float, cost: float) -> dict:
    return {"action": action, "start_s": start, "finish_s": finish,
            "travel_s": travel, "cost_kj": cost}


TINY_PLAN = {
    "mission": "tiny-plots", "mission_id": "tiny-plots", "solver": "hand",
    "criteria": {"makespan": 0.5, "cost": 0.5},
    "makespan_s": 22.0, "cost_kj": 1.82,
    "actions": ["fetch", "scan", "take-away", "weld"],
    "schedules": {
        "ugv-1": [entry("fetch", 0, 8, 0, 0.2), entry("scan", 14, 19, 6, 0.28)],
        "ugv-2": [entry("take-away", 18, 22, 0, 0.1)],
        "arm-1": [entry("weld", 8, 18, 0, 1.0)],
    },
    "branches": {"process": ["by-arm"]},
    "pareto_front": [{"makespan_s": 22.0, "cost_kj": 1.82}, {"makespan_s": 40.0, "cost_kj": 1.3}],
}


@pytest.fixture(scope="module")
def tiny():
    return compile_mission(TINY, "tiny-plots")


@pytest.fixture(scope="module")
def greenhouse():
    """Setup 4 and a greedy plan of it (fast, deterministic)."""
    from agents.search.greedy import solve_greedy
    from scenarios.greenhouse import build_greenhouse

    problem = compile_mission(build_greenhouse(4), "greenhouse(setup 4)")
    result = solve_greedy(problem)
    assert result.feasible
    return problem, result.plan(None)


def new_ax(w: float = 8, h: float = 4) -> Axes:
    return Figure(figsize=(w, h)).add_subplot()


def render(ax: Axes) -> None:
    """Draw the figure (catches errors that only show at draw time)."""
    ax.figure.canvas.draw()


def close(ax: Axes) -> None:
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        plt.close(ax.figure)


# --------------------------------------------------------------------------- import


def test_import_is_lazy_and_headless():
    code = ("import sys, mission.plots; "
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported at module import'")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)


# --------------------------------------------------------------------------- gantt


def test_gantt_tiny_given_ax(tiny):
    ax = new_ax()
    got = plots.plot_gantt(tiny, TINY_PLAN, ax)
    assert got is ax
    assert [t.get_text().split("\n")[0] for t in ax.get_yticklabels()] == ["ugv-1", "ugv-2",
                                                                          "arm-1"]
    assert "tiny-plots" in ax.get_title() and "22.0" in ax.get_title()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "travel" in legend and "waiting" in legend and "precedence" in legend
    assert {t.get_text() for t in ax.texts} >= {"fetch", "weld"}  # ids in wide bars
    render(ax)


def test_gantt_new_figure(tiny):
    ax = plots.plot_gantt(tiny, TINY_PLAN)
    assert isinstance(ax, Axes)
    render(ax)
    close(ax)


def test_gantt_colour_modes(tiny):
    for mode in ("task", "type", lambda a: a[0]):
        ax = plots.plot_gantt(tiny, TINY_PLAN, new_ax(), color_by=mode, arrows=False)
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "precedence" not in legend
    with pytest.raises(ValueError):
        plots.plot_gantt(tiny, TINY_PLAN, new_ax(), color_by="nope")


def test_gantt_greenhouse(greenhouse):
    problem, plan = greenhouse
    ax = plots.plot_gantt(problem, plan, new_ax(10, 4))
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "UGV carry out (o_)" in legend and "arm operate" in legend
    assert "precedence" not in legend  # too many actions for arrows by default
    render(ax)


def test_action_kinds_greenhouse(greenhouse):
    problem, plan = greenhouse
    kinds, colours = plots.action_kinds(problem, plan)
    assert kinds["o_A(1.1.0)"] == "UGV carry out (o_)"
    assert kinds["i_A(1.1.0)"] == "UGV carry back (i_)"
    assert kinds["A_prep(1.1.0)"] == "arm prep"
    assert kinds["A(1.1.0)"] == "arm operate"
    assert kinds["A_ready(1.1.0)"] == "arm ready"
    assert kinds["l_A(1.1.0)"] == "mobile left (l_)"
    assert kinds["r_A(1.1.0)"] == "mobile right (r_)"
    assert set(kinds.values()) <= set(colours)


# --------------------------------------------------------------------------- front


def test_front_tiny(tiny):
    ax = new_ax()
    got = plots.plot_front(TINY_PLAN, ax, others=[("greedy", 30.0, 2.0),
                                                  ("cp-sat", {"makespan_s": 21.0,
                                                              "cost_kj": 1.9})])
    assert got is ax
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(lab.startswith("Pareto front (2 plans)") for lab in labels)
    assert any(lab.startswith("chosen plan") for lab in labels)
    assert "greedy" in labels and "cp-sat" in labels
    render(ax)
    ax2 = plots.plot_front({"makespan_s": 1.0, "cost_kj": 2.0})  # no front, no criteria
    render(ax2)
    close(ax2)


def test_front_greenhouse(greenhouse):
    _, plan = greenhouse
    ax = plots.plot_front(plan)
    assert isinstance(ax, Axes)
    render(ax)
    close(ax)


# --------------------------------------------------------------------------- tree


def test_tree_tiny(tiny):
    ax = new_ax()
    got = plots.plot_tree(tiny, TINY_PLAN, ax)
    assert got is ax
    texts = [t.get_text() for t in ax.texts]
    assert "process\nXOR" in texts and "mission\nAND" in texts  # every task with its QAF
    assert "weld-mobile" in texts  # every leaf, the unchosen one too
    assert "9 nodes" in ax.get_title() and "4 of 5 actions" in ax.get_title()
    render(ax)


def test_tree_greenhouse_radial_and_collapsed(greenhouse):
    problem, plan = greenhouse
    ax = plots.plot_tree(problem, plan, new_ax(8, 8))  # 140 leaves: radial, all shown
    texts = [t.get_text() for t in ax.texts]
    assert "o_A" in texts  # "(plant)" suffix dropped under its branch
    assert ax.get_aspect() == 1.0
    render(ax)

    ax = plots.plot_tree(problem, plan, new_ax(), max_leaves=50)  # branches collapsed
    texts = [t.get_text() for t in ax.texts]
    assert sum(t.startswith("stationary: 5 actions") for t in texts) == 20
    assert sum(t.startswith("mobile: 2 actions") for t in texts) == 20
    render(ax)

    ax = plots.plot_tree(problem, plan, new_ax(), max_leaves=25)  # plants collapsed
    texts = [t.get_text() for t in ax.texts]
    assert sum(t.startswith("plant(") and "7 actions" in t for t in texts) == 20
    render(ax)
    with pytest.raises(ValueError):
        plots.plot_tree(problem, plan, new_ax(), layout="spiral")


def test_tree_without_plan(tiny):
    ax = plots.plot_tree(tiny, None, new_ax(), layout="radial")
    assert "0 of 5 actions" in ax.get_title()
    render(ax)


# --------------------------------------------------------------------------- occupancy


def test_occupancy_tiny(tiny):
    assert plots.occupancy(tiny, TINY_PLAN, "ws") == [(0.0, 0), (8.0, 1), (18.0, 0)]
    # prefixes and predicates
    assert plots.occupancy(tiny, TINY_PLAN, "ws", enter="fetch", leave="take") == \
        [(0.0, 0), (8.0, 1), (18.0, 0)]
    assert plots.occupancy(tiny, TINY_PLAN, "ws", enter=lambda a: a == "weld",
                           leave=lambda a: False) == [(0.0, 0), (18.0, 1)]
    with pytest.raises(ValueError, match="unknown location 'nowhere'"):
        plots.occupancy(tiny, TINY_PLAN, "nowhere")
    ax = new_ax()
    got = plots.plot_occupancy(tiny, TINY_PLAN, "ws", ax, capacity=0.5)
    assert got is ax
    assert "above capacity for 10 s" in ax.get_title()
    render(ax)


def test_occupancy_greenhouse_matches_o_and_i(greenhouse):
    problem, plan = greenhouse
    steps = plots.occupancy(problem, plan, "ws")
    assert steps == plots.occupancy(problem, plan, "ws", enter="o_", leave="i_")
    counts = [n for _, n in steps]
    assert min(counts) >= 0 and counts[-1] == 0
    n_stationary = sum(a.startswith("o_") for a in plan["actions"])
    assert max(counts) <= n_stationary
    times = [t for t, _ in steps]
    assert times == sorted(times)
    ax = plots.plot_occupancy(problem, plan, "ws", capacity=4, item="plants")
    assert "plants at ws" in ax.get_title()
    render(ax)
    close(ax)


# --------------------------------------------------------------------------- save_all


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_save_all_greenhouse(greenhouse, tmp_path):
    problem, plan = greenhouse
    paths = plots.save_all(problem, plan, tmp_path / "pics")
    assert [p.name for p in paths] == ["gantt.png", "front.png", "tree.png", "occupancy.png"]
    for p in paths:
        assert p.stat().st_size > 10_000
        w, _ = _png_size(p)
        assert 1000 <= w <= 2200, (p.name, w)


def test_save_all_tiny(tiny, tmp_path):
    paths = plots.save_all(tiny, TINY_PLAN, tmp_path, location="field")
    assert [p.name for p in paths] == ["gantt.png", "front.png", "tree.png", "occupancy.png"]
    data = json.loads(json.dumps(TINY).replace('"ws"', '"base"'))
    no_ws = compile_mission(data, "no-ws")
    paths = plots.save_all(no_ws, TINY_PLAN, tmp_path / "no-ws")
    assert [p.name for p in paths] == ["gantt.png", "front.png", "tree.png"]
    assert all(p.stat().st_size > 5_000 for p in paths)


# --------------------------------------------------------------------------- typed plan, style


def test_every_function_takes_the_typed_plan(greenhouse):
    from mission.plan import Plan

    problem, plan = greenhouse
    typed = Plan.from_json(plan)
    for ax in (plots.plot_gantt(problem, typed, new_ax()), plots.plot_front(typed, new_ax()),
               plots.plot_tree(problem, typed, new_ax()),
               plots.plot_occupancy(problem, typed, "ws", new_ax())):
        assert isinstance(ax, Axes)
    assert plots.occupancy(problem, typed, "ws") == plots.occupancy(problem, plan, "ws")


def test_a_style_passed_in_colours_by_kind(tiny):
    style = plots.Style(kinds=(("moves", r"^(fetch|take)", "#111111"),
                               ("work", r"^(weld|scan)", "#eeeeee")), item="parts")
    kinds, colours = plots.action_kinds(tiny, TINY_PLAN, style=style)
    assert kinds["fetch"] == "moves" and kinds["weld-mobile"] == "work"
    assert colours == {"moves": "#111111", "work": "#eeeeee"}
    ax = plots.plot_gantt(tiny, TINY_PLAN, new_ax(), style=style)
    assert "moves" in [t.get_text() for t in ax.get_legend().get_texts()]
    # or once for every picture of the mission, under meta.plot
    data = {**TINY, "meta": {"plot": style.to_meta()}}
    assert plots.action_kinds(compile_mission(data, "styled"), TINY_PLAN)[1] == colours
    ax = plots.plot_occupancy(compile_mission(data, "styled"), TINY_PLAN, "ws", new_ax())
    assert "parts at ws" in ax.get_title()


def test_the_greenhouse_style_comes_from_its_scenario_not_from_the_plots():
    text = "\n".join(p.read_text() for p in (ROOT / "mission" / "plots").glob("*.py"))
    assert "scenarios" not in text and "arm operate" not in text and r"^o_" not in text


def test_occupancy_for_every_location_with_a_capacity(tiny, tmp_path):
    data = json.loads(json.dumps(TINY))
    data["locations"]["ws"] = {"xy": [4, 0], "capacity": 1}
    data["locations"]["field"] = {"xy": [4, 3], "capacity": 2, "occupied": 1}
    for a in data["actions"]:
        if a["id"] == "fetch":
            a["claim"] = {"ws": 1}
        if a["id"] == "take-away":
            a["release"] = {"ws": 1}
    problem = compile_mission(data, "capacities")
    assert plots.capacity_locations(problem) == ["ws", "field"]
    # claimed when fetch starts, given back when take-away finishes
    assert plots.held(problem, TINY_PLAN, "ws") == [(0.0, 1), (22.0, 0)]
    assert plots.held(problem, TINY_PLAN, "field") == [(0.0, 1)]
    with pytest.raises(ValueError, match="no capacity"):
        plots.held(problem, TINY_PLAN, "depot")
    ax = plots.plot_occupancy(problem, TINY_PLAN, "ws", new_ax())
    assert "capacity 1" in [t.get_text() for t in ax.get_legend().get_texts()]
    paths = plots.save_all(problem, TINY_PLAN, tmp_path)
    assert [p.name for p in paths][-1] == "occupancy.png"
    w, h = _png_size(paths[-1])
    assert h > 0.6 * w  # two panels, one above the other


def test_write_pictures_never_raises(tiny, tmp_path):
    assert [p.name for p in plots.write_pictures(tiny, TINY_PLAN, tmp_path)] == \
        ["gantt.png", "front.png", "tree.png", "occupancy.png"]
    assert plots.write_pictures(tiny, {"schedules": "nonsense"}, tmp_path / "x") == []


def _big_plan(problem, n: int) -> dict:
    """``n`` back-to-back entries of the tiny mission's fetch on ugv-1 (a chart of n bars:
    what the Gantt chart draws, not a plan that keeps the rules)."""
    return {"mission": "tiny-plots", "makespan_s": 2.0 * n, "cost_kj": 1.0,
            "schedules": {"ugv-1": [{"action": "fetch", "start_s": 2.0 * i + 1,
                                      "finish_s": 2.0 * i + 2, "travel_s": 0.5}
                                     for i in range(n)], "ugv-2": [], "arm-1": []}}


def test_gantt_above_the_batch_size_is_drawn_in_batches(tiny):
    """Over BATCH_ACTIONS bars a robot's bars and travel are one collection each, the waits
    one more, and no label is drawn: the same chart in a handful of artists."""
    from mission.plots.gantt import BATCH_ACTIONS

    small = plots.plot_gantt(tiny, _big_plan(tiny, 50), new_ax())
    assert len(small.collections) >= 100  # one artist per bar and per travel
    n = BATCH_ACTIONS + 1
    ax = plots.plot_gantt(tiny, _big_plan(tiny, n), new_ax())
    assert len(ax.collections) == 3  # ugv-1's travel, its bars, every wait
    bars = max(ax.collections, key=lambda c: len(c.get_paths()))
    assert len(bars.get_paths()) == n
    assert not [t for t in ax.texts if t.get_text()]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "travel" in legend and "waiting" in legend
    render(ax)


def test_write_pictures_skips_a_plan_over_its_limit_and_says_so(tiny, tmp_path, caplog,
                                                                 monkeypatch):
    from mission.plots import save

    monkeypatch.setattr(save, "MAX_DRAWN_ACTIONS", 40)
    assert save.too_large(tiny, _big_plan(tiny, 41)) is not None
    assert save.too_large(tiny, _big_plan(tiny, 40)) is None
    with caplog.at_level("WARNING"):
        assert save.write_pictures(tiny, _big_plan(tiny, 41), tmp_path) == []
    assert "mrplan plot" in caplog.text and not list(tmp_path.glob("*.png"))
