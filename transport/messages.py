"""Versioned message schemas (pydantic) and their msgpack codec.

Every message carries ``v`` (schema version), ``kind``, ``sender`` and ``mission_id``.
:class:`Codec` encodes a model to msgpack bytes and decodes bytes back, never raising into
the caller's loop: a payload over the size limit (checked before decoding), garbage, an
unknown kind or version, a schema violation, or a message for another mission is counted
in :class:`DecodeStats` and dropped (``decode`` returns None).

Genotypes travel as lists of action indices per robot (the mission is compiled identically
by every process; ``digest`` identifies the mission), the CBM weights by search state and
operator name (a receiver takes them only if they name exactly its own operators). The
plans of large missions are packed on the wire (``transport.compact``: one zlib stream per
message, put back before validation, so that the schema checks them as before).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import threading
import time
from collections import Counter
from typing import Annotated, Any, Literal

import msgpack
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    model_validator,
)

from . import compact
from .driver_msgs import DriveMsg, DriverEventMsg, DriverStateMsg, HeartbeatMsg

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
    "event": 16 * 1024,
    "exec": 16 * 1024,
    "amend": 256 * 1024,
    # the driver protocol (docs/robots.md): small, frequent, from outside the planner
    "drive": 16 * 1024,
    "driver_event": 4 * 1024,
    "driver_state": 4 * 1024,
    "heartbeat": 1024,
}
#: packed routes (``transport.compact``) inflate to at most this many times the kind's limit
UNPACKED_FACTOR = 4


#: bounds of what a message may hold (far above any mission mrplan plans: greenhouse setup
#: 4 has 3 robots and 67 actions), checked on decoding with the types below
MAX_ROBOTS = 1000
MAX_ACTIONS = 100_000
MAX_PLANS = 10_000
MAX_ID = 200
MAX_TEXT = 4000
#: a count or a sequence number: msgpack's signed 64-bit range, never negative
Count = Annotated[int, Field(ge=0, lt=2**63)]
#: a mission revision (one more per roster change)
Revision = Annotated[int, Field(ge=0, lt=2**31)]
#: a finite number (no NaN, no infinity)
Finite = Annotated[float, Field(allow_inf_nan=False)]
#: seconds, joules and the like: finite and not negative
Amount = Annotated[float, Field(ge=0, allow_inf_nan=False)]
#: an id (robot, action, mission)
Id = Annotated[str, Field(min_length=1, max_length=MAX_ID)]
#: free text for people (reasons, errors)
Text = Annotated[str, Field(max_length=MAX_TEXT)]
#: a robot's phase: the values of ``agents.phases.RobotPhase`` (transport imports no
#: project package; ``tests/unit/test_phase_change.py`` holds the two equal)
RobotPhaseName = Literal["waiting", "searching", "done", "final", "acked", "rejected",
                         "benched", "serving", "leaving", "error"]
#: the CBM weights by name: search state -> operator -> weight (not negative)
Weights = Annotated[dict[Annotated[str, Field(min_length=1, max_length=64)],
                         Annotated[dict[Annotated[str, Field(min_length=1, max_length=64)],
                                        Annotated[float, Field(ge=0, allow_inf_nan=False)]],
                                   Field(max_length=1000)]],
                    Field(max_length=8)]
#: a mission digest (:func:`mission_digest`: 16 hex digits; compared, never parsed)
Digest = Annotated[str, Field(min_length=1, max_length=64)]
#: a genotype: one route per robot, each a list of action indices
Routes = Annotated[list[Annotated[list[Annotated[int, Field(ge=0, lt=MAX_ACTIONS)]],
                                  Field(max_length=MAX_ACTIONS)]],
                   Field(max_length=MAX_ROBOTS)]
RobotIds = Annotated[list[Id], Field(max_length=MAX_ROBOTS)]
#: counts by reason (drops, refusals): a few dozen short reasons
Reasons = Annotated[dict[Annotated[str, Field(min_length=1, max_length=MAX_ID)], Count],
                    Field(max_length=100)]


def _not_nan(v: float) -> float:
    if math.isnan(v):
        raise ValueError("a score is a number, not NaN")
    return v


#: a score: finite, or +infinity (no plan yet)
Score = Annotated[float, Field(allow_inf_nan=True), AfterValidator(_not_nan)]


class _Msg(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    v: Literal[1] = 1
    sender: Id
    mission_id: Id
    seq: Count = 0
    #: sender's wall clock (time.time()) when the message was made
    t: Amount = Field(default_factory=time.time)
    #: the mission revision (roster) the message belongs to: 0 for the first roster, one
    #: more every time the broker publishes a new roster (a robot lost, back or joining)
    revision: Revision = 0


class Elite(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    routes: Routes
    makespan: Amount
    cost: Amount


Elites = Annotated[list[Elite], Field(max_length=MAX_PLANS)]


class SearchConfig(BaseModel):
    """The CBM agents' settings a mission may carry (``agents.search.cbm.CBMConfig``'s
    fields, each optional and bounded; no other key)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    population: Annotated[int, Field(ge=2, le=100_000)] | None = None
    sigma1: Amount | None = None
    sigma2: Amount | None = None
    rho: Annotated[float, Field(ge=0, le=1)] | None = None
    intensify_fail: Annotated[int, Field(ge=0, le=1_000_000)] | None = None
    elite: Annotated[int, Field(ge=0, le=MAX_PLANS)] | None = None
    archive: Annotated[int, Field(ge=1, le=MAX_PLANS)] | None = None
    tournament: Annotated[int, Field(ge=1, le=100_000)] | None = None
    explore: Annotated[float, Field(ge=0, le=1)] | None = None
    big: Annotated[int, Field(ge=0, le=MAX_ACTIONS)] | None = None

    def given(self) -> dict[str, Any]:
        """The settings that are set (the others keep CBMConfig's defaults)."""
        return self.model_dump(exclude_none=True)


