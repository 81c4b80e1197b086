"""Versioned message schemas (pydantic) and their msgpack codec.

Every message carries ``v`` (schema version), ``kind``, ``sender`` and ``mission_id``.
:class:`Codec` encodes a model to msgpack bytes and decodes bytes back, never raising into
the caller's loop: a payload over the size limit (checked before decoding), garbage, an
unknown kind or version, a schema violation, or a message for another mission is counted
in :class:`DecodeStats` and dropped (``decode`` returns None).

Genotypes travel as lists of action indices per robot (the mission is compiled identically
by every process; ``digest`` identifies the mission), weights as a 2 x n_ops matrix.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections import Counter
from typing import Annotated, Any, Literal

import msgpack
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

log = logging.getLogger(__name__)

VERSION = 1
#: default size limit of one message, checked before decoding
MAX_BYTES = 4 * 1024 * 1024
#: tighter limits per kind, far above what mrplan sends (greenhouse setup 4: elites about
#: 1 kB, progress 350 B, final and proposal 10-20 kB, mission 40 kB) and checked before
#: decoding when the receiver says which kinds it expects (every inbox does). Decoding is
#: the expensive part of hostile input: 2 MB of tiny msgpack lists took 5 s to unpack and
#: validate, 128 KiB takes about 0.25 s. Kinds not named here get the codec's ``max_bytes``.
KIND_MAX_BYTES = {
    "elites": 128 * 1024,
    "progress": 64 * 1024,
    "control": 64 * 1024,
    "ack": 64 * 1024,
    "fault": 64 * 1024,
    "final": 1024 * 1024,
    "proposal": 1024 * 1024,
}


class _Msg(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=True)

    v: Literal[1] = 1
    sender: str = Field(min_length=1, max_length=200)
    mission_id: str = Field(min_length=1, max_length=200)
    seq: int = 0
    #: sender's wall clock (time.time()) when the message was made
    t: float = Field(default_factory=time.time)
    #: the mission revision (roster) the message belongs to: 0 for the first roster, one
    #: more every time the broker publishes a new roster (a robot lost, back or joining)
    revision: int = 0


class Elite(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=True)

    routes: list[list[int]]
    makespan: float
    cost: float


class MissionMsg(_Msg):
    """Broker -> robots: what to plan and how (stage 1's output to check against)."""

    kind: Literal["mission"] = "mission"
    mission: dict[str, Any]
    source: str = ""
    criteria_override: dict[str, float] | None = None
    digest: str
    robots: list[str]
    seed: int
    mu: int
    k: int
    #: stage 1's root alternatives as sorted action ids, best first
    alternatives: list[list[str]]
    time_limit: float | None = None
    iterations: int | None = None
    config: dict[str, Any] = Field(default_factory=dict)
    faults: str | None = None


class ElitesMsg(_Msg):
    """Robot -> everyone: its best genotypes (claims, re-evaluated on receipt) and weights."""

    kind: Literal["elites"] = "elites"
    best_score: float
    elites: list[Elite]
    weights: list[list[float]] | None = None


class ProgressMsg(_Msg):
    kind: Literal["progress"] = "progress"
    #: waiting, searching, done (iteration budget used), final, acked, error
    phase: str
    best_makespan: float | None = None
    best_cost: float | None = None
    best_score: float | None = None
    iterations: int = 0
    cycles: int = 0
    evaluations: int = 0
    accepted: int = 0
    rejected: int = 0
    msgs_in: int = 0
    msgs_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    dropped: int = 0
    elapsed_s: float = 0.0
    search_s: float = 0.0
    transport_s: float = 0.0
    receive_s: float = 0.0
    error: str | None = None


class ControlMsg(_Msg):
    kind: Literal["control"] = "control"
    #: stop: planning is over, send your archive; done: consensus is over, you may leave
    command: Literal["stop", "done"]
    #: the robots addressed (None: all)
    robots: list[str] | None = None
    reason: str = ""


class FinalMsg(_Msg):
    """Robot -> broker after "stop": its archive (the non-dominated plans) and its stats."""

    kind: Literal["final"] = "final"
    archive: list[Elite]
    stats: dict[str, Any] = Field(default_factory=dict)


class EntryMsg(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=True)

    action: str
    start_s: float
    finish_s: float


class ProposalMsg(_Msg):
    """Broker -> robots: the plan picked from the merged archive, for each to acknowledge."""

    kind: Literal["proposal"] = "proposal"
    digest: str
    routes: list[list[int]]
    makespan: float
    cost: float
    schedules: dict[str, list[EntryMsg]]


class AckMsg(_Msg):
    kind: Literal["ack"] = "ack"
    proposal_seq: int
    ok: bool
    reason: str = ""


class PlanMsg(_Msg):
    """Broker -> robots after consensus and after every replan: the plan in force (the
    contract's JSON), for the robots to keep and hand back to a restarted broker."""

    kind: Literal["plan"] = "plan"
    plan_revision: int = 0
    plan: dict[str, Any]


class StateMsg(_Msg):
    """Robot -> a (restarted) broker, on its ``state/<robot_id>`` queryable: what it holds."""

    kind: Literal["state"] = "state"
    phase: str
    #: digest and roster of the mission revision it plans for (None: no mission yet)
    digest: str | None = None
    robots: list[str] = Field(default_factory=list)
    elites: list[Elite] = Field(default_factory=list)
    archive: list[Elite] = Field(default_factory=list)
    #: seconds of search since the search started (the broker's time limit counts them)
    search_s: float = 0.0
    #: the last proposal it acknowledged (its last consensus), if any
    proposal: ProposalMsg | None = None
    #: the last plan the broker gave it (PlanMsg), if any
    plan: dict[str, Any] | None = None
    plan_revision: int = 0
    #: that plan as the broker signed it (the PlanMsg's signed bytes; signing on only): a
    #: restarted broker takes back only a plan it can verify as its own
    plan_envelope: bytes | None = None
    stats: dict[str, Any] = Field(default_factory=dict)


class FaultMsg(_Msg):
    """Launcher -> broker: a process fault it applied, when (``t``) and to whom."""

    kind: Literal["fault"] = "fault"
    robot: str
    #: kill, stop, cont
    action: str
    #: seconds after planning started, by the launcher's clock
    at_s: float = 0.0


Message = Annotated[
    MissionMsg | ElitesMsg | ProgressMsg | ControlMsg | FinalMsg | ProposalMsg | AckMsg
    | PlanMsg | StateMsg | FaultMsg,
    Field(discriminator="kind"),
]
_ADAPTER: TypeAdapter[Any] = TypeAdapter(Message)
KINDS = ("mission", "elites", "progress", "control", "final", "proposal", "ack", "plan",
         "state", "fault")


class DecodeStats:
    """Why messages were dropped: ``too_large``, ``garbage``, ``version``, ``schema``,
    ``other_mission``, ``unexpected_kind`` (and ``filtered`` by a link filter).

    Decoding is strict (tests/test_fuzz.py feeds it random and mutated bytes): the version
    must be the integer 1, and every field must have its schema's type as msgpack carries it
    (an integer where a float is expected is the only conversion); anything else is a
    ``schema`` drop, never a coerced value."""

    def __init__(self) -> None:
        self.ok = 0
        self.dropped: Counter[str] = Counter()

    @property
    def total_dropped(self) -> int:
        return sum(self.dropped.values())

    def as_dict(self) -> dict[str, int]:
        return {"ok": self.ok, **dict(self.dropped)}


class Codec:
    """msgpack <-> pydantic, with a size limit and a mission id filter."""

    def __init__(self, mission_id: str | None, max_bytes: int = MAX_BYTES) -> None:
        self.mission_id = mission_id
        self.max_bytes = max_bytes
        self.stats = DecodeStats()

    def limit(self, kinds: tuple[str, ...] | None) -> int:
        """The size limit of a message of one of ``kinds`` (any kind: ``max_bytes``)."""
        if not kinds:
            return self.max_bytes
        return min(self.max_bytes, max(KIND_MAX_BYTES.get(k, self.max_bytes) for k in kinds))

    def encode(self, msg: BaseModel) -> bytes:
        data = msgpack.packb(msg.model_dump(mode="python"), use_bin_type=True)
        kind = getattr(msg, "kind", None)
        limit = self.limit((kind,) if isinstance(kind, str) else None)
        if len(data) > limit:
            raise ValueError(f"{type(msg).__name__} of {len(data)} bytes exceeds the "
                             f"{limit}-byte message limit")
        return bytes(data)

    def _drop(self, why: str, detail: str = "") -> None:
        self.stats.dropped[why] += 1
        log.debug("dropped a message (%s) %s", why, detail)

    def decode(self, payload: bytes, kinds: tuple[str, ...] | None = None) -> Any:
        """The message, or None (counted) when it is unusable."""
        if len(payload) > self.limit(kinds):
            self._drop("too_large", f"{len(payload)} bytes")
            return None
        try:
            raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as exc:  # msgpack raises many kinds; all mean garbage
            self._drop("garbage", repr(exc)[:100])
            return None
        if not isinstance(raw, dict):
            self._drop("garbage", "not a map")
            return None
        v = raw.get("v")
        if type(v) is not int or v != VERSION:  # not True, 1.0 or "1": the integer 1
            self._drop("version", f"v={v!r}"[:100])
            return None
        kind = raw.get("kind")
        if kinds is not None and kind not in kinds:
            self._drop("unexpected_kind", f"{kind!r}"[:100])
            return None
        if isinstance(kind, str) and len(payload) > self.limit((kind,)):
            self._drop("too_large", f"{len(payload)} bytes for {kind!r}"[:100])
            return None
        try:
            # strict: what a sender's encoder produces is taken as it is, nothing is guessed
            # ("7" is not a sequence number, 3.5 not a count, b"x" not a name, 1 not True)
            msg = _ADAPTER.validate_python(raw, strict=True)
        except ValidationError as exc:
            self._drop("schema", str(exc).splitlines()[0][:200])
            return None
        except Exception as exc:  # a validator tripping on odd input
            self._drop("schema", repr(exc)[:100])
            return None
        if self.mission_id is not None and msg.mission_id != self.mission_id:
            self._drop("other_mission", msg.mission_id)
            return None
        self.stats.ok += 1
        return msg


def mission_digest(mission: dict[str, Any], criteria_override: dict[str, float] | None) -> str:
    """A short fingerprint of what every process compiles: the mission and any override."""
    text = json.dumps({"mission": mission, "criteria": criteria_override}, sort_keys=True,
                      separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
