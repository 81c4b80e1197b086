"""Reading mission files (JSON or YAML) into models, with every problem named."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .errors import Issue, MissionError
from .model import MissionFile


def _format_loc(loc: tuple[Any, ...], data: Any) -> str:
    """Turn a pydantic error location into a readable field path, naming ids where known."""
    parts: list[str] = []
    node = data
    for item in loc:
        if isinstance(item, int):
            ident = None
            if isinstance(node, list) and 0 <= item < len(node) and isinstance(node[item], dict):
                ident = node[item].get("id") or node[item].get("action")
            parts.append(f"[{item}]" + (f"({ident})" if ident else ""))
            node = node[item] if isinstance(node, list) and 0 <= item < len(node) else None
        else:
            # pydantic adds union-branch tags such as "str" or "tuple[...]"; they are noise here
            if isinstance(node, dict) and item in node:
                parts.append(("." if parts else "") + str(item))
                node = node[item]
            elif isinstance(node, dict) or node is None:
                parts.append(("." if parts else "") + str(item))
                node = None
    return "".join(parts)


def issues_from_validation(err: ValidationError, data: Any, source: str) -> list[Issue]:
    seen: set[tuple[str, str]] = set()
    out: list[Issue] = []
    for e in err.errors():
        where = _format_loc(tuple(e.get("loc", ())), data)
        msg = str(e.get("msg", "invalid"))
        key = (where, msg)
        if key in seen:
            continue
        seen.add(key)
        out.append(Issue(f"{source}: {where}" if source else where, msg))
    return out


def parse_mission(data: Any, source: str = "") -> MissionFile:
    """Validate a mission dict into a :class:`MissionFile`, or raise :class:`MissionError`."""
    if not isinstance(data, dict):
        raise MissionError([Issue(source, "a mission file holds a mapping at its top level")])
    try:
        return MissionFile.model_validate(data)
    except ValidationError as err:
        raise MissionError(issues_from_validation(err, data, source), source) from None


def read_mission_data(path: str | Path) -> Any:
    """Read JSON or YAML (by extension; YAML is tried for anything not ending in .json)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError([Issue(str(p), f"cannot read: {exc.strerror or exc}")]) from None
    try:
        if p.suffix.lower() == ".json":
            return json.loads(text)
        return yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise MissionError(
            [Issue(f"{p}:{exc.lineno}:{exc.colno}", f"not valid JSON: {exc.msg}")]
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{p}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(p)
        raise MissionError([Issue(where, f"not valid YAML: {exc}")]) from None


def load_mission(path: str | Path) -> MissionFile:
    return parse_mission(read_mission_data(path), str(path))


def dump_mission(mission: MissionFile | dict[str, Any], path: str | Path | None = None) -> str:
    """Write a mission as JSON (``.json``) or YAML (anything else); returns the text."""
    data = mission.model_dump(mode="json", exclude_none=True) if isinstance(
        mission, MissionFile
    ) else mission
    if path is not None and Path(path).suffix.lower() not in (".json", ""):
        text = yaml.safe_dump(data, sort_keys=False)
    else:
        text = json.dumps(data, indent=1)
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text
