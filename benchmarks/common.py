"""Helpers of the benchmark harness: the registry, the machine description, timing, markdown
tables and writing ``RESULTS.md`` / ``results.json`` / ``plots/``.

A benchmark is a function ``fn(ctx: Context) -> Section`` registered with
``@benchmark("name")``; ``benchmarks.run`` runs the registered ones in registration order.
A :class:`Section` carries everything its part of ``RESULTS.md`` shows (title, text, one
table, the targets with PASS/MISS) and the raw numbers behind it (``data``), which go to
``results.json`` unchanged, so that later tooling (``benchmarks.paper``) never parses
markdown. ``RESULTS.md`` is always rendered from ``results.json``, so ``--only NAME`` reruns
one section and keeps the others from their last run (each section says when it ran).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS_MD = HERE / "RESULTS.md"
RESULTS_JSON = HERE / "results.json"
PLOTS = HERE / "plots"
#: where a ``--quick`` run writes its RESULTS.md, results.json and plots/: the committed ones
#: in benchmarks/ are the full-length runs' figures, which a quick run must not overwrite
QUICK_DIR = ROOT / "out" / "bench-quick"
#: the directory the running harness writes to (:func:`use_output`)
_OUT = {"dir": HERE}


def use_output(quick: bool) -> Path:
    """Write the results of this run to benchmarks/ (full length) or :data:`QUICK_DIR`."""
    _OUT["dir"] = QUICK_DIR if quick else HERE
    (_OUT["dir"] / "plots").mkdir(parents=True, exist_ok=True)
    return _OUT["dir"]


def plots_dir() -> Path:
    """Where this run's pictures go (``plots/`` under :func:`use_output`'s directory)."""
    return _OUT["dir"] / "plots"

PASS, MISS, NOT_CHECKED, ERROR = "PASS", "MISS", "n/a", "ERROR"


# --------------------------------------------------------------------------- registry


@dataclass
class Target:
    """One check of a section: ``what`` is the target in words, ``value`` the measured
    figure in words, ``passed`` None when it could not be checked."""

    what: str
    value: str
    passed: bool | None

    @property
    def word(self) -> str:
        return NOT_CHECKED if self.passed is None else (PASS if self.passed else MISS)


@dataclass
class Section:
    title: str
    text: str = ""
    columns: list[str] = field(default_factory=list)
    #: table rows of raw values (numbers stay numbers in results.json)
    rows: list[list[Any]] = field(default_factory=list)
    #: column -> format spec for the markdown table (``",.0f"``, ``".3f"``); else automatic
    formats: dict[str, str] = field(default_factory=dict)
    targets: list[Target] = field(default_factory=list)
    #: raw numbers behind the table, machine-readable
    data: dict[str, Any] = field(default_factory=dict)
    #: paths of plots (relative to benchmarks/) written by this section
    plots: list[str] = field(default_factory=list)
    #: text after the table (notes, caveats)
    notes: list[str] = field(default_factory=list)


@dataclass
class Context:
    quick: bool
    seed: int = 1
    #: the command line that reproduces a section, filled in per section by the runner
    command: str = ""

    def plot(self, name: str) -> tuple[Any, Any, Path]:
        """A fresh matplotlib (Agg) figure and axes, and the path ``plots/<name>.png`` to
        hand to :func:`save_plot`."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
        return fig, ax, plots_dir() / f"{name}.png"


def save_plot(fig: Any, path: Path, section: Section) -> None:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    section.plots.append(str(path.relative_to(_OUT["dir"])))


#: short names of the robot types, for table cells ("2 ugv + 1 mm + 1 arm")
SHORT_TYPES = {"ugv": "ugv", "mobile_manipulator": "mm", "stationary_manipulator": "arm"}


def robots_text(robots: Sequence[dict[str, Any]]) -> str:
    """A team in a table cell: ``"2 ugv + 1 mm"`` from a mission's robot list, in first-seen
    order of the types."""
    count: dict[str, int] = {}
    for r in robots:
        count[r["type"]] = count.get(r["type"], 0) + 1
    return " + ".join(f"{n} {SHORT_TYPES.get(t, t)}" for t, n in count.items())


_VALIDATOR: Any = None


