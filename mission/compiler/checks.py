"""Where the compile parts put the problems they find."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import Issue
from ..io import Broken

EPS = 1e-9


@dataclass
class Checker:
    """Problems (errors) and warnings found so far, each named by file and field path.

    ``broken`` names the parts that failed the schema: a reference to one of them is not
    reported again, and ``partial`` says that checks needing the whole mission are skipped.
    """

    source: str
    issues: list[Issue] = field(default_factory=list)
    warnings: list[Issue] = field(default_factory=list)
    broken: Broken = field(default_factory=Broken)
    partial: bool = False

    def pos(self, kind: str, i: int) -> int:
        """Where item ``i`` of ``robots``, ``actions`` or ``precedence`` sits in the file
        (some may not have parsed)."""
        got = self.broken.positions.get(kind)
        return got[i] if got is not None else i

    def _where(self, where: str) -> str:
        return f"{self.source}: {where}" if self.source else where

    def add(self, where: str, message: str) -> None:
        self.issues.append(Issue(self._where(where), message))

    def warn(self, where: str, message: str) -> None:
        self.warnings.append(Issue(self._where(where), message))


def csr(n: int, edges: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Adjacency of ``edges`` (u -> v) as CSR: neighbours of u are idx[ptr[u]:ptr[u+1]]."""
    ptr = np.zeros(n + 1, np.int32)
    if not edges:
        return ptr, np.zeros(0, np.int32)
    e = np.array(sorted(set(edges)), np.int32)
    counts = np.bincount(e[:, 0], minlength=n)
    ptr[1:] = np.cumsum(counts)
    return ptr, e[:, 1].copy()


def csr_weighted(rows: list[list[tuple[int, int]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of (index, amount) pairs as CSR: row k is idx/amt[ptr[k]:ptr[k+1]]."""
    ptr = np.zeros(len(rows) + 1, np.int32)
    ptr[1:] = np.cumsum([len(r) for r in rows])
    idx = np.array([x for r in rows for x, _ in r], np.int32)
    amt = np.array([y for r in rows for _, y in r], np.int32)
    return ptr, idx, amt
