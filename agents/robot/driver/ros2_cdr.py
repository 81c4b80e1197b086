"""The driver protocol as ROS 2 messages, for zenoh-bridge-ros2dds (docs/robots.md).

Five message types: ``geometry_msgs/msg/PoseStamped`` (the pose) and ``std_msgs/msg/Header``
(the heartbeat) are standard; ``mrplan_msgs/msg/DriveCommand``, ``DriverEvent`` and
``DriverStatus`` are declared in :data:`MSG_DEFINITIONS` (the ``.msg`` files of a package
``mrplan_msgs`` on the ROS 2 side). Payloads are CDR as ROS 2 puts them on the wire:
little-endian XCDR1 after the 4-byte encapsulation header ``00 01 00 00``; every primitive
aligned to its size from the end of that header; a string is its length (with the NUL) as
a uint32, its UTF-8 bytes and a NUL.

A small writer and reader of our own, not pycdr2 (what the bridge's Python examples use):
these types need strings, booleans, 32/64-bit numbers and nested structures only, and the
reader bounds everything it reads (a string's length, the payload's end) for bytes from
the network. ``tests/unit/test_ros2_cdr.py`` checks each type byte for byte against
``rosbags``' serializer.
"""

from __future__ import annotations

import math
import struct
from typing import Any, Union

#: CDR, little-endian (ROS 2's default)
ENCAPSULATION = b"\x00\x01\x00\x00"
#: a string read from the network is at most this long
MAX_STRING = 64 * 1024

Field = tuple[str, Union[str, "Schema"]]
Schema = list[Field]

_PRIM = {"bool": ("<?", 1), "int32": ("<i", 4), "uint32": ("<I", 4), "float32": ("<f", 4),
         "float64": ("<d", 8)}
#: ``uint8[]`` (a byte sequence: its length as a uint32, then the bytes) is ``"bytes"`` here
MAX_BYTES = 1024

TIME: Schema = [("sec", "int32"), ("nanosec", "uint32")]
HEADER: Schema = [("stamp", TIME), ("frame_id", "string")]
POINT: Schema = [("x", "float64"), ("y", "float64"), ("z", "float64")]
QUATERNION: Schema = [("x", "float64"), ("y", "float64"), ("z", "float64"), ("w", "float64")]
POSE: Schema = [("position", POINT), ("orientation", QUATERNION)]
POSE_STAMPED: Schema = [("header", HEADER), ("pose", POSE)]
DRIVE_COMMAND: Schema = [
    ("command", "string"), ("id", "string"), ("action", "string"), ("step", "string"),
    ("place", "string"), ("has_place_xy", "bool"), ("place_x", "float64"),
    ("place_y", "float64"), ("target", "string"), ("has_target_xy", "bool"),
    ("target_x", "float64"), ("target_y", "float64"), ("expected_s", "float64"),
    ("time_scale", "float64"), ("mission_t", "float64"), ("speed_mps", "float64"),
    ("params_json", "string"), ("stamp", TIME), ("signature", "bytes")]
DRIVER_EVENT: Schema = [("stamp", TIME), ("command", "string"), ("action", "string"),
                        ("event", "string"), ("fraction", "float32"), ("reason", "string"),
                        ("signature", "bytes")]
DRIVER_STATUS: Schema = [("stamp", TIME), ("ready", "bool"), ("battery", "float32"),
                         ("status", "string"), ("error", "string"), ("command", "string"),
                         ("signature", "bytes")]

#: ROS 2 type name -> its schema
TYPES: dict[str, Schema] = {
    "geometry_msgs/msg/PoseStamped": POSE_STAMPED,
    "std_msgs/msg/Header": HEADER,
    "mrplan_msgs/msg/DriveCommand": DRIVE_COMMAND,
    "mrplan_msgs/msg/DriverEvent": DRIVER_EVENT,
    "mrplan_msgs/msg/DriverStatus": DRIVER_STATUS,
}

def _msg_text(schema: Schema) -> str:
    """A schema of ours as a ``.msg`` file (its only nested type is a time)."""
    return "\n".join(f"{'builtin_interfaces/Time' if isinstance(t, list) else _MSG.get(t, t)} {n}"
                     for n, t in schema)


_MSG = {"bytes": "uint8[]"}


