"""The registry of the CBM's operators: ``OPERATORS``, in the order of the weight matrix.

Kept apart from the operators themselves so that operators written in their own modules
(:mod:`.ruin`, ...) register here without an import cycle. The CBM agent's weight matrix
(state x operator) is sized from ``OPERATORS``; the weights travel by state and operator
name (``CBMAgent.named_weights``), and a peer's are imitated only if they name exactly the
operators allowed here, so a process with another registry is simply not imitated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .granular import (
    GRANULAR,
    granular_applicable,
    granular_relocate,
    granular_swap,
    granular_two_opt_star,
    swap_star,
)
from .operators import (
    Context,
    bcrc,
    critical_rerouting,
    critical_swap,
    inter_depot_swap,
    intra_depot_swap,
    one_move,
    segment_reversal,
    single_action_rerouting,
    two_opt,
    two_swap,
    xor_switch,
)
from .routing import route_search, routing_applicable
from .ruin import branch_shift, branch_shift_applicable, ruin_recreate
from .tabu import critical_tabu

#: operators that work on the critical path: they only serve a makespan that counts
CRITICAL = frozenset({"critical_rerouting", "critical_swap", "critical_tabu"})


@dataclass(frozen=True)
class Operator:
    name: str
    kind: str  # "crossover", "diversification" or "intensification"
    fn: Callable[..., Any]

    def applicable(self, ctx: Context) -> bool:
        p = ctx.problem
        if self.name == "intra_depot_swap":
            _, counts = np.unique(ctx.depot, return_counts=True)
            return bool((counts > 1).any())
        if self.name == "inter_depot_swap":
            return ctx.borderline.size > 0
        if self.name == "xor_switch":
            return bool(ctx.choice_nodes) and ctx.decomposition is not None
        if self.name in CRITICAL:
            # the critical path is the makespan's: with the makespan weighted 0 (travel only)
            # these moves cost most of the search's time for nothing (docs/search.md)
            _, w_mk, w_cost = p.criteria
            return w_mk > 0 or w_mk + w_cost <= 0
        if self.name in GRANULAR:
            return granular_applicable(ctx)
        if self.name == "branch_shift":
            return branch_shift_applicable(ctx)
        if self.name == "route_search":
            return routing_applicable(ctx)
        if self.name in ("bcrc",):
            return p.n_robots >= 1
        return True


OPERATORS: tuple[Operator, ...] = (
    Operator("bcrc", "crossover", bcrc),
    Operator("segment_reversal", "diversification", segment_reversal),
    Operator("intra_depot_swap", "diversification", intra_depot_swap),
    Operator("inter_depot_swap", "diversification", inter_depot_swap),
    Operator("single_action_rerouting", "diversification", single_action_rerouting),
    Operator("xor_switch", "diversification", xor_switch),
    Operator("critical_rerouting", "diversification", critical_rerouting),
    Operator("ruin_recreate", "diversification", ruin_recreate),
    Operator("two_swap", "intensification", two_swap),
    Operator("one_move", "intensification", one_move),
    Operator("two_opt", "intensification", two_opt),
    Operator("critical_swap", "intensification", critical_swap),
    Operator("critical_tabu", "intensification", critical_tabu),
    Operator("granular_relocate", "intensification", granular_relocate),
    Operator("granular_swap", "intensification", granular_swap),
    Operator("granular_two_opt_star", "intensification", granular_two_opt_star),
    Operator("swap_star", "intensification", swap_star),
    # last, so that where it does not apply the roulette draws what it drew before
    Operator("branch_shift", "diversification", branch_shift),
    # after it, for the same reason: where the routing fast path does not apply, nothing
    # changes (docs/search.md)
    Operator("route_search", "intensification", route_search),
)
OPERATOR_NAMES = tuple(o.name for o in OPERATORS)