#: stage 1's node alternatives of a mission (``agents.stage1wire``): one count per node,
#: then per task alternative its estimates and (child position, child alternative) pairs
MAX_NODES = 4 * MAX_ACTIONS
_Ints = Annotated[list[Annotated[int, Field(ge=0, lt=2**31)]], Field(max_length=8 * MAX_NODES)]


class Stage1(BaseModel):
    """The broker's stage 1 of a large mission, flat: ``counts[i]`` alternatives of node i
    (leaves' included, for the check); for each task alternative, in node order, four
    estimates (quality, duration, cost, score) in ``est``, its number of pairs in
    ``lengths`` and the pairs in ``pairs``. Checked whole by the robot before use."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    mu: Annotated[int, Field(ge=1, le=1_000)]
    counts: Annotated[list[Annotated[int, Field(ge=0, le=1_000)]], Field(max_length=MAX_NODES)]
    est: Annotated[list[Finite], Field(max_length=8 * MAX_NODES)]
    lengths: _Ints
    pairs: _Ints


class RepairSpec(BaseModel):
    """What makes a mission message a repair problem (``--execute``): the remainder of the
    plan in force, to be planned by the robots alive for revision ``plan_revision``."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    #: the broker's repair attempt (one more per repair problem sent)
    id: Count
    #: the plan revision being made
    plan_revision: Revision
    #: mission time of the snapshot the remainder is of
    at_s: Amount
    #: the plan in force repaired for the remainder (one genotype, shared by all), if any
    seed: Routes | None = None


