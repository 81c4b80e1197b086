"""A robot's agent for a revision of the mission: compiled here, stage 1 checked against
the broker's, seeded per robot index (a rebuild carries its elites over, ``agents.roster``)."""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from mission.check import valid_genotype
from mission.decompose import Decomposition, decompose
from mission.errors import MissionError
from mission.problem import Problem, compile_mission
from mission.schedule import OK, Evaluator, Routes
from transport.faults import LinkFilter, parse_faults
from transport.messages import MissionMsg

from ..preload import known_plan
from ..roster import carried_seeds, quick_initialise
from ..runtime import alternatives_ids
from ..search.cbm import CBMAgent, CBMConfig
from .phase import RobotFailure, RobotPhase
from .report import progress

if TYPE_CHECKING:
    from .main import Robot

log = logging.getLogger("mrplan.robot")

#: a robot's first population on a large mission (``CBMConfig.big_fill``): it grows to the
#: full size while searching, as a rebuild's does (``quick_initialise``)
ROBOT_BIG_FILL = 12


def compile_checked(r: Robot, msg: MissionMsg) -> tuple[Problem, Decomposition]:
    """The mission of ``msg`` compiled here, its robots and stage 1 checked against the
    broker's (RobotFailure says what differs)."""
    from ..preload import take

    # the launcher's compile of this very mission, made before it forked this robot
    problem = take(msg.digest, msg.source) if msg.source else None
    r.record.preloaded = problem is not None
    try:
        if problem is None:
            problem = compile_mission(msg.mission, msg.source or r.mid, msg.criteria_override)
    except MissionError as err:
        raise RobotFailure(f"the broker's mission does not compile here: {err}") from None
    if problem.robot_ids != msg.robots:
        raise RobotFailure(f"robots differ: here {problem.robot_ids}, broker {msg.robots}")
    from ..preload import stage1_for
    from ..stage1wire import unpack_stage1

    # the launcher's own stage 1 when the broker's is exactly it, else the broker's checked
    given = stage1_for(problem, msg.stage1, msg.mu, msg.k) if r.record.preloaded else None
    if given is None:
        given = unpack_stage1(problem, msg.stage1, msg.mu, msg.k, msg.alternatives)
    r.record.stage1_taken = given is not None
    dec = given if given is not None else decompose(problem, mu=msg.mu, k=msg.k)
    mine = alternatives_ids(problem, dec.alternatives)
    if mine != msg.alternatives:
        raise RobotFailure(f"stage 1 differs from the broker's: {len(mine)} alternatives "
                           f"here, {len(msg.alternatives)} there, or other action sets")
    return problem, dec


def broker_first_plans(msg: MissionMsg, problem: Problem, dec: Decomposition,
                       offset: int) -> list[Routes]:
    """The broker's first plans of the alternatives (``MissionMsg.first_plans``), in the
    order this robot's agent would have built them itself (from alternative ``offset`` on,
    as ``CBMAgent.initialise`` does): the same population, without building them again.
    Each must be a plan of this mission (``valid_genotype``) doing exactly its alternative's
    actions; when any is not, none is taken (the agent builds them). Their objectives are
    the agent's own evaluation's (``CBMAgent._consider``), never the claimed ones."""
    out = checked_first_plans(msg, problem, dec)
    n = len(out)
    return [out[(offset + k) % n] for k in range(n)]


def checked_first_plans(msg: MissionMsg, problem: Problem, dec: Decomposition) -> list[Routes]:
    """``msg.first_plans`` in the alternatives' order, if each is a genotype of this mission
    doing exactly its alternative's actions; else none."""
    plans, alts = msg.first_plans, dec.alternatives
    if not plans or len(plans) != len(alts):
        return []
    out: list[Routes] = []
    for plan, alt in zip(plans, alts):
        routes = known_plan(problem, plan.routes) or valid_genotype(problem, plan.routes)
        if routes is None or sorted(a for r in routes for a in r) != sorted(alt.actions):
            log.warning("the broker's first plans are not plans of my stage 1: building mine")
            return []
        out.append(routes)
    return out


def checked_split_plans(msg: MissionMsg, problem: Problem) -> list[Routes]:
    """``msg.split_plans`` that are genotypes of this mission (the others dropped, said)."""
    out: list[Routes] = []
    for plan in msg.split_plans:
        routes = known_plan(problem, plan.routes) or valid_genotype(problem, plan.routes)
        if routes is None:
            log.warning("the broker's split plan is not a plan of this mission: dropped")
            continue
        out.append(routes)
    return out


