"""Floods on a signed, executing run: what they cost each process, and whether the run ends
valid (issue 22 item 4).

``python -m benchmarks.bench_floods [--quick] [--out F]`` runs ``mrplan run greenhouse
--setup 4 --execute`` (signed, a ``--team`` of its own so that the rogue holds the members'
keys), and once it executes, a rogue Zenoh session on the same mesh puts N messages in D
seconds on ``events/ugv-1`` (which the broker and every robot take in), one run per kind:

* ``unsigned``: a plain msgpack event claiming ugv-1 (no envelope);
* ``made_up_key``: an envelope claiming ugv-1, numbered from the clock (in the window),
  with a signature of a key that is not ugv-1's (random bytes: to a receiver the same as any
  other key's);
* ``stolen_key``: mm-1's real key signing as mm-1, on ugv-1's key;
* ``replay``: one event ugv-1 really sent, captured and put again.

Each process's CPU over the flood's window (``/proc/<pid>/stat``), less the same window of a
run without a flood, is the flood's cost; the time to the end, the launcher's exit status,
whether the executed plan is valid (``tests/validator.py``) and the drops the plan's
``stats.audit`` counts are reported beside it. Registered as the ``floods`` section.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import msgpack

from agents.launcher import free_port

from .common import Context, Section, Target, benchmark, validator

ROOT = Path(__file__).resolve().parents[1]
MID = "greenhouse-4"
ROBOTS = ("ugv-1", "mm-1", "arm-1")
KINDS = ("unsigned", "made_up_key", "stolen_key", "replay")
#: the target: a flood costs at most this share of a core per process
MAX_CORE = 0.10
TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process so far (None once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK


class Rogue:
    """A Zenoh session of its own on the run's mesh, holding the members' keys (the run's
    team directory) and nothing of its own."""

    def __init__(self, ep: str, keys: Path, mid: str = MID, victim: str = "ugv-1",
                 thief: str = "mm-1") -> None:
        from transport.config import SessionSettings
        from transport.node import Node

        self.node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "rogue",
                         mid, warn_connect=False)
        self.keys = keys
        self.mid = mid
        #: the robot the floods claim to be (and whose key they go on); the robot whose
        #: stolen key signs the ``stolen_key`` flood
        self.victim, self.thief = victim, thief
        self.captured: list[bytes] = []
        import zenoh

        def capture(s: Any) -> None:
            if len(self.captured) < 8:
                self.captured.append(s.payload.to_bytes())

        self._sub = self.node.session.declare_subscriber(
            self.node.keys.events(victim), capture, allowed_origin=zenoh.Locality.REMOTE)

    def status(self) -> dict[str, Any]:
        for _key, body in self.node.get_raw(self.node.keys.status, "status", timeout=1.0):
            try:
                obj = json.loads(body)
            except ValueError:
                continue
            if isinstance(obj, dict):
                return obj
        return {}

    def codec(self, me: str, key_of: str | None, run: str) -> Any:
        """A signing codec as ``me`` with ``key_of``'s key (None: a key made up here)."""
        from transport.envelope import SignedCodec
        from transport.identity import Identity, load_private_key, load_team, new_private_key

        key = new_private_key() if key_of is None else load_private_key(
            self.keys / f"{key_of}.key")
        return SignedCodec(Identity(me, key, load_team(self.keys / "team.json")), self.mid, run)

    def payloads(self, kind: str, run: str) -> Any:
        """A function i -> the i-th payload of a flood of ``kind``."""
        from transport.envelope import MAGIC, clock_seq
        from transport.messages import Codec, EventMsg

        ev = EventMsg(sender=self.victim, mission_id=self.mid, event="finished", action="x",
                      mission_t=1.0)
        if kind == "unsigned":
            plain = Codec(self.mid).encode(ev)
            return lambda i: plain
        if kind == "made_up_key":
            body = Codec(self.mid).encode(ev)

            def made_up(i: int) -> bytes:
                head = msgpack.packb(["event", self.victim, run, clock_seq() + i, body],
                                     use_bin_type=True)
                return MAGIC + head + os.urandom(64)
            return made_up
        if kind == "stolen_key":
            mm = self.codec(self.thief, self.thief, run)
            pool = [mm.encode(ev.model_copy(update={"sender": self.thief, "action": f"x{i}"}))
                    for i in range(200)]
            return lambda i: pool[i % len(pool)]
        if kind == "replay":
            if not self.captured:
                raise RuntimeError("the rogue heard no event of ugv-1's to replay")
            first = self.captured[0]
            return lambda i: first
        raise ValueError(f"no flood kind {kind!r} (kinds: {', '.join(KINDS)})")

    def flood(self, kind: str, run: str, n: int, seconds: float) -> dict[str, Any]:
        """``n`` payloads of ``kind`` on the victim's events key, evenly over ``seconds``."""
        import zenoh

        make = self.payloads(kind, run)
        key = self.node.keys.events(self.victim)
        pub = self.node.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK)
        t0 = time.perf_counter()
        dt = seconds / max(n, 1)
        for i in range(n):
            ahead = t0 + i * dt - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
            pub.put(make(i), attachment=self.victim.encode())
        pub.undeclare()
        return {"sent": n, "seconds": round(time.perf_counter() - t0, 3)}

    def close(self) -> None:
        self.node.close()


