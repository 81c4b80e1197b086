"""The transport's own error: bad endpoints, config files or fault specs, every one named.

``transport`` imports no project package, so it does not use ``mission.errors``; the text
has the same shape (a count, then one ``where: what`` line each), and the CLI reports both
alike (exit 2).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Issue:
    """One problem: where (an option such as ``--faults``) and what."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message


class TransportError(ValueError):
    """Options of the transport that cannot be used; carries every problem found."""

    def __init__(self, issues: list[Issue]) -> None:
        self.issues = list(issues)
        n = len(self.issues)
        lines = [f"{n} problem{'s' if n != 1 else ''} in the options:"]
        lines += [f"  - {i}" for i in self.issues]
        super().__init__("\n".join(lines))
