"""The CBM search: fitness, archive, stopping criteria, agent learning, coalition results."""

from __future__ import annotations

import json

import numpy as np
import pytest
from validator import check_plan

from agents.search.cbm import DIVERSIFICATION, CBMAgent, CBMConfig, Message
from agents.search.fitness import Archive, densities, fitness, pareto_ranks
from agents.search.greedy import solve_greedy
from agents.search.solve import solve
from agents.search.stop import AnyOf, MaxCpuTime, MaxIterations, MaxRuntime, NoImprovement
from mission.decompose import decompose
from mission.plan import export_mission
from mission.problem import compile_mission
from scenarios.greenhouse import build_greenhouse


@pytest.fixture(scope="module")
def greenhouse():
    return {s: compile_mission(build_greenhouse(s)) for s in (3, 4, 5)}


def test_pareto_rank_counts_dominating_solutions():
    objs = np.array([[1, 5], [2, 2], [3, 3], [5, 1], [4, 4]])
    # [3,3] is dominated by [2,2]; [4,4] by [2,2] and [3,3]
    assert pareto_ranks(objs).tolist() == [0, 0, 1, 0, 2]


def test_density_is_not_constant_and_favours_isolated_solutions():
    objs = np.array([[0.0, 10.0], [0.1, 9.9], [5.0, 5.0], [10.0, 0.0]])
    d = densities(objs)
    assert len(set(np.round(d, 9))) > 1
    assert d[2] < d[0]  # the isolated middle point has the lower (better) density term
    f = fitness(objs)
    assert (f < 1).all()  # all non-dominated: density never lifts a solution by a whole rank


def test_archive_keeps_only_the_non_dominated():
    a = Archive(size=10)
    assert a.add((), 10, 10)
    assert a.add((), 5, 20)
    assert not a.add((), 11, 11)
    assert a.add((), 4, 4)  # dominates both
    assert a.front() == [(4, 4)]
    assert a.pick((1.0, 0.0)).makespan == 4


def test_archive_bounded_keeps_extremes():
    a = Archive(size=5)
    for i in range(20):
        a.add((), float(i), float(20 - i))
    assert len(a.entries) == 5
    mk = [e.makespan for e in a.entries]
    assert 0.0 in mk and 19.0 in mk


def test_stopping_criteria():
    it = MaxIterations(3)
    assert [it(0.0) for _ in range(4)] == [False, False, False, True]
    ni = NoImprovement(2)
    assert [ni(s) for s in (5, 4, 4, 4)] == [False, False, False, True]
    rt = MaxRuntime(0.0)
    assert rt(0.0)
    any_of = AnyOf(MaxIterations(100), MaxIterations(1))
    assert [any_of(0.0) for _ in range(2)] == [False, True]


def test_cpu_time_counts_work_not_waiting():
    import time
    cpu = MaxCpuTime(0.05)
    assert not cpu(0.0)
    time.sleep(0.1)  # waiting costs no CPU time
    assert not cpu(0.0)
    t = time.process_time()
    while time.process_time() - t < 0.06:
        pass
    assert cpu(0.0)


def test_a_cpu_limit_gives_the_search_a_deadline():
    import time

    from agents.search.stop import deadline_of, start_clock
    cpu = MaxCpuTime(5.0)
    assert deadline_of(cpu) is None  # not started
    start_clock(cpu)
    left = deadline_of(AnyOf(MaxIterations(10), cpu))
    assert left is not None and 4.0 < left - time.perf_counter() <= 5.0


def test_same_seed_same_plan(greenhouse):
    p = greenhouse[4]
    plans = [solve(p, stop=MaxIterations(400), seed=7, agents=2).plan() for _ in range(2)]
    for plan in plans:
        for key in ("wall_s", "stage1_s"):
            plan["stats"].pop(key)
    assert json.dumps(plans[0], sort_keys=True) == json.dumps(plans[1], sort_keys=True)
    other = solve(p, stop=MaxIterations(400), seed=8, agents=2).plan()
    assert other["schedules"] != plans[0]["schedules"]


def _plants_stationary(plan):
    return sum(1 for k, v in plan["branches"].items() if k.startswith("plant(")
               and v and v[0].startswith("stationary"))


