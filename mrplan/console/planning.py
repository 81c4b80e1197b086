"""The planning side of the console's model: each agent's best over time (its progress,
sampled), its process's CPU share, every plan heard as a point (the agents' bests and the
elites they gossip: claims, shown as claimed), the consensus round. A mixin of
:class:`mrplan.console.model.ConsoleModel`, whose lock and updates it uses."""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

#: bounds of what is kept (a flood must not eat the console's memory)
MAX_POINTS = 3_000
MAX_FRONT_POINTS = 5_000
#: a robot's best is sampled at most this often (wall seconds) unless it changed
SAMPLE_S = 1.0
#: a robot's CPU share is its CPU seconds' rise over about this many wall seconds
CPU_WINDOW_S = 5.0


class PlanningView:
    """Planning, live (see the module's docstring)."""

    lock: threading.RLock
    started: float

    def _update(self, kind: str, data: Any) -> None:
        raise NotImplementedError

    def _init_planning(self) -> None:
        self.progress: dict[str, list[dict[str, Any]]] = {}
        self.latest: dict[str, dict[str, Any]] = {}
        #: per robot, (wall, process CPU seconds) of its recent progress messages
        self.cpu_marks: dict[str, deque[tuple[float, float]]] = {}
        self.front_points: list[dict[str, Any]] = []
        self.consensus: dict[str, Any] = {"stop_at": None, "proposal": None, "acks": {},
                                          "round": 0}

    def on_progress(self, robot: str, p: dict[str, Any]) -> None:
        """A robot's progress: its phase and best, sampled into its history."""
        with self.lock:
            prev = self.latest.get(robot)
            p = {**p, "wall": time.time()}
            self.latest[robot] = p
            self._cpu_mark(robot, p["wall"], p.get("cpu_s"))
            hist = self.progress.setdefault(robot, [])
            best = (p.get("best_makespan"), p.get("best_cost"))
            changed = prev is None or best != (prev.get("best_makespan"), prev.get("best_cost"))
            if (changed or not hist or p["wall"] - hist[-1]["wall"] >= SAMPLE_S) and \
                    len(hist) < MAX_POINTS:
                hist.append({"wall": p["wall"], "t_s": round(p["wall"] - self.started, 3),
                             "makespan": best[0], "cost": best[1],
                             "iterations": p.get("iterations", 0)})
                if changed and best[0] is not None and best[1] is not None:
                    self._point(best[0], best[1], robot, "progress")
            if prev is None or prev.get("phase") != p.get("phase"):
                self._update("robot", {"robot": robot, "phase": p.get("phase")})

    def _cpu_mark(self, robot: str, wall: float, cpu: Any) -> None:
        marks = self.cpu_marks.setdefault(robot, deque(maxlen=64))
        if not isinstance(cpu, (int, float)) or cpu <= 0:
            return  # a robot that does not say its CPU (an older one)
        if marks and cpu < marks[-1][1]:
            marks.clear()  # a new process under the same id: its CPU starts again
        marks.append((wall, float(cpu)))
        while len(marks) > 2 and wall - marks[1][0] >= CPU_WINDOW_S:
            marks.popleft()

    def cpu_share(self, robot: str) -> float | None:
        """The share of one core a robot's process used over the last few seconds (its
        progress messages' CPU seconds over the console's wall clock), None before two."""
        with self.lock:
            marks = self.cpu_marks.get(robot)
            if not marks or len(marks) < 2 or marks[-1][0] - marks[0][0] < 0.5:
                return None
            (w0, c0), (w1, c1) = marks[0], marks[-1]
            return round((c1 - c0) / (w1 - w0), 3)

    def _point(self, makespan: float, cost: float, who: str, source: str) -> None:
        if len(self.front_points) < MAX_FRONT_POINTS:
            pt = {"t_s": round(time.time() - self.started, 3), "makespan": makespan,
                  "cost": cost, "who": who, "source": source}
            self.front_points.append(pt)
            self._update("point", pt)

    def on_elites(self, robot: str, elites: list[tuple[float, float]]) -> None:
        """A robot's elites: their objectives as it claims them (shown as claims)."""
        with self.lock:
            for mk, c in elites[:50]:
                self._point(mk, c, robot, "elite")

    def on_control(self, command: str, reason: str) -> None:
        with self.lock:
            if command == "stop":
                if self.consensus["stop_at"] is None:
                    self.consensus["stop_at"] = time.time()
                    self.consensus["round"] += 1
                    self.consensus["reason"] = reason
                    self._update("consensus", self.consensus_view())
            elif command == "done" and self.consensus.get("done_at") is None:
                self.consensus["done_at"] = time.time()
                self._update("consensus", self.consensus_view())

    def on_proposal(self, seq: int, makespan: float, cost: float) -> None:
        with self.lock:
            prop = self.consensus.get("proposal")
            if prop is not None and prop["seq"] == seq:
                return
            self.consensus["proposal"] = {"seq": seq, "makespan": makespan, "cost": cost,
                                          "wall": time.time()}
            self.consensus["acks"] = {}
            self._point(makespan, cost, "broker", "proposal")
            self._update("consensus", self.consensus_view())

    def on_ack(self, robot: str, proposal_seq: int, ok: bool, reason: str) -> None:
        with self.lock:
            self.consensus["acks"][robot] = {"ok": ok, "reason": reason, "seq": proposal_seq}
            self._update("consensus", self.consensus_view())

    def consensus_view(self) -> dict[str, Any]:
        with self.lock:
            return {k: v for k, v in self.consensus.items()}
