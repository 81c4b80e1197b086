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
  header that are not two integers (names, ``+++``, ``#`` comments) are skipped.

Action ids are ``j<job>.o<op>``, task ids ``j<job>``, robot ids ``m<machine>``, all
counted from 0 and machines as numbered in the file (a 1-based file is shifted to 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def _numbers(text: str, where: str) -> list[float]:
    out: list[float] = []
    for tok in text.split():
        try:
            v = float(tok)
        except ValueError:
            raise ValueError(f"{where}: {tok!r} is not a number") from None
        out.append(v)
    return out


def _int(v: float, where: str) -> int:
    if v != int(v) or v < 0:
        raise ValueError(f"{where}: expected a non-negative integer, got {v:g}")
    return int(v)


def _content_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def parse_fjsp(text: str, name: str = "fjsp", base: int | None = None) -> ShopInstance:
    """Parse the flexible job-shop text format.

    ``base`` is the number of the first machine: 0 or 1; None guesses it (0 if a machine 0
    appears, else 1, the FJSPLIB convention).
    """
    lines = _content_lines(text)
    if not lines:
        raise ValueError(f"{name}: empty file")
    head = _numbers(lines[0], f"{name} line 1")
    if len(head) < 2:
        raise ValueError(f"{name} line 1: expected `jobs machines [average]`")
    n_jobs, n_mach = _int(head[0], f"{name} line 1"), _int(head[1], f"{name} line 1")
    if len(lines) - 1 < n_jobs:
        raise ValueError(f"{name}: {n_jobs} jobs announced, {len(lines) - 1} job lines found")
    raw: list[list[list[tuple[int, float]]]] = []
    for j in range(n_jobs):
        where = f"{name} line {j + 2} (job {j})"
        nums = _numbers(lines[j + 1], where)
        if not nums:
            raise ValueError(f"{where}: empty")
        n_ops = _int(nums[0], where)
        pos = 1
        ops: list[list[tuple[int, float]]] = []
        for o in range(n_ops):
            if pos >= len(nums):
                raise ValueError(f"{where}: operation {o} is missing")
            k = _int(nums[pos], where)
            pos += 1
            if k == 0:
                raise ValueError(f"{where}: operation {o} has no machine")
            if pos + 2 * k > len(nums):
                raise ValueError(f"{where}: operation {o} lists fewer than {k} machines")
            alts = [(_int(nums[pos + 2 * i], where), nums[pos + 2 * i + 1]) for i in range(k)]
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


def parse_jobshop(text: str, name: str = "jobshop") -> ShopInstance:
    """Parse a classic job shop in OR-Library format (machines numbered from 0)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    start = None
    for i, ln in enumerate(lines):
        toks = ln.split()
        if len(toks) == 2 and all(t.isdigit() for t in toks):
            start = i
            break
    if start is None:
        raise ValueError(f"{name}: no `jobs machines` header line")
    n_jobs, n_mach = (int(t) for t in lines[start].split())
    body = [ln for ln in lines[start + 1:] if not ln.lstrip().startswith("#")]
    if len(body) < n_jobs:
        raise ValueError(f"{name}: {n_jobs} jobs announced, {len(body)} job lines found")
    jobs: list[list[list[tuple[int, float]]]] = []
    for j in range(n_jobs):
        where = f"{name} job {j}"
        nums = _numbers(body[j], where)
        if len(nums) != 2 * n_mach:
            raise ValueError(f"{where}: expected {2 * n_mach} numbers, got {len(nums)}")
        ops = []
        for o in range(n_mach):
            m, d = _int(nums[2 * o], where), nums[2 * o + 1]
            if m >= n_mach:
                raise ValueError(f"{where}: machine {m} outside 0..{n_mach - 1}")
            if d < 0:
                raise ValueError(f"{where}: operation {o} has a negative duration")
            ops.append([(m, d)])
        jobs.append(ops)
    return ShopInstance(name, n_mach, jobs)


def _num(d: float) -> float | int:
    return int(d) if d == int(d) else d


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
                "by": {f"m{m}": {"duration_s": _num(d), "cost_kj": 0} for m, d in alts},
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
        + (f"; best known makespan {_num(best)}" if best is not None else "")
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
        mission["best_known"] = {"makespan_s": _num(best)}
    return mission


def _instance_path(name_or_path: str | Path, folder: Path, names: dict[str, int]) -> Path:
    p = Path(name_or_path)
    if p.is_file():
        return p
    key = str(name_or_path).lower()
    cand = folder / f"{key}.txt"
    if cand.is_file():
        return cand
    raise ValueError(
        f"{name_or_path!r}: no such file, and not a shipped instance ({', '.join(sorted(names))})"
    )


def best_known(name: str | Path) -> int | None:
    """Optimum (classic) or best known makespan (Brandimarte) of an instance, else None."""
    key = Path(str(name)).stem.lower()
    if key in JOBSHOP_OPTIMA:
        return JOBSHOP_OPTIMA[key]
    return BRANDIMARTE_BEST.get(key)


def load_fjsp(path: str | Path, base: int | None = None) -> dict[str, Any]:
    """The mission of a flexible job-shop file, or of a shipped instance name (``mk01``)."""
    p = _instance_path(path, FJSP_DIR, BRANDIMARTE_BEST)
    inst = parse_fjsp(p.read_text(), p.stem, base)
    return shop_mission(inst, best_known(p.stem), "fjsp")


def load_jobshop(name_or_path: str | Path) -> tuple[dict[str, Any], int | None]:
    """(mission, optimum) of a classic job shop: a shipped name (``ft06``) or an OR-Library file."""
    p = _instance_path(name_or_path, JOBSHOP_DIR, JOBSHOP_OPTIMA)
    inst = parse_jobshop(p.read_text(), p.stem)
    opt = best_known(p.stem)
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
