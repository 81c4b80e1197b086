"""Stage 2: the Coalition-Based Metaheuristic, free of any network code."""

from .cbm import CBMAgent, CBMConfig, Message
from .solve import Coalition, solve
from .stop import AnyOf, MaxIterations, MaxRuntime, NoImprovement, StoppingCriterion

__all__ = [
    "AnyOf",
    "CBMAgent",
    "CBMConfig",
    "Coalition",
    "MaxIterations",
    "MaxRuntime",
    "Message",
    "NoImprovement",
    "StoppingCriterion",
    "solve",
]
