"""Scenarios that mrplan ships, addressed by name on the command line (``greenhouse --setup N``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mission.errors import Issue, MissionError
from mission.io import read_mission_data

#: every scenario form; NAME is a shipped instance, FILE any file in that format
SCENARIOS = ("greenhouse", "jobshop:NAME|FILE[#INSTANCE]", "fjsp:NAME|FILE",
             "cmdvrp:NAME|FILE[+prec][:closed|:open][:cap]")


def resolve(mission: str, setup: int | None = None) -> tuple[dict[str, Any], str]:
    """A mission dict and its source label from a file path or a scenario name."""
    path = Path(mission)
    if path.is_file():
        data = read_mission_data(path)
        if setup is not None and isinstance(data, dict):
            data.setdefault("setup", setup)
        return data, str(path)
    if mission == "greenhouse":
        from .greenhouse import build_greenhouse

        n = 4 if setup is None else setup
        try:
            return build_greenhouse(n), f"greenhouse(setup {n})"
        except ValueError as exc:
            raise MissionError([Issue("--setup", str(exc))]) from None
    kind = mission.split(":", 1)[0]
    if kind in ("jobshop", "fjsp"):
        from .jobshop import resolve_name as resolve_shop

        return resolve_shop(mission)
    if kind == "cmdvrp":
        from .cmdvrp import resolve_name as resolve_vrp

        return resolve_vrp(mission)
    raise MissionError(
        [Issue(mission, f"no such file, and not a scenario ({', '.join(SCENARIOS)})")]
    )
