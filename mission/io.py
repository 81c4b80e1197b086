"""Reading mission files (JSON or YAML) into models, with every problem named.

Unknown keys are errors with a "did you mean" suggestion; when the schema fails, the parts
that did parse are still returned (:func:`parse_partial`) so that the whole-mission checks
report their problems in the same pass.
"""

from __future__ import annotations

import difflib
import json
import math
import types
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, TypeAdapter, ValidationError, create_model

from .errors import Issue, MissionError
from .model import Criteria, MissionFile, Place, TreeNode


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


def _model_class(tp: Any) -> Any:
    """``tp`` without Annotated / Optional wrappers (the first model or container of a union)."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin is Union or origin is types.UnionType:
            args = [a for a in get_args(tp) if a is not type(None)]
            pick = [a for a in args if _is_model(_model_class(a))
                    or get_origin(_model_class(a)) in (list, dict)]
            if not pick:
                return tp
            tp = pick[0]
        else:
            return tp


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def fields_at(loc: tuple[Any, ...], root: type[BaseModel] = MissionFile) -> list[str]:
    """The field names of the model found at ``loc`` in a mission (empty if none is)."""
    tp: Any = root
    for item in loc:
        tp = _model_class(tp)
        if _is_model(tp):
            info = tp.model_fields.get(item) if isinstance(item, str) else None
            if info is None:
                return []
            tp = info.annotation
        elif get_origin(tp) is list:
            tp = get_args(tp)[0]
        elif get_origin(tp) is dict:
            tp = get_args(tp)[1]
        else:
            return []
    tp = _model_class(tp)
    return list(tp.model_fields) if _is_model(tp) else []


def did_you_mean(key: str, known: list[str]) -> str | None:
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    return close[0] if close else None


def _unknown_key(loc: tuple[Any, ...]) -> tuple[str, str | None]:
    """The message for an unknown key at ``loc``, and the field it was probably meant as."""
    key = str(loc[-1])
    known = fields_at(loc[:-1])
    best = did_you_mean(key, known)
    if best is not None:
        return f"unknown field {key!r}; did you mean {best!r}?", best
    return f"unknown field {key!r} (known: {', '.join(known) or 'none'})", None


def issues_from_validation(err: ValidationError, data: Any, source: str) -> list[Issue]:
    """Every schema problem once, named by file and field path; an unknown key names the field
    it probably misspells, and that field's own "Field required" is then left out."""
    errors = err.errors()
    meant: set[tuple[Any, ...]] = set()
    unknown: dict[int, str] = {}
    for i, e in enumerate(errors):
        loc = tuple(e.get("loc", ()))
        if e.get("type") == "extra_forbidden" and loc:
            unknown[i], best = _unknown_key(loc)
            if best is not None:
                meant.add(loc[:-1] + (best,))
    seen: set[tuple[str, str]] = set()
    out: list[Issue] = []
    for i, e in enumerate(errors):
        loc = tuple(e.get("loc", ()))
        if e.get("type") == "missing" and loc in meant:
            continue
        where = _format_loc(loc, data)
        msg = unknown.get(i) or str(e.get("msg", "invalid"))
        key = (where, msg)
        if key in seen:
            continue
        seen.add(key)
        out.append(Issue(f"{source}: {where}" if source else where, msg))
    return out


@dataclass
class Broken:
    """Ids of the parts that failed the schema: references to them are not reported again."""

    robots: set[str] = field(default_factory=set)
    actions: set[str] = field(default_factory=set)
    locations: set[str] = field(default_factory=set)
    #: the tree did not parse: its names are unknown, so task references are not checked
    tree: bool = False
    #: where the robots, actions and precedence pairs that did parse sit in the file's lists
    positions: dict[str, list[int]] = field(default_factory=dict)


def _ident(item: Any) -> str | None:
    ident = item.get("id") if isinstance(item, dict) else None
    return ident if isinstance(ident, str) else None


def _valid(tp: Any, value: Any) -> tuple[bool, Any]:
    try:
        return True, TypeAdapter(tp).validate_python(value)
    except ValidationError:
        return False, None


#: a place reference or robot type that failed the schema: it names nothing, and is not
#: reported again (it is in ``Broken.locations``)
BROKEN = "\x00broken"
#: numbers a salvaged item holds as NaN when they fail (no comparison with NaN holds)
_NUMBERS = ("speed_mps", "power_w", "payload", "available_s", "quality", "load", "earliest_s")
#: the deepest tree salvaged (a deeper one is not read, as before: no recursion runs out)
SALVAGE_DEPTH = 200
#: fields whose entries are checked one by one (one bad estimate leaves the others)
_BY_ENTRY = ("by", "claim", "release")


@cache
def _field_model(model: type[BaseModel], name: str) -> type[BaseModel]:
    """A model of one field of ``model``, with its constraints (to check that field alone)."""
    info = model.model_fields[name]
    field_def: Any = (info.annotation, info)
    return create_model(f"{model.__name__}_{name}", __config__=ConfigDict(allow_inf_nan=False),
                        value=field_def)


def _field_ok(model: type[BaseModel], name: str, value: Any) -> tuple[bool, Any]:
    try:
        got: Any = _field_model(model, name).model_validate({"value": value})
        return True, got.value
    except ValidationError:
        return False, None


