"""The objective: the makespan alone, the cost alone, or both combined with the Evaluator's
scalarisation, scaled to integers; with the rounding slack that keeps the bound valid."""

from __future__ import annotations

from .backend import OBJ_SCALE, cp
from .variables import Build


def set_objective(b: Build, mode: str, wm: float, wc: float) -> tuple[float, int, float]:
    """Minimise in ``b.m``; returns (obj_scale, obj_offset, bound slack in model units):
    scalarised objective = (integer objective + obj_offset) / obj_scale."""
    assert cp is not None
    m, u = b.m, b.u
    n_possible = len(b.possible)
    # worst rounding of a makespan, in units: every duration and travel on a path rounded up
    mk_slack = n_possible * b.units.max_dur_err + (n_possible + 1) * b.units.max_trav_err
    if mode == "makespan":
        m.minimize(b.makespan)
        return 1.0 / u, 0, mk_slack
    cmax = b.cost_const + sum(c for _, c in b.cost_terms)
    span = wm * b.horizon * u + wc * max(cmax, 1e-9)
    if wm > 0:  # an exact integer weight on the makespan; the scale follows from it
        a_mk = max(1, int(round(wm * u * OBJ_SCALE / span)))
        q = a_mk / (wm * u)
    else:
        a_mk, q = 0, OBJ_SCALE / span
    lits = [lit for lit, _ in b.cost_terms]
    coefs = [int(round(wc * c * q)) for _, c in b.cost_terms]
    obj_offset = int(round(wc * b.cost_const * q))
    expr = cp.LinearExpr.weighted_sum(lits, coefs) if lits else 0
    m.minimize(expr + a_mk * b.makespan if a_mk else expr)
    # the makespan's rounding, plus 1/2 unit per rounded cost coefficient a plan can use
    # (its presences, one arc into and one out of every action and per robot, the offset)
    slack = a_mk * mk_slack + 0.5 * (3 * n_possible + 2 * b.p.n_robots + 1)
    return q, obj_offset, slack
