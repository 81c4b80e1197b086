"""One soak run: ``mrplan run ... --execute`` with a case's faults, the soak's own injections
(broker killed, amendments sent while the mission runs), a bound on its wall time, and the
processes it leaves behind.

The run's clocks are read from the broker's log as it goes: the planning clock from the
line of the mission's publication, the mission clock from the line of the ``executing``
phase (mission time = wall seconds since then x speed-up, as the launcher counts it from the
broker's status). Every pid the launcher lists in ``logs/pids.json`` while it runs is kept;
after the launcher has ended, any of their process groups still alive is an orphan (and is
killed).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.launcher import free_port

from .soak_draw import Case, mission_data

ROOT = Path(__file__).resolve().parents[1]
#: the repair's search and the wait for a robot; short, so that runs stay short
REPLAN_S = 0.5
WAIT_TIMEOUT_S = 15.0
#: what the bound allows per fault and per broker restart, and for start-up and shutdown
PER_FAULT_S = 8.0
PER_BROKER_KILL_S = 25.0
FIXED_S = 45.0


def bound_s(case: Case, est: float, scale: float = 1.0) -> float:
    """The wall seconds a run may take before it counts as hung: start-up and shutdown, the
    search, the execution at the speed-up (three times the greedy plan's makespan, stretched
    by a slow robot, delayed by late actions and by freezes that end), a repair per fault,
    a broker restart per broker kill, the broker's wait for a robot that is not coming
    back. ``scale`` stretches it on a loaded machine."""
    items = [x for x in case.faults.split(",") if x] + [x for x in case.inject.split(",") if x]
    slow = max([float(x.split("*")[1]) for x in items if x.startswith("slow:")] or [1.0])
    late = sum(float(x.rsplit("+", 1)[1]) for x in items if x.startswith("late:"))
    back = 0.0
    for x in items:
        if x.startswith("stop:") and "-" in x.split("@", 1)[1]:
            a, b = (float(v.lstrip("m")) for v in x.split("@", 1)[1].rsplit("-", 1))
            if b - a < 10_000:
                back += (b - a) if "@m" in x else (b - a) * case.speedup
    execution = (3.0 * est * slow + late + back) / case.speedup
    brokers = sum(1 for x in items if x.startswith("broker@"))
    return scale * (FIXED_S + 2 * case.time_limit + WAIT_TIMEOUT_S + execution
                    + PER_FAULT_S * len(items) + PER_BROKER_KILL_S * brokers)


@dataclass
class Injection:
    """One of the soak's own faults: what, when (and on which clock), what came of it."""

    what: str
    at: float
    mission: bool
    done: bool = False
    result: dict[str, Any] = field(default_factory=dict)
    proc: subprocess.Popen[str] | None = None


def parse_inject(spec: str) -> list[Injection]:
    out = []
    for item in filter(None, (x.strip() for x in spec.split(","))):
        what, sep, t = item.rpartition("@")
        if not sep or not what:
            raise ValueError(f"--inject {item!r}: expected WHAT@T or WHAT@mT")
        mission = t.startswith("m")
        try:
            at = float(t[1:] if mission else t)
        except ValueError:
            raise ValueError(f"--inject {item!r}: {t!r} is not a time") from None
        if not (what == "broker" or what.startswith(("add:", "cancel:", "restart:"))):
            raise ValueError(f"--inject {item!r}: expected broker, restart:ROBOT, "
                             "add:TYPE:AFTER or cancel:TASK")
        out.append(Injection(what, at, mission))
    return out


def fragment(data: dict[str, Any], what: str, n: int) -> dict[str, Any]:
    """The mission fragment of ``add:TYPE:AFTER``: one action ``soak-add-N`` for robot type
    TYPE at AFTER's place (its ``to``), after AFTER (``-``: at the first robot's start, no
    precedence)."""
    _, rtype, after = what.split(":", 2)
    acts = {a["id"]: a for a in data["actions"]}
    if after in acts:
        at = acts[after].get("to", acts[after]["at"])
    else:
        at = next(r["start"] for r in data["robots"] if r["type"] == rtype)
    aid = f"soak-add-{n}"
    frag: dict[str, Any] = {"tree": {"action": aid},
                            "actions": [{"id": aid, "at": at,
                                         "by": {rtype: {"duration_s": 20.0, "cost_kj": 0.5}}}]}
    if after in acts:
        frag["precedence"] = [[after, aid]]
    return frag


