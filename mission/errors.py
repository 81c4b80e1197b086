"""Errors that reach a user: every problem, each with its place."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Issue:
    """One problem: where (file, field path, id) and what."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message


class MissionError(ValueError):
    """A mission that cannot be planned; carries every problem found, not only the first."""

    def __init__(self, issues: list[Issue], source: str = "", subject: str = "the mission"
                 ) -> None:
        self.issues = list(issues)
        self.source = source
        head = f"{source}: " if source else ""
        n = len(self.issues)
        lines = [f"{head}{n} problem{'s' if n != 1 else ''} in {subject}:"]
        lines += [f"  - {i}" for i in self.issues]
        super().__init__("\n".join(lines))


class OptionError(ValueError):
    """A bad solver option (``agents=0``, a time limit <= 0): ``option`` names the keyword, so
    that the command line can name its flag instead."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message