def _pids(logs: Path, launcher: int) -> dict[str, int]:
    try:
        pids = {str(k): int(v) for k, v in json.loads((logs / "pids.json").read_text()).items()}
    except (OSError, ValueError):
        pids = {}
    return {"launcher": launcher, **pids}


def _cpu_window(pids: dict[str, int], seconds: float, during: Any = None) -> dict[str, float]:
    """Each process's share of a core over ``seconds`` (while ``during()`` runs, if given)."""
    before = {n: cpu_s(p) for n, p in pids.items()}
    t0 = time.perf_counter()
    if during is not None:
        during()
    left = t0 + seconds - time.perf_counter()
    if left > 0:
        time.sleep(left)
    wall = time.perf_counter() - t0
    out = {}
    for n, p in pids.items():
        a, b = before[n], cpu_s(p)
        if a is not None and b is not None:
            out[n] = round((b - a) / wall, 4)
    return out


def run_one(kind: str | None, n: int, seconds: float, limit: float, speedup: float,
            tmp: Path) -> dict[str, Any]:
    """One run: ``kind`` None is the run without a flood (the same CPU window measured)."""
    from transport.teamkeys import write_signing_keys

    keys = tmp / "keys"
    write_signing_keys(keys, ROBOTS, MID)
    ep = f"tcp/127.0.0.1:{free_port()}"
    logs, out = tmp / "logs", tmp / "plan.json"
    cmd = [sys.executable, "-m", "mrplan", "run", "greenhouse", "--setup", "4", "--time-limit",
           str(limit), "--execute", "--speedup", str(speedup), "--listen", ep, "--team",
           str(keys / "team.json"), "--logs", str(logs), "--out", str(out), "--no-pictures"]
    t_start = time.perf_counter()
    with open(tmp / "run.log", "w") as log:
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
    rogue = Rogue(ep, keys)
    row: dict[str, Any] = {"kind": kind or "none", "n": n if kind else 0, "seconds": seconds}
    try:
        st: dict[str, Any] = {}
        deadline = time.monotonic() + 600
        while st.get("status") != "executing" and p.poll() is None \
                and time.monotonic() < deadline:
            st = rogue.status()
            time.sleep(0.2)
        if kind == "replay":  # wait for ugv-1's first event
            while not rogue.captured and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
        run = str(st.get("run") or "")
        sent: dict[str, Any] = {}

        def go() -> None:
            sent.update(rogue.flood(kind, run, n, seconds) if kind else {})
        row["cpu"] = _cpu_window(_pids(logs, p.pid), seconds, go)
        row.update(sent)
        rc = p.wait(timeout=600)
    finally:
        rogue.close()
        if p.poll() is None:
            os.killpg(p.pid, 9)
            p.wait()
    row["rc"] = rc
    row["wall_s"] = round(time.perf_counter() - t_start, 1)
    return _outcome(row, out)


def _outcome(row: dict[str, Any], out: Path) -> dict[str, Any]:
    """The plan's figures into the row: completion, validity, what was dropped."""
    try:
        plan = json.loads(out.read_text())
    except (OSError, ValueError):
        row.update(valid=False, problems=["no plan written"])
        return row
    ex = plan.get("execution") or {}
    row["complete"] = bool(ex.get("complete"))
    row["completion_s"] = ex.get("completion_s")
    row["revisions"] = len(ex.get("revisions") or [])
    val = validator()
    if val is not None:
        from mission.plan import export_mission
        from mission.problem import compile_mission
        from scenarios import resolve

        data, source = resolve("greenhouse", 4)
        problems = val.check_plan(export_mission(compile_mission(data, source)), plan)
        row["valid"] = not problems and row["complete"] and row["rc"] == 0
        row["problems"] = [str(x) for x in problems][:5]
    else:
        row["valid"] = None
    audit = (plan.get("stats") or {}).get("audit") or {}
    row["dropped"] = {proc: c.get("dropped", {}) for proc, c in audit.items()
                      if isinstance(c, dict)}
    return row