def validator() -> Any | None:
    """``tests/validator.py`` (independent of the product code), or None outside a checkout.

    Loaded from its file (the tests directory is no package); its own modules beside it are
    found through ``tests/`` on ``sys.path``, where pytest's conftest puts it for the tests.
    Loaded once per process."""
    global _VALIDATOR
    if _VALIDATOR is None:
        _VALIDATOR = _load_validator() or False
    return _VALIDATOR or None


def _load_validator() -> Any | None:
    import importlib.util

    tests = ROOT / "tests"
    path = tests / "validator.py"
    if not path.exists():
        return None
    if str(tests) not in sys.path:
        sys.path.append(str(tests))
    spec = importlib.util.spec_from_file_location("mrplan_bench_validator", path)
    if spec is None or spec.loader is None:
        return None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


BenchFn = Callable[[Context], Section]


@dataclass
class Benchmark:
    name: str
    fn: BenchFn
    doc: str
    #: a long section (tens of minutes at full length): ``make bench`` shows its last run,
    #: ``make bench LONG=1`` (``--long``) runs it
    long: bool = False


REGISTRY: dict[str, Benchmark] = {}


def benchmark(name: str, long: bool = False) -> Callable[[BenchFn], BenchFn]:
    """Register ``fn(ctx) -> Section`` under ``name`` (the ``--only`` name and json key);
    ``long``: see :attr:`Benchmark.long`."""
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name):
        raise ValueError(f"benchmark names are lower_snake_case, got {name!r}")

    def deco(fn: BenchFn) -> BenchFn:
        if name in REGISTRY:
            raise ValueError(f"benchmark {name!r} registered twice")
        REGISTRY[name] = Benchmark(name, fn, (fn.__doc__ or "").strip().splitlines()[0]
                                   if fn.__doc__ else "", long)
        return fn

    return deco


# --------------------------------------------------------------------------- machine


def _read(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def git_commit() -> dict[str, Any]:
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "commit": commit[:12] if commit else "unknown",
        "subject": _git("log", "-1", "--format=%s"),
        "modified_files": len([ln for ln in dirty.splitlines() if ln.strip()]),
    }


def load_average() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def machine_info() -> dict[str, Any]:
    """What the numbers depend on: CPU, cores, memory, versions, date, commit, environment."""
    cpuinfo = _read("/proc/cpuinfo")
    models = re.findall(r"^model name\s*:\s*(.+)$", cpuinfo, re.M)
    cores = {(m.group(1), m.group(2)) for m in re.finditer(
        r"^physical id\s*:\s*(\d+)$.*?^core id\s*:\s*(\d+)$", cpuinfo, re.M | re.S)}
    mhz = re.findall(r"^cpu MHz\s*:\s*([\d.]+)$", cpuinfo, re.M)
    mem = re.search(r"^MemTotal:\s*(\d+)\s*kB", _read("/proc/meminfo"), re.M)
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    versions: dict[str, str] = {"python": platform.python_version()}
    for mod in ("numpy", "numba", "matplotlib"):
        try:
            versions[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional module is just "absent"
            versions[mod] = "absent"
    info: dict[str, Any] = {
        "cpu": models[0] if models else (platform.processor() or platform.machine()),
        "cpu_mhz": round(float(mhz[0])) if mhz else None,
        "logical_cpus": os.cpu_count(),
        "physical_cores": len(cores) or None,
        "usable_cpus": usable,
        "memory_gib": round(int(mem.group(1)) / 1024**2, 1) if mem else None,
        "os": f"{platform.system()} {platform.release()}",
        "versions": versions,
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "git": git_commit(),
        "env": {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "NUMBA_NUM_THREADS",
                                                "OMP_NUM_THREADS")},
        "load_avg": load_average(),
    }
    return info


# --------------------------------------------------------------------------- timing