class Clocks:
    """The run's planning and mission clocks, from the broker's log as it grows."""

    def __init__(self, log: Path, speedup: float) -> None:
        self.log, self.speedup = log, speedup
        self.pos = 0
        self.t_plan: float | None = None
        self.t_exec: float | None = None

    def read(self) -> None:
        try:
            with open(self.log, "rb") as f:
                f.seek(self.pos)
                chunk = f.read()
        except OSError:
            return
        cut = chunk.rfind(b"\n") + 1
        self.pos += cut
        text = chunk[:cut]
        now = time.monotonic()
        if self.t_plan is None and b"mission published" in text:
            self.t_plan = now
        if self.t_exec is None and b"phase: executing" in text:
            self.t_exec = now

    def now(self, mission: bool) -> float | None:
        t0 = self.t_exec if mission else self.t_plan
        if t0 is None:
            return None
        return (time.monotonic() - t0) * (self.speedup if mission else 1.0)


def _pids(path: Path) -> set[int]:
    try:
        return {int(v) for v in json.loads(path.read_text()).values()}
    except (OSError, ValueError, TypeError, AttributeError):
        return set()


def _alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def kill_groups(pgids: set[int]) -> None:
    for pgid in pgids:
        for sig in (signal.SIGCONT, signal.SIGKILL):
            try:
                os.killpg(pgid, sig)
            except (ProcessLookupError, PermissionError):
                pass


