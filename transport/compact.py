"""Genotypes packed for the wire: the routes of a message's plans as one zlib stream.

A plan of the 1,000-plant greenhouse has 3,533 actions: as msgpack lists an elites message
of three plans is 31 kB, a robot's archive of 50 plans 530 kB. Packed (action indices as
2- or 4-byte integers, every plan of the message in one zlib stream, so that plans that
share most of their routes compress against each other) the three plans take 12 kB.

A large mission (a ``mission`` message's map) is packed the same way, whole.

This happens inside :class:`transport.messages.Codec` and nowhere else: :func:`pack` turns
the routes of every plan of a message (``elites``, ``final``, ``state``, a ``mission``'s
first plans) into one
``routes_z`` field when they hold more than ``PACK_ABOVE`` action indices (small missions
keep plain lists), and :func:`unpack` puts them back before the message is validated, so
every receiver sees the same message as before and the schema's checks (every index in
range, every list bounded) hold as they did. Nothing received is trusted: the stream is
inflated up to a bound (a zip bomb is refused, not inflated), and its header must account
for every byte and every plan of the message.
"""

from __future__ import annotations

import struct
import zlib
from typing import Any

import msgpack
import numpy as np

#: the wire field of the packed routes
FIELD = "routes_z"
#: the lists of plans (each a map with ``routes``) of each kind that carries genotypes
PLAN_LISTS = {"elites": ("elites",), "final": ("archive",), "state": ("elites", "archive"),
              "mission": ("first_plans",)}
#: messages with more action indices than this in their plans are packed
PACK_ABOVE = 2048
#: maps packed whole (msgpack, then zlib) when their msgpack form is larger than
#: MAP_PACK_ABOVE bytes: the mission of a ``mission`` message (2 MB at 1,000 plants, 7 MB
#: at 5,000: over the 4 MB message limit; a tenth of that packed)
MAPS = {"mission": "mission"}
MAP_FIELD = "mission_z"
MAP_PACK_ABOVE = 256 * 1024
_U32 = struct.Struct("<I")


class PackError(ValueError):
    """A packed stream that is not one: truncated, too large, or not matching its message."""


def _plans(kind: Any, data: dict[str, Any]) -> list[dict[str, Any]] | None:
    names = PLAN_LISTS.get(kind) if isinstance(kind, str) else None
    if names is None:
        return None
    out: list[dict[str, Any]] = []
    for name in names:
        items = data.get(name)
        if not isinstance(items, list):
            return None
        out.extend(items)
    return out


def _pack_map(kind: Any, data: dict[str, Any]) -> dict[str, Any]:
    name = MAPS.get(kind) if isinstance(kind, str) else None
    if name is None or not isinstance(data.get(name), dict):
        return data
    body = msgpack.packb(data[name], use_bin_type=True)
    if len(body) <= MAP_PACK_ABOVE:
        return data
    out = {k: v for k, v in data.items() if k != name}
    out[MAP_FIELD] = zlib.compress(body, 6)
    return out


def _unpack_map(kind: Any, raw: dict[str, Any], max_out: int) -> dict[str, Any]:
    if MAP_FIELD not in raw:
        return raw
    name = MAPS.get(kind) if isinstance(kind, str) else None
    blob = raw[MAP_FIELD]
    if name is None or name in raw or not isinstance(blob, bytes):
        raise PackError(f"{MAP_FIELD}: not bytes, not of a {kind!r} message, or beside {name}")
    try:
        value = msgpack.unpackb(_inflate(blob, max_out), raw=False, strict_map_key=True)
    except PackError:
        raise
    except Exception as exc:  # msgpack raises many kinds; all mean garbage
        raise PackError(f"{MAP_FIELD}: not msgpack ({exc!r})"[:200]) from None
    out = {k: v for k, v in raw.items() if k != MAP_FIELD}
    out[name] = value
    return out