def measure(kinds: tuple[str, ...], n: int, seconds: float, limit: float,
            speedup: float) -> list[dict[str, Any]]:
    rows = []
    for kind in (None, *kinds):
        with tempfile.TemporaryDirectory(prefix="mrplan-floods-") as tmp:
            rows.append(run_one(kind, n, seconds, limit, speedup, Path(tmp)))
    base = rows[0]["cpu"]
    for r in rows:
        r["extra_cpu"] = {proc: round(c - base.get(proc, 0.0), 4)
                          for proc, c in r["cpu"].items()}
    return rows


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


@benchmark("floods", long=True)
def bench_floods(ctx: Context) -> Section:
    """Floods on an executing signed run: CPU per process, time to the end, a valid plan."""
    n, seconds = (4000, 2.0) if ctx.quick else (20000, 10.0)
    speedup = 100.0 if ctx.quick else 40.0
    load = _load()
    rows = measure(KINDS, n, seconds, 3.0, speedup)
    procs = ["launcher", "broker", *ROBOTS]
    cols = ["flood", "sent", *[f"{p} CPU % (+flood)" for p in procs], "to the end (s)",
            "executed in (mission s)", "revisions", "exit", "valid", "dropped (all processes)"]
    table = []
    for r in rows:
        drops = sum(sum(v.values()) for v in r.get("dropped", {}).values()
                    if isinstance(v, dict))
        table.append([r["kind"], r.get("sent", 0),
                      *[f"{100 * r['cpu'].get(p, 0):.1f} ({100 * r['extra_cpu'].get(p, 0):+.1f})"
                        for p in procs],
                      r["wall_s"], r.get("completion_s"), r.get("revisions"), r["rc"],
                      r.get("valid"), drops])
    worst = max((v for r in rows[1:] for v in r["extra_cpu"].values()), default=0.0)
    return Section(
        title="Floods",
        text=(f"`mrplan run greenhouse --setup 4 --time-limit 3 --execute --speedup "
              f"{speedup:g}` signed with a team of its own; once it executes, a rogue Zenoh "
              f"session puts {n:,} messages in {seconds:g} s on `events/ugv-1` (the broker "
              "and every robot take them in), one run per kind. CPU: each process's share "
              "of a core over the flood's window, and in brackets less the same window of "
              f"the run without a flood. Load average at the start: {load}. A load above "
              "the cores hides part of the cost (a process starved of CPU takes its samples "
              "in large batches and wakes less): such a figure is not a quiet machine's; "
              "`ring_full` in the drops counts the batches that found an inbox's ring full "
              "(how many were lost unseen there is not known); `shed` counts the times an "
              "inbox, having screened out 200 samples in a second, undeclared its subscriber "
              "for 1-8 s so that Zenoh stopped sending it the flood (what it missed meanwhile "
              "came by query, the broker fetching the robots' records and the robots the broker's "
              "execution state four times a second while an inbox is stale). A revision in a "
              "flooded run that the run without one did not need is a delay the flood "
              "made."),
        columns=cols, rows=table,
        targets=[
            Target(f"a flood costs at most {100 * MAX_CORE:.0f} % of a core per process",
                   f"worst {100 * worst:+.1f} %", worst <= MAX_CORE),
            Target("every run ends valid (tests/validator.py, exit 0)",
                   ", ".join(f"{r['kind']}: {'yes' if r.get('valid') else 'no'}" for r in rows),
                   all(r.get("valid") for r in rows)),
        ],
        data={"rows": rows, "load": load, "n": n, "seconds": seconds},
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4,000 messages in 2 s")
    ap.add_argument("--kinds", default=",".join(KINDS), help="flood kinds, comma-separated")
    ap.add_argument("--n", type=int, default=None, help="messages per flood")
    ap.add_argument("--seconds", type=float, default=None, help="the flood's length")
    ap.add_argument("--speedup", type=float, default=None)
    ap.add_argument("--out", default=None, help="write the rows as JSON here")
    a = ap.parse_args(argv)
    kinds = tuple(k for k in a.kinds.split(",") if k)
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        ap.error(f"--kinds: no kind {', '.join(bad)} (kinds: {', '.join(KINDS)})")
    n = a.n or (4000 if a.quick else 20000)
    seconds = a.seconds or (2.0 if a.quick else 10.0)
    speedup = a.speedup or (100.0 if a.quick else 40.0)
    print(f"load {_load()}", file=sys.stderr)
    rows = measure(kinds, n, seconds, 3.0, speedup)
    for r in rows:
        print(json.dumps({k: r.get(k) for k in ("kind", "sent", "seconds", "cpu", "extra_cpu",
                                                 "wall_s", "rc", "valid", "revisions",
                                                 "problems", "dropped")}))
    if a.out:
        Path(a.out).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
