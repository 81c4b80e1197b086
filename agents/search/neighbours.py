"""Neighbour lists: for each action its k nearest actions in space that share a robot with it.

Granular neighbourhoods (Toth and Vigo 2003) try only moves that put an action next to one
of its near neighbours: a move that joins far-apart actions rarely pays, and the lists make
a move's cost independent of the mission's size. The lists are computed once per problem
with a uniform grid over the actions' places (each action's search widens ring by ring
until no closer candidate can be left), so time and memory stay near-linear: about
actions x k, never actions squared. Two actions are candidates of each other when some
robot can do both. Ties in space (many actions at one place) go to the nearer index, which
in a compiled mission is the nearer task of the tree.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mission.problem import Problem

#: neighbours kept per action
K_DEFAULT = 10


@njit(cache=True)
def _knn(xy, sig, compat, cell_of, cell_ptr, cell_act, g, size, k):  # type: ignore[no-untyped-def]
    """(A, k) nearest compatible actions by ring search over a g x g grid of cell ``size``."""
    n = xy.shape[0]
    out = np.full((n, k), -1, np.int32)
    best_d = np.empty(k)
    eps = 1e-9 * size / max(n, 1)
    for a in range(n):
        m = 0
        cx = cell_of[a] // g
        cy = cell_of[a] % g
        ring = 0
        while ring <= g:
            # every cell at Chebyshev distance ``ring`` from a's cell
            for ix in range(cx - ring, cx + ring + 1):
                if ix < 0 or ix >= g:
                    continue
                for iy in range(cy - ring, cy + ring + 1):
                    if iy < 0 or iy >= g:
                        continue
                    if abs(ix - cx) != ring and abs(iy - cy) != ring:
                        continue
                    c = ix * g + iy
                    for e in range(cell_ptr[c], cell_ptr[c + 1]):
                        b = cell_act[e]
                        if b == a or not compat[sig[a], sig[b]]:
                            continue
                        dx = xy[a, 0] - xy[b, 0]
                        dy = xy[a, 1] - xy[b, 1]
                        d = math.sqrt(dx * dx + dy * dy) + eps * abs(a - b)
                        if m < k:
                            j = m
                            m += 1
                        elif d < best_d[k - 1]:
                            j = k - 1
                        else:
                            continue
                        while j > 0 and best_d[j - 1] > d:
                            best_d[j] = best_d[j - 1]
                            out[a, j] = out[a, j - 1]
                            j -= 1
                        best_d[j] = d
                        out[a, j] = b
            # nothing outside this ring is closer than ring * size
            if m == k and best_d[k - 1] <= ring * size:
                break
            ring += 1
    return out


def neighbour_lists(problem: Problem, k: int = K_DEFAULT) -> np.ndarray:
    """(A, k) int32: each action's k nearest actions (by the place it starts at) that some
    robot able to do it can also do; -1 where there are fewer. Actions nobody can do have
    none."""
    p = problem
    n = p.n_actions
    if n == 0 or k <= 0:
        return np.full((n, max(k, 0)), -1, np.int32)
    xy = np.ascontiguousarray(p.loc_xy[p.at], dtype=float)
    sigs, sig = np.unique(p.capable, axis=0, return_inverse=True)
    sig = sig.reshape(-1).astype(np.int32)
    compat = (sigs.astype(np.int32) @ sigs.T.astype(np.int32)) > 0
    # about k actions per cell on average, at most 1024 x 1024 cells
    lo = xy.min(axis=0)
    span = float(max((xy.max(axis=0) - lo).max(), 1e-9))
    g = int(min(1024, max(1, math.isqrt(max(n // max(k, 1), 1)))))
    size = span / g * (1 + 1e-9)
    ij = np.minimum(((xy - lo) / size).astype(np.int64), g - 1)
    cell_of = (ij[:, 0] * g + ij[:, 1]).astype(np.int64)
    order = np.argsort(cell_of, kind="stable").astype(np.int32)
    cell_ptr = np.zeros(g * g + 1, np.int64)
    np.cumsum(np.bincount(cell_of, minlength=g * g), out=cell_ptr[1:])
    return _knn(xy, sig, compat, cell_of, cell_ptr, order, g, size, k)
