"""The contract's ``--faults`` grammar, and the link filter in every receive path.

``kill:ROBOT@T``, ``stop:ROBOT@T1-T2``, ``drop:P``, ``delay:S``, ``partition:A+B|C@T1-T2``,
``corrupt:P``, comma-separated; times are seconds after planning starts, or, written
``@mT`` (``kill:ROBOT@m300``, ``stop:ROBOT@m300-600``), seconds of mission time of the
execution (``--execute``). Execution faults, applied by the robot that runs the action:
``late:ROBOT:ACTION+S`` (the action takes S mission seconds longer), ``slow:ROBOT*F`` (every
action of the robot takes F times its duration), ``fail:ROBOT:ACTION`` (its first attempt
fails at its end and it is done again). ``lose:TO:WHAT[*N]`` (a link fault): process ``TO``
(a robot, or ``broker``) never receives the first ``N`` (default 1; ``all``: every one)
messages of a kind (``control``, ``plan``, ``exec``, ...) or of a command (``done``,
``stop``, ``hold``, ``go``, ``over``): the one lost message that a phase change must survive
(``lose:ugv-1:done``). :func:`parse_faults`
checks a spec and names every bad item (a partition's group may name ``broker`` too). Process faults (kill, stop) are the launcher's
business; link faults (drop, delay, partition, corrupt) are applied by a :class:`LinkFilter`
on the receiving side, keyed by the sender id that every message carries in its attachment.
The filter is seeded and, with no faults, passes everything through untouched.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import get_args

from .errors import Issue, TransportError
from .messages import KINDS, ControlMsg, ExecMsg

#: the broker's sender id: it may be named in a partition's group
BROKER = "broker"


@dataclass(frozen=True)
class Kill:
    robot: str
    at: float
    #: the time is mission time of the execution (``@mT``), not the planning clock
    mission: bool = False


@dataclass(frozen=True)
class Stop:
    robot: str
    start: float
    end: float
    mission: bool = False


@dataclass(frozen=True)
class Late:
    """``late:ROBOT:ACTION+S``: the action takes ``by`` mission seconds longer."""

    robot: str
    action: str
    by: float


@dataclass(frozen=True)
class Slow:
    """``slow:ROBOT*F``: every action of the robot takes ``factor`` times its duration."""

    robot: str
    factor: float


@dataclass(frozen=True)
class Fail:
    """``fail:ROBOT:ACTION``: the first attempt fails at its end; the action is done again."""

    robot: str
    action: str


#: what ``lose`` may name: the message kinds and the control and exec commands (read from
#: the messages, so that a new one can be lost at once)
LOSABLE_KINDS: tuple[str, ...] = KINDS
LOSABLE_COMMANDS: tuple[str, ...] = tuple(
    c for m in (ControlMsg, ExecMsg) for c in get_args(m.model_fields["command"].annotation))


@dataclass(frozen=True)
class Lose:
    """``lose:TO:WHAT[*N]``: ``to`` never receives the first ``count`` messages of kind or
    command ``what`` (``count`` None: every one)."""

    to: str
    what: str
    count: int | None = 1

    def matches(self, me: str, kind: str, command: str | None) -> bool:
        return me == self.to and self.what in (kind, command)


@dataclass(frozen=True)
class Partition:
    groups: tuple[frozenset[str], ...]
    start: float
    end: float

    def separates(self, a: str, b: str) -> bool:
        ga = next((i for i, g in enumerate(self.groups) if a in g), None)
        gb = next((i for i, g in enumerate(self.groups) if b in g), None)
        return ga is not None and gb is not None and ga != gb


@dataclass
class FaultPlan:
    kills: list[Kill] = field(default_factory=list)
    stops: list[Stop] = field(default_factory=list)
    partitions: list[Partition] = field(default_factory=list)
    drop: float = 0.0
    delay: float = 0.0
    corrupt: float = 0.0
    late: list[Late] = field(default_factory=list)
    slow: list[Slow] = field(default_factory=list)
    fail: list[Fail] = field(default_factory=list)
    lose: list[Lose] = field(default_factory=list)
    spec: str = ""

    @property
    def has_link_faults(self) -> bool:
        return bool(self.partitions or self.lose) or self.drop > 0 or self.delay > 0 \
            or self.corrupt > 0

    @property
    def robots(self) -> set[str]:
        out = {k.robot for k in self.kills} | {s.robot for s in self.stops}
        out |= self.execution_robots
        for p in self.partitions:
            for g in p.groups:
                out |= g
        return out

    def __bool__(self) -> bool:
        return bool(self.kills or self.stops or self.has_link_faults or self.has_execution_faults)

    @property
    def execution_robots(self) -> set[str]:
        return ({x.robot for x in self.late} | {x.robot for x in self.slow}
                | {x.robot for x in self.fail})

    @property
    def has_execution_faults(self) -> bool:
        return bool(self.late or self.slow or self.fail)

    def describe(self) -> dict[str, object]:
        """The plan as plain data (for a run's stats)."""
        return {
            "kill": [{"robot": k.robot, "at_s": k.at, **({"clock": "mission"} if k.mission else {})}
                     for k in self.kills],
            "stop": [{"robot": s.robot, "from_s": s.start, "to_s": s.end,
                      **({"clock": "mission"} if s.mission else {})} for s in self.stops],
            "partition": [{"groups": [sorted(g) for g in p.groups], "from_s": p.start,
                           "to_s": p.end} for p in self.partitions],
            "drop": self.drop, "delay": self.delay, "corrupt": self.corrupt,
            **({"lose": [{"to": x.to, "what": x.what, "count": x.count} for x in self.lose]}
               if self.lose else {}),
            **({"late": [{"robot": x.robot, "action": x.action, "by_s": x.by}
                         for x in self.late],
                "slow": [{"robot": x.robot, "factor": x.factor} for x in self.slow],
                "fail": [{"robot": x.robot, "action": x.action} for x in self.fail]}
               if self.has_execution_faults else {}),
        }


def _num(text: str, what: str, issues: list[Issue], item: str) -> float:
    try:
        x = float(text)
    except ValueError:
        issues.append(Issue("--faults", f"{item!r}: {what} {text!r} is not a number"))
        return math.nan
    if not math.isfinite(x) or x < 0:
        issues.append(Issue("--faults", f"{item!r}: {what} must be finite and >= 0"))
        return math.nan
    return x


def _clock(text: str) -> tuple[str, bool]:
    """``mT``: mission time of the execution; ``T``: the planning clock."""
    return (text[1:], True) if text.startswith("m") else (text, False)


def _interval(text: str, issues: list[Issue], item: str) -> tuple[float, float]:
    a, sep, b = text.partition("-")
    b = b[1:] if b.startswith("m") else b
    if not sep:
        issues.append(Issue("--faults", f"{item!r}: expected an interval T1-T2 after '@'"))
        return math.nan, math.nan
    t1, t2 = _num(a, "start", issues, item), _num(b, "end", issues, item)
    if t1 == t1 and t2 == t2 and t2 <= t1:
        issues.append(Issue("--faults", f"{item!r}: the interval ends before it starts"))
    return t1, t2


def parse_faults(spec: str | None, robots: Iterable[str] | None = None) -> FaultPlan:
    """Parse a ``--faults`` spec; with ``robots``, every robot named must be one of them."""
    plan = FaultPlan(spec=spec or "")
    if not spec or not spec.strip():
        return plan
    issues: list[Issue] = []
    for raw in spec.split(","):
        item = raw.strip()
        kind, sep, rest = item.partition(":")
        if not item:
            issues.append(Issue("--faults", "empty item (two commas in a row?)"))
            continue
        if not sep or not rest:
            issues.append(Issue("--faults", f"{item!r}: expected KIND:ARGS (kill:ROBOT@T, "
                                "stop:ROBOT@T1-T2, drop:P, delay:S, partition:A+B|C@T1-T2, "
                                "corrupt:P, late:ROBOT:ACTION+S, slow:ROBOT*F, "
                                "fail:ROBOT:ACTION, lose:TO:WHAT[*N])"))
            continue
        if kind == "kill":
            robot, at_sep, t = rest.partition("@")
            if not at_sep or not robot:
                issues.append(Issue("--faults", f"{item!r}: expected kill:ROBOT@T"))
                continue
            t, on_mission = _clock(t)
            plan.kills.append(Kill(robot, _num(t, "time", issues, item), on_mission))
        elif kind == "stop":
            robot, at_sep, t = rest.partition("@")
            if not at_sep or not robot:
                issues.append(Issue("--faults", f"{item!r}: expected stop:ROBOT@T1-T2"))
                continue
            t, on_mission = _clock(t)
            plan.stops.append(Stop(robot, *_interval(t, issues, item), mission=on_mission))
        elif kind in ("drop", "corrupt"):
            p = _num(rest, "fraction", issues, item)
            if p == p and p > 1:
                issues.append(Issue("--faults", f"{item!r}: a fraction lies in [0, 1]"))
            setattr(plan, kind, p)
        elif kind == "delay":
            plan.delay = _num(rest, "delay", issues, item)
        elif kind == "partition":
            _partition(plan, rest, issues, item)
        elif kind in ("late", "slow", "fail"):
            _execution_fault(plan, kind, rest, issues, item)
        elif kind == "lose":
            _lose(plan, rest, issues, item)
        else:
            issues.append(Issue("--faults", f"{item!r}: unknown fault kind {kind!r} (kill, "
                                "stop, drop, delay, partition, corrupt, late, slow, fail, "
                                "lose)"))
    if robots is not None:
        _known_robots(plan, set(robots), issues)
    if issues:
        raise TransportError(issues)
    return plan


def _partition(plan: FaultPlan, rest: str, issues: list[Issue], item: str) -> None:
    """``partition:A+B|C@T1-T2``."""
    groups_text, at_sep, t = rest.partition("@")
    if not at_sep:
        issues.append(Issue("--faults", f"{item!r}: expected partition:A+B|C@T1-T2"))
        return
    groups = tuple(frozenset(x for x in g.split("+") if x) for g in groups_text.split("|"))
    if len(groups) < 2 or any(not g for g in groups):
        issues.append(Issue("--faults", f"{item!r}: a partition needs two or more "
                            "non-empty groups separated by '|'"))
        return
    seen: set[str] = set()
    for g in groups:
        if seen & g:
            issues.append(Issue("--faults", f"{item!r}: {sorted(seen & g)} in two groups"))
        seen |= g
    plan.partitions.append(Partition(groups, *_interval(t, issues, item)))


def _known_robots(plan: FaultPlan, known: set[str], issues: list[Issue]) -> None:
    """Every robot the faults name is one of ``known`` (the broker may sit in a partition's
    group and be lost messages to)."""
    named = {k.robot for k in plan.kills} | {s.robot for s in plan.stops}
    named |= plan.execution_robots
    named |= {x.to for x in plan.lose} - {BROKER}
    for part in plan.partitions:
        for g in part.groups:
            named |= g - {BROKER}
    for r in sorted(named - known):
        issues.append(Issue("--faults", f"{r!r} is not a robot of the mission "
                            f"({', '.join(sorted(known))})"))


def _lose(plan: FaultPlan, rest: str, issues: list[Issue], item: str) -> None:
    """``lose:TO:WHAT[*N]``."""
    to, sep, what = rest.partition(":")
    what, star, n = what.partition("*")
    if not sep or not to or not what:
        issues.append(Issue("--faults", f"{item!r}: expected lose:TO:WHAT[*N]"))
        return
    if what not in LOSABLE_KINDS + LOSABLE_COMMANDS:
        issues.append(Issue("--faults", f"{item!r}: {what!r} is neither a message kind "
                            f"({', '.join(LOSABLE_KINDS)}) nor a command "
                            f"({', '.join(LOSABLE_COMMANDS)})"))
        return
    count: int | None = 1
    if star:
        if n == "all":
            count = None
        elif n.isdigit() and int(n) >= 1:
            count = int(n)
        else:
            issues.append(Issue("--faults", f"{item!r}: N is a whole number >= 1 or 'all'"))
            return
    plan.lose.append(Lose(to, what, count))


def _execution_fault(plan: FaultPlan, kind: str, rest: str, issues: list[Issue],
                     item: str) -> None:
    """``late:ROBOT:ACTION+S``, ``slow:ROBOT*F``, ``fail:ROBOT:ACTION``."""
    if kind == "slow":
        robot, sep, f = rest.partition("*")
        factor = _num(f, "factor", issues, item) if sep and robot else math.nan
        if not sep or not robot:
            issues.append(Issue("--faults", f"{item!r}: expected slow:ROBOT*F"))
        elif factor == factor and factor <= 0:
            issues.append(Issue("--faults", f"{item!r}: a factor must be > 0"))
        else:
            plan.slow.append(Slow(robot, factor))
        return
    robot, sep, action = rest.partition(":")
    if kind == "fail":
        if not sep or not robot or not action:
            issues.append(Issue("--faults", f"{item!r}: expected fail:ROBOT:ACTION"))
        else:
            plan.fail.append(Fail(robot, action))
        return
    action, plus, by = action.rpartition("+")
    if not sep or not robot or not plus or not action:
        issues.append(Issue("--faults", f"{item!r}: expected late:ROBOT:ACTION+S"))
        return
    plan.late.append(Late(robot, action, _num(by, "delay", issues, item)))


class LinkFilter:
    """Applies the link faults of a plan to what one process receives.

    ``process(sender, payload, channel, key)`` returns the (sender, payload, key) triples to
    deliver now: the message itself (maybe garbled), nothing (dropped, partitioned or
    delayed), plus any delayed message of that channel (one per subscriber) whose time has
    come, with the key it came on (a receiver screens it by that key, not the one of the
    message that released it). Times count from :meth:`start` (planning start); before it,
    nothing is filtered.
    """

    def __init__(self, me: str, plan: FaultPlan | None = None, seed: int = 0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.me = me
        self.plan = plan or FaultPlan()
        self.rng = random.Random(seed)
        self.clock = clock
        self.t0: float | None = None
        #: delayed messages per channel (each inbox drains its own)
        self._held: dict[str, list[tuple[float, int, str, bytes, str]]] = {}
        self._n = itertools.count()
        self.dropped = 0
        self.delayed = 0
        self.corrupted = 0
        self.partitioned = 0
        #: messages lost by ``lose`` faults: per fault, how many so far
        self._lost = [0] * len(self.plan.lose)

    @property
    def active(self) -> bool:
        return self.plan.has_link_faults

    def start(self, t0: float | None = None) -> None:
        self.t0 = self.clock() if t0 is None else t0

    def elapsed(self) -> float | None:
        return None if self.t0 is None else self.clock() - self.t0

    def process(self, sender: str, payload: bytes, channel: str = "",
                key: str = "") -> list[tuple[str, bytes, str]]:
        if not self.active:
            return [(sender, payload, key)]
        now = self.elapsed()
        out = self.due(channel)
        if now is None or sender == self.me:
            out.append((sender, payload, key))
            return out
        p = self.plan
        if any(pt.start <= now < pt.end and pt.separates(self.me, sender) for pt in p.partitions):
            self.partitioned += 1
            return out
        if p.drop > 0 and self.rng.random() < p.drop:
            self.dropped += 1
            return out
        if p.corrupt > 0 and self.rng.random() < p.corrupt:
            payload = self._garble(payload)
            self.corrupted += 1
        if p.delay > 0:
            heapq.heappush(self._held.setdefault(channel, []),
                           (self.clock() + p.delay, next(self._n), sender, payload, key))
            self.delayed += 1
            return out
        out.append((sender, payload, key))
        return out

    def loses(self, msg: object) -> bool:
        """Whether a decoded message is lost by a ``lose`` fault (counted): the first
        ``count`` of its kind or command that reach this process."""
        if not self.plan.lose:
            return False
        kind = str(getattr(msg, "kind", ""))
        command = getattr(msg, "command", None)
        for i, x in enumerate(self.plan.lose):
            if x.matches(self.me, kind, command) and (x.count is None or self._lost[i] < x.count):
                self._lost[i] += 1
                return True
        return False

    def due(self, channel: str = "") -> list[tuple[str, bytes, str]]:
        """Delayed messages of ``channel`` whose time has come (sender, payload, key)."""
        out: list[tuple[str, bytes, str]] = []
        held = self._held.get(channel)
        now = self.clock()
        while held and held[0][0] <= now:
            _, _, s, pl, k = heapq.heappop(held)
            out.append((s, pl, k))
        return out

    def _garble(self, payload: bytes) -> bytes:
        if not payload:
            return payload
        b = bytearray(payload)
        for _ in range(max(1, len(b) // 64)):
            i = self.rng.randrange(len(b))
            b[i] ^= 1 << self.rng.randrange(8)
        return bytes(b)

    def stats(self) -> dict[str, int]:
        return {"dropped": self.dropped, "delayed": self.delayed, "corrupted": self.corrupted,
                "partitioned": self.partitioned, "lost": sum(self._lost)}
