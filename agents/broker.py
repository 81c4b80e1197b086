"""``mrplan broker MISSION``: stage 1, the mission's publication, the end of planning, consensus.

Phases (the ``status`` of the status object served on ``result`` and ``status``):

``waiting``    until every robot of the mission holds its liveliness token (``--wait-timeout``:
               then it ends naming who is missing). Tokens of robots that are not in the
               mission are logged and ignored; other missions' robots live under other keys.
``planning``   stage 1 ran; the mission, mu, k, seed and the root alternatives are published
               (and served on ``mission`` for late joiners). The broker re-evaluates every
               elite it hears, tracks the coalition best and ends planning at the time limit
               (counted from when every robot has started its search, as the one-process
               coalition starts its clock after initialisation), after ``--stall`` seconds
               without a better coalition best, or when every live agent has used its
               iteration budget.
``consensus``  "stop" is published; each live robot answers with its archive; the archives are
               merged and the plan picked exactly as the one-process coalition does
               (``agents.search.solve._result``: a 100-plan archive fed in robot order, then
               ``pick`` by the criteria); the proposal is published and every live robot
               acknowledges its own schedule (``--ack-timeout``: then the broker goes on with
               those that did and records who did not).
``done``       the plan is served on ``result`` (JSON), written to ``--out`` with pictures.
``failed``     no plan (robots missing, all lost, no feasible plan); ``error`` says why.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any, Literal

from mission.decompose import Decomposition, decompose
from mission.plan import mission_id as make_mission_id
from mission.problem import Problem
from mission.result import Result
from mission.schedule import Evaluator
from transport.config import DEFAULT_BROKER_ENDPOINT, settings_from_args
from transport.faults import parse_faults
from transport.messages import (
    AckMsg,
    ControlMsg,
    ElitesMsg,
    EntryMsg,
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
    check_ids,
    evaluate_claim,
    terminate_on_sigterm,
    warm_up,
)
from .search.fitness import Archive
from .search.solve import _matching_alternative

log = logging.getLogger("mrplan.broker")

EXIT_OK, EXIT_MISSION, EXIT_INFEASIBLE, EXIT_ROBOTS = 0, 2, 3, 4
REPEAT_S = 0.5
#: the time limit counts from when every robot has started its search, or from this long
#: after the mission's publication if some robot never reports
START_GRACE_S = 30.0


class BrokerFailure(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class Broker:
    def __init__(self, args: argparse.Namespace, problem: Problem) -> None:
        self.args = args
        self.problem = problem
        self.mid = make_mission_id(problem, args.mission_id)
        self.robots = list(problem.robot_ids)
        check_ids(self.mid, self.robots)
        self.seed = int(args.seed)
        self.time_limit = args.time_limit
        self.settings = settings_from_args(args, default_listen=[DEFAULT_BROKER_ENDPOINT])
        self.faults = parse_faults(args.faults, self.robots) if args.faults else None
        self.ev = Evaluator(problem)
        self.parent = ParentWatch()
        self.lock = threading.Lock()
        self.phase = "waiting"
        self.error: str | None = None
        self.present: set[str] = set()
        self.lost: set[str] = set()
        self.ignored_robots: set[str] = set()
        #: robots whose token (re)appeared since the last look
        self.arrivals: list[str] = []
        self.progress: dict[str, ProgressMsg] = {}
        self.finals: dict[str, FinalMsg] = {}
        self.acks: dict[str, AckMsg] = {}
        self.last_elites: dict[str, list[tuple[Any, float, float]]] = {}
        self.elite_msgs: dict[str, int] = {r: 0 for r in self.robots}
        self.elites_rejected = 0
        self.best: tuple[Any, float, float] | None = None
        self.best_score = math.inf
        self.best_from: str | None = None
        self.history: list[tuple[float, float, float]] = []
        self.t0 = time.perf_counter()
        self.t_plan: float | None = None
        self.t_improved: float | None = None
        #: when every robot had started its search: the time limit counts from here
        self.t_search: float | None = None
        self.plan: dict[str, Any] | None = None
        self._plan_bytes: bytes | None = None
        self._mission_bytes: bytes | None = None
        self.dec: Decomposition | None = None
        self.node: Any = None

    # ------------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        now = time.perf_counter()
        st: dict[str, Any] = {
            "status": self.phase,
            "mission_id": self.mid,
            "robots": {r: self._robot_state(r) for r in self.robots},
            "elapsed_s": round(now - self.t0, 3),
        }
        if self.t_plan is not None:
            st["planning_s"] = round(now - self.t_plan, 3)
        if self.t_search is not None:
            st["search_s"] = round(now - self.t_search, 3)
        if self.time_limit is not None:
            st["time_limit_s"] = self.time_limit
        if self.best is not None:
            st["best"] = {"makespan_s": self.best[1], "cost_kj": self.best[2],
                          "from": self.best_from}
        if self.progress:
            st["agents"] = {r: {"phase": p.phase, "best_makespan_s": p.best_makespan,
                                "best_cost_kj": p.best_cost, "iterations": p.iterations,
                                "evaluations": p.evaluations, "msgs_out": p.msgs_out,
                                "bytes_out": p.bytes_out}
                            for r, p in sorted(self.progress.items())}
        if self.phase in ("waiting", "failed"):
            st["missing"] = [r for r in self.robots if r not in self.present]
        if self.ignored_robots:
            st["ignored"] = sorted(self.ignored_robots)
        if self.node is not None and self.node.codec.stats.total_dropped:
            st["dropped"] = dict(self.node.codec.stats.dropped)
        if self.acks:
            st["acks"] = {r: a.ok for r, a in self.acks.items()}
        if self.error:
            st["error"] = self.error
        if self.plan is not None:
            st["makespan_s"] = self.plan["makespan_s"]
            st["cost_kj"] = self.plan["cost_kj"]
        return st

    def _robot_state(self, r: str) -> str:
        if r in self.lost:
            return "lost"
        if r not in self.present:
            return "missing"
        p = self.progress.get(r)
        return p.phase if p is not None else "present"

    def _answer_result(self) -> bytes:
        with self.lock:
            if self._plan_bytes is not None:
                return self._plan_bytes
            return json.dumps(self.status(), indent=1).encode()

    def _answer_status(self) -> bytes:
        with self.lock:
            return json.dumps(self.status(), indent=1).encode()

    def _answer_mission(self) -> bytes | None:
        return self._mission_bytes

    def set_phase(self, phase: str) -> None:
        with self.lock:
            self.phase = phase
        log.info("phase: %s", phase)

    # ------------------------------------------------------------------ events

    def live(self) -> list[str]:
        return [r for r in self.robots if r in self.present and r not in self.lost]

    def _poll(self) -> None:
        """Drain every inbox once: tokens, progress, elites, finals, acks."""
        with self.lock:
            for key, alive in self.watch.drain():
                rid = key.rsplit("/", 1)[-1]
                if rid not in self.robots:
                    if rid not in self.ignored_robots:
                        log.warning("ignoring robot %s: not a robot of mission %s", rid, self.mid)
                        self.ignored_robots.add(rid)
                    continue
                if alive:
                    if rid in self.lost:
                        log.warning("robot %s is back", rid)
                        self.lost.discard(rid)
                    elif rid not in self.present:
                        log.info("robot %s is present", rid)
                    self.present.add(rid)
                    self.arrivals.append(rid)
                elif rid in self.present and rid not in self.lost:
                    if self.phase == "done":
                        log.info("robot %s left", rid)
                    else:
                        log.warning("robot %s lost (its liveliness token is gone)", rid)
                        self.lost.add(rid)
            for p in self.progress_box.drain():
                if p.sender in self.robots:
                    self.progress[p.sender] = p
                    if p.phase == "error" and p.error:
                        log.error("robot %s: %s", p.sender, p.error)
            for m in self.elites_box.drain():
                self._take_elites(m)
            for f in self.final_box.drain():
                if f.sender in self.robots and f.sender not in self.finals:
                    self.finals[f.sender] = f
            for a in self.ack_box.drain():
                if a.sender in self.robots:
                    self.acks[a.sender] = a

    def _take_elites(self, m: ElitesMsg) -> None:
        if m.sender not in self.robots:
            return
        self.elite_msgs[m.sender] += 1
        kept: list[tuple[Any, float, float]] = []
        for e in m.elites:
            got = evaluate_claim(self.problem, self.ev, e.routes)
            if got is None:
                self.elites_rejected += 1
                continue
            kept.append(got)
            routes, mk, c = got
            s = self.ev.score(mk, c)
            if s < self.best_score - 1e-12:
                self.best, self.best_score, self.best_from = got, s, m.sender
                now = time.perf_counter()
                self.t_improved = now
                self.history.append((now - (self.t_search or self.t_plan or now), mk, c))
        if kept:
            self.last_elites[m.sender] = kept

    # ------------------------------------------------------------------ phases

    def open(self) -> None:
        from transport.node import Node

        self.warm_s = warm_up()
        try:
            self.node = Node(self.settings, BROKER, self.mid)
        except Exception as exc:  # zenoh.ZError: an endpoint in use, unreachable, bad config
            raise BrokerFailure(f"cannot open the Zenoh session (listen "
                                f"{self.settings.listen}, connect {self.settings.connect}): "
                                f"{str(exc).split(' at ')[0]}", EXIT_ROBOTS) from None
        k = self.node.keys
        self.watch = self.node.watch(k.robots)
        self.progress_box = self.node.inbox(k.progress("*"), ("progress",), size=1024,
                                            filtered=False)
        self.elites_box = self.node.inbox(k.elites("*"), ("elites",), size=1024, filtered=False)
        self.final_box = self.node.inbox(k.final("*"), ("final",), size=256, filtered=False)
        self.ack_box = self.node.inbox(k.ack("*"), ("ack",), size=256, filtered=False)
        self.node.queryable(k.result, self._answer_result)
        self.node.queryable(k.status, self._answer_status)
        self.node.queryable(k.mission, self._answer_mission)
        self.node.token(k.broker)
        log.info("READY broker mission %s robots %s listen %s connect %s zid %s",
                 self.mid, ",".join(self.robots), self.settings.listen, self.settings.connect,
                 self.node.zid)

    def _tick(self) -> None:
        if self.parent.gone():
            raise BrokerFailure("the launcher is gone", EXIT_ROBOTS)
        time.sleep(0.02)

    def wait_robots(self) -> None:
        timeout = float(self.args.wait_timeout)
        deadline = time.perf_counter() + timeout
        while True:
            self._poll()
            if all(r in self.present for r in self.robots):
                log.info("all %d robots present after %.2f s", len(self.robots),
                         time.perf_counter() - self.t0)
                return
            if time.perf_counter() > deadline:
                missing = [r for r in self.robots if r not in self.present]
                raise BrokerFailure(
                    f"mission {self.mid}: robot{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(missing)} did not show up within {timeout:g} s (present: "
                    f"{', '.join(sorted(self.present)) or 'none'})", EXIT_ROBOTS)
            self._tick()

    def publish_mission(self) -> None:
        p = self.problem
        self.dec = decompose(p, mu=self.args.mu, k=self.args.k)
        if not self.dec.alternatives:
            raise BrokerFailure("stage 1 found no way to complete the mission", EXIT_INFEASIBLE)
        data = p.mission.model_dump(mode="json", exclude_none=True)
        override = self.criteria_override
        msg = MissionMsg(
            sender=BROKER, mission_id=self.mid, seq=self.node.next_seq(),
            mission=data, source=p.source, criteria_override=override,
            digest=mission_digest(data, override), robots=self.robots, seed=self.seed,
            mu=self.args.mu, k=self.args.k,
            alternatives=alternatives_ids(p, self.dec.alternatives),
            time_limit=self.time_limit, iterations=self.args.iterations,
            faults=self.args.faults or None,
        )
        self.digest = msg.digest
        self._mission_bytes = self.node.encode(msg)
        with self.lock:
            self.phase = "planning"
            self.t_plan = time.perf_counter()
            self.t_improved = self.t_plan
        self.node.publish(self.node.keys.mission, msg, block=True)
        log.info("stage 1: %d alternatives in %.3f s; mission published (%d bytes); planning "
                 "for %s", len(self.dec.alternatives), self.dec.elapsed_s,
                 len(self._mission_bytes),
                 f"{self.time_limit:g} s" if self.time_limit is not None else "ever")

    def plan_until_done(self) -> str:
        stall = self.args.stall
        while True:
            self._poll()
            now = time.perf_counter()
            assert self.t_plan is not None
            live = self.live()
            if self.t_search is None:
                started = all(r in self.progress and self.progress[r].phase != "waiting"
                              for r in live)
                if started or now - self.t_plan > START_GRACE_S:
                    self.t_search = self.t_improved = now
                    log.info("search started on %d robots %.2f s after the mission's "
                             "publication", len(live), now - self.t_plan)
                else:
                    self._tick()
                    continue
            if not live:
                if self.best is None:
                    raise BrokerFailure("every robot was lost before any plan was shared",
                                        EXIT_ROBOTS)
                return "every robot was lost"
            if self.time_limit is not None and now - self.t_search >= self.time_limit:
                return f"time limit {self.time_limit:g} s"
            if stall is not None and self.t_improved is not None and now - self.t_improved >= stall:
                return f"no better plan for {stall:g} s"
            phases = [self.progress[r].phase if r in self.progress else "" for r in live]
            if all(ph in ("done", "error") for ph in phases):
                if all(ph == "error" for ph in phases):
                    errs = {r: self.progress[r].error for r in live}
                    raise BrokerFailure(f"every robot failed: {errs}", EXIT_MISSION)
                return "every agent is done"
            self._tick()

    def _control(self, command: Literal["stop", "done"], robots: list[str] | None, reason: str = "") -> None:
        self.node.publish(self.node.keys.control,
                          ControlMsg(sender=BROKER, mission_id=self.mid, seq=self.node.next_seq(),
                                     command=command, robots=robots, reason=reason), block=True)

    def collect_finals(self, reason: str) -> None:
        self.set_phase("consensus")
        self.t_stop = time.perf_counter()
        log.info("planning ends: %s", reason)
        self.end_reason = reason
        deadline = self.t_stop + float(self.args.ack_timeout)
        last = 0.0
        while True:
            self._poll()
            waiting = [r for r in self.live() if r not in self.finals
                       and (self.progress.get(r) is None or self.progress[r].phase != "error")]
            if not waiting:
                return
            now = time.perf_counter()
            if now > deadline:
                log.warning("no archive from %s within %g s: going on without", waiting,
                            self.args.ack_timeout)
                return
            if now - last >= REPEAT_S:
                self._control("stop", waiting, reason)
                last = now
            self._tick()

    def merge(self) -> tuple[Archive, dict[str, Any]]:
        """The merged archive, as ``solve._result``: a 100-plan archive fed in robot order
        (every archive re-evaluated here); robots without an archive add their last elites."""
        archive = Archive(size=100)
        rejected = 0
        for r in self.robots:
            if r in self.finals:
                items: list[Any] = [(e.routes, e.makespan, e.cost) for e in self.finals[r].archive]
            else:
                items = self.last_elites.get(r, [])
            for routes, _mk, _c in items:
                got = evaluate_claim(self.problem, self.ev, routes)
                if got is None:
                    rejected += 1
                    continue
                archive.add(*got)
        if not self.finals and self.best is not None:
            archive.add(*self.best)
        return archive, {"archive_rejected": rejected,
                         "archives_from": [r for r in self.robots if r in self.finals],
                         "elites_from": [r for r in self.robots if r not in self.finals
                                         and r in self.last_elites]}

    def propose(self, archive: Archive) -> tuple[Any, ProposalMsg]:
        pick = archive.pick(self.ev.weights)
        if pick is None:
            raise BrokerFailure("no feasible plan was found", EXIT_INFEASIBLE)
        sched = self.ev.schedule(pick.routes)
        p = self.problem
        schedules = {
            rid: [EntryMsg(action=p.action_ids[e.action], start_s=e.start, finish_s=e.finish)
                  for e in sched.entries(r)]
            for r, rid in enumerate(p.robot_ids)
        }
        msg = ProposalMsg(sender=BROKER, mission_id=self.mid, seq=self.node.next_seq(),
                          digest=self.digest, routes=[list(r) for r in pick.routes],
                          makespan=sched.makespan, cost=sched.cost, schedules=schedules)
        return sched, msg

    def collect_acks(self, proposal: ProposalMsg) -> dict[str, Any]:
        t0 = time.perf_counter()
        deadline = t0 + float(self.args.ack_timeout)
        last = 0.0
        while True:
            self._poll()
            live = self.live()
            answered = {r for r, a in self.acks.items() if a.proposal_seq == proposal.seq}
            waiting = [r for r in live if r not in answered
                       and (self.progress.get(r) is None or self.progress[r].phase != "error")]
            now = time.perf_counter()
            if not waiting or now > deadline:
                break
            if now - last >= REPEAT_S:
                self.node.publish(self.node.keys.proposal, proposal, block=True)
                last = now
            self._tick()
        acks: dict[str, str] = {}
        for r in self.robots:
            a = self.acks.get(r)
            if a is not None and a.proposal_seq == proposal.seq:
                acks[r] = "ok" if a.ok else f"rejected: {a.reason}"
            elif r in self.lost:
                acks[r] = "lost"
            else:
                acks[r] = "missing"
        missing = [r for r, v in acks.items() if v != "ok"]
        if missing:
            log.warning("consensus without %s: %s", missing, {r: acks[r] for r in missing})
        else:
            log.info("every robot acknowledged its schedule (%.3f s)", time.perf_counter() - t0)
        return {"acks": acks, "agreed": [r for r, v in acks.items() if v == "ok"],
                "not_agreed": missing, "consensus_s": round(time.perf_counter() - t0, 4)}

    def build_stats(self, extra: dict[str, Any], consensus: dict[str, Any]) -> dict[str, Any]:
        wall = time.perf_counter() - (self.t_plan or self.t0)
        t_search = self.t_search or self.t_plan
        plan_wall = (self.t_stop - t_search) if t_search else 0.0
        per: dict[str, Any] = {}
        for r in self.robots:
            f = self.finals.get(r)
            if f is not None:
                per[r] = dict(f.stats)
            elif r in self.progress:
                p = self.progress[r]
                per[r] = {"phase": p.phase, "iterations": p.iterations, "cycles": p.cycles,
                          "evaluations": p.evaluations, "msgs_out": p.msgs_out,
                          "bytes_out": p.bytes_out, "msgs_in": p.msgs_in, "bytes_in": p.bytes_in,
                          "search_s": p.search_s, "transport_s": p.transport_s,
                          "receive_s": p.receive_s, "final": False}
            else:
                per[r] = {"final": False}
            if r in self.lost:
                per[r]["lost"] = True
        for s in per.values():
            w = s.get("search_wall_s") or plan_wall or 1e-9
            if "msgs_out" in s:
                s.setdefault("msgs_out_per_s", round(s["msgs_out"] / w, 3))
                s.setdefault("bytes_out_per_s", round(s["bytes_out"] / w, 1))
            busy = s.get("search_s", 0) + s.get("receive_s", 0) + s.get("transport_s", 0)
            if busy > 0:
                s["messaging_share"] = round(s.get("transport_s", 0) / busy, 5)
                s["receive_share"] = round(s.get("receive_s", 0) / busy, 5)
            pc, mc = s.get("process_cpu_s"), s.get("main_thread_cpu_s")
            if pc and mc is not None:
                s["zenoh_threads_cpu_s"] = round(max(pc - mc, 0.0), 4)
                s["messaging_cpu_share"] = round(
                    (max(pc - mc, 0.0) + s.get("transport_s", 0)) / pc, 5)
        elites_out = sum(s.get("out_by_kind", {}).get("elites", 0) for s in per.values())
        msgs = sum(s.get("msgs_out", 0) for s in per.values())
        bytes_ = sum(s.get("bytes_out", 0) for s in per.values())
        return {
            "agents": len(self.robots),
            "solver": "cbm-distributed",
            "evaluations": sum(s.get("evaluations", 0) for s in per.values()),
            "iterations": sum(s.get("iterations", 0) for s in per.values()),
            "cycles": sum(s.get("cycles", 0) for s in per.values()),
            "wall_s": round(wall, 3),
            "planning_s": round(plan_wall, 3),
            "startup_s": round((self.t_search or self.t_stop) - self.t_plan, 3)
            if self.t_plan else None,
            "stage1_s": round(self.dec.elapsed_s, 4) if self.dec else None,
            "end": self.end_reason,
            "messages": elites_out,
            "messages_total": msgs,
            "bytes": bytes_,
            "messages_per_s": round(msgs / max(plan_wall, 1e-9), 2),
            "bytes_per_s": round(bytes_ / max(plan_wall, 1e-9), 1),
            "elites_rejected_by_broker": self.elites_rejected,
            "broker": {"decode": self.node.codec.stats.as_dict(), **self.node.traffic.as_dict()},
            "lost": sorted(self.lost),
            "ignored_robots": sorted(self.ignored_robots),
            "consensus": consensus,
            "merge": extra,
            "per_robot": per,
        }

    def finish(self, sched: Any, archive: Archive, stats: dict[str, Any]) -> None:
        actions = sorted(a for r in sched.routes for a in r)
        alt = _matching_alternative(self.dec, actions) if self.dec else None
        result = Result(self.problem, "cbm-distributed", "feasible", sched, alt,
                        archive.front(), stats, self.seed, self.history)
        plan = result.plan(self.mid)
        plan["history"] = [{"t_s": round(t, 3), "makespan_s": m, "cost_kj": c}
                           for t, m, c in self.history]
        with self.lock:
            self.plan = plan
            self._plan_bytes = json.dumps(plan, indent=1).encode()
            self.phase = "done"
        log.info("phase: done (serving the plan on %s)", self.node.keys.result)
        self._control("done", None, "consensus reached")
        if self.args.out:
            path = Path(self.args.out)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(plan, indent=1) + "\n", encoding="utf-8")
            log.info("wrote %s", path)
            if not self.args.no_pictures:
                write_pictures(self.problem, plan, path.parent)
        else:
            sys.stdout.write(json.dumps(plan, indent=1) + "\n")
            sys.stdout.flush()
        log.info("%s: makespan %.1f s, cost %.2f kJ, %d agents, %d evaluations, %d messages",
                 self.mid, plan["makespan_s"], plan["cost_kj"], stats["agents"],
                 stats["evaluations"], stats["messages_total"])

    def serve_forever(self) -> None:
        log.info("serving %s until interrupted", self.node.keys.result)
        self.arrivals.clear()
        while True:
            self._poll()
            if self.arrivals:
                # a robot (re)started after the end: planning is over, it may leave
                late, self.arrivals = self.arrivals, []
                log.info("robot %s arrived after the end: told to stop", ", ".join(late))
                self._control("stop", late, "planning is over")
                self._control("done", late, "consensus reached")
            if self.parent.gone():
                return
            time.sleep(0.1)

    # ------------------------------------------------------------------ main

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.open()
            self.wait_robots()
            self.publish_mission()
            reason = self.plan_until_done()
            self.collect_finals(reason)
            archive, extra = self.merge()
            sched, proposal = self.propose(archive)
            with self.lock:
                self.proposal = proposal
            consensus = self.collect_acks(proposal)
            stats = self.build_stats(extra, consensus)
            self.finish(sched, archive, stats)
            if self.args.serve:
                self.serve_forever()
            return EXIT_OK
        except BrokerFailure as exc:
            with self.lock:
                self.phase = "failed"
                self.error = str(exc)
            print(f"mrplan broker: {exc}", file=sys.stderr)
            if self.args.serve and self.node is not None and exc.code != EXIT_MISSION:
                try:
                    self.serve_forever()
                except KeyboardInterrupt:
                    pass
            return exc.code
        finally:
            if self.node is not None:
                self.node.close()

    @property
    def criteria_override(self) -> dict[str, float] | None:
        from .cli import parse_criteria

        return parse_criteria(getattr(self.args, "criteria", None))


def write_pictures(problem: Problem, plan: dict[str, Any], out_dir: Path) -> list[Path]:
    """gantt.png, front.png, tree.png (and more) via ``mission.plots``, if it is there."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        from mission import plots
    except Exception as exc:
        log.info("no pictures: mission.plots is not available (%s)", exc)
        return []
    try:
        if hasattr(plots, "save_all"):
            paths = list(plots.save_all(problem, plan, out_dir))
        else:
            paths = _pictures_by_hand(plots, problem, plan, out_dir)
    except Exception as exc:
        log.warning("pictures failed: %s: %s", type(exc).__name__, exc)
        return []
    log.info("wrote %s", ", ".join(str(p) for p in paths))
    return paths


