"""Job shops and flexible job shops as mrplan missions.

Each machine becomes a robot of its own type that never moves (speed 0, every machine at
one location, ``shop``); each operation an action that only its machines can do, with
their durations (cost 0); each job an AND task whose operations are chained by
precedence pairs; the root is an AND over the jobs. The criteria are makespan only
(``makespan: 1, cost: 0``), so the plan's makespan is the job shop's makespan.

Formats read (see ``scenarios/data/README.md``):

* flexible job shop (Brandimarte, FJSPLIB): ``jobs machines [avg]``, then one line per job:
  the number of operations, then per operation ``k`` followed by ``k`` pairs
  ``machine duration``. Machines are numbered from 1 in FJSPLIB and from 0 in the copy
  shipped here; :func:`parse_fjsp` tells them apart (see ``base``).
* classic job shop (OR-Library): ``jobs machines``, then one line per job with ``machines``
  pairs ``machine duration`` (machines from 0), in the job's order. Lines before the
  header that are not integers (names, ``+++``, ``#`` comments) are skipped; a file of
  several instances (OR-Library's ``jobshop1.txt``) gives its first, or the one named
  ``instance NAME`` with ``PATH#NAME``.
* classic job shop (Taillard): a header whose first two integers are ``jobs machines``
  (Taillard's own files add seeds and bounds, after a ``Nb of jobs, ...`` line), then
  ``jobs`` rows of processing times and ``jobs`` rows of machines (numbered from 1; a
  machine 0 means the file counts from 0), each block optionally after a label line
  (``processing times :``, ``machines :``).

Action ids are ``j<job>.o<op>``, task ids ``j<job>``, robot ids ``m<machine>``, all
counted from 0 and machines as numbered in the file (a 1-based file is shifted to 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .parsing import content_lines, count, instance_path, numbers, plain

DATA = Path(__file__).resolve().parent / "data"
FJSP_DIR = DATA / "fjsp" / "brandimarte"
JOBSHOP_DIR = DATA / "jobshop"

#: Best known makespans of Brandimarte's instances (Naderi et al. 2023, as collected in
#: PyJobShop/Experiments; see data/README.md).
BRANDIMARTE_BEST = {
    "mk01": 40, "mk02": 26, "mk03": 204, "mk04": 60, "mk05": 172,
    "mk06": 57, "mk07": 139, "mk08": 523, "mk09": 307, "mk10": 195,
}
#: Proved optima of the classic job shops shipped here (OR-Library; job_shop_lib's metadata).
JOBSHOP_OPTIMA = {"ft06": 55, "la01": 666, "ft10": 930}

LOCATION = "shop"


@dataclass
class ShopInstance:
    """jobs[j][o] = list of (machine, duration) able to do operation o of job j."""

    name: str
    n_machines: int
    jobs: list[list[list[tuple[int, float]]]]

    @property
    def n_jobs(self) -> int:
        return len(self.jobs)

    @property
    def n_operations(self) -> int:
        return sum(len(j) for j in self.jobs)


def parse_fjsp(text: str, name: str = "fjsp", base: int | None = None) -> ShopInstance:
    """Parse the flexible job-shop text format.

    ``base`` is the number of the first machine: 0 or 1; None guesses it (0 if a machine 0
    appears, else 1, the FJSPLIB convention).
    """
    lines = content_lines(text)
    if not lines:
        raise ValueError(f"{name}: empty file")
    head = numbers(lines[0], f"{name} line 1")
    if len(head) < 2:
        raise ValueError(f"{name} line 1: expected `jobs machines [average]`")
    n_jobs, n_mach = count(head[0], f"{name} line 1"), count(head[1], f"{name} line 1")
    if len(lines) - 1 < n_jobs:
        raise ValueError(f"{name}: {n_jobs} jobs announced, {len(lines) - 1} job lines found")
    raw: list[list[list[tuple[int, float]]]] = []
    for j in range(n_jobs):
        where = f"{name} line {j + 2} (job {j})"
        nums = numbers(lines[j + 1], where)
        if not nums:
            raise ValueError(f"{where}: empty")
        n_ops = count(nums[0], where)
        pos = 1
        ops: list[list[tuple[int, float]]] = []
        for o in range(n_ops):
            if pos >= len(nums):
                raise ValueError(f"{where}: operation {o} is missing")
            k = count(nums[pos], where)
            pos += 1
            if k == 0:
                raise ValueError(f"{where}: operation {o} has no machine")
            if pos + 2 * k > len(nums):
                raise ValueError(f"{where}: operation {o} lists fewer than {k} machines")
            alts = [(count(nums[pos + 2 * i], where), nums[pos + 2 * i + 1]) for i in range(k)]
            pos += 2 * k
            for _, d in alts:
                if d < 0:
                    raise ValueError(f"{where}: operation {o} has a negative duration")
            ops.append(alts)
        if pos != len(nums):
            raise ValueError(f"{where}: {len(nums) - pos} numbers left after {n_ops} operations")
        raw.append(ops)
    machines = [m for ops in raw for alts in ops for m, _ in alts]
    if base is None:
        base = 0 if 0 in machines else 1
    if base not in (0, 1):
        raise ValueError(f"{name}: machine numbering starts at 0 or 1, not {base}")
    jobs: list[list[list[tuple[int, float]]]] = []
    for j, ops in enumerate(raw):
        new_ops = []
        for o, alts in enumerate(ops):
            best: dict[int, float] = {}
            for m, d in alts:
                m0 = m - base
                if not 0 <= m0 < n_mach:
                    raise ValueError(
                        f"{name}: job {j} operation {o}: machine {m} outside "
                        f"{base}..{n_mach - 1 + base}"
                    )
                best[m0] = min(d, best.get(m0, d))
            new_ops.append(sorted(best.items()))
        jobs.append(new_ops)
    return ShopInstance(name, n_mach, jobs)


def parse_jobshop(text: str, name: str = "jobshop", instance: str | None = None) -> ShopInstance:
    """Parse a classic job shop: OR-Library pairs or Taillard's two blocks (module doc).

    ``instance`` picks the instance after an ``instance NAME`` line of a file of several."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if instance is not None:
        at = [i for i, ln in enumerate(lines) if ln.split() == ["instance", instance]]
        if not at:
            raise ValueError(f"{name}: no `instance {instance}` line")
        lines = lines[at[0] + 1:]
    start = None
    for i, ln in enumerate(lines):
        toks = ln.split()
        if len(toks) >= 2 and all(t.isdigit() for t in toks):
            start = i
            break
    if start is None:
        raise ValueError(f"{name}: no `jobs machines` header line")
    n_jobs, n_mach = (int(t) for t in lines[start].split()[:2])
    rest = [ln for ln in lines[start + 1:] if not ln.lstrip().startswith("#")]
    body = [ln for ln in rest if not any(c.isalpha() for c in ln)]
    labelled = any("times" in ln.lower() for ln in rest[:1])
    if labelled or (body and len(body[0].split()) == n_mach):
        return _taillard(body, n_jobs, n_mach, name)
    if len(body) < n_jobs:
        raise ValueError(f"{name}: {n_jobs} jobs announced, {len(body)} job lines found")
    jobs: list[list[list[tuple[int, float]]]] = []
    for j in range(n_jobs):
        where = f"{name} job {j}"
        nums = numbers(body[j], where)
        if len(nums) != 2 * n_mach:
            raise ValueError(f"{where}: expected {2 * n_mach} numbers, got {len(nums)}")
        ops = []
        for o in range(n_mach):
            m, d = count(nums[2 * o], where), nums[2 * o + 1]
            if m >= n_mach:
                raise ValueError(f"{where}: machine {m} outside 0..{n_mach - 1}")
            if d < 0:
                raise ValueError(f"{where}: operation {o} has a negative duration")
            ops.append([(m, d)])
        jobs.append(ops)
    return ShopInstance(name, n_mach, jobs)


