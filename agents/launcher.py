"""``mrplan run MISSION``: the broker and one OS process per robot, on loopback Zenoh.

The launcher checks the mission and ``--faults`` first (bad input: a message, exit 2), picks
a free port for the broker (unless ``--listen``), starts ``mrplan broker`` and one
``mrplan robot`` per robot, forked from itself once its kernels are loaded
(``agents.forkstart``; else with ``subprocess``), each in its own session, so that Ctrl-C
reaches the launcher only and a fault can stop a robot's whole process group (output in
``out/<mission_id>/logs/<name>.log``), then opens its own Zenoh session to show progress on
standard error (the broker's status and each agent's best, messages per second). It ends with
the plan: a summary line, the JSON on standard output or in ``--out``. With ``--serve`` the
broker keeps answering until the launcher is interrupted. Every child is ended on the way
out, Ctrl-C included; a child whose launcher died ends itself (``MRPLAN_PARENT_PID``).

Process faults of ``--faults`` (``kill:ROBOT@T``, ``stop:ROBOT@T1-T2``) are applied here,
counted from the moment the broker reports ``planning``; link faults travel to the robots
with the mission and are applied in their receive path.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

from agents.exits import Exit
from mission.errors import MissionError
from mission.plan import Plan
from mission.plan import mission_id as make_mission_id
from transport.config import ZENOH_RUNTIME, SessionSettings
from transport.errors import TransportError
from transport.faults import FaultPlan, parse_faults
from transport.links import listen_in_use

from . import forkstart, preload, runtime
from .child import Child
from .config import BrokerConfig, RobotConfig, RunConfig, TransportConfig
from .launch_driver import controller_children, driver_fields, key_members
from .phases import Phase
from .report import execution_breaks_rules, replan_line, report
from .runkeys import private_run_keys, remove_run_keys, run_keys
from .runtime import (
    NICE_ENV,
    check_ids,
    crowding,
    mrplan_command,
    routing_possible,
    terminate_on_sigterm,
    warm_all,
)
from .statusdoc import StatusDoc

log = logging.getLogger("mrplan.run")

#: the niceness ``mrplan run`` gives its robot processes (MRPLAN_ROBOT_NICE overrides it)
ROBOT_NICE = 5


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def reachable(endpoint: str) -> str:
    """The endpoint a local process connects to for a listen endpoint (0.0.0.0 -> loopback)."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


#: how many times ``mrplan run`` starts a dead broker again before it gives up (exit 4)
MAX_BROKER_RESTARTS = 3
#: the broker's own outcomes (plan written, bad input, no feasible plan, robots lost): passed
#: on as the run's status; any other end (a signal, an internal error) is a dead broker
BROKER_OUTCOMES = (Exit.OK, Exit.INPUT, Exit.NO_PLAN, Exit.LOST, Exit.RULES)