class MissionMsg(_Msg):
    """Broker -> robots: what to plan and how (stage 1's output to check against); with
    ``repair``, the remainder of a plan being executed (on the ``repair`` key)."""

    kind: Literal["mission"] = "mission"
    #: the mission file's content: compiled (and so checked whole) by the robot
    mission: dict[str, Any]
    source: Text = ""
    criteria_override: Annotated[dict[Id, Amount], Field(max_length=16)] | None = None
    digest: Digest
    robots: RobotIds
    seed: Count
    mu: Annotated[int, Field(ge=1, le=1_000_000)]
    k: Annotated[int, Field(ge=0, le=1_000_000)]
    #: stage 1's root alternatives as sorted action ids, best first
    alternatives: Annotated[list[Annotated[list[Id], Field(max_length=MAX_ACTIONS)]],
                            Field(max_length=MAX_PLANS)]
    time_limit: Amount | None = None
    iterations: Count | None = None
    config: SearchConfig = Field(default_factory=SearchConfig)
    faults: Text | None = None
    repair: RepairSpec | None = None
    #: the first plan (``agents.search.greedy.first_plan``) of each of ``alternatives``, in
    #: their order, computed once by the broker for a large mission instead of by every
    #: robot; claims like any genotype: a robot checks each against its own stage 1 and
    #: evaluates it itself, and builds its own when they do not hold (``agents/robot/build``)
    first_plans: Elites = Field(default_factory=list)
    #: with a large mission, the relaxation's split as a plan (``agents.search.split``):
    #: a balanced start whatever stage 1's alternatives are; checked and evaluated by every
    #: robot like any genotype, and then not computed again by its agent
    split_plans: Annotated[list[Elite], Field(max_length=4)] = Field(default_factory=list)
    #: with a large mission, the broker's stage 1 (``agents.stage1wire``): a robot checks
    #: it against its own compile and takes it instead of running stage 1 again
    stage1: Stage1 | None = None


class ElitesMsg(_Msg):
    """Robot -> everyone: its best genotypes (claims, re-evaluated on receipt) and weights."""

    kind: Literal["elites"] = "elites"
    best_score: Score
    elites: Elites
    weights: Weights | None = None
    #: the repair (``RepairSpec.id``) these genotypes are of; None: the planning phase
    repair: Count | None = None


class ProgressMsg(_Msg):
    kind: Literal["progress"] = "progress"
    phase: RobotPhaseName
    best_makespan: Amount | None = None
    best_cost: Amount | None = None
    best_score: Finite | None = None
    iterations: Count = 0
    cycles: Count = 0
    evaluations: Count = 0
    accepted: Count = 0
    rejected: Count = 0
    msgs_in: Count = 0
    msgs_out: Count = 0
    bytes_in: Count = 0
    bytes_out: Count = 0
    dropped: Count = 0
    #: what this robot dropped, by reason, since it started (the codec's counters)
    drops: Reasons = Field(default_factory=dict)
    #: execution events it refused, by reason
    refused: Reasons = Field(default_factory=dict)
    elapsed_s: Amount = 0.0
    search_s: Amount = 0.0
    transport_s: Amount = 0.0
    receive_s: Amount = 0.0
    #: the process's CPU seconds so far (every thread, Zenoh's included): the console's
    #: CPU share of a robot is its rise over ``elapsed_s``'s
    cpu_s: Amount = 0.0
    error: Text | None = None


class ControlMsg(_Msg):
    kind: Literal["control"] = "control"
    #: stop: planning is over, send your archive; done: consensus is over, you may leave
    command: Literal["stop", "done"]
    #: the robots addressed (None: all)
    robots: RobotIds | None = None
    reason: Text = ""


class FinalMsg(_Msg):
    """Robot -> broker after "stop": its archive (the non-dominated plans) and its stats."""

    kind: Literal["final"] = "final"
    archive: Elites
    stats: dict[str, Any] = Field(default_factory=dict)
    #: the repair (``RepairSpec.id``) this archive is of; None: the planning phase
    repair: Count | None = None