def take_split_plans(agent: CBMAgent, plans: list[Routes]) -> int:
    """The broker's split plans into the agent's population (evaluated by it); its
    ``branch_shift`` then does not compute the split again. How many it took."""
    from ..search.split import TRIED

    taken = 0
    for routes in plans:
        st, mk, c = agent.ctx.evaluator.evaluate(routes)
        if st == OK:  # its own evaluation, never the broker's claim
            agent._consider(routes, (mk, c))
            taken += 1
    if taken:
        agent.ctx.cache[TRIED] = True
    return taken


def make_agent(r: Robot, msg: MissionMsg, problem: Problem, dec: Decomposition,
               salt: tuple[int, ...] = ()) -> tuple[CBMAgent, np.random.Generator]:
    """This robot's agent for ``msg``: seeded by its index in the roster (and ``salt``)."""
    index = msg.robots.index(r.rid)
    seed = msg.seed if r.config.seed is None else r.config.seed
    if msg.revision == 0 and not salt:
        seq = np.random.SeedSequence(seed).spawn(len(msg.robots))[index]
    else:
        seq = np.random.SeedSequence([seed, msg.revision, *salt]).spawn(len(msg.robots))[index]
    config = CBMConfig(**{"big_fill": ROBOT_BIG_FILL, **msg.config.given()})
    rng = np.random.default_rng(seq)
    return CBMAgent(r.rid, problem, dec, rng, config, alternative_offset=index), rng


def build(r: Robot, msg: MissionMsg) -> None:
    """Compile the mission of ``msg`` (its digest checked by ``receive.on_mission``), check
    stage 1 against the broker's, make the agent."""
    t0, c0 = time.perf_counter(), time.thread_time()
    first = r.agent is None
    if first:
        r.record.t_mission = t0
    problem, dec = compile_checked(r, msg)
    index = msg.robots.index(r.rid)
    seed = msg.seed if r.config.seed is None else r.config.seed
    agent, rng = make_agent(r, msg, problem, dec)
    if msg.faults and not r.node.link_filter.active:
        plan = parse_faults(msg.faults, None)
        r.node.link_filter = LinkFilter(r.rid, plan, seed=msg.seed * 1000 + index)
    if r.node.link_filter.t0 is None:
        r.node.link_filter.start()
    old = r.agent
    seeds = []
    if old is not None:
        r.worker.pause()  # the old agent is read below: its cycle in flight ends first
    split = checked_split_plans(msg, problem)
    if old is None:
        given = broker_first_plans(msg, problem, dec, index)
        r.record.first_plans_taken = len(given)
        r.record.split_plans_taken = take_split_plans(agent, split)
        agent.initialise(given)
    else:
        seeds = carried_seeds(old, agent.ctx, rng)
        take_split_plans(agent, split)
        quick_initialise(agent, seeds, built=checked_first_plans(msg, problem, dec))
    with r.state_lock:
        if old is not None:
            for key, v in (("iterations", old.iterations), ("cycles", old.cycles),
                           ("evaluations", old.ctx.evaluator.evaluations),
                           ("accepted", old.accepted), ("rejected", old.rejected)):
                r.record.totals[key] += int(v)
        r.agent, r.problem, r.mission = agent, problem, msg
        r.agreed.check_ev = Evaluator(problem)
        r.agreed.ok = None
        r.agreed.acked_seq = None
    r.worker.use(agent)
    took = time.perf_counter() - t0
    if first:
        r.record.build_cpu_s = time.thread_time() - c0
        r.record.build_s = took
        r.record.ready_cpu_s = time.process_time()
        log.info("mission %s: %d actions, %d robots, %d alternatives (%d first plans from "
                 "the broker); index %d, seed %d; ready in %.2f s (%.2f s of CPU)", r.mid,
                 problem.n_actions, problem.n_robots, len(dec.alternatives),
                 r.record.first_plans_taken, index, seed, took, r.record.build_cpu_s)
    else:
        r.record.rebuilds.append({"revision": msg.revision, "robots": list(msg.robots),
                              "seeds": len(seeds), "rebuild_s": round(took, 4),
                              "best_score": None if not math.isfinite(agent.best_score)
                              else round(agent.best_score, 6)})
        log.warning("revision %d (roster %s): agent rebuilt in %.3f s from %d repaired "
                    "elites and greedy seeds; best %s", msg.revision, ", ".join(msg.robots),
                    took, len(seeds), None if agent.best is None else
                    f"{agent.best[1]:.1f} s / {agent.best[2]:.2f} kJ")
    r.set_phase(RobotPhase.SEARCHING)
    if not r.record.t_search0:
        r.record.t_search0 = time.perf_counter()
    # "searching" goes out before the search thread starts: one of its kernel calls holds
    # the GIL for up to seconds of CPU at 1,000 plants (a sixteenth of a core each, 32
    # robots on 2 cores), and the broker starts the time limit when every robot searches
    progress(r, force=True)
    r.worker.resume()  # it waits for the phase to say so
