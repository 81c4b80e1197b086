"""``--driver ros2``'s wire: the keys zenoh-bridge-ros2dds gives the driver's topics, the
size of each payload, and how its messages are signed (docs/robots.md).

**Keys.** The bridge routes a ROS 2 topic to the Zenoh key that is the topic's name without
its leading ``/``, with the bridge's ``namespace`` in front (also for absolute names): the
node's ``/driver/command`` behind a bridge set to ``--namespace /ugv_1`` is the Zenoh key
``ugv_1/driver/command``. The namespace of robot ``ugv-1`` is ``/ugv_1``
(:func:`ros_namespace`: a ROS name has letters, digits and single underscores only and does
not begin with a digit).

**Trust.** The bridge carries the CDR bytes as they are, with no mrplan envelope. So the three
``mrplan_msgs`` types end with a ``uint8[] signature``: in a signed team, the Ed25519
signature, by the sender's key of the team file (the robot's for a ``DriveCommand``, its
controller's, ``<robot>.controller``, for a ``DriverEvent`` and a ``DriverStatus``), of
:data:`SIGN_TAG`, the Zenoh key, a NUL and the payload's bytes before the signature's length
word. The key in the signed bytes binds a message to its robot and topic; its ``stamp``
must be later than the last one taken on the key (a replay is dropped). Unsigned (a team
without keys) the signature is empty and nothing is checked but the schema. The two
standard types, ``PoseStamped`` and ``Header``, have no room for a signature: the pose is
shown, never used to decide anything; the heartbeat keeps a controller alive only in an
unsigned team (signed, its signed status at 5 Hz does).

Nothing read here is trusted before it is checked: sizes first (:data:`MAX_PAYLOAD`), then
the CDR reader's bounds, then the signature (:class:`WireError` says which, and why).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from . import ros2_cdr as C

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    from transport.identity import Identity

#: what every signed ROS 2 driver message's signed bytes begin with
SIGN_TAG = b"mrplan-ros2-driver/1\x00"
#: the most bytes a payload of each topic may have (checked before decoding)
MAX_PAYLOAD = {"command": 16 * 1024, "events": 4 * 1024, "state": 4 * 1024, "pose": 1024,
               "heartbeat": 1024}
SIGNATURE_BYTES = 64


def ros_namespace(robot_id: str) -> str:
    """Robot ``robot_id``'s ROS namespace: ``/`` and its id as a ROS name (``ugv-1`` ->
    ``/ugv_1``): every character but letters and digits becomes ``_``, runs of ``_`` one, none
    at either end; ``r_`` in front of one that would begin with a digit or be empty."""
    name = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", robot_id)).strip("_")
    if not name or name[0].isdigit():
        name = "r_" + name
    return "/" + name.rstrip("_")


def bridge_key(namespace: str, topic: str) -> str:
    """The Zenoh key zenoh-bridge-ros2dds routes ``topic`` to with ``namespace`` set: the
    topic's name without its leading ``/``, under the namespace without its own."""
    ns, name = namespace.strip("/"), topic.strip("/")
    if not name:
        raise ValueError(f"topic {topic!r}: empty")
    return f"{ns}/{name}" if ns else name


def keys_of(robot_id: str) -> dict[str, str]:
    """The driver's Zenoh keys of robot ``robot_id`` by what they carry (``command``,
    ``events``, ``state``, ``pose``, ``heartbeat``)."""
    ns = ros_namespace(robot_id)
    return {what: bridge_key(ns, topic) for what, (topic, _t) in C.TOPICS.items()}


def check_namespaces(robot_ids: list[str]) -> list[str]:
    """Robots whose namespaces would be the same (``ugv-1`` and ``ugv_1``): each problem."""
    seen: dict[str, str] = {}
    out = []
    for rid in robot_ids:
        ns = ros_namespace(rid)
        if ns in seen:
            out.append(f"robots {seen[ns]!r} and {rid!r} would share the ROS namespace {ns}")
        seen.setdefault(ns, rid)
    return out


class WireError(ValueError):
    """A payload not taken: ``reason`` one of ``too_large``, ``garbage`` (not the declared
    type), ``forged`` (no valid signature of the expected sender), ``replay`` (a stamp not
    later than the last one taken)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


@dataclass
class Ros2Wire:
    """One end of the ROS 2 driver wire: it signs with ``me`` (None: unsigned) and takes
    signed messages only from ``peer`` (its public key; None: unsigned, anyone's), named
    ``peer_id`` in reasons."""

    me: Identity | None
    peer: Ed25519PublicKey | None
    peer_id: str
    #: the last stamp sent and taken, per key (signed stamps increase)
    sent: dict[str, float] = field(default_factory=dict)
    taken: dict[str, float] = field(default_factory=dict)

    @property
    def signed(self) -> bool:
        return self.peer is not None

    def seal(self, key: str, typename: str, value: dict[str, Any], t: float) -> bytes:
        """``value`` as the CDR payload of ``typename`` for ``key``, stamped ``t`` (moved on
        by a nanosecond past the last one sent on ``key``), signed when this end signs."""
        last = self.sent.get(key)
        if last is not None and t <= last:
            t = last + 1e-9
        self.sent[key] = t
        value = dict(value, signature=b"")
        if "stamp" in dict(C.TYPES[typename]):
            value["stamp"] = C.stamp(t)
        payload, mark = C.encode_marked(typename, value)
        if self.me is None or mark is None:
            return payload
        value["signature"] = self.me.sign(SIGN_TAG + key.encode() + b"\x00" + payload[:mark])
        return C.encode(typename, value)

    def open(self, key: str, what: str, payload: bytes) -> dict[str, Any]:
        """The message on ``key`` (which carries ``what``: a key of :data:`MAX_PAYLOAD`), or
        :class:`WireError`."""
        limit = MAX_PAYLOAD[what]
        if len(payload) > limit:
            raise WireError("too_large", f"{key}: {len(payload)} bytes (at most {limit})")
        typename = C.TOPICS[what][1]
        try:
            value, mark = C.decode_marked(typename, payload)
        except C.CdrError as exc:
            raise WireError("garbage", f"{key}: not a {typename}: {exc}") from None
        if self.peer is None or mark is None:
            return value
        from transport.identity import verify

        sig = value["signature"]
        if len(sig) != SIGNATURE_BYTES or not verify(
                self.peer, sig, SIGN_TAG + key.encode() + b"\x00" + payload[:mark]):
            raise WireError("forged", f"{key}: a {typename.rsplit('/', 1)[-1]} not signed by "
                            f"{self.peer_id} ({len(sig)}-byte signature)")
        t = C.seconds(value["stamp"])
        last = self.taken.get(key)
        if last is not None and t <= last:
            raise WireError("replay", f"{key}: stamp {t:.9f} not after {last:.9f}")
        self.taken[key] = t
        return value