@pytest.mark.parametrize("setup", [3, 4, 5])
def test_cbm_plans_are_valid_and_beat_greedy(greenhouse, setup):
    p = greenhouse[setup]
    cbm = solve(p, stop=MaxIterations(1500), seed=1, agents=3)
    greedy = solve_greedy(p)
    plan = cbm.plan()
    assert check_plan(export_mission(p), plan) == []
    if setup == 5:
        assert cbm.makespan < greedy.makespan
        # the mobile manipulator alone needs 1,260 s of work on all plants, before driving
        assert cbm.makespan < 1260.0
        assert 0 < _plants_stationary(plan) < 20  # the arm branch runs in parallel
    if setup == 3:
        assert cbm.cost <= greedy.cost + 1e-9
        assert _plants_stationary(plan) == 20
    if setup == 4:
        assert 0 < _plants_stationary(plan) < 20  # balances between the branches
    assert len(plan["pareto_front"]) >= 1


def _agent(p, seed=0):
    dec = decompose(p)
    a = CBMAgent("a", p, dec, np.random.default_rng(seed), CBMConfig(population=8))
    a.initialise()
    return a


def test_agent_learns_weights_only_for_allowed_operators(greenhouse):
    a = _agent(greenhouse[5])
    for _ in range(30):
        a.run_cycle()
    w = a.weights
    assert np.allclose(w.sum(axis=1), 1.0)
    assert (w[a.allowed == 0] == 0).all()
    names = [op.name for op in a.ops]
    # one robot per depot in setup 5: the intra-depot swap is forbidden
    assert a.allowed[DIVERSIFICATION, names.index("intra_depot_swap")] == 0


def test_the_walk_cools_and_restarts_on_stagnation(greenhouse):
    p = greenhouse[4]
    dec = decompose(p)
    cfg = CBMConfig(population=8, epoch=10, restart_after=3)
    a = CBMAgent("a", p, dec, np.random.default_rng(3), cfg)
    a.initialise()
    for _ in range(30):
        a.run_cycle()
        assert a.walk.cur is not None
        st, mk, c = a.ctx.evaluate(a.walk.cur[0])  # the current is always a valid plan
        assert st == 0 and abs(a.ctx.score(mk, c) - a.walk.cur[1]) <= 1e-9
    assert a.restarts > 0  # 30 cycles cannot all improve the best
    temps = []
    for k in range(21):  # cooled over an epoch of 10 cycles, then heated again
        a.walk.walked = k
        temps.append(a.temperature())
    assert temps[0] == cfg.t_start and temps[10] == cfg.t_start == temps[20]
    assert temps[:10] == sorted(temps[:10], reverse=True) and temps[9] < cfg.t_start / 10


def test_the_walk_or_the_population_is_learned_as_a_cycle_start(greenhouse):
    p = greenhouse[5]
    dec = decompose(p)
    learned = CBMAgent("a", p, dec, np.random.default_rng(1), CBMConfig(population=8))
    always = CBMAgent("b", p, dec, np.random.default_rng(1),
                      CBMConfig(population=8, walk_learned=False))
    for a in (learned, always):
        a.initialise()
        for _ in range(40):
            a.run_cycle()
    assert always.start_uses == [40, 0] and always._start_w.tolist() == [1.0, 1.0]
    assert min(learned.start_uses) > 0 and sum(learned.start_uses) == 40
    # each start is reinforced by the improvements of the cycles that began from it
    assert learned._start_w.sum() > 2.0 and (learned._start_w >= 1.0).all()


def test_receive_rejects_bad_genotypes_and_lies(greenhouse):
    p = greenhouse[4]
    a = _agent(p)
    b = _agent(p, seed=1)
    good = b.best
    assert good is not None
    routes = [list(r) for r in good[0]]
    # breaks precedence: the arm's route reversed deadlocks against the UGV's deliveries
    arm = p.robot_ids.index("arm-1")
    bad_order = [list(r) for r in routes]
    bad_order[arm] = bad_order[arm][::-1]
    missing = [r[:-1] if r else r for r in routes]
    dup = [list(r) for r in routes]
    dup[0] = dup[0] + dup[0][:1]
    wrong_robot = [list(r) for r in routes]
    wrong_robot[arm], wrong_robot[0] = wrong_robot[0], wrong_robot[arm]
    before = a.best_score
    lie = Message("liar", -1e9, [(bad_order, 1.0, 1.0), (missing, 1.0, 1.0), (dup, 1.0, 1.0),
                                 (wrong_robot, 1.0, 1.0), ("junk", 1.0, 1.0)],
                  np.full_like(a.weights, 7.0))
    w_before = a.weights.copy()
    a.receive(lie)
    assert a.rejected == 5 and a.accepted == 0
    assert a.best_score == before
    assert np.allclose(a.weights, w_before)  # its claimed best score is not believed


