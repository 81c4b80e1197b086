"""Stage 2 and every solver (greedy, CBM, CP-SAT) behind one ``solve``, free of network code."""

from .cbm import CBMAgent, CBMConfig, Message
from .coalition import Coalition, solve_cbm
from .solve import SOLVERS, solve, stop_after
from .stop import (
    AnyOf,
    MaxCpuTime,
    MaxIterations,
    MaxRuntime,
    NoImprovement,
    StoppingCriterion,
)

__all__ = [
    "SOLVERS",
    "AnyOf",
    "CBMAgent",
    "CBMConfig",
    "Coalition",
    "MaxCpuTime",
    "MaxIterations",
    "MaxRuntime",
    "Message",
    "NoImprovement",
    "StoppingCriterion",
    "solve",
    "solve_cbm",
    "stop_after",
]
