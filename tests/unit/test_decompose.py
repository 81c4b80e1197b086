"""Stage 1, the paper's Algorithm 1 (`mission.decompose`): alternatives of small trees
computed by hand, eq. (1) averaging, the documented score and its normalisation, pruning
to mu, impossible branches, criteria extremes, `Decomposition.expand`, a brute-force
reference on random trees, and the greenhouse's setups 3 and 5.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mission.decompose import average_estimates, decompose
from mission.errors import MissionError
from mission.problem import Problem, compile_mission

Est = dict[str, tuple[float, float]]  # robot type or id -> (duration, cost)


def leaf(a: str) -> dict[str, str]:
    return {"action": a}


def task(tid: str, q: str, *children: Any) -> dict[str, Any]:
    return {"id": tid, "q": q, "children": [leaf(c) if isinstance(c, str) else c
                                             for c in children]}


def problem(tree: dict[str, Any], est: dict[str, Est | tuple[float, float]],
            robots: list[tuple[str, str]] | None = None,
            criteria: dict[str, float] | None = None,
            quality: dict[str, float] | None = None) -> Problem:
    """One mission at one place; ``est[a]`` is (d, c) for type ``t`` or a dict by key."""
    robots = robots or [("r1", "t")]
    actions = []
    for a, e in est.items():
        by = {"t": e} if isinstance(e, tuple) else e
        actions.append({
            "id": a, "at": "base", "quality": (quality or {}).get(a, 1.0),
            "by": {k: {"duration_s": d, "cost_kj": c} for k, (d, c) in by.items()},
        })
    m = {
        "name": "stage1",
        "robots": [{"id": r, "type": t, "start": "base", "speed_mps": 1.0} for r, t in robots],
        "locations": {"base": [0, 0]},
        "tree": tree,
        "actions": actions,
        "criteria": criteria or {"makespan": 0.5, "cost": 0.5},
    }
    return compile_mission(m, "stage1")


def action_sets(p: Problem, mu: int = 100, k: int = 100) -> list[frozenset[str]]:
    dec = decompose(p, mu=mu, k=k)
    return [frozenset(p.action_ids[a] for a in alt.actions) for alt in dec.alternatives]


def fs(*sets: str) -> set[frozenset[str]]:
    return {frozenset(s.split()) for s in sets}


def same(d: float = 1.0, c: float = 1.0, names: str = "abcdefgh") -> dict[str, Any]:
    return {a: (d, c) for a in names}


# --------------------------------------------------------------------------- alternatives


def test_and_is_the_cartesian_product() -> None:
    tree = task("root", "AND", task("x1", "XOR", "a", "b"), task("x2", "XOR", "c", "d"),
                task("x3", "XOR", "e", "f"))
    got = action_sets(problem(tree, same(names="abcdef")))
    assert len(got) == 8
    assert set(got) == {frozenset(t) for t in itertools.product("ab", "cd", "ef")}


def test_xor_is_the_union() -> None:
    got = action_sets(problem(task("root", "XOR", "a", "b", "c"), same(names="abc")))
    assert len(got) == 3 and set(got) == fs("a", "b", "c")


def test_or_is_every_non_empty_subset() -> None:
    got = action_sets(problem(task("root", "OR", "a", "b", "c"), same(names="abc")))
    assert len(got) == 7
    assert set(got) == fs("a", "b", "c", "a b", "a c", "b c", "a b c")


def test_nested_and_of_xor_and_or() -> None:
    tree = task("root", "AND", task("x", "XOR", "a", "b"), task("o", "OR", "c", "d"))
    got = action_sets(problem(tree, same(names="abcd")))
    assert len(got) == 6
    assert set(got) == fs("a c", "a d", "a c d", "b c", "b d", "b c d")


def test_nested_xor_of_and_and_or() -> None:
    tree = task("root", "XOR", task("both", "AND", "a", "b"), task("any", "OR", "c", "d"))
    got = action_sets(problem(tree, same(names="abcd")))
    assert len(got) == 4 and set(got) == fs("a b", "c", "d", "c d")


def test_seq_behaves_like_and() -> None:
    tree = task("root", "SEQ", task("x", "XOR", "a", "b"), "c")
    assert set(action_sets(problem(tree, same(names="abc")))) == fs("a c", "b c")


def test_alternative_totals_are_sums_of_the_actions() -> None:
    est = {"a": (1.0, 10.0), "b": (2.0, 20.0), "c": (4.0, 40.0), "d": (8.0, 80.0)}
    p = problem(task("root", "AND", task("x", "XOR", "a", "b"), task("o", "OR", "c", "d")),
                est, quality={"a": 0.5, "c": 2.0})
    q = {"a": 0.5, "b": 1.0, "c": 2.0, "d": 1.0}
    for alt in decompose(p, mu=100, k=100).alternatives:
        names = [p.action_ids[a] for a in alt.actions]
        assert alt.duration == pytest.approx(sum(est[a][0] for a in names))
        assert alt.cost == pytest.approx(sum(est[a][1] for a in names))
        assert alt.quality == pytest.approx(sum(q[a] for a in names))


# --------------------------------------------------------------------------- eq. (1)


def test_estimates_are_averaged_over_the_capable_robots() -> None:
    est: dict[str, Any] = {
        "a": {"t1": (10.0, 2.0), "t2": (20.0, 4.0)},
        "b": {"t1": (6.0, 1.0)},  # only t1 robots
    }
    tree = task("root", "AND", "a", "b")
    p = problem(tree, est, robots=[("r1", "t1"), ("r2", "t2")])
    q, d, c = average_estimates(p)
    assert d.tolist() == [15.0, 6.0] and c.tolist() == [3.0, 1.0] and q.tolist() == [1.0, 1.0]
    (alt,) = decompose(p).alternatives
    assert (alt.duration, alt.cost) == (21.0, 4.0)
    # over robots, not types: two t1 robots and one t2
    p = problem(tree, est, robots=[("r1", "t1"), ("r3", "t1"), ("r2", "t2")])
    _, d, c = average_estimates(p)
    assert d[0] == pytest.approx(40.0 / 3) and c[0] == pytest.approx(8.0 / 3)
    # a robot-id entry replaces that robot's type estimate
    est["a"]["r3"] = (1.0, 0.5)
    p = problem(tree, est, robots=[("r1", "t1"), ("r3", "t1"), ("r2", "t2")])
    _, d, c = average_estimates(p)
    assert d[0] == pytest.approx(31.0 / 3) and c[0] == pytest.approx(6.5 / 3)


def test_per_robot_quality_is_averaged_too() -> None:
    m = {
        "name": "q", "locations": {"base": [0, 0]},
        "robots": [{"id": "r1", "type": "t1", "start": "base"},
                   {"id": "r2", "type": "t2", "start": "base"}],
        "tree": task("root", "AND", "a"),
        "actions": [{"id": "a", "at": "base", "quality": 2.0, "by": {
            "t1": {"duration_s": 1}, "t2": {"duration_s": 1, "quality": 4.0}}}],
    }
    q, _, _ = average_estimates(compile_mission(m, "q"))
    assert q[0] == 3.0


def test_an_action_nobody_can_do_has_no_estimate() -> None:
    p = problem(task("root", "XOR", "a", "b"), {"a": (1.0, 1.0), "b": {"ghost": (1.0, 1.0)}})
    q, d, c = average_estimates(p)
    assert np.isnan(q[1]) and not np.isnan(q[0])


# --------------------------------------------------------------------------- score


def scores(p: Problem, mu: int = 100) -> list[tuple[frozenset[str], float]]:
    dec = decompose(p, mu=mu, k=mu)
    return [(frozenset(p.action_ids[a] for a in alt.actions), alt.score)
            for alt in dec.alternatives]


def test_xor_score_normalised_by_the_largest_child() -> None:
    # refs: d = max(10, 4) = 10, c = max(1, 3) = 3
    est = {"a": (10.0, 1.0), "b": (4.0, 3.0)}
    tree = task("root", "XOR", "a", "b")
    got = scores(problem(tree, est))
    assert got == [(frozenset("a"), pytest.approx(-0.5 - 0.5 / 3)),
                   (frozenset("b"), pytest.approx(-0.5 * 0.4 - 0.5))]
    got = scores(problem(tree, est, criteria={"makespan": 1, "cost": 0}))
    assert got == [(frozenset("b"), pytest.approx(-0.4)), (frozenset("a"), pytest.approx(-1.0))]
    got = scores(problem(tree, est, criteria={"makespan": 0, "cost": 1}))
    assert got == [(frozenset("a"), pytest.approx(-1 / 3)), (frozenset("b"), pytest.approx(-1.0))]
    # weights are normalised: 2 and 2 mean the same as 0.5 and 0.5
    assert scores(problem(tree, est, criteria={"makespan": 2, "cost": 2})) == \
        scores(problem(tree, est))


def test_or_score_normalised_by_the_sum_of_the_children() -> None:
    # refs: d = 10 + 4 = 14, c = 1 + 3 = 4
    est = {"a": (10.0, 1.0), "b": (4.0, 3.0)}
    got = scores(problem(task("root", "OR", "a", "b"), est))
    assert got == [
        (frozenset("a"), pytest.approx(-0.5 * 10 / 14 - 0.5 * 1 / 4)),
        (frozenset("b"), pytest.approx(-0.5 * 4 / 14 - 0.5 * 3 / 4)),
        (frozenset("ab"), pytest.approx(-1.0)),
    ]


def test_and_score_uses_the_children_maxima() -> None:
    # the XOR's largest values are d 10, c 3; with c: refs d = 16, c = 5
    est = {"a": (10.0, 1.0), "b": (4.0, 3.0), "c": (6.0, 2.0)}
    got = scores(problem(task("root", "AND", task("x", "XOR", "a", "b"), "c"), est))
    assert got == [(frozenset("ac"), pytest.approx(-0.5 * 16 / 16 - 0.5 * 3 / 5)),
                   (frozenset("bc"), pytest.approx(-0.5 * 10 / 16 - 0.5 * 5 / 5))]


def test_quality_term() -> None:
    est = {"a": (1.0, 1.0), "b": (1.0, 1.0)}
    tree = task("root", "XOR", "a", "b")
    got = scores(problem(tree, est, criteria={"quality": 1, "makespan": 0, "cost": 0},
                         quality={"a": 1.0, "b": 3.0}))
    assert got == [(frozenset("b"), pytest.approx(1.0)), (frozenset("a"), pytest.approx(1 / 3))]
    # (alpha, beta, gamma) = (0.5, 0.25, 0.25); refs q 3, d 1, c 1
    got = scores(problem(tree, est, criteria={"quality": 2, "makespan": 1, "cost": 1},
                         quality={"a": 1.0, "b": 3.0}))
    assert got == [(frozenset("b"), pytest.approx(0.5 - 0.5)),
                   (frozenset("a"), pytest.approx(0.5 / 3 - 0.5))]


def test_a_zero_reference_drops_its_term() -> None:
    est = {"a": (10.0, 0.0), "b": (4.0, 0.0)}
    got = scores(problem(task("root", "XOR", "a", "b"), est))
    assert got == [(frozenset("b"), pytest.approx(-0.2)), (frozenset("a"), pytest.approx(-0.5))]


# --------------------------------------------------------------------------- pruning


def test_pruning_keeps_the_mu_best_sorted_best_first() -> None:
    est = {a: (float(d), 0.0) for a, d in zip("abcde", (5, 1, 4, 2, 3))}
    p = problem(task("root", "XOR", *"abcde"), est, criteria={"makespan": 1, "cost": 0})
    dec = decompose(p, mu=2, k=5)
    assert len(dec.node_alts[p.root]) == 2
    assert [p.action_ids[alt.actions[0]] for alt in dec.alternatives] == ["b", "d"]
    assert [alt.score for alt in dec.alternatives] == pytest.approx([-0.2, -0.4])
    dec = decompose(p, mu=10, k=3)
    assert [p.action_ids[alt.actions[0]] for alt in dec.alternatives] == ["b", "d", "e"]
    sc = [alt.score for alt in decompose(p, mu=10, k=10).alternatives]
    assert sc == sorted(sc, reverse=True) and len(sc) == 5
    with pytest.raises(ValueError):
        decompose(p, mu=0)


def test_pruning_happens_at_every_node() -> None:
    est = {a: (float(d), 0.0) for a, d in zip("abcdef", (1, 2, 3, 10, 20, 30))}
    tree = task("root", "AND", task("x1", "XOR", "a", "b", "c"), task("x2", "XOR", "d", "e", "f"))
    p = problem(tree, est, criteria={"makespan": 1, "cost": 0})
    dec = decompose(p, mu=2, k=5)
    for node, kept in (("x1", "ab"), ("x2", "de")):
        i = p.node_index[node]
        assert len(dec.node_alts[i]) == 2
        got = {p.action_ids[a] for j in range(2) for a in dec.expand(i, j).actions}
        assert got == set(kept)
    assert [frozenset(p.action_ids[a] for a in alt.actions) for alt in dec.alternatives] == \
        [frozenset("ad"), frozenset("bd")]


def test_pruned_or_keeps_the_best_subsets() -> None:
    est = {a: (float(d), 0.0) for a, d in zip("abcd", (1, 2, 4, 8))}
    p = problem(task("root", "OR", *"abcd"), est, criteria={"makespan": 1, "cost": 0})
    assert action_sets(p, mu=3, k=3) == [frozenset("a"), frozenset("b"), frozenset("ab")]
    # quality-only: the biggest subsets win
    p = problem(task("root", "OR", *"abcd"), est, criteria={"quality": 1, "makespan": 0, "cost": 0})
    assert action_sets(p, mu=1, k=1) == [frozenset("abcd")]


# --------------------------------------------------------------------------- impossible


def test_branches_nobody_can_do_are_never_chosen() -> None:
    ghost = {"ghost": (0.0, 0.0)}  # cheapest and fastest, but nobody present
    p = problem(task("root", "XOR", "a", "b"), {"a": (5.0, 5.0), "b": ghost})
    assert action_sets(p) == [frozenset("a")]
    p = problem(task("root", "OR", "a", "b"), {"a": (5.0, 5.0), "b": ghost})
    assert action_sets(p) == [frozenset("a")]
    p = problem(task("root", "XOR", task("both", "AND", "a", "b"), "c"),
                {"a": (0.0, 0.0), "b": ghost, "c": (9.0, 9.0)})
    assert action_sets(p) == [frozenset("c")]
    p = problem(task("root", "AND", task("x", "XOR", "a", "b"), task("o", "OR", "c", "d")),
                {"a": ghost, "b": (3.0, 3.0), "c": ghost, "d": (1.0, 1.0)})
    assert action_sets(p) == [frozenset("bd")]


# --------------------------------------------------------------------------- criteria


def test_criteria_extremes_flip_the_choice() -> None:
    tree = task("root", "AND", task("way", "XOR",
                                    task("cheap", "AND", "slow1", "slow2"),
                                    task("quick", "AND", "fast")), "common")
    est = {"slow1": (50.0, 1.0), "slow2": (50.0, 1.0), "fast": (10.0, 30.0), "common": (5.0, 5.0)}
    for crit, want in (({"makespan": 0, "cost": 1}, "cheap"),
                       ({"makespan": 1, "cost": 0}, "quick"),
                       ({"makespan": 0.9, "cost": 0.1}, "quick"),
                       ({"makespan": 0.1, "cost": 0.9}, "cheap")):
        p = problem(tree, est, criteria=crit)
        best = decompose(p).alternatives[0]
        way = p.node_index["way"]
        chosen = p.nodes[p.nodes[way].children[best.choices[way][0]]].id
        assert chosen == want, crit


def test_criteria_override_changes_stage_1() -> None:
    tree = task("root", "XOR", "cheap", "quick")
    est = {"cheap": (50.0, 1.0), "quick": (10.0, 30.0)}
    m = problem(tree, est).mission
    for over, want in (({"makespan": 0, "cost": 1}, "cheap"), ({"makespan": 1, "cost": 0}, "quick")):
        p = compile_mission(m, "x", criteria_override=over)
        assert action_sets(p, k=1) == [frozenset([want])]


# --------------------------------------------------------------------------- expand


def test_expand_records_the_choices() -> None:
    tree = task("root", "AND", task("x", "XOR", "a", "b"), task("o", "OR", "c", "d"))
    p = problem(tree, same(names="abcd"))
    dec = decompose(p, mu=100, k=100)
    root, x, o = p.root, p.node_index["x"], p.node_index["o"]
    by_set = {frozenset(p.action_ids[a] for a in alt.actions): alt for alt in dec.alternatives}
    alt = by_set[frozenset("bcd")]
    assert alt.choices == {root: (0, 1), x: (1,), o: (0, 1)}
    alt = by_set[frozenset("ad")]
    assert alt.choices == {root: (0, 1), x: (0,), o: (1,)}
    assert alt.node == root
    # every returned alternative is its expansion, with sorted actions
    for j, alt in enumerate(dec.alternatives):
        again = dec.expand(root, j)
        assert again.actions == sorted(again.actions) == alt.actions
        assert again.choices == alt.choices
    # expanding an inner node gives that node's own alternatives
    inner = [dec.expand(o, j) for j in range(len(dec.node_alts[o]))]
    assert {frozenset(p.action_ids[a] for a in alt.actions) for alt in inner} == fs("c", "d", "c d")
    assert all(set(alt.choices) == {o} and alt.node == o for alt in inner)


def test_describe() -> None:
    p = problem(task("root", "XOR", "a", "b"), {"a": (10.0, 1.0), "b": (4.0, 3.0)})
    d = decompose(p).alternatives[0].describe(p)
    assert d["node"] == "root" and d["actions"] == 1 and d["duration_s"] == 10.0


# --------------------------------------------------------------------------- reference


def reference(p: Problem, mu: int) -> list[tuple[float, frozenset[int]]] | None:
    """Algorithm 1 by brute force, as decompose.py documents it; None on a tie at a cutoff."""
    cap = p.capable
    alpha, beta, gamma = p.criteria
    tie = False

    def avg(m: np.ndarray, a: int) -> float:
        return float(np.mean(m[a][cap[a]]))

    def alts(i: int) -> tuple[list[tuple[float, float, float, float, frozenset[int]]], tuple]:
        nonlocal tie
        node = p.nodes[i]
        if node.is_leaf:
            a = node.action
            if not cap[a].any():
                return [], (0.0, 0.0, 0.0)
            q, d, c = avg(p.quality, a), avg(p.duration, a), avg(p.cost, a)
            return [(0.0, q, d, c, frozenset([a]))], (q, d, c)
        kids = [alts(c) for c in node.children]
        n = len(kids)
        lo = node.qaf.min_children(n)
        hi = min(node.qaf.max_children(n), n)
        kmax = np.array([k[1] for k in kids])
        ref = kmax.sum(axis=0) if hi >= n else np.sort(kmax, axis=0)[::-1][:hi].sum(axis=0)
        w = [s / r if r > 0 else 0.0 for s, r in zip((alpha, -beta, -gamma), ref)]
        combos = []
        for size in range(max(lo, 1), hi + 1):
            for subset in itertools.combinations(range(n), size):
                for pick in itertools.product(*(kids[j][0] for j in subset)):
                    q = sum(x[1] for x in pick)
                    d = sum(x[2] for x in pick)
                    c = sum(x[3] for x in pick)
                    acts = frozenset().union(*(x[4] for x in pick))
                    combos.append((w[0] * q + w[1] * d + w[2] * c, q, d, c, acts))
        combos.sort(key=lambda x: -x[0])
        if len(combos) > mu and abs(combos[mu - 1][0] - combos[mu][0]) < 1e-9:
            tie = True
        kept = combos[:mu]
        if not kept:
            return [], (0.0, 0.0, 0.0)
        return kept, tuple(max(x[j] for x in kept) for j in (1, 2, 3))

    kept, _ = alts(p.root)
    return None if tie else [(x[0], x[4]) for x in kept]


@st.composite
def random_trees(draw: st.DrawFn) -> tuple[Problem, int]:
    est: dict[str, Any] = {}
    quality: dict[str, float] = {}
    value = st.floats(0.0, 20.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)

    def node(depth: int, label: str) -> dict[str, Any]:
        if depth > 0 and (depth >= 3 or len(est) >= 8 or draw(st.booleans())):
            a = f"a{len(est)}"
            by: dict[str, tuple[float, float]] = {}
            for t in draw(st.lists(st.sampled_from(["t0", "t1", "ghost", "r0"]), min_size=1,
                                   max_size=3, unique=True)):
                by[t] = (draw(value), draw(value))
            est[a] = by
            quality[a] = draw(st.sampled_from([0.0, 1.0, 2.0, 3.5]))
            return leaf(a)
        q = draw(st.sampled_from(["AND", "XOR", "OR"]))
        n = draw(st.integers(1, 3))
        return task(label, q, *(node(depth + 1, f"{label}.{j}") for j in range(n)))

    tree = node(0, "root")
    robots = draw(st.lists(st.sampled_from(["t0", "t1"]), min_size=1, max_size=3))
    crit = {k: draw(st.sampled_from([0.0, 0.25, 1.0])) for k in ("quality", "makespan", "cost")}
    assume(sum(crit.values()) > 0)
    try:
        p = problem(tree, est, robots=[(f"r{i}", t) for i, t in enumerate(robots)],
                    criteria=crit, quality=quality)
    except MissionError:
        assume(False)
    return p, draw(st.integers(1, 4))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.filter_too_much])
@given(random_trees())
def test_matches_a_brute_force_reference(case: tuple[Problem, int]) -> None:
    p, mu = case
    want = reference(p, mu)
    assume(want is not None)
    dec = decompose(p, mu=mu, k=mu)
    got = [(alt.score, frozenset(alt.actions)) for alt in dec.alternatives]
    assert [s for s, _ in got] == pytest.approx([s for s, _ in want], abs=1e-9)
    assert {a for _, a in got} == {a for _, a in want}
    assert len({a for _, a in got}) == len(got), "an alternative is returned twice"
    for alt in dec.alternatives:
        assert all(p.capable[a].any() for a in alt.actions)


# --------------------------------------------------------------------------- greenhouse


@pytest.mark.parametrize("setup, branch", [(3, 0), (5, 1), (1, 0), (2, 1)])
def test_greenhouse_stage_1_branch(setup: int, branch: int) -> None:
    """Setup 3 (cost only) keeps every plant on the stationary arm; setup 5 (makespan only)
    sends the mobile manipulator to all 20; setups 1 and 2 have only one way."""
    from scenarios.greenhouse import build_greenhouse

    p = compile_mission(build_greenhouse(setup), f"greenhouse-{setup}")
    best = decompose(p).alternatives[0]
    plants = [i for i, n in enumerate(p.nodes) if n.id.startswith("plant(")]
    assert len(plants) == 20
    for i in plants:
        assert best.choices[i] == (branch,), p.nodes[i].id
    assert len(best.actions) == (100 if branch == 0 else 40)