def _taillard(rows: list[str], n_jobs: int, n_mach: int, name: str) -> ShopInstance:
    """Taillard's layout: ``n_jobs`` rows of times, then ``n_jobs`` rows of machines."""
    if len(rows) < 2 * n_jobs:
        raise ValueError(f"{name}: Taillard layout: {2 * n_jobs} rows expected ({n_jobs} of "
                         f"times, {n_jobs} of machines), {len(rows)} found")
    times: list[list[float]] = []
    machines: list[list[float]] = []
    for j in range(n_jobs):
        for block, row, what in ((times, j, "times"), (machines, n_jobs + j, "machines")):
            nums = numbers(rows[row], f"{name} {what} of job {j}")
            if len(nums) != n_mach:
                raise ValueError(f"{name} {what} of job {j}: expected {n_mach} numbers, "
                                 f"got {len(nums)}")
            block.append(nums)
    used = [count(m, f"{name} machines") for row in machines for m in row]
    base = 0 if 0 in used else 1
    jobs: list[list[list[tuple[int, float]]]] = []
    for j in range(n_jobs):
        ops = []
        for o, (m, d) in enumerate(zip(machines[j], times[j])):
            if not base <= m <= n_mach - 1 + base:
                raise ValueError(f"{name} job {j}: machine {m:g} outside "
                                 f"{base}..{n_mach - 1 + base}")
            if d < 0:
                raise ValueError(f"{name} job {j}: operation {o} has a negative duration")
            ops.append([(int(m) - base, d)])
        jobs.append(ops)
    return ShopInstance(name, n_mach, jobs)


