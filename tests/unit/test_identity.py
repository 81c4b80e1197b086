"""Identities, the team file and signed envelopes (transport.identity, transport.envelope)."""

from __future__ import annotations

import json
import os
import stat

import msgpack
import pytest

from transport.envelope import MAGIC, SIG_BYTES, SignedCodec, new_run_id, peek_envelope
from transport.identity import (
    Identity,
    TeamFileError,
    load_identity,
    load_private_key,
    load_team,
    make_team,
    new_private_key,
    write_private_key,
)
from transport.messages import (
    KIND_MAX_BYTES,
    AckMsg,
    Codec,
    ControlMsg,
    ElitesMsg,
    MissionMsg,
    PlanMsg,
)

MID = "m-1"
ROBOTS = ("ugv-1", "mm-1")


@pytest.fixture(scope="module")
def keys() -> dict[str, object]:
    return {m: new_private_key() for m in ("broker", *ROBOTS, "launcher", "rogue")}


@pytest.fixture()
def team(keys):  # type: ignore[no-untyped-def]
    return make_team(keys["broker"].public_key(),
                     {r: keys[r].public_key() for r in ROBOTS}, mission_id=MID,
                     launcher_key=keys["launcher"].public_key())


def codec(team, keys, me: str, run: str | None = None, key_of: str | None = None) -> SignedCodec:  # type: ignore[no-untyped-def]
    return SignedCodec(Identity(me, keys[key_of or me], team), MID, run)


def control(sender: str = "broker", command: str = "done") -> ControlMsg:
    return ControlMsg(sender=sender, mission_id=MID, command=command)


def mission(sender: str = "broker") -> MissionMsg:
    return MissionMsg(sender=sender, mission_id=MID, mission={"x": 1}, digest="d",
                      robots=list(ROBOTS), seed=1, mu=2, k=2, alternatives=[["a"]])


def elites(sender: str) -> ElitesMsg:
    return ElitesMsg(sender=sender, mission_id=MID, best_score=1.0, elites=[])


# --------------------------------------------------------------------------- happy path


