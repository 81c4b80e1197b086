"""Reading the standard instance files: numbers, counts, and where a named instance lives.

Shared by the job-shop, flexible job-shop and C-MDVRP adapters (and the greenhouse's
argument checks); every error is a ``ValueError`` naming the file and line, which
:func:`scenarios.resolve` turns into a mission error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def numbers(text: str, where: str) -> list[float]:
    """The whitespace-separated numbers of a line; a token that is not one is named."""
    out: list[float] = []
    for tok in text.split():
        try:
            out.append(float(tok))
        except ValueError:
            raise ValueError(f"{where}: {tok!r} is not a number") from None
    return out


def count(v: float, where: str) -> int:
    """A number that must be a non-negative integer (a count, an id, a machine)."""
    if v != int(v) or v < 0:
        raise ValueError(f"{where}: expected a non-negative integer, got {v:g}")
    return int(v)


def whole(what: str, value: Any, low: int) -> None:
    """Check an argument is a whole number >= ``low`` (bools are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{what} must be a whole number >= {low}, got {value!r}")


def plain(v: float) -> float | int:
    """3.0 -> 3: integral values are written as integers in the mission."""
    return int(v) if v == int(v) else v


def content_lines(text: str) -> list[str]:
    """Lines that are neither blank nor ``#`` comments."""
    return [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def instance_path(name_or_path: str | Path, folder: Path, suffix: str = "") -> Path:
    """Any existing file, else a shipped instance of ``folder`` by name (``ft06``, ``p01``)."""
    p = Path(name_or_path).expanduser()
    if p.is_file():
        return p
    cand = folder / f"{str(name_or_path).lower()}{suffix}"
    if cand.is_file():
        return cand
    shipped = ", ".join(sorted(q.name.removesuffix(suffix) for q in folder.iterdir()
                               if q.is_file()))
    raise ValueError(f"{name_or_path!r}: no such file, and not a shipped instance ({shipped})")