#: the ``.msg`` definitions of the ``mrplan_msgs`` types (the same fields, in order)
MSG_DEFINITIONS = {name: _msg_text(TYPES[name]) for name in
                   ("mrplan_msgs/msg/DriveCommand", "mrplan_msgs/msg/DriverEvent",
                    "mrplan_msgs/msg/DriverStatus")}

#: the topics under the bridge's namespace (docs/robots.md): driver key -> (topic, type)
TOPICS = {
    "command": ("driver/command", "mrplan_msgs/msg/DriveCommand"),
    "events": ("driver/events", "mrplan_msgs/msg/DriverEvent"),
    "state": ("driver/state", "mrplan_msgs/msg/DriverStatus"),
    "pose": ("driver/pose", "geometry_msgs/msg/PoseStamped"),
    "heartbeat": ("driver/heartbeat", "std_msgs/msg/Header"),
}


class CdrError(ValueError):
    """Bytes that are not a CDR message of the type named (where, and why)."""


class _Writer:
    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)
        #: where each byte sequence's length word begins (a signature covers what is before)
        self.marks: dict[str, int] = {}

    def align(self, n: int) -> None:
        self.buf += b"\x00" * ((-(len(self.buf) - 4)) % n)

    def value(self, t: str | Schema, v: Any, where: str) -> None:
        if isinstance(t, list):
            if not isinstance(v, dict):
                raise CdrError(f"{where}: expected a structure")
            for name, sub in t:
                if name not in v:
                    raise CdrError(f"{where}.{name}: missing")
                self.value(sub, v[name], f"{where}.{name}")
        elif t == "string":
            if not isinstance(v, str):
                raise CdrError(f"{where}: expected a string")
            data = v.encode("utf-8") + b"\x00"
            self.align(4)
            self.buf += struct.pack("<I", len(data)) + data
        elif t == "bytes":
            if not isinstance(v, (bytes, bytearray)):
                raise CdrError(f"{where}: expected bytes")
            self.align(4)
            self.marks[where] = len(self.buf)
            self.buf += struct.pack("<I", len(v)) + bytes(v)
        else:
            fmt, size = _PRIM[t]
            self.align(size)
            try:
                self.buf += struct.pack(fmt, v)
            except struct.error as exc:
                raise CdrError(f"{where}: {exc}") from None


class _Reader:
    def __init__(self, data: bytes) -> None:
        if data[:2] != ENCAPSULATION[:2]:
            raise CdrError("not little-endian CDR (encapsulation header "
                           f"{data[:4].hex() or 'missing'})")
        self.data = data
        self.pos = 4
        self.marks: dict[str, int] = {}

    def take(self, n: int, where: str) -> bytes:
        if self.pos + n > len(self.data):
            raise CdrError(f"{where}: the payload ends at byte {len(self.data)}")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def value(self, t: str | Schema, where: str) -> Any:
        if isinstance(t, list):
            return {name: self.value(sub, f"{where}.{name}") for name, sub in t}
        if t == "bytes":
            self.align(4)
            self.marks[where] = self.pos
            (n,) = struct.unpack("<I", self.take(4, where))
            if n > MAX_BYTES:
                raise CdrError(f"{where}: a byte sequence of {n} bytes")
            return self.take(n, where)
        if t == "string":
            self.align(4)
            (n,) = struct.unpack("<I", self.take(4, where))
            if not 1 <= n <= MAX_STRING:
                raise CdrError(f"{where}: a string of {n} bytes")
            raw = self.take(n, where)
            if raw[-1:] != b"\x00":
                raise CdrError(f"{where}: a string without its NUL")
            try:
                return raw[:-1].decode("utf-8")
            except UnicodeDecodeError:
                raise CdrError(f"{where}: not UTF-8") from None
        fmt, size = _PRIM[t]
        self.align(size)
        (v,) = struct.unpack(fmt, self.take(size, where))
        return v


def encode(typename: str, value: dict[str, Any]) -> bytes:
    """``value`` (field -> value, nested dicts) as the CDR payload of ``typename``."""
    w = _Writer()
    w.value(TYPES[typename], value, typename)
    return bytes(w.buf)


