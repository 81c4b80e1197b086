"""The constraint families besides sequencing: precedence, location capacities and the
symmetry breaking of identical robots."""

from __future__ import annotations

import numpy as np

from mission.problem import Problem

from .backend import Lit, enforce
from .variables import Build


def add_precedence(b: Build) -> None:
    """S[b] >= finish(a), enforced by done(a) and done(b): pairs whose two ends are not both
    chosen are ignored, as in the schedule builder."""
    for bb in b.possible:
        for a in b.p.preds(bb):
            a = int(a)
            if b.caps[a]:
                enforce(b.m.add(b.start[bb] >= b.finish[a]), b.done[a], b.done[bb])


def add_capacities(b: Build) -> None:
    """Per location with a capacity: a Cumulative of claim-start..release-finish holds when
    every claim pairs with one release chosen with it (:func:`pair_claims`), else a
    Reservoir of all its claims and releases in [-all releases, capacity]."""
    p = b.p
    for j, name in enumerate(p.res_names):
        claims = [(a, int(p.claim_amt[e])) for a in b.possible
                  for e in range(p.claim_ptr[a], p.claim_ptr[a + 1]) if p.claim_res[e] == j]
        releases = [(bb, int(p.release_amt[e])) for bb in b.possible
                    for e in range(p.release_ptr[bb], p.release_ptr[bb + 1])
                    if p.release_res[e] == j]
        if not claims:
            continue
        pairs = pair_claims(p, claims, releases, b.done)
        if pairs is not None:
            b.capacity_kind[name] = "cumulative"
            _cumulative(b, name, int(p.res_cap[j]), pairs)
        else:
            b.capacity_kind[name] = "reservoir"
            times = [b.start[a] for a, _ in claims] + [b.affine_finish(r) for r, _ in releases]
            changes = [amt for _, amt in claims] + [-amt for _, amt in releases]
            actives = [b.done[a] for a, _ in claims] + [b.done[r] for r, _ in releases]
            low = -sum(amt for _, amt in releases)
            b.m.add_reservoir_constraint_with_active(times, changes, actives, low,
                                                     int(p.res_cap[j]))


def _cumulative(b: Build, name: str, cap: int, pairs: list[tuple[int, int, int]]) -> None:
    m = b.m
    ivs, dem = [], []
    for a, rel, amt in pairs:
        lit = b.done[a]
        if a == rel:
            lo_size = min(int(b.units.dur[a, r]) for r in b.caps[a])
            # a zero-length hold still counts at its instant: one unit, conservatively
            size = m.new_int_var(max(lo_size, 1), b.horizon, f"hold[{a}]")
            if lo_size == 0:
                m.add(size >= b.finish[a] - b.start[a])
            else:
                m.add(size == b.finish[a] - b.start[a])
            end = b.start[a] + size
            b.aux_hints.append((size, "self", a, a))
        else:
            size = m.new_int_var(0, b.horizon, f"hold[{a},{rel}]")
            end = b.affine_finish(rel)
            b.aux_hints.append((size, "pair", a, rel))
        ivs.append(m.new_optional_interval_var(b.start[a], size, end, lit, f"H[{name},{a}]"))
        dem.append(amt)
    m.add_cumulative(ivs, dem, cap)


def pair_claims(
    p: Problem, claims: list[tuple[int, int]], releases: list[tuple[int, int]], done: list[Lit]
) -> list[tuple[int, int, int]] | None:
    """Claim/release pairs (a, b, amount) covering every event of a location, or None.

    b pairs with a when it releases what a claims, is chosen exactly when a is (the same
    literal) and follows a through precedence among actions chosen with it: then the
    location holds ``amount`` from a's start to b's finish, whatever else is chosen.
    """
    rel_by_action: dict[int, list[int]] = {}
    for b, amt in releases:
        rel_by_action.setdefault(b, []).append(amt)
    cand = {a: _release_candidates(p, a, amt, rel_by_action, done) for a, amt in claims}
    if len(claims) != len(releases) or len({a for a, _ in claims}) != len(claims):
        return None
    if any(len(v) != 1 for v in rel_by_action.values()):
        return None
    # any perfect matching will do: each pair holds the place from the claim to the release,
    # and the sum over pairs is the occupancy whichever release is matched with which claim
    match: dict[int, int] = {}  # release -> claim

    def augment(a: int, seen: set[int]) -> bool:
        for b in cand[a]:
            if b in seen:
                continue
            seen.add(b)
            if b not in match or augment(match[b], seen):
                match[b] = a
                return True
        return False

    for a, _ in claims:
        if not augment(a, set()):
            return None
    amount = dict(claims)
    return [(a, b, amount[a]) for b, a in sorted(match.items(), key=lambda e: e[1])]


def _release_candidates(p: Problem, a: int, amt: int, rel_by_action: dict[int, list[int]],
                        done: list[Lit]) -> list[int]:
    """a itself and its successors reachable through actions chosen with it that release
    ``amt``."""
    found = []
    if amt in rel_by_action.get(a, []):
        found.append(a)
    seen = {a}
    stack = [a]
    while stack:
        v = stack.pop()
        for w in p.succs(v):
            w = int(w)
            if w in seen or done[w] is not done[a]:
                continue
            seen.add(w)
            stack.append(w)
            if amt in rel_by_action.get(w, []):
                found.append(w)
    return found


def add_symmetry_breaking(b: Build) -> tuple[list[list[int]], list[list[int]]]:
    """Identical robots (same capabilities, estimates, start, end, speed, power, payload):
    the j-th mandatory action they can do may only go to the first j + 1 of them. Returns
    the groups and their mandatory actions (the hint is renamed to match)."""
    p = b.p
    sig: dict[bytes, list[int]] = {}
    for r in range(p.n_robots):
        key = b"".join([
            np.nan_to_num(p.duration[:, r], nan=-1.0).tobytes(),
            np.nan_to_num(p.cost[:, r], nan=-1.0).tobytes(),
            np.array([p.start[r], p.end[r], p.speed[r], p.power[r],
                      p.payload[r] if p.payload.size else np.inf], np.float64).tobytes(),
        ])
        sig.setdefault(key, []).append(r)
    sym_groups: list[list[int]] = []
    sym_actions: list[list[int]] = []
    for group in sig.values():
        if len(group) < 2:
            continue
        mandatory = [a for a in b.robot_actions[group[0]] if b.done[a] is True][: len(group) - 1]
        if not mandatory:
            continue
        for jj, a in enumerate(mandatory):
            for i in range(jj + 1, len(group)):
                b.m.add(b.x[(a, group[i])] == 0)
        sym_groups.append(group)
        sym_actions.append(mandatory)
    return sym_groups, sym_actions