class Run:
    """One ``mrplan run`` of a case in ``d``, to its end or its bound (``go``)."""

    def __init__(self, case: Case, d: Path, bound: float) -> None:
        self.case, self.d, self.bound = case, d, bound
        self.logs, self.out = d / "logs", d / "plan.json"
        self.mid = f"soak-{case.seed}"
        self.ep = f"tcp/127.0.0.1:{free_port()}"
        self.data = mission_data(case.mission)
        self.injections = parse_inject(case.inject)
        self.seen: set[int] = set()
        #: robots the soak started again (``restart:``): reaped after the run
        self.restarted: list[subprocess.Popen[bytes]] = []
        self.lingering: list[int] = []
        self.clocks = Clocks(self.logs / "broker.log", case.speedup)

    def command(self) -> list[str]:
        c = self.case
        kind, _, rest = c.mission.partition(":")
        if kind == "greenhouse":
            mission = ["greenhouse", "--setup", rest]
        else:
            path = self.d / "mission.json"
            path.write_text(json.dumps(self.data))
            mission = [str(path)]
        cmd = [sys.executable, "-m", "mrplan", "run", *mission, "--mission-id", self.mid,
               "--seed", str(c.seed), "--time-limit", f"{c.time_limit:g}", "--execute",
               "--speedup", f"{c.speedup:g}", "--replan-time", f"{REPLAN_S:g}",
               "--wait-timeout", f"{WAIT_TIMEOUT_S:g}", "--no-pictures", "--listen", self.ep,
               "--out", str(self.out), "--logs", str(self.logs), "--team", str(self.team())]
        return cmd + (["--faults", c.faults] if c.faults else [])

    def team(self) -> Path:
        """The team the run signs with, written here: an amendment is signed with its
        launcher key (a run's own keys live in a private directory and die with it)."""
        from transport.teamkeys import write_signing_keys

        keys = self.d / "keys"
        if not (keys / "team.json").exists():
            write_signing_keys(keys, [r["id"] for r in self.data["robots"]], self.mid)
        return keys / "team.json"

    def go(self) -> dict[str, Any]:
        """Run to the end (or the bound), then look for orphans; the raw record."""
        self.d.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("MRPLAN_PARENT_PID", None)
        t0 = time.monotonic()
        with open(self.d / "run.log", "w") as log:
            p = subprocess.Popen(self.command(), cwd=ROOT, env=env, stdout=log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 start_new_session=True, text=True)
        self.seen.add(p.pid)
        hung = False
        try:
            while p.poll() is None:
                if time.monotonic() - t0 > self.bound:
                    hung = True
                    break
                self.seen |= _pids(self.logs / "pids.json")
                self.clocks.read()
                self._inject()
                time.sleep(0.1)
        except BaseException:  # the soak's own failure (or ^C): leave nothing running
            kill_groups(self.seen | {r.pid for r in self.restarted})
            raise
        wall = time.monotonic() - t0
        if hung:
            kill_groups(self.seen)
            p.wait(timeout=30)
        orphans = self._orphans(p.pid)
        for inj in self.injections:
            self._reap(inj)
        return {"rc": p.returncode, "hung": hung, "wall_s": round(wall, 2),
                "bound_s": round(self.bound, 1), "orphans": orphans,
                "restarted_lingering": self.lingering,
                "injections": [{"what": i.what, "at": i.at, "mission": i.mission,
                                "done": i.done, **i.result} for i in self.injections]}

    def _orphans(self, launcher: int) -> list[int]:
        """Process groups of the launcher's children still alive 3 s after it ended, killed
        (with any robot the soak restarted: no launcher ends it)."""
        self.seen |= _pids(self.logs / "pids.json")
        mine = {r.pid for r in self.restarted}
        left = {g for g in self.seen if g != launcher} - mine
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and any(_alive(g) for g in left):
            time.sleep(0.1)
        alive = sorted(g for g in left if _alive(g))
        for r in self.restarted:
            r.poll()  # reaped: a robot the soak restarted is the soak's child
        # a robot started by hand waits its --wait-timeout for a broker (docs): not the
        # launcher's to end, so not an orphan of the run; said in the record
        self.lingering = sorted(r.pid for r in self.restarted if r.returncode is None)
        kill_groups(set(alive) | {launcher} | mine)
        for r in self.restarted:
            r.wait(timeout=10)
        return alive

    def _inject(self) -> None:
        for inj in self.injections:
            if inj.done:
                continue
            t = self.clocks.now(inj.mission)
            if t is None or t < inj.at:
                continue
            inj.done = True
            inj.result["t"] = round(t, 2)
            if inj.what == "broker":
                try:
                    pid = int(json.loads((self.logs / "pids.json").read_text())["broker"])
                    os.killpg(pid, signal.SIGKILL)
                    inj.result["killed"] = pid
                except (OSError, KeyError, ValueError, TypeError) as exc:
                    inj.result["error"] = str(exc)
            elif inj.what.startswith("restart:"):
                self._restart(inj)
            else:
                inj.proc = self._amend(inj)

    def _restart(self, inj: Injection) -> None:
        """SIGKILL of a robot's process group, then the same command again (its argv and
        environment read from /proc before the kill), its output appended to its log: a
        robot restarted, as an operator would."""
        robot = inj.what.split(":", 1)[1]
        try:
            pid = int(json.loads((self.logs / "pids.json").read_text())[robot])
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[:-1]
            env = dict(x.split(b"=", 1) for x in
                       Path(f"/proc/{pid}/environ").read_bytes().split(b"\0") if b"=" in x)
            # not the launcher's child any more: no watch on it (a robot started by hand)
            env.pop(b"MRPLAN_PARENT_PID", None)
            os.killpg(pid, signal.SIGKILL)
        except (OSError, KeyError, ValueError) as exc:
            inj.result["error"] = str(exc)
            return
        time.sleep(0.5)
        with open(self.logs / f"{robot}.log", "ab") as log:
            p = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
        self.seen.add(p.pid)
        self.restarted.append(p)
        inj.result.update(killed=pid, restarted=p.pid)

    def _amend(self, inj: Injection) -> subprocess.Popen[str]:
        keys = self.d / "keys"
        n = sum(1 for i in self.injections if i.what.startswith("add:") and i.done)
        if inj.what.startswith("add:"):
            path = self.d / f"add-{n}.json"
            inj.result["fragment"] = fragment(self.data, inj.what, n)
            path.write_text(json.dumps(inj.result["fragment"]))
            what = ["--add", str(path)]
        else:
            what = ["--cancel", inj.what.split(":", 1)[1]]
        cmd = [sys.executable, "-m", "mrplan", "amend", self.mid, *what, "--connect", self.ep,
               "--team", str(keys / "team.json"), "--key", str(keys / "launcher.key"),
               "--wait", "20"]
        return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, text=True)

    def _reap(self, inj: Injection) -> None:
        if inj.proc is None:
            return
        try:
            out, _ = inj.proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            kill_groups({inj.proc.pid})
            out, _ = inj.proc.communicate()
        inj.result.update(rc=inj.proc.returncode, out=out[-1500:])
        inj.proc = None