def test_round_trip_and_run_adoption(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    robot = codec(team, keys, "ugv-1")
    assert robot.run is None
    msg = robot.decode(broker.encode(mission()), ("mission",))
    assert isinstance(msg, MissionMsg) and robot.run == run
    assert robot.decode(broker.encode(control()), ("control",)).command == "done"
    back = broker.decode(robot.encode(elites("ugv-1")), ("elites",))
    assert isinstance(back, ElitesMsg) and back.sender == "ugv-1"
    peer = codec(team, keys, "mm-1", run)
    assert peer.decode(robot.encode(elites("ugv-1")), ("elites",)) is not None
    assert robot.stats.total_dropped == broker.stats.total_dropped == 0
    kind, sender, r, seq = peek_envelope(broker.encode(control()))
    assert (kind, sender, r) == ("control", "broker", run) and seq > 0


def test_a_reply_is_signed_for_its_query(team, keys) -> None:  # type: ignore[no-untyped-def]
    """Issue 22: the asker's nonce is bound into the broker's signature, so a reply signed
    for one query (of this run or another) is no answer to the next."""
    broker = codec(team, keys, "broker", new_run_id())
    viewer = codec(team, keys, "mm-1", None)  # `mrplan result`: in no run yet
    body = b'{"plan": 1}'
    att = broker.seal_detached("result", body, b"n1")
    assert viewer.open_detached(body, att, "result", b"n1") == body
    assert viewer.last_envelope is not None and viewer.last_envelope[2] == broker.run
    assert viewer.open_detached(body, att, "result", b"n2") is None  # another query's
    assert viewer.open_detached(body, att, "result", b"") is None  # asked for none: not bound so
    unbound = broker.seal_detached("result", body)
    assert viewer.open_detached(body, unbound, "result", b"n1") is None  # captured unbound
    assert viewer.open_detached(body, unbound, "result", b"") == body
    assert viewer.open_detached(b'{"plan": 2}', att, "result", b"n1") is None
    assert viewer.stats.dropped["stale_reply"] == 3, viewer.stats.dropped
    assert viewer.stats.dropped["bad_signature"] == 1, viewer.stats.dropped


def test_detached_signatures_of_replies(team, keys) -> None:  # type: ignore[no-untyped-def]
    """JSON replies keep their payload; the signature is the attachment."""
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    viewer = codec(team, keys, "mm-1", run)
    body = b'{"plan": 1}'
    att = broker.seal_detached("result", body)
    assert viewer.open_detached(body, att, "result", b"") == body
    assert viewer.open_detached(body, att, "result", b"") == body  # a reply, not a push
    assert viewer.open_detached(b'{"plan": 2}', att, "result", b"") is None  # another body
    assert viewer.open_detached(body, att, "status", b"") is None  # another kind
    assert viewer.open_detached(body, None, "result", b"") is None
    robot = codec(team, keys, "ugv-1", run)
    assert viewer.open_detached(body, robot.seal_detached("result", body), "result", b"") is None
    d = viewer.stats.dropped
    assert (d["bad_signature"], d["unexpected_kind"], d["unsigned"], d["wrong_role"]) == (1, 1, 1, 1)


# --------------------------------------------------------------------------- attacks


def test_forged_sender_is_a_bad_signature(team, keys) -> None:  # type: ignore[no-untyped-def]
    """A robot (or a stranger) signing with its own key while claiming to be the broker."""
    run = new_run_id()
    robot = codec(team, keys, "ugv-1", run)
    for signer in ("mm-1", "rogue"):
        forger = codec(team, keys, "broker", run, key_of=signer)
        assert robot.decode(forger.encode(control()), ("control",)) is None
    assert robot.stats.dropped["bad_signature"] == 2


def test_wrong_role(team, keys) -> None:  # type: ignore[no-untyped-def]
    """A member signing honestly as itself, a kind only the broker (or another role) may send."""
    run = new_run_id()
    robot = codec(team, keys, "ugv-1", run)
    mm = codec(team, keys, "mm-1", run)
    assert robot.decode(mm.encode(control("mm-1")), ("control",)) is None
    assert robot.decode(mm.encode(PlanMsg(sender="mm-1", mission_id=MID, plan={})),
                        ("plan",)) is None
    broker = codec(team, keys, "broker", run)
    assert robot.decode(broker.encode(elites("broker")), ("elites",)) is None
    assert robot.stats.dropped["wrong_role"] == 3


def test_sender_field_must_match_the_signer(team, keys) -> None:  # type: ignore[no-untyped-def]
    """mm-1 signs honestly but the message inside says it is ugv-1's."""
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    mm = codec(team, keys, "mm-1", run)
    assert broker.decode(mm.encode(elites("ugv-1")), ("elites",)) is None
    assert broker.stats.dropped["sender_mismatch"] == 1
    assert broker.stats.ok == 0


def test_tampered_payload(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    robot = codec(team, keys, "ugv-1", run)
    good = broker.encode(control(command="stop"))
    body_at = good.index(b"stop")
    for pos in (body_at, len(MAGIC) + 3, len(good) - 1):
        bad = bytearray(good)
        bad[pos] ^= 0x01
        assert robot.decode(bytes(bad), ("control",)) is None
    # a stop rewritten to a done with the same length: the signature no longer fits
    assert robot.decode(good.replace(b"stop", b"done"), ("control",)) is None
    assert robot.stats.dropped["bad_signature"] >= 2
    assert robot.stats.ok == 0
    assert robot.decode(good, ("control",)) is not None


def test_replay_from_another_run(team, keys) -> None:  # type: ignore[no-untyped-def]
    old = codec(team, keys, "broker", new_run_id())
    captured = [old.encode(mission()), old.encode(control())]
    new = codec(team, keys, "broker", new_run_id())
    robot = codec(team, keys, "ugv-1")
    assert robot.decode(new.encode(mission()), ("mission",)) is not None
    assert robot.decode(captured[1], ("control",)) is None
    assert robot.stats.dropped["other_run"] == 1
    # the old run's mission is older than the run in force: not a new run
    assert robot.decode(captured[0], ("mission",)) is None
    assert robot.stats.dropped["old_sequence"] == 1
    assert robot.run == new.run
    # robots' messages of the old run are dropped by the new run's broker
    old_robot = codec(team, keys, "ugv-1", old.run)
    assert new.decode(old_robot.encode(elites("ugv-1")), ("elites",)) is None
    assert new.stats.dropped["other_run"] == 1
    # ...unless the broker is reading back what robots hold after its restart
    assert new.decode(old_robot.encode(elites("ugv-1")), ("elites",), fresh=False,
                      any_run=True) is not None


def test_a_new_run_replaces_the_old(team, keys) -> None:  # type: ignore[no-untyped-def]
    robot = codec(team, keys, "ugv-1")
    first = codec(team, keys, "broker", new_run_id())
    robot.decode(first.encode(mission()), ("mission",))
    second = codec(team, keys, "broker", new_run_id())
    assert robot.decode(second.encode(mission()), ("mission",)) is not None
    assert robot.run == second.run
    assert robot.decode(first.encode(control()), ("control",)) is None
    assert robot.stats.dropped["other_run"] == 1


def test_old_sequence(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    robot = codec(team, keys, "ugv-1", run)
    stop, done = broker.encode(control(command="stop")), broker.encode(control())
    assert robot.decode(stop, ("control",)) is not None
    assert robot.decode(stop, ("control",)) is None  # the same message again
    assert robot.decode(done, ("control",)) is not None
    assert robot.decode(stop, ("control",)) is None  # an older one
    assert robot.stats.dropped["old_sequence"] == 2
    # robots' messages too, each sender's numbers on their own
    ugv, mm = codec(team, keys, "ugv-1", run), codec(team, keys, "mm-1", run)
    a, b = ugv.encode(elites("ugv-1")), mm.encode(elites("mm-1"))
    assert broker.decode(b, ("elites",)) and broker.decode(a, ("elites",))
    assert broker.decode(a, ("elites",)) is None


def test_restarted_sender_counts_on(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    robot = codec(team, keys, "ugv-1", run)
    first = codec(team, keys, "broker", run)
    for _ in range(50):
        assert robot.decode(first.encode(control(command="stop")), ("control",))
    again = codec(team, keys, "broker", run)  # a new process: a new counter, same run
    assert robot.decode(again.encode(control()), ("control",)) is not None


def test_unknown_key(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    robot = codec(team, keys, "ugv-1", run)
    stranger = make_team(keys["broker"].public_key(), {"arm-9": keys["rogue"].public_key()})
    rogue = SignedCodec(Identity("arm-9", keys["rogue"], stranger), MID, run)
    assert robot.decode(rogue.encode(elites("arm-9")), ("elites",)) is None
    assert robot.stats.dropped["unknown_sender"] == 1


def test_unsigned_and_garbage(team, keys) -> None:  # type: ignore[no-untyped-def]
    robot = codec(team, keys, "ugv-1", new_run_id())
    plain = Codec(MID).encode(control())
    junk = [plain, b"", MAGIC, MAGIC + b"\x00" * 80, MAGIC + msgpack.packb([1, 2]) + b"s" * 64,
            MAGIC + msgpack.packb(["control", "broker", "r", -1, b"x"]) + b"s" * SIG_BYTES,
            MAGIC + msgpack.packb(["control", "broker", "r", "7", b"x"]) + b"s" * SIG_BYTES]
    for payload in junk:
        assert robot.decode(payload, ("control",)) is None
    assert robot.stats.dropped["unsigned"] == len(junk)


def test_oversized(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    robot = codec(team, keys, "ugv-1", run)
    big = broker.seal("control", b"x" * (KIND_MAX_BYTES["control"] + 2048))
    assert robot.decode(big, ("control",)) is None
    assert robot.stats.dropped["too_large"] == 1
    with pytest.raises(ValueError):
        broker.encode(ControlMsg(sender="broker", mission_id=MID, command="stop",
                                 reason="x" * KIND_MAX_BYTES["control"]))


def test_unexpected_kind_and_other_mission(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    robot = codec(team, keys, "ugv-1", run)
    assert robot.decode(broker.encode(control()), ("plan",)) is None
    assert robot.stats.dropped["unexpected_kind"] == 1
    other = ControlMsg(sender="broker", mission_id="m-2", command="done")
    assert robot.decode(broker.encode(other), ("control",)) is None
    assert robot.stats.dropped["other_mission"] == 1


def test_launcher_faults_only(team, keys) -> None:  # type: ignore[no-untyped-def]
    from transport.messages import FaultMsg

    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    fault = FaultMsg(sender="launcher", mission_id=MID, robot="ugv-1", action="kill")
    launcher = codec(team, keys, "launcher", run)
    assert broker.decode(launcher.encode(fault), ("fault",)) is not None
    assert broker.decode(launcher.encode(control("launcher")), ("control",)) is None
    ugv = codec(team, keys, "ugv-1", run)
    fault.sender = "ugv-1"
    assert broker.decode(ugv.encode(fault), ("fault",)) is None
    assert broker.stats.dropped["wrong_role"] == 2


def test_ack_from_each_robot_only_with_its_key(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    ack = AckMsg(sender="ugv-1", mission_id=MID, proposal_seq=3, ok=True)
    assert broker.decode(codec(team, keys, "ugv-1", run).encode(ack), ("ack",)) is not None
    forged = codec(team, keys, "ugv-1", run, key_of="mm-1").encode(ack)
    assert broker.decode(forged, ("ack",)) is None
    assert broker.stats.dropped["bad_signature"] == 1


# --------------------------------------------------------------------------- files


def test_key_and_team_files(tmp_path, team, keys) -> None:  # type: ignore[no-untyped-def]
    path = write_private_key(tmp_path / "broker.key", keys["broker"])
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    team.write(tmp_path / "team.json")
    ident = load_identity(tmp_path / "team.json", path, "broker")
    assert ident.role == "broker" and ident.team.mission_id == MID
    assert ident.team.robot_ids == list(ROBOTS)
    with pytest.raises(TeamFileError, match="not the key of 'ugv-1'"):
        load_identity(tmp_path / "team.json", path, "ugv-1")
    with pytest.raises(TeamFileError, match="not a member"):
        load_identity(tmp_path / "team.json", path, "arm-7")
    os.chmod(path, 0o644)
    with pytest.raises(TeamFileError, match="owner only"):
        load_private_key(path)


def test_bad_team_files_name_every_problem(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "team.json"
    f.write_text(json.dumps({"broker": {"id": "broker", "public_key": "AAAA"},
                             "robots": {"ugv-1": "not base64!", "a/b": 3},
                             "extra": 1, "mission_id": "x y"}))
    with pytest.raises(TeamFileError) as exc:
        load_team(f)
    text = str(exc.value)
    for part in ("broker.public_key: an Ed25519 public key is 32 bytes",
                 "robots.ugv-1: not base64", "robots.a/b: expected a base64",
                 "unknown fields extra", "mission_id", "may not contain /"):
        assert part in text, part
    assert all(p.startswith(str(f)) for p in exc.value.problems)
    f.write_text("{")
    with pytest.raises(TeamFileError, match="not JSON"):
        load_team(f)
    with pytest.raises(TeamFileError, match="cannot read"):
        load_team(tmp_path / "none.json")
    f.write_text(json.dumps({"robots": {}}))
    with pytest.raises(TeamFileError) as exc:
        load_team(f)
    assert "broker: expected an object" in str(exc.value) and "robots:" in str(exc.value)
    k = tmp_path / "k.pem"
    k.write_text("nope")
    k.chmod(0o600)
    with pytest.raises(TeamFileError, match="not a PEM private key"):
        load_private_key(k)


def test_a_mission_fetched_by_query_still_pins_the_run(team, keys) -> None:  # type: ignore[no-untyped-def]
    """A robot that got its mission from the broker's queryable (not pushed) must not be
    moved to an older run by a replayed mission."""
    old = codec(team, keys, "broker", new_run_id())
    captured = old.encode(mission())
    new = codec(team, keys, "broker", new_run_id())
    robot = codec(team, keys, "ugv-1")
    assert robot.decode(new.encode(mission()), ("mission",), fresh=False) is not None
    assert robot.decode(captured, ("mission",)) is None
    assert robot.run == new.run and robot.stats.dropped["old_sequence"] == 1


def test_kinds_are_ordered_on_their_own(team, keys) -> None:  # type: ignore[no-untyped-def]
    """Inboxes are drained one kind after another: a robot's earlier elites decoded after
    its later progress are not replays."""
    from transport.messages import ProgressMsg

    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    ugv = codec(team, keys, "ugv-1", run)
    e = ugv.encode(elites("ugv-1"))
    p = ugv.encode(ProgressMsg(sender="ugv-1", mission_id=MID, phase="searching"))
    assert broker.decode(p, ("progress",)) is not None
    assert broker.decode(e, ("elites",)) is not None
    assert broker.stats.total_dropped == 0


def test_viewer_takes_replies_of_any_run(team, keys) -> None:  # type: ignore[no-untyped-def]
    broker = codec(team, keys, "broker", new_run_id())
    viewer = SignedCodec(Identity("viewer", new_private_key(), team), MID)
    att = broker.seal_detached("status", b"{}")
    assert viewer.open_detached(b"{}", att, "status", b"") == b"{}"
    forged = codec(team, keys, "broker", None, key_of="mm-1").seal_detached("status", b"{}")
    assert viewer.open_detached(b"{}", forged, "status", b"") is None
    assert viewer.stats.dropped["bad_signature"] == 1
