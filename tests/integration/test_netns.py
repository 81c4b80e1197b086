"""A real network between hosts: the broker and each robot in a network namespace of its own.

Each "host" is a Linux network namespace with one veth interface (``eth0``) and its own
private address; the other ends of the veth pairs are ports of a bridge that lives in a
namespace of its own too (the "switch"), so nothing is added to this machine's own network
namespace: no interface, no address, no route. The addresses (10.213.7.0/24) exist only
inside those namespaces and there is no default route: nothing can leave them.

The processes are started with ``ip netns exec HOST python -m mrplan ...`` and talk
plain Zenoh over the namespaces' addresses, exactly as on separate machines. In the middle of
planning one robot's switch port is set down (``ip link set pN down``: the cable pulled at
the switch, both ends lose the carrier): the real partition, not the link-fault filter. The
broker must notice it (the 1 s lease), go on with the others and end with a valid plan.

Skips, with the reason, where namespaces cannot be made (not root, no ``ip`` command from
iproute2, or the kernel refuses). Every namespace is deleted in a finalizer, whatever
happens, after every process started in it is killed.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from procutil import greenhouse_export, kill_groups, wait_until
from validator import check_plan

from transport.config import ZENOH_RUNTIME

ROOT = Path(__file__).resolve().parents[2]
SUBNET = "10.213.7"  # private, and only inside the test's own namespaces
BROKER_PORT = 7447
ROBOTS = ("ugv-1", "mm-1", "arm-1")  # greenhouse setup 4
CUT = "mm-1"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=15)
    if check and res.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {res.stderr.strip() or res.returncode}")
    return res


class Lan:
    """Hosts (namespaces) on one bridge, in a switch namespace; torn down by :meth:`close`."""

    def __init__(self, tmp: Path) -> None:
        self.tag = uuid.uuid4().hex[:6]
        self.switch = f"mrplan-{self.tag}-sw"
        self.hosts: dict[str, tuple[str, str, str]] = {}  # name -> (netns, address, port)
        self.namespaces: list[str] = []
        self.procs: list[subprocess.Popen[str]] = []
        self.tmp = tmp

    def _netns(self, name: str) -> None:
        _ip("netns", "add", name)
        self.namespaces.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def build(self, names: list[str]) -> None:
        self._netns(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge", "stp_state", "0")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for i, name in enumerate(names):
            ns = f"mrplan-{self.tag}-h{i}"
            self._netns(ns)
            port = f"p{i}"
            # both ends are created straight in their namespaces: never in this one
            _ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port,
                "netns", self.switch)
            _ip("-n", self.switch, "link", "set", port, "master", "br0")
            _ip("-n", self.switch, "link", "set", port, "up")
            addr = f"{SUBNET}.{10 + i}"
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            self.hosts[name] = (ns, addr, port)

    def addr(self, name: str) -> str:
        return self.hosts[name][1]

    def start(self, name: str, *args: str) -> subprocess.Popen[str]:
        ns = self.hosts[name][0]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # the runtime `mrplan run` gives its children: a cut link must not stall a process
        env.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        log = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115
        p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "mrplan",
                              *args], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True, text=True)
        log.close()
        self.procs.append(p)
        return p

    def log(self, name: str) -> str:
        try:
            return (self.tmp / f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{self.log(n)[-4000:]}" for n in self.hosts)

    def cut(self, name: str) -> None:
        _ip("-n", self.switch, "link", "set", self.hosts[name][2], "down")

    def close(self) -> None:
        kill_groups(self.procs)  # our children, by process group (ip exec()s into python)
        for ns in reversed(self.namespaces):
            # anything still running in a namespace of ours was started by this test
            res = _ip("netns", "pids", ns, check=False)
            for pid in res.stdout.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", ns, check=False)  # its veth ends go with it
        self.namespaces.clear()


def _skip_reason() -> str | None:
    if not sys.platform.startswith("linux"):
        return "not Linux"
    if os.geteuid() != 0:
        return "not root (ip netns needs CAP_SYS_ADMIN and CAP_NET_ADMIN)"
    if shutil.which("ip") is None:
        return "no `ip` command: iproute2 is not installed"
    return None


@pytest.fixture
def lan(tmp_path: Path) -> Iterator[Lan]:
    why = _skip_reason()
    if why:
        pytest.skip(f"network namespaces unavailable: {why}")
    net = Lan(tmp_path)
    try:
        try:
            net.build(["broker", *ROBOTS])
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
            pytest.skip(f"network namespaces unavailable: {exc}")
        yield net
    finally:
        net.close()
        left = _ip("netns", "list", check=False).stdout
        assert net.tag not in left, f"namespaces left behind: {left}"


def _wait_for(fn: Any, timeout: float, what: str, net: Lan) -> Any:
    return wait_until(fn, timeout, what, net.logs)


def test_hosts_in_namespaces_plan_and_survive_a_pulled_cable(lan: Lan, tmp_path: Path) -> None:
    t0 = time.monotonic()
    broker_ep = f"tcp/{lan.addr('broker')}:{BROKER_PORT}"
    out = tmp_path / "plan.json"
    # the namespaces really are separate hosts: the broker's address is not on this one
    assert subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True).stdout.count(
        f"{SUBNET}.") == 0
    broker = lan.start("broker", "broker", "greenhouse", "--setup", "4", "--mission-id",
                       "gh-netns", "--seed", "2", "--time-limit", "8", "--listen", broker_ep,
                       "--out", str(out), "--no-pictures", "--wait-timeout", "40",
                       "--ack-timeout", "4")
    for rid in ROBOTS:
        lan.start(rid, "robot", rid, "--mission-id", "gh-netns", "--connect", broker_ep,
                  "--listen", f"tcp/{lan.addr(rid)}:0", "--wait-timeout", "60")
    _wait_for(lambda: "search started on 3 of 3 robots" in lan.log("broker"), 45,
              "the search to start on the three robots", lan)
    # the robots reached each other across the bridge, not only the broker
    for rid in ROBOTS:
        assert f"tcp/{lan.addr(rid)}:" in lan.log(rid)
    time.sleep(2.5)  # mid-planning
    t_cut = time.monotonic()
    lan.cut(CUT)
    _wait_for(lambda: f"robot {CUT} lost" in lan.log("broker"), 10,
              f"the broker to notice that {CUT} is gone", lan)
    detect_s = time.monotonic() - t_cut
    try:
        code = broker.wait(timeout=max(5.0, 55.0 - (time.monotonic() - t0)))
    except subprocess.TimeoutExpired:
        raise AssertionError(f"the broker hangs after the partition\n{lan.logs()}") from None
    assert code == 0, lan.logs()
    plan = json.loads(out.read_text())
    assert check_plan(greenhouse_export(4), plan) == []
    st = plan["stats"]
    assert CUT in st["lost"], st.get("lost")
    survivors = [r for r in ROBOTS if r != CUT]
    acks = st["consensus"]["acks"]
    assert all(acks.get(r) == "ok" for r in survivors), acks
    assert acks.get(CUT) != "ok"  # it was cut off: it cannot have acknowledged
    assert "Traceback" not in lan.log("broker")
    for rid in survivors:
        assert "Traceback" not in lan.log(rid)
    print(f"partition noticed {detect_s:.2f} s after the cut; whole test "
          f"{time.monotonic() - t0:.1f} s; lost {st['lost']}; {CUT} has "
          f"{len(plan['schedules'].get(CUT, []))} actions in the plan")
