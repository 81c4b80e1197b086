"""Stale replies (issue 22, item 5), with real processes and a rogue Zenoh session.

A team file lives longer than a run (``keys init``, ``--team``/``--key``): the broker's
signature alone cannot tell this run's reply from one captured in an earlier run. Run A
plans the tiny mission; a rogue captures the broker's signed ``result`` and ``status``
replies (to queries with a nonce of its own, and without one), and A ends. Then the rogue
serves them again on a queryable of its own:

* with nobody else answering, ``mrplan result --team`` and ``mrplan status --team`` take
  none of them (each query carries a fresh nonce the broker must have signed): nobody
  answers, exit 5;
* in run B, with B's broker answering too, both print B's reply only (the run they name is
  B's, the plan is valid by tests/validator.py), however the replies are ordered.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from procutil import ROOT, Procs, free_port, wait_until
from validator import check_plan

from mission.export import export_mission
from mission.problem import compile_mission
from transport.config import SessionSettings
from transport.envelope import SignedCodec
from transport.identity import Identity, load_team, new_private_key
from transport.node import Answer, Node
from transport.teamkeys import write_signing_keys

MID = "tiny"
ROBOTS = ("ugv-1", "ugv-2", "arm-1")


def _run(ps: Procs, keys: dict[str, Path], ep: str, out: Path, tag: str) -> None:
    team = str(keys["team"])
    ps.start(f"broker-{tag}", "broker", "tests/data/tiny.yaml", "--listen", ep,
             "--time-limit", "3", "--serve", "--no-pictures", "--out", str(out),
             "--team", team, "--key", str(keys["broker"]))
    for rid in ROBOTS:
        ps.start(f"{rid}-{tag}", "robot", rid, "--mission-id", MID, "--connect", ep,
                 "--serve", "--team", team, "--key", str(keys[rid]))


class Rogue:
    """A session on the mesh that captures the broker's signed replies and serves them."""

    def __init__(self, keys: dict[str, Path], listen: str, connect: list[str]) -> None:
        self.node = Node(SessionSettings(listen=[listen], connect=connect), "rogue", MID,
                         warn_connect=False)
        self.viewer = SignedCodec(Identity("viewer", new_private_key(), load_team(keys["team"])),
                                  MID)

    def signed(self, key: str, kind: str, nonce: bytes
               ) -> tuple[dict[str, Any], Answer, str] | None:
        """The broker's reply to a query of the rogue's (with ``nonce``), checked, and the
        run its envelope names."""
        for a in self.node.replies(key, timeout=1.0, nonce=nonce):
            if self.viewer.open_detached(a.payload, a.attachment, kind, nonce) is not None:
                assert self.viewer.last_envelope is not None
                return dict(json.loads(a.payload)), a, self.viewer.last_envelope[2]
        return None

    def serve(self, captured: dict[str, list[Answer]]) -> None:
        """A queryable per key replying every captured reply, signatures included."""
        for key, answers in captured.items():
            def reply(query: Any, key: str = key, answers: list[Answer] = answers) -> None:
                for a in answers:
                    query.reply(key, a.payload, attachment=a.attachment)
            self.node._closeables.append(
                self.node.session.declare_queryable(key, reply, complete=True))

    def close(self) -> None:
        self.node.close()


def _joined(keys: dict[str, Path], ep: str, ps: Procs) -> Rogue:
    """The rogue on the broker's mesh, once the broker listens there."""

    def attempt() -> Rogue | None:
        try:
            return Rogue(keys, f"tcp/127.0.0.1:{free_port()}", [ep])
        except Exception:  # zenoh.ZError: nothing listens at ep yet
            return None

    return wait_until(attempt, 60, f"a session connected to {ep}", ps.logs)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mrplan", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)


#: a fresh nonce for each query of the rogue's: a nonce asked again would take a replay of
#: the reply the broker signed for it in an earlier run
_NONCES = (f"rogue-{i}".encode() for i in itertools.count(1))


