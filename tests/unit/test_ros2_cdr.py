"""The ROS 2 form of the driver protocol (``agents.robot.driver.ros2_cdr``): every message,
encoded by mrplan's own CDR writer and by ``rosbags`` (an independent serializer, with its
ROS 2 Humble type store and the ``mrplan_msgs`` definitions registered), gives the same
bytes, and each decodes back, by mrplan's reader and by rosbags'."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from agents.robot.driver import ros2_cdr as C
from transport.driver_msgs import DriveMsg

rosbags = pytest.importorskip("rosbags.typesys")


@pytest.fixture(scope="module")
def store() -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in C.MSG_DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


#: the nested types, by their schema
_NESTED = {id(C.TIME): "builtin_interfaces/msg/Time", id(C.HEADER): "std_msgs/msg/Header",
           id(C.POSE): "geometry_msgs/msg/Pose", id(C.POINT): "geometry_msgs/msg/Point",
           id(C.QUATERNION): "geometry_msgs/msg/Quaternion"}


def _theirs(ts: Any, typename: str, value: Any, schema: Any = None) -> Any:
    """``value`` (our dict) as a rosbags message object of ``typename``."""
    schema = C.TYPES[typename] if schema is None else schema
    cls = ts.types[typename]
    kwargs = {name: _theirs(ts, _NESTED[id(t)], value[name], t) if isinstance(t, list)
              else np.frombuffer(value[name], dtype=np.uint8) if t == "bytes"
              else value[name] for name, t in schema}
    assert set(kwargs) == {f.name for f in dataclasses.fields(cls)} - {"__msgtype__"}
    return cls(**kwargs)


def _as_dict(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _as_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.name != "__msgtype__"}
    if isinstance(obj, np.ndarray):
        return obj.tobytes()
    return obj


#: a signature's length (Ed25519) and bytes of every value
SIG = bytes(range(64))


def _samples() -> dict[str, list[dict[str, Any]]]:
    drive = DriveMsg(sender="ugv-1", mission_id="m", command="start", id="c0ffee01",
                     action="o_A(1.1.0)", step="work", place="depot", place_xy=[0.0, 1.5],
                     target="ws", target_xy=[2.25, -0.5], expected_s=8.0, time_scale=50.0,
                     mission_t=123.456, speed_mps=0.5, params={"from_x": 0.0, "from_y": 1.5})
    cancel = DriveMsg(sender="ugv-1", mission_id="m", command="cancel", id="c0ffee01")
    signed = dict(C.drive_command(drive), signature=SIG)
    return {
        "mrplan_msgs/msg/DriveCommand": [signed, C.drive_command(cancel)],
        "mrplan_msgs/msg/DriverEvent": [
            {"stamp": C.stamp(1.7e9 + 0.125), "command": "c0ffee01", "action": "a",
             "event": "progress", "fraction": 0.5, "reason": "", "signature": b""},
            {"stamp": C.stamp(1.7e9), "command": "c", "action": "", "event": "failed",
             "fraction": -1.0, "reason": "refused: busy with é1", "signature": SIG}],
        "mrplan_msgs/msg/DriverStatus": [
            {"stamp": C.stamp(1.7e9 + 0.2), "ready": True, "battery": -1.0,
             "status": "moving", "error": "", "command": "c0ffee01", "signature": SIG},
            {"stamp": C.stamp(0.0), "ready": False, "battery": 0.25, "status": "error",
             "error": "e-stop", "command": "", "signature": b"x"}],
        "geometry_msgs/msg/PoseStamped": [C.pose_stamped(1.0, -2.5, 0.75, 1.7e9 + 0.5),
                                          C.pose_stamped(0.0, 0.0, -math.pi / 2, 0.0, "odom")],
        "std_msgs/msg/Header": [{"stamp": C.stamp(1.7e9 + 0.75), "frame_id": "c0ffee01"},
                                {"stamp": C.stamp(1.0), "frame_id": ""}],
    }


CASES = [(t, i) for t, vs in _samples().items() for i in range(len(vs))]


@pytest.mark.parametrize(("typename", "i"), CASES)
def test_the_same_bytes_as_rosbags_and_back(store: Any, typename: str, i: int) -> None:
    value = _samples()[typename][i]
    ours = C.encode(typename, value)
    theirs = bytes(store.serialize_cdr(_theirs(store, typename, value), typename))
    assert ours == theirs, (ours.hex(), theirs.hex())
    assert _close(C.decode(typename, ours), value)
    assert _close(_as_dict(store.deserialize_cdr(ours, typename)), value)


def _close(a: Any, b: Any) -> bool:
    """Equal, floats to float32's precision (fraction, battery)."""
    if isinstance(a, dict):
        return set(a) == set(b) and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=1e-6, abs_tol=1e-7)
    return bool(a == b)


def test_a_pose_keeps_its_heading() -> None:
    x, y, yaw = C.planar(C.pose_stamped(1.5, -3.0, 2.5, 0.0))
    assert (x, y) == (1.5, -3.0) and math.isclose(yaw, 2.5)


def test_an_event_becomes_the_protocols_and_bad_bytes_are_refused_by_name() -> None:
    ev = C.decode("mrplan_msgs/msg/DriverEvent", C.encode("mrplan_msgs/msg/DriverEvent", {
        "stamp": C.stamp(1.7e9), "command": "c0ffee01", "action": "a", "event": "finished",
        "fraction": -1.0, "reason": "", "signature": b""}))
    msg = C.driver_event(ev, "ugv-1.controller", "m")
    assert msg.event == "finished" and msg.fraction is None and msg.stamp == 1.7e9
    good = C.encode("std_msgs/msg/Header", {"stamp": C.stamp(1.0), "frame_id": "abc"})
    with pytest.raises(C.CdrError, match="ends at byte"):
        C.decode("std_msgs/msg/Header", good[:-2])
    with pytest.raises(C.CdrError, match="encapsulation"):
        C.decode("std_msgs/msg/Header", b"\x00\x00\x00\x00" + good[4:])
    huge = good[:12] + (10**6).to_bytes(4, "little") + good[16:]
    with pytest.raises(C.CdrError, match="string of 1000000 bytes"):
        C.decode("std_msgs/msg/Header", huge)
    with pytest.raises(C.CdrError, match="frame_id: expected a string"):
        C.encode("std_msgs/msg/Header", {"stamp": C.stamp(1.0), "frame_id": 3})