def shop_mission(inst: ShopInstance, best: float | None = None, kind: str = "fjsp") -> dict[str, Any]:
    """The mission of a (flexible) job shop: static machines, chained operations."""
    robots = [
        {"id": f"m{m}", "type": f"m{m}", "start": LOCATION, "speed_mps": 0, "power_w": 0}
        for m in range(inst.n_machines)
    ]
    actions: list[dict[str, Any]] = []
    jobs_tree: list[dict[str, Any]] = []
    precedence: list[list[str]] = []
    for j, ops in enumerate(inst.jobs):
        ids = [f"j{j}.o{o}" for o in range(len(ops))]
        for aid, alts in zip(ids, ops):
            actions.append({
                "id": aid,
                "at": LOCATION,
                "by": {f"m{m}": {"duration_s": plain(d), "cost_kj": 0} for m, d in alts},
            })
        precedence.extend([a, b] for a, b in zip(ids, ids[1:]))
        if ids:
            jobs_tree.append({"id": f"j{j}", "q": "AND", "children": [{"action": a} for a in ids]})
    if not jobs_tree:
        raise ValueError(f"{inst.name}: no operations")
    used = {m for ops in inst.jobs for alts in ops for m, _ in alts}
    # a machine nobody uses is still a robot: harmless, and it keeps machine ids stable
    notes = (
        f"{'flexible ' if kind == 'fjsp' else ''}job shop {inst.name}: {inst.n_jobs} jobs, "
        f"{inst.n_operations} operations, {inst.n_machines} machines "
        f"({len(used)} used); each machine a robot that never moves, each job an AND task "
        "whose operations are chained by precedence; makespan is the objective"
        + (f"; best known makespan {plain(best)}" if best is not None else "")
    )
    mission: dict[str, Any] = {
        "name": f"{kind}-{inst.name}",
        "robots": robots,
        "locations": {LOCATION: [0, 0]},
        "tree": {"id": inst.name, "q": "AND", "children": jobs_tree},
        "actions": actions,
        "criteria": {"makespan": 1, "cost": 0},
        "precedence": precedence,
        "notes": notes,
    }
    if best is not None:
        mission["best_known"] = {"makespan_s": plain(best)}
    return mission


def best_known(name: str | Path) -> int | None:
    """Optimum (classic) or best known makespan (Brandimarte) of an instance, else None."""
    key = Path(str(name)).stem.lower()
    if key in JOBSHOP_OPTIMA:
        return JOBSHOP_OPTIMA[key]
    return BRANDIMARTE_BEST.get(key)


def load_fjsp(path: str | Path, base: int | None = None) -> dict[str, Any]:
    """The mission of a flexible job-shop file (``.fjs``, any name), or of a shipped
    instance name (``mk01``)."""
    p = instance_path(path, FJSP_DIR, ".txt")
    inst = parse_fjsp(p.read_text(), p.stem, base)
    return shop_mission(inst, best_known(p.stem), "fjsp")


def load_jobshop(name_or_path: str | Path) -> tuple[dict[str, Any], int | None]:
    """(mission, optimum) of a classic job shop: a shipped name (``ft06``), an OR-Library or
    Taillard file, or ``FILE#NAME`` for one instance of a file of several."""
    text = str(name_or_path)
    instance = None
    if "#" in text and not Path(text).is_file():
        text, _, instance = text.rpartition("#")
    p = instance_path(text, JOBSHOP_DIR, ".txt")
    name = instance or p.stem
    inst = parse_jobshop(p.read_text(), name, instance)
    opt = best_known(name)
    return shop_mission(inst, opt, "jobshop"), opt


def shipped_fjsp() -> list[str]:
    return sorted(p.stem for p in FJSP_DIR.glob("*.txt"))


def shipped_jobshops() -> list[str]:
    return sorted(p.stem for p in JOBSHOP_DIR.glob("*.txt"))


def resolve_name(name: str) -> tuple[dict[str, Any], str]:
    """``jobshop:ft06`` / ``fjsp:mk01`` (or ``KIND:PATH``) -> (mission, source label)."""
    from mission.errors import Issue, MissionError

    kind, _, rest = name.partition(":")
    if not rest:
        raise MissionError([Issue(name, f"expected {kind}:NAME or {kind}:FILE")])
    try:
        if kind == "jobshop":
            mission, _ = load_jobshop(rest)
        elif kind == "fjsp":
            mission = load_fjsp(rest)
        else:
            raise ValueError(f"not a job-shop scenario kind: {kind!r}")
    except (ValueError, OSError) as exc:
        raise MissionError([Issue(name, str(exc))]) from None
    return mission, name