def rate(fn: Callable[[int], Any], min_seconds: float, batch: int = 64
         ) -> tuple[int, float, float]:
    """Call ``fn(i)`` for i = 0, 1, ... in batches until ``min_seconds`` of wall time have
    passed; returns (calls, wall seconds, CPU seconds of this process). The clocks are read
    once per batch. CPU / wall below 1 means the process did not have its core to itself."""
    n = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    while True:
        for i in range(n, n + batch):
            fn(i)
        n += batch
        dt = time.perf_counter() - t0
        if dt >= min_seconds:
            return n, dt, time.process_time() - c0


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def median_time(fn: Callable[[], Any], repeats: int = 3) -> tuple[float, list[float], Any]:
    """(median seconds, all runs, last result) of ``repeats`` calls of ``fn``."""
    times: list[float] = []
    out = None
    for _ in range(repeats):
        dt, out = timed(fn)
        times.append(dt)
    s = sorted(times)
    mid = len(s) // 2
    med = s[mid] if len(s) % 2 else (s[mid - 1] + s[mid]) / 2
    return med, times, out


# --------------------------------------------------------------------------- markdown


def fmt(value: Any, spec: str = "") -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf" if value > 0 else ("-inf" if value < 0 else "nan")
    if spec and isinstance(value, (int, float)):
        return format(value, spec)
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        a = abs(value)
        if a == 0:
            return "0"
        if a >= 10000:
            return f"{value:,.0f}"
        if a >= 100:
            return f"{value:.1f}"
        if a >= 1:
            return f"{value:.2f}"
        if a >= 0.01:
            return f"{value:.3f}"
        return f"{value:.2g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(columns: Sequence[str], rows: Iterable[Sequence[Any]],
                   formats: dict[str, str] | None = None) -> str:
    formats = formats or {}
    rows = [list(r) for r in rows]
    numeric = [
        all(isinstance(r[j], (int, float)) and not isinstance(r[j], bool)
            for r in rows if j < len(r) and r[j] is not None) and any(
            j < len(r) and r[j] is not None for r in rows)
        for j in range(len(columns))
    ]
    head = "| " + " | ".join(fmt(c) for c in columns) + " |"
    rule = "|" + "|".join("---:" if numeric[j] else ":---" for j in range(len(columns))) + "|"
    body = [
        "| " + " | ".join(fmt(r[j] if j < len(r) else None, formats.get(c, ""))
                          for j, c in enumerate(columns)) + " |"
        for r in rows
    ]
    return "\n".join([head, rule, *body])


def machine_markdown(m: dict[str, Any]) -> str:
    v = m.get("versions", {})
    env = m.get("env", {})
    g = m.get("git", {})
    cores = f"{m.get('logical_cpus')} logical"
    if m.get("physical_cores"):
        cores += f", {m['physical_cores']} physical"
    if m.get("usable_cpus") != m.get("logical_cpus"):
        cores += f", {m.get('usable_cpus')} usable by this process"
    coretype = env.get("OPENBLAS_CORETYPE")
    commit = f"`{g.get('commit', 'unknown')}` ({g.get('subject', '')})"
    if g.get("modified_files"):
        commit += f" + uncommitted changes in {g['modified_files']} tracked file(s)"
    rows = [
        ("CPU", f"{m.get('cpu')}" + (f" @ {m['cpu_mhz']} MHz" if m.get("cpu_mhz") else "")),
        ("Cores", cores),
        ("Memory", f"{m.get('memory_gib')} GiB"),
        ("OS", m.get("os")),
        ("Python / numpy / numba", f"{v.get('python')} / {v.get('numpy')} / {v.get('numba')}"),
        ("Date", m.get("date")),
        ("Git commit", commit),
        ("OPENBLAS_CORETYPE", f"set (`{coretype}`)" if coretype else "not set"),
        ("NUMBA_NUM_THREADS", env.get("NUMBA_NUM_THREADS") or "not set"),
        ("Load average at start (1/5/15 min)",
         " / ".join(str(x) for x in m.get("load_avg", [])) or "unknown"),
        ("Load average at end (1/5/15 min)",
         " / ".join(str(x) for x in m.get("load_avg_end", [])) or "unknown"),
    ]
    return markdown_table(["Machine", ""], rows)


# --------------------------------------------------------------------------- results files


def section_record(name: str, sec: Section, ctx: Context, machine: dict[str, Any],
                   elapsed: float) -> dict[str, Any]:
    rec = asdict(sec)
    rec["targets"] = [dict(asdict(t), word=t.word) for t in sec.targets]
    rec.update(name=name, command=ctx.command, quick=ctx.quick, elapsed_s=round(elapsed, 2),
               ran={"date": machine["date"], "commit": machine["git"]["commit"],
                    "cpu": machine["cpu"]})
    return rec