def pack(kind: Any, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a message as ``model_dump`` gives it) with its plans' routes packed into
    ``routes_z`` (and a large mission into ``mission_z``), or ``data`` itself when it is
    small or carries neither."""
    data = _pack_map(kind, data)
    plans = _plans(kind, data)
    if not plans:
        return data
    routes = [p["routes"] for p in plans]
    total = sum(len(r) for rs in routes for r in rs)
    if total <= PACK_ABOVE:
        return data
    flat = [a for rs in routes for r in rs for a in r]
    top = max(flat, default=0)
    width = 2 if top < 2**16 else 4
    head = [bytes([width]), _U32.pack(len(routes))]
    for rs in routes:
        head.append(_U32.pack(len(rs)))
        head.append(np.asarray([len(r) for r in rs], "<u4").tobytes())
    body = np.asarray(flat, "<u2" if width == 2 else "<u4").tobytes()
    out = dict(data)
    for name in PLAN_LISTS[kind]:
        out[name] = [{k: v for k, v in p.items() if k != "routes"} for p in data[name]]
    out[FIELD] = zlib.compress(b"".join(head) + body, 6)
    return out


def _inflate(blob: bytes, max_out: int) -> bytes:
    d = zlib.decompressobj()
    try:
        buf = d.decompress(blob, max_out)
    except zlib.error as exc:
        raise PackError(f"{FIELD}: not a zlib stream ({exc})") from None
    if d.unconsumed_tail:
        raise PackError(f"{FIELD}: inflates to more than {max_out} bytes")
    if not d.eof or d.unused_data:
        raise PackError(f"{FIELD}: truncated, or bytes after its end")
    return buf


def _routes(buf: bytes, n_plans: int) -> list[list[list[int]]]:
    if len(buf) < 5 or buf[0] not in (2, 4):
        raise PackError(f"{FIELD}: no header")
    width = buf[0]
    (n,) = _U32.unpack_from(buf, 1)
    if n != n_plans:
        raise PackError(f"{FIELD}: {n} plans for the message's {n_plans}")
    pos = 5
    lengths: list[np.ndarray] = []
    for _ in range(n):
        if pos + 4 > len(buf):
            raise PackError(f"{FIELD}: truncated header")
        (k,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + 4 * k > len(buf):
            raise PackError(f"{FIELD}: truncated header")
        lengths.append(np.frombuffer(buf, "<u4", k, pos).astype(np.int64))
        pos += 4 * k
    total = int(sum(int(x.sum()) for x in lengths))
    if len(buf) - pos != total * width:
        raise PackError(f"{FIELD}: {len(buf) - pos} bytes of actions for {total} indices")
    ids = np.frombuffer(buf, "<u2" if width == 2 else "<u4", total, pos).tolist()
    out: list[list[list[int]]] = []
    at = 0
    for lens in lengths:
        rs = []
        for k in lens.tolist():
            rs.append(ids[at:at + k])
            at += k
        out.append(rs)
    return out


def unpack(kind: Any, raw: dict[str, Any], max_out: int) -> dict[str, Any]:
    """``raw`` (a decoded msgpack map) with the routes of ``routes_z`` put back into its
    plans (inflating at most ``max_out`` bytes), ready for validation; unchanged when it
    has no ``routes_z`` (``mission_z``: the mission put back). PackError when a stream is
    not one for this message."""
    raw = _unpack_map(kind, raw, max_out)
    if FIELD not in raw:
        return raw
    blob = raw[FIELD]
    plans = _plans(kind, raw)
    if not isinstance(blob, bytes) or plans is None:
        raise PackError(f"{FIELD}: not bytes, or a {kind!r} message has no plans to pack")
    if not all(isinstance(p, dict) and "routes" not in p for p in plans):
        raise PackError(f"{FIELD}: plans that are not maps, or that have routes already")
    routes = _routes(_inflate(blob, max_out), len(plans))
    out = {k: v for k, v in raw.items() if k != FIELD}
    it = iter(routes)
    for name in PLAN_LISTS[kind]:
        out[name] = [{**p, "routes": next(it)} for p in raw[name]]
    return out