def _salvage(model: type[BaseModel], raw: Any, broken: Broken) -> BaseModel | None:
    """An item that failed the schema, built from its fields that pass on their own, so
    that the whole-mission checks still see the rest of it (every problem of an item in one
    pass). A broken place reference becomes :data:`BROKEN`, a broken
    number NaN (every comparison with it is false, so no check fires on it), a broken
    entry of ``by``/``claim``/``release`` is left out. None without a usable ``id``."""
    if model is Place and isinstance(raw, (list, tuple)):
        raw = {"xy": raw}
    if not isinstance(raw, dict):
        return None
    kept: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        if name not in raw:
            if info.is_required():
                kept[name] = _placeholder(model, name)
            continue
        value = raw[name]
        if name in _BY_ENTRY and isinstance(value, dict):
            sub = get_args(info.annotation)[1]
            kept[name] = {k: got for k, v in value.items()
                          for ok, got in [_valid(sub, v)] if ok and isinstance(k, str)}
            continue
        ok, got = _field_ok(model, name, value)
        kept[name] = got if ok else _placeholder(model, name)
    if "id" in model.model_fields and not isinstance(kept.get("id"), str):
        return None
    broken.locations.add(BROKEN)
    return model.model_construct(**kept)


def _placeholder(model: type[BaseModel], name: str) -> Any:
    """What a broken field of a salvaged item holds: nothing any check acts on."""
    if name in ("at", "start", "type"):
        return BROKEN
    if name == "xy":
        return (math.nan, math.nan)
    if name in _NUMBERS:
        return math.nan
    info = model.model_fields[name]
    return None if info.is_required() else info.get_default(call_default_factory=True)


def _items(data: dict[str, Any], key: str, broken: Broken, sink: set[str],
           parts: dict[str, Any]) -> None:
    """The robots or actions: those that pass the schema, and the others salvaged."""
    items: list[Any] = data[key] if isinstance(data.get(key), list) else []
    elem = get_args(MissionFile.model_fields[key].annotation)[0]
    parts[key] = []
    broken.positions[key] = []
    for pos, item in enumerate(items):
        ok, value = _valid(elem, item)
        if not ok:
            if _ident(item) is not None:
                sink.add(str(_ident(item)))
            value = _salvage(elem, item, broken)
        if value is not None:
            parts[key].append(value)
            broken.positions[key].append(pos)


def _partial(data: dict[str, Any]) -> tuple[MissionFile, Broken]:
    """The parts of a mission that pass the schema on their own, the others salvaged where
    they can be (:func:`_salvage`), and the ids of those that failed."""
    broken = Broken()
    parts: dict[str, Any] = {"name": data.get("name") if isinstance(data.get("name"), str)
                             else "?", "criteria": Criteria()}
    fields = MissionFile.model_fields
    _items(data, "robots", broken, broken.robots, parts)
    _items(data, "actions", broken, broken.actions, parts)
    places: dict[Any, Any] = data["locations"] if isinstance(data.get("locations"), dict) else {}
    parts["locations"] = {}
    for name, raw in places.items():
        ok, value = _valid(get_args(fields["locations"].annotation)[1], raw)
        if not ok:
            broken.locations.add(str(name))
            value = _salvage(Place, raw, broken)
        if value is not None:
            parts["locations"][name] = value
    pairs: list[Any] = data["precedence"] if isinstance(data.get("precedence"), list) else []
    checked = [(pos, *_valid(tuple[str, str], pair)) for pos, pair in enumerate(pairs)]
    parts["precedence"] = [v for _, ok, v in checked if ok]
    broken.positions["precedence"] = [pos for pos, ok, _ in checked if ok]
    for key in ("tree", "criteria", "travel"):
        if key in data:
            ok, value = _valid(fields[key].annotation, data[key])
            if not ok and key == "tree":
                try:
                    value = _salvage_node(data[key], "tree")
                except _TooDeep:  # not read at all, as before: its names are unknown
                    value = None
                ok = value is not None
            if ok:
                parts[key] = value
    broken.tree = "tree" not in parts
    parts.setdefault("tree", None)
    return MissionFile.model_construct(**parts), broken


class _TooDeep(Exception):
    """A tree deeper than :data:`SALVAGE_DEPTH`: not salvaged."""


def _salvage_node(raw: Any, path: str, depth: int = 0) -> TreeNode | None:
    """A tree that failed the schema, node by node: each node that can be read as a leaf
    (an ``action`` name) or a task (``children``) is kept, its bad id or ``q`` replaced (a
    unique id that no reference can name, AND), so that the rest of the tree is checked."""
    if isinstance(raw, str):
        return TreeNode.model_construct(action=raw, id=None, q=None, children=None)
    if depth > SALVAGE_DEPTH:
        raise _TooDeep
    if not isinstance(raw, dict):
        return None
    if isinstance(raw.get("action"), str):
        return TreeNode.model_construct(action=raw["action"], id=None, q=None, children=None)
    kids: list[Any] = raw["children"] if isinstance(raw.get("children"), list) else []
    children = [c for i, k in enumerate(kids)
                if (c := _salvage_node(k, f"{path}.children[{i}]", depth + 1)) is not None]
    tid = raw.get("id") if isinstance(raw.get("id"), str) and raw["id"] else f"\x00{path}"
    q = raw.get("q") if isinstance(raw.get("q"), str) else "AND"
    return TreeNode.model_construct(id=tid, q=q, children=children, action=None)


def parse_partial(data: Any, source: str = "") -> tuple[MissionFile, list[Issue], Broken]:
    """The mission, its schema problems (none if it is valid) and what failed to parse.

    A mission with schema problems comes back as the parts that did parse (a model built
    without validation: check it, never plan it)."""
    if not isinstance(data, dict):
        raise MissionError([Issue(source, "a mission file holds a mapping at its top level")])
    try:
        return MissionFile.model_validate(data), [], Broken()
    except ValidationError as err:
        issues = issues_from_validation(err, data, source)
    mf, broken = _partial(data)
    return mf, issues, broken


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