def load_results(where: Path = HERE) -> dict[str, Any]:
    """The results of the last run written to ``where`` (default: the committed, full-length
    ones, which sections reuse as caches even in a quick run)."""
    try:
        data = json.loads((where / RESULTS_JSON.name).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item") and callable(x.item):  # numpy scalars
        return _jsonable(x.item())
    return x


def render_markdown(results: dict[str, Any], order: Sequence[str]) -> str:
    m = results.get("machine", {})
    secs: dict[str, Any] = results.get("sections", {})
    names = [n for n in order if n in secs] + [n for n in secs if n not in order]
    out = [
        "# mrplan benchmarks",
        "",
        "Generated by `python -m benchmarks.run` (`make bench`, `make bench QUICK=1`); do not "
        "edit by hand. The raw numbers are in `benchmarks/results.json`. Timings are of one "
        "thread; a load average above 1 on this machine means other work shared the CPU.",
        "",
        f"Last run: `{results.get('command', '')}`.",
        "",
        machine_markdown(m),
        "",
        "## Summary",
        "",
    ]
    summary = []
    for n in names:
        s = secs[n]
        for t in s.get("targets", []):
            summary.append([f"[{s['title']}](#{_anchor(s['title'])})", t["what"], t["value"],
                            f"**{t['word']}**"])
        if not s.get("targets"):
            summary.append([f"[{s['title']}](#{_anchor(s['title'])})", "—", "—", NOT_CHECKED])
    out += [markdown_table(["Section", "Target", "Measured", "Result"], summary), ""]
    for n in names:
        s = secs[n]
        out += [f"## {s['title']}", ""]
        ran = s.get("ran", {})
        line = f"Command: `{s.get('command', '')}` ({s.get('elapsed_s', '?')} s"
        if ran.get("date") != m.get("date"):
            line += f"; from an earlier run on {ran.get('date')} at `{ran.get('commit')}`"
            if ran.get("cpu") != m.get("cpu"):
                line += f" on {ran.get('cpu')}"
        out += [line + ")", ""]
        if s.get("text"):
            out += [s["text"].strip(), ""]
        if s.get("columns"):
            out += [markdown_table(s["columns"], s.get("rows", []), s.get("formats")), ""]
        for t in s.get("targets", []):
            out.append(f"- Target: {t['what']} — measured {t['value']}: **{t['word']}**")
        if s.get("targets"):
            out.append("")
        for note in s.get("notes", []):
            out.append(f"- {note}")
        if s.get("notes"):
            out.append("")
        for p in s.get("plots", []):
            out += [f"![{s['title']}]({p})", ""]
    return "\n".join(out).rstrip() + "\n"


def _anchor(title: str) -> str:
    a = re.sub(r"[^\w\- ]", "", title.lower()).strip()
    return re.sub(r" ", "-", a)


def write_results(results: dict[str, Any], order: Sequence[str]) -> None:
    results = _jsonable(results)
    out = _OUT["dir"]
    out.mkdir(parents=True, exist_ok=True)
    (out / RESULTS_JSON.name).write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / RESULTS_MD.name).write_text(render_markdown(results, order), encoding="utf-8")


def update_results(fresh: dict[str, Any], machine: dict[str, Any], command: str,
                   keep_others: bool, order: Sequence[str], elapsed_s: float) -> dict[str, Any]:
    """Merge the freshly run sections into the results files and rewrite both.

    With ``keep_others`` (``--only``) the other sections are those in ``results.json`` *now*
    (read under a lock on the directory, so that two ``--only`` runs at once keep each
    other's sections); sections of benchmarks no longer registered are dropped."""
    import fcntl

    fd = os.open(HERE, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        sections: dict[str, Any] = {}
        if keep_others:
            sections = {n: s for n, s in load_results(_OUT["dir"]).get("sections", {}).items()
                        if n in order}
        sections.update(fresh)
        results = {"machine": machine, "command": command, "sections": sections,
                   "elapsed_s": round(elapsed_s, 2)}
        write_results(results, order)
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    return results


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