class EntryMsg(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    action: Id
    start_s: Amount
    finish_s: Amount

    @model_validator(mode="after")
    def _finish_after_start(self) -> EntryMsg:
        if self.finish_s < self.start_s:
            raise ValueError("finish_s is before start_s")
        return self


class ProposalMsg(_Msg):
    """Broker -> robots: the plan picked from the merged archive, for each to acknowledge."""

    kind: Literal["proposal"] = "proposal"
    digest: Digest
    routes: Routes
    makespan: Amount
    cost: Amount
    schedules: Annotated[dict[Id, Annotated[list[EntryMsg], Field(max_length=MAX_ACTIONS)]],
                         Field(max_length=MAX_ROBOTS)]


class AckMsg(_Msg):
    kind: Literal["ack"] = "ack"
    proposal_seq: Count
    ok: bool
    reason: Text = ""


class PlanMsg(_Msg):
    """Broker -> robots after consensus and after every replan: the plan in force (the
    contract's JSON, checked whole by the robot against the mission: ``keep_plan``), for
    the robots to keep and hand back to a restarted broker."""

    kind: Literal["plan"] = "plan"
    plan_revision: Revision = 0
    plan: dict[str, Any]


class ActionRecord(BaseModel):
    """One action of the plan in force as a robot knows it while executing (``StateMsg``):
    who the plan gives it to, running or done, when."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    robot: Id
    status: Literal["running", "done"]
    start_s: Amount | None = None
    finish_s: Amount | None = None


class StateMsg(_Msg):
    """Robot -> a (restarted) broker, on its ``state/<robot_id>`` queryable: what it holds."""

    kind: Literal["state"] = "state"
    phase: RobotPhaseName
    #: digest and roster of the mission revision it plans for (None: no mission yet)
    digest: Digest | None = None
    robots: RobotIds = Field(default_factory=list)
    elites: Elites = Field(default_factory=list)
    archive: Elites = Field(default_factory=list)
    #: seconds of search since the search started (the broker's time limit counts them)
    search_s: Amount = 0.0
    #: the last proposal it acknowledged (its last consensus), if any
    proposal: ProposalMsg | None = None
    #: the last plan the broker gave it (PlanMsg), if any
    plan: dict[str, Any] | None = None
    plan_revision: Revision = 0
    #: that plan as the broker signed it (the PlanMsg's signed bytes; signing on only): a
    #: restarted broker takes back only a plan it can verify as its own
    plan_envelope: Annotated[bytes, Field(max_length=MAX_BYTES + 64 * 1024)] | None = None
    stats: dict[str, Any] = Field(default_factory=dict)
    #: executing (``--execute``): the actions of that plan it knows running or done
    execution: dict[Id, ActionRecord] = Field(default_factory=dict)


class FaultMsg(_Msg):
    """Launcher -> broker: a process fault it applied, when (``t``) and to whom."""

    kind: Literal["fault"] = "fault"
    robot: Id
    action: Literal["kill", "stop", "cont"]
    #: seconds after planning started, by the launcher's clock
    at_s: Amount = 0.0


class EventMsg(_Msg):
    """Robot -> everyone while executing (``--execute``): an action started, finished or
    failed at a mission time; ``ack``: the robot took plan revision ``plan_revision``."""

    kind: Literal["event"] = "event"
    event: Literal["started", "finished", "failed", "ack"]
    action: Annotated[str, Field(max_length=MAX_ID)] = ""
    #: seconds of mission time
    mission_t: Amount = 0.0
    #: the revision of the plan in force the robot executes
    plan_revision: Revision = 0
    #: ``failed``: why (its driver's reason: a refusal, a fault, a driver lost)
    reason: Text = ""
    #: ``finished``: when this attempt started (mission seconds), so that a receiver that
    #: lost the ``started`` takes both, the start checked as its own event would be
    started_t: Amount | None = None
    #: ``started``: the robot's action done before this one, with its start and finish, so
    #: that a receiver that lost that ``finished`` (the robot then looks busy) takes it first
    prev_action: Annotated[str, Field(max_length=MAX_ID)] = ""
    prev_started_t: Amount | None = None
    prev_finished_t: Amount | None = None


class ExecMsg(_Msg):
    """Broker -> robots while executing: ``hold`` (start nothing new but the actions of
    ``allow``: a revision is being made), ``go`` (revision ``plan_revision`` is in force), ``over`` (execution ended)."""

    kind: Literal["exec"] = "exec"
    command: Literal["hold", "go", "over"]
    plan_revision: Revision = 0
    reason: Text = ""
    #: ``hold``: the actions the robots may still start (a repair's frozen horizon)
    allow: Annotated[list[Id], Field(max_length=MAX_ACTIONS)] = Field(default_factory=list)


class AmendMsg(_Msg):
    """Operator -> broker while executing (``mrplan amend``, the console): tasks to add (a
    mission fragment: tree, actions, precedence, locations), a task to cancel, or a robot
    to take out of service."""

    kind: Literal["amend"] = "amend"
    request: Annotated[str, Field(min_length=1, max_length=100)]
    add: dict[str, Any] | None = None
    cancel: Id | None = None
    #: a robot the operator takes out of service (the console): lost for the execution
    out_of_service: Id | None = None


Message = Annotated[
    MissionMsg | ElitesMsg | ProgressMsg | ControlMsg | FinalMsg | ProposalMsg | AckMsg
    | PlanMsg | StateMsg | FaultMsg | EventMsg | ExecMsg | AmendMsg
    | DriveMsg | DriverEventMsg | DriverStateMsg | HeartbeatMsg,
    Field(discriminator="kind"),
]
_ADAPTER: TypeAdapter[Any] = TypeAdapter(Message)
KINDS = ("mission", "elites", "progress", "control", "final", "proposal", "ack", "plan",
         "state", "fault", "event", "exec", "amend", "drive", "driver_event", "driver_state",
         "heartbeat")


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
        #: inboxes count on their own threads while the loop decodes: counts must not be lost
        self._stats_lock = threading.Lock()

    def limit(self, kinds: tuple[str, ...] | None) -> int:
        """The size limit of a message of one of ``kinds`` (any kind: ``max_bytes``)."""
        if not kinds:
            return self.max_bytes
        return min(self.max_bytes, max(KIND_MAX_BYTES.get(k, self.max_bytes) for k in kinds))

    def encode(self, msg: BaseModel) -> bytes:
        kind = getattr(msg, "kind", None)
        data = msgpack.packb(compact.pack(kind, msg.model_dump(mode="python")),
                             use_bin_type=True)
        limit = self.limit((kind,) if isinstance(kind, str) else None)
        if len(data) > limit:
            raise ValueError(f"{type(msg).__name__} of {len(data)} bytes exceeds the "
                             f"{limit}-byte message limit")
        return bytes(data)

    def _drop(self, why: str, detail: str = "") -> None:
        with self._stats_lock:
            self.stats.dropped[why] += 1
        log.debug("dropped a message (%s) %s", why, detail)

    def _count_ok(self, n: int = 1) -> None:
        with self._stats_lock:
            self.stats.ok += n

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
        try:  # packed routes (large plans) back in their plans, inflated up to a bound
            raw = compact.unpack(kind, raw, UNPACKED_FACTOR * self.limit(
                (kind,) if isinstance(kind, str) else None))
        except compact.PackError as exc:
            self._drop("schema", str(exc)[:200])
            return None
        try:
            # strict: what a sender's encoder produces is taken as it is, nothing is guessed
            # ("7" is not a sequence number, 3.5 not a count, b"x" not a name, 1 not True)
            msg = _ADAPTER.validate_python(raw, strict=True)
        except ValidationError as exc:
            self._drop("schema", "; ".join(_problems(exc))[:1000])
            return None
        except Exception as exc:  # a validator tripping on odd input
            self._drop("schema", repr(exc)[:100])
            return None
        if self.mission_id is not None and msg.mission_id != self.mission_id:
            self._drop("other_mission", msg.mission_id)
            return None
        self._count_ok()
        return msg


def _problems(exc: ValidationError) -> list[str]:
    """Every problem of a message, its place named: ``progress.iterations: ...``."""
    return [f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:50]]


def schema_problems(raw: Any) -> list[str]:
    """What is wrong with a decoded msgpack map as a message (empty: nothing), each problem
    with its place (the kind, then the field): what ``Codec.decode`` logs when it drops a
    ``schema`` message."""
    try:
        _ADAPTER.validate_python(raw, strict=True)
    except ValidationError as exc:
        return _problems(exc)
    return []


def mission_digest(mission: dict[str, Any], criteria_override: dict[str, float] | None) -> str:
    """A short fingerprint of what every process compiles: the mission and any override."""
    text = json.dumps({"mission": mission, "criteria": criteria_override}, sort_keys=True,
                      separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
