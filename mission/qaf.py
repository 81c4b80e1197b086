"""Quality accumulation functions: how a task combines its children.

A QAF says how many children a task must have done (``min_children``..``max_children`` of
its ``n`` children) and how their qualities add up. Stage 1, the plan check and the search's
XOR switch read only this description, so a new QAF is one ``register`` call and touches
no search code.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class QAF:
    name: str
    #: n -> fewest children that must be done
    min_children: Callable[[int], int]
    #: n -> most children that may be done
    max_children: Callable[[int], int]
    #: associative combination of the done children's qualities, with its identity
    combine_quality: Callable[[float, float], float]
    quality_identity: float = 0.0
    #: children run in their listed order (implicit precedence child i -> child i+1)
    sequential: bool = False
    doc: str = ""

    def complete(self, n: int, done: int) -> bool:
        """Whether ``done`` complete children (and no half-done one) complete the task."""
        return self.min_children(n) <= done <= self.max_children(n)

    def feasible(self, n: int, possible: int) -> bool:
        """Whether a task with ``possible`` completable children can be completed."""
        return possible >= self.min_children(n) and self.max_children(n) >= 1


_REGISTRY: dict[str, QAF] = {}


def register(qaf: QAF) -> QAF:
    """Add a QAF under its (upper-case) name; mission files then may use it as ``q``."""
    _REGISTRY[qaf.name.upper()] = qaf
    return qaf


def get(name: str) -> QAF:
    try:
        return _REGISTRY[name.upper()]
    except KeyError:
        raise KeyError(name) from None


def names() -> list[str]:
    return sorted(_REGISTRY)


def _sum(a: float, b: float) -> float:
    return a + b


register(QAF("AND", lambda n: n, lambda n: n, _sum, doc="all children; quality is the sum"))
register(QAF("XOR", lambda n: 1, lambda n: 1, _sum, doc="exactly one child; its quality"))
register(QAF("OR", lambda n: 1, lambda n: n, _sum, doc="any non-empty subset; q_sum"))
register(
    QAF(
        "SEQ",
        lambda n: n,
        lambda n: n,
        _sum,
        sequential=True,
        doc="all children, each after the previous one finished; quality is the sum",
    )
)