def _pictures_by_hand(plots: Any, problem: Problem, plan: dict[str, Any], out_dir: Path) -> list[Path]:
    from matplotlib.figure import Figure

    out: list[Path] = []
    for name, draw in (("gantt.png", lambda ax: plots.plot_gantt(problem, plan, ax=ax)),
                       ("front.png", lambda ax: plots.plot_front(plan, ax=ax)),
                       ("tree.png", lambda ax: plots.plot_tree(problem, plan, ax=ax))):
        fig = Figure(figsize=(10, 5))
        draw(fig.add_subplot())
        fig.savefig(out_dir / name, dpi=120, bbox_inches="tight")
        out.append(out_dir / name)
    return out


def load_problem(args: argparse.Namespace) -> Problem:
    """The mission (errors as for `mrplan plan`), restricted to ``--robots`` if given."""
    from mission.errors import Issue, MissionError

    from .cli import load_problem as load

    problem = load(args)
    if getattr(args, "robots", None):
        wanted = [r.strip() for r in args.robots.split(",") if r.strip()]
        unknown = [r for r in wanted if r not in problem.robot_ids]
        if unknown:
            raise MissionError([Issue("--robots", f"{', '.join(unknown)}: not robots of the "
                                      f"mission ({', '.join(problem.robot_ids)})")])
        # as Problem.with_robots, keeping a --criteria override
        from mission.problem import compile_mission

        from .cli import parse_criteria

        data = problem.mission.model_dump(mode="json", exclude_none=True)
        data["robots"] = [r for r in data["robots"] if r["id"] in set(wanted)]
        problem = compile_mission(data, problem.source, parse_criteria(args.criteria))
    return problem


def cmd_broker(args: argparse.Namespace) -> int:
    problem = load_problem(args)  # MissionError -> message, exit 2 (cli.main)
    if args.faults:
        parse_faults(args.faults, problem.robot_ids)
    return Broker(args, problem).run()