def _better_with_target(p, a):
    """An agent made clearly better than ``a`` (a few cycles more), and weights for ``a`` to
    imitate: its allowed operators, diversification all on the first one."""
    b = _agent(p, seed=3)
    for _ in range(40):
        b.run_cycle()
    if b.best_score >= a.best_score:
        pytest.skip("b did not get better than a with this seed")
    target = np.where(a.allowed > 0, 1.0, 0.0)
    target[DIVERSIFICATION] = 0
    target[DIVERSIFICATION, 0] = 1.0
    return b, target


def test_mimetism_moves_weights_towards_a_better_agent(greenhouse):
    p = greenhouse[5]
    a = _agent(p)
    b, target = _better_with_target(p, a)
    w0 = a.weights.copy()
    a.receive(Message("b", b.best_score, b.elites(), target))
    rho = a.config.rho
    expected = (1 - rho) * w0 + rho * (target / target.sum(axis=1, keepdims=True))
    expected = expected / expected.sum(axis=1, keepdims=True)
    assert np.allclose(a.weights, expected)


def test_a_valid_plan_with_lying_objectives_is_dropped_and_counted(greenhouse):
    p = greenhouse[4]
    a = _agent(p)
    b = _agent(p, seed=1)
    routes, mk, c = b.best
    a.receive(Message("liar", 0.0, [(routes, mk * 0.5, c * 0.5)], None))
    assert a.lies == 1 and a.accepted == 0
    a.receive(Message("honest", 0.0, [(routes, mk, c)], None))
    assert a.accepted == 1


def test_weights_travel_by_name_and_other_operators_are_not_imitated(greenhouse):
    """The weights an agent shares name their state and operator: taken as the same
    matrix by an agent of the same registry, and not at all when they name other
    operators (another registry, a forged message) or leave some out."""
    p = greenhouse[5]
    a, twin = _agent(p), _agent(p)
    named = a.message().weights
    assert isinstance(named, dict) and set(named) == {"diversification", "intensification"}
    assert np.array_equal(a.weights_of(named), a.weights)
    wrong = {**named, "intensification": {**named["intensification"], "no-such-op": 1.0}}
    assert a.weights_of(wrong) is None
    short = {**named, "diversification": dict(list(named["diversification"].items())[1:])}
    assert a.weights_of(short) is None and a.weights_of({"diversification": {}}) is None
    b, target = _better_with_target(p, a)
    a.receive(Message("b", b.best_score, b.elites(), target))
    twin.receive(Message("b", b.best_score, b.elites(), twin.named_weights(target)))
    assert twin.imitations == a.imitations == 1 and np.array_equal(twin.weights, a.weights)
    before = twin.weights.copy()
    twin.receive(Message("b", b.best_score, b.elites(), wrong))
    assert twin.imitations == 1 and np.array_equal(twin.weights, before)


def test_routing_population_is_filled_by_ruins_of_a_few_fresh_builds(monkeypatch):
    """On pure routing the random-order builds stop after ``fresh_work`` actions placed (at
    least 4 builds); the rest of the population are ruins of its members, each descended:
    all valid by the builder, all distinct, the population full."""
    from agents.search import cbm as cbm_mod
    from scenarios import load

    p = load("cmdvrp:p01:closed:cap")
    dec = decompose(p)
    builds = []
    real = cbm_mod.fast_insertion
    monkeypatch.setattr(cbm_mod, "fast_insertion",
                        lambda ctx, order, rng: builds.append(1) or real(ctx, order, rng))
    a = CBMAgent("a", p, dec, np.random.default_rng(3), CBMConfig(population=12, fresh_work=1))
    a.initialise()
    assert len(builds) == 4  # max(4, 1 // 50) random-order builds
    assert len(a.population) == 12 and len(set(a.population)) == 12
    for routes in a.population:
        st, mk, c = a.ctx.evaluate(routes)
        assert st == 0
        assert (mk, c) in a.objs
    builds.clear()
    b = CBMAgent("b", p, dec, np.random.default_rng(3), CBMConfig(population=12, fresh_work=0))
    b.initialise()
    assert len(builds) >= 12 - len(dec.alternatives)  # no bound: every member a fresh build
