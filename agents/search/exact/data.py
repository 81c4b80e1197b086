"""The problem's numbers as the model needs them: durations and travels in integer time
units (rounded up, with the worst rounding error), feasible tree nodes, a topological rank."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mission.problem import Problem
from mission.schedule import Evaluator

from .backend import BIG, ceil_units


@dataclass
class Units:
    """Durations and travels in model units (``BIG``: a travel that cannot be made) and in
    seconds; per robot, travel (A, A) to[a] -> at[b], (A,) start -> at[a], (A + 1,) to[a] ->
    end and (last) start -> end."""

    #: (A, R) durations in units, -1 where incapable
    dur: np.ndarray
    max_dur_err: float
    trav: list[np.ndarray]
    start_trav: list[np.ndarray]
    end_trav: list[np.ndarray]
    trav_s: list[np.ndarray]
    start_trav_s: list[np.ndarray]
    end_trav_s: list[np.ndarray]
    max_trav_err: float


def objective_weights(p: Problem) -> tuple[str, float, float]:
    """(mode, makespan weight, cost weight): one objective alone when the other's weight is
    0, else the Evaluator's scalarisation."""
    _, w_m_raw, w_c_raw = p.criteria
    if w_c_raw <= 0 < w_m_raw:
        return "makespan", 1.0, 0.0
    if w_m_raw <= 0 < w_c_raw:
        return "cost", 0.0, 1.0
    wm, wc = Evaluator(p).weights
    return "weighted", wm, wc


def unit_data(p: Problem, u: float) -> Units:
    """Durations and travels of ``p`` in units of ``u`` seconds, rounded up."""
    n_a = p.n_actions
    dur_f = np.where(p.capable, p.duration, 0.0) / u
    dur = np.where(p.capable, ceil_units(dur_f), -1)
    max_dur_err = float(np.max(np.where(p.capable, dur - dur_f, 0.0), initial=0.0))
    dist = _distances(p)
    at, to = p.at.astype(np.int64), p.to.astype(np.int64)
    out = Units(dur, max_dur_err, [], [], [], [], [], [], 0.0)
    for r in range(p.n_robots):
        t = _robot_travel(dist, float(p.speed[r]))
        tt = t[np.ix_(to, at)]
        st = t[p.start[r], at]
        et = (np.append(t[to, p.end[r]], t[p.start[r], p.end[r]]) if p.end[r] >= 0
              else np.zeros(n_a + 1))
        conv = []
        for arr in (tt, st, et):
            fin = np.isfinite(arr)
            iu = np.where(fin, ceil_units(np.where(fin, arr / u, 0.0)), BIG)
            err = np.where(fin, iu - np.where(fin, arr / u, 0.0), 0.0)
            out.max_trav_err = max(out.max_trav_err, float(err.max(initial=0.0)))
            conv.append(iu)
        out.trav.append(conv[0])
        out.start_trav.append(conv[1])
        out.end_trav.append(conv[2])
        out.trav_s.append(tt)
        out.start_trav_s.append(st)
        out.end_trav_s.append(et)
    return out


def _distances(problem: Problem) -> np.ndarray:
    if problem.dist.size:
        return np.asarray(problem.dist, np.float64)
    xy = problem.loc_xy
    diff = xy[:, None, :] - xy[None, :, :]
    return np.sqrt((diff**2).sum(axis=2))


def _robot_travel(d: np.ndarray, speed: float) -> np.ndarray:
    """Seconds between all locations for one robot (0 at zero distance, inf if it can't move)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d / speed if speed > 0 else np.full_like(d, np.inf)
    return np.where(d <= 1e-9, 0.0, t)


def node_feasible(problem: Problem) -> list[bool]:
    """Per tree node, whether the robots present can complete it."""
    out = [False] * len(problem.nodes)
    for node in reversed(problem.nodes):  # children come after their parent
        if node.is_leaf:
            out[node.index] = bool(problem.capable[node.action].any())
        elif node.qaf is not None:
            possible = sum(out[c] for c in node.children)
            out[node.index] = node.qaf.feasible(len(node.children), possible)
    return out


def topo_rank(problem: Problem) -> np.ndarray:
    n = problem.n_actions
    indeg = np.diff(problem.pred_ptr).astype(np.int64)
    ready = [a for a in range(n) if indeg[a] == 0]
    rank = np.zeros(n, np.int64)
    k = 0
    while ready:
        a = ready.pop()
        rank[a] = k
        k += 1
        for b in problem.succs(a):
            indeg[b] -= 1
            if indeg[b] == 0:
                ready.append(int(b))
    return rank


def load_scale(loads: np.ndarray) -> int:
    """The power of ten that makes every load an integer (at most 10**6)."""
    for k in range(7):
        s = 10**k
        if np.all(np.abs(loads * s - np.round(loads * s)) <= 1e-9 * max(1.0, s)):
            return s
    return 10**6
