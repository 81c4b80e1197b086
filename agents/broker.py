"""``mrplan broker MISSION``: stage 1, the mission's publication, the end of planning, consensus.

Phases (the ``status`` of the status object served on ``result`` and ``status``):

``waiting``    until every robot of the mission holds its liveliness token (``--wait-timeout``:
               then it ends naming who is missing). Tokens of robots that are not in the
               mission are logged and ignored; other missions' robots live under other keys.
               It also asks the robots' ``state`` queryables: robots that already plan this
               mission mean that a broker died and this one takes over (below).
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
``done``       the plan is served on ``result`` (JSON), written to ``--out`` with pictures,
               and sent to the robots (``plan``), which keep it.
``failed``     no plan (robots missing, all lost, no feasible plan); ``error`` says why.

Faults (docs/distributed.md, "Faults"):

* **Rosters.** The robots taking part are the *roster*; a change is a new *revision* of the
  mission: a robot whose liveliness token goes (killed, frozen, cut off) is dropped, one
  whose token comes back (woken up, restarted, joining late) is taken back in. The broker
  compiles the mission for the new roster (``agents.roster.roster_problem``), runs stage 1
  on it again (another decomposition where the survivors cannot do the old one) and
  publishes it with ``revision`` + 1; every robot of the roster rebuilds its agent for it.
  The search goes on at least ``--replan-time`` seconds after the robots resumed; a change
  during consensus sends everyone back to planning. Messages of another revision are
  dropped (``stale``). When the survivors cannot complete the mission the broker waits
  ``--wait-timeout`` seconds for a robot to come back, then fails (exit 4).
* **After consensus** (``--serve``): a robot of the plan that is lost makes the broker plan
  what is left on its own (``mission.replan``: kept, lost and abandoned actions) with the
  survivors, at plan time ``--replan-at`` (default: seconds since consensus), and serve the
  merged plan with ``revision`` + 1.
* **A restarted broker** (same mission id, same endpoints) reads the robots' ``state``: a
  plan the robots hold is served again as it was; a search in progress goes on with the
  robots' roster, revision, elites and archives, and the time already searched counts.
* **Link faults** apply to the broker's receive path too; everything the broker needs is
  repeated until answered (mission, stop, proposal), acknowledgements must agree twice
  before a rejection counts.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Literal

from mission.decompose import Decomposition, decompose
from mission.errors import MissionError
from mission.plan import mission_id as make_mission_id
from mission.problem import Problem
from mission.result import Result
from mission.schedule import OK, Evaluator
from transport.config import DEFAULT_BROKER_ENDPOINT
from transport.faults import FaultPlan, LinkFilter, parse_faults
from transport.messages import (
    AckMsg,
    ControlMsg,
    ElitesMsg,
    EntryMsg,
    FaultMsg,
    FinalMsg,
    MissionMsg,
    PlanMsg,
    ProgressMsg,
    ProposalMsg,
    StateMsg,
    mission_digest,
)

from .config import BrokerConfig
from .roster import in_base_order, roster_mission, roster_problem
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
#: a restarted broker waits this long after the last robot token for their states
STATE_SETTLE_S = 0.3


class BrokerFailure(Exception):
    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class RosterChanged(Exception):
    """A new roster was published during consensus: back to planning."""


class Broker:
    def __init__(self, config: BrokerConfig, problem: Problem) -> None:
        self.config = config
        pc = config.planning
        self.base = problem
        self.problem = problem
        self.mid = make_mission_id(problem, config.mission_id)
        self.base_robots = list(problem.robot_ids)
        self.robots = self.base_robots  # every robot of the mission (the roster's superset)
        check_ids(self.mid, self.robots)
        self.seed = pc.seed
        self.time_limit = pc.time_limit
        self.replan_time = pc.replan_time
        self.replan_at = pc.replan_at
        self.settings = config.transport.settings(default_listen=[DEFAULT_BROKER_ENDPOINT])
        self.faults: FaultPlan = parse_faults(pc.faults, self.robots)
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
        self.ack_count: Counter[str] = Counter()
        self.last_elites: dict[str, list[tuple[Any, float, float]]] = {}
        self.elite_msgs: dict[str, int] = {r: 0 for r in self.robots}
        self.elites_rejected = 0
        self.stale = 0
        self.best: tuple[Any, float, float] | None = None
        self.best_score = math.inf
        self.best_from: str | None = None
        self.history: list[tuple[float, float, float]] = []
        self.t0 = time.perf_counter()
        self.t_plan: float | None = None
        self.t_improved: float | None = None
        #: when every robot had started its search: the time limit counts from here
        self.t_search: float | None = None
        self.t_stop = self.t0
        self.deadline: float | None = None
        self.end_reason = ""
        self.plan: dict[str, Any] | None = None
        self._plan_bytes: bytes | None = None
        self._mission_bytes: bytes | None = None
        self.dec: Decomposition | None = None
        self.node: Any = None
        # rosters and faults
        self.roster: list[str] = list(self.robots)
        self.revision = 0
        self.plan_revision = 0
        self.mission_msg: MissionMsg | None = None
        self.digest = ""
        self.roster_dirty = False
        self.blocked: str | None = None
        self.blocked_since: float | None = None
        self.rosters: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.fault_events: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []
        self.restored: dict[str, Any] | None = None
        self._resumed = True
        self._last_mission_put = 0.0
        self.t_consensus_wall: float | None = None

    # ------------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        now = time.perf_counter()
        st: dict[str, Any] = {
            "status": self.phase,
            "mission_id": self.mid,
            "robots": {r: self._robot_state(r) for r in self.robots},
            "roster": list(self.roster),
            "roster_revision": self.revision,
            "revision": self.plan_revision,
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
            st["agents"] = {r: {"phase": p.phase, "revision": p.revision,
                                "best_makespan_s": p.best_makespan,
                                "best_cost_kj": p.best_cost, "iterations": p.iterations,
                                "evaluations": p.evaluations, "msgs_out": p.msgs_out,
                                "bytes_out": p.bytes_out}
                            for r, p in sorted(self.progress.items())}
        if self.phase in ("waiting", "failed"):
            st["missing"] = [r for r in self.robots if r not in self.present]
        if self.lost:
            st["lost"] = sorted(self.lost)
        if self.ignored_robots:
            st["ignored"] = sorted(self.ignored_robots)
        if self.node is not None and self.node.codec.stats.total_dropped:
            st["dropped"] = dict(self.node.codec.stats.dropped)
        if self.acks:
            st["acks"] = {r: a.ok for r, a in self.acks.items()}
        if self.blocked:
            st["blocked"] = self.blocked
        if self.replans:
            st["replanned"] = self.replans[-1]
        if self.restored:
            st["restored"] = self.restored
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
        if r not in self.roster and self.phase in ("planning", "consensus"):
            return "joining"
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

    def _t(self) -> float:
        """Seconds since planning started (the faults' clock), 0 before."""
        return round(time.perf_counter() - self.t_plan, 4) if self.t_plan is not None else 0.0

    # ------------------------------------------------------------------ events

    def live(self) -> list[str]:
        return [r for r in self.roster if r in self.present and r not in self.lost]

    def _poll(self) -> None:
        """Drain every inbox once: tokens, progress, elites, finals, acks, faults."""
        with self.lock:
            for key, alive in self.watch.drain():
                rid = key.rsplit("/", 1)[-1]
                if rid not in self.robots:
                    if rid not in self.ignored_robots:
                        log.warning("ignoring robot %s: not a robot of mission %s", rid, self.mid)
                        self.ignored_robots.add(rid)
                    continue
                self._token(rid, alive)
            for p in self.progress_box.drain():
                if p.sender in self.robots:
                    self.progress[p.sender] = p
                    if p.phase == "error" and p.error:
                        log.error("robot %s: %s", p.sender, p.error)
            for m in self.elites_box.drain():
                if m.revision != self.revision:
                    self.stale += 1
                    continue
                self._take_elites(m)
            for f in self.final_box.drain():
                if f.revision != self.revision:
                    self.stale += 1
                    continue
                if f.sender in self.roster and f.sender not in self.finals:
                    self.finals[f.sender] = f
            for a in self.ack_box.drain():
                if a.revision != self.revision:
                    self.stale += 1
                    continue
                if a.sender in self.roster:
                    prev = self.acks.get(a.sender)
                    if prev is None or prev.proposal_seq != a.proposal_seq:
                        self.ack_count[a.sender] = 0
                    self.acks[a.sender] = a
                    self.ack_count[a.sender] += 1
            for fm in self.fault_box.drain():
                self._take_fault(fm)
        if self.phase in ("planning", "consensus"):
            self._resend_mission()

    def _token(self, rid: str, alive: bool) -> None:
        now_wall = time.time()
        if alive:
            back = rid in self.lost
            if back:
                log.warning("robot %s is back", rid)
                self.lost.discard(rid)
                self.events.append({"robot": rid, "event": "back", "t_s": self._t(),
                                    "wall": now_wall})
            elif rid not in self.present:
                log.info("robot %s is present", rid)
                if self.phase in ("planning", "consensus"):
                    self.events.append({"robot": rid, "event": "joined", "t_s": self._t(),
                                        "wall": now_wall})
            self.present.add(rid)
            self.arrivals.append(rid)
            if (rid not in self.roster or self.blocked) and self.phase in ("planning",
                                                                           "consensus"):
                self.roster_dirty = True
        elif rid in self.present and rid not in self.lost:
            if self.phase in ("done", "replanning", "failed"):
                # after consensus a robot without --serve leaves: not a failure
                f, p = self.finals.get(rid), self.progress.get(rid)
                if (rid not in self.roster or not self.config.planning.serve
                        or (p is not None and p.phase == "leaving")
                        or (f is not None and f.stats.get("serve") is False)):
                    log.info("robot %s left", rid)
                    self.present.discard(rid)
                    return
            log.warning("robot %s lost (its liveliness token is gone)", rid)
            self.lost.add(rid)
            self.events.append({"robot": rid, "event": "lost", "t_s": self._t(),
                                "wall": now_wall, "phase": self.phase})
            if rid in self.roster:
                self.roster_dirty = True

    def _take_fault(self, m: FaultMsg) -> None:
        if m.robot not in self.robots:
            return
        self.fault_events.append({"robot": m.robot, "action": m.action, "at_s": m.at_s,
                                  "wall": m.t})

    def _take_elites(self, m: ElitesMsg) -> None:
        if m.sender not in self.roster:
            return
        self.elite_msgs[m.sender] += 1
        kept: list[tuple[Any, float, float]] = []
        for e in m.elites:
            got = evaluate_claim(self.problem, self.ev, e.routes)
            if got is None:
                self.elites_rejected += 1
                continue
            kept.append(got)
            self._offer(got, m.sender)
        if kept:
            self.last_elites[m.sender] = kept

    def _offer(self, got: tuple[Any, float, float], sender: str) -> None:
        routes, mk, c = got
        s = self.ev.score(mk, c)
        if s < self.best_score - 1e-12:
            self.best, self.best_score, self.best_from = got, s, sender
            now = time.perf_counter()
            self.t_improved = now
            self.history.append((now - (self.t_search or self.t_plan or now), mk, c))

    # ------------------------------------------------------------------ rosters

    def set_roster(self, robots: list[str], reason: str, revision: int | None = None) -> bool:
        """Compile the mission for ``robots`` and make it the current revision (not yet
        published). False (and ``blocked`` says why) when they cannot complete it."""
        t0 = time.perf_counter()
        try:
            problem = roster_problem(self.base, robots, self.criteria_override)
            dec = decompose(problem, mu=self.config.planning.mu, k=self.config.planning.k)
        except MissionError as err:
            first = str(err).splitlines()
            detail = (first[1] if len(first) > 1 else first[0]).strip().lstrip("- ")
            why = f"robots {', '.join(robots) or 'none'} cannot complete the mission: {detail}"
            self._block(why)
            return False
        if not dec.alternatives:
            self._block(f"stage 1 found no way to complete the mission with {', '.join(robots)}")
            return False
        data = roster_mission(self.base, robots)
        override = self.criteria_override
        rev = self.revision + 1 if revision is None else revision
        if not self.rosters and revision is None:
            rev = 0
        msg = MissionMsg(
            sender=BROKER, mission_id=self.mid, seq=self.node.next_seq(), revision=rev,
            mission=data, source=self.base.source, criteria_override=override,
            digest=mission_digest(data, override), robots=list(robots), seed=self.seed,
            mu=self.config.planning.mu, k=self.config.planning.k,
            alternatives=alternatives_ids(problem, dec.alternatives),
            time_limit=self.time_limit, iterations=self.config.planning.iterations,
            faults=self.config.planning.faults or None,
        )
        with self.lock:
            self.problem, self.dec, self.ev = problem, dec, Evaluator(problem)
            self.roster, self.revision, self.mission_msg = list(robots), rev, msg
            self.digest = msg.digest
            self._mission_bytes = self.node.encode(msg)
            self.best, self.best_score, self.best_from = None, math.inf, None
            self.last_elites.clear()
            self.finals.clear()
            self.acks.clear()
            self.ack_count.clear()
            self.blocked = None
            self.blocked_since = None
        self.rosters.append({"revision": rev, "robots": list(robots), "reason": reason,
                             "t_s": self._t(), "wall": time.time(),
                             "compile_s": round(time.perf_counter() - t0, 4),
                             "stage1_s": round(dec.elapsed_s, 4),
                             "alternatives": len(dec.alternatives)})
        return True

    def _block(self, why: str) -> None:
        if self.blocked != why:
            log.error("%s: waiting up to %g s for a robot to come back", why,
                      self.config.planning.wait_timeout)
        self.blocked = why
        if self.blocked_since is None:
            self.blocked_since = time.perf_counter()

    def publish_mission(self) -> None:
        assert self.mission_msg is not None
        self._last_mission_put = time.perf_counter()
        self.node.publish(self.node.keys.mission, self.mission_msg, block=True)

    def _resend_mission(self) -> None:
        """Every REPEAT_S, again to robots of the roster not yet on this revision."""
        now = time.perf_counter()
        if self.mission_msg is None or now - self._last_mission_put < REPEAT_S:
            return
        behind = [r for r in self.live()
                  if r not in self.progress or self.progress[r].revision != self.revision]
        # robots outside the roster must hear that they are out (a woken robot, say)
        out = [r for r in self.robots if r not in self.roster and r in self.present
               and r not in self.lost and r in self.progress
               and self.progress[r].revision < self.revision
               and self.progress[r].phase not in ("benched", "error")]
        if behind or out:
            self.publish_mission()

    def reroster(self) -> bool:
        """A new roster if the live robots differ from it; True when one was published."""
        self.roster_dirty = False
        live = in_base_order(self.robots, {r for r in self.present if r not in self.lost})
        if live == self.roster:
            if self.blocked:
                log.warning("the roster is whole again: %s", ", ".join(live))
                self.blocked = self.blocked_since = None
            return False
        if not live:
            return False
        gone = [r for r in self.roster if r not in live]
        new = [r for r in live if r not in self.roster]
        reason = "; ".join(x for x in (f"lost {', '.join(gone)}" if gone else "",
                                       f"back {', '.join(new)}" if new else "") if x)
        if not self.set_roster(live, reason):
            return False
        self.publish_mission()
        entry = self.rosters[-1]
        detect = [e["wall"] for e in self.events if e["robot"] in gone + new
                  and e["event"] in ("lost", "back", "joined")]
        if detect:
            entry["detect_to_roster_s"] = round(entry["wall"] - max(detect), 4)
        self._resumed = False
        self.t_improved = time.perf_counter()
        log.warning("revision %d of the mission: roster %s (%s); stage 1: %d alternatives",
                    self.revision, ", ".join(live), reason, entry["alternatives"])
        return True

    def _check_resumed(self, now: float) -> None:
        """When every robot of a new roster searches it: it gets at least --replan-time."""
        if self._resumed:
            return
        live = self.live()
        entry = self.rosters[-1]
        if time.time() - entry["wall"] > START_GRACE_S:
            self._resumed = True
            log.warning("revision %d: %s did not resume within %g s: going on", self.revision,
                        [r for r in live if r not in self.progress
                         or self.progress[r].revision != self.revision], START_GRACE_S)
            return
        if all(r in self.progress and self.progress[r].revision == self.revision
               and self.progress[r].phase in ("searching", "done", "error") for r in live):
            self._resumed = True
            entry["resumed_s"] = round(time.time() - entry["wall"], 4)
            if self.deadline is not None:
                self.deadline = max(self.deadline, now + self.replan_time)
            log.info("revision %d: every robot searches again (%.3f s after the roster)",
                     self.revision, entry["resumed_s"])

    # ------------------------------------------------------------------ phases

    def open(self) -> None:
        from transport.node import Node

        self.warm_s = warm_up()
        seed = self.seed * 1000 + 999
        try:
            self.node = Node(self.settings, BROKER, self.mid,
                             LinkFilter(BROKER, self.faults, seed=seed))
        except Exception as exc:  # zenoh.ZError: an endpoint in use, unreachable, bad config
            raise BrokerFailure(f"cannot open the Zenoh session (listen "
                                f"{self.settings.listen}, connect {self.settings.connect}): "
                                f"{str(exc).split(' at ')[0]}", EXIT_ROBOTS) from None
        k = self.node.keys
        self.watch = self.node.watch(k.robots)
        self.progress_box = self.node.inbox(k.progress("*"), ("progress",), size=1024)
        self.elites_box = self.node.inbox(k.elites("*"), ("elites",), size=1024)
        self.final_box = self.node.inbox(k.final("*"), ("final",), size=256)
        self.ack_box = self.node.inbox(k.ack("*"), ("ack",), size=256)
        self.fault_box = self.node.inbox(k.faults, ("fault",), size=64, filtered=False)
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

    def _states(self) -> list[StateMsg]:
        out: list[StateMsg] = []
        for key, payload in self.node.get(self.node.keys.state("*"), timeout=1.0):
            m = self.node.codec.decode(payload, ("state",))
            if m is not None and m.sender in self.robots and key.endswith("/" + m.sender):
                out.append(m)
        return out

    def wait_robots(self, states: bool = True) -> list[StateMsg]:
        """Until every robot is present (fresh start: []), or robots that already plan this
        mission answer (a restart: their states; not asked with ``states=False``)."""
        timeout = self.config.planning.wait_timeout
        deadline = time.perf_counter() + timeout
        next_q = 0.0
        last_arrival = time.perf_counter()
        last_q = 0.0
        n_present = 0
        while True:
            self._poll()
            now = time.perf_counter()
            if len(self.present) != n_present:
                n_present, last_arrival = len(self.present), now
            if now >= next_q:
                last_q = now
                if states:
                    useful = [s for s in self._states()
                              if s.digest and s.phase not in ("waiting", "error")]
                    if useful:
                        return useful
                next_q = time.perf_counter() + 0.5
            if all(r in self.present for r in self.robots) and \
                    now - last_arrival >= STATE_SETTLE_S and last_q - last_arrival >= STATE_SETTLE_S:
                log.info("all %d robots present after %.2f s", len(self.robots),
                         time.perf_counter() - self.t0)
                return []
            if now > deadline:
                missing = [r for r in self.robots if r not in self.present]
                raise BrokerFailure(
                    f"mission {self.mid}: robot{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(missing)} did not show up within {timeout:g} s (present: "
                    f"{', '.join(sorted(self.present)) or 'none'})", EXIT_ROBOTS)
            self._tick()

    def start_planning(self) -> None:
        if not self.set_roster(list(self.robots), "start"):
            raise BrokerFailure(self.blocked or "stage 1 found no way to complete the mission",
                                EXIT_INFEASIBLE)
        assert self.dec is not None
        with self.lock:
            self.phase = "planning"
            self.t_plan = time.perf_counter()
            self.t_improved = self.t_plan
        self.rosters[-1]["t_s"] = 0.0
        self.node.link_filter.start()
        self.publish_mission()
        log.info("stage 1: %d alternatives in %.3f s; mission published (%d bytes); planning "
                 "for %s", len(self.dec.alternatives), self.dec.elapsed_s,
                 len(self._mission_bytes or b""),
                 f"{self.time_limit:g} s" if self.time_limit is not None else "ever")

    # ------------------------------------------------------------------ restart

    def restore(self, states: list[StateMsg]) -> bool:
        """Take over from a broker that died; True when the robots hold a finished plan."""
        good: list[StateMsg] = []
        for s in states:
            if not s.robots or any(r not in self.robots for r in s.robots):
                continue
            data = roster_mission(self.base, in_base_order(self.robots, s.robots))
            if mission_digest(data, self.criteria_override) != s.digest:
                log.warning("robot %s plans another version of mission %s: not restored from",
                            s.sender, self.mid)
                continue
            good.append(s)
        if not good:
            return False
        self._await_tokens(in_base_order(self.robots, max(good, key=lambda s: s.revision).robots),
                           {s.sender for s in states})
        plans = [s for s in good if isinstance(s.plan, dict) and "schedules" in s.plan]
        top = max(good, key=lambda s: s.revision)
        roster = in_base_order(self.robots, top.robots)
        if not self.set_roster(roster, "restored from the robots", revision=top.revision):
            raise BrokerFailure(self.blocked or "cannot restore the mission", EXIT_INFEASIBLE)
        self.restored = {"from": sorted(s.sender for s in good), "revision": top.revision,
                         "roster": roster, "wall": time.time()}
        self.node.link_filter.start()
        if plans:
            best_rev = max(s.plan_revision for s in plans)
            cands = [s for s in plans if s.plan_revision == best_rev]
            texts = [json.dumps(s.plan, sort_keys=True) for s in cands]
            text, _ = Counter(texts).most_common(1)[0]
            plan = cands[texts.index(text)].plan
            assert plan is not None
            self.plan_revision = best_rev
            self.restored["plan_revision"] = best_rev
            roster_p = plan.get("roster")
            if isinstance(roster_p, list) and roster_p and all(r in self.robots for r in roster_p):
                roster = in_base_order(self.robots, roster_p)
                if roster != self.roster:
                    self.set_roster(roster, "the plan's roster", revision=top.revision)
            started = plan.get("started_at")
            self.t_consensus_wall = float(started) if isinstance(started, (int, float)) else time.time()
            with self.lock:
                self.plan = plan
                self._plan_bytes = json.dumps(plan, indent=1).encode()
                self.phase = "done"
                self.t_plan = time.perf_counter()
            log.warning("restarted: the robots %s hold plan revision %d of %s: serving it again",
                        ", ".join(self.restored["from"]), best_rev, self.mid)
            self._control("done", None, "consensus reached (restored)")
            self._lose_absent(self.roster)
            return True
        # a search in progress: its roster, revision, elites and archives
        for s in good:
            if s.revision != self.revision:
                continue
            kept = []
            for e in list(s.archive) + list(s.elites):
                got = evaluate_claim(self.problem, self.ev, e.routes)
                if got is not None:
                    kept.append(got)
                    self._offer(got, s.sender)
            if kept:
                self.last_elites[s.sender] = kept
        searched = max((s.search_s for s in good if s.revision == self.revision), default=0.0)
        now = time.perf_counter()
        with self.lock:
            self.phase = "planning"
            self.t_plan = now - searched
            self.t_search = now - searched
            self.t_improved = now
        if self.time_limit is not None:
            self.deadline = max(self.t_search + self.time_limit, now + self.replan_time)
        self.restored["searched_s"] = round(searched, 3)
        self.restored["best"] = None if self.best is None else [self.best[1], self.best[2]]
        log.warning("restarted: robots %s plan revision %d (roster %s) for %.1f s already; "
                    "best %s; going on", ", ".join(self.restored["from"]), self.revision,
                    ", ".join(self.roster), searched,
                    "none" if self.best is None else f"{self.best[1]:.1f} s / {self.best[2]:.2f} kJ")
        self.publish_mission()
        self._lose_absent(self.roster)
        return False

    def _await_tokens(self, robots: list[str], answered: set[str], grace: float = 1.0) -> None:
        """A restart: the robots that answered are there; the others get ``grace`` seconds
        for their tokens to show."""
        with self.lock:
            self.present |= {r for r in answered if r in self.robots}
        t_end = time.perf_counter() + grace
        while any(r not in self.present for r in robots) and time.perf_counter() < t_end:
            self._poll()
            time.sleep(0.02)

    def _lose_absent(self, robots: list[str]) -> None:
        """Robots of the restored roster that are not there died while no broker watched."""
        for r in robots:
            if r not in self.present:
                log.warning("robot %s of the restored roster is not there: lost", r)
                self.present.add(r)
                self.lost.add(r)
                self.events.append({"robot": r, "event": "lost", "t_s": self._t(),
                                    "wall": time.time(), "phase": self.phase})
                self.roster_dirty = True

    # ------------------------------------------------------------------ planning

    def plan_until_done(self) -> str:
        stall = self.config.planning.stall
        while True:
            self._poll()
            if self.roster_dirty:
                self.reroster()
            now = time.perf_counter()
            assert self.t_plan is not None
            live = self.live()
            if self.t_search is None:
                started = all(r in self.progress and self.progress[r].phase != "waiting"
                              and self.progress[r].revision == self.revision for r in live)
                if started or now - self.t_plan > START_GRACE_S:
                    self.t_search = self.t_improved = now
                    if self.time_limit is not None:
                        self.deadline = now + self.time_limit
                    self._resumed = True
                    log.info("search started on %d robots %.2f s after the mission's "
                             "publication", len(live), now - self.t_plan)
                else:
                    self._tick()
                    continue
            self._check_resumed(now)
            if not live:
                raise BrokerFailure("every robot was lost", EXIT_ROBOTS)
            if self.blocked:
                assert self.blocked_since is not None
                if now - self.blocked_since > self.config.planning.wait_timeout:
                    raise BrokerFailure(self.blocked, EXIT_ROBOTS)
                self._tick()
                continue
            if not self._resumed:
                self._tick()
                continue
            if self.deadline is not None and now >= self.deadline:
                return f"time limit {self.time_limit:g} s" + (
                    "" if len(self.rosters) <= 1 and not self.restored else
                    f" (ended at {now - self.t_search:.1f} s)")
            if stall is not None and self.t_improved is not None and now - self.t_improved >= stall:
                return f"no better plan for {stall:g} s"
            phases = [self.progress[r].phase if r in self.progress
                      and self.progress[r].revision == self.revision else "" for r in live]
            if all(ph in ("done", "error") for ph in phases):
                if all(ph == "error" for ph in phases):
                    errs = {r: self.progress[r].error for r in live}
                    raise BrokerFailure(f"every robot failed: {errs}", EXIT_MISSION)
                return "every agent is done"
            self._tick()

    def _control(self, command: Literal["stop", "done"], robots: list[str] | None,
                 reason: str = "") -> None:
        self.node.publish(self.node.keys.control,
                          ControlMsg(sender=BROKER, mission_id=self.mid, seq=self.node.next_seq(),
                                     revision=self.revision, command=command, robots=robots,
                                     reason=reason), block=True)

    def _consensus_poll(self) -> None:
        self._poll()
        if self.roster_dirty and self.reroster():
            self.set_phase("planning")
            raise RosterChanged()
        if self.blocked:
            self.set_phase("planning")
            raise RosterChanged()

    def collect_finals(self, reason: str) -> None:
        self.set_phase("consensus")
        self.t_stop = time.perf_counter()
        log.info("planning ends: %s", reason)
        self.end_reason = reason
        deadline = self.t_stop + self.config.planning.ack_timeout
        last = 0.0
        while True:
            self._consensus_poll()
            waiting = [r for r in self.live() if r not in self.finals
                       and (self.progress.get(r) is None or self.progress[r].phase != "error")]
            if not waiting:
                return
            now = time.perf_counter()
            if now > deadline:
                log.warning("no archive from %s within %g s: going on without", waiting,
                            self.config.planning.ack_timeout)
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
        for r in self.roster:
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
        if self.best is not None:
            archive.add(*self.best)
        return archive, {"archive_rejected": rejected,
                         "archives_from": [r for r in self.roster if r in self.finals],
                         "elites_from": [r for r in self.roster if r not in self.finals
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
                          revision=self.revision, digest=self.digest,
                          routes=[list(r) for r in pick.routes],
                          makespan=sched.makespan, cost=sched.cost, schedules=schedules)
        return sched, msg

    def collect_acks(self, proposal: ProposalMsg) -> dict[str, Any]:
        t0 = time.perf_counter()
        deadline = t0 + self.config.planning.ack_timeout
        last = 0.0
        with self.lock:
            self.acks.clear()
            self.ack_count.clear()
        while True:
            self._consensus_poll()
            live = self.live()
            # an ok counts at once; a rejection when it comes twice (a garbled proposal or
            # ack is answered again)
            settled = {r for r, a in self.acks.items() if a.proposal_seq == proposal.seq
                       and (a.ok or self.ack_count[r] >= 2)}
            waiting = [r for r in live if r not in settled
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
            if r not in self.roster:
                acks[r] = "lost" if r in self.lost else "not in the roster"
            elif a is not None and a.proposal_seq == proposal.seq:
                acks[r] = "ok" if a.ok else f"rejected: {a.reason}"
            elif r in self.lost:
                acks[r] = "lost"
            else:
                acks[r] = "missing"
        missing = [r for r in self.roster if acks[r] != "ok"]
        if missing:
            log.warning("consensus without %s: %s", missing, {r: acks[r] for r in missing})
        else:
            log.info("every robot of the roster acknowledged its schedule (%.3f s)",
                     time.perf_counter() - t0)
        return {"acks": acks, "agreed": [r for r, v in acks.items() if v == "ok"],
                "not_agreed": missing, "consensus_s": round(time.perf_counter() - t0, 4)}

    # ------------------------------------------------------------------ stats

    def fault_stats(self) -> dict[str, Any]:
        """What the faults were and what they did: signals, detection, rosters, link counts."""
        out: dict[str, Any] = {"spec": self.faults.spec or None, "plan": self.faults.describe()}
        process: list[dict[str, Any]] = []
        for f in self.fault_events:
            item = {"robot": f["robot"], "action": f["action"], "at_s": round(f["at_s"], 3)}
            want = {"kill": "lost", "stop": "lost", "cont": "back"}.get(f["action"])
            hit = next((e for e in self.events if e["robot"] == f["robot"]
                        and e["event"] == want and e["wall"] >= f["wall"] - 0.05), None)
            if hit is not None:
                item["detected_after_s"] = round(hit["wall"] - f["wall"], 4)
                item["detected_at_s"] = hit["t_s"]
            process.append(item)
        out["process"] = process
        out["liveliness"] = [{k: v for k, v in e.items() if k != "wall"} for e in self.events]
        out["rosters"] = [{k: v for k, v in r.items() if k != "wall"} for r in self.rosters]
        det: dict[str, list[float]] = {}
        for p in process:
            if "detected_after_s" in p:
                det.setdefault(p["action"], []).append(p["detected_after_s"])
        out["detection_s"] = det
        out["replan_s"] = [r["detect_to_roster_s"] for r in self.rosters
                           if "detect_to_roster_s" in r]
        out["resume_s"] = [r["resumed_s"] for r in self.rosters if "resumed_s" in r]
        link: dict[str, Any] = {BROKER: self.node.link_filter.stats()}
        for r in self.robots:
            fin = self.finals.get(r)
            if fin is not None and "link_filter" in fin.stats:
                link[r] = fin.stats["link_filter"]
        out["link"] = link
        out["stale_messages"] = {BROKER: self.stale, **{
            r: self.finals[r].stats.get("stale", 0) for r in self.finals}}
        if self.restored:
            out["restored"] = {k: v for k, v in self.restored.items() if k != "wall"}
        return out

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
                per[r] = {"phase": p.phase, "revision": p.revision, "iterations": p.iterations,
                          "cycles": p.cycles, "evaluations": p.evaluations,
                          "msgs_out": p.msgs_out, "bytes_out": p.bytes_out,
                          "msgs_in": p.msgs_in, "bytes_in": p.bytes_in,
                          "search_s": p.search_s, "transport_s": p.transport_s,
                          "receive_s": p.receive_s, "final": False}
            else:
                per[r] = {"final": False}
            if r in self.lost:
                per[r]["lost"] = True
            if r not in self.roster:
                per[r]["in_roster"] = False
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
            "agents": len(self.roster),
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
            "roster": list(self.roster),
            "roster_revision": self.revision,
            "ignored_robots": sorted(self.ignored_robots),
            "consensus": consensus,
            "merge": extra,
            "faults": self.fault_stats(),
            "per_robot": per,
        }

    # ------------------------------------------------------------------ the plan

    def _with_every_robot(self, plan: dict[str, Any]) -> dict[str, Any]:
        """Every robot of the mission in ``schedules``, in the mission's order (robots out
        of the roster get nothing)."""
        sched = plan.get("schedules", {})
        plan["schedules"] = {r: sched.get(r, []) for r in self.robots}
        for r, s in sched.items():
            plan["schedules"].setdefault(r, s)
        return plan

    def finish(self, sched: Any, archive: Archive, stats: dict[str, Any]) -> None:
        actions = sorted(a for r in sched.routes for a in r)
        alt = _matching_alternative(self.dec, actions) if self.dec else None
        result = Result(self.problem, "cbm-distributed", "feasible", sched, alt,
                        archive.front(), stats, self.seed, self.history)
        plan = self._with_every_robot(result.plan(self.mid))
        plan["history"] = [{"t_s": round(t, 3), "makespan_s": m, "cost_kj": c}
                           for t, m, c in self.history]
        plan["revision"] = 0
        plan["roster"] = list(self.roster)
        self.t_consensus_wall = time.time()
        plan["started_at"] = round(self.t_consensus_wall, 3)
        with self.lock:
            self.plan = plan
            self._plan_bytes = json.dumps(plan, indent=1).encode()
            self.phase = "done"
        log.info("phase: done (serving the plan on %s)", self.node.keys.result)
        self._send_plan()
        self._control("done", None, "consensus reached")
        self._write(plan)
        log.info("%s: makespan %.1f s, cost %.2f kJ, %d agents, %d evaluations, %d messages",
                 self.mid, plan["makespan_s"], plan["cost_kj"], stats["agents"],
                 stats["evaluations"], stats["messages_total"])

    def _send_plan(self) -> None:
        assert self.plan is not None
        self.node.publish(self.node.keys.plan,
                          PlanMsg(sender=BROKER, mission_id=self.mid, seq=self.node.next_seq(),
                                  revision=self.revision, plan_revision=self.plan_revision,
                                  plan=self.plan), block=True)

    def _write(self, plan: dict[str, Any], pictures: bool = True) -> None:
        if self.config.out:
            path = Path(self.config.out)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(plan, indent=1) + "\n", encoding="utf-8")
            log.info("wrote %s", path)
            if pictures and self.config.planning.pictures:
                write_pictures(self.base, plan, path.parent)
        else:
            sys.stdout.write(json.dumps(plan, indent=1) + "\n")
            sys.stdout.flush()

    # ------------------------------------------------------------------ after consensus

    def replan_after(self, dead: list[str]) -> None:
        """A robot of the plan in force is lost: plan what is left with the survivors
        (``mission.replan``) and serve the merged plan as the next revision."""
        from agents.search.greedy import solve_greedy
        from agents.search.solve import solve
        from agents.search.stop import MaxRuntime
        from mission.problem import compile_mission
        from mission.replan import merge, remaining_mission

        assert self.plan is not None
        t0 = time.perf_counter()
        detect = max((e["wall"] for e in self.events if e["robot"] in dead
                      and e["event"] == "lost"), default=time.time())
        problem = self.problem  # the roster's mission: every robot the plan may name
        alive = [r for r in problem.robot_ids if r not in self.lost]
        at_s = self.replan_at if self.replan_at is not None else \
            max(time.time() - (self.t_consensus_wall or time.time()), 0.0)
        info: dict[str, Any] = {"revision": self.plan_revision + 1, "dead": sorted(dead),
                                "alive": alive, "at_s": round(at_s, 3)}
        with self.lock:
            self.phase = "replanning"
        log.warning("robot %s lost after consensus: replanning what is left at %.1f s for %s",
                    ", ".join(dead), at_s, ", ".join(alive) or "nobody")
        try:
            if not alive:
                raise MissionError([])
            plan_in = dict(self.plan)
            plan_in["schedules"] = {r: s for r, s in self.plan["schedules"].items()
                                    if r in problem.robot_index}
            mission, split = remaining_mission(problem, plan_in, at_s, alive)
            new_plan = None
            solver = "none"
            if mission["tree"] is not None:
                rest = compile_mission(mission, f"{problem.source} (left at {at_s:g} s)",
                                       self.criteria_override)
                result = None
                if self.replan_time > 0:
                    solver = "cbm"
                    result = solve(rest, MaxRuntime(self.replan_time), seed=self.seed,
                                   agents=max(1, min(3, len(alive))), mu=self.config.planning.mu,
                                   k=self.config.planning.k)
                if result is None or not result.feasible:
                    solver = "greedy"
                    result = solve_greedy(rest)
                if not result.feasible:
                    raise MissionError([])
                result.seed = self.seed
                new_plan = result.plan(self.mid)
            merged = merge(problem, split, new_plan, self.plan_revision + 1)
        except MissionError as err:
            why = str(err).splitlines()[1].strip() if len(str(err).splitlines()) > 1 else \
                "nothing feasible"
            info["error"] = f"the survivors cannot complete what is left: {why}"
            log.error("replan failed: %s; still serving revision %d", info["error"],
                      self.plan_revision)
            self.replans.append(info)
            with self.lock:
                self.phase = "done"
            return
        stats = dict(self.plan.get("stats", {}))
        info.update({"solver": solver, "replan_s": round(time.perf_counter() - t0, 3),
                     "detect_to_plan_s": round(time.time() - detect, 3),
                     "kept": len(split.kept_actions), "lost_actions": list(split.lost),
                     "abandoned": list(split.abandoned),
                     "makespan_s": merged["makespan_s"], "cost_kj": merged["cost_kj"]})
        stats["replans"] = [*stats.get("replans", []), info]
        stats["faults"] = self._post_faults(stats.get("faults"))
        merged.update({"mission_id": self.mid, "seed": self.seed,
                       "setup": self.plan.get("setup"), "solver": "cbm-distributed+replan",
                       "criteria": self.plan.get("criteria"), "stats": stats,
                       "roster": alive, "started_at": self.plan.get("started_at")})
        merged = self._with_every_robot(tidy_merged(problem, merged))
        info["makespan_s"], info["cost_kj"] = merged["makespan_s"], merged["cost_kj"]
        with self.lock:
            self.plan_revision += 1
            self.plan = merged
            self._plan_bytes = json.dumps(merged, indent=1).encode()
            self.replans.append(info)
            self.phase = "done"
        self._send_plan()
        self._write(merged, pictures=False)
        log.warning("revision %d: makespan %.1f s, cost %.2f kJ (%s, %.2f s); %d actions kept, "
                    "%d lost, %d abandoned", self.plan_revision, merged["makespan_s"],
                    merged["cost_kj"], solver, info["replan_s"], info["kept"],
                    len(split.lost), len(split.abandoned))

    def _post_faults(self, before: Any) -> dict[str, Any]:
        out = dict(before) if isinstance(before, dict) else {}
        now = self.fault_stats()
        out["liveliness"] = now["liveliness"]
        out["process"] = now["process"] or out.get("process", [])
        out["detection_s"] = now["detection_s"] or out.get("detection_s", {})
        return out

    def linger(self, limit: float = 3.0) -> None:
        """Before leaving: "done" again to robots still there ("done" may have been lost),
        so that none is left waiting for a broker that is gone."""
        t_end = time.perf_counter() + limit
        last = time.perf_counter()
        while time.perf_counter() < t_end:
            self._poll()
            still = [r for r in self.roster if r in self.present and r not in self.lost]
            if not still:
                return
            if time.perf_counter() - last >= REPEAT_S:
                self._control("done", still, "consensus reached")
                last = time.perf_counter()
            time.sleep(0.02)

    def serve_forever(self) -> None:
        log.info("serving %s until interrupted", self.node.keys.result)
        self.arrivals.clear()
        handled: set[str] = set(self.lost)
        while True:
            self._poll()
            if self.arrivals:
                # a robot (re)started after the end: planning is over, it may leave
                late, self.arrivals = self.arrivals, []
                late = [r for r in late if r not in (self.plan or {}).get("roster", [])]
                if late:
                    log.info("robot %s arrived after the end: told it is over", ", ".join(late))
                    self._control("done", late, "consensus reached")
            if self.plan is not None and self.phase == "done":
                in_plan = set(self.plan.get("roster") or self.roster)
                dead = sorted(r for r in self.lost if r in in_plan and r not in handled)
                if dead:
                    handled.update(dead)
                    self.replan_after(dead)
            if self.parent.gone():
                return
            time.sleep(0.05)

    # ------------------------------------------------------------------ main

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.open()
            states = self.wait_robots()
            done = self.restore(states) if states else False
            if not done:
                if self.restored is None:
                    if states:  # nothing to restore from: a fresh start with everyone
                        self.wait_robots(states=False)
                    self.start_planning()
                while True:
                    try:
                        reason = self.plan_until_done()
                        self.collect_finals(reason)
                        archive, extra = self.merge()
                        sched, proposal = self.propose(archive)
                        with self.lock:
                            self.proposal = proposal
                        consensus = self.collect_acks(proposal)
                    except RosterChanged:
                        log.warning("the roster changed during consensus: planning again")
                        continue
                    break
                consensus["at"] = round(time.time(), 3)
                stats = self.build_stats(extra, consensus)
                self.finish(sched, archive, stats)
            elif not self.config.planning.serve:
                assert self.plan is not None
                self._write(self.plan, pictures=False)
            if self.config.planning.serve:
                self.serve_forever()
            else:
                self.linger()
            return EXIT_OK
        except BrokerFailure as exc:
            with self.lock:
                self.phase = "failed"
                self.error = str(exc)
            print(f"mrplan broker: {exc}", file=sys.stderr)
            if self.config.planning.serve and self.node is not None and exc.code != EXIT_MISSION:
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
        return self.config.source.criteria


def tidy_merged(problem: Problem, plan: dict[str, Any]) -> dict[str, Any]:
    """A merged plan made true to itself (``mission.replan.retotal``; reports of the
    remaining mission dropped)."""
    from mission.replan import retotal

    for key in ("resources", "branches", "stage1"):
        plan.pop(key, None)
    return retotal(problem, plan)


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


def cmd_broker(config: BrokerConfig) -> int:
    problem = config.source.load()  # MissionError -> message, exit 2 (cli.main)
    parse_faults(config.planning.faults, problem.robot_ids)
    return Broker(config, problem).run()


__all__ = ["Broker", "BrokerFailure", "OK", "cmd_broker", "write_pictures"]
