"""Scenarios that mrplan ships, addressed by name on the command line (``greenhouse --setup N``)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mission.errors import Issue, MissionError
from mission.io import read_mission_data

if TYPE_CHECKING:
    from mission.model import MissionFile
    from mission.problem import Problem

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


def load(
    mission: str | os.PathLike[str] | Mapping[str, Any] | MissionFile,
    setup: int | None = None,
    criteria: Mapping[str, float] | None = None,
) -> Problem:
    """A mission read, validated and compiled: what ``solve`` takes (``mrplan.load_mission``).

    ``mission`` is a file path (str or Path, JSON or YAML), a scenario name (``"greenhouse"``
    with ``setup``, ``"jobshop:ft06"``, ...) or the mission itself (a dict or a
    ``MissionFile``). ``criteria`` overrides the file's weights. Raises ``MissionError``
    listing every problem.
    """
    from mission.problem import compile_mission

    override = dict(criteria) if criteria is not None else None
    if isinstance(mission, (str, os.PathLike)):
        data, source = resolve(os.fspath(mission), setup)
        return compile_mission(data, source, override)
    if setup is not None:
        raise MissionError([Issue("setup", "a setup is given with a scenario name, not with "
                                  "a mission")])
    if isinstance(mission, Mapping):
        return compile_mission(dict(mission), "", override)
    return compile_mission(mission, "", override)
