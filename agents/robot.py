"""``mrplan robot ROBOT_ID``: one robot's process, a CBM agent gossiping over Zenoh.

1. Loads the schedule kernels, opens its session, declares its liveliness token
   ``mrplan/<mission_id>/robots/<robot_id>`` and its ``state/<robot_id>`` queryable (it
   prints ``READY`` in its log).
2. Waits for the mission from the broker: subscribes to ``mission`` and asks the broker's
   queryable for it, so it may start before or after the broker.
3. Compiles the mission itself, runs stage 1 with the broker's mu and k and checks that its
   root alternatives are the broker's (same mission digest, same action sets).
4. Runs its :class:`CBMAgent` (seed: the broker's seed spawned per robot index, as in the
   one-process coalition). Between cycles it drains its inboxes: peers' elites and weights
   (``agent.receive`` re-evaluates every genotype and imitates better weights) and the
   broker's control messages. When its best beats the coalition's, it publishes its elites
   and weights; it publishes progress at most ``PROGRESS_HZ`` times a second.
5. On "stop" it sends its archive and stats; on the proposal it checks the plan (a valid
   genotype of this mission, whose schedule for this robot is what it computes itself) and
   acknowledges it. On "done" it exits, or with ``--serve`` keeps its token and serves its
   own schedule on ``schedules/<robot_id>`` until interrupted.

Faults (docs/distributed.md, "Faults"):

* A new revision of the mission (a new roster: a robot lost, back or joining) makes it
  rebuild its agent for the new roster, seeded with its own elites repaired for it
  (``agents.roster``) plus greedy plans of the new stage 1 alternatives. A robot left out of
  the roster waits, ``benched``, for a roster that has it again. Messages of another
  revision are counted (``stale``) and dropped.
* The broker gone: it keeps searching (and its last consensus, if any) for ``--wait-timeout``
  seconds; a broker that comes back reads its ``state/<robot_id>`` (roster, elites, archive,
  last acknowledged proposal, the plan in force) and goes on from there.
* Every message it needs is asked for again when lost: the broker repeats the mission,
  "stop" and the proposal; it asks the broker's status when "done" may have been lost.

The loop measures where the time goes: ``search_s`` (run_cycle), ``receive_s``
(agent.receive: re-evaluating peers' elites), ``transport_s`` (encode, put, drain, decode)
and ``idle_s``, plus process and main-thread CPU, so that Zenoh's own threads show too.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import threading
import time
from typing import Any

import numpy as np

from mission.decompose import decompose
from mission.errors import MissionError
from mission.problem import Problem, compile_mission
from mission.schedule import OK
from transport.config import DEFAULT_BROKER_ENDPOINT, DEFAULT_PEER_LISTEN
from transport.faults import LinkFilter, parse_faults
from transport.keys import check_chunk
from transport.messages import (
    AckMsg,
    Elite,
    ElitesMsg,
    FinalMsg,
    MissionMsg,
    ProgressMsg,
    ProposalMsg,
    StateMsg,
    mission_digest,
)

from .config import RobotConfig
from .roster import carried_seeds, quick_initialise
from .runtime import (
    BROKER,
    ParentWatch,
    alternatives_ids,
    cpu_times,
    terminate_on_sigterm,
    thread_count,
    warm_up,
)
from .search.cbm import CBMAgent, CBMConfig, Message

log = logging.getLogger("mrplan.robot")

PROGRESS_HZ = 2.0
EXIT_OK, EXIT_MISSION, EXIT_LOST = 0, 2, 4
#: phases in which the robot searches
SEARCHING = ("searching",)


class RobotFailure(Exception):
    def __init__(self, message: str, code: int = EXIT_MISSION) -> None:
        super().__init__(message)
        self.code = code


class Robot:
    def __init__(self, config: RobotConfig) -> None:
        self.rid = check_chunk(config.robot_id, "robot id")
        self.mid = check_chunk(config.mission_id, "mission id")
        self.config = config
        self.serve = config.serve
        self.wait_timeout = config.wait_timeout
        self.settings = config.transport.settings(default_listen=[DEFAULT_PEER_LISTEN],
                                                  default_connect=[DEFAULT_BROKER_ENDPOINT])
        self.parent = ParentWatch()
        self.node: Any = None
        self.agent: CBMAgent | None = None
        self.problem: Problem | None = None
        self.mission: MissionMsg | None = None
        self.phase = "waiting"
        self.search_s = self.receive_s = self.idle_s = 0.0
        self.t_mission = 0.0
        self.t_search0 = 0.0
        self.t_search_end = 0.0
        self.ignored = 0
        #: messages of another revision of the mission, and missions whose digest is wrong
        self.stale = 0
        self.bad_missions = 0
        self.error: str | None = None
        self._last_progress = 0.0
        self._broker_lost_at: float | None = None
        self._broker_seen = False
        self.proposal_ok: bool | None = None
        #: the last proposal acknowledged (the last consensus) and the plan in force
        self.proposal: ProposalMsg | None = None
        self.plan: dict[str, Any] | None = None
        self.plan_revision = -1
        self._done_seen = False
        self._acked_seq: int | None = None
        self._next_ask = 0.0
        self.own_schedule: list[dict[str, Any]] = []
        #: counters of the agents replaced by a rebuild
        self.totals = {"iterations": 0, "cycles": 0, "evaluations": 0, "accepted": 0,
                       "rejected": 0}
        self.rebuilds: list[dict[str, Any]] = []
        self.state_lock = threading.Lock()
        self._serving = False

    @property
    def revision(self) -> int:
        return self.mission.revision if self.mission is not None else 0

    # ------------------------------------------------------------------ set-up

    def open(self) -> None:
        from transport.node import Node

        self.warm_s = warm_up()
        try:
            self.node = Node(self.settings, self.rid, self.mid, LinkFilter(self.rid, seed=0))
        except Exception as exc:  # zenoh.ZError: an endpoint in use, unreachable, bad config
            raise RobotFailure(f"cannot open the Zenoh session (listen {self.settings.listen}, "
                               f"connect {self.settings.connect}): "
                               f"{str(exc).split(' at ')[0]}", EXIT_LOST) from None
        k = self.node.keys
        self.mission_box = self.node.inbox(k.mission, ("mission",), size=8)
        self.control_box = self.node.inbox(k.control, ("control",), size=64)
        self.proposal_box = self.node.inbox(k.proposal, ("proposal",), size=16)
        self.plan_box = self.node.inbox(k.plan, ("plan",), size=8)
        self.elites_box = self.node.inbox(k.elites("*"), ("elites",), size=512)
        self.broker_watch = self.node.watch(k.broker)
        self.node.queryable(k.state(self.rid), self._answer_state)
        self.node.token(k.robot(self.rid))
        log.info("READY robot %s mission %s zid %s listen %s connect %s (kernels %.2f s)",
                 self.rid, self.mid, self.node.zid, self.settings.listen,
                 self.settings.connect, self.warm_s)

    # ------------------------------------------------------------------ missions

    def _on_mission(self, msg: MissionMsg) -> None:
        if msg.sender != BROKER:
            self.ignored += 1
            return
        if mission_digest(msg.mission, msg.criteria_override) != msg.digest:
            self.bad_missions += 1  # garbled in flight, or not a broker of ours
            log.debug("a mission whose digest does not match its content: ignored")
            return
        cur = self.mission
        if cur is not None:
            if msg.revision < cur.revision:
                self.stale += 1
                return
            if msg.revision == cur.revision and msg.digest == cur.digest:
                return  # a repeat, or a restarted broker going on where the last one was
        if self.phase == "serving":
            self.stale += 1
            return
        if self.rid not in msg.robots:
            # not in this roster: joining late (the broker takes it in with the next
            # revision) or left out; a robot no roster ever has gives up at --wait-timeout
            with self.state_lock:
                self.mission = msg
            self.phase = "benched"
            log.warning("revision %d of the mission leaves me out (roster %s): waiting",
                        msg.revision, ", ".join(msg.robots))
            self._progress(force=True)
            return
        self._build(msg)

    def _build(self, msg: MissionMsg) -> None:
        """Compile the mission of ``msg``, check stage 1 against the broker's, make the agent."""
        t0 = time.perf_counter()
        first = self.agent is None
        if first:
            self.t_mission = t0
        if mission_digest(msg.mission, msg.criteria_override) != msg.digest:
            raise RobotFailure("the mission's digest does not match its content")
        try:
            problem = compile_mission(msg.mission, msg.source or self.mid, msg.criteria_override)
        except MissionError as err:
            raise RobotFailure(f"the broker's mission does not compile here: {err}") from None
        if problem.robot_ids != msg.robots:
            raise RobotFailure(f"robots differ: here {problem.robot_ids}, broker {msg.robots}")
        dec = decompose(problem, mu=msg.mu, k=msg.k)
        mine = alternatives_ids(problem, dec.alternatives)
        if mine != msg.alternatives:
            raise RobotFailure(f"stage 1 differs from the broker's: {len(mine)} alternatives "
                               f"here, {len(msg.alternatives)} there, or other action sets")
        index = msg.robots.index(self.rid)
        seed = msg.seed if self.config.seed is None else self.config.seed
        if msg.revision == 0:
            seq = np.random.SeedSequence(seed).spawn(len(msg.robots))[index]
        else:
            seq = np.random.SeedSequence([seed, msg.revision]).spawn(len(msg.robots))[index]
        config = CBMConfig(**msg.config) if msg.config else CBMConfig()
        rng = np.random.default_rng(seq)
        agent = CBMAgent(self.rid, problem, dec, rng, config, alternative_offset=index)
        if msg.faults and not self.node.link_filter.active:
            plan = parse_faults(msg.faults, None)
            self.node.link_filter = LinkFilter(self.rid, plan, seed=msg.seed * 1000 + index)
        if self.node.link_filter.t0 is None:
            self.node.link_filter.start()
        old = self.agent
        seeds = []
        if old is None:
            agent.initialise()
        else:
            seeds = carried_seeds(old, agent.ctx, rng)
            quick_initialise(agent, seeds)
        with self.state_lock:
            if old is not None:
                for key, v in (("iterations", old.iterations), ("cycles", old.cycles),
                               ("evaluations", old.ctx.evaluator.evaluations),
                               ("accepted", old.accepted), ("rejected", old.rejected)):
                    self.totals[key] += int(v)
            self.agent, self.problem, self.mission = agent, problem, msg
            self.proposal_ok = None
            self._acked_seq = None
        took = time.perf_counter() - t0
        if first:
            log.info("mission %s: %d actions, %d robots, %d alternatives; index %d, seed %d; "
                     "ready in %.2f s", self.mid, problem.n_actions, problem.n_robots,
                     len(dec.alternatives), index, seed, took)
        else:
            self.rebuilds.append({"revision": msg.revision, "robots": list(msg.robots),
                                  "seeds": len(seeds), "rebuild_s": round(took, 4),
                                  "best_score": None if not math.isfinite(agent.best_score)
                                  else round(agent.best_score, 6)})
            log.warning("revision %d (roster %s): agent rebuilt in %.3f s from %d repaired "
                        "elites and greedy seeds; best %s", msg.revision, ", ".join(msg.robots),
                        took, len(seeds), None if agent.best is None else
                        f"{agent.best[1]:.1f} s / {agent.best[2]:.2f} kJ")
        self.phase = "searching"
        if not self.t_search0:
            self.t_search0 = time.perf_counter()
        self._progress(force=True)

    # ------------------------------------------------------------------ loop

    def _check_alive(self) -> None:
        if self.parent.gone():
            raise RobotFailure("the launcher is gone", EXIT_LOST)
        for _key, alive in self.broker_watch.drain():
            if alive:
                if self._broker_lost_at is not None:
                    log.warning("the broker is back after %.2f s",
                                time.monotonic() - self._broker_lost_at)
                self._broker_lost_at = None
                self._broker_seen = True
            elif self._broker_lost_at is None:
                self._broker_lost_at = time.monotonic()
                log.warning("the broker's token is gone (phase %s): %s", self.phase,
                            "going on" if self.phase != "serving" else "serving still")
                if self.phase in ("final", "acked", "rejected") and self.agent is not None:
                    # keep searching (and the last consensus) until a broker comes back
                    self.phase = "searching"
        if self._broker_lost_at is not None and self.phase != "serving":
            gone = time.monotonic() - self._broker_lost_at
            if gone > self.wait_timeout:
                if self.proposal is not None and self.proposal_ok:
                    log.warning("no broker for %.0f s: leaving with my last consensus", gone)
                    raise _Leave()
                raise RobotFailure(f"the broker has been gone for {gone:.0f} s", EXIT_LOST)

    def _publish_elites(self, msg: Message) -> None:
        assert self.mission is not None
        out = ElitesMsg(
            sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(),
            revision=self.revision, best_score=float(msg.best_score),
            elites=[Elite(routes=[list(r) for r in routes], makespan=mk, cost=c)
                    for routes, mk, c in msg.elites],
            weights=None if msg.weights is None else np.asarray(msg.weights).tolist(),
        )
        self.node.publish(self.node.keys.elites(self.rid), out)

    def _take_elites(self) -> None:
        msgs = self.elites_box.drain()
        if self.agent is None or self.mission is None or self.phase not in SEARCHING:
            return
        for m in msgs:
            if m.sender == self.rid or m.sender not in self.mission.robots:
                self.ignored += 1
                continue
            if m.revision != self.revision:
                self.stale += 1
                continue
            t0 = time.perf_counter()
            elites = [(e.routes, e.makespan, e.cost) for e in m.elites]
            weights = None if m.weights is None else np.asarray(m.weights, float)
            with self.state_lock:
                self.agent.receive(Message(m.sender, m.best_score, elites, weights))
            self.receive_s += time.perf_counter() - t0

    def _counter(self, name: str) -> int:
        a = self.agent
        now = 0
        if a is not None:
            now = a.ctx.evaluator.evaluations if name == "evaluations" else getattr(a, name)
        return int(self.totals[name] + now)

    def stats(self) -> dict[str, Any]:
        tr = self.node.traffic
        end = self.t_search_end or time.perf_counter()
        search_wall = max(end - self.t_search0, 1e-9) if self.t_search0 else 0.0
        out: dict[str, Any] = {
            "robot": self.rid,
            "phase": self.phase,
            "revision": self.revision,
            "serve": self.serve,
            "iterations": self._counter("iterations"),
            "cycles": self._counter("cycles"),
            "evaluations": self._counter("evaluations"),
            "accepted": self._counter("accepted"),
            "rejected": self._counter("rejected"),
            "search_s": round(self.search_s, 4),
            "receive_s": round(self.receive_s, 4),
            "transport_s": round(self.node.busy_s, 4),
            "idle_s": round(self.idle_s, 4),
            "search_wall_s": round(search_wall, 4),
            "kernels_s": round(self.warm_s, 3),
            "ignored": self.ignored,
            "stale": self.stale,
            "bad_missions": self.bad_missions,
            "rebuilds": list(self.rebuilds),
            "decode": self.node.codec.stats.as_dict(),
            "link_filter": self.node.link_filter.stats(),
            "threads": thread_count(),
            **{k: round(v, 4) for k, v in cpu_times().items()},
            **tr.as_dict(),
        }
        if search_wall:
            out["msgs_out_per_s"] = round(tr.msgs_out / search_wall, 3)
            out["bytes_out_per_s"] = round(tr.bytes_out / search_wall, 1)
            out["msgs_in_per_s"] = round(tr.msgs_in / search_wall, 3)
            out["bytes_in_per_s"] = round(tr.bytes_in / search_wall, 1)
        if self.agent is not None:
            out["weights"] = self.agent.weights_table()
        return out

    def _progress(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last_progress < 1.0 / PROGRESS_HZ:
            return
        self._last_progress = now
        a = self.agent
        best = a.best if a is not None and self.phase != "benched" else None
        tr = self.node.traffic
        msg = ProgressMsg(
            sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(),
            revision=self.revision, phase=self.phase,
            best_makespan=None if best is None else best[1],
            best_cost=None if best is None else best[2],
            best_score=None if best is None or a is None or not math.isfinite(a.best_score)
            else a.best_score,
            iterations=self._counter("iterations"), cycles=self._counter("cycles"),
            evaluations=self._counter("evaluations"),
            accepted=self._counter("accepted"), rejected=self._counter("rejected"),
            msgs_in=tr.msgs_in, msgs_out=tr.msgs_out, bytes_in=tr.bytes_in,
            bytes_out=tr.bytes_out, dropped=self.node.codec.stats.total_dropped,
            elapsed_s=(now - self.t_mission) if self.t_mission else 0.0,
            search_s=self.search_s, transport_s=self.node.busy_s, receive_s=self.receive_s,
            error=self.error,
        )
        self.node.publish(self.node.keys.progress(self.rid), msg)

    def loop(self) -> None:
        """Everything until the broker says "done" (or, with --serve, until interrupted)."""
        k = self.node.keys
        deadline = time.monotonic() + self.wait_timeout
        next_get = 0.0
        while True:
            self._check_alive()
            for m in self.mission_box.drain():
                self._on_mission(m)
            now = time.monotonic()
            if self.mission is None:
                if now >= next_get:
                    m = self.node.get_message(k.mission, ("mission",), timeout=1.0)
                    if m is not None:
                        self._on_mission(m)
                    next_get = time.monotonic() + 0.5
                if self.mission is None and now > deadline:
                    raise RobotFailure(f"robot {self.rid}: no mission {self.mid!r} from a "
                                       f"broker within {self.wait_timeout:g} s (connect: "
                                       f"{', '.join(self.settings.connect) or 'none'})",
                                       EXIT_LOST)
            elif self.agent is None and now > deadline:
                raise RobotFailure(f"robot {self.rid} is in no roster of mission {self.mid} "
                                   f"within {self.wait_timeout:g} s (roster: "
                                   f"{', '.join(self.mission.robots)})")
            agent = self.agent
            if self.phase in SEARCHING and agent is not None:
                t0 = time.perf_counter()
                with self.state_lock:
                    agent.run_cycle()
                self.search_s += time.perf_counter() - t0
                budget = self.mission.iterations if self.mission is not None else None
                if budget is not None and agent.iterations >= budget:
                    self.phase = "done"
                    log.info("iteration budget %d used", budget)
                    self._progress(force=True)
                out, agent.outbox = agent.outbox, []
                if out:
                    self._publish_elites(out[-1])  # the newest supersedes older ones
            else:
                t0 = time.perf_counter()
                time.sleep(0.01 if self.mission is not None else 0.05)
                self.idle_s += time.perf_counter() - t0
                if agent is not None:
                    agent.outbox = []
            self._take_elites()
            self._controls()
            self._proposals()
            self._plans()
            if self._done_seen:
                if not self.serve:
                    self.phase = "leaving"
                    self._progress(force=True)
                    return
                if not self._serving:
                    self._start_serving()
            self._ask_broker()
            self._progress()

    def _controls(self) -> None:
        for m in self.control_box.drain():
            if m.sender != BROKER:
                self.ignored += 1
                continue
            if m.robots is not None and self.rid not in m.robots:
                continue
            if m.command == "done":
                if not self._done_seen:
                    log.info("the broker is done (%s)", m.reason or "consensus")
                self._done_seen = True
            elif m.command == "stop":
                if m.revision != self.revision or self.agent is None or \
                        self.phase in ("benched", "serving", "waiting"):
                    self.stale += 1
                    continue
                self.send_final()  # again, if the broker missed it

    def _proposals(self) -> None:
        for p in self.proposal_box.drain():
            if p.sender != BROKER:
                self.ignored += 1
                continue
            if self.agent is None or p.revision != self.revision or self.phase in (
                    "benched", "serving", "waiting"):
                self.stale += 1
                continue
            ok, reason = self.check_proposal(p)
            if self._acked_seq != p.seq:
                log.info("proposal %d (revision %d): %s (%s)", p.seq, p.revision,
                         "ack" if ok else "REJECT", reason)
            self._acked_seq = p.seq
            self.proposal_ok = ok
            if ok:
                with self.state_lock:
                    self.proposal = p
            if self.t_search_end == 0.0 or self.phase in SEARCHING:
                self.t_search_end = time.perf_counter()
            self.phase = "acked" if ok else "rejected"
            self._next_ask = time.monotonic() + 1.0
            self.node.publish(self.node.keys.ack(self.rid),
                              AckMsg(sender=self.rid, mission_id=self.mid,
                                     seq=self.node.next_seq(), revision=self.revision,
                                     proposal_seq=p.seq, ok=ok, reason=reason), block=True)
            self._progress(force=True)

    def _plans(self) -> None:
        for m in self.plan_box.drain():
            if m.sender != BROKER:
                self.ignored += 1
                continue
            self._keep_plan(m.plan, m.plan_revision)

    def _keep_plan(self, plan: Any, revision: int) -> None:
        if not isinstance(plan, dict) or not isinstance(plan.get("schedules"), dict):
            return
        if revision <= self.plan_revision:
            return
        with self.state_lock:
            self.plan, self.plan_revision = plan, revision
            mine = plan["schedules"].get(self.rid)
            if isinstance(mine, list):
                self.own_schedule = [e for e in mine if isinstance(e, dict)]
        log.info("plan revision %d kept (%d actions for me)", revision, len(self.own_schedule))

    def _ask_broker(self) -> None:
        """When "done" or a plan may have been lost (link faults), ask the broker's status."""
        now = time.monotonic()
        if now < self._next_ask or self._broker_lost_at is not None:
            return
        if self.phase in ("acked", "rejected") and not self._done_seen:
            self._next_ask = now + 1.0
            st = self._broker_status()
            if st.get("status") == "done":
                self._done_seen = True
        elif self.serve and self._done_seen:
            self._next_ask = now + 2.0
            st = self._broker_status()
            rev = st.get("revision")
            if st.get("status") == "done" and isinstance(rev, int) and rev > self.plan_revision:
                for _, payload in self.node.get(self.node.keys.result, timeout=1.0):
                    try:
                        plan = json.loads(payload)
                    except ValueError:
                        continue
                    if isinstance(plan, dict):
                        self._keep_plan(plan, int(plan.get("revision", rev) or 0))

    def _broker_status(self) -> dict[str, Any]:
        for _, payload in self.node.get(self.node.keys.status, timeout=0.5):
            try:
                obj = json.loads(payload)
            except ValueError:
                return {}
            return obj if isinstance(obj, dict) else {}
        return {}

    # ------------------------------------------------------------------ consensus

    def send_final(self) -> None:
        agent = self.agent
        assert agent is not None
        with self.state_lock:
            archive = [Elite(routes=[list(r) for r in e.routes], makespan=e.makespan,
                             cost=e.cost) for e in agent.archive.entries]
        if self.phase in SEARCHING or self.phase == "done":
            self.t_search_end = time.perf_counter()
        if self.phase not in ("acked", "rejected"):
            self.phase = "final"
        msg = FinalMsg(sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(),
                       revision=self.revision, archive=archive, stats=self.stats())
        self.node.publish(self.node.keys.final(self.rid), msg, block=True)
        self._progress(force=True)
        log.info("search over (revision %d): best %s after %d iterations, %d evaluations; "
                 "archive %d sent", self.revision,
                 None if agent.best is None else f"{agent.best[1]:.1f} s / {agent.best[2]:.2f} kJ",
                 self._counter("iterations"), self._counter("evaluations"), len(archive))

    def check_proposal(self, p: ProposalMsg) -> tuple[bool, str]:
        agent, msg = self.agent, self.mission
        assert agent is not None and msg is not None
        if p.digest != msg.digest:
            return False, "the proposal is for another version of the mission"
        routes = agent.valid_genotype(p.routes)
        if routes is None:
            return False, "the proposal's routes are not a plan of this mission"
        ev = agent.ctx.evaluator
        sched = ev.schedule(routes)
        if sched.status != OK:
            return False, f"the proposal's routes do not schedule here: {sched.reason}"
        tol = 1e-6
        if abs(sched.makespan - p.makespan) > tol * (1 + abs(p.makespan)) or \
                abs(sched.cost - p.cost) > tol * (1 + abs(p.cost)):
            return False, (f"objectives differ: here {sched.makespan:.6f} s / "
                           f"{sched.cost:.6f} kJ, proposed {p.makespan:.6f} / {p.cost:.6f}")
        r = agent.problem.robot_ids.index(self.rid)
        mine: list[dict[str, Any]] = [{"action": agent.problem.action_ids[e.action],
                                       "start_s": e.start, "finish_s": e.finish}
                                      for e in sched.entries(r)]
        theirs = p.schedules.get(self.rid)
        if theirs is None:
            return False, "the proposal has no schedule for me"
        if [e["action"] for e in mine] != [e.action for e in theirs]:
            return False, "my actions or their order differ from the proposal"
        for a, b in zip(mine, theirs):
            if abs(a["start_s"] - b.start_s) > tol * (1 + abs(b.start_s)) or \
                    abs(a["finish_s"] - b.finish_s) > tol * (1 + abs(b.finish_s)):
                return False, f"times of {a['action']} differ from mine"
        self.own_schedule = mine
        return True, f"{len(mine)} actions, finish {max((e['finish_s'] for e in mine), default=0):.1f} s"

    # ------------------------------------------------------------------ state, serving

    def _answer_state(self) -> bytes:
        """The ``state/<robot_id>`` queryable: what a restarted broker needs."""
        with self.state_lock:
            a, m = self.agent, self.mission
            elites: list[Elite] = []
            archive: list[Elite] = []
            if a is not None and self.phase != "benched":
                elites = [Elite(routes=[list(r) for r in routes], makespan=mk, cost=c)
                          for routes, mk, c in a.elites(5)]
                archive = [Elite(routes=[list(r) for r in e.routes], makespan=e.makespan,
                                 cost=e.cost) for e in a.archive.entries]
            search_s = (time.perf_counter() - self.t_search0) if self.t_search0 else 0.0
            msg = StateMsg(
                sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(),
                revision=self.revision, phase=self.phase,
                digest=None if m is None else m.digest,
                robots=[] if m is None else list(m.robots),
                elites=elites, archive=archive, search_s=search_s,
                proposal=self.proposal if self.proposal_ok else None,
                plan=self.plan, plan_revision=max(self.plan_revision, 0),
                stats={"iterations": self._counter("iterations"),
                       "evaluations": self._counter("evaluations")},
            )
        return self.node.encode(msg)

    def _start_serving(self) -> None:
        from transport.node import json_bytes

        self._serving = True
        self.phase = "serving"
        if self.t_search_end == 0.0:
            self.t_search_end = time.perf_counter()

        def answer() -> bytes:
            return json_bytes({"robot": self.rid, "mission_id": self.mid,
                               "acknowledged": self.proposal_ok,
                               "plan_revision": max(self.plan_revision, 0),
                               "schedule": self.own_schedule})

        self.node.queryable(self.node.keys.schedule(self.rid), answer)
        self._progress(force=True)
        log.info("serving my schedule on %s until interrupted", self.node.keys.schedule(self.rid))

    # ------------------------------------------------------------------ main

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.open()
            self.loop()
            return EXIT_OK
        except _Leave:
            return EXIT_OK
        except RobotFailure as exc:
            self.error = str(exc)
            self.phase = "error"
            print(f"mrplan robot {self.rid}: {exc}", file=sys.stderr)
            if self.node is not None:
                try:
                    self._progress(force=True)
                except Exception:
                    pass
            return exc.code
        finally:
            if self.node is not None:
                self.node.close()


class _Leave(Exception):
    """No broker for too long, with a consensus in hand: leave quietly."""


def cmd_robot(config: RobotConfig) -> int:
    try:
        robot = Robot(config)
    except ValueError as exc:
        print(f"mrplan robot: {exc}", file=sys.stderr)
        return EXIT_MISSION
    return robot.run()