def _final(rogue: Rogue, ps: Procs, run: str | None = None) -> tuple[dict[str, Any], Answer]:
    """The broker's consensus plan (of run ``run`` when given), by the rogue's queries."""
    k = rogue.node.keys

    def attempt() -> tuple[dict[str, Any], Answer] | None:
        r = rogue.signed(k.result, "result", next(_NONCES))
        if r is None or "schedules" not in r[0] or run is not None and r[2] != run:
            return None
        return r[0], r[1]

    return wait_until(attempt, 90, "the consensus plan", ps.logs)


@pytest.mark.timeout(240)
def test_a_reply_of_another_run_is_refused(procs: Procs, tmp_path: Path) -> None:
    keys = write_signing_keys(tmp_path / "keys", ROBOTS, MID)
    team = str(keys["team"])
    mission = export_mission(compile_mission(ROOT / "tests/data/tiny.yaml"))
    ep_a = f"tcp/127.0.0.1:{free_port()}"
    _run(procs, keys, ep_a, tmp_path / "a.json", "a")
    rogue = _joined(keys, ep_a, procs)
    try:
        plan_a, result_a = _final(rogue, procs)
        k = rogue.node.keys
        st = wait_until(lambda: rogue.signed(k.status, "status", next(_NONCES)), 30,
                        "A's status", procs.logs)
        run_a = st[0]["run"]
        assert st[2] == run_a
        captured = {k.result: [result_a], k.status: [st[1]]}
        for key in (k.result, k.status):  # and replies to queries without a nonce
            captured[key] += [a for a in rogue.node.replies(key, timeout=1.0)
                              if a.attachment is not None]
        assert all(len(v) == 2 for v in captured.values()), captured
    finally:
        rogue.close()
    for name in list(procs.by_name):
        procs.kill(name)
    # the rogue alone: every reply it has is the broker's, none is for this query
    alone = f"tcp/127.0.0.1:{free_port()}"
    rogue = Rogue(keys, alone, [])
    try:
        rogue.serve(captured)
        res = _cli("result", MID, "--connect", alone, "--team", team, "--timeout", "1")
        assert res.returncode == 5 and res.stdout == "", (res.returncode, res.stdout,
                                                           res.stderr)
        assert "nobody answers" in res.stderr, res.stderr
        res = _cli("status", MID, "--connect", alone, "--team", team, "--timeout", "2")
        assert res.returncode == 5 and res.stdout == "", (res.stdout, res.stderr)
        # without the team file one answer is believed: what --team is for
        res = _cli("result", MID, "--connect", alone, "--timeout", "1")
        assert res.returncode == 0 and json.loads(res.stdout)["makespan_s"] == \
            plan_a["makespan_s"], res.stderr
    finally:
        rogue.close()
    _run_b(procs, keys, tmp_path, captured, run_a, mission)


def _run_b(procs: Procs, keys: dict[str, Path], tmp_path: Path,
           captured: dict[str, list[Answer]], run_a: str, mission: dict[str, Any]) -> None:
    """Run B with the rogue serving run A's replies beside the broker's."""
    team = str(keys["team"])
    ep_b = f"tcp/127.0.0.1:{free_port()}"
    _run(procs, keys, ep_b, tmp_path / "b.json", "b")
    rogue = _joined(keys, ep_b, procs)
    try:
        rogue.serve(captured)
        st = wait_until(lambda: rogue.signed(rogue.node.keys.status, "status", next(_NONCES)),
                        30, "B's status", procs.logs)
        run_b = st[0]["run"]
        assert run_b != run_a and st[2] == run_b
        _final(rogue, procs, run_b)  # B's plan is final: result need not wait
        for _ in range(3):  # whatever the order of the replies, only B's is taken
            res = _cli("result", MID, "--connect", ep_b, "--team", team)
            assert res.returncode == 0, res.stderr
            assert f"run {run_b}" in res.stderr and run_a not in res.stderr, res.stderr
            assert check_plan(mission, json.loads(res.stdout)) == []
            res = _cli("status", MID, "--connect", ep_b, "--team", team, "--json")
            assert res.returncode == 0, res.stderr
            assert json.loads(res.stdout)["run"] == run_b
    finally:
        rogue.close()