class Launcher:
    def __init__(self, config: RunConfig) -> None:
        self.config = config
        self.problem = config.source.load()  # MissionError: exit 2 before anything starts
        self.mid = make_mission_id(self.problem, config.mission_id)
        self.robots = list(self.problem.robot_ids)
        check_ids(self.mid, self.robots)
        self.faults: FaultPlan = parse_faults(config.planning.faults, self.robots)
        #: --keys: TLS only, each process with its files from a keys init directory
        self.run_keys = run_keys(config, self.robots)
        self.proto = "tls" if self.run_keys else "tcp"
        # bad endpoints or config file: a message, exit 2
        replace(config.transport, zenoh_config=self._zenoh_config("broker")).settings()
        if config.transport.listen:
            self.listen = list(config.transport.listen)
        else:
            self.listen = [f"{self.proto}/127.0.0.1:{free_port()}"]
        in_use = listen_in_use(self.listen)
        if in_use:  # before any child starts: the operator's input, exit 2
            raise TransportError(in_use)
        self.broker_eps = [reachable(e) for e in self.listen]
        self.extra_connect = list(config.transport.connect)
        self.logs = Path(config.logs) if config.logs else Path("out") / self.mid / "logs"
        self.out = Path(config.out) if config.out else Path("out") / self.mid / "plan.json"
        self.children: dict[str, Child] = {}
        #: how each dead broker ended (its exit status; negative: the signal)
        self.broker_deaths: list[int] = []
        #: signing (on unless --unsigned): the team file and every member's key file
        self.team_file: Path | None = None
        self.key_files: dict[str, Path] = {}
        #: the private directory of this run's own keys (removed by ``cleanup``)
        self.key_dir: Path | None = None
        self.node: Any = None
        self.tty = sys.stderr.isatty()
        self.t_plan: float | None = None
        self.status = StatusDoc()
        self.progress: dict[str, Any] = {}
        self.applied: set[str] = set()
        self.fault_log: list[dict[str, Any]] = []
        self._last_counts: tuple[float, int, int] | None = None
        self._rate = (0.0, 0.0)
        self._last_body = ""
        self._last_line_t = 0.0

    # ------------------------------------------------------------------ children

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["MRPLAN_PARENT_PID"] = str(os.getpid())
        env["PYTHONUNBUFFERED"] = "1"
        env.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        return runtime.crowded_env(env, len(self.robots))  # a longer lease when crowded

    def _make_keys(self) -> None:
        """The run's signing keys: the ``--team`` directory's (``<id>.key`` beside the team
        file), or new ones made for this run (:func:`private_run_keys`): the private keys
        in a private temporary directory removed when the run ends, only the team file
        (public keys) in the logs."""

        c = self.config
        team = self.run_keys.team if self.run_keys else c.transport.team
        if team:
            d = Path(team).parent
            self.key_files = {m: d / f"{m}.key" for m in key_members(self.robots, d)}
            self.team_file = Path(team)
            missing = [str(p) for m, p in self.key_files.items()
                       if m != "launcher" and not p.is_file()]
            if missing:
                from mission.errors import Issue, MissionError

                raise MissionError([Issue("--team", f"no key file {p} beside the team file "
                                          "(mrplan keys init writes <id>.key there)")
                                    for p in missing])
        elif c.sign:
            self.key_dir, self.team_file, self.key_files = private_run_keys(
                self.logs, self.robots, self.mid)

    def _signing(self, member: str) -> dict[str, Any]:
        """``team`` and ``key`` of a child's TransportConfig (None: unsigned)."""
        if self.team_file is None:
            return {"team": None, "key": None}
        return {"team": str(self.team_file), "key": str(self.key_files[member])}

    def _zenoh_config(self, member: str) -> str | None:
        """A child's (or the launcher's) Zenoh config: its own with --keys."""
        if self.run_keys is not None:
            return self.run_keys.zenoh_config(member)
        return self.config.transport.zenoh_config

    def broker_config(self) -> BrokerConfig:
        c = self.config
        return BrokerConfig(c.source, c.planning,
                            TransportConfig(tuple(self.listen), tuple(self.extra_connect),
                                            self._zenoh_config("broker"),
                                            **self._signing("broker")),
                            mission_id=self.mid, out=str(self.out))

    def robot_config(self, rid: str) -> RobotConfig:
        loopback = all(e.split("/", 1)[-1].startswith("127.") for e in self.listen)
        host = "127.0.0.1" if loopback else "0.0.0.0"
        transport = TransportConfig((f"{self.proto}/{host}:0",),
                                    tuple(self.broker_eps + self.extra_connect),
                                    self._zenoh_config(rid), **self._signing(rid))
        return RobotConfig(rid, self.mid, serve=self.config.planning.serve,
                           execute=self.config.planning.execute,
                           wait_timeout=max(self.config.planning.wait_timeout, 30.0) + 30.0,
                           transport=transport, **driver_fields(self.config))

    def broker_cmd(self) -> list[str]:
        return [sys.executable, "-m", "mrplan", *self.broker_config().to_argv()]

    def robot_cmd(self, rid: str) -> list[str]:
        return [sys.executable, "-m", "mrplan", *self.robot_config(rid).to_argv()]

    def start(self) -> None:
        self.logs.mkdir(parents=True, exist_ok=True)
        if crowded := crowding(len(self.robots)):  # more robot processes than cores
            log.warning("%s", crowded)
        self._make_keys()
        # every kernel in numba's cache before the children start: they only load it
        log.info("schedule kernels ready in %.2f s",
                 warm_all(routing=routing_possible(self.problem)))
        if forkstart.can_fork():  # the forked broker and robots take it (agents/preload.py)
            from transport.messages import SearchConfig

            from .broker.rosters import start_of

            pc = self.config.planning
            log.info("mission compiled for the children in %.2f s", preload.prepare(
                self.problem, self.robots, self.config.source.criteria,
                lambda p: start_of(p, pc.mu, pc.k, SearchConfig().given().get("big"))))
        env = self._env()
        self.children["broker"] = Child("broker", self.broker_cmd(), self.logs / "broker.log", env,
                                        fork=True)  # at the start (a restart: Popen)
        # the broker first when the cores are crowded (32 robots on 2 cores): every robot
        # waits on it at consensus
        robot_env = {**env, NICE_ENV: env.get(NICE_ENV, str(ROBOT_NICE))}
        for rid in self.robots:
            self.children[rid] = Child(rid, self.robot_cmd(rid), self.logs / f"{rid}.log",
                                       robot_env, fork=True)
        if self.config.console is not None:
            self._start_console(env)
        self.children.update(controller_children(self, env, Child))  # --driver zenoh
        self._write_pids()
        log.info("%s: broker on %s, %d robot processes (%s); logs in %s", self.mid,
                 ", ".join(self.listen), len(self.robots), ", ".join(self.robots), self.logs)
        if self.config.planning.serve:
            log.info("from another terminal: %s result %s --status --connect %s (while "
                     "planning), without --status for the plan", mrplan_command(), self.mid,
                     self.broker_eps[0])

    def _start_console(self, env: dict[str, str]) -> None:
        """``--console``: ``mrplan console`` as a child (``agents.console_child``)."""
        from .console_child import console_command
        cmd, token, port = console_command(
            self.mid, self.config.console or free_port(), self.proto, self.broker_eps +
            self.extra_connect, self._signing("launcher"), self._zenoh_config("launcher"))
        self.children["console"] = Child("console", cmd, self.logs / "console.log",
                                         {**env, "MRPLAN_CONSOLE_TOKEN": token})
        log.info("console: http://127.0.0.1:%d/#token=%s", port, token)

    def _write_pids(self) -> None:
        (self.logs / "pids.json").write_text(json.dumps(
            {name: c.pid for name, c in self.children.items()}, indent=1) + "\n")

    def restart_broker(self) -> bool:
        """A broker that died (killed, crashed) is started again, at most
        ``MAX_BROKER_RESTARTS`` times: it takes the run back from the robots
        (``agents.broker.restore``). False when the broker ended on its own outcome (or
        the restarts are used up): the run ends."""
        old = self.children["broker"]
        rc = old.poll()
        if rc is None or rc in BROKER_OUTCOMES:
            return False
        self.broker_deaths.append(rc)
        how = f"killed by signal {-rc}" if rc < 0 else f"ended with status {rc}"
        if len(self.broker_deaths) > MAX_BROKER_RESTARTS:
            self._say(f"the broker {how} again: {MAX_BROKER_RESTARTS} restarts used up")
            return False
        old.stop(grace=0.5)
        self._say(f"the broker {how}: starting it again ({len(self.broker_deaths)} of "
                  f"{MAX_BROKER_RESTARTS}); it takes the run back from the robots")
        self.children["broker"] = Child("broker", self.broker_cmd(), self.logs / "broker.log",
                                        self._env(), mode="a")
        self._write_pids()
        return True

    def open(self) -> None:
        # only now: never open a Zenoh session before the children are started
        from transport.node import Node

        # it listens too: with the greater-zid strategy, a peer that nobody can reach misses
        # the robots whose zid says that they should make the link
        settings = SessionSettings(listen=[f"{self.proto}/127.0.0.1:0"],
                                   connect=self.broker_eps + self.extra_connect,
                                   config_file=self._zenoh_config("launcher"))
        # its broker may take a while to listen on a loaded box: the progress line says so
        self.node = Node(settings, "launcher", self.mid, identity=self._identity(),
                         warn_connect=False)
        self.progress_box = self.node.inbox(self.node.keys.progress("*"), ("progress",),
                                            size=1024, filtered=False)

    def _identity(self) -> Any:
        """The launcher's identity: its key, or (a --team without a launcher key) a key of
        its own that verifies the broker's replies and signs faults nobody takes."""
        if self.team_file is None:
            return None
        from transport.identity import Identity, load_identity, load_team, new_private_key

        key = self.key_files.get("launcher")
        if key is not None and key.exists():
            return load_identity(self.team_file, key, "launcher")
        return Identity("launcher", new_private_key(), load_team(self.team_file))

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cleanup()

    def cleanup(self) -> None:
        robots = [c for n, c in self.children.items() if n in self.robots]
        deadline = time.monotonic() + 3.0
        while any(c.poll() is None for c in robots) and time.monotonic() < deadline \
                and not self.config.planning.serve:
            time.sleep(0.05)  # robots leave on their own once the broker says "done"
        # every child told at once, then waited for together (one by one, 32 robots on a
        # crowded machine took a minute)
        for c in self.children.values():
            c.terminate()
        for c in self.children.values():
            c.stop(grace=max(deadline + 3.0 - time.monotonic(), 0.1))
        if self.node is not None:
            self.node.close()
            self.node = None
        if self.key_dir is not None:  # the run's own keys die with it
            remove_run_keys(self.key_dir)
            self.key_dir = None

    # ------------------------------------------------------------------ watching

    def _get_json(self, key: str, timeout: float = 1.0) -> dict[str, Any] | None:
        kind = key.rsplit("/", 1)[-1]  # status or result: signed by the broker
        for _, payload in self.node.get_raw(key, kind, timeout=timeout):
            try:
                obj = json.loads(payload)
            except ValueError:
                continue
            if isinstance(obj, dict):
                signed = self.node.signed
                if signed is not None and isinstance(obj.get("run"), str):
                    signed.run = obj["run"]  # the broker's (signed) run: its fault reports'
                return obj
        return None

    def _faults(self, now: float) -> None:
        if self.t_plan is None or not (self.faults.kills or self.faults.stops):
            return
        t_plan = now - self.t_plan
        t_m = self.status.mission_t(time.time())
        for k in self.faults.kills:
            t = t_plan if not k.mission else t_m
            tag = f"kill:{k.robot}@{k.at}"
            if t is not None and tag not in self.applied and t >= k.at:
                self.applied.add(tag)
                c = self.children[k.robot]
                c.killed = True
                c.signal(signal.SIGKILL)
                self._fault_done(k.robot, "kill", t)
                self._say(f"fault: killed {k.robot} at {t:.1f} s")
        for s in self.faults.stops:
            t = t_plan if not s.mission else t_m
            tag = f"stop:{s.robot}@{s.start}"
            c = self.children[s.robot]
            if t is None:
                continue
            if tag not in self.applied and t >= s.start:
                self.applied.add(tag)
                c.stopped = True
                c.signal(signal.SIGSTOP)
                self._fault_done(s.robot, "stop", t)
                self._say(f"fault: froze {s.robot} at {t:.1f} s")
            if tag in self.applied and tag + ":end" not in self.applied and t >= s.end:
                self.applied.add(tag + ":end")
                c.stopped = False
                c.signal(signal.SIGCONT)
                self._fault_done(s.robot, "cont", t)
                self._say(f"fault: let {s.robot} go on at {t:.1f} s")

    def _fault_done(self, robot: str, action: Literal["kill", "stop", "cont"], t: float) -> None:
        """Tell the broker (it measures how long noticing took) and keep a log."""
        from transport.messages import FaultMsg

        msg = FaultMsg(sender="launcher", mission_id=self.mid, seq=self.node.next_seq(),
                       robot=robot, action=action, at_s=round(t, 4))
        self.fault_log.append({"robot": robot, "action": action, "at_s": round(t, 4),
                               "wall": msg.t})
        try:
            self.node.publish(self.node.keys.faults, msg, block=True)
        except Exception as exc:  # the broker measures nothing then; the fault stands
            log.warning("could not tell the broker about the fault: %s", exc)
        try:
            (self.logs / "faults.json").write_text(json.dumps(self.fault_log, indent=1) + "\n")
        except OSError:
            pass

    def _say(self, text: str) -> None:
        if self.tty:
            sys.stderr.write("\r\033[K")
        sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def _line(self, now: float) -> str:
        st = self.status
        phase = st.status or "starting"
        t = now - self.t_plan if self.t_plan is not None else 0.0
        parts = [f"[{t:6.1f} s] {phase:<9}"]
        best = st.best
        if best is not None:
            parts.append(f"best {best.makespan_s:.1f} s {best.cost_kj:.2f} kJ")
        msgs = sum(p.msgs_out for p in self.progress.values())
        byts = sum(p.bytes_out for p in self.progress.values())
        if self._last_counts is not None and now - self._last_counts[0] > 0:
            dt = now - self._last_counts[0]
            self._rate = ((msgs - self._last_counts[1]) / dt, (byts - self._last_counts[2]) / dt)
        self._last_counts = (now, msgs, byts)
        for rid in self.robots:
            p = self.progress.get(rid)
            c = self.children.get(rid)
            if c is not None and c.killed:
                parts.append(f"{rid} killed")
            elif c is not None and c.stopped:
                parts.append(f"{rid} frozen")
            elif p is None or p.best_makespan is None:
                parts.append(f"{rid} {p.phase if p else '...'}")
            else:
                parts.append(f"{rid} {p.best_makespan:.1f}/{p.best_cost:.2f} {p.iterations}it")
        parts.append(f"{self._rate[0]:.1f} msg/s {self._rate[1] / 1000:.1f} kB/s")
        return " | ".join(parts)

    def _show(self, now: float) -> None:
        line = self._line(now)
        if self.tty:
            sys.stderr.write("\r\033[K" + line[: max(os.get_terminal_size(2).columns - 1, 40)])
        else:
            # in a log: a line when something changed, else one every 10 s
            body = line.split("]", 1)[-1]
            if body == self._last_body and now - self._last_line_t < 10.0:
                return
            self._last_body, self._last_line_t = body, now
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def _get_plan(self, timeout: float = 2.0) -> Plan | None:
        """The broker's plan from ``result`` (None while it serves its status)."""
        obj = self._get_json(self.node.keys.result, timeout=timeout)
        if obj is None or "schedules" not in obj:
            return None
        try:
            return Plan.from_json(obj, self.node.keys.result)
        except MissionError as err:
            log.warning("%s", err)
            return None

    def watch(self) -> Plan | None:
        """Progress until the broker ends (or, with --serve, until the plan is served); a
        broker that dies is started again (``restart_broker``)."""
        next_status = next_show = 0.0
        period = 1.0 if self.tty else 2.0
        while True:
            now = time.monotonic()
            for p in self.progress_box.drain():
                if p.sender in self.robots:
                    self.progress[p.sender] = p
            if now >= next_status:
                st = StatusDoc.of(self._get_json(self.node.keys.status, timeout=0.5))
                if st is not None:
                    self.status = st
                    if self.t_plan is None and st.status not in (None, Phase.WAITING):
                        self.t_plan = now - (st.planning_s or 0.0)
                next_status = now + (0.25 if self.t_plan is None else 0.5)
            self._faults(now)
            if now >= next_show:
                self._show(now)
                next_show = now + period
            for name, c in self.children.items():
                rc = c.poll()
                if name != "broker" and rc not in (None, 0) and not c.reported and not c.killed:
                    c.reported = True
                    self._say(f"{name} exited with status {rc}:\n{c.tail(6)}")
            if self.children["broker"].poll() is not None and not self.restart_broker():
                break
            if self.config.planning.serve and self.status.status in (Phase.DONE, Phase.FAILED):
                if self.status.status == Phase.DONE:
                    plan = self._get_plan()
                    if plan is not None:
                        return plan
                else:
                    return None
            time.sleep(0.05)
        if self.tty:
            sys.stderr.write("\n")
        return None

    # ------------------------------------------------------------------ main

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.start()
            self.open()
            plan = self.watch()
            broker = self.children["broker"]
            rc = broker.poll()
            if plan is None:
                # a plan that breaks a rule is still the run's plan: reported, then status 7
                if rc not in (Exit.OK, Exit.RULES, None):
                    print(f"mrplan run: the broker ended with status {rc}:\n{broker.tail()}",
                          file=sys.stderr)
                    # its own outcome, or (restarts used up) a process lost
                    return int(rc) if rc in BROKER_OUTCOMES else Exit.LOST
                if rc is None:  # --serve, failed
                    print(f"mrplan run: planning failed: {self.status.error}", file=sys.stderr)
                    return Exit.LOST
                try:
                    plan = Plan.read(self.out)
                except MissionError as exc:
                    print(f"mrplan run: the broker wrote no plan ({exc})", file=sys.stderr)
                    return Exit.ERROR
            self.report(plan)
            broken = execution_breaks_rules(plan)
            if broken or rc == Exit.RULES:  # never a silent 0 with a report that breaks a rule
                print(f"mrplan run: the plan as executed breaks the mission's rules: "
                      f"{', '.join(broken) or 'unnamed'} (the report's execution.rules lists "
                      f"them)", file=sys.stderr)
                return Exit.RULES
            if self.config.planning.serve:
                ep = ", ".join(self.broker_eps)
                self._say(f"serving {self.mid} on {ep}: {mrplan_command()} result {self.mid} "
                          f"--connect {self.broker_eps[0]}   (Ctrl-C to stop)")
                self.serve_watch(plan)
                if self.children["broker"].poll() not in BROKER_OUTCOMES:
                    return Exit.LOST  # it died while serving, and its restarts are used up
            return Exit.OK
        finally:
            self.cleanup()

    def serve_watch(self, plan: Plan) -> None:
        """While the broker serves: faults still due, and every new revision of the plan."""
        rev = plan.revision or 0
        next_status = 0.0
        while self.children["broker"].poll() is None or self.restart_broker():
            now = time.monotonic()
            self._faults(now)
            if now >= next_status:
                next_status = now + 0.5
                st = StatusDoc.of(self._get_json(self.node.keys.status, timeout=0.5))
                if st is not None and st.revision is not None and st.revision > rev and \
                        st.status == Phase.DONE:
                    new = self._get_plan()
                    if new is not None:
                        rev = new.revision if new.revision is not None else st.revision
                        self._say(f"revision {rev}: {replan_line(new)}")
            time.sleep(0.05)

    def report(self, plan: Plan) -> None:
        report(plan, log)
        if self.config.out:
            log.info("wrote %s (logs in %s)", self.out, self.logs)
        else:
            sys.stdout.write(plan.dumps() + "\n")
            sys.stdout.flush()


def cmd_run(config: RunConfig) -> int:
    return Launcher(config).run()