def decode(typename: str, data: bytes) -> dict[str, Any]:
    """The CDR payload of ``typename`` as a dict (CdrError naming the field)."""
    return decode_marked(typename, data)[0]


def decode_marked(typename: str, data: bytes) -> tuple[dict[str, Any], int | None]:
    """:func:`decode`, and where its ``signature`` field's length word begins (None: it has
    none): the signed bytes are the payload before it. Bytes after the message: refused."""
    r = _Reader(bytes(data))
    out = r.value(TYPES[typename], typename)
    assert isinstance(out, dict)
    rest = r.data[r.pos:]
    if len(rest) > 3 or rest.strip(b"\x00"):  # a writer may pad the payload to 4 bytes
        raise CdrError(f"{typename}: {len(rest)} bytes after the message")
    return out, r.marks.get(f"{typename}.signature")


def encode_marked(typename: str, value: dict[str, Any]) -> tuple[bytes, int | None]:
    """:func:`encode`, and where its ``signature`` field's length word begins."""
    w = _Writer()
    w.value(TYPES[typename], value, typename)
    return bytes(w.buf), w.marks.get(f"{typename}.signature")


def stamp(t: float) -> dict[str, int]:
    """A wall time as ``builtin_interfaces/Time``."""
    sec = math.floor(t)
    return {"sec": int(sec), "nanosec": min(int(round((t - sec) * 1e9)), 999_999_999)}


def seconds(s: dict[str, Any]) -> float:
    return float(s["sec"]) + float(s["nanosec"]) / 1e9


def pose_stamped(x: float, y: float, yaw: float, t: float, frame: str = "map") -> dict[str, Any]:
    """A planar pose as ``geometry_msgs/PoseStamped`` (the heading as a yaw quaternion)."""
    return {"header": {"stamp": stamp(t), "frame_id": frame},
            "pose": {"position": {"x": x, "y": y, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                     "w": math.cos(yaw / 2)}}}


def planar(pose: dict[str, Any]) -> tuple[float, float, float]:
    """(x, y, heading) of a ``PoseStamped`` dict (CdrError: a position not finite or beyond
    10^7 m, an orientation that is no rotation)."""
    p, q = pose["pose"]["position"], pose["pose"]["orientation"]
    x, y = float(p["x"]), float(p["y"])
    if not all(math.isfinite(v) and abs(v) <= 1e7 for v in (x, y)):
        raise CdrError(f"PoseStamped: position ({x}, {y}) out of bounds")
    qx, qy, qz, qw = (float(q[k]) for k in ("x", "y", "z", "w"))
    n = math.hypot(qx, qy, qz, qw)
    if not math.isfinite(n) or n < 1e-9:
        raise CdrError(f"PoseStamped: orientation ({qx}, {qy}, {qz}, {qw}) is no rotation")
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    return x, y, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def drive_command(msg: Any) -> dict[str, Any]:
    """A ``drive`` message (``transport.driver_msgs.DriveMsg``) as a ``DriveCommand``."""
    import json

    px, py = msg.place_xy or (0.0, 0.0)
    tx, ty = msg.target_xy or (0.0, 0.0)
    return {"command": msg.command, "id": msg.id, "action": msg.action, "step": msg.step,
            "place": msg.place, "has_place_xy": msg.place_xy is not None,
            "place_x": float(px), "place_y": float(py), "target": msg.target,
            "has_target_xy": msg.target_xy is not None, "target_x": float(tx),
            "target_y": float(ty), "expected_s": msg.expected_s, "time_scale": msg.time_scale,
            "mission_t": msg.mission_t, "speed_mps": msg.speed_mps,
            "params_json": json.dumps(msg.params, sort_keys=True), "stamp": stamp(msg.t),
            "signature": b""}


def driver_event(ev: dict[str, Any], sender: str, mission_id: str) -> Any:
    """A ``DriverEvent`` as the protocol's ``driver_event`` (validated: ValidationError)."""
    from transport.driver_msgs import DriverEventMsg

    fraction = ev["fraction"]
    return DriverEventMsg(sender=sender, mission_id=mission_id, command=ev["command"],
                          action=ev["action"], event=ev["event"], stamp=seconds(ev["stamp"]),
                          fraction=None if fraction < 0 else float(fraction),
                          reason=ev["reason"])
