"""The robot's search thread (``agents.robot.worker``): once its archive is sent, the cycle in
flight is given up at its next evaluation (issue 27: at 1,000 plants one operator in flight
is seconds of CPU per robot, which starved the broker during consensus), and the agent
searches again from what the last finished cycle left."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from agents.robot.worker import SearchWorker
from agents.search.cbm import CBMAgent, CBMConfig
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator, Interrupted
from scenarios.greenhouse import build_greenhouse


@pytest.fixture(scope="module")
def problem():
    return compile_mission(build_greenhouse(4))


def test_an_evaluators_check_interrupts_at_the_entry_and_changes_nothing(problem) -> None:
    ev = Evaluator(problem)
    agent = CBMAgent("a", problem, decompose(problem), np.random.default_rng(1), CBMConfig())
    agent.initialise()
    routes = agent.population[0]
    before = ev.evaluate(routes)
    n = ev.evaluations

    def stop() -> None:
        raise Interrupted("no more")

    ev.check = stop
    with pytest.raises(Interrupted):
        ev.evaluate(routes)
    with pytest.raises(Interrupted):
        ev.best_insertion(routes, int(routes[0][0]) if routes[0] else 0)
    assert ev.evaluations == n  # nothing was counted, nothing evaluated
    ev.check = None
    assert ev.evaluate(routes) == before


def test_the_cycle_in_flight_is_given_up_once_the_search_is_lowered(problem) -> None:
    agent = CBMAgent("a", problem, decompose(problem), np.random.default_rng(1), CBMConfig())
    agent.initialise()
    ev = agent.ctx.evaluator
    plain = ev.evaluate
    evaluating = threading.Event()

    def slow(routes):  # an operator in flight for seconds: each evaluation 50 ms
        evaluating.set()
        time.sleep(0.05)
        return plain(routes)

    searching = [True]
    with SearchWorker(lambda: searching[0], lambda: None) as w:
        w.use(agent)
        ev.evaluate = slow  # type: ignore[method-assign]
        assert evaluating.wait(60)
        searching[0] = False
        t0 = time.monotonic()
        w.lower()  # the archive went out: nobody takes this cycle's result
        cycles = agent.cycles
        while w.given_up == 0:
            assert w.error is None
            assert time.monotonic() - t0 < 5.0  # one evaluation, not the whole cycle
            time.sleep(0.01)
        assert w.given_up == 1 and w.error is None
        assert agent.cycles == cycles  # the given-up cycle did not count
        assert ev.check is None  # only the worker's cycles are ever interrupted
        assert len(agent.population) == len(agent.objs)
        for routes, (mk, c) in zip(agent.population, agent.objs):
            st, mk2, c2 = plain(routes)
            assert st == OK and (mk2, c2) == pytest.approx((mk, c))
        # searching again (the broker gone, a new search): cycles run and finish
        ev.evaluate = plain  # type: ignore[method-assign]
        searching[0] = True
        w.resume()
        deadline = time.monotonic() + 60
        while agent.cycles <= cycles:
            assert time.monotonic() < deadline and w.error is None
            time.sleep(0.01)
        assert w.given_up == 1
