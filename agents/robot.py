"""``mrplan robot ROBOT_ID``: one robot's process, a CBM agent gossiping over Zenoh.

1. Loads the schedule kernels, opens its session and declares its liveliness token
   ``mrplan/<mission_id>/robots/<robot_id>`` (it prints ``READY`` in its log).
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
   acknowledges it. Then it exits, or with ``--serve`` keeps its token and serves its own
   schedule on ``schedules/<robot_id>`` until interrupted.

The loop measures where the time goes: ``search_s`` (run_cycle), ``receive_s``
(agent.receive: re-evaluating peers' elites), ``transport_s`` (encode, put, drain, decode)
and ``idle_s``, plus process and main-thread CPU, so that Zenoh's own threads show too.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from typing import Any

import numpy as np

from mission.decompose import decompose
from mission.errors import MissionError
from mission.problem import compile_mission
from mission.schedule import OK
from transport.config import DEFAULT_BROKER_ENDPOINT, DEFAULT_PEER_LISTEN, settings_from_args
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
    mission_digest,
)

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


class RobotFailure(Exception):
    def __init__(self, message: str, code: int = EXIT_MISSION) -> None:
        super().__init__(message)
        self.code = code


class Robot:
    def __init__(self, args: argparse.Namespace) -> None:
        self.rid = check_chunk(args.robot_id, "robot id")
        self.mid = check_chunk(args.mission_id, "mission id")
        self.args = args
        self.serve = bool(args.serve)
        self.wait_timeout = float(args.wait_timeout)
        self.settings = settings_from_args(args, default_listen=[DEFAULT_PEER_LISTEN],
                                           default_connect=[DEFAULT_BROKER_ENDPOINT])
        self.parent = ParentWatch()
        self.node: Any = None
        self.agent: CBMAgent | None = None
        self.mission: MissionMsg | None = None
        self.phase = "waiting"
        self.search_s = self.receive_s = self.idle_s = 0.0
        self.t_mission = 0.0
        self.t_search0 = 0.0
        self.t_search_end = 0.0
        self.ignored = 0
        self.error: str | None = None
        self._last_progress = 0.0
        self._broker_lost_at: float | None = None
        self.proposal_ok: bool | None = None
        self._done_seen = False
        self.own_schedule: list[dict[str, Any]] = []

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
        self.mission_box = self.node.inbox(k.mission, ("mission",), size=4, filtered=False)
        self.control_box = self.node.inbox(k.control, ("control",), size=64)
        self.proposal_box = self.node.inbox(k.proposal, ("proposal",), size=16)
        self.elites_box = self.node.inbox(k.elites("*"), ("elites",), size=512)
        self.broker_watch = self.node.watch(k.broker)
        self.node.token(k.robot(self.rid))
        log.info("READY robot %s mission %s zid %s listen %s connect %s (kernels %.2f s)",
                 self.rid, self.mid, self.node.zid, self.settings.listen,
                 self.settings.connect, self.warm_s)

    def wait_mission(self) -> MissionMsg:
        deadline = time.monotonic() + self.wait_timeout
        next_get = 0.0
        k = self.node.keys
        while True:
            for msg in self.mission_box.drain():
                if msg.sender == BROKER:
                    return msg
            now = time.monotonic()
            if now >= next_get:
                msg = self.node.get_message(k.mission, ("mission",), timeout=1.0)
                if msg is not None and msg.sender == BROKER:
                    return msg
                next_get = time.monotonic() + 0.5
            self._check_alive()
            if now > deadline:
                raise RobotFailure(f"robot {self.rid}: no mission {self.mid!r} from a broker "
                                   f"within {self.wait_timeout:g} s (connect: "
                                   f"{', '.join(self.settings.connect) or 'none'})", EXIT_LOST)
            time.sleep(0.05)

    def prepare(self, msg: MissionMsg) -> CBMAgent:
        self.t_mission = time.perf_counter()
        if self.rid not in msg.robots:
            raise RobotFailure(f"robot {self.rid} is not a robot of mission {self.mid} "
                               f"({', '.join(msg.robots)})")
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
        seed = msg.seed if self.args.seed is None else int(self.args.seed)
        seq = np.random.SeedSequence(seed).spawn(len(msg.robots))[index]
        config = CBMConfig(**msg.config) if msg.config else CBMConfig()
        agent = CBMAgent(self.rid, problem, dec, np.random.default_rng(seq), config,
                         alternative_offset=index)
        if msg.faults:
            plan = parse_faults(msg.faults, problem.robot_ids)
            self.node.link_filter = LinkFilter(self.rid, plan, seed=msg.seed * 1000 + index)
        self.node.link_filter.start()
        agent.initialise()
        log.info("mission %s: %d actions, %d robots, %d alternatives; index %d, seed %d; "
                 "ready in %.2f s", self.mid, problem.n_actions, problem.n_robots,
                 len(dec.alternatives), index, seed, time.perf_counter() - self.t_mission)
        return agent

    # ------------------------------------------------------------------ loop

    def _check_alive(self) -> None:
        if self.parent.gone():
            raise RobotFailure("the launcher is gone", EXIT_LOST)
        for _key, alive in self.broker_watch.drain():
            self._broker_lost_at = None if alive else time.monotonic()
            if not alive:
                log.warning("the broker's token is gone")
        if self._broker_lost_at is not None and self.phase not in ("acked", "serving"):
            if time.monotonic() - self._broker_lost_at > 10.0:
                raise RobotFailure("the broker has been gone for 10 s", EXIT_LOST)

    def _publish_elites(self, msg: Message) -> None:
        assert self.mission is not None
        out = ElitesMsg(
            sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(),
            best_score=float(msg.best_score),
            elites=[Elite(routes=[list(r) for r in routes], makespan=mk, cost=c)
                    for routes, mk, c in msg.elites],
            weights=None if msg.weights is None else np.asarray(msg.weights).tolist(),
        )
        self.node.publish(self.node.keys.elites(self.rid), out)

    def _take_elites(self) -> None:
        assert self.agent is not None and self.mission is not None
        for m in self.elites_box.drain():
            if m.sender == self.rid or m.sender not in self.mission.robots:
                self.ignored += 1
                continue
            t0 = time.perf_counter()
            elites = [(e.routes, e.makespan, e.cost) for e in m.elites]
            weights = None if m.weights is None else np.asarray(m.weights, float)
            self.agent.receive(Message(m.sender, m.best_score, elites, weights))
            self.receive_s += time.perf_counter() - t0

    def stats(self) -> dict[str, Any]:
        a = self.agent
        tr = self.node.traffic
        end = self.t_search_end or time.perf_counter()
        search_wall = max(end - self.t_search0, 1e-9) if self.t_search0 else 0.0
        out: dict[str, Any] = {
            "robot": self.rid,
            "phase": self.phase,
            "iterations": a.iterations if a else 0,
            "cycles": a.cycles if a else 0,
            "evaluations": a.ctx.evaluator.evaluations if a else 0,
            "accepted": a.accepted if a else 0,
            "rejected": a.rejected if a else 0,
            "search_s": round(self.search_s, 4),
            "receive_s": round(self.receive_s, 4),
            "transport_s": round(self.node.busy_s, 4),
            "idle_s": round(self.idle_s, 4),
            "search_wall_s": round(search_wall, 4),
            "kernels_s": round(self.warm_s, 3),
            "ignored": self.ignored,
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
        if a is not None:
            out["weights"] = a.weights_table()
        return out

    def _progress(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last_progress < 1.0 / PROGRESS_HZ:
            return
        self._last_progress = now
        a = self.agent
        best = a.best if a is not None else None
        tr = self.node.traffic
        msg = ProgressMsg(
            sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(), phase=self.phase,
            best_makespan=None if best is None else best[1],
            best_cost=None if best is None else best[2],
            best_score=None if a is None or not math.isfinite(a.best_score) else a.best_score,
            iterations=a.iterations if a else 0, cycles=a.cycles if a else 0,
            evaluations=a.ctx.evaluator.evaluations if a else 0,
            accepted=a.accepted if a else 0, rejected=a.rejected if a else 0,
            msgs_in=tr.msgs_in, msgs_out=tr.msgs_out, bytes_in=tr.bytes_in,
            bytes_out=tr.bytes_out, dropped=self.node.codec.stats.total_dropped,
            elapsed_s=(now - self.t_mission) if self.t_mission else 0.0,
            search_s=self.search_s, transport_s=self.node.busy_s, receive_s=self.receive_s,
            error=self.error,
        )
        self.node.publish(self.node.keys.progress(self.rid), msg)

    def search(self) -> None:
        """Cycles until the broker says stop (or the safety deadline)."""
        agent, msg = self.agent, self.mission
        assert agent is not None and msg is not None
        self.phase = "searching"
        self.t_search0 = time.perf_counter()
        budget = msg.iterations
        # the broker stops us; this only guards against a broker that never does
        deadline = self.t_search0 + (msg.time_limit or 600.0) + 60.0
        self._progress(force=True)
        while True:
            if self.phase == "searching":
                t0 = time.perf_counter()
                agent.run_cycle()
                self.search_s += time.perf_counter() - t0
                if budget is not None and agent.iterations >= budget:
                    self.phase = "done"
                    log.info("iteration budget %d used", budget)
                    self._progress(force=True)
            else:
                t0 = time.perf_counter()
                time.sleep(0.01)
                self.idle_s += time.perf_counter() - t0
            out, agent.outbox = agent.outbox, []
            if out:
                self._publish_elites(out[-1])  # the newest supersedes older ones
            self._take_elites()
            if self._stop_requested():
                break
            self._progress()
            self._check_alive()
            if time.perf_counter() > deadline:
                log.warning("no stop from the broker: ending the search on my own")
                break
        self.t_search_end = time.perf_counter()

    def _stop_requested(self) -> bool:
        stop = False
        for m in self.control_box.drain():
            if m.sender != BROKER:
                self.ignored += 1
                continue
            if m.command == "done":
                self._done_seen = True
            if m.command == "stop" and (m.robots is None or self.rid in m.robots):
                stop = True
        return stop

    # ------------------------------------------------------------------ consensus

    def send_final(self) -> None:
        agent = self.agent
        assert agent is not None
        archive = [Elite(routes=[list(r) for r in e.routes], makespan=e.makespan, cost=e.cost)
                   for e in agent.archive.entries]
        self.phase = "final"
        msg = FinalMsg(sender=self.rid, mission_id=self.mid, seq=self.node.next_seq(),
                       archive=archive, stats=self.stats())
        self.node.publish(self.node.keys.final(self.rid), msg, block=True)
        self._progress(force=True)
        log.info("search over: best %s after %d iterations, %d evaluations; archive %d sent",
                 None if agent.best is None else f"{agent.best[1]:.1f} s / {agent.best[2]:.2f} kJ",
                 agent.iterations, agent.ctx.evaluator.evaluations, len(archive))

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
        mine: list[dict[str, Any]] = [{"action": agent.problem.action_ids[e.action], "start_s": e.start,
                 "finish_s": e.finish} for e in sched.entries(r)]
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

    def consensus(self) -> None:
        """Answer the proposal (again, if the broker asks again) until the broker is done."""
        deadline = time.monotonic() + 120.0
        acked: int | None = None
        next_ask = time.monotonic() + 1.0
        while time.monotonic() < deadline and not self._done_seen:
            for p in self.proposal_box.drain():
                if p.sender != BROKER:
                    self.ignored += 1
                    continue
                ok, reason = self.check_proposal(p)
                if acked != p.seq:
                    log.info("proposal %d: %s (%s)", p.seq, "ack" if ok else "REJECT", reason)
                acked = p.seq
                self.proposal_ok = ok
                self.phase = "acked" if ok else "rejected"
                self.node.publish(self.node.keys.ack(self.rid),
                                  AckMsg(sender=self.rid, mission_id=self.mid,
                                         seq=self.node.next_seq(), proposal_seq=p.seq,
                                         ok=ok, reason=reason), block=True)
                self._progress(force=True)
            for m in self.control_box.drain():
                if m.sender != BROKER:
                    continue
                if m.command == "stop" and (m.robots is None or self.rid in m.robots):
                    self.send_final()  # the broker missed it
                elif m.command == "done":
                    self._done_seen = True
            self._take_elites_quietly()
            self._check_alive()
            if self._broker_lost_at is not None and acked is not None:
                return  # the broker finished and left
            if acked is not None and time.monotonic() >= next_ask:
                # "done" may have been lost (a drop fault): ask the broker's status
                next_ask = time.monotonic() + 1.0
                if self._broker_done():
                    self._done_seen = True
            time.sleep(0.02)
        if not self._done_seen:
            log.warning("no end of consensus from the broker within 120 s")

    def _broker_done(self) -> bool:
        for _, payload in self.node.get(self.node.keys.status, timeout=0.5):
            try:
                return bool(json.loads(payload).get("status") == "done")
            except (ValueError, AttributeError):
                return False
        return False

    def _take_elites_quietly(self) -> None:
        self.elites_box.drain()  # late messages: no longer useful

    def serve_schedule(self) -> None:
        from transport.node import json_bytes

        self.phase = "serving"
        payload = json_bytes({"robot": self.rid, "mission_id": self.mid,
                              "acknowledged": self.proposal_ok, "schedule": self.own_schedule})
        self.node.queryable(self.node.keys.schedule(self.rid), lambda: payload)
        log.info("serving my schedule on %s until interrupted", self.node.keys.schedule(self.rid))
        while True:
            if self.parent.gone():
                return
            time.sleep(0.2)

    # ------------------------------------------------------------------ main

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.open()
            self.mission = self.wait_mission()
            self.agent = self.prepare(self.mission)
            self.search()
            self.send_final()
            self.consensus()
            if self.serve:
                self.serve_schedule()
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


def cmd_robot(args: argparse.Namespace) -> int:
    try:
        robot = Robot(args)
    except ValueError as exc:
        print(f"mrplan robot: {exc}", file=sys.stderr)
        return EXIT_MISSION
    return robot.run()
